"""Why TD-FALCON-RVA behaves almost like TD-FALCON on the minefield: how often does ρ³ matter?

First, from the stored runs of ``flfalcon reproduce minefield``, the first trial at which each
of the 20 runs of ``td-falcon-rva`` diverges from ``td-falcon`` (outcome, steps, return or code
population; the reward vigilance column differs by construction).

    python docs/experiments/diagnose_rva.py --divergence results/minefield

Then, for chosen runs, the first step where the two agents act differently, replayed in
lockstep:

    python docs/experiments/diagnose_rva.py --first-step 7,9,13,14

Second, the replay below.

Trains ``td-falcon-rva`` exactly as run k of ``flfalcon reproduce minefield`` does (same seeds),
and at every Direct Code Access step also asks what DCA would have chosen with the reward
vigilance at TD-FALCON's fixed 0.0. It prints, per 500 trials, the share of DCA steps where the
adapted ρ³ changed the chosen node, the mean adapted ρ³, and the share of exploited nodes whose
Q lies below it.

    python docs/experiments/diagnose_rva.py            # runs 1 and 2
    python docs/experiments/diagnose_rva.py 1,2,3

It then checks ρ³ in LEARN mode alone: ``td-falcon`` with a fixed LEARN ρ³ of 0, 0.5, 0.8 and
0.9 (run 1's seeds, 500 trials), and prints which training histories are identical to ρ³ = 0's.
"""

import csv
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import flfalcon
from flfalcon.agents.falcon import ACTION, STATE, FalconAgent
from flfalcon.experiments.seeds import run_seeds


def explores_next(agent: FalconAgent) -> bool:
    """Whether the agent's next ``act`` explores by ε, read from a copy of its generator: act
    draws this number first, so the agent's own stream is left as it is."""
    probe = np.random.Generator(type(agent.rng.bit_generator)())
    probe.bit_generator.state = agent.rng.bit_generator.state
    return probe.random() < agent.epsilon


def dca_node(agent: FalconAgent, obs, reward_vigilance: float) -> int:
    """The node Direct Code Access finds for ``obs`` under ``reward_vigilance``, on the network
    as it is, by the search act makes (without touching the agent's caches)."""
    net = agent.network
    c = agent.config
    x, state_norm = agent.encoder.encode_with_norm(obs)
    return net.search_fields(
        (net.field_overlap(STATE, x), net.template_norms(ACTION), net.component(agent._reward_row)),
        (state_norm, *agent._dca_norms),
        (c.state_vigilance, c.perform_action_vigilance, reward_vigilance),
        agent._dca_fields,
    ).node


