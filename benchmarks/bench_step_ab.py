"""The compiled step with and without observe's Direct Code Access on s', in one process.

Run from the repository root::

    python benchmarks/bench_step_ab.py                  # 40 rounds of 10 trials per agent
    python benchmarks/bench_step_ab.py --rounds 20 --block 5

Two ``fl-falcon-polarizedq`` agents are trained identically on the minefield (``--warmup``
trials, seed 1), so they hold the same network. In agent B the next act's Direct Code Access is
no longer run inside ``observe`` (``agent._dca_next = False``): every ``act`` then makes its own
compiled call, as before that change. The two then take turns, ``--block`` trials each, each on
its own env, for ``--rounds`` rounds (A first in even rounds, B first in odd ones). Every act and
observe is timed (garbage collection off during a block). Being bit-identical, both agents must
make the very same trials, which is checked. Printed: median and mean µs per step (act +
observe) of each, and the ratio B / A of the medians: above 1 means that running the search
inside observe saves time.
"""

from __future__ import annotations

import argparse
import gc
import statistics

import gymnasium as gym

import flfalcon
from _common import time_steps

ENV_ID = "flfalcon/Minefield-v0"
PRESET = "fl-falcon-polarizedq"


def timed_agent(warmup: int):
    """A trained agent, its env, and the list its timed act + observe fill, a step each."""
    env = gym.make(ENV_ID)
    agent = flfalcon.make_agent(PRESET, env, seed=1)
    agent.learn(env, warmup, seed=1)
    steps = time_steps(agent)
    return agent, env, steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=1800, help="training trials first")
    parser.add_argument("--rounds", type=int, default=40, help="turns of each agent")
    parser.add_argument("--block", type=int, default=10, help="trials per turn")
    args = parser.parse_args(argv)
    runs = [timed_agent(args.warmup) for _ in range(2)]
    if not runs[0][0]._compiled:
        raise SystemExit("the compiled step is off (numba missing or FLFALCON_KERNELS=numpy)")
    runs[1][0]._dca_next = False
    records: list[list] = [[], []]
    for round_ in range(args.rounds):
        for k in (0, 1) if round_ % 2 == 0 else (1, 0):
            agent, env, _ = runs[k]
            gc.disable()
            for t in range(args.block):
                trial = round_ * args.block + t
                record = agent.run_trial(env, trial, seed=7 if trial == 0 else None)
                records[k].append((record.steps, record.outcome, record.code_population))
            gc.enable()
    if records[0] != records[1]:
        raise AssertionError("the two agents made different trials")
    medians = []
    for label, (agent, _, steps) in zip("AB", runs, strict=True):
        median = statistics.median(steps) * 1e6
        medians.append(median)
        print(
            f"{label} ({'DCA in observe' if agent._dca_next else 'DCA in act'}): median "
            f"{median:.1f} µs, mean {statistics.fmean(steps) * 1e6:.1f} µs, {len(steps)} steps, "
            f"{agent.network.n_nodes} nodes at the end"
        )
    print(f"B / A, medians: {medians[1] / medians[0]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
