"""Tuned TD-FALCON on CartPole-v1 for 100,000 environment steps, evaluated greedily.

Each run trains ``make_agent("td-falcon", env, tuned=True)`` with
``learn(total_timesteps=100_000)`` on the report seeds (run k of experiment seed 2026, as the
runner derives them) and, every 10,000 steps, plays 10 greedy episodes on evaluation seeds of
its own (``flfalcon.experiments.greedy``). It prints one markdown row per run: the greedy mean
return at each evaluation, the best of them, the node count and the CPU seconds.

Usage: python docs/experiments/tuning/cartpole_floor.py [RUNS]
"""

from __future__ import annotations

import sys
import time

import gymnasium as gym

import flfalcon
from flfalcon.experiments.greedy import evaluate_greedy, evaluation_seed
from flfalcon.experiments.seeds import run_seeds

STEPS, EVERY, EPISODES, SEED = 100_000, 10_000, 10, 2026


class _Every:
    """A learn callback: after each trial, evaluate when another EVERY steps have passed."""

    def __init__(self, agent, eval_env, eval_seed):
        self.agent, self.env, self.seed = agent, eval_env, eval_seed
        self.steps, self.next, self.rows = 0, EVERY, []

    def __call__(self, record):
        self.steps += record.steps
        if self.steps >= self.next:
            self.next += EVERY
            row = evaluate_greedy(
                self.agent, self.env, EPISODES, self.seed, record.trial, self.steps
            )
            self.rows.append(row)


def main(runs: int) -> None:
    print("| run | greedy mean return every 10,000 steps | best | nodes | CPU s |")
    print("|---:|---|---:|---:|---:|")
    for k in range(1, runs + 1):
        seeds = run_seeds(SEED, k)
        env, eval_env = gym.make("CartPole-v1"), gym.make("CartPole-v1")
        agent = flfalcon.make_agent("td-falcon", env, seed=seeds.agent_seed, tuned=True)
        every = _Every(
            agent, eval_env, evaluation_seed(SEED, k, (seeds.env_seed, seeds.agent_seed), EPISODES)
        )
        started = time.process_time()
        agent.learn(env, total_timesteps=STEPS, callback=every, seed=seeds.env_seed)
        cpu = time.process_time() - started
        returns = [r["mean_return"] for r in every.rows]
        print(
            f"| {k} | {' '.join(f'{r:.0f}' for r in returns)} | {max(returns):.0f} | "
            f"{agent.code_population} | {cpu:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