def diagnose(
    run: int, trials: int = 2000, seed: int = 2015, block: int = 500, kernel: str = "auto"
) -> list[dict]:
    """Per ``block`` trials, the DCA steps and those the adapted ρ³ changed; returns them.

    Worked out beside each ``act`` call, on the network as that step finds it, so the counts
    hold whichever path runs the step (the compiled one by default; ``kernel`` is the agent's
    search_kernel).
    """
    seeds = run_seeds(seed, run)
    env = gym.make("flfalcon/Minefield-v0", layout="per_run")
    agent = flfalcon.make_agent("td-falcon-rva", env, seed=seeds.agent_seed, search_kernel=kernel)
    assert isinstance(agent, FalconAgent)
    counts = {"dca": 0, "changed": 0}
    vigilances = []
    act = agent.act

    def watched_act(obs, info=None):
        if agent.network.n_nodes and not explores_next(agent):  # act runs DCA
            node = dca_node(agent, obs, agent.perform_reward_vigilance)
            without = dca_node(agent, obs, 0.0)
            counts["dca"] += 1
            counts["changed"] += int(without != node)
            vigilances.append(agent.perform_reward_vigilance)
        return act(obs, info)

    agent.act = watched_act
    blocks = []
    for index in range(trials // block):
        counts.update(dca=0, changed=0)
        vigilances.clear()
        history = agent.learn(env, block, seed=seeds.env_seed if index == 0 else None)
        share = counts["changed"] / max(counts["dca"], 1)
        print(
            f"run {run} trials {block * index + 1}-{block * (index + 1)}: "
            f"DCA steps {counts['dca']}, changed by rho3 {counts['changed']} ({share:.2%}); "
            f"mean rho3 {np.mean(vigilances):.3f}; success {history.success_rate():.3f}"
        )
        blocks.append(dict(counts))
    return blocks


COMPARED = ("outcome", "steps", "episode_return", "code_population", "exploitation_rate")


def first_divergence(results: Path, a: str = "td-falcon", b: str = "td-falcon-rva") -> None:
    """Per run, the first trial where system ``b``'s CSV differs from ``a``'s."""
    diverged = []
    runs = sorted((results / "runs" / a).glob("run-*.csv"), key=lambda p: int(p.stem[4:]))
    for path in runs:
        rows_a = list(csv.DictReader(path.open()))
        rows_b = list(csv.DictReader((results / "runs" / b / path.name).open()))
        first = next(
            (
                int(ra["trial"])
                for ra, rb in zip(rows_a, rows_b, strict=True)
                if any(ra[c] != rb[c] for c in COMPARED)
            ),
            None,
        )
        diverged.append(first)
        print(f"{path.stem}: {'identical' if first is None else f'diverges at trial {first}'}")
    same = sum(d is None for d in diverged)
    print(f"{same} of {len(diverged)} runs identical over all trials")


def first_step_apart(run: int, seed: int = 2015, trials: int = 2000) -> None:
    """Replay td-falcon and td-falcon-rva of run ``run`` in lockstep, to their first different
    action: where it happens, RVA's PERFORM ρ³ then, and what each agent's DCA found."""
    seeds = run_seeds(seed, run)
    agents, envs, observations = [], [], []
    for name in ("td-falcon", "td-falcon-rva"):
        env = gym.make("flfalcon/Minefield-v0", layout="per_run")
        agents.append(flfalcon.make_agent(name, env, seed=seeds.agent_seed))
        envs.append(env)
        observations.append(env.reset(seed=seeds.env_seed))
    for trial in range(1, trials + 1):
        if trial > 1:
            observations = [env.reset() for env in envs]
        done, step = False, 0
        while not done:
            step += 1
            found = [
                a._direct_code_access(obs) for a, (obs, _) in zip(agents, observations, strict=True)
            ]
            rho3 = agents[1].perform_reward_vigilance
            actions = [
                a.act(obs, info) for a, (obs, info) in zip(agents, observations, strict=True)
            ]
            if actions[0] != actions[1]:
                print(
                    f"run {run}: first different action at trial {trial}, step {step}: "
                    f"RVA's PERFORM rho3 {rho3:.4f}; DCA node td-falcon {found[0]}, "
                    f"td-falcon-rva {found[1]} (-1: none)"
                )
                return
            results = []
            for agent, env, (obs, _), action in zip(
                agents, envs, observations, actions, strict=True
            ):
                next_obs, reward, terminated, truncated, next_info = env.step(action)
                agent.observe(obs, action, reward, next_obs, terminated, truncated, next_info)
                results.append((next_obs, next_info))
                done = terminated or truncated
            observations = results
        for agent in agents:
            agent.end_trial()
    print(f"run {run}: the same actions for {trials} trials")


def bireward_raises(
    run: int = 1, trials: int = 2000, seed: int = 2015, kernel: str = "auto"
) -> dict:
    """Under PolarizedQ, how often BiReward's upward branch (polarity 0) raises ρ³.

    ρ³ is read before and after each ``observe``, where PolarizedQ adapts it once, so the
    count holds whichever path runs the step; the polarity is the minefield's own
    (``info["polarity"]``). Returns the counts; ``kernel`` is the agent's search_kernel.
    """
    seeds = run_seeds(seed, run)
    env = gym.make("flfalcon/Minefield-v0", layout="per_run")
    agent = flfalcon.make_agent(
        "fl-falcon-polarizedq", env, seed=seeds.agent_seed, search_kernel=kernel
    )
    counts = {"bad": 0, "raised": 0, "good": 0}
    observe = agent.observe

    def watched_observe(obs, action, reward, next_obs, terminated, truncated, info):
        before = agent.reward_vigilance
        observe(obs, action, reward, next_obs, terminated, truncated, info)
        if info["polarity"] == 0:
            counts["bad"] += 1
            counts["raised"] += int(agent.reward_vigilance > before)
        else:
            counts["good"] += 1

    agent.observe = watched_observe
    history = agent.learn(env, trials, seed=seeds.env_seed)
    late = history.column("reward_vigilance")[-500:]
    print(
        f"fl-falcon-polarizedq run {run}: {counts['bad']} bad steps, rho3 raised in "
        f"{counts['raised']}; {counts['good']} good steps; rho3 over the last 500 trials "
        f"{late.min():.4f}-{late.max():.4f} (mean {late.mean():.4f})"
    )
    return counts


def learn_vigilance_check(run: int = 1, trials: int = 500, seed: int = 2015) -> None:
    seeds = run_seeds(seed, run)
    histories = {}
    for vigilance in (0.0, 0.5, 0.8, 0.9):
        env = gym.make("flfalcon/Minefield-v0", layout="per_run")
        agent = flfalcon.make_agent(
            "td-falcon", env, seed=seeds.agent_seed, learn_reward_vigilance=vigilance
        )
        history = agent.learn(env, trials, seed=seeds.env_seed)
        histories[vigilance] = [(r.outcome, r.steps, r.code_population) for r in history]
    for vigilance in (0.5, 0.8, 0.9):
        same = histories[vigilance] == histories[0.0]
        print(f"td-falcon, {trials} trials: LEARN rho3 {vigilance} identical to 0.0: {same}")


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--divergence":
        first_divergence(Path(sys.argv[2]))
        sys.exit()
    if len(sys.argv) > 2 and sys.argv[1] == "--first-step":
        for k in (int(v) for v in sys.argv[2].split(",")):
            first_step_apart(k)
        sys.exit()
    for k in (int(v) for v in (sys.argv[1] if len(sys.argv) > 1 else "1,2").split(",")):
        diagnose(k)
        bireward_raises(k)
    learn_vigilance_check()
