"""Time one full FL-FALCON agent step on Minefield, against artlib 0.1.12's TD_FALCON.

Run from the repository root::

    python benchmarks/bench_agent.py                    # N = 300, 1,000, 10,000
    python benchmarks/bench_agent.py --sizes 100,1000 --reps 100
    python benchmarks/bench_agent.py --skip-artlib      # flfalcon only
    python benchmarks/bench_agent.py --sizes 300,1000,10000 --skip-artlib --breakdown

artlib is an optional dependency: ``pip install ".[bench]"`` installs ``artlib==0.1.12``.

What is timed
-------------
One agent step, as ``Agent.run_trial`` makes it, minus the environment:
``agent.act(obs, info)`` followed by ``agent.observe(obs, a, r, next_obs, False, False,
next_info)``. That is Direct Code Access for the action (one resonance search), Q(s, a) (one
search), Q(s', a') for all 5 actions of the next state (one batched search of 5 rows over one
fresh pass of the state templates), the bounded TD update with QPolar and BiReward, and LEARN
(one search, then template learning or a new node). The agent is
``make_agent("fl-falcon-polarizedq", gym.make("flfalcon/Minefield-v0"))``, in three builds
that must all take the same steps:

* ``compiled``: ``search_kernel="numba"``, the default when numba is installed: ``act``'s Direct
  Code Access and all of ``observe`` run as one compiled call each
  (:mod:`flfalcon.agents.falcon_step`);
* ``search``: the previous implementation, kept as the reference: compiled searches, but the
  step's bookkeeping, value rules and LEARN in Python (the same agent with its compiled step
  switched off, ``agent._compiled = False``);
* ``numpy``: ``search_kernel="numpy"``, the numpy reference path.

Fields are 18 (5 sonars complement coded + a one-hot bearing of 8), 5 (one-hot action) and 2
(reward (Q, 1 - Q)).

The agent (seeded, built once per N and kernel, outside every timed region)
--------------------------------------------------------------------------
* Adaptive state as training leaves it: one agent is trained for ``--warmup-trials`` trials
  (default 300) first; its adapted reward vigilance ρ^3 (about 0.7; it starts at 1.0, where
  Direct Code Access never resonates because DCA's reward match is the node's Q <= 0.95) and
  its QPolar values are copied into every benchmark agent. ε is set to 0 (``agent._epsilon``)
  so that ``act`` always takes the Direct Code Access path instead of exploring.
* N committed nodes, preloaded with ``agent.network.commit([state, action, reward])``. Their
  states are distinct real Minefield observations, encoded by the agent's own encoder (sonar
  readings 1/d complement coded, one-hot bearing), collected by random valid moves over many
  seeded minefield layouts. Each state gets 1 to 3 nodes with distinct one-hot actions, as a
  trained network has several nodes per state; each node's Q is polarized as training makes it:
  U[0.75, 0.95] or U[0.10, 0.25], half each.
* The timed transitions are real, non-terminal Minefield transitions ``(obs, info, r,
  next_obs, next_info)`` of the first layout, whose states are among the nodes (all of them for
  N >= 1,000, some for N = 100). They are replayed in turn; ``observe`` gets the action ``act``
  chose with the recorded reward and next observation (the cost does not depend on which
  action the environment was stepped with).
* The network is restored after every step, outside the timed region. ``observe`` learns into a
  node, or commits one when nothing resonates (the network grows by at most one per step), so
  the saved arrays are put back with ``network.set_state`` together with ρ^3, the QPolar values
  and the previous reward. The agent's per-observation overlap cache is then emptied and primed
  with ``agent.q_values(obs)``: in a running agent the previous step's ``observe`` has just
  computed (and patched) the overlap of ``obs``, its then next state, so only ``next_obs`` costs
  a fresh pass, and the priming also pages in the arrays ``set_state`` freshly allocated. The
  compiled build's previous ``observe`` has also run Direct Code Access on ``obs`` for this
  ``act`` (the timed ``observe`` runs it on ``next_obs`` in turn), so the priming does that too. The
  capacity stays above N + 1, so no step pays for the array doubling.

The floor
---------
The least work any exact search over N nodes must do is to read every template weight once: one
bare numpy pass ``np.minimum(W, x[:, None], out=buf)`` over the agent's own (25, N) feature-major
template block, followed by the per-field sums of ``buf`` (``np.add.reduce`` into preallocated
rows). It is timed interleaved with the steps (one floor pass before every step of each
kernel), so both see the same machine load and cache state, and the step is reported as a
multiple of it. The "hot floor" is the same pass repeated back to back after the steps (its
data stay in cache): the stricter floor, reported beside it.

``--breakdown`` also times each part of a step alone, on the state a step starts from: the
DCA search, the next state's overlap pass (18 x N), the Q(s, a) search, the 5-row Q(s', a')
search and the LEARN search, called as ``observe`` calls them. "rest of act" and "rest of
observe" are the step's time minus those parts (bookkeeping, the TD, QPolar and BiReward rules,
template learning or commitment, the overlap-cache patch); as differences of separately timed
calls they can come out slightly negative when a part costs nearly all of its step.

artlib's closest equivalent
---------------------------
``artlib.reinforcement.FALCON.TD_FALCON`` (SARSA over an ``artlib.FusionART`` of three
``FuzzyART`` modules): ``a2 = get_action(s2, action_space=one_hots)`` (for each of the 5
actions, ``FusionART.predict`` with the reward channel skipped: the argmax node of the choice
over state and action, and its reward centre, then the best action) followed by
``partial_fit([s, s2], [a, a2], [r, r2])`` (``get_rewards`` = two more predicts for Q(s, a) and
Q(s', a'), the SARSA update Q + α (r + λ Q' - Q) clipped to [0, 1], then ``step_fit`` on
(s, a, Q)). Both steps thus pick an action from a 5-action lookup, look up Q(s, a) and a
next-state value, apply a TD update and learn: 8 passes over the nodes in artlib, 8 search rows
in ours. The set-up, all outside the timing:

* ``FuzzyART(rho, alpha=0.1, beta)`` per field with ρ = (0.95, 1.0, our adapted ρ^3),
  β = (1, 1, 0.5) as the preset's learning rates, ``gamma_values = [1/3] * 3``,
  ``channel_dims = [18, 5, 2]``, ``td_alpha = 0.1`` (our α) and ``td_lambda = 0.5`` (our γ).
* The same N nodes, preloaded by assigning ``FusionART.W`` (building them with ``partial_fit``
  is O(N^2) per node), with each module's ``weight_sample_counter_``, ``dim_``, ``d_min_`` =
  0 and ``d_max_`` = 1, and ``is_fitted_`` / ``labels_`` on the FusionART.
* ``dim_original`` = |x^k| (6, 1, 1), so artlib's match |x ∧ w| / ``dim_original`` equals ours.
* FuzzyART's input check requires complement coding, which neither our state (the one-hot
  bearing is not complemented) nor the 5-value action field has, and ``get_action`` would
  normalise and complement-code the action space. The script therefore replaces each module's
  ``validate_data`` with a no-op and the action module's ``prepare_data`` with the identity, on
  the instances. This only removes work from artlib's side.
* After every call the modules' weight lists, sample counters and ``labels_`` are put back, so
  artlib also runs at exactly N nodes.
* What differs: artlib's lookups are winner-take-all (no vigilance, no resonance search), ours
  are resonance searches with match tracking; artlib learns with MT+ and ε = 0 (its default),
  ours with state-only match tracking and ψ = 0.001; artlib's value rule is SARSA, ours bounded
  Q-learning with QPolar and BiReward, and we also reinforce confidence and keep the overlap
  cache. artlib's ``FusionART.W`` is a property that rebuilds the list of all N composite
  weights on every read and ``step_fit`` reads it once per node it tries, so its LEARN is
  O(N x nodes tried).

Checks (outside the timing): the numba and numpy agents take the same actions and end every
step with the same network size; artlib's choice over state and action and its per-field match
equal ours for every node (1e-9), and its Q(s, a) lookup returns our argmax node. The script
prints how many DCA searches resonated and how many LEARNs committed a node.

The builds' turns
-----------------
The builds take turns every ``--block`` replayed steps (default 16): each build replays 16
transitions, one after the other, then the next build does, and so on, so all of them see the
same machine load, and a build's steps follow each other as they do in training. With
``--block`` 1 every step comes right after the other two builds' steps, whose data (above all
the numpy build's temporaries, some hundreds of kB a step) have pushed its own out of the
caches. ``benchmarks/bench_replay_cache.py`` shows it: the compiled step at N = 300 took 28 µs
replayed alone, 31 µs after 0.5 ms of pure-Python work before each step, 66 µs after a 4 MB
numpy sweep, 50 µs after the other two builds' steps, and 31 µs with turns every 16 steps
(session 6). Training never runs a step on such a cache, so the headline row uses blocks;
N = 300 is also timed with turns every step, and that row is printed too.

In training (``--training-trials``, default 2,000): one agent of each build trains on the
minefield, the builds taking turns trial by trial, every step timed with the network's size.
The rows read the steps taken while the network held 270-330 nodes and the steps of the last
``--timed-trials`` trials.

Timing
------
``time.perf_counter`` around each step, garbage collection off during it (as ``timeit``
does), the median and minimum over the repetitions reported in µs. flfalcon: ``--reps``
repetitions (default 200) after 20 warm-ups (which also load the compiled kernels). artlib: one
warm-up, then up to ``--artlib-reps`` (default 20) while the calls fit in ``--artlib-budget``
seconds (default 30) per N.

Targets (issue 17; each with the floor and the goal of the issue): the compiled step at N = 300
(floor <= 40 µs, goal <= 15 µs; absolute, so read it beside the ``search`` and ``numpy`` rows
measured in the same run; replayed in blocks, replayed with turns every step, and in training
at N = 270-330); against artlib at N = 1,000 by medians (>= 500x, goal >= 1,000x);
against the interleaved floor at N = 10,000 (<= 3x, goal <= 2x). Also issue 8's: cost linear in
N (N = 10,000 at most 15x N = 1,000). The machine is shared, so absolute times are noise; the
ratios against the rows and floors measured in the same run are what count. The script always
exits 0; it is a report.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import flfalcon
from _common import fmt_us, load_average, parse_sizes, print_end, time_steps
from flfalcon.art import UNCOMMITTED, norm

PRESET = "fl-falcon-polarizedq"
ENV_ID = "flfalcon/Minefield-v0"
KERNELS = ("compiled", "search", "numpy")
# The agent's search_kernel for each build.
SEARCH_KERNEL = {"compiled": "numba", "search": "numba", "numpy": "numpy"}
N_ACTIONS = 5
FIELD_SIZES = (18, 5, 2)
STATE_NORM = 6.0  # 5 complement-coded sonars + one bearing bit
OUR_WARMUP = 20
N_TRANSITIONS = 64
ALL_FIELDS = np.arange(len(FIELD_SIZES))
ARTLIB_VERSION = "0.1.12"


# ---------------------------------------------------------------------------- workload


@dataclass
class Transition:
    obs: np.ndarray
    info: dict
    action: int
    reward: float
    next_obs: np.ndarray
    next_info: dict


@dataclass
class Workload:
    states: np.ndarray  # (M, 18) distinct encoded observations
    transitions: list[Transition]
    reward_vigilance: float = 1.0
    qpolar: object = None
    nodes: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)


def collect(n_states: int, seed: int) -> Workload:
    """Distinct real observations by random valid moves over seeded layouts, and transitions."""
    env = gym.make(ENV_ID)
    encoder = flfalcon.make_agent(PRESET, env, seed=seed).encoder
    rng = np.random.default_rng(seed)
    seen: dict[bytes, np.ndarray] = {}
    transitions: list[Transition] = []
    layout = 0
    while len(seen) < n_states:
        obs, info = env.reset(seed=seed * 100_003 + layout)  # a new layout
        for trial in range(40):
            if trial:
                obs, info = env.reset()
            done = False
            while not done:
                x = encoder.encode(obs)
                seen.setdefault(x.tobytes(), x)
                valid = np.flatnonzero(info["action_mask"])
                action = int(valid[rng.integers(valid.size)]) if valid.size else 0
                next_obs, reward, terminated, truncated, next_info = env.step(action)
                if layout == 0 and not terminated and len(transitions) < N_TRANSITIONS:
                    transitions.append(
                        Transition(obs, info, action, float(reward), next_obs, next_info)
                    )
                done = terminated or truncated
                obs, info = next_obs, next_info
        layout += 1
    env.close()
    return Workload(np.array(list(seen.values())[:n_states]), transitions)


def make_nodes(workload: Workload, n: int, seed: int):
    """N nodes: 1-3 distinct actions per state, in state order, with a polarized Q."""
    if n in workload.nodes:
        return workload.nodes[n]
    rng = np.random.default_rng(seed + 1)
    states, actions, rewards = [], [], []
    for state in workload.states:
        for a in rng.permutation(N_ACTIONS)[: rng.integers(1, 4)]:
            if len(states) == n:
                break
            q = rng.uniform(0.75, 0.95) if rng.random() < 0.5 else rng.uniform(0.10, 0.25)
            states.append(state)
            actions.append(np.eye(N_ACTIONS)[a])
            rewards.append(np.array([q, 1.0 - q]))
        if len(states) == n:
            break
    if len(states) < n:
        raise AssertionError(f"only {len(states)} nodes from {len(workload.states)} states")
    workload.nodes[n] = (np.array(states), np.array(actions), np.array(rewards))
    return workload.nodes[n]


def warm_up_adaptive_state(workload: Workload, trials: int, seed: int) -> None:
    """Train one agent so that ρ^3 and QPolar hold the values training gives them."""
    env = gym.make(ENV_ID)
    agent = flfalcon.make_agent(PRESET, env, seed=seed)
    agent.learn(env, trials, seed=seed)
    env.close()
    workload.reward_vigilance = agent.reward_vigilance
    workload.qpolar = agent.qpolar


# ---------------------------------------------------------------------------- flfalcon


class AgentBench:
    """One agent with N nodes, and what it takes to put it back after a step."""

    def __init__(self, workload: Workload, n: int, kernel: str, seed: int) -> None:
        env = gym.make(ENV_ID)
        search_kernel = SEARCH_KERNEL[kernel]
        self.agent = flfalcon.make_agent(PRESET, env, seed=seed, search_kernel=search_kernel)
        env.close()
        if self.agent.network.kernel != search_kernel:
            raise AssertionError(f"asked for kernel {kernel}, got {self.agent.network.kernel}")
        if kernel == "search":
            self.agent._compiled = False  # the previous implementation: Python step
        if self.agent._compiled != (kernel == "compiled"):
            raise AssertionError(f"{kernel}: the compiled step is {self.agent._compiled}")
        states, actions, rewards = make_nodes(workload, n, seed)
        for s, a, r in zip(states, actions, rewards, strict=True):
            self.agent.network.commit([s, a, r])
        self.workload = workload
        self.n = n
        self.saved = self.agent.network.get_state()
        if self.agent.network.capacity <= n:
            raise AssertionError("capacity must exceed N so that no step grows the arrays")
        self.buffers = (np.empty((sum(FIELD_SIZES), n)), [np.empty(n) for _ in FIELD_SIZES])
        self.restore(workload.transitions[0])

    def restore(self, next_transition: Transition) -> None:
        agent = self.agent
        agent.network.set_state(**self.saved)
        agent._reward_vigilance = self.workload.reward_vigilance
        agent.qpolar = self.workload.qpolar
        agent._previous_reward = None
        agent._epsilon = 0.0  # act() always takes Direct Code Access
        agent._cache.clear()
        if agent._compiled:
            agent._buffers.clear()
        agent.q_values(next_transition.obs)  # what the previous step's observe() left cached
        if agent._compiled and agent._dca_next:  # and the DCA it ran on its s' for this act
            agent._dca_result(agent._buffered_state(next_transition.obs))

    def step(self, t: Transition):
        agent = self.agent
        gc.disable()
        start = time.perf_counter()
        action = agent.act(t.obs, t.info)
        agent.observe(t.obs, action, t.reward, t.next_obs, False, False, t.next_info)
        stop = time.perf_counter()
        gc.enable()
        return action, stop - start

    def floor(self, x: np.ndarray) -> float:
        """One bare pass: np.minimum over the (25, N) templates, then per-field sums."""
        weights = self.agent.network.templates().T  # the agent's feature-major (25, N) block
        block, sums = self.buffers
        gc.disable()
        start = time.perf_counter()
        np.minimum(weights, x[:, None], out=block)
        row = 0
        for size, out in zip(FIELD_SIZES, sums, strict=True):
            np.add.reduce(block[row : row + size], axis=0, out=out)
            row += size
        stop = time.perf_counter()
        gc.enable()
        return stop - start


@dataclass
class Timings:
    steps: list[float] = field(default_factory=list)
    floors: list[float] = field(default_factory=list)
    hot_floors: list[float] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    sizes_after: list[int] = field(default_factory=list)
    resonated: int = 0
    committed: int = 0


def floor_input(bench: AgentBench, t: Transition) -> np.ndarray:
    """The 25 values of a Direct Code Access input: S, A = all ones, R = (1, 0)."""
    return np.concatenate((bench.agent.encoder.encode(t.obs), np.ones(N_ACTIONS), [1.0, 0.0]))


def time_ours(benches: dict[str, AgentBench], reps: int, block: int) -> dict[str, Timings]:
    """Steps of every kernel's agent, ``block`` at a time in turn, each after one floor pass.

    The builds take turns every ``block`` steps, so they see the same machine load; within a
    block one build's steps follow each other, as a training run's do. With ``block`` = 1 each
    step follows the other builds' steps, whose data (the numpy build's temporaries above all)
    have pushed its own out of the caches (see the module docstring). Then the hot floors.
    """
    out = {kernel: Timings() for kernel in benches}
    first = next(iter(benches.values()))
    transitions = first.workload.transitions
    total = OUR_WARMUP + reps
    for begin in range(0, total, block):
        for kernel, bench in benches.items():
            for i in range(begin, min(begin + block, total)):
                t = transitions[i % len(transitions)]
                net = bench.agent.network
                floor = bench.floor(floor_input(first, t))
                dca = bench.agent._direct_code_access(t.obs)  # untimed: does DCA resonate?
                action, seconds = bench.step(t)
                size_after = net.n_nodes
                bench.restore(transitions[(i + 1) % len(transitions)])
                if size_after not in (bench.n, bench.n + 1):
                    raise AssertionError(f"{kernel}: a step left {size_after} nodes from {bench.n}")
                if i >= OUR_WARMUP:
                    r = out[kernel]
                    r.steps.append(seconds)
                    r.floors.append(floor)
                    r.actions.append(action)
                    r.sizes_after.append(size_after)
                    r.resonated += dca != UNCOMMITTED
                    r.committed += size_after == bench.n + 1
    for kernel, bench in benches.items():
        if bench.agent.network.n_nodes != bench.n:
            raise AssertionError(f"{kernel}: the network was not restored to N nodes")
        x = floor_input(bench, transitions[0])
        out[kernel].hot_floors = [bench.floor(x) for _ in range(OUR_WARMUP + reps)][OUR_WARMUP:]
    return out


PARTS = (
    "step (act + observe)",
    "act",
    "  DCA search",
    "  rest of act",
    "observe",
    "  next-state overlap (18 x N)",
    "  Q(s, a) search",
    "  Q(s', a') search, 5 rows",
    "  LEARN search",
    "  rest of observe",
)


def timed(function, *args):
    gc.disable()
    start = time.perf_counter()
    value = function(*args)
    stop = time.perf_counter()
    gc.enable()
    return value, stop - start


def breakdown(bench: AgentBench, reps: int) -> dict[str, float]:
    """Median µs of each part of a step, each part timed alone on the state a step starts from.

    The parts are the agent's own lookups (read-only), called as ``observe`` calls them; the
    "rest" rows are the step's time minus its timed parts: bookkeeping, the TD and QPolar
    rules, template learning or commitment, and patching the overlap cache.
    """
    agent, net = bench.agent, bench.agent.network
    config = agent.config
    transitions = bench.workload.transitions
    times: dict[str, list[float]] = {part: [] for part in PARTS}
    reward_row = sum(FIELD_SIZES[:2])
    compiled = agent._compiled
    for i in range(OUR_WARMUP + reps):
        t = transitions[i % len(transitions)]
        bench.restore(t)
        record = {}
        if compiled:  # one call each: there are no parts to time
            action, record["act"] = timed(agent.act, t.obs, t.info)
            _, record["observe"] = timed(
                agent.observe, t.obs, action, t.reward, t.next_obs, False, False, t.next_info
            )
            record["step (act + observe)"] = record["act"] + record["observe"]
            if i >= OUR_WARMUP:
                for part in PARTS[:2] + PARTS[4:5]:
                    times[part].append(record[part])
            continue
        _, record["  DCA search"] = timed(agent._direct_code_access, t.obs)
        x, state_norm, overlap = agent._state(t.obs)
        x_next = agent.encoder.encode(t.next_obs)
        next_norm = float(norm(x_next))
        next_overlap, seconds = timed(net.field_overlap, 0, x_next)
        record["  next-state overlap (18 x N)"] = seconds
        q, record["  Q(s, a) search"] = timed(agent._q_lookup, overlap, state_norm, t.action)
        _, seconds = timed(agent._q_all, next_overlap, next_norm)
        record["  Q(s', a') search, 5 rows"] = seconds
        inputs = np.concatenate((x, np.eye(N_ACTIONS)[t.action], [q, 1.0 - q]))
        reward_overlap = np.minimum(net.component(reward_row), q)
        reward_overlap += np.minimum(net.component(reward_row + 1), 1.0 - q)
        learn_overlaps = (overlap, net.component(FIELD_SIZES[0] + t.action), reward_overlap)
        vigilances = (config.state_vigilance, config.learn_action_vigilance, agent.reward_vigilance)
        _, record["  LEARN search"] = timed(
            net.search_fields, learn_overlaps, net.input_norms(inputs), vigilances, ALL_FIELDS
        )
        action, record["act"] = timed(agent.act, t.obs, t.info)
        _, record["observe"] = timed(
            agent.observe, t.obs, action, t.reward, t.next_obs, False, False, t.next_info
        )
        record["step (act + observe)"] = record["act"] + record["observe"]
        record["  rest of act"] = record["act"] - record["  DCA search"]
        record["  rest of observe"] = record["observe"] - sum(record[p] for p in PARTS[5:9])
        if i >= OUR_WARMUP:
            for part in PARTS:
                times[part].append(record[part])
    bench.restore(transitions[0])
    return {part: statistics.median(values) if values else None for part, values in times.items()}


@dataclass
class Training:
    """One build's timed training run."""

    steps: list[float]  # seconds of every step (act + observe) of the run
    nodes: list[int]  # the network's size as each step's observe began
    timed_from: int  # the first step of the last ``timed_trials`` trials
    nodes_at_end: int


