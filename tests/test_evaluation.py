"""evaluate_policy on hand-built envs with known returns, and the success rule of every record."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import flfalcon
from flfalcon.agents import make_agent
from flfalcon.agents.base import (
    DEFAULT_MAX_TRIAL_STEPS,
    TRIAL_FIELDS,
    TrainingHistory,
    TrialRecord,
)
from flfalcon.agents.evaluation import evaluate_policy, success_rate
from flfalcon.agents.success import episode_success
from flfalcon.experiments.config import parse_experiment
from flfalcon.experiments.storage import atomic_write, csv_text, read_run, run_path
from flfalcon.experiments.summary import load_runs, summarize, write_summary


class SeededLengthEnv(gym.Env):
    """Each episode lasts ``seed % 3 + 1`` steps (3 if unseeded), reward 1 a step; success
    (``info["is_success"]``) when it lasted at least 2 steps. Counts its resets' seeds."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def __init__(self) -> None:
        self.seeds: list[int | None] = []
        self.length = 3
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.seeds.append(seed)
        self.length = 3 if seed is None else seed % 3 + 1
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        done = self.t >= self.length
        info = {"is_success": self.t >= 2} if done else {}
        return 0, 1.0, done, False, info


class EndlessEnv(gym.Env):
    """Never ends; reward 0.5 a step."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 0, 0.5, False, False, {}


def test_evaluate_policy_known_returns_and_seeds():
    env = SeededLengthEnv()
    agent = make_agent("monte-carlo", env)
    returns, lengths, successes = evaluate_policy(
        agent, env, n_eval_episodes=4, seed=10, return_episode_rewards=True
    )
    # Seeds 10, 11, 12, 13: lengths 2, 3, 1, 2.
    assert env.seeds == [10, 11, 12, 13]
    assert returns == [2.0, 3.0, 1.0, 2.0]
    assert lengths == [2, 3, 1, 2]
    assert successes == [True, True, False, True]
    mean, std = evaluate_policy(agent, env, n_eval_episodes=4, seed=10)
    assert mean == pytest.approx(2.0)
    assert std == pytest.approx(math.sqrt(0.5))  # population std of 2, 3, 1, 2
    assert flfalcon.evaluate_policy is evaluate_policy


def test_evaluate_policy_unseeded_resets_continue():
    env = SeededLengthEnv()
    agent = make_agent("monte-carlo", env)
    assert evaluate_policy(agent, env, n_eval_episodes=2) == (3.0, 0.0)
    assert env.seeds == [None, None]


def test_evaluate_policy_caps_endless_episodes():
    env = EndlessEnv()
    agent = make_agent("q-learning", env)
    returns, lengths, successes = evaluate_policy(
        agent, env, n_eval_episodes=1, return_episode_rewards=True
    )
    assert lengths == [DEFAULT_MAX_TRIAL_STEPS]
    assert returns == [0.5 * DEFAULT_MAX_TRIAL_STEPS]
    assert successes == [None]  # an unknown env: no guess
    _, lengths, _ = evaluate_policy(
        agent, env, n_eval_episodes=2, return_episode_rewards=True, max_episode_steps=7
    )
    assert lengths == [7, 7]
    # A time-limited env is left to its own limit.
    limited = gym.wrappers.TimeLimit(EndlessEnv(), max_episode_steps=13)
    _, lengths, _ = evaluate_policy(agent, limited, n_eval_episodes=1, return_episode_rewards=True)
    assert lengths == [13]


def test_evaluate_policy_learns_nothing_and_keeps_the_training_stream():
    env = gym.make("FrozenLake-v1", is_slippery=False)
    agent = make_agent("td-falcon", env, seed=3)
    agent.learn(env, trials=20, seed=0)
    twin = make_agent("td-falcon", env, seed=3)
    twin.learn(env, trials=20, seed=0)
    population, trials_done = agent.code_population, agent._trials_done
    rng_state = agent.rng.bit_generator.state
    for deterministic in (True, False):
        evaluate_policy(agent, env, n_eval_episodes=3, seed=5, deterministic=deterministic)
    assert agent.code_population == population and agent._trials_done == trials_done
    assert agent.rng.bit_generator.state == rng_state
    # Training on goes exactly as the twin's that was never evaluated.
    a = agent.learn(env, trials=10, seed=1)
    b = twin.learn(env, trials=10, seed=1)
    assert a.to_dicts() == b.to_dicts()


def test_evaluate_policy_random_agent_is_reproducible_with_a_seed():
    env = gym.make("FrozenLake-v1")
    agent = make_agent("monte-carlo", env)
    first = evaluate_policy(agent, env, n_eval_episodes=5, seed=0, return_episode_rewards=True)
    second = evaluate_policy(agent, env, n_eval_episodes=5, seed=0, return_episode_rewards=True)
    assert first == second


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_eval_episodes": 0}, "n_eval_episodes must be a positive integer"),
        ({"n_eval_episodes": 2.5}, "n_eval_episodes must be a positive integer"),
        ({"seed": -1}, "seed must be a non-negative integer"),
        ({"max_episode_steps": 0}, "max_episode_steps must be a positive integer"),
    ],
)
def test_evaluate_policy_refuses_bad_arguments(kwargs, message):
    env = SeededLengthEnv()
    agent = make_agent("monte-carlo", env)
    with pytest.raises(ValueError, match=message):
        evaluate_policy(agent, env, **kwargs)


def test_evaluate_policy_refuses_a_vector_env():
    vec = gym.make_vec("FrozenLake-v1", num_envs=2, vectorization_mode="sync")
    agent = make_agent("monte-carlo", gym.make("FrozenLake-v1"))
    with pytest.raises(ValueError, match="vector env"):
        evaluate_policy(agent, vec)
    with pytest.raises(ValueError, match="vector env"):
        agent.learn(vec, trials=1)
    with pytest.raises(ValueError, match="vector env"):
        make_agent("td-falcon", vec)


def test_success_rate_leaves_unknown_out():
    assert success_rate([True, None, False, True]) == pytest.approx(2 / 3)
    assert math.isnan(success_rate([None, None]))


# ---------------------------------------------------------------- the success rule


def _cartpole_episode(pole_falls: bool):
    """A hand-built CartPole episode: the pole starts tilted and is pushed one way until it
    falls (terminated), or is held upright until the time limit (truncated)."""
    env = gym.make("CartPole-v1", max_episode_steps=5)
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.0, 0.0, 0.19 if pole_falls else 0.0, 0.0])
    total, terminated, truncated, info = 0.0, False, False, {}
    while not (terminated or truncated):
        _, reward, terminated, truncated, info = env.step(1 if not pole_falls else 0)
        total += reward
        if not pole_falls:
            env.unwrapped.state = np.array([0.0, 0.0, 0.0, 0.0])  # held upright by hand
    return env, info, terminated, truncated, total


def test_success_on_cartpole():
    env, info, terminated, truncated, total = _cartpole_episode(pole_falls=True)
    assert terminated and total > 0  # the old rule called this fall a success
    assert episode_success(env, info, terminated, truncated, total) is False
    env, info, terminated, truncated, total = _cartpole_episode(pole_falls=False)
    assert truncated and not terminated and total == 5.0
    assert episode_success(env, info, terminated, truncated, total) is True


def test_success_on_mountaincar():
    env = gym.make("MountainCar-v0")
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.49, 0.05])  # one push from the flag
    _, reward, terminated, truncated, info = env.step(2)
    assert terminated and reward == -1.0  # the old rule called reaching the flag a failure
    assert episode_success(env, info, terminated, truncated, -57.0) is True
    assert episode_success(env, {}, False, True, -200.0) is False  # out of time


def test_success_on_frozenlake():
    env = gym.make("FrozenLake-v1", is_slippery=False)  # SFFF / FHFH / FFFH / HFFG
    env.reset(seed=0)
    total = 0.0
    for action in (2, 2, 1, 1, 1, 2):  # right, right, down, down, down, right: the goal
        _, reward, terminated, truncated, info = env.step(action)
        total += reward
    assert terminated and total == 1.0
    assert episode_success(env, info, terminated, truncated, total) is True
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(1)  # down
    _, reward, terminated, truncated, info = env.step(2)  # right: the hole at (1, 1)
    assert terminated and reward == 0.0
    assert episode_success(env, info, terminated, truncated, 0.0) is False


def test_success_rule_order_and_unknown():
    cartpole = gym.make("CartPole-v1")
    # info["is_success"] wins over the table, info["outcome"] over the table too.
    assert episode_success(cartpole, {"is_success": True}, True, False, 3.0) is True
    assert episode_success(cartpole, {"outcome": "success"}, True, False, 3.0) is True
    assert episode_success(cartpole, {"outcome": "mine"}, False, True, 3.0) is False
    assert episode_success(cartpole, {"outcome": None}, False, True, 3.0) is False
    # An env of no known rule: unknown, whatever the reward.
    assert episode_success(EndlessEnv(), {}, True, False, 1.0) is None
    assert episode_success(None, {}, True, False, 1.0) is None


@pytest.mark.parametrize(
    ("env_id", "terminated", "truncated", "episode_return", "expected"),
    [
        ("Acrobot-v1", True, False, -80.0, True),
        ("Acrobot-v1", False, True, -500.0, False),
        ("CliffWalking-v1", True, False, -13.0, True),
        ("CliffWalking-v1", False, True, -1000.0, False),
        ("Taxi-v4", True, False, 8.0, True),
        ("Blackjack-v1", True, False, 1.0, True),
        ("Blackjack-v1", True, False, 0.0, False),
    ],
)
def test_success_table(env_id, terminated, truncated, episode_return, expected):
    env = gym.make(env_id)
    assert episode_success(env, {}, terminated, truncated, episode_return) is expected


def test_success_on_minigrid():
    pytest.importorskip("minigrid")
    env = gym.make("flfalcon/MiniGridSymbolic-v0")
    assert episode_success(env, {}, True, False, 0.82) is True
    assert episode_success(env, {}, False, True, 0.0) is False


def test_training_records_use_the_rule():
    env = gym.make("CartPole-v1")
    agent = make_agent("monte-carlo", env)
    history = agent.learn(env, trials=5, seed=0)
    # A random policy lets the pole fall in every trial: no success, every one a failure.
    assert all(r.success is False and r.outcome == "failure" for r in history)
    endless = EndlessEnv()
    history = make_agent("monte-carlo", endless).learn(endless, trials=2, max_trial_steps=3)
    assert [r.success for r in history] == [None, None]
    assert [r.outcome for r in history] == ["timeout", "timeout"]
    assert math.isnan(history.success_rate())
    assert np.isnan(history.column("success")).all()


# ---------------------------------------------------------------- unknown success in files


def _record(trial: int, success: bool | None) -> TrialRecord:
    return TrialRecord(
        trial=trial,
        outcome="terminated" if success is None else "success" if success else "failure",
        success=success,
        steps=2,
        episode_return=0.5,
        code_population=3,
        exploitation_rate=0.25,
        epsilon=0.5,
        reward_vigilance=math.nan,
    )


def test_run_csv_with_unknown_success_reads_back(tmp_path):
    path = tmp_path / "run-1.csv"
    atomic_write(path, csv_text([_record(1, None), _record(2, True), _record(3, False)]))
    assert path.read_text().splitlines()[1].split(",")[2] == ""  # an empty cell, not a guess
    success = read_run(path)["success"]
    assert np.isnan(success[0]) and list(success[1:]) == [1.0, 0.0]
    # A CSV of known successes reads as booleans, as before.
    atomic_write(path, csv_text([_record(1, True), _record(2, False)]))
    assert read_run(path)["success"].dtype == np.bool_


def test_summary_reads_unknown_success_as_unknown(tmp_path):
    experiment = parse_experiment(
        {
            "name": "unknown",
            "environment": {"id": "flfalcon/Minefield-v0"},
            "protocol": {"runs": 2, "trials": 4, "window": 2, "seed": 1},
            "systems": {"q-learning": {}, "monte-carlo": {}},
            "summary": {"checkpoints": [2], "thresholds": [0.5]},
        }
    )
    for k in (1, 2):
        unknown = [_record(t, None) for t in range(1, 5)]
        atomic_write(run_path(tmp_path, "q-learning", k), csv_text(unknown))
        mixed = [_record(1, None), _record(2, True), _record(3, False), _record(4, True)]
        atomic_write(run_path(tmp_path, "monte-carlo", k), csv_text(mixed))
    rows = {
        (r.system, r.metric, r.at): r
        for r in summarize(experiment, load_runs(tmp_path, experiment))
    }
    assert rows[("q-learning", "success_rate", "4")].stat.n == 0
    assert rows[("q-learning", "first_trial_reaching", "0.5")].success_unknown
    # Rates over the known trials of the window: trial 2 holds (unknown, True) -> 1.0.
    assert rows[("monte-carlo", "success_rate", "2")].stat.mean == 1.0
    assert rows[("monte-carlo", "success_rate", "4")].stat.mean == 0.5
    csv_path, md_path = write_summary(tmp_path, experiment)
    text = csv_path.read_text()
    assert "q-learning,Q-learning,success_rate,4,2,0,NA,NA,NA,NA" in text
    assert "q-learning,Q-learning,first_trial_reaching,0.5,2,0,NA,NA,NA,NA" in text
    assert "never" not in text.split("monte-carlo")[0]
    table = md_path.read_text()
    assert "| Q-learning | 2 | – | – |" in table


def test_history_exports(tmp_path):
    history = TrainingHistory([_record(1, True), _record(2, None)])
    path = history.to_csv(tmp_path / "history.csv")
    assert path.read_text() == csv_text(history.records)  # the run CSVs' format, exactly
    pd = pytest.importorskip("pandas")
    frame = history.to_pandas()
    assert list(frame.columns) == list(TRIAL_FIELDS) and len(frame) == 2
    assert frame["success"].iloc[0] and frame["success"].isna().iloc[1]
    assert frame["episode_return"].dtype == np.float64
    del pd


def test_to_pandas_without_pandas_says_so(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pandas(name, *args, **kwargs):
        if name == "pandas":
            raise ImportError("No module named 'pandas'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    with pytest.raises(ImportError, match="needs pandas.*pip install pandas"):
        TrainingHistory([_record(1, True)]).to_pandas()


def test_an_experiment_on_an_env_of_unknown_success_runs_and_summarizes(tmp_path):
    from flfalcon.experiments.runner import run_experiment

    experiment = parse_experiment(
        {
            "name": "unknown-success",
            "environment": {"id": "flfalcon-test/Endless-v0"},
            "protocol": {"runs": 1, "trials": 3, "window": 2, "seed": 1},
            "systems": {"monte-carlo": {}},
            "summary": {"checkpoints": [2], "thresholds": [0.5]},
        }
    )
    run_experiment(experiment, tmp_path, workers=1, progress=False, log=lambda m: None)
    lines = (tmp_path / "runs" / "monte-carlo" / "run-1.csv").read_text().splitlines()
    assert [line.split(",")[2] for line in lines[1:]] == ["", "", ""]
    assert "| Monte-Carlo-Simulation | 1 | – | – |" in (tmp_path / "summary.md").read_text()


gym.register(
    "flfalcon-test/Endless-v0",
    entry_point=EndlessEnv,
    max_episode_steps=4,
    disable_env_checker=True,
)
