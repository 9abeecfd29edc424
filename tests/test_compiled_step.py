"""The compiled FALCON step (``falcon_step``) against the numpy reference path, bit for bit.

Whole training runs of every FALCON preset, on the minefield and on pursuit-evasion, and of the
non-default readings, must give the same run CSV and the same network, byte for byte, whichever
path runs them. The value rules the step compiles are also checked one by one against the
Python functions they are.
"""

from __future__ import annotations

import functools
import io
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flfalcon.agents import PRESETS, FalconAgent, falcon_step, make_agent, preset_config
from flfalcon.art import kernels, norm
from flfalcon.experiments.storage import csv_text

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

FALCON_PRESETS = [name for name in PRESETS if name not in ("q-learning", "monte-carlo")]
PURSUIT_KWARGS = {"size": 16, "mission_steps": 11, "max_shelter_steps": 3, "min_start_range": 4}


def train(env_id, env_kwargs, preset, kernel, trials, **overrides):
    """One seeded run; returns everything a run leaves: its CSV and the agent's whole state."""
    env = gym.make(env_id, **env_kwargs)
    agent = make_agent(preset, env, seed=2772484307, search_kernel=kernel, **overrides)
    assert isinstance(agent, FalconAgent)
    assert agent._compiled == (kernel == "numba")
    history = agent.learn(env, trials, seed=234553442)
    network = agent.network.get_state()
    return {
        "csv": csv_text(list(history)),
        **{name: array.tobytes() for name, array in network.items()},
        "n": agent.network.n_nodes,
        "qpolar": agent.qpolar,
        "reward_vigilance": agent.reward_vigilance.hex(),
        "epsilon": agent.epsilon,
        "rng": agent.rng.bit_generator.state,
    }


def assert_same_run(env_id, env_kwargs, preset, trials, **overrides):
    compiled = train(env_id, env_kwargs, preset, "numba", trials, **overrides)
    reference = train(env_id, env_kwargs, preset, "numpy", trials, **overrides)
    assert compiled["n"] > 10  # the run learned something worth comparing
    for key in reference:
        assert compiled[key] == reference[key], f"{preset} {overrides}: {key} differs"


@pytest.mark.parametrize("preset", FALCON_PRESETS)
def test_compiled_step_trains_minefield_identically(preset):
    assert_same_run("flfalcon/Minefield-v0", {}, preset, 200)


@pytest.mark.parametrize("preset", FALCON_PRESETS)
def test_compiled_step_trains_pursuit_identically(preset):
    assert_same_run("flfalcon/PursuitEvasion-v0", PURSUIT_KWARGS, preset, 150)


@pytest.mark.parametrize("preset", FALCON_PRESETS)
def test_compiled_step_trains_pursuit_v1_identically(preset):
    assert_same_run("flfalcon/PursuitEvasion-v1", {}, preset, 100)


# Each reading away from its preset's value (test_every_reading_override_changes_its_preset).
READING_OVERRIDES = [
    ("fl-falcon-polarizedq", {"q_lookup": "simulator"}),
    ("fl-falcon-polarizedq", {"q_lookup": "hybrid"}),
    ("fl-falcon-estq", {"age_unit": "steps"}),
    ("fl-falcon-polarizedq", {"exploration": "uniform"}),
    ("td-falcon", {"exploration": "uniform", "terminal_update": "assign"}),
    ("td-falcon", {"terminal_update": "assign", "reinforce_new_nodes": False}),
    ("fl-falcon-certaintyq", {"one_hot_coding": "complement", "dca_choice_fields": "state"}),
    (
        "td-falcon-qpolar-estq-bilearn",
        {"overwrite_on_perfect_mismatch": True, "qpolar_update": "polarity"},
    ),
    ("td-falcon-rva", {"confidence_reinforcement": "always", "adaptation_signal": "polarized"}),
]


@pytest.mark.parametrize(("preset", "overrides"), READING_OVERRIDES)
def test_compiled_step_follows_every_reading(preset, overrides):
    assert_same_run("flfalcon/Minefield-v0", {}, preset, 150, **overrides)


def test_every_reading_override_changes_its_preset():
    # An override to the value the preset already has would compare nothing new.
    for preset, overrides in READING_OVERRIDES:
        config = preset_config(preset)
        for name, value in overrides.items():
            assert getattr(config, name) != value, (preset, name, value)


