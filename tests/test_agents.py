"""The FALCON agents and baselines: traced steps, presets, learning, persistence, errors."""

from __future__ import annotations

import pickle
import re
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import flfalcon
from flfalcon.agents import (
    PRESETS,
    FalconAgent,
    FalconConfig,
    ModelFileError,
    QLearningAgent,
    QLearningConfig,
    RandomAgent,
    load_agent,
    make_agent,
    preset_config,
    preset_switches,
)
from flfalcon.art import UNCOMMITTED

N = 0
STRAIGHT = 2


def minefield(**kwargs):
    return gym.make("flfalcon/Minefield-v0", **kwargs)


def place(env, start, heading, target, mines=((0, 0),)):
    return env.reset(
        options={"mines": list(mines), "target": target, "start": start, "heading": heading}
    )


def greedy_agent(env, name="td-falcon", **overrides):
    """An agent that never explores, so a test controls every action."""
    return make_agent(name, env, seed=0, initial_epsilon=0.0, min_epsilon=0.0, **overrides)


def encoded(obs):
    """SPEC §2's state vector, written out: 5 sonar, their complements, the 8-way bearing."""
    sonar = np.asarray(obs[:5], dtype=float)
    return np.concatenate((sonar, 1.0 - sonar, np.asarray(obs[5:], dtype=float)))


# ---------------------------------------------------------------- traced steps


def test_traced_step_on_a_hand_built_minefield():
    env = minefield()
    agent = greedy_agent(env)
    # Vehicle at (8, 8) heading north; target 3 cells north at (8, 5).
    obs, _ = place(env, start=(8, 8), heading=N, target=(8, 5))
    assert agent.encoder.encode(obs).tolist() == encoded(obs).tolist()
    assert agent.encoder.size == 18

    # Step 1: straight on to (8, 7), distance 2, reward 1 / (1 + 2). The network is empty, so
    # Q(s, a) and every Q(s', a') are the initial 0.5.
    # TD = 1/3 + 0.5 · 0.5 − 0.5 = 1/12; Q_new = 0.5 + 0.1 · (1/12) · (1 − 0.5) = 0.5041666...
    next_obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    assert reward == pytest.approx(1 / 3) and info["polarity"] == 1
    assert agent.q_values(obs).tolist() == [0.5] * 5
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    q1 = 0.5 + 0.1 * (1 / 3 + 0.25 - 0.5) * 0.5
    assert agent.code_population == 1
    template = agent.network.templates()[0]
    np.testing.assert_array_equal(template[:18], encoded(obs))
    np.testing.assert_array_equal(template[18:23], [0, 0, 1, 0, 0])
    np.testing.assert_allclose(template[23:], [q1, 1 - q1])
    # Polarity 1 (the vehicle got closer) reinforced the new node: 0.5 + 0.5 · 0.5.
    assert agent.network.confidence[0] == 0.75
    # The lookup now reads the learned Q for (s, straight), and only for straight: it uses
    # LEARN's vigilance (ρ^1, 1, 0) (SPEC §2, §IV-A), so a node of another action cannot
    # resonate and the other actions read the initial Q. (tests/test_readings.py pins the
    # simulator's and the hybrid reading.)
    np.testing.assert_allclose(agent.q_values(obs), [0.5, 0.5, q1, 0.5, 0.5])

    # Step 2: straight on to (8, 6), reward 1/2; sonar 3 now reads 1/8 instead of 1/9. s' =
    # (8, 6) matches node 0 (below), which reads Q = q1, so TD = 1/2 + 0.5 · q1 − q1 and
    # Q_new = q1 + 0.1 · TD · (1 − q1) > q1. Node 0 resonates (state match 5.93/6 ≥ 0.95,
    # reward match q1 + (1 − Q_new) ≥ ρ^3 = 0.5) and (1) with β = 1 keeps x ∧ w: the reward
    # field becomes (min(q1, Q_new), min(1 − q1, 1 − Q_new)) = (q1, 1 − Q_new).
    obs = next_obs
    next_obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    assert reward == pytest.approx(1 / 2)
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    q2 = q1 + 0.1 * (1 / 2 + 0.5 * q1 - q1) * (1 - q1)
    assert agent.code_population == 1
    np.testing.assert_allclose(agent.network.templates()[0, 23:], [q1, 1 - q2])

    # Step 3 starts at (8, 6): sonar (1/9, 1/7, 1/7, 1/7, 1/8). Against node 0's state template
    # (s1 ∧ s2: sonar (1/9, 1/8, 1/9, 1/8, 1/8), complements (8/9, 7/8, 7/8, 7/8, 7/8)) the
    # overlap is 0.5972 + (8/9 + 3 · 6/7 + 7/8) + 1 (the bearing) = 5.9325 of |x| = 6: match
    # 0.98876 ≥ ρ^1, so the lookup reads node 0's Q, q1, not the initial 0.5.
    obs = next_obs
    matches = agent.network.match([encoded(obs), np.eye(5)[STRAIGHT], np.ones(2)])
    overlap = (1 / 9 + 1 / 8 + 1 / 9 + 1 / 8 + 1 / 8) + (8 / 9 + 3 * 6 / 7 + 7 / 8) + 1
    assert matches[0, 0] == pytest.approx(overlap / 6)
    q_before = agent.q_values(obs)[STRAIGHT]
    assert q_before == pytest.approx(q1)
    next_obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    assert terminated and info["outcome"] == "success" and reward == 1.0
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    # At a success terminal max Q(s', a') = 1: TD = 1 + 0.5 · 1 − q1. Node 0 resonates again
    # (reward match q1 + (1 − Q_success) = 0.95 ≥ 0.5), so no node is added, and x ∧ w keeps
    # Q = q1 and 1 − Q_success.
    q_success = q1 + 0.1 * (1.0 + 0.5 * 1.0 - q1) * (1 - q1)
    assert agent.code_population == 1
    np.testing.assert_allclose(agent.network.templates()[0, 23:], [q1, 1 - q_success])
    assert agent.q_values(obs)[STRAIGHT] == pytest.approx(q1)


