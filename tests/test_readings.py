"""The readings the paper leaves open (issue 15), each pinned on a hand-built network."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from flfalcon.agents import FalconConfig, QLearningConfig, make_agent

STRAIGHT = 2
LEFT = 0
# A minefield observation: 5 sonar values, then the 8-way one-hot bearing (north here).
S = np.array([0.1, 0.125, 0.1, 0.125, 0.125, 1, 0, 0, 0, 0, 0, 0, 0], dtype=np.float32)
S_NEXT = np.array([0.1, 0.125, 0.2, 0.125, 0.125, 1, 0, 0, 0, 0, 0, 0, 0], dtype=np.float32)
# Far from S: other sonar values and bearing north-east. Overlap with S's template:
# 5 - Σ|x - w| = 5 - 1.0 = 4 of |x| = 6, so its state match is 4/6 < ρ^1 = 0.95.
FAR = np.array([0.6, 0.125, 0.6, 0.125, 0.125, 0, 1, 0, 0, 0, 0, 0, 0], dtype=np.float32)
GOOD = {"polarity": 1, "action_mask": np.ones(5, dtype=bool)}
# One learning step from an empty network: Q = 0.5 everywhere, r = 1/3, γ = 0.5, α = 0.1:
# TD = 1/3 + 0.25 - 0.5 = 1/12, Q_new = 0.5 + 0.1 · (1/12) · 0.5.
Q1 = 0.5 + 0.1 * (1 / 3 + 0.5 * 0.5 - 0.5) * 0.5


def env():
    return gym.make("flfalcon/Minefield-v0")


def one_node_agent(**overrides):
    """td-falcon after one step that committed a single node, of (S, straight), Q = Q1."""
    agent = make_agent("td-falcon", env(), seed=0, initial_epsilon=0.0, **overrides)
    agent.observe(S, STRAIGHT, 1 / 3, S_NEXT, False, False, GOOD)
    assert agent.code_population == 1
    assert agent.network.templates()[0, -2] == pytest.approx(Q1)
    return agent


def test_the_defaults_are_the_papers_readings():
    config = FalconConfig()
    assert (config.q_lookup, config.exploration, config.age_unit) == (
        "paper",
        "knowledge_based",
        "trials",
    )
    # Where only the 2008 simulator decides (the bearing is copied), or neither does.
    assert (config.one_hot_coding, config.reinforce_new_nodes) == ("plain", True)
    assert config.terminal_update == "bootstrap"


def test_paper_lookup_reads_only_nodes_of_the_asked_action():
    agent = one_node_agent(q_lookup="paper")
    # Vigilance (ρ^1, 1, 0): only the straight node's own action can resonate; every other
    # action of S has no node of its own, so it reads the initial Q.
    np.testing.assert_allclose(agent.q_values(S), [0.5, 0.5, Q1, 0.5, 0.5])
    np.testing.assert_allclose(agent.q_values(FAR), [0.5] * 5)


def test_hybrid_lookup_reads_another_actions_node_at_the_same_state():
    agent = one_node_agent(q_lookup="hybrid")
    # Vigilance (ρ^1, 0, 0): the straight node passes the state vigilance for any action, and
    # its choice 1/3 · 6/6.1 = 0.328 beats the uncommitted node's
    # 1/3 · 6/18.1 + 1/3 · 1/5.1 = 0.176.
    np.testing.assert_allclose(agent.q_values(S), [Q1] * 5)
    # FAR fails ρ^1 (match 4/6), so every action reads the initial Q.
    np.testing.assert_allclose(agent.q_values(FAR), [0.5] * 5)


def test_simulator_lookup_takes_the_nearest_node_whatever_the_state():
    agent = one_node_agent(q_lookup="simulator")
    np.testing.assert_allclose(agent.q_values(S), [Q1] * 5)
    # Vigilance 0 everywhere: at FAR the node's choice for another action is 1/3 · 4/6.1 =
    # 0.219 > 0.176, the uncommitted node's, so it still wins.
    np.testing.assert_allclose(agent.q_values(FAR), [Q1] * 5)


def test_one_hot_coding_complement_codes_the_bearing_too():
    plain = make_agent("td-falcon", env(), one_hot_coding="plain")
    complement = make_agent("td-falcon", env(), one_hot_coding="complement")
    assert plain.encoder.size == 18 and complement.encoder.size == 26
    x = complement.encoder.encode(S)
    # 13 scaled values then their 13 complements: the bearing north is 1 and its complement 0.
    np.testing.assert_allclose(x[:13], S)
    np.testing.assert_allclose(x[13:], 1.0 - S)


def test_age_unit_steps_ages_every_node_once_a_learning_step():
    steps = one_node_agent(age_unit="steps")
    trials = one_node_agent(age_unit="trials")
    assert steps.network.age.tolist() == [1] and trials.network.age.tolist() == [0]
    for agent in (steps, trials):
        agent.observe(S_NEXT, LEFT, 1 / 3, S, False, False, GOOD)  # commits a second node
        agent.end_trial()
    # steps: node 0 aged at both steps, node 1 at its own; trials: once each, at end_trial.
    assert steps.network.age.tolist() == [2, 1]
    assert trials.network.age.tolist() == [1, 1]
    # Confidence decays once a trial in both units: node 0 was reinforced to 0.75.
    np.testing.assert_allclose(steps.network.confidence, trials.network.confidence)
    assert steps.network.confidence[0] == pytest.approx(0.75 * (1 - 0.0005))


def test_new_nodes_are_reinforced_only_when_told():
    assert one_node_agent(reinforce_new_nodes=True).network.confidence[0] == 0.75
    assert one_node_agent(reinforce_new_nodes=False).network.confidence[0] == 0.5


@pytest.mark.parametrize(
    ("update", "success", "expected"),
    [
        # Through (2)(3): TD = r + γ·1 - 0.5 at a success, 0 + 0 - 0.5 at a failure.
        ("bootstrap", True, 0.5 + 0.1 * (1.0 + 0.5 - 0.5) * 0.5),
        ("bootstrap", False, 0.5 + 0.1 * (0.0 - 0.5) * 0.5),
        # The pack's assignment: the terminal value itself.
        ("assign", True, 1.0),
        ("assign", False, 0.0),
    ],
)
def test_terminal_update(update, success, expected):
    agent = make_agent("td-falcon", env(), seed=0, terminal_update=update)
    info = {"polarity": int(success), "outcome": "success" if success else "mine"}
    agent.observe(S, STRAIGHT, 1.0 if success else 0.0, S_NEXT, True, False, info)
    assert agent.network.templates()[0, -2] == pytest.approx(expected)


def test_knowledge_based_exploration_avoids_actions_known_to_fail():
    agent = make_agent(
        "td-falcon", env(), seed=0, exploration="knowledge_based", initial_epsilon=1.0
    )
    # A mine straight ahead: Q(S, straight) = 0.5 - 0.1 · 0.5 · 0.5 = 0.475 < 0.5.
    agent.observe(S, STRAIGHT, 0.0, S_NEXT, True, False, {"polarity": 0, "outcome": "mine"})
    assert agent.q_values(S)[STRAIGHT] == pytest.approx(0.475)
    chosen = {agent.act(S, {"action_mask": np.ones(5, dtype=bool)}) for _ in range(300)}
    assert chosen == {0, 1, 3, 4}
    # Uniform exploration still tries it: 300 draws miss one of 5 actions with p < 1e-28.
    uniform = make_agent("td-falcon", env(), seed=0, initial_epsilon=1.0, exploration="uniform")
    uniform.observe(S, STRAIGHT, 0.0, S_NEXT, True, False, {"polarity": 0, "outcome": "mine"})
    assert {uniform.act(S, {"action_mask": np.ones(5, dtype=bool)}) for _ in range(300)} == {
        0,
        1,
        2,
        3,
        4,
    }


def test_knowledge_based_exploration_keeps_every_valid_action_when_all_fail():
    agent = make_agent(
        "td-falcon", env(), seed=0, exploration="knowledge_based", initial_epsilon=1.0
    )
    mask = np.array([True, False, True, False, False])  # left and straight are valid
    for action in (LEFT, STRAIGHT):  # a mine either way: each Q(S, a) = 0.475 < 0.5
        agent.observe(S, action, 0.0, S_NEXT, True, False, {"polarity": 0, "outcome": "mine"})
    np.testing.assert_allclose(agent.q_values(S)[[LEFT, STRAIGHT]], [0.475, 0.475])
    # Both stay; 100 draws miss one of two actions with p = 2 · 0.5^100.
    assert {agent.act(S, {"action_mask": mask}) for _ in range(100)} == {LEFT, STRAIGHT}


def test_q_learning_has_its_own_learning_rate_the_simulators():
    assert QLearningConfig().td_learning_rate == 0.5
    agent = make_agent("q-learning", env(), seed=0)
    agent.observe(S, STRAIGHT, 1 / 3, S_NEXT, False, False, GOOD)
    # Q = 0.5 + 0.5 · (1/3 + 0.5 · 0.5 - 0.5).
    assert agent.q_values(S)[STRAIGHT] == pytest.approx(0.5 + 0.5 * (1 / 3 + 0.25 - 0.5))


@pytest.mark.parametrize(
    ("name", "bad"),
    [
        ("q_lookup", "nearest"),
        ("one_hot_coding", "none"),
        ("age_unit", "seconds"),
        ("terminal_update", "skip"),
        ("exploration", "boltzmann"),
        ("reinforce_new_nodes", 1),
    ],
)
def test_each_reading_refuses_an_unknown_value(name, bad):
    with pytest.raises(ValueError, match=name):
        FalconConfig(**{name: bad})


def test_a_saved_config_without_the_new_readings_keeps_release_0_1s():
    data = FalconConfig().to_dict()
    for name in ("q_lookup", "one_hot_coding", "age_unit", "reinforce_new_nodes"):
        del data[name]
    del data["terminal_update"], data["exploration"]
    old = FalconConfig.from_dict(data)
    assert old.q_lookup == "hybrid" and old.exploration == "uniform"
    assert FalconConfig.from_dict(FalconConfig().to_dict()) == FalconConfig()


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
@pytest.mark.parametrize(
    ("reward_range", "reward", "expected"),
    [
        # No map: the value of no further reward is 0, so Q_new = r + γ · 0 = r.
        (None, 0.7, 0.7),
        # reward_range (-1, 1), γ = 0.5: a = 0.5 / 2 = 0.25, b = 0.25; r = 1 maps to 0.5 and
        # no further reward to b / (1 - γ) = 0.5, so Q_new = 0.5 + 0.5 · 0.5 = 0.75, the
        # mapped return a · 1 + b / (1 - γ).
        ((-1.0, 1.0), 1.0, 0.75),
    ],
)
def test_assigned_terminal_q_keeps_the_last_reward_with_no_further_reward(
    kernel, reward_range, reward, expected
):
    agent = make_agent(
        "td-falcon",
        env(),
        seed=0,
        terminal_update="assign",
        terminal_values="no_further_reward",
        reward_range=reward_range,
        search_kernel=kernel,
    )
    agent.observe(S, STRAIGHT, reward, S_NEXT, True, False, {"outcome": "success"})
    assert agent.network.templates()[0, -2] == pytest.approx(expected)
