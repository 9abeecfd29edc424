"""learn's budgets (trials or total_timesteps), its callbacks argument, and bad step returns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from flfalcon.agents import make_agent


class FixedLengthEnv(gym.Env):
    """Every episode lasts ``length`` steps, reward 1 a step."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, length: int = 4) -> None:
        self.length = length
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        return 0, 1.0, self.t >= self.length, False, {}


class OddStepEnv(FixedLengthEnv):
    """A step that returns what ``result`` gives."""

    def __init__(self, result) -> None:
        super().__init__()
        self.result = result

    def step(self, action):
        return self.result


@pytest.mark.parametrize("preset", ["td-falcon", "q-learning", "monte-carlo"])
def test_trial_budget(preset):
    env = FixedLengthEnv(4)
    history = make_agent(preset, env).learn(env, trials=3)
    assert len(history) == 3 and [r.steps for r in history] == [4, 4, 4]


@pytest.mark.parametrize("preset", ["td-falcon", "q-learning", "monte-carlo"])
def test_step_budget_completes_the_last_trial(preset):
    env = FixedLengthEnv(4)
    agent = make_agent(preset, env)
    # 10 steps: trials of 4 steps reach 12 >= 10 in the third, which is played to its end.
    history = agent.learn(env, total_timesteps=10)
    assert [r.steps for r in history] == [4, 4, 4]
    # A budget met exactly stops there; a budget of one step plays one whole trial.
    assert sum(r.steps for r in agent.learn(env, total_timesteps=8)) == 8
    assert [r.steps for r in agent.learn(env, total_timesteps=1)] == [4]
    assert len(agent.learn(env, total_timesteps=0)) == 0
    # Records keep counting trials over calls.
    assert agent.learn(env, trials=1)[0].trial == 7


def test_step_budget_is_the_same_training_as_the_trials_it_spans():
    env = gym.make("FrozenLake-v1", is_slippery=False)
    by_trials = make_agent("td-falcon", env, seed=2).learn(env, trials=30, seed=1)
    steps = sum(r.steps for r in by_trials)
    by_steps = make_agent("td-falcon", env, seed=2).learn(env, total_timesteps=steps, seed=1)
    assert by_steps.to_dicts() == by_trials.to_dicts()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({}, "exactly one budget.*neither"),
        ({"trials": 2, "total_timesteps": 10}, "exactly one budget.*both"),
        ({"trials": 2.9}, "trials must be a non-negative integer, got 2.9"),
        ({"trials": "2"}, "trials must be a non-negative integer, got '2'"),
        ({"trials": True}, "trials must be a non-negative integer"),
        ({"trials": -1}, "trials must be a non-negative integer"),
        ({"total_timesteps": 1e3}, "total_timesteps must be a non-negative integer"),
    ],
)
def test_budget_errors(kwargs, message):
    env = FixedLengthEnv()
    agent = make_agent("q-learning", env)
    with pytest.raises(ValueError, match=message):
        agent.learn(env, **kwargs)
    assert agent._trials_done == 0  # refused before any trial


def test_old_style_callbacks_and_lists():
    env = FixedLengthEnv()
    agent = make_agent("q-learning", env)
    seen = []
    history = agent.learn(env, trials=5, callback=lambda r: seen.append(r.trial))
    assert seen == [1, 2, 3, 4, 5] and len(history) == 5
    # A list: each sees every trial; training stops once any returns False.
    a, b = [], []

    def stop_at_two(record):
        b.append(record.trial)
        return record.trial < 7

    history = agent.learn(env, trials=5, callback=[a.append, stop_at_two])
    assert [r.trial for r in history] == [6, 7]
    assert [r.trial for r in a] == [6, 7] and b == [6, 7]
    with pytest.raises(ValueError, match="callback must be a function"):
        agent.learn(env, trials=1, callback=42)


# ---------------------------------------------------------------- what a step returns


def test_step_info_none_is_an_empty_info():
    env = OddStepEnv((0, 1.0, True, False, None))
    history = make_agent("td-falcon", env).learn(env, trials=2)
    assert [r.steps for r in history] == [1, 1]


@pytest.mark.parametrize(
    ("result", "message"),
    [
        ((0, 1.0, True, {}), r"got a 4-tuple \(the old Gym API"),
        (None, "got None"),
        ((0, 1.0, np.array([True, False]), False, {}), "terminated must be one boolean.*vector"),
        ((0, 1.0, False, "yes", {}), "truncated must be one boolean"),
    ],
)
@pytest.mark.parametrize("preset", ["td-falcon", "q-learning"])
def test_bad_step_returns_are_named(result, message, preset):
    env = OddStepEnv(result)
    with pytest.raises(ValueError, match=message):
        make_agent(preset, env).learn(env, trials=1)


class OldResetEnv(FixedLengthEnv):
    """The old Gym API's reset: the observation alone."""

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0


def test_a_reset_without_info_is_named():
    env = OldResetEnv()
    with pytest.raises(ValueError, match=r"env.reset must return \(obs, info\), got int"):
        make_agent("q-learning", env).learn(env, trials=1)


def test_multidiscrete_hint_names_vector_envs():
    env = FixedLengthEnv()
    env.action_space = gym.spaces.MultiDiscrete([2, 2])
    with pytest.raises(ValueError, match="vector env"):
        make_agent("td-falcon", env)


def test_sb3_learn_takes_both_budgets():
    pytest.importorskip("stable_baselines3")
    env = gym.make("CartPole-v1")
    agent = make_agent("sb3-dqn", env, seed=0, learning_starts=10_000)
    history = agent.learn(env, total_timesteps=60, seed=0)
    steps = [r.steps for r in history]
    assert sum(steps) >= 60 > sum(steps[:-1])  # the episode that reached 60, played to its end
    assert len(agent.learn(env, trials=2)) == 2
    with pytest.raises(ValueError, match="exactly one budget"):
        agent.learn(env)
    with pytest.raises(ValueError, match="trials must be a non-negative integer, got 2.9"):
        agent.learn(env, trials=2.9)
