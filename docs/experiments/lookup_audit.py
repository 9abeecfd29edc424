"""How often does a Q(s, a) lookup read a node of another action? (the Q(s, a) lookup reading)

Trains a system as run 1 of ``flfalcon reproduce minefield`` does (same seeds) with the chosen
``q_lookup`` reading, and checks every Q(s, a) lookup: the Q(s, a) of observe's step 1, every
row of the batched max_a' Q(s', a') and CertaintyQ's softmax, and estQ's read-back. A lookup
counts as "another action's" when the node that resonates is committed and its action template
does not hold a at 1. The single lookups (Q(s, a) of the action taken, and estQ's read-back)
and the batched ones (every action of s') are counted apart. With ``hybrid`` the other readings
are release 0.1's (uniform exploration), so the counts are release 0.1's.

    python docs/experiments/lookup_audit.py                       # td-falcon, hybrid, 500 trials
    python docs/experiments/lookup_audit.py fl-falcon-polarizedq hybrid 500
    python docs/experiments/lookup_audit.py td-falcon paper 500   # 0 by construction
"""

import sys

import gymnasium as gym
import numpy as np

import flfalcon
from flfalcon.agents.falcon import ACTION, STATE, FalconAgent
from flfalcon.art import UNCOMMITTED
from flfalcon.experiments.seeds import run_seeds


def audit(
    system: str, reading: str, trials: int, run: int = 1, seed: int = 2015, kernel: str = "auto"
) -> dict:
    """Train and count; returns the counts it prints. ``kernel`` is the agents' search_kernel.

    The lookups are worked out beside each ``observe`` call, on the network as that step
    finds it, by the searches the step makes: so they are counted whichever path runs the
    step (the compiled one by default, or ``search_kernel="numpy"``), and the run itself is
    left exactly as it would be.
    """
    seeds = run_seeds(seed, run)
    env = gym.make("flfalcon/Minefield-v0", layout="per_run")
    release_0_1 = {"exploration": "uniform"} if reading == "hybrid" else {}
    agent = flfalcon.make_agent(
        system, env, seed=seeds.agent_seed, q_lookup=reading, search_kernel=kernel, **release_0_1
    )
    assert isinstance(agent, FalconAgent)
    net = agent.network
    c = agent.config
    counts = {"single": 0, "single_other": 0, "batched": 0, "batched_other": 0}

    def state_of(obs):
        """|S| and the state overlap with every node, without touching the agent's caches."""
        x, state_norm = agent.encoder.encode_with_norm(obs)
        return state_norm, net.field_overlap(STATE, x)

    def other_action(nodes: np.ndarray, actions: np.ndarray) -> int:
        committed = nodes != UNCOMMITTED
        rows = net.field_rows(ACTION)
        holds = rows[actions[committed], nodes[committed]] == 1.0
        return int((~holds).sum())

    def single(obs, action):
        counts["single"] += 1
        if net.n_nodes:
            state_norm, overlap = state_of(obs)
            result = net.search_fields(
                (overlap, net.component(agent._action_row(action)), net.template_norms(2)),
                (state_norm, *agent._q_norms),
                agent._q_lookup_vigilances,
                np.array([0, 1]),
            )
            counts["single_other"] += other_action(np.array([result.node]), np.array([action]))

    def batch(obs):
        if net.n_nodes:
            state_norm, overlap = state_of(obs)
            nodes, _, _ = net.search_batch(
                (overlap, net.field_rows(ACTION), net.template_norms(2)),
                (state_norm, *agent._q_norms),
                agent._q_lookup_vigilances,
                np.array([0, 1]),
            )
            counts["batched"] += nodes.size
            counts["batched_other"] += other_action(nodes, np.arange(nodes.size))
        else:
            counts["batched"] += agent.n_actions

    observe = agent.observe

    def watched_observe(obs, action, reward, next_obs, terminated, truncated, info):
        index = int(action) - agent.action_start
        single(obs, index)  # Q(s, a), step 1
        if not terminated:
            batch(next_obs)  # max_a' Q(s', a')
        if c.q_estimate == "certainty":
            batch(obs)  # C(s, a)'s softmax over Q(s, ·)
        observe(obs, action, reward, next_obs, terminated, truncated, info)
        if agent._adaptive and c.adaptation_signal == "estimated":
            single(obs, index)  # estQ's read-back, after LEARN

    agent.observe = watched_observe
    agent.learn(env, trials, seed=seeds.env_seed)
    for kind in ("single", "batched"):
        total, other = counts[kind], counts[f"{kind}_other"]
        print(
            f"{system}, q_lookup={reading!r}, {trials} trials, {kind} lookups: {total}, "
            f"{other} read another action's node ({other / max(total, 1):.1%})"
        )
    return counts


if __name__ == "__main__":
    args = sys.argv[1:]
    audit(
        args[0] if args else "td-falcon",
        args[1] if len(args) > 1 else "hybrid",
        int(args[2]) if len(args) > 2 else 500,
    )