@pytest.mark.parametrize("preset", ["td-falcon", "fl-falcon-polarizedq", "fl-falcon-estq"])
@pytest.mark.parametrize(
    ("env_id", "env_kwargs", "trials"),
    [
        # An observed reward range that widens twice (-1, then -100), the zero-return terminal
        # and initial values, the plain TD update, the assigned reward field, TD-error polarity,
        # Q-value action selection and a per-step ε: the generic defaults (issue 13).
        ("CliffWalking-v1", {"max_episode_steps": 100}, 40),
        # Rewards of -10..20, one-hot states of 500 values.
        ("Taxi-v4", {"max_episode_steps": 100}, 30),
        # Running bounds on an unbounded Box.
        ("CartPole-v1", {}, 30),
    ],
)
def test_compiled_step_trains_other_environments_identically(preset, env_id, env_kwargs, trials):
    assert_same_run(env_id, env_kwargs, preset, trials)


@pytest.mark.parametrize(
    "overrides",
    [
        {"td_update": "bounded", "reward_field_update": "template", "polarity_rule": "td_error"},
        {"terminal_values": "outcome", "action_selection": "direct_code_access"},
        {"reward_range": (-100.0, 0.0), "epsilon_schedule": "trials", "epsilon_decay": 0.01},
        # The terminal value assigned after the last reward (no further reward).
        {"terminal_update": "assign", "exploration": "uniform"},
    ],
)
def test_compiled_step_follows_the_generic_alternatives(overrides):
    assert_same_run(
        "CliffWalking-v1", {"max_episode_steps": 100}, "fl-falcon-estq", 40, **overrides
    )


class OneStepEnv(gym.Env):
    """One state, one action, one step a trial; the reward is -1, but -5 on trial 10."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(1)

    def __init__(self):
        self.trial = -1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.trial += 1
        return 0, {}

    def step(self, action):
        return 0, -5.0 if self.trial == 10 else -1.0, True, False, {}


@pytest.mark.parametrize("preset", ["td-falcon", "fl-falcon-certaintyq"])
@pytest.mark.parametrize("initial_q_rule", ["fixed", "zero_return"])
def test_compiled_step_rereads_q_after_the_reward_range_widens(preset, initial_q_rule):
    # Greedy (ε = 0, Q-value action selection): every act reads Q(s, ·), which observe reuses
    # for Q(s, a) unless the network changed in between. On trial 10 the reward -5 widens the
    # observed range in observe, before the step's lookups, and so moves the learned Q(s, a):
    # the Q that act read is stale then. With "fixed", initial Q stays put, so only the
    # network's revision can tell.
    runs = []
    for kernel in ("numba", "numpy"):
        env = OneStepEnv()
        agent = make_agent(
            preset, env, seed=3, search_kernel=kernel, initial_epsilon=0.0, min_epsilon=0.0,
            action_selection="q_values", initial_q_rule=initial_q_rule,
        )  # fmt: skip
        agent.learn(env, 12, seed=4)
        assert agent.rewards.mapping.low == -5.0  # the range did widen
        runs.append((agent.network.get_state(), agent.q_values(0)))
    (compiled, q_compiled), (reference, q_reference) = runs
    for name in reference:
        assert compiled[name].tobytes() == reference[name].tobytes(), name
    assert q_compiled.tobytes() == q_reference.tobytes()


def test_compiled_step_sees_changes_made_outside_it():
    """A network changed by hand between steps (as the benchmark restores it) is re-read."""
    env = gym.make("flfalcon/Minefield-v0")
    runs = []
    for kernel in ("numba", "numpy"):
        agent = make_agent("fl-falcon-polarizedq", env, seed=5, search_kernel=kernel)
        agent.learn(env, 40, seed=6)
        saved = agent.network.get_state()
        obs, info = env.reset(seed=7)
        agent.act(obs, info)
        next_obs, reward, terminated, truncated, info = env.step(2)
        agent.observe(obs, 2, reward, next_obs, terminated, truncated, info)
        changed = agent.network.get_state()
        templates = saved["templates"].copy()
        templates[: len(templates) // 2] = 1.0  # every state overlap changes
        agent.network.set_state(templates, saved["confidence"], saved["age"])
        agent.observe(obs, 2, reward, next_obs, terminated, truncated, info)
        runs.append((changed, agent.network.get_state(), agent.q_values(next_obs)))
    for compiled, reference in zip(runs[0], runs[1], strict=True):
        if isinstance(compiled, dict):
            for name in compiled:
                assert compiled[name].tobytes() == reference[name].tobytes()
        else:
            assert compiled.tobytes() == reference.tobytes()


def test_act_takes_the_direct_code_access_observe_ran_and_only_while_it_holds(monkeypatch):
    """observe runs DCA on s' for the next act; act reruns it once the network has changed."""
    env = gym.make("flfalcon/Minefield-v0")
    agent = make_agent("fl-falcon-polarizedq", env, seed=5)
    reference = make_agent("fl-falcon-polarizedq", env, seed=5, search_kernel="numpy")
    for a in (agent, reference):
        a.learn(env, 60, seed=6)
        a._epsilon = 0.0  # act always takes Direct Code Access
    calls = []
    act_step = falcon_step.act_step
    monkeypatch.setattr(falcon_step, "act_step", lambda *args: calls.append(1) or act_step(*args))
    obs, info = env.reset(seed=7)
    for _ in range(4):  # this layout's trial lasts longer than 4 steps
        step_actions = [a.act(obs, info) for a in (agent, reference)]
        assert step_actions[0] == step_actions[1]
        next_obs, reward, terminated, truncated, next_info = env.step(step_actions[1])
        assert not (terminated or truncated)
        for a in (agent, reference):
            a.observe(obs, step_actions[1], reward, next_obs, terminated, truncated, next_info)
        obs, info = next_obs, next_info
    assert len(calls) == 1  # only the first act, which no observe preceded, searched
    # A change by hand (set_state, as the benchmark restores a network) makes act search again.
    for a in (agent, reference):
        a.network.set_state(**a.network.get_state())
    assert agent.act(obs, info) == reference.act(obs, info)
    assert len(calls) == 2


