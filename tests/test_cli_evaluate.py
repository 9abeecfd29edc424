"""`flfalcon evaluate`, and `play`/`train` with the success rule, the step cap and step budgets."""

from __future__ import annotations

import csv

import gymnasium as gym
import pytest

from flfalcon.agents import make_agent
from flfalcon.cli import main


@pytest.fixture(scope="module")
def frozenlake_model(tmp_path_factory):
    """td-falcon trained on FrozenLake without slipping, where it finds the goal."""
    model = tmp_path_factory.mktemp("models") / "lake.npz"
    argv = ["train", "FrozenLake-v1", "--agent", "td-falcon", "--trials", "300"]
    argv += ["--env-kwargs", "is_slippery=false", "--save", str(model), "--seed", "3"]
    assert main(argv) == 0
    return model


def test_play_counts_frozenlake_goals_as_successes(frozenlake_model, capsys):
    capsys.readouterr()
    assert main(["play", str(frozenlake_model), "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    # It reaches the goal: a return of 1 is a success (it read "0/1 episodes succeeded").
    assert "episode 1: success after 6 steps, return 1.000" in out
    assert "1/1 episodes succeeded" in out


def test_evaluate_prints_return_and_success(frozenlake_model, capsys):
    capsys.readouterr()
    argv = ["evaluate", str(frozenlake_model), "--episodes", "4", "--seed", "2"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "4 episodes (greedy, seeds 2..5): mean return 1.000 +/- 0.000" in out
    assert "mean length 6.0 steps" in out
    assert "success rate 100.0%; 4/4 episodes succeeded" in out


def test_evaluate_errors_are_one_line(tmp_path, frozenlake_model, capsys):
    assert main(["evaluate", str(tmp_path / "missing.npz")]) == 2
    assert "no model file" in capsys.readouterr().err
    assert main(["evaluate", str(frozenlake_model), "--env", "CartPole-v1"]) == 2
    assert "was trained on observations" in capsys.readouterr().err


def test_train_with_a_step_budget_and_a_csv_log(tmp_path, capsys):
    model, log = tmp_path / "m.npz", tmp_path / "progress.csv"
    argv = ["train", "CartPole-v1", "--agent", "q-learning", "--total-timesteps", "100"]
    argv += ["--save", str(model), "--csv-log", str(log)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    with log.open() as f:
        rows = list(csv.DictReader(f))
    steps = [float(r["time/total_timesteps"]) for r in rows]
    assert steps[-1] >= 100 > steps[-2]  # the trial that reached 100 steps, played to its end
    assert f"({int(steps[-1])} steps)" in out
    assert main(argv[:6] + ["--trials", "3"] + argv[6:]) == 2  # not both
    assert "not allowed with argument" in capsys.readouterr().err


class Endless(gym.Env):
    """Never ends; no time limit; renders as text."""

    metadata = {"render_modes": ["ansi"], "render_fps": 4}
    observation_space = gym.spaces.Discrete(2)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, render_mode=None):
        self.render_mode = render_mode

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 0, -1.0, False, False, {}

    def render(self):
        return "."


gym.register("test/Endless-v0", entry_point=Endless)


def test_play_caps_an_endless_env_and_says_so(tmp_path, capsys):
    env = gym.make("test/Endless-v0", disable_env_checker=True)
    assert env.spec.max_episode_steps is None
    agent = make_agent("q-learning", env)
    model = agent.save(tmp_path / "endless.npz")
    capsys.readouterr()
    out_file = tmp_path / "play.txt"
    assert main(["play", str(model), "--episodes", "1", "--out", str(out_file)]) == 0
    out = capsys.readouterr().out
    assert "has no time limit of its own: episodes end after 1000 steps" in out
    assert "success unknown" in out
    assert "episode 1: ended after 1000 steps, return -1000.000" in out_file.read_text()
    assert main(["play", str(model), "--max-steps", "7", "--out", str(out_file)]) == 0
    assert "after 7 steps" in out_file.read_text()
    assert main(["evaluate", str(model), "--episodes", "2", "--max-steps", "5"]) == 0
    out = capsys.readouterr().out
    assert "mean return -5.000 +/- 0.000, mean length 5.0 steps" in out