def test_traced_mine_step_uses_zero_at_a_failure_terminal():
    env = minefield()
    agent = greedy_agent(env)
    obs, _ = place(env, start=(8, 8), heading=N, target=(8, 2), mines=[(8, 7)])
    next_obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    assert terminated and info["outcome"] == "mine" and reward == 0.0 and info["polarity"] == 0
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    # max Q(s', a') = 0 at a failure: TD = 0 + 0 − 0.5; Q_new = 0.5 − 0.1 · 0.5 · 0.5 = 0.475.
    np.testing.assert_allclose(agent.network.templates()[0, 23:], [0.475, 0.525])
    # Polarity 0: no reinforcement.
    assert agent.network.confidence[0] == 0.5


def test_traced_timeout_step_bootstraps_from_the_next_state():
    env = minefield(max_steps=1)
    agent = greedy_agent(env)
    obs, _ = place(env, start=(8, 8), heading=N, target=(8, 2))
    next_obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    assert truncated and not terminated and info["outcome"] == "timeout"
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    # Distance 5 -> r = 1/6; a timeout is not terminal: max Q(s', a') = 0.5 (empty network).
    q_new = 0.5 + 0.1 * (1 / 6 + 0.5 * 0.5 - 0.5) * 0.5
    np.testing.assert_allclose(agent.network.templates()[0, 23:], [q_new, 1 - q_new])


def mine_step(env):
    obs, _ = place(env, start=(8, 8), heading=N, target=(8, 2), mines=[(8, 7)])
    return obs, *env.step(STRAIGHT)


def captured_learn_vigilances(agent):
    seen = []
    learn = agent.network.learn_vector

    def spy(x, vigilances, fields, overlaps=None):
        seen.append(tuple(float(v) for v in vigilances))
        return learn(x, vigilances, fields, overlaps)

    agent.network.learn_vector = spy
    return seen


def test_polarized_signal_adapts_before_learn_and_estimated_after():
    env = minefield()
    expected = min(0.5 * 1.0 + 0.5 * 0.95 * 0.475, 1.0)  # eq. (6) from ρ^3 = 1, Q = 0.475
    for signal, learn_vigilance in (("polarized", expected), ("estimated", 1.0)):
        # The spy sits on the Python step's LEARN call, so this agent takes the numpy path;
        # the compiled step does the same (tests/test_compiled_step.py).
        agent = greedy_agent(
            env,
            reward_vigilance_adaptation="downward",
            adaptation_signal=signal,
            search_kernel="numpy",
        )
        seen = captured_learn_vigilances(agent)
        obs, next_obs, reward, terminated, truncated, info = mine_step(env)
        agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
        # PolarizedQ: this LEARN already used the adapted ρ^3. estQ: it used the old ρ^3 and
        # adapted afterwards from the learned Q(s, a) (the same 0.475 here).
        assert seen == [(0.95, 1.0, pytest.approx(learn_vigilance))]
        assert agent.reward_vigilance == pytest.approx(expected)