@pytest.mark.parametrize(
    ("env_id", "env_kwargs", "trials"),
    [("flfalcon/Minefield-v0", {}, 300), ("flfalcon/PursuitEvasion-v1", PURSUIT_KWARGS, 150)],
)
def test_q_of_s_prime_is_kept_only_where_a_fresh_lookup_agrees(
    monkeypatch, env_id, env_kwargs, trials
):
    """observe keeps the Q(s', ·) it read before LEARN where LEARN cannot have changed a row of
    it; after every step that kept it, a fresh lookup on the network as it now is must give
    the same values, bit for bit, and most steps must keep it."""
    env = gym.make(env_id, **env_kwargs)
    agent = make_agent("fl-falcon-polarizedq", env, seed=3)
    observe_step = falcon_step.observe_step
    kept: list[np.ndarray] = []

    def recording(*args):
        result = observe_step(*args)
        kept.append(result[-2] if result[-1] else None)
        return result

    monkeypatch.setattr(falcon_step, "observe_step", recording)
    checked = steps = 0
    original = agent.observe

    def observe(obs, action, reward, next_obs, terminated, truncated, info):
        nonlocal checked, steps
        original(obs, action, reward, next_obs, terminated, truncated, info)
        steps += not terminated
        if kept.pop() is None:
            return
        entry = agent._buffered_state(next_obs)
        net = agent.network
        assert entry[5] == (net.revision, agent.config.initial_q)
        alphas, gammas, sizes, _ = agent._network_parameters
        weights, weight_norms, _, _ = net.node_arrays()
        fresh_q, _, _ = falcon_step.q_values_step(
            weights, weight_norms, net.n_nodes, alphas, gammas, sizes,
            agent._step_floats, agent._step_ints, entry[2], entry[1],
        )  # fmt: skip
        assert entry[4].tobytes() == fresh_q.tobytes()
        checked += 1

    agent.observe = observe
    agent.learn(env, trials, seed=4)
    assert checked >= 0.4 * steps  # the check is not dead code: most steps keep Q(s', ·)


