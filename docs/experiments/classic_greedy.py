"""The greedy policy after the classic suite's training, on Taxi-v4 and CliffWalking-v1.

    python docs/experiments/classic_greedy.py [RUNS] > docs/figures/classic_greedy.md

RUNS (default: all of the experiment's) limits the runs, the first RUNS of the suite's.

Issue 13's floor: on Taxi-v4 and CliffWalking-v1 the greedy policy of ``fl-falcon-polarizedq``
(``predict``, on fresh episodes) reaches the optimal return, about +8 and -13, within the suite's
budget. Each run here is the suite's run: the same experiment file, the same run seeds
(``flfalcon.experiments.seeds.run_seeds``) and the same ``make_agent`` / ``learn`` calls as the
runner, so it trains the same agent bit for bit; then the greedy policy plays 100 fresh
episodes (seeds 10,000-10,099). Reported per system: the mean greedy return over runs, its
range, and how many runs reach the optimum (Taxi: a mean of at least 7; CliffWalking: -13).
"""

from __future__ import annotations

import sys
import warnings

import gymnasium as gym
import numpy as np

import flfalcon
from flfalcon.experiments.classic import classic_experiments
from flfalcon.experiments.seeds import run_seeds

ENVIRONMENTS = {"taxi": 7.0, "cliffwalking": -13.0}  # what counts as optimal
SYSTEMS = ("fl-falcon-polarizedq", "q-learning")


def greedy_return(agent, experiment, episodes=100, seed=10_000) -> float:
    env = gym.make(experiment.env_id, **experiment.env_kwargs)
    totals = []
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(agent.predict(obs, info))
            total += float(reward)
            done = terminated or truncated
        totals.append(total)
    return float(np.mean(totals))


def main() -> None:
    warnings.simplefilter("ignore", RuntimeWarning)
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else None
    print(
        "| environment | system | trials | greedy return, mean over runs | range | runs optimal |"
    )
    print("|---|---|---:|---:|---:|---:|")
    for _, experiment in classic_experiments():
        if experiment.name not in ENVIRONMENTS:
            continue
        optimum = ENVIRONMENTS[experiment.name]
        for system in experiment.systems:
            if system.preset not in SYSTEMS:
                continue
            returns = []
            for k in range(1, min(experiment.runs, limit or experiment.runs) + 1):
                seeds = run_seeds(experiment.seed, k)
                env = gym.make(experiment.env_id, **experiment.env_kwargs)
                agent = flfalcon.make_agent(
                    system.preset, env, seed=seeds.agent_seed, **system.overrides
                )
                agent.learn(env, experiment.trials, seed=seeds.env_seed)
                returns.append(greedy_return(agent, experiment))
            r = np.array(returns)
            print(
                f"| {experiment.env_id} | {system.preset} | {experiment.trials} | {r.mean():.1f} | "
                f"[{r.min():.1f}, {r.max():.1f}] | {(r >= optimum - 1e-9).sum()}/{r.size} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
