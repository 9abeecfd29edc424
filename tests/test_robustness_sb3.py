"""Robustness of the Stable-Baselines3 adapter: the step cap, bad sizes, ``normalize``.

Listed in ``docs/reliability.md``. Budgets are tiny (a few hundred steps, 8-unit networks), so
the file takes seconds once torch is imported. It is skipped when the ``sb3`` extra is not
installed.
"""

from __future__ import annotations

import time

import gymnasium as gym
import pytest

pytest.importorskip("stable_baselines3", reason="the sb3 extra is not installed")
pytest.importorskip("sb3_contrib", reason="the sb3 extra is not installed")

from flfalcon.agents import make_agent  # noqa: E402
from flfalcon.agents.base import DEFAULT_MAX_TRIAL_STEPS  # noqa: E402
from flfalcon.cli import main  # noqa: E402

TINY_NET = {"net_arch": [8]}
#: DQN that takes steps but never trains (learning starts after the test): cheap steps.
IDLE_DQN = {"learning_starts": 10**6, "buffer_size": 100, "policy_kwargs": TINY_NET}
TINY_PPO = {"n_steps": 64, "batch_size": 32, "n_epochs": 1, "policy_kwargs": TINY_NET}


class StepBudget(gym.Wrapper):
    """Fails the test, instead of hanging it, if an episode runs on past ``limit`` steps."""

    def __init__(self, env: gym.Env, limit: int) -> None:
        super().__init__(env)
        self.limit, self.steps = limit, 0

    def step(self, action):
        self.steps += 1
        if self.steps > self.limit:
            raise AssertionError(f"more than {self.limit} steps: the step cap did not apply")
        return self.env.step(action)


def endless_env(limit: int = 3 * DEFAULT_MAX_TRIAL_STEPS) -> gym.Env:
    """CliffWalking, which has no time limit: a poor policy can walk for ever."""
    env = gym.make("CliffWalking-v1")
    assert env.spec.max_episode_steps is None
    return StepBudget(env, limit)


@pytest.mark.parametrize(("preset", "overrides"), [("sb3-dqn", IDLE_DQN), ("sb3-ppo", TINY_PPO)])
def test_sb3_learners_end_endless_episodes_at_the_default_step_cap(preset, overrides, monkeypatch):
    from flfalcon.agents import base

    # The cap is DEFAULT_MAX_TRIAL_STEPS (1,000); a smaller one keeps the test to 50 steps.
    assert DEFAULT_MAX_TRIAL_STEPS == 1000
    monkeypatch.setattr(base, "DEFAULT_MAX_TRIAL_STEPS", 25)
    env = endless_env(limit=75)
    agent = make_agent(preset, env, seed=0, **overrides)
    history = agent.learn(env, 2, seed=0)
    assert [(r.steps, r.outcome) for r in history] == [(25, "timeout"), (25, "timeout")]


def test_sb3_learn_takes_max_trial_steps_and_a_step_budget():
    env = endless_env(limit=200)
    agent = make_agent("sb3-dqn", env, seed=0, **IDLE_DQN)
    history = agent.learn(env, 3, max_trial_steps=7, seed=0)
    assert [r.steps for r in history] == [7, 7, 7]  # the goal is 13 steps away at least
    assert history.records[0].outcome == "timeout"
    history = agent.learn(env, total_timesteps=30, max_trial_steps=7)
    assert 4 <= len(history) <= 30 and all(r.steps <= 7 for r in history)
    with pytest.raises(ValueError, match="exactly one budget"):
        agent.learn(env, trials=2, total_timesteps=10)
    with pytest.raises(ValueError, match="max_trial_steps must be a positive integer"):
        agent.learn(env, 2, max_trial_steps=0)


def test_an_env_with_a_time_limit_keeps_its_own():
    env = gym.make("CliffWalking-v1", max_episode_steps=5)
    agent = make_agent("sb3-dqn", env, seed=0, **IDLE_DQN)
    assert {r.steps for r in agent.learn(env, 3, seed=0)} == {5}


@pytest.mark.parametrize(
    ("env_id", "preset", "overrides", "message"),
    [
        ("CartPole-v1", "sb3-dqn", {"buffer_size": 1e12}, "buffer_size must be a positive integer"),
        (
            "CartPole-v1",
            "sb3-dqn",
            {"buffer_size": 10**12},
            r"would need at least [\d,.]+ GB of memory \(a replay buffer of 1,000,000,000,000 "
            r"transitions",
        ),
        (
            "CartPole-v1",
            "sb3-ppo",
            {"policy_kwargs": {"net_arch": [-4]}},
            r"policy_kwargs.net_arch must be a list of positive integers .*got \[-4\]",
        ),
        (
            "CartPole-v1",
            "sb3-ppo",
            {"policy_kwargs": {"net_arch": [200000, 200000]}},
            r"would need at least [\d,.]+ GB of memory .*networks of 80,003,000,003 parameters",
        ),
        ("Blackjack-v1", "sb3-dqn", {}, r"preset 'sb3-dqn': Tuple\(.*is not supported"),
        ("CartPole-v1", "sb3-dqn", {"train_freq": 0}, "train_freq must be a positive integer"),
        ("CartPole-v1", "sb3-dqn", {"train_freq": [2, "week"]}, "train_freq must be"),
        ("CartPole-v1", "sb3-ppo", {"n_epochs": 0}, "n_epochs must be a positive integer, got 0"),
        ("CartPole-v1", "sb3-ppo", {"n_steps": True}, "n_steps must be a positive integer"),
        ("CartPole-v1", "sb3-dqn", {"gradient_steps": 0}, "gradient_steps must be"),
        ("CartPole-v1", "sb3-ppo", {"normalize": "false"}, "normalize must be true or false"),
        ("CartPole-v1", "sb3-ppo", {"normalize": 1}, "normalize must be true or false"),
    ],
)
def test_bad_sb3_sizes_are_one_value_error_before_anything_is_allocated(
    env_id, preset, overrides, message
):
    env = gym.make(env_id)
    started = time.perf_counter()
    with pytest.raises(ValueError, match=message):
        make_agent(preset, env, seed=0, **overrides)
    assert time.perf_counter() - started < 30  # nothing of that size was allocated


def test_normalize_is_on_only_when_it_is_true():
    from stable_baselines3.common.vec_env import VecNormalize

    env = gym.make("CartPole-v1")
    off = make_agent("sb3-ppo", env, seed=0, normalize=False, **TINY_PPO)
    on = make_agent("sb3-ppo", env, seed=0, normalize=True, **TINY_PPO)
    assert not isinstance(off.model.get_env(), VecNormalize)
    assert isinstance(on.model.get_env(), VecNormalize)


def test_bad_sb3_settings_on_the_command_line_are_one_line(tmp_path, capsys):
    status = main(
        [
            "train", "Blackjack-v1", "--agent", "sb3-dqn", "--trials", "1",
            "--save", str(tmp_path / "m.npz"),
        ]
    )  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1, err
    assert "observation space is not supported" in err[0]
    status = main(
        [
            "train", "CartPole-v1", "--agent", "sb3-ppo", "--trials", "1",
            "--save", str(tmp_path / "m.npz"), "--param", '{"normalize": "off"}',
        ]
    )  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and err == [
        "flfalcon train: error: normalize must be true or false, got 'off'"
    ]