def test_the_q_rows_check_vouches_only_for_rows_a_fresh_lookup_finds_again():
    """falcon_step._q_rows_unchanged on random networks: one node J is changed (or added), as
    LEARN would; wherever the check vouches for the lookup made before, a fresh lookup after
    must find the same node in every row. Coarse template values make ties and vigilance
    boundaries common; J often moves past a row's target, in either direction. Half the cases
    give the action field a small contribution γ^2, so that a node of another action, which
    fails the row's action vigilance, can come before the row's target and raise its state
    vigilance by match tracking."""
    rng = np.random.default_rng(8)
    grid = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    env = gym.make("flfalcon/Minefield-v0")
    vouched = cases = 0
    for case in range(900):
        contributions = (1 / 3, 1 / 3, 1 / 3) if case % 2 else (0.9, 0.02, 0.08)
        agent = make_agent(
            "fl-falcon-polarizedq",
            env,
            seed=case,
            contributions=contributions,
            q_lookup=("paper", "simulator", "hybrid")[case % 3],
            state_vigilance=float(rng.choice([0.5, 0.75, 0.9, 0.95])),
        )
        net, size, n_actions = agent.network, agent.encoder.size, agent.n_actions
        base = rng.choice(grid, size)
        for _ in range(int(rng.integers(1, 25))):
            state = np.where(rng.random(size) < 0.2, rng.choice(grid, size), base)
            q = rng.choice(grid)
            net.commit([state, np.eye(n_actions)[rng.integers(n_actions)], np.array([q, 1 - q])])
        net.ensure_room()
        x = np.where(rng.random(size) < 0.2, rng.choice(grid, size), base)
        overlap = np.zeros(net.capacity)
        overlap[: net.n_nodes] = net.field_overlap(0, x)
        weights, weight_norms, _, _ = net.node_arrays()
        alphas, gammas, sizes, _ = agent._network_parameters
        fp, ip, state_norm = agent._step_floats, agent._step_ints, float(norm(x))

        parameters = (alphas, gammas, sizes, fp, ip, overlap, state_norm)
        n = net.n_nodes
        _, nodes, none_could = falcon_step.q_values_step(weights, weight_norms, n, *parameters)
        node = int(rng.integers(n + 1))  # n: LEARN adds a node
        before = np.empty(0)
        if node < n:
            before = np.array(
                [overlap[node], weight_norms[0, node], weight_norms[1, node]]
                + list(weights[size : size + n_actions, node])
            )
        column = weights[:, node]
        column[:size] = np.where(rng.random(size) < 0.5, rng.choice(grid, size), base)
        column[size : size + n_actions] = rng.choice(grid, n_actions) * (rng.random() < 0.3)
        column[size + rng.integers(n_actions)] = 1.0
        for k, (start, stop) in enumerate(((0, size), (size, size + n_actions))):
            weight_norms[k, node] = norm(column[start:stop])
        overlap[node] = kernels.node_field_overlap(weights, 0, size, node, x)
        n_after = max(n, node + 1)
        holds = falcon_step._q_rows_unchanged(
            weights, weight_norms, alphas, gammas, fp, ip, overlap, state_norm, nodes, none_could,
            node, before,
        )  # fmt: skip
        cases += 1
        if holds:
            vouched += 1
            fresh = falcon_step.q_values_step(weights, weight_norms, n_after, *parameters)[1]
            assert fresh.tolist() == nodes.tolist(), case
    assert 0.1 * cases < vouched < 0.9 * cases  # both answers are exercised


