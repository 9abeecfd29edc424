"""The graded polarization parameters (beyond the paper), by hand, in both agent paths."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flfalcon.agents import FalconConfig, make_agent
from flfalcon.agents.falcon import FalconAgent
from flfalcon.art import kernels
from flfalcon.rules import QPolarState, polarized_q, qpolar_step
from flfalcon.rules.polarity import MissingPolarityWarning, advantage_polarity
from flfalcon.rules.polarization import graded_polarization
from flfalcon.rules.reward_vigilance import commit_tolerant_vigilance

KERNELS = [
    "numpy",
    pytest.param("numba", marks=pytest.mark.skipif(not kernels.AVAILABLE, reason="numba")),
]

# ---------------------------------------------------------------- the rules


def test_graded_polarization_by_hand():
    assert graded_polarization(0.6, 0.95, 0.5) == pytest.approx(0.775)
    assert graded_polarization(0.6, 0.25, 0.2) == pytest.approx(0.53)
    assert graded_polarization(0.6, 0.95, 0.0) == 0.6  # bounded Q-learning alone


def test_full_strength_is_eq_4_bit_for_bit():
    # 0.1 + (0.45 - 0.1) is 0.44999999999999996 in floating point: κ = 1 must not compute it.
    assert 0.1 + 1.0 * (0.45 - 0.1) != 0.45
    assert graded_polarization(0.1, 0.45, 1.0) == 0.45


@given(
    q_new=st.floats(0, 1),
    good=st.floats(0.6, 0.95),
    bad=st.floats(0.1, 0.45),
    polarity=st.sampled_from([0, 1]),
)
def test_full_strength_gives_qpolar_step_exactly(q_new, good, bad, polarity):
    state, value = qpolar_step(QPolarState(good, bad), q_new, polarity, margin=0.1)
    assert graded_polarization(q_new, value, 1.0) == value
    assert value == polarized_q(polarity, state.good, state.bad)


def test_commit_tolerant_vigilance_by_hand():
    assert commit_tolerant_vigilance(0.9, 0.2) == pytest.approx(0.8)
    assert commit_tolerant_vigilance(0.5, 0.2) == 0.5
    assert commit_tolerant_vigilance(0.9, 0.0) == 0.9  # the paper's ρ^3
    assert commit_tolerant_vigilance(0.9, 1.0) == 0.0


def test_advantage_polarity_by_hand():
    # r + γ max Q(s', ·) = 0.1 + 0.9 · 0.8 = 0.82 against V(s).
    assert advantage_polarity(0.1, 0.8, 0.9, 0.81) == 1
    assert advantage_polarity(0.1, 0.8, 0.9, 0.83) == 0
    assert advantage_polarity(0.5, 0.5, 0.5, 0.75) == 1  # equal: as good as the best known


def test_the_new_parameters_are_checked():
    with pytest.raises(ValueError, match=r"polarization_strength must lie in \[0, 1\]"):
        FalconConfig(polarization_strength=1.5)
    with pytest.raises(ValueError, match=r"reward_commit_tolerance must lie in \[0, 1\]"):
        FalconConfig(reward_commit_tolerance=-0.1)
    with pytest.raises(ValueError, match="qpolar_scope must be one of"):
        FalconConfig(qpolar_scope="node")
    with pytest.raises(ValueError, match="polarity_rule must be one of"):
        FalconConfig(polarity_rule="return")


# ---------------------------------------------------------------- one agent step, both paths


def agent(kernel, **config):
    return FalconAgent(
        gym.spaces.Discrete(4),
        gym.spaces.Discrete(2),
        FalconConfig(search_kernel=kernel, **config),
        seed=0,
    )


@pytest.mark.parametrize("kernel", KERNELS)
def test_strength_moves_the_learned_q_part_way(kernel):
    # Empty network, Table I: Q(s, a) = Q(s', ·) = 0.5; r = 1: TD = 1 + 0.5 · 0.5 - 0.5 = 0.75,
    # Q_new = 0.5 + 0.1 · 0.75 · 0.5 = 0.5375. QPolar: Q_g = max((0.75 + 0.5375) / 2, 0.25 + 0.5)
    # = 0.75; polarity 1 gives Q_pol = 0.75. κ = 0.5: 0.5375 + 0.5 (0.75 - 0.5375) = 0.64375.
    a = agent(kernel, q_estimate="qpolar", polarization_strength=0.5)
    a.observe(0, 1, 1.0, 1, False, False, {"polarity": 1})
    assert a.q_values(0)[1] == pytest.approx(0.64375, abs=1e-12)
    full = agent(kernel, q_estimate="qpolar")
    full.observe(0, 1, 1.0, 1, False, False, {"polarity": 1})
    assert full.q_values(0)[1] == 0.75


@pytest.mark.parametrize("kernel", KERNELS)
def test_strength_grades_certainty_q_too(kernel):
    # Certainty-Q (5) on an empty network: C(s, 1) = 1/2 (both actions read 0.5), so
    # Q_pol = min(0.5375 + 0.5, 0.95) = 0.95; κ = 0.2: 0.5375 + 0.2 (0.95 - 0.5375) = 0.62.
    a = agent(kernel, q_estimate="certainty", polarization_strength=0.2)
    a.observe(0, 1, 1.0, 1, False, False, {"polarity": 1})
    assert a.q_values(0)[1] == pytest.approx(0.62, abs=1e-12)


@pytest.mark.parametrize("kernel", KERNELS)
def test_commit_tolerance_decides_the_second_node(kernel):
    # Fixed ρ^3 = 0.99 in LEARN. Step 1 commits (s=0, a=0) with Q = 0.5375 (as above). Step 2,
    # the same (s, a), r = 1, a new s': TD = 1.25 - 0.5375 = 0.7125, Q_new = 0.5375 + 0.1 ·
    # 0.7125 · 0.4625 = 0.57045...: the node's reward match is 1 - 0.03295 < 0.99, so the
    # paper's LEARN commits a second node; with τ = 0.05 (ρ^3 = 0.95) the node resonates.
    counts = {}
    for tolerance in (0.0, 0.05):
        a = agent(kernel, learn_reward_vigilance=0.99, reward_commit_tolerance=tolerance)
        a.observe(0, 0, 1.0, 1, False, False, {"polarity": 1})
        a.observe(0, 0, 1.0, 2, False, False, {"polarity": 1})
        counts[tolerance] = a.code_population
    assert counts == {0.0: 2, 0.05: 1}


@pytest.mark.parametrize("kernel", KERNELS)
def test_advantage_polarity_in_the_step(kernel):
    # Step 1 gives (s=0, a=0) Q_g = 0.75 (polarity 1 from the env). Step 2 takes a=1 at s=0 with
    # r = 0.4 and no polarity: Q(s, 1) = 0.5, Q(s', ·) = 0.5, target 0.4 + 0.25 = 0.65. The TD
    # error, 0.15, is positive (polarity 1, Q_g = 0.75); against V(s) = 0.75 it falls short
    # (polarity 0, Q_b = 0.25: Q_b = max(min((0.25 + 0.5075) / 2, 0.75 - 0.5), 0.1)).
    learned = {}
    for rule in ("td_error", "advantage"):
        a = agent(kernel, q_estimate="qpolar", polarity_rule=rule)
        a.observe(0, 0, 1.0, 1, False, False, {"polarity": 1})
        a.observe(0, 1, 0.4, 2, False, False, {})
        learned[rule] = a.q_values(0)[1]
    assert learned == {"td_error": 0.75, "advantage": 0.25}


@pytest.mark.parametrize("kernel", KERNELS)
def test_running_values_per_state_action(kernel):
    # initial_q = 0.9: Q_new = 0.9 + 0.1 (1 + 0.45 - 0.9) 0.1 = 0.9055 at every first visit.
    # Step 1 moves Q_g to (0.75 + 0.9055) / 2 = 0.82775 and Q_b to 0.82775 - 0.5 = 0.32775.
    # Step 2 at another state: the agent's one pair gives Q_g = (0.82775 + 0.9055) / 2
    # = 0.866625; a pair per (state, action) starts afresh and gives 0.82775 again.
    learned = {}
    for scope in ("agent", "state_action"):
        a = agent(kernel, q_estimate="qpolar", initial_q=0.9, qpolar_scope=scope)
        a.observe(0, 0, 1.0, 1, False, False, {"polarity": 1})
        a.observe(2, 0, 1.0, 3, False, False, {"polarity": 1})
        learned[scope] = (a.q_values(0)[0], a.q_values(2)[0])
    assert learned["agent"] == pytest.approx((0.82775, 0.866625), abs=1e-12)
    assert learned["state_action"] == pytest.approx((0.82775, 0.82775), abs=1e-12)


# ---------------------------------------------------------------- whole runs, both paths


def whole_run(env_id, env_kwargs, kernel, trials, **overrides):
    env = gym.make(env_id, **env_kwargs)
    agent = make_agent("fl-falcon-polarizedq", env, seed=11, search_kernel=kernel, **overrides)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MissingPolarityWarning)
        history = agent.learn(env, trials, seed=5)
    network = agent.network.get_state()
    return {
        "records": [dataclasses.astuple(r) for r in history],
        **{name: array.tobytes() for name, array in network.items()},
        "qpolar": agent.qpolar,
        "reward_vigilance": agent.reward_vigilance.hex(),
    }


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba")
@pytest.mark.parametrize(
    ("env_id", "env_kwargs", "trials", "overrides"),
    [
        (
            "CliffWalking-v1",
            {"max_episode_steps": 100},
            30,
            {"polarization_strength": 0.3, "reward_commit_tolerance": 0.2},
        ),
        ("CliffWalking-v1", {"max_episode_steps": 100}, 30, {"polarity_rule": "advantage"}),
        ("flfalcon/Minefield-v0", {}, 100, {"qpolar_scope": "state_action"}),
        (
            "flfalcon/Minefield-v0",
            {},
            100,
            {"polarization_strength": 0.5, "reward_commit_tolerance": 0.05},
        ),
    ],
)
def test_the_compiled_step_trains_every_new_parameter_identically(
    env_id, env_kwargs, trials, overrides
):
    compiled = whole_run(env_id, env_kwargs, "numba", trials, **overrides)
    reference = whole_run(env_id, env_kwargs, "numpy", trials, **overrides)
    assert len(compiled["records"]) == trials
    for key in reference:
        assert compiled[key] == reference[key], f"{overrides}: {key} differs"


def test_saving_per_state_action_running_values_warns_that_they_are_not_kept(tmp_path):
    a = agent("numpy", q_estimate="qpolar", initial_q=0.9, qpolar_scope="state_action")
    a.observe(0, 0, 1.0, 1, False, False, {"polarity": 1})
    with pytest.warns(RuntimeWarning, match="not its 1 per-\\(state, action\\) running values"):
        a.save(tmp_path / "sa.npz")
    plain = agent("numpy", q_estimate="qpolar", initial_q=0.9)
    plain.observe(0, 0, 1.0, 1, False, False, {"polarity": 1})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the agent's one pair is saved: no warning
        plain.save(tmp_path / "agent.npz")