def test_bireward_raises_vigilance_on_a_bad_step():
    env = minefield()
    agent = greedy_agent(
        env, reward_vigilance_adaptation="bidirectional", initial_reward_vigilance=0.4
    )
    obs, next_obs, reward, terminated, truncated, info = mine_step(env)
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    # Polarity 0 -> ρ^3+ = max(0.5 · 0.4 + 0.5 · 1.05 · 0.475, 0.4) = 0.449375.
    assert agent.reward_vigilance == pytest.approx(0.449375)


def test_qpolar_learns_the_polarized_value():
    env = minefield()
    agent = greedy_agent(env, q_estimate="qpolar")
    obs, next_obs, reward, terminated, truncated, info = mine_step(env)
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    # Q_new = 0.475, polarity 0: Q_g = min(max(0.6125, 0.75), 0.95) = 0.75,
    # Q_b = max(min(0.3625, 0.25), 0.10) = 0.25; the output is Q_b = 0.25.
    assert (agent.qpolar.good, agent.qpolar.bad) == (0.75, 0.25)
    np.testing.assert_allclose(agent.network.templates()[0, 23:], [0.25, 0.75])


def test_certainty_q_adds_nothing_on_a_bad_step_and_caps_a_good_one():
    env = minefield()
    agent = greedy_agent(env, q_estimate="certainty")
    obs, next_obs, reward, terminated, truncated, info = mine_step(env)
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    np.testing.assert_allclose(agent.network.templates()[0, 23:], [0.475, 0.525])
    # A good step: Q_new = 0.5041666 plus ε · C with C = softmax(0.5 · 5 / 0.5)[a] = 1/5.
    agent = greedy_agent(env, q_estimate="certainty")
    obs, _ = place(env, start=(8, 8), heading=N, target=(8, 5))
    next_obs, reward, terminated, truncated, info = env.step(STRAIGHT)
    agent.observe(obs, STRAIGHT, reward, next_obs, terminated, truncated, info)
    q = 0.5 + 0.1 * (1 / 3 + 0.25 - 0.5) * 0.5 + 0.2
    np.testing.assert_allclose(agent.network.templates()[0, 23], q)


# ---------------------------------------------------------------- fast lookups are exact


@pytest.mark.parametrize(
    ("reading", "vigilances"),
    [("paper", (0.95, 1.0, 0.0)), ("hybrid", (0.95, 0.0, 0.0)), ("simulator", (0.0, 0.0, 0.0))],
)
def test_agent_lookups_equal_the_engine_search(reading, vigilances):
    env = minefield()
    agent = make_agent("fl-falcon-polarizedq", env, seed=3, q_lookup=reading)
    agent.learn(env, 60, seed=5)
    net = agent.network
    assert net.n_nodes > 20
    rng = np.random.default_rng(0)
    obs, info = env.reset()
    for _ in range(40):
        x = agent.encoder.encode(obs)
        for a in range(5):
            generic = net.search([x, np.eye(5)[a], np.ones(2)], vigilances, ("state", "action"))
            expected = (
                0.5 if generic.node == UNCOMMITTED else net.readout(generic.node, "reward")[0]
            )
            assert agent.q_values(obs)[a] == expected
        dca = net.search(
            [x, np.ones(5), np.array([1.0, 0.0])], (0.95, 0.0, agent.perform_reward_vigilance)
        )
        assert agent._direct_code_access(obs) == dca.node
        obs, _, terminated, truncated, info = env.step(int(rng.integers(5)))
        if terminated or truncated:
            obs, info = env.reset()


# ---------------------------------------------------------------- presets


def test_presets_are_the_nine_systems():
    assert PRESETS == (
        "td-falcon",
        "td-falcon-rva",
        "fl-falcon-polarizedq",
        "fl-falcon-estq",
        "fl-falcon-certaintyq",
        "td-falcon-qpolar-estq-bilearn",
        "td-falcon-qpolar-estq-bireward",
        "q-learning",
        "monte-carlo",
    )
    assert flfalcon.PRESETS == PRESETS


