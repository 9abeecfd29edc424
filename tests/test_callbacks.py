"""The callbacks of learn: a stop, an evaluation with its best model, a CSV, TensorBoard events."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest

import flfalcon
from flfalcon.agents import make_agent
from flfalcon.callbacks import (
    METRIC_KEYS,
    BaseCallback,
    CallbackList,
    CSVLogger,
    EvalCallback,
    StopTrainingOnRewardThreshold,
    TensorBoardLogger,
)


class CountingEnv(gym.Env):
    """Episode k (from 1, counted over resets) lasts k steps, reward 1 a step: returns 1, 2, 3..."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def __init__(self) -> None:
        self.episodes = 0
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episodes += 1
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        done = self.t >= self.episodes
        return 0, 1.0, done, False, {"is_success": self.t >= 3} if done else {}


def frozenlake():
    return gym.make("FrozenLake-v1", is_slippery=False)


def test_stop_on_training_reward_threshold():
    env = CountingEnv()
    agent = make_agent("monte-carlo", env)
    # Returns 1, 2, 3, ...: the mean of the last 3 reaches 5 at trial 6 (4 + 5 + 6).
    stop = StopTrainingOnRewardThreshold(5.0, window=3)
    history = agent.learn(env, trials=50, callback=stop)
    assert len(history) == 6
    assert stop.n_trials == 6 and stop.num_timesteps == 21


def test_stop_on_eval_reward_threshold():
    env, eval_env = CountingEnv(), CountingEnv()
    agent = make_agent("monte-carlo", env)
    evaluation = EvalCallback(eval_env, eval_freq=2, n_eval_episodes=1, seed=None)
    # The eval env's episodes last 1, 2, 3, ...: evaluations at trials 2, 4, 6 return 1, 2, 3.
    stop = StopTrainingOnRewardThreshold(3.0, source="eval")
    history = agent.learn(env, trials=50, callback=[evaluation, stop])
    assert len(history) == 6
    assert evaluation.evaluations_trials == [2, 4, 6]
    assert [r[0] for r in evaluation.evaluations_results] == [1.0, 2.0, 3.0]


def test_eval_callback_keeps_the_best_model_and_changes_no_training(tmp_path):
    env, eval_env = frozenlake(), frozenlake()
    agent = make_agent("td-falcon", env, seed=1)
    evaluation = EvalCallback(
        eval_env,
        eval_freq=10,
        n_eval_episodes=2,
        best_model_save_path=tmp_path / "best",
        log_path=tmp_path / "logs",
    )
    history = agent.learn(env, trials=60, seed=0, callback=evaluation)
    assert evaluation.evaluations_trials == [10, 20, 30, 40, 50, 60]
    assert evaluation.evaluations_timesteps[-1] == sum(r.steps for r in history)
    means = [float(np.mean(r)) for r in evaluation.evaluations_results]
    assert evaluation.best_mean_reward == max(means)
    assert evaluation.last_mean_reward == means[-1]
    # The saved best model plays as well as its evaluation said.
    best = flfalcon.load_agent(tmp_path / "best" / "best_model.npz")
    mean, _ = flfalcon.evaluate_policy(best, frozenlake(), n_eval_episodes=2, seed=0)
    assert mean == evaluation.best_mean_reward
    logged = np.load(tmp_path / "logs" / "evaluations.npz")
    assert logged["trials"].tolist() == evaluation.evaluations_trials
    assert logged["results"].shape == (6, 2)
    # Training with the callback is the training without it.
    alone = make_agent("td-falcon", frozenlake(), seed=1)
    assert alone.learn(frozenlake(), trials=60, seed=0).to_dicts() == history.to_dicts()


def test_eval_callback_refuses_the_training_env():
    env = CountingEnv()
    with pytest.raises(ValueError, match="eval_env of its own"):
        make_agent("monte-carlo", env).learn(env, trials=1, callback=EvalCallback(env))
    with pytest.raises(ValueError, match="eval_freq must be a positive integer"):
        EvalCallback(env, eval_freq=0)