def time_in_training(kernels, trials: int, timed_trials: int, seed: int) -> dict[str, Training]:
    """µs per step (act + observe) of each build in real training, every step of the run.

    One agent of each build is trained on the minefield for ``trials`` trials (seed ``seed``),
    the builds taking turns trial by trial, so they see the same machine load and, being
    bit-identical, take the very same steps (checked). Every act and observe is timed,
    garbage collection off, with the network's size at each step. Two rows read it: the steps
    taken while the network held 270-330 nodes (the N = 300 of the replayed steps) and the
    steps of the last ``timed_trials`` trials. Unlike the replayed steps above, the state is
    the one training leaves: the ε of the run, the learned Q values, and the nodes committed
    at the rate training commits them; nothing is restored between steps.
    """
    agents, envs, runs = {}, {}, {}
    for kernel in kernels:
        env = gym.make(ENV_ID)
        agent = flfalcon.make_agent(PRESET, env, seed=seed, search_kernel=SEARCH_KERNEL[kernel])
        if kernel == "search":
            agent._compiled = False
        nodes: list[int] = []
        agents[kernel], envs[kernel] = agent, env
        runs[kernel] = Training(time_steps(agent, nodes), nodes, 0, 0)
    records = {kernel: [] for kernel in kernels}
    for trial in range(trials):
        for kernel in kernels:
            if trial == trials - timed_trials:
                runs[kernel].timed_from = len(runs[kernel].steps)
            gc.disable()
            record = agents[kernel].run_trial(
                envs[kernel], trial, seed=seed if trial == 0 else None
            )
            gc.enable()
            records[kernel].append((record.steps, record.outcome, record.code_population))
    first, *others = (records[k] for k in kernels)
    if any(other != first for other in others):
        raise AssertionError(f"in training, the {kernels} agents took different trials")
    for kernel in kernels:
        runs[kernel].nodes_at_end = agents[kernel].network.n_nodes
    return runs