SWITCHES = ("q_estimate", "reward_vigilance_adaptation", "adaptation_signal", "template_learning")
EXPECTED_SWITCHES = {
    "td-falcon": ("bounded", "none", "polarized", "standard"),
    "td-falcon-rva": ("bounded", "downward", "estimated", "standard"),
    "fl-falcon-polarizedq": ("qpolar", "bidirectional", "polarized", "bidirectional"),
    "fl-falcon-estq": ("qpolar", "bidirectional", "estimated", "bidirectional"),
    "fl-falcon-certaintyq": ("certainty", "bidirectional", "polarized", "bidirectional"),
    "td-falcon-qpolar-estq-bilearn": ("qpolar", "downward", "estimated", "bidirectional"),
    "td-falcon-qpolar-estq-bireward": ("qpolar", "bidirectional", "estimated", "standard"),
}


@pytest.mark.parametrize("name", list(EXPECTED_SWITCHES))
def test_presets_differ_exactly_in_their_switches(name):
    config = preset_config(name).to_dict()
    default = FalconConfig().to_dict()
    assert tuple(config[s] for s in SWITCHES) == EXPECTED_SWITCHES[name]
    changed = {k for k in config if config[k] != default[k]}
    bilearn = EXPECTED_SWITCHES[name][3] == "bidirectional"
    # Besides the switches, only BiLearn's reward learning rate (SPEC §3: β^3 = 0.5) differs.
    assert changed <= set(SWITCHES) | ({"reward_learning_rate"} if bilearn else set())
    assert (config["reward_learning_rate"] == 0.5) == bilearn
    for other in EXPECTED_SWITCHES:
        if other != name:
            assert preset_config(other).to_dict() != config


def test_make_agent_overrides_and_errors():
    env = minefield()
    agent = make_agent("td-falcon", env, state_vigilance=0.9)
    assert isinstance(agent, FalconAgent) and agent.config.state_vigilance == 0.9
    assert isinstance(make_agent("q-learning", env), QLearningAgent)
    assert isinstance(make_agent("monte-carlo", env), RandomAgent)
    with pytest.raises(ValueError, match="unknown preset 'td-falcom'; expected one of td-falcon"):
        make_agent("td-falcom", env)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['rho3'\]"):
        make_agent("td-falcon", env, rho3=0.5)
    with pytest.raises(ValueError, match=r"state_vigilance must lie in \[0, 1\], got 1.5"):
        make_agent("td-falcon", env, state_vigilance=1.5)
    with pytest.raises(ValueError, match="q_estimate must be one of"):
        make_agent("td-falcon", env, q_estimate="fancy")
    assert preset_switches("td-falcon-rva")["reward_vigilance_adaptation"] == "downward"


# ---------------------------------------------------------------- learning is real


def success_late(name, seed, trials=500):
    env = minefield()
    agent = make_agent(name, env, seed=seed)
    history = agent.learn(env, trials, seed=100 + seed)
    return history.column("success")[-100:].mean()


def test_falcon_learns_minefield_far_better_than_random():
    # Three seeds, success rate over trials 401-500. Measured when this test was written:
    # fl-falcon-polarizedq about 0.5-0.6, td-falcon about 0.45, monte-carlo about 0.05-0.07.
    # The margin of 0.15 leaves room for any reasonable change of the code without flakiness;
    # runs are seeded, so a result only changes when the code does.
    seeds = (0, 1, 2)
    random_rate = np.mean([success_late("monte-carlo", s) for s in seeds])
    assert random_rate < 0.2
    for name in ("fl-falcon-polarizedq", "td-falcon"):
        rate = np.mean([success_late(name, s) for s in seeds])
        assert rate > random_rate + 0.15, (name, rate, random_rate)


def test_td_falcon_learns_frozen_lake_better_than_random():
    # A toy-text domain with a Discrete observation (one-hot coded) and no polarity in info.
    # Measured (seeds 0-5), success over the last 100 of 300 trials: td-falcon 0.37, 0.49,
    # 0.51, 0.41, 0.48, 0.44 (seeds 0-2: mean 0.457); random 0.00, 0.01, 0.01, 0.03, 0.00,
    # 0.00 (seeds 0-2: 0.007). The threshold, random + 0.30, sits 0.15 below the measured
    # mean: a run that loses a third of its success fails it.
    def late_success(name, seed):
        env = gym.make("FrozenLake-v1", is_slippery=False, max_episode_steps=100)
        agent = make_agent(name, env, seed=seed)
        return agent.learn(env, 300, seed=seed).column("success")[-100:].mean()

    seeds = (0, 1, 2)
    falcon = np.mean([late_success("td-falcon", s) for s in seeds])
    random = np.mean([late_success("monte-carlo", s) for s in seeds])
    assert falcon > random + 0.30, (falcon, random)


