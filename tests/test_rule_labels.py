"""Rules read in the environment's own words: labels from the env, Q also as a return."""

import gymnasium as gym
import numpy as np
import pytest

import flfalcon
from flfalcon.agents.falcon import Rule
from flfalcon.envs.minefield import OBSERVATION_LABELS
from flfalcon.envs.pursuit_evasion_v1 import OBSERVATION_LABELS as OBSERVATION_LABELS_PE


def hand_built_minefield_state():
    """Vehicle at (5, 5) heading north on a 16 x 16 grid, one mine two cells ahead at (5, 3),
    the target due west at (1, 5). By hand: front d = 2 (0.5); left (west) and both diagonals
    reach the edge after 5 cells, so d = 6 (1/6); right (east) after 10 cells, d = 11 (1/11);
    the target's sector is W = 6, relative to heading N = 0: (6 - 0 + 8) % 8 = 6, "left"."""
    env = gym.make("flfalcon/Minefield-v0", n_mines=1)
    obs, info = env.reset(
        seed=0, options={"mines": [(5, 3)], "target": (1, 5), "start": (5, 5), "heading": 0}
    )
    expected = [1 / 6, 1 / 6, 1 / 2, 1 / 6, 1 / 11, 0, 0, 0, 0, 0, 0, 1, 0]
    np.testing.assert_allclose(obs, expected, rtol=1e-6)
    return env, obs


def test_minefield_rules_read_the_sensors_names():
    env, obs = hand_built_minefield_state()
    agent = flfalcon.make_agent("td-falcon", env, seed=0)
    state = agent.encoder.encode(obs)
    agent.network.commit([state, np.eye(5)[2], np.array([0.75, 0.25])])
    (rule,) = agent.rules()
    assert str(rule) == (
        "IF sonar_left = 0.167 AND sonar_front_left = 0.167 AND sonar_front = 0.5 AND "
        "sonar_front_right = 0.167 AND sonar_right = 0.0909 AND bearing = left "
        "THEN action 2 (Q = 0.750, return 0.75)"
    )
    # The paper's domain uses its rewards as they are: the return is Q itself.
    assert rule.q_return == rule.q_value == 0.75


def test_the_labels_survive_a_model_file(tmp_path):
    env, obs = hand_built_minefield_state()
    agent = flfalcon.make_agent("td-falcon", env, seed=0)
    agent.network.commit([agent.encoder.encode(obs), np.eye(5)[4], np.array([0.5, 0.5])])
    agent.save(tmp_path / "m.npz")
    loaded = flfalcon.load_agent(tmp_path / "m.npz")
    assert str(loaded.rules()[0]) == str(agent.rules()[0])
    assert "bearing = left" in str(loaded.rules()[0])


def test_minefield_labels_name_every_component():
    env = gym.make("flfalcon/Minefield-v0")
    assert env.unwrapped.observation_labels == OBSERVATION_LABELS
    assert len(OBSERVATION_LABELS) == env.observation_space.shape[0]
    assert OBSERVATION_LABELS[6] == "bearing=front_right"


def test_q_reads_as_a_return_in_the_env_units_under_a_reward_map():
    """CliffWalking: rewards -1 and -100, γ = 0.9, so a = 0.001, b = 0.1 and the value of no
    further reward is b / (1 - γ) = 1. A node holding Q' = 0.99 is worth (0.99 - 1) / 0.001 =
    -10 in the task's own units."""
    env = gym.make("CliffWalking-v1", max_episode_steps=20)
    agent = flfalcon.make_agent("td-falcon", env, seed=0, reward_range=(-100, 0), discount=0.9)
    state = agent.encoder.encode(36)
    agent.network.commit([state, np.eye(4)[0], np.array([0.99, 0.01])])
    (rule,) = agent.rules()
    assert rule.q_value == pytest.approx(0.99)
    assert rule.q_return == pytest.approx(-10.0)
    assert str(rule) == "IF state = 36 THEN action 0 (Q = 0.990, return -10)"


def test_a_one_hot_label_reads_as_its_value_only_when_set():
    rule = Rule(
        conditions=(("bearing=left", 1.0, 1.0), ("speed", 0.5, 0.5), ("x=y", 0.2, 0.4)),
        action=1,
        q_value=0.5,
        confidence=0.5,
    )
    assert (
        str(rule)
        == "IF bearing = left AND speed = 0.5 AND x=y in [0.2, 0.4] THEN action 1 (Q = 0.500)"
    )


def test_pursuit_evasion_rules_read_its_attributes():
    env = gym.make("flfalcon/PursuitEvasion-v1")
    obs, _ = env.reset(seed=3)
    agent = flfalcon.make_agent("td-falcon", env, seed=0)
    agent.network.commit([agent.encoder.encode(obs), np.eye(8)[0], np.array([0.6, 0.4])])
    text = str(agent.rules()[0])
    bearing = OBSERVATION_LABELS_PE[int(np.flatnonzero(obs[:8])[0])].split("=")[1]
    assert f"enemy_bearing = {bearing} AND enemy_range = " in text
    assert "shelter_a_range = " in text and "x[" not in text
