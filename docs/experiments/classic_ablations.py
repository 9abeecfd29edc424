"""Each generic default of issue 13 against its alternative, on CliffWalking-v1 and CartPole-v1.

    python docs/experiments/classic_ablations.py > docs/figures/classic_ablations.md

For each variant: the generic defaults (``flfalcon.agents.presets.GENERIC_DEFAULTS``, applied by
``make_agent``) with one parameter changed, 2 seeds (the machine is shared; docs/classic.md).
Reported: the mean return of the last 20 training trials, the mean return of the greedy policy
(``predict``) on 20 fresh episodes after training, and the final code population, each the
mean over seeds.
"""

from __future__ import annotations

import sys
import time
import warnings

import gymnasium as gym
import numpy as np

import flfalcon

SEEDS = (0, 1)
CLIFF = ("CliffWalking-v1", {"max_episode_steps": 200}, 100)
CARTPOLE = ("CartPole-v1", {}, 100)
FROZEN = ("FrozenLake-v1", {"is_slippery": False, "max_episode_steps": 100}, 300)

VARIANTS = [
    # (environment, preset, what is changed, overrides); the most telling first
    (CLIFF, "td-falcon", "generic defaults", {}),
    (CLIFF, "td-falcon", "terminal_values outcome (SPEC §2)", {"terminal_values": "outcome"}),
    (CLIFF, "td-falcon", "td_update bounded (eq. 2)", {"td_update": "bounded"}),
    (
        CLIFF,
        "td-falcon",
        "reward_field_update template (eq. 1)",
        {"reward_field_update": "template"},
    ),
    (CLIFF, "td-falcon", "initial_q 0.5 (Table I)", {"initial_q_rule": "fixed", "initial_q": 0.5}),
    (CLIFF, "td-falcon", "initial_q 1.0", {"initial_q_rule": "fixed", "initial_q": 1.0}),
    (FROZEN, "td-falcon", "generic defaults", {}),
    (FROZEN, "td-falcon", "initial_q 0.5 (Table I)", {"initial_q_rule": "fixed", "initial_q": 0.5}),
    (FROZEN, "td-falcon", "initial_q 1.0", {"initial_q_rule": "fixed", "initial_q": 1.0}),
    (FROZEN, "monte-carlo", "random", {}),
    (CLIFF, "q-learning", "Q-learning, its own settings", {}),
    (CLIFF, "monte-carlo", "random", {}),
    (CARTPOLE, "monte-carlo", "random", {}),
    (CLIFF, "fl-falcon-polarizedq", "generic defaults", {}),
    (
        CLIFF,
        "fl-falcon-polarizedq",
        "polarity_rule reward_increase (SPEC §2)",
        {"polarity_rule": "reward_increase"},
    ),
    (CARTPOLE, "td-falcon", "generic defaults", {}),
    (CARTPOLE, "td-falcon", "state_vigilance 0.85", {"state_vigilance": 0.85}),
    (CLIFF, "td-falcon", "discount 0.5 (Table I)", {"discount": 0.5}),
    (
        CLIFF,
        "td-falcon",
        "ε per trial, 0.0005 (Table I)",
        {"epsilon_schedule": "trials", "epsilon_decay": 0.0005},
    ),
    (CLIFF, "td-falcon", "action_selection q_values", {"action_selection": "q_values"}),
    (CLIFF, "td-falcon", "pruning off", {"pruning": False}),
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


def main() -> None:
    warnings.simplefilter("ignore", RuntimeWarning)  # running-bounds clipping notices
    print("| environment | system | variant | training return (last 20) | greedy return | nodes |")
    print("|---|---|---|---:|---:|---:|")
    for (env_id, kwargs, trials), preset, label, overrides in VARIANTS:
        rows = []
        started = time.perf_counter()
        for seed in SEEDS:
            env = gym.make(env_id, **kwargs)
            agent = flfalcon.make_agent(preset, env, seed=seed, **overrides)
            history = agent.learn(env, trials=trials, seed=1000 + seed)
            rows.append(
                (
                    history.column("episode_return")[-20:].mean(),
                    greedy_return(agent, env_id, kwargs),
                    agent.code_population,
                )
            )
        train, greedy, nodes = np.mean(rows, axis=0)
        print(
            f"| {env_id} ({trials} trials) | {preset} | {label} | {train:.1f} | {greedy:.1f} | "
            f"{nodes:.0f} |",
            flush=True,
        )
        print(f"{label}: {time.perf_counter() - started:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
