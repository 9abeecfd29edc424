"""The compiled search on real states in turn, against the same search repeated on one state.

Run from the repository root::

    python benchmarks/bench_search_rows.py
    python benchmarks/bench_search_rows.py --states 16 --warmup 600

An ``fl-falcon-polarizedq`` agent trains on the minefield for ``--warmup`` trials (seed 1).
Then, for ``--states`` start states of fresh layouts, the script builds the two searches a step
makes most often, exactly as the compiled step stacks them: Direct Code Access (1 row, choice
over all three fields) and the batched Q(s', ·) lookup (5 rows sharing the state field, the
paper's vigilances (0, 1, 0)). Each is timed two ways, µs per call (best of 5 repetitions):

* **in turn**: one call on each state after the other, as training makes them, so the branch
  predictor meets a new pattern of passing and failing nodes every call;
* **repeated**: the same call on the first state, over and over, as a micro-benchmark would
  time it; the predictor learns its pattern.

The ratio in turn / repeated is what a micro-benchmark hides. Both call the kernel from Python,
so both include numba's dispatch (about 0.7 µs).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import flfalcon
from flfalcon.art import kernels


def searches(agent, env, n_states: int):
    """(DCA arguments, Q(s', ·) arguments) of ``search_rows`` for each of n start states."""
    net = agent.network
    n = net.n_nodes
    weights, norms, _, _ = net.node_arrays()
    alphas, gammas, sizes, _ = agent._network_parameters
    size = agent.encoder.size
    n_actions = agent.n_actions
    step = net.match_tracking_step
    dca, lookups = [], []
    for seed in range(n_states):
        obs, _ = env.reset(seed=seed)
        entry = agent._buffered_state(obs)
        overlap, state_norm = entry[2][:n], entry[1]
        stacked = np.empty((3, 1, n))
        stacked[0, 0] = overlap
        stacked[1, 0] = norms[1, :n]  # A = all ones: |1 ∧ w^2| = |w^2|
        stacked[2, 0] = weights[size + n_actions, :n]  # R = (1, 0): w^3_1
        dca.append(
            (
                stacked,
                norms,
                np.array([state_norm, float(n_actions), 1.0]),
                np.array(
                    [
                        agent.config.state_vigilance,
                        agent.config.perform_action_vigilance,
                        agent.perform_reward_vigilance,
                    ]
                ),
                np.array([True, True, True]),
                alphas,
                gammas,
                sizes,
                step,
                False,
                False,
            )
        )
        stacked = np.empty((3, n_actions, n))
        stacked[0, 0] = overlap
        for a in range(n_actions):
            stacked[1, a] = weights[size + a, :n]
        lookups.append(
            (
                stacked,
                norms,
                np.array([state_norm, 1.0, 2.0]),
                np.array(agent.config.q_lookup_vigilances()),
                np.array([True, True, False]),
                alphas,
                gammas,
                sizes,
                step,
                False,
                True,
            )
        )
    return dca, lookups


def per_call(calls, reps: int) -> float:
    """Best of 5: µs per call, making every call of ``calls`` in turn ``reps`` times."""
    search = kernels.search_rows
    for args in calls:
        search(*args)
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(reps):
            for args in calls:
                search(*args)
        best = min(best, (time.perf_counter() - start) / (reps * len(calls)))
    return best * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="flfalcon/Minefield-v0")
    parser.add_argument("--warmup", type=int, default=1800, help="training trials first")
    parser.add_argument("--states", type=int, default=64, help="start states searched in turn")
    parser.add_argument("--reps", type=int, default=300, help="rounds over the states")
    args = parser.parse_args(argv)
    if not kernels.AVAILABLE:
        raise SystemExit("numba is not installed")
    env = gym.make(args.env)
    agent = flfalcon.make_agent("fl-falcon-polarizedq", env, seed=1)
    agent.learn(env, args.warmup, seed=1)
    dca, lookups = searches(agent, env, args.states)
    print(
        f"search_rows after {args.warmup} {args.env} trials, N = {agent.network.n_nodes}; "
        f"µs per call, {args.states} states"
    )
    print("| search | in turn | repeated | in turn / repeated |")
    print("|---|---:|---:|---:|")
    rows = f"Q(s', ·), {agent.n_actions} rows"
    for name, calls in (("Direct Code Access, 1 row", dca), (rows, lookups)):
        in_turn = per_call(calls, args.reps)
        repeated = per_call([calls[0]] * len(calls), args.reps)
        print(f"| {name} | {in_turn:.2f} | {repeated:.2f} | {in_turn / repeated:.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