def test_csv_logger_writes_the_metrics(tmp_path):
    env, eval_env = CountingEnv(), CountingEnv()
    agent = make_agent("q-learning", env)
    path = tmp_path / "out" / "progress.csv"
    logger = CSVLogger(path, window=2)
    evaluation = EvalCallback(eval_env, eval_freq=3, n_eval_episodes=1, seed=None)
    agent.learn(env, trials=4, callback=[evaluation, logger])
    with path.open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == METRIC_KEYS and len(rows) == 4
    # Trials of 1, 2, 3, 4 steps: the means over the last 2 trials.
    assert [float(r["trial/episode_return"]) for r in rows] == [1, 2, 3, 4]
    assert [float(r["rollout/ep_rew_mean"]) for r in rows] == [1, 1.5, 2.5, 3.5]
    assert [float(r["time/total_timesteps"]) for r in rows] == [1, 3, 6, 10]
    assert [r["trial/success"] for r in rows] == ["0.0", "0.0", "1.0", "1.0"]
    assert [float(r["rollout/success_rate"]) for r in rows] == [0, 0, 0.5, 1]
    assert float(rows[0]["falcon/epsilon"]) == 0.5
    assert rows[0]["falcon/reward_vigilance"] == ""  # Q-learning has none
    assert float(rows[0]["time/fps"]) > 0
    # The evaluation's values sit on the trial it ran, and only there.
    assert [r["eval/mean_reward"] for r in rows] == ["", "", "1.0", ""]
    # A second learn call goes on with the same file.
    agent.learn(env, trials=1, callback=logger)
    with path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5 and float(rows[-1]["time/trials"]) == 5


def test_tensorboard_events_read_back(tmp_path):
    pytest.importorskip("tensorboardX")
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    env = CountingEnv()
    agent = make_agent("td-falcon", env)
    agent.learn(env, trials=3, callback=TensorBoardLogger(tmp_path / "tb", window=2))
    events = accumulator.EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = events.Tags()["scalars"]
    for key in ("rollout/ep_rew_mean", "falcon/code_population", "falcon/epsilon", "time/fps"):
        assert key in tags
    assert "eval/mean_reward" not in tags  # no evaluation ran: nothing written, not NaN
    rewards = events.Scalars("rollout/ep_rew_mean")
    assert [e.step for e in rewards] == [1, 3, 6]
    assert [e.value for e in rewards] == pytest.approx([1.0, 1.5, 2.5])
    assert events.Scalars("falcon/code_population")[-1].value > 0


def test_base_callback_hooks_and_plain_functions_in_a_list():
    calls = []

    class Recorder(BaseCallback):
        def _on_training_start(self):
            calls.append(("start", self.agent is agent))

        def _on_trial_end(self, record):
            calls.append(("trial", record.trial, self.num_timesteps))
            return record.trial < 2

        def _on_training_end(self):
            calls.append(("end",))

    env = CountingEnv()
    agent = make_agent("monte-carlo", env)
    seen = []
    history = agent.learn(env, trials=5, callback=CallbackList([Recorder(), seen.append]))
    assert len(history) == 2 and [r.trial for r in seen] == [1, 2]
    assert calls == [("start", True), ("trial", 1, 1), ("trial", 2, 3), ("end",)]


def test_training_end_runs_when_training_fails():
    ended = []

    class Ender(BaseCallback):
        def _on_training_end(self):
            ended.append(True)

    env = CountingEnv()
    agent = make_agent("monte-carlo", env)

    def fail(record):
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        agent.learn(env, trials=3, callback=[Ender(), fail])
    assert ended == [True]


def test_evaluation_leaves_running_bounds_to_training():
    # CartPole's unbounded Box is scaled by running bounds that grow with every encoding: an
    # evaluation playing the agent itself would widen them, and change the training after it.
    def train(callback):
        env = gym.make("CartPole-v1")
        agent = make_agent("td-falcon", env, seed=1)
        return agent.learn(env, trials=20, seed=0, callback=callback).to_dicts()

    evaluation = EvalCallback(gym.make("CartPole-v1"), eval_freq=4, n_eval_episodes=2)
    assert train(evaluation) == train(None)
    assert len(evaluation.evaluations_trials) == 5
