"""Each generic default (off the paper's domains) against its alternative, on four classic envs.

    python docs/experiments/classic_ablations.py > docs/figures/classic_ablations.md
    python docs/experiments/classic_ablations.py Taxi-v4 --skip fl-falcon-polarizedq  # a part

Arguments: environment ids (default: all four), and ``--skip PRESET`` to leave a preset's rows
out (FL-FALCON-PolarizedQ's Taxi runs take minutes each: it does not learn Taxi, so every trial
runs to the 200-step limit).

For each variant: the generic defaults (``flfalcon.agents.presets.GENERIC_DEFAULTS``, applied by
``make_agent`` off the paper's domains) with one parameter changed, on 3 seeds (0, 1, 2; the
suite's own seeds come from its experiment files' seed 2026 and are not these). Reported, as the
mean over seeds: the mean return of the last 10 % of the training trials, the mean return of the
greedy policy (``predict``) on 20 fresh episodes after training (seeds 10,000-10,019), the final
code population and the environment steps of training.
"""

from __future__ import annotations

import sys
import time
import warnings

import gymnasium as gym
import numpy as np

import flfalcon

SEEDS = (0, 1, 2)
ENVIRONMENTS = {
    "CliffWalking-v1": ({"max_episode_steps": 200}, 300),
    "Taxi-v4": ({}, 1000),
    "FrozenLake-v1": ({"map_name": "4x4", "is_slippery": True}, 2000),
    "CartPole-v1": ({}, 200),
}
TD = "td-falcon"
FL = "fl-falcon-polarizedq"
VARIANTS = [
    # (preset, what is changed, overrides)
    (TD, "generic defaults", {}),
    (TD, "discount 0.5 (Table I)", {"discount": 0.5}),
    (TD, "discount 0.99", {"discount": 0.99}),
    (TD, "α 0.1 (Table I)", {"td_learning_rate": 0.1}),
    (TD, "ε 0.0005 per trial (Table I)", {"epsilon_schedule": "trials", "epsilon_decay": 0.0005}),
    (TD, "terminal value: outcome 1/0 (the 2008 simulator)", {"terminal_values": "outcome"}),
    (TD, "td_update bounded (eq. 2)", {"td_update": "bounded"}),
    (TD, "reward field learned by eq. (1)", {"reward_field_update": "template"}),
    (TD, "initial Q 0.5 (Table I)", {"initial_q_rule": "fixed", "initial_q": 0.5}),
    (TD, "Direct Code Access (Algorithm 2)", {"action_selection": "direct_code_access"}),
    (TD, "pruning on (Table I)", {"pruning": True}),
    (TD, "uniform exploration", {"exploration": "uniform"}),
    (TD, "state vigilance 0.85", {"state_vigilance": 0.85}),
    (TD, "state vigilance 0.99", {"state_vigilance": 0.99}),
    (FL, "generic defaults", {}),
    (FL, "polarity: reward rise (our choice)", {"polarity_rule": "reward_increase"}),
    (FL, "no QPolar (q_estimate bounded)", {"q_estimate": "bounded"}),
    ("q-learning", "its generic defaults", {}),
    ("monte-carlo", "random", {}),
]


def greedy_return(agent, env_id, kwargs, episodes=20, seed=10_000) -> float:
    env = gym.make(env_id, **kwargs)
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


def main(arguments: list[str]) -> None:
    skip = {arguments[i + 1] for i, a in enumerate(arguments) if a == "--skip"}
    names = [
        a
        for i, a in enumerate(arguments)
        if a != "--skip" and (i == 0 or arguments[i - 1] != "--skip")
    ]
    warnings.simplefilter("ignore", RuntimeWarning)  # running-bounds clipping notices
    print("| environment | system | variant | training return (last 10 %) | greedy return "
          "| nodes | steps | seconds |")  # fmt: skip
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for env_id in names or ENVIRONMENTS:
        kwargs, trials = ENVIRONMENTS[env_id]
        discrete = isinstance(gym.make(env_id, **kwargs).observation_space, gym.spaces.Discrete)
        for preset, label, overrides in VARIANTS:
            if preset in skip or (preset == "q-learning" and not discrete):
                continue
            rows = []
            started = time.perf_counter()
            for seed in SEEDS:
                env = gym.make(env_id, **kwargs)
                agent = flfalcon.make_agent(preset, env, seed=seed, **overrides)
                history = agent.learn(env, trials=trials, seed=1000 + seed)
                tail = max(trials // 10, 1)
                rows.append(
                    (
                        history.column("episode_return")[-tail:].mean(),
                        greedy_return(agent, env_id, kwargs),
                        agent.code_population,
                        history.column("steps").sum(),
                    )
                )
            train, greedy, nodes, steps = np.mean(rows, axis=0)
            seconds = (time.perf_counter() - started) / len(SEEDS)
            print(
                f"| {env_id} ({trials} trials) | {preset} | {label} | {train:.2f} | {greedy:.2f} "
                f"| {nodes:.0f} | {steps:.0f} | {seconds:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main(sys.argv[1:])