def test_the_q_rows_check_refuses_a_row_whose_node_came_before_its_target():
    """A hand-built lookup where J, before LEARN, came before row 0's target t and raised the
    state vigilance past node i's match: i failed, t resonated. LEARN moves J behind t, so i
    now resonates first. J is behind t after LEARN, so only J's place before LEARN tells."""
    env = gym.make("flfalcon/Minefield-v0")
    agent = make_agent(
        "fl-falcon-polarizedq", env, contributions=(0.9, 0.02, 0.08), state_vigilance=0.5
    )
    net, size, n_actions = agent.network, agent.encoder.size, agent.n_actions
    x = np.zeros(size)
    x[:4] = 1.0  # |x| = 4
    j_state, i_state, t_state = np.zeros(size), np.zeros(size), np.zeros(size)
    j_state[:3] = 1.0  # m = 0.75, |w| = 3: choice 0.9 * 3 / 3.1
    i_state[:3], i_state[10] = 1.0, 0.5  # m = 0.75, |w| = 3.5, action 0: 0.75 + 0.02 / 1.1
    t_state[:4], t_state[11] = 1.0, 1.0  # m = 1, |w| = 5, action 0: 0.9 * 4 / 5.1 + 0.02 / 1.1
    reward = np.array([0.5, 0.5])
    net.commit([j_state, np.zeros(n_actions), reward])  # J fails every row's action vigilance
    net.commit([i_state, np.eye(n_actions)[0], reward])
    net.commit([t_state, np.eye(n_actions)[0], reward])
    weights, weight_norms, _, _ = net.node_arrays()
    alphas, gammas, sizes, _ = agent._network_parameters
    overlap = np.zeros(net.capacity)
    overlap[:3] = net.field_overlap(0, x)
    parameters = (alphas, gammas, sizes, agent._step_floats, agent._step_ints, overlap, 4.0)
    _, nodes, none_could = falcon_step.q_values_step(weights, weight_norms, 3, *parameters)
    assert nodes.tolist() == [2, -1, -1, -1, -1]  # J raised ρ^1 to 0.751: i failed, t resonated
    before = np.concatenate(([overlap[0], weight_norms[0, 0], weight_norms[1, 0]], np.zeros(5)))
    weights[12:15, 0] = 1.0  # LEARN spreads J: |w| = 6, choice 0.9 * 3 / 6.1, behind t
    weight_norms[0, 0] = 6.0
    args = (weights, weight_norms, alphas, gammas, agent._step_floats, agent._step_ints)
    holds = falcon_step._q_rows_unchanged(*args, overlap, 4.0, nodes, none_could, 0, before)
    fresh = falcon_step.q_values_step(weights, weight_norms, 3, *parameters)[1]
    assert fresh.tolist() == [1, -1, -1, -1, -1]  # i, which J no longer shuts out
    assert not holds
    # Without J's place before LEARN the check would have vouched for row 0's stale t.
    assert falcon_step._q_rows_unchanged(*args, overlap, 4.0, nodes, none_could, 0, np.empty(0))


def test_an_array_written_in_place_is_looked_up_afresh():
    """The step reuses the entry of the array it last looked up, only while its bytes hold."""
    env = gym.make("flfalcon/Minefield-v0")
    agent = make_agent("fl-falcon-polarizedq", env, seed=5)
    reference = make_agent("fl-falcon-polarizedq", env, seed=5, search_kernel="numpy")
    for a in (agent, reference):
        a.learn(env, 40, seed=6)
        a._epsilon = 0.0
    first, _ = env.reset(seed=7)
    second, _ = env.reset(seed=8)
    assert first.tobytes() != second.tobytes()
    buffer = first.copy()
    for a in (agent, reference):  # an env that writes each observation into one array
        buffer[:] = first
        a.act(buffer)
        buffer[:] = second
        a.observe(buffer, 0, 0.5, second.copy(), False, False, {})
    assert agent.network.get_state().keys() == reference.network.get_state().keys()
    for name, array in agent.network.get_state().items():
        assert array.tobytes() == reference.network.get_state()[name].tobytes(), name
    np.testing.assert_array_equal(agent._buffered_state(buffer)[0], agent.encoder.encode(second))


@pytest.mark.parametrize("bad", [None, "obs", [0.5] * 3])
def test_the_first_lookup_of_a_bad_observation_names_it(bad):
    """No array was looked up yet: a bad first observation gets the encoder's error."""
    agent = make_agent("fl-falcon-polarizedq", gym.make("flfalcon/Minefield-v0"), seed=5)
    assert agent._compiled
    with pytest.raises(ValueError, match="observation"):
        agent.act(bad)


# ---------------------------------------------------------------- the rules, compiled


unit = st.floats(0.0, 1.0)


@functools.cache
def compiled(function):
    from numba import njit

    return njit(function)  # the very function object the step calls