def steps_near(run: Training, low: int, high: int) -> list[float]:
    """The seconds of the steps taken while the network held ``low`` to ``high`` nodes."""
    return [t for t, n in zip(run.steps, run.nodes, strict=True) if low <= n <= high]


# ---------------------------------------------------------------------------- artlib


def import_artlib():
    try:
        import artlib
        from artlib import FuzzyART
        from artlib.reinforcement.FALCON import TD_FALCON
    except ImportError as error:
        return None, f"artlib is not installed ({error}); install it with pip install '.[bench]'"
    return (artlib, FuzzyART, TD_FALCON), None


def build_artlib(modules, nodes, reward_vigilance: float, agent):
    _, fuzzy_art, td_falcon = modules
    config = agent.config
    rhos = (config.state_vigilance, config.learn_action_vigilance, float(reward_vigilance))
    betas = (config.state_learning_rate, config.action_learning_rate, config.reward_learning_rate)
    channels = [
        fuzzy_art(rho=float(rho), alpha=0.1, beta=float(beta))
        for rho, beta in zip(rhos, betas, strict=True)
    ]
    art = td_falcon(
        *channels,
        gamma_values=[1.0 / 3.0] * 3,
        channel_dims=list(FIELD_SIZES),
        td_alpha=config.td_learning_rate,
        td_lambda=config.discount,
    )
    states, actions, rewards = nodes
    n = states.shape[0]
    fusion = art.fusion_art
    fusion.W = [
        [s.copy(), a.copy(), r.copy()] for s, a, r in zip(states, actions, rewards, strict=True)
    ]
    input_norms = (STATE_NORM, 1.0, 1.0)
    for channel, size, input_norm in zip(channels, FIELD_SIZES, input_norms, strict=True):
        channel.weight_sample_counter_ = [1] * n
        channel.dim_ = size
        channel.dim_original = input_norm  # match = |x ∧ w| / |x|, as ours
        channel.d_min_ = np.zeros(max(size // 2, 1))
        channel.d_max_ = np.ones(max(size // 2, 1))
        channel.validate_data = lambda X: None  # our fields are not all complement coded
    channels[1].prepare_data = lambda X: X  # the action space is given as one-hot rows
    fusion.is_fitted_ = True
    fusion.labels_ = np.zeros(n, dtype=int)
    saved = [(list(c.W), list(c.weight_sample_counter_)) for c in channels]
    return art, saved


def restore_artlib(art, saved) -> None:
    fusion = art.fusion_art
    for channel, (weights, counts) in zip(fusion.modules, saved, strict=True):
        channel.W = list(weights)
        channel.weight_sample_counter_ = list(counts)
    fusion.labels_ = fusion.labels_[: len(saved[0][0])]


def check_artlib(art, agent, transition: Transition) -> list[str]:
    """artlib's choice and match equal ours for every node (outside any timing)."""
    net = agent.network
    fusion = art.fusion_art
    s = agent.encoder.encode(transition.obs)
    a = np.eye(N_ACTIONS)[transition.action]
    r = np.array([0.6, 0.4])
    x = np.concatenate((s, a, r))
    weights = fusion.W
    t_art = np.array([fusion.category_choice(x, w, fusion.params, [2])[0] for w in weights])
    ours = net.choice([s, a, r], choice_fields=("state", "action"))
    np.testing.assert_allclose(t_art - 1.0 / 3.0, ours, rtol=1e-9, atol=1e-12)
    bounds = np.concatenate(([0], np.cumsum(FIELD_SIZES)))
    m_art = np.array(
        [
            [
                c.match_criterion(x[bounds[k] : bounds[k + 1]], w[k], c.params)[0]
                for k, c in enumerate(fusion.modules)
            ]
            for w in weights
        ]
    )
    np.testing.assert_allclose(m_art, net.match([s, a, r]), rtol=1e-9, atol=1e-12)
    data = fusion.join_channel_data([s[None, :], a[None, :]], skip_channels=[2])
    node = int(fusion.predict(data, skip_channels=[2])[0])
    if node != int(np.argmax(ours)):
        raise AssertionError(f"artlib Q(s, a) lookup took node {node}, ours {np.argmax(ours)}")
    return [f"artlib T_j (state, action) and m_j^k equal ours for all {net.n_nodes} nodes"]


def artlib_step(art, agent, t: Transition) -> float:
    s = agent.encoder.encode(t.obs)
    s2 = agent.encoder.encode(t.next_obs)
    a = np.eye(N_ACTIONS)[t.action]
    r = np.array([[t.reward, 1.0 - t.reward], [0.5, 0.5]])  # the second row is not used
    one_hots = np.eye(N_ACTIONS)
    gc.disable()
    start = time.perf_counter()
    a2 = art.get_action(s2, action_space=one_hots)
    art.partial_fit(np.stack([s, s2]), np.stack([a, a2]), r)
    stop = time.perf_counter()
    gc.enable()
    return stop - start


def time_artlib(art, saved, agent, workload, max_reps, budget, predicted):
    if predicted is not None and predicted > 2 * budget:
        return None, f"skipped (predicted ~{predicted:.0f} s per step > 2 x --artlib-budget)"
    transitions = workload.transitions
    n = len(saved[0][0])
    times: list[float] = []
    i = 0
    warm = predicted is None or predicted < budget / 4
    while len(times) < max(1, max_reps):
        seconds = artlib_step(art, agent, transitions[i % len(transitions)])
        restore_artlib(art, saved)
        if art.fusion_art.n_clusters != n:
            raise AssertionError("artlib network was not restored to N nodes")
        i += 1
        if i == 1 and warm:
            continue  # the warm-up call
        times.append(seconds)
        if sum(times) + seconds > budget:
            break
    return times, None


def warm_up_artlib(modules, workload, agent) -> None:
    """Compile artlib's numba functions on a small network so no timed call pays for it."""
    art, saved = build_artlib(modules, make_nodes(workload, 8, 0), 0.7, agent)
    for t in workload.transitions[:2]:
        artlib_step(art, agent, t)
        restore_artlib(art, saved)


# ---------------------------------------------------------------------------- report


def verdict(value: float, floor: float, goal: float, higher_is_better: bool) -> str:
    """GOAL, FLOOR (the floor met, not the goal) or MISSED."""

    def met(bound: float) -> bool:
        return value >= bound if higher_is_better else value <= bound

    return "GOAL" if met(goal) else "FLOOR" if met(floor) else "MISSED"


def step_row(label: str, steps: dict[str, list[float]], kernels) -> list[str]:
    """A row of the N = 300 step target: the compiled build's median, the others beside it."""
    median = statistics.median
    step = median(steps["compiled"])
    reference = ", ".join(
        f"{k} {fmt_us(median(steps[k]))} µs ({median(steps[k]) / step:.1f}x the compiled step)"
        for k in kernels
        if k != "compiled"
    )
    return [
        label,
        reference or "-",
        "<= 40 µs",
        "<= 15 µs",
        f"{fmt_us(step)} µs (min {fmt_us(min(steps['compiled']))})",
        verdict(step, 40e-6, 15e-6, higher_is_better=False),
    ]


def issue_17_rows(kernels, ours, theirs, block, cold=None, training=None) -> list[list[str]]:
    """The agent-level rows of issue 17's table, for the compiled build and its references.

    ``cold`` holds the N = 300 steps replayed with the builds rotated every step.
    """
    rows = []
    median = statistics.median
    others = [k for k in kernels if k != "compiled"]
    if "compiled" not in kernels:
        return [["(the compiled build was not timed)", "-", "-", "-", "-", "-"]]
    if (300, "compiled") in ours:
        rows.append(
            step_row(
                f"fl-falcon-polarizedq step at N = 300, replayed, the builds taking turns "
                f"every {block} steps",
                {k: ours[300, k].steps for k in kernels},
                kernels,
            )
        )
    else:
        rows.append(
            ["step at N = 300", "n/a (300 not in --sizes)", "<= 40 µs", "<= 15 µs", "-", "-"]
        )
    if cold is not None:
        rows.append(
            step_row(
                "the same, the builds taking turns every step (each step on a cache the "
                "others have flushed)",
                {k: cold[k].steps for k in kernels},
                kernels,
            )
        )
    if training is not None:
        near = {k: steps_near(training[k], 270, 330) for k in kernels}
        if near["compiled"]:
            rows.append(
                step_row(
                    f"fl-falcon-polarizedq step in training, the {len(near['compiled']):,} "
                    "steps taken at N = 270-330",
                    near,
                    kernels,
                )
            )
        last = {k: training[k].steps[training[k].timed_from :] for k in kernels}
        rows.append(
            step_row(
                f"fl-falcon-polarizedq step in training, the last trials, N = "
                f"{training['compiled'].nodes_at_end:,} at the end",
                last,
                kernels,
            )
        )
    if (1000, "compiled") in ours and theirs.get(1000):
        art = median(theirs[1000])
        ratio = art / median(ours[1000, "compiled"].steps)
        reference = ", ".join(
            f"{k} {art / median(ours[1000, k].steps):,.0f}x" for k in others if (1000, k) in ours
        )
        rows.append(
            [
                "step against artlib TD_FALCON at N = 1,000, by medians",
                f"artlib {fmt_us(art)} µs; {reference}"
                if reference
                else f"artlib {fmt_us(art)} µs",
                ">= 500x",
                ">= 1,000x",
                f"{ratio:,.0f}x",
                verdict(ratio, 500, 1000, higher_is_better=True),
            ]
        )
    else:
        rows.append(
            [
                "against artlib at N = 1,000",
                "n/a (N = 1000 or artlib not timed)",
                ">= 500x",
                ">= 1,000x",
                "-",
                "-",
            ]
        )
    if (10000, "compiled") in ours:
        r = ours[10000, "compiled"]
        multiple = median(r.steps) / median(r.floors)
        reference = ", ".join(
            f"{k} {median(ours[10000, k].steps) / median(ours[10000, k].floors):.1f}x"
            for k in others
            if (10000, k) in ours
        )
        rows.append(
            [
                "step against the interleaved floor at N = 10,000",
                f"floor {fmt_us(median(r.floors))} µs; {reference}",
                "<= 3x",
                "<= 2x",
                f"{multiple:.1f}x (hot floor {median(r.steps) / median(r.hot_floors):.1f}x)",
                verdict(multiple, 3, 2, higher_is_better=False),
            ]
        )
    else:
        rows.append(
            [
                "against the floor at N = 10,000",
                "n/a (10000 not in --sizes)",
                "<= 3x",
                "<= 2x",
                "-",
                "-",
            ]
        )
    return rows


def parse_kernels(text: str) -> list[str]:
    kernels = [k.strip() for k in text.split(",") if k.strip()]
    if not kernels or any(k not in KERNELS for k in kernels):
        raise argparse.ArgumentTypeError(f"--kernels takes a comma list of {KERNELS}")
    return kernels


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes",
        type=parse_sizes,
        default=[300, 1000, 10000],
        help="committed-node counts N, comma separated (default 300,1000,10000)",
    )
    parser.add_argument(
        "--kernels",
        type=parse_kernels,
        default=list(KERNELS),
        help="builds to time: compiled, search, numpy (default all three)",
    )
    parser.add_argument(
        "--reps", type=int, default=200, help="timed flfalcon steps per case (default 200)"
    )
    parser.add_argument(
        "--block",
        type=int,
        default=16,
        help="replayed steps a build takes before the next build's turn (default 16; with "
        "more than 1, N = 300 is also timed with the builds taking turns every step)",
    )
    parser.add_argument(
        "--artlib-reps", type=int, default=20, help="timed artlib steps per N at most (default 20)"
    )
    parser.add_argument(
        "--artlib-budget",
        type=float,
        default=30.0,
        help="seconds of timed artlib steps per N; at least one is made, and an N predicted to "
        "need more than twice this for one step is skipped (default 30)",
    )
    parser.add_argument("--skip-artlib", action="store_true", help="time flfalcon only")
    parser.add_argument(
        "--warmup-trials",
        type=int,
        default=300,
        help="training trials that set the adaptive state (rho^3, QPolar) (default 300)",
    )
    parser.add_argument(
        "--breakdown",
        action="store_true",
        help="also time each part of a step alone (DCA, overlaps, lookups, LEARN) per N and kernel",
    )
    parser.add_argument("--seed", type=int, default=0, help="workload seed (default 0)")
    parser.add_argument(
        "--training-trials",
        type=int,
        default=2000,
        help="length of the training run whose last trials are timed (default 2000, the "
        "minefield experiment's; 0 skips the in-training measure)",
    )
    parser.add_argument(
        "--timed-trials",
        type=int,
        default=200,
        help="trials timed at the end of that run (default 200)",
    )
    args = parser.parse_args(argv)
    if args.block < 1:
        parser.error(f"--block takes a positive number of steps, got {args.block}")
    began = time.perf_counter()

    modules, artlib_missing = (None, "--skip-artlib") if args.skip_artlib else import_artlib()
    print("# FL-FALCON agent step on Minefield: act (DCA) + observe, flfalcon vs artlib")
    print(
        f"python {platform.python_version()} ({platform.python_implementation()}), "
        f"numpy {np.__version__}, flfalcon {flfalcon.__version__}",
        end="",
    )
    try:
        import numba

        print(f", numba {numba.__version__}", end="")
    except ImportError:
        print(", numba not installed", end="")
    if modules is not None:
        artlib_version = getattr(modules[0], "__version__", "unknown")
        print(f", artlib {artlib_version}")
        if artlib_version != ARTLIB_VERSION:
            print(f"warning: the targets refer to artlib {ARTLIB_VERSION}, not {artlib_version}")
    else:
        print()
        print(f"artlib: not timed: {artlib_missing}")
    load = load_average()
    print(
        f"machine: {platform.platform()}, {platform.machine()}, {os.cpu_count()} CPUs"
        + (f", load average {load} at start" if load else "")
    )

    workload = collect(max(args.sizes), args.seed)
    warm_up_adaptive_state(workload, args.warmup_trials, args.seed)
    print(
        f"preset {PRESET}, fields {FIELD_SIZES}; {len(workload.states):,} distinct real "
        f"states, {len(workload.transitions)} replayed non-terminal transitions; after "
        f"{args.warmup_trials} training trials rho^3 = {workload.reward_vigilance:.4f}, "
        f"epsilon set to 0; flfalcon {args.reps} steps after {OUR_WARMUP} warm-ups, artlib up "
        f"to {args.artlib_reps} steps within {args.artlib_budget:g} s per N; µs per step"
    )
    print()

    ours: dict[tuple[int, str], Timings] = {}
    parts: dict[tuple[int, str], dict[str, float]] = {}
    theirs: dict[int, list[float] | None] = {}
    skipped: dict[int, str] = {}
    notes: list[str] = []
    last_artlib: tuple[int, float] | None = None
    cold: dict[str, Timings] | None = None
    if modules is not None:
        probe = AgentBench(workload, 8, args.kernels[0], args.seed)
        warm_up_artlib(modules, workload, probe.agent)
    for n in args.sizes:
        benches = {kernel: AgentBench(workload, n, kernel, args.seed) for kernel in args.kernels}
        if n == 300 and args.block > 1:
            cold = time_ours(benches, args.reps, 1)
            if len({tuple(result.actions) for result in cold.values()}) > 1:
                raise AssertionError(f"N={n}, turns every step: the builds took different steps")
        for kernel, result in time_ours(benches, args.reps, args.block).items():
            ours[n, kernel] = result
            notes.append(
                f"N={n} {kernel}: DCA resonated in {result.resonated}/{args.reps} steps, "
                f"LEARN committed a node in {result.committed}/{args.reps}"
            )
        if args.breakdown:
            for kernel, bench in benches.items():
                parts[n, kernel] = breakdown(bench, args.reps)
        if len(args.kernels) > 1:
            first, *others = (ours[n, k] for k in args.kernels)
            for other in others:
                if first.actions != other.actions or first.sizes_after != other.sizes_after:
                    raise AssertionError(f"N={n}: the {args.kernels} agents took different steps")
            notes.append(
                f"N={n} the {', '.join(args.kernels)} agents took the same {args.reps} steps"
            )
        if modules is None:
            theirs[n] = None
            continue
        agent = benches[args.kernels[0]].agent
        nodes = make_nodes(workload, n, args.seed)
        art, saved = build_artlib(modules, nodes, workload.reward_vigilance, agent)
        notes += [f"N={n} {note}" for note in check_artlib(art, agent, workload.transitions[0])]
        predicted = None if last_artlib is None else last_artlib[1] * n / last_artlib[0]
        times, skip = time_artlib(
            art, saved, agent, workload, args.artlib_reps, args.artlib_budget, predicted
        )
        theirs[n] = times
        if times is None:
            skipped[n] = skip
        else:
            last_artlib = (n, statistics.median(times))
            notes.append(
                f"N={n} artlib over {len(times)} steps: median {fmt_us(last_artlib[1])} µs, mean "
                f"{fmt_us(statistics.fmean(times))} µs, max {fmt_us(max(times))} µs (a LEARN "
                f"that tries many nodes rebuilds FusionART.W once per node tried)"
            )
        del art, saved

    print(
        "| N | kernel | flfalcon µs | flfalcon min µs | artlib µs | ratio (artlib/flfalcon) "
        "| floor µs | step / floor | hot floor µs | step / hot floor | reps (ours/artlib) |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        art_times = theirs[n]
        t_art = statistics.median(art_times) if art_times else None
        for kernel in args.kernels:
            r = ours[n, kernel]
            step, floor = statistics.median(r.steps), statistics.median(r.floors)
            hot = statistics.median(r.hot_floors)
            art_text = fmt_us(t_art) if t_art else skipped.get(n, "not timed")
            ratio = f"{t_art / step:,.0f}×" if t_art else "-"
            print(
                f"| {n:,} | {kernel} | {fmt_us(step)} | {fmt_us(min(r.steps))} | {art_text} | "
                f"{ratio} | {fmt_us(floor)} | {step / floor:.1f}× | {fmt_us(hot)} | "
                f"{step / hot:.1f}× | {len(r.steps)}/{len(art_times) if art_times else '-'} |"
            )
    print()

    if parts:
        columns = [key for key in parts]
        print("Breakdown: median µs of each part, timed alone (--breakdown)")
        print()
        print("| part | " + " | ".join(f"N={n:,} {kernel}" for n, kernel in columns) + " |")
        print("|---|" + "---:|" * len(columns))
        for part in PARTS:
            cells = " | ".join(
                "-" if parts[key][part] is None else fmt_us(parts[key][part]) for key in columns
            )
            label = "· " + part.strip() if part.startswith(" ") else part
            print(f"| {label} | {cells} |")
        print()

    training = None
    if args.training_trials > args.timed_trials > 0 and "compiled" in args.kernels:
        training = time_in_training(
            args.kernels, args.training_trials, args.timed_trials, args.seed
        )
        print(
            f"In training: µs per step (act + observe) over {args.training_trials} minefield "
            "trials, the builds taking turns trial by trial"
        )
        print()
        print("| kernel | steps | median µs | mean µs | min µs | nodes at the end |")
        print("|---|---:|---:|---:|---:|---:|")
        for kernel, run in training.items():
            for label, steps in (
                ("N = 270-330", steps_near(run, 270, 330)),
                (f"last {args.timed_trials} trials", run.steps[run.timed_from :]),
            ):
                if steps:
                    print(
                        f"| {kernel}, {label} | {len(steps):,} | "
                        f"{fmt_us(statistics.median(steps))} | {fmt_us(statistics.fmean(steps))}"
                        f" | {fmt_us(min(steps))} | {run.nodes_at_end:,} |"
                    )
        print()
        notes.append(f"in training, the {', '.join(args.kernels)} agents took the same trials")

    print("Targets of issue 17 (medians; each beside its reference measured in this run):")
    print("| measure | reference (this run) | floor | goal | measured | verdict |")
    print("|---|---|---|---|---|---|")
    for row in issue_17_rows(args.kernels, ours, theirs, args.block, cold, training):
        print("| " + " | ".join(row) + " |")
    for kernel in args.kernels:
        if (1000, kernel) in ours and (10000, kernel) in ours:
            growth = statistics.median(ours[10000, kernel].steps) / statistics.median(
                ours[1000, kernel].steps
            )
            print(
                f"  issue 8, linear: N = 10,000 / N = 1,000 <= 15x, {kernel}: {growth:.1f}x "
                f"{'PASS' if growth <= 15 else 'FAIL'}"
            )
    print()
    print("Checks and counts (outside the timed regions):")
    for note in notes:
        print(f"  {note}")
    print_end(began)
    return 0


if __name__ == "__main__":
    sys.exit(main())