def test_training_history_records():
    env = minefield()
    agent = make_agent("fl-falcon-polarizedq", env, seed=0)
    history = agent.learn(env, 20, seed=1)
    assert len(history) == 20 and [r.trial for r in history] == list(range(1, 21))
    for record in history:
        assert record.outcome in ("success", "mine", "timeout")
        assert record.success == (record.outcome == "success")
        assert 1 <= record.steps <= 30 and 0.0 <= record.exploitation_rate <= 1.0
    epsilons = history.column("epsilon")
    np.testing.assert_allclose(epsilons, 0.5 - 0.0005 * np.arange(20))
    assert history[-1].code_population == agent.code_population
    # Another call continues the trial count.
    assert agent.learn(env, 2)[0].trial == 21
    stopped = agent.learn(env, 10, callback=lambda record: False)
    assert len(stopped) == 1


def test_same_seed_same_history():
    def run():
        env = minefield()
        return make_agent("fl-falcon-polarizedq", env, seed=4).learn(env, 40, seed=9).to_dicts()

    assert run() == run()


def test_rules_are_readable():
    env = minefield()
    agent = make_agent("td-falcon", env, seed=0)
    agent.learn(env, 30, seed=2)
    rules = agent.rules()
    assert len(rules) == agent.code_population
    text = str(rules[0])
    assert text.startswith("IF ") and " THEN action " in text and "Q = " in text
    for rule, template in zip(rules, agent.network.templates(), strict=True):
        assert rule.q_value == template[23]
        assert rule.action == int(np.argmax(template[18:23]))
        for _, low, high in rule.conditions:
            assert low <= high


# ---------------------------------------------------------------- persistence


@pytest.mark.parametrize("name", ["fl-falcon-polarizedq", "td-falcon", "q-learning", "monte-carlo"])
def test_save_load_predicts_identically(tmp_path, name):
    env = minefield()
    agent = make_agent(name, env, seed=1)
    agent.learn(env, 40, seed=3)
    path = agent.save(tmp_path / "model.npz")
    loaded = load_agent(path)
    assert type(loaded) is type(agent) and loaded.preset == name
    assert loaded.code_population == agent.code_population
    if name != "monte-carlo":
        assert loaded.config.to_dict() == agent.config.to_dict()
    obs, info = env.reset()
    for _ in range(100):
        assert loaded.predict(obs, info) == agent.predict(obs, info) or name == "monte-carlo"
        obs, _, terminated, truncated, info = env.step(agent.predict(obs, info))
        if terminated or truncated:
            obs, info = env.reset()
    # Training on from the loaded agent gives the same history as training on the original.
    if name != "monte-carlo":
        env_a, env_b = minefield(), minefield()
        a = agent.learn(env_a, 5, seed=8).to_dicts()
        b = loaded.learn(env_b, 5, seed=8).to_dicts()
        assert a == b


@pytest.fixture
def saved(tmp_path):
    env = minefield()
    agent = make_agent("td-falcon", env, seed=1)
    agent.learn(env, 10, seed=3)
    return agent.save(tmp_path / "model.npz")


def test_truncated_file(saved):
    data = saved.read_bytes()
    saved.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="not a readable flfalcon model file"):
        load_agent(saved)


