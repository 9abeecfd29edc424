"""What knowledge-based exploration leaves out (the exploration reading).

Trains a system as run 1 of ``flfalcon reproduce minefield`` does (same seeds) and, at every
exploration step, counts the valid actions and those knowledge-based exploration keeps (Q(s, a)
not below the initial Q). At the end it prints the share of committed nodes whose Q lies below
the initial Q.

    python docs/experiments/exploration_audit.py td-falcon 500
    python docs/experiments/exploration_audit.py fl-falcon-polarizedq 500
"""

import sys

import gymnasium as gym
import numpy as np

import flfalcon
from flfalcon.agents.falcon import FalconAgent
from flfalcon.experiments.seeds import run_seeds


def audit(system: str, trials: int, run: int = 1, seed: int = 2015) -> None:
    seeds = run_seeds(seed, run)
    env = gym.make("flfalcon/Minefield-v0", layout="per_run")
    agent = flfalcon.make_agent(system, env, seed=seeds.agent_seed)
    assert isinstance(agent, FalconAgent) and agent.config.exploration == "knowledge_based"
    counts = {"steps": 0, "valid": 0, "kept": 0}
    original = agent._explore

    def watched(obs, mask):
        _, state_norm, overlap = agent._state(obs)
        kept = mask & (agent._q_all(overlap, state_norm) >= agent.config.initial_q)
        counts["steps"] += 1
        counts["valid"] += int(mask.sum())
        counts["kept"] += int(kept.sum()) if kept.any() else int(mask.sum())
        return original(obs, mask)

    agent._explore = watched
    agent.learn(env, trials, seed=seeds.env_seed)
    q = agent.network.templates()[:, agent._reward_row]
    print(
        f"{system}, {trials} trials: {counts['steps']} exploration steps, "
        f"{counts['valid'] / counts['steps']:.2f} valid actions a step, "
        f"{counts['kept'] / counts['steps']:.2f} kept; {np.mean(q < agent.config.initial_q):.1%} "
        f"of {q.size} nodes have Q below {agent.config.initial_q}"
    )


if __name__ == "__main__":
    audit(
        sys.argv[1] if len(sys.argv) > 1 else "td-falcon",
        int(sys.argv[2]) if len(sys.argv) > 2 else 500,
    )
