"""The greedy policy after the classic suite's training, on Taxi-v4 and CliffWalking-v1.

    python docs/experiments/classic_greedy.py SUITE_DIR [RUNS [ENVIRONMENT ...]] \
        > docs/figures/classic_greedy.md

SUITE_DIR is the output of ``flfalcon reproduce classic`` (e.g. ``results/classic``); RUNS
(default 0: all of the experiment's) limits the runs to the first RUNS; ENVIRONMENT names
(``taxi``, ``cliffwalking``; default both) pick the environments.

The floor: on Taxi-v4 and CliffWalking-v1 the greedy policy of ``fl-falcon-polarizedq``
(``predict``, on fresh episodes) reaches the optimal return within the suite's budget. Each run
here is the suite's run: the same experiment file, the same run seeds
(``flfalcon.experiments.seeds.run_seeds``) and the same ``make_agent`` / ``learn`` calls as the
runner. The script checks that the retrained run's CSV is byte-identical to the one in
SUITE_DIR, so the agent evaluated is the suite's. Its greedy policy then plays 100 fresh
episodes (seeds 10,000-10,099), and so does the optimal policy, found by value iteration on the
environment's own transition table (``env.unwrapped.P``; both tasks are deterministic). A run
counts as optimal when its greedy return equals the optimal policy's on every episode.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

import flfalcon
from flfalcon.experiments.classic import classic_experiments
from flfalcon.experiments.seeds import run_seeds
from flfalcon.experiments.storage import csv_text

ENVIRONMENTS = ("taxi", "cliffwalking")
EPISODES = 100
FIRST_SEED = 10_000


def optimal_policy(env: gym.Env) -> np.ndarray:
    """The shortest-path optimal action of every state, by value iteration on ``P``."""
    table = env.unwrapped.P
    n_states, n_actions = len(table), len(table[0])
    values = np.zeros(n_states)
    discount = 0.999  # deterministic tasks with per-step costs: the undiscounted optimum
    for _ in range(10_000):
        q = np.array(
            [
                [
                    sum(p * (r + (0.0 if done else discount * values[s])) for p, s, r, done in t)
                    for t in table[state].values()
                ]
                for state in range(n_states)
            ]
        )
        new = q.max(axis=1)
        if np.max(np.abs(new - values)) < 1e-12:
            break
        values = new
    assert q.shape == (n_states, n_actions)
    return q.argmax(axis=1)


def episode_returns(choose, experiment) -> np.ndarray:
    env = gym.make(experiment.env_id, **experiment.env_kwargs)
    totals = []
    for e in range(EPISODES):
        obs, info = env.reset(seed=FIRST_SEED + e)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(choose(obs, info))
            total += float(reward)
            done = terminated or truncated
        totals.append(total)
    return np.array(totals)


def main() -> None:
    warnings.simplefilter("ignore", RuntimeWarning)
    suite = Path(sys.argv[1])
    limit = int(sys.argv[2]) if len(sys.argv) > 2 and int(sys.argv[2]) > 0 else None
    chosen = sys.argv[3:] or ENVIRONMENTS
    print(
        "| environment | system | trials | greedy return, mean over runs | range over runs "
        "| optimal policy | runs optimal |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    for _, experiment in classic_experiments():
        if experiment.name not in chosen:
            continue
        best = optimal_policy(gym.make(experiment.env_id, **experiment.env_kwargs))
        optimum = episode_returns(lambda obs, info, best=best: int(best[obs]), experiment)
        for system in experiment.systems:
            if system.preset == "monte-carlo":
                continue
            means, optimal = [], 0
            for k in range(1, min(experiment.runs, limit or experiment.runs) + 1):
                seeds = run_seeds(experiment.seed, k)
                env = gym.make(experiment.env_id, **experiment.env_kwargs)
                agent = flfalcon.make_agent(
                    system.preset, env, seed=seeds.agent_seed, **system.overrides
                )
                history = agent.learn(env, experiment.trials, seed=seeds.env_seed)
                stored = suite / experiment.name / "runs" / system.label / f"run-{k}.csv"
                if csv_text(list(history)) != stored.read_text(encoding="utf-8"):
                    raise SystemExit(f"{stored}: the retrained run differs from the suite's")
                returns = episode_returns(agent.predict, experiment)
                means.append(returns.mean())
                optimal += bool(np.array_equal(returns, optimum))
            r = np.array(means)
            print(
                f"| {experiment.env_id} | {system.name} | {experiment.trials} | {r.mean():.2f} | "
                f"[{r.min():.2f}, {r.max():.2f}] | {optimum.mean():.2f} | {optimal}/{r.size} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