@settings(max_examples=300, deadline=None)
@given(unit, unit, st.floats(-1.0, 2.0), unit, unit, st.sampled_from([0, 1]), unit, unit)
def test_compiled_rules_equal_the_python_rules(q, rate, td, vigilance, c, polarity, lo, hi):
    from flfalcon.rules import (
        bidirectional_vigilance,
        bounded_q_update,
        certainty_q,
        downward_vigilance,
        temporal_difference_error,
    )
    from flfalcon.rules.bounded_q import bounded_q_update_scalar, temporal_difference_error_scalar
    from flfalcon.rules.certainty import certainty_q_scalar
    from flfalcon.rules.polarization import QPolarState, qpolar_step, qpolar_values
    from flfalcon.rules.reward_vigilance import (
        bidirectional_vigilance_scalar,
        downward_vigilance_scalar,
    )

    def same(a, b):
        assert float(a).hex() == float(b).hex()

    same(
        compiled(temporal_difference_error_scalar)(td, q, c, rate),
        temporal_difference_error(td, q, c, rate),
    )
    same(compiled(bounded_q_update_scalar)(q, td, rate), bounded_q_update(q, td, rate))
    same(compiled(certainty_q_scalar)(q, polarity, c, hi), certainty_q(q, polarity, c, hi))
    same(
        compiled(downward_vigilance_scalar)(vigilance, q, rate, lo),
        downward_vigilance(vigilance, q, rate, lo),
    )
    same(
        compiled(bidirectional_vigilance_scalar)(vigilance, q, polarity, rate, lo, 1.0 + hi),
        bidirectional_vigilance(vigilance, q, polarity, rate, lo, 1.0 + hi),
    )
    good, bad = 0.5 + c / 2, c / 2
    for mode in ("both", "polarity"):
        state, value = qpolar_step(QPolarState(good, bad), q, polarity, 0.25, 0.95, 0.05, mode)
        g, b, v = compiled(qpolar_values)(good, bad, q, polarity, 0.25, 0.95, 0.05, mode != "both")
        same(g, state.good)
        same(b, state.bad)
        same(v, value)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(unit, unit, st.sampled_from([0.5, 1.0, 0.1, 0.0])), min_size=1, max_size=30)
)
def test_compiled_template_rules_equal_the_array_rules(columns):
    from flfalcon.art.equations import (
        bidirectional_template_learning,
        bidirectional_template_learning_scalar,
        standard_template_learning,
        standard_template_learning_scalar,
    )

    x, w, beta = (np.array(v) for v in zip(*columns, strict=True))
    for array_rule, scalar_rule in (
        (standard_template_learning, standard_template_learning_scalar),
        (bidirectional_template_learning, bidirectional_template_learning_scalar),
    ):
        rule = compiled(scalar_rule)
        one_by_one = np.array([rule(a, b, r) for a, b, r in zip(x, w, beta, strict=True)])
        assert one_by_one.tobytes() == array_rule(x, w, beta).tobytes()


def test_kernels_cache_key_follows_the_rules():
    """The digest that keys the step's compiled cache changes with any rule it calls."""
    from flfalcon.rules import bounded_q

    before = falcon_step._digest()
    original = bounded_q.bounded_q_value.__code__
    try:
        bounded_q.bounded_q_value.__code__ = (lambda q, td, lr: q + lr * td).__code__
        assert falcon_step._digest() != before
    finally:
        bounded_q.bounded_q_value.__code__ = original
    assert falcon_step._digest() == before


def test_the_first_compile_is_announced_once_and_only_when_the_cache_is_cold(monkeypatch, capsys):
    monkeypatch.setattr(falcon_step, "_compile_announced", False)
    monkeypatch.setattr(falcon_step, "step_cache_is_cold", lambda: False)
    assert not falcon_step.announce_first_compile(io.StringIO())  # warm: nothing to say
    monkeypatch.setattr(falcon_step, "step_cache_is_cold", lambda: True)
    make_agent("td-falcon", gym.make("flfalcon/Minefield-v0"))  # a compiled agent says it
    make_agent("td-falcon", gym.make("flfalcon/Minefield-v0"))  # once
    assert capsys.readouterr().err == falcon_step.FIRST_COMPILE_NOTICE
    assert "half a minute" in falcon_step.FIRST_COMPILE_NOTICE


def test_a_cold_step_cache_is_told_from_a_warm_one(tmp_path):
    env = gym.make("flfalcon/Minefield-v0")
    make_agent("td-falcon", env, seed=0).learn(env, 1, seed=0)  # compiled and cached here
    assert not falcon_step.step_cache_is_cold()
    check = "from flfalcon.agents import falcon_step; print(falcon_step.step_cache_is_cold())"
    found = {}
    for name, cache_dir in (("warm", None), ("cold", str(tmp_path))):
        environment = dict(os.environ)  # warm: the cache this process wrote
        if cache_dir is not None:  # an empty cache: what a new installation has
            environment["NUMBA_CACHE_DIR"] = cache_dir
        result = subprocess.run(
            [sys.executable, "-c", check], env=environment, capture_output=True, text=True
        )
        found[name] = result.stdout.strip()
    assert found == {"warm": "False", "cold": "True"}