def test_bit_flipped_file(saved):
    data = bytearray(saved.read_bytes())
    data[len(data) // 3] ^= 0x10
    saved.write_bytes(bytes(data))
    with pytest.raises(ModelFileError):
        load_agent(saved)


def test_other_format_version(tmp_path, saved):
    with np.load(saved) as archive:
        arrays = {k: archive[k] for k in archive.files}
    header = (
        arrays["header"].tobytes().decode().replace('"format_version": 1', '"format_version": 99')
    )
    arrays["header"] = np.frombuffer(header.encode(), dtype=np.uint8)
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(ModelFileError, match="format version 99; this flfalcon reads version 1"):
        load_agent(tmp_path / "v99.npz")


def test_foreign_npz(tmp_path):
    np.savez(tmp_path / "foreign.npz", weights=np.ones(3))
    with pytest.raises(ModelFileError, match="not a flfalcon model file: no 'header'"):
        load_agent(tmp_path / "foreign.npz")


class Boom:
    def __reduce__(self):
        return (exec, ("import pathlib; pathlib.Path('PWNED').write_text('x')",))


def test_pickle_payload_is_never_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # A raw pickle renamed .npz, and an .npz holding an object array.
    (tmp_path / "raw.npz").write_bytes(pickle.dumps(Boom()))
    with pytest.raises(ModelFileError):
        load_agent(tmp_path / "raw.npz")
    with (
        zipfile.ZipFile(tmp_path / "object.npz", "w") as archive,
        archive.open("header.npy", "w") as handle,
    ):
        np.lib.format.write_array(handle, np.array([Boom()], dtype=object), allow_pickle=True)
    with pytest.raises(ModelFileError, match="pickled objects, which are never loaded"):
        load_agent(tmp_path / "object.npz")
    assert not (tmp_path / "PWNED").exists()


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        load_agent(tmp_path / "nothing.npz")


# ---------------------------------------------------------------- bad observations


@pytest.mark.parametrize(
    ("obs", "message"),
    [
        (
            np.zeros(12, dtype=np.float32),
            r"observation has shape \(12,\), the agent expects \(13,\)",
        ),
        (np.full(13, np.nan, dtype=np.float32), "observation has NaN or inf"),
        (np.full(13, 2.0, dtype=np.float32), r"outside the space's bounds \[0.0, 1.0\]"),
        ("north", "observation must be numeric"),
    ],
)
def test_bad_observations_are_named(obs, message):
    env = minefield()
    agent = make_agent("td-falcon", env)
    with pytest.raises(ValueError, match=message):
        agent.act(obs, None)


@pytest.mark.parametrize("name", ["td-falcon", "q-learning", "monte-carlo"])
def test_remembered_valid_observations_do_not_let_bad_ones_through(name):
    """Agents skip re-checking an observation seen before; a changed one is checked afresh."""
    env = minefield()
    agent = make_agent(name, env)
    obs, info = env.reset(seed=0)
    agent.act(obs, info)
    agent.act(obs, info)  # remembered
    bad = obs.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="observation has NaN or inf"):
        agent.act(bad, info)
    # The same bytes read as another dtype are another observation: 1.0 as float32 bytes
    # read as int32 is 1065353216, far outside [0, 1].
    same_bytes = np.ones(13, dtype=np.float32).view(np.int32)
    agent.act(np.ones(13, dtype=np.float32), info)
    with pytest.raises(ValueError, match="outside the space's bounds"):
        agent.act(same_bytes, info)
    with pytest.raises(ValueError, match="outside the space's bounds"):
        agent.observe(obs, 0, 0.0, same_bytes, False, False, info)


def test_non_discrete_action_space_is_refused():
    env = gym.make("MountainCarContinuous-v0")
    with pytest.raises(ValueError, match="needs a Discrete action space, got Box"):
        make_agent("td-falcon", env)


def test_numba_and_numpy_kernels_train_identically():
    from flfalcon.art import kernels

    if not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    runs = []
    for kernel in ("numpy", "numba"):
        env = minefield()
        agent = make_agent("fl-falcon-polarizedq", env, seed=2, search_kernel=kernel)
        runs.append((agent.learn(env, 60, seed=4).to_dicts(), agent.network.templates().copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_q_learning_preset_names_its_own_learning_rate_and_exploration():
    from flfalcon.agents.presets import PRESET_TABLE

    text = PRESET_TABLE["q-learning"].description
    alpha = float(re.search(r"α = ([0-9.]+)", text).group(1))
    assert alpha == QLearningConfig().td_learning_rate != FalconConfig().td_learning_rate
    assert "uniform exploration" in text


def test_q_learning_explores_uniformly_as_the_docs_say():
    env = minefield()
    obs, _ = place(env, start=(8, 8), heading=N, target=(8, 5))
    agent = make_agent("q-learning", env, seed=0, initial_epsilon=1.0, min_epsilon=1.0)
    agent.observe(obs, STRAIGHT, 0.0, obs, True, False, {"polarity": 0, "outcome": "mine"})
    assert agent.q_values(obs)[STRAIGHT] < QLearningConfig().initial_q  # known to fail
    # Still drawn: uniform over all 5 actions (300 draws miss one with p < 1e-28).
    assert {agent.act(obs, {}) for _ in range(300)} == set(range(5))
    docs = Path(__file__).resolve().parents[1] / "docs"
    text = " ".join(" ".join(p.read_text(encoding="utf-8").split()) for p in docs.glob("*.md"))
    assert "Q-learning explores uniformly" in text
    assert 'FALCON\'s default (`exploration = "knowledge_based"`)' in text
