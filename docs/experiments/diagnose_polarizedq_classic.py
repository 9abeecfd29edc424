"""Why FL-FALCON-PolarizedQ's greedy policy does not find CliffWalking's optimum.

    python docs/experiments/diagnose_polarizedq_classic.py \
        > docs/figures/classic_polarizedq_diagnosis.md

Trains ``fl-falcon-polarizedq`` and ``td-falcon`` on the generic defaults (CliffWalking-v1,
200-step cap, 300 trials, seeds 0 and 1, as ``classic_ablations.py``), then reads the networks:
how many distinct Q values the nodes hold, how many (state, action) pairs have more than one
node, and where the greedy policy goes from the start state (the first 20 states it visits,
and whether it reaches the goal within 200 steps). A second table takes FL-FALCON-PolarizedQ's
enhancements away one at a time: QPolar (4) (``q_estimate = "bounded"``) and BiReward
(``reward_vigilance_adaptation = "none"``); its BiLearn (7) stays, and the generic defaults' reward
field rule (``"assign"``) sets the reward field after it.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np

import flfalcon

SEEDS = (0, 1)


def main() -> None:
    warnings.simplefilter("ignore", RuntimeWarning)
    print(
        "| system | seed | nodes | distinct Q values (3 decimals) | Q values held by most "
        "nodes | (state, action) pairs with 2+ nodes | greedy return | greedy path (first 20 "
        "states) |"
    )
    print("|---|---:|---:|---:|---|---:|---:|---|")
    for preset in ("fl-falcon-polarizedq", "td-falcon"):
        for seed in SEEDS:
            env = gym.make("CliffWalking-v1", max_episode_steps=200)
            agent = flfalcon.make_agent(preset, env, seed=seed)
            agent.learn(env, trials=300, seed=1000 + seed)
            templates = agent.network.templates()
            size, n_actions = agent.encoder.size, agent.n_actions
            q = np.round(templates[:, size + n_actions], 3)
            values, counts = np.unique(q, return_counts=True)
            common = ", ".join(f"{v:.3f} ({c})" for v, c in sorted(
                zip(values, counts, strict=True), key=lambda p: -p[1])[:3])  # fmt: skip
            pairs = {}
            for row in templates:
                key = (int(np.argmax(row[:size])), int(np.argmax(row[size : size + n_actions])))
                pairs[key] = pairs.get(key, 0) + 1
            duplicated = sum(1 for c in pairs.values() if c > 1)
            obs, info = env.reset(seed=10_000)
            path, total, done = [int(obs)], 0.0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(agent.predict(obs, info))
                total += reward
                done = terminated or truncated
                path.append(int(obs))
            print(
                f"| {preset} | {seed} | {agent.code_population} | {values.size} | {common} | "
                f"{duplicated} of {len(pairs)} | {total:.0f} | {' '.join(map(str, path[:20]))} |",
                flush=True,
            )


ENHANCEMENTS = [
    ("PolarizedQ as it is: QPolar and BiReward", {}),
    ("without BiReward", {"reward_vigilance_adaptation": "none"}),
    ("without QPolar", {"q_estimate": "bounded"}),
    ("without either", {"q_estimate": "bounded", "reward_vigilance_adaptation": "none"}),
]


def enhancements() -> None:
    print()
    print("| fl-falcon-polarizedq | greedy return (seeds 0, 1) | nodes (seeds 0, 1) |")
    print("|---|---|---|")
    for label, overrides in ENHANCEMENTS:
        returns, nodes = [], []
        for seed in SEEDS:
            env = gym.make("CliffWalking-v1", max_episode_steps=200)
            agent = flfalcon.make_agent("fl-falcon-polarizedq", env, seed=seed, **overrides)
            agent.learn(env, trials=300, seed=1000 + seed)
            obs, info = env.reset(seed=10_000)
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(agent.predict(obs, info))
                total += reward
                done = terminated or truncated
            returns.append(f"{total:.0f}")
            nodes.append(str(agent.code_population))
        print(f"| {label} | {', '.join(returns)} | {', '.join(nodes)} |", flush=True)


if __name__ == "__main__":
    main()
    enhancements()
