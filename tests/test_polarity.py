"""The polarity a user can give (PolarityFromProgress) and the guard of presets that need one."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import flfalcon
from flfalcon.agents import env_reports_polarity, make_agent, needs_polarity
from flfalcon.cli import main
from flfalcon.envs import PolarityFromProgress, progress_polarity
from flfalcon.rules import MissingPolarityWarning


class Line(gym.Env):
    """Cells 0..4 on a line; action 1 moves right, 0 left, 2 stays. The goal is cell 4.

    ``env_polarity`` is what the env itself puts in info["polarity"] (None: no key).
    """

    def __init__(self, env_polarity=None):
        self.observation_space = gym.spaces.Discrete(5)
        self.action_space = gym.spaces.Discrete(3)
        self.env_polarity = env_polarity

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cell = 0
        return self.cell, {}

    def step(self, action):
        self.cell = min(max(self.cell + {0: -1, 1: 1, 2: 0}[int(action)], 0), 4)
        info = {} if self.env_polarity is None else {"polarity": self.env_polarity}
        return self.cell, float(self.cell == 4), self.cell == 4, False, info


def line_potential(obs, info):
    return -abs(4 - obs)  # minus the distance to the goal


class Grid(gym.Env):
    """size x size cells, start top-left, goal bottom-right; reward 1 at the goal, else 0."""

    MOVES = ((0, -1), (1, 0), (0, 1), (-1, 0))

    def __init__(self, size=6):
        self.size = size
        self.observation_space = gym.spaces.Discrete(size * size)
        self.action_space = gym.spaces.Discrete(4)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.y = 0
        return 0, {}

    def step(self, action):
        dx, dy = self.MOVES[int(action)]
        self.x = min(max(self.x + dx, 0), self.size - 1)
        self.y = min(max(self.y + dy, 0), self.size - 1)
        goal = self.x == self.y == self.size - 1
        return self.y * self.size + self.x, float(goal), goal, False, {}


# ---------------------------------------------------------------- the wrapper, step by step


def test_progress_polarity_by_hand():
    assert progress_polarity(-3.0, -2.0) == 1  # closer
    assert progress_polarity(-2.0, -3.0) == 0  # farther
    assert progress_polarity(-2.0, -2.0) == 0  # kept: no progress
    assert progress_polarity(0.5, 0.500001) == 1


def test_wrapper_polarity_on_hand_built_steps():
    env = PolarityFromProgress(Line(), line_potential)
    obs, info = env.reset(seed=0)
    assert obs == 0 and "polarity" not in info  # reset's info is not the protocol's
    expected = [(1, 1, 1), (1, 2, 1), (0, 1, 0), (2, 1, 0), (1, 2, 1), (1, 3, 1), (1, 4, 1)]
    for action, cell, polarity in expected:
        obs, reward, terminated, truncated, info = env.step(action)
        assert (obs, info["polarity"]) == (cell, polarity), (action, cell)
    assert terminated and reward == 1.0  # the goal, reached by a step closer: polarity 1


def test_wrapper_replaces_the_envs_own_polarity_and_restarts_at_reset():
    env = PolarityFromProgress(Line(env_polarity=1), line_potential)
    env.reset(seed=0)
    assert env.step(0)[4]["polarity"] == 0  # stays at cell 0: the wrapper's 0, not the env's 1
    env.step(1)
    env.reset()
    assert env.step(2)[4]["polarity"] == 0  # compared with the reset's cell, not the last step's


def test_wrapper_refuses_a_bad_potential_and_a_step_before_reset():
    with pytest.raises(TypeError, match="potential must be a callable"):
        PolarityFromProgress(Line(), 3.0)
    env = PolarityFromProgress(Line(), lambda obs, info: float("nan"))
    with pytest.raises(ValueError, match=r"finite number, got nan"):
        env.reset()
    env = PolarityFromProgress(Line(), lambda obs, info: "near")
    with pytest.raises(ValueError, match="got 'near'"):
        env.reset()
    with pytest.raises(gym.error.ResetNeeded):
        PolarityFromProgress(Line(), line_potential).step(1)


# ---------------------------------------------------------------- the guard


def trained_warnings(preset, env, trials=2, **overrides):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        agent = make_agent(preset, env, seed=0, **overrides)
        agent.learn(env, trials, seed=0, max_trial_steps=20)
    return [w for w in caught if issubclass(w.category, MissingPolarityWarning)]


POLARITY_PRESETS = (
    "fl-falcon-polarizedq",
    "fl-falcon-estq",
    "fl-falcon-certaintyq",
    "td-falcon-qpolar-estq-bilearn",
    "td-falcon-qpolar-estq-bireward",
)


def test_which_presets_need_a_polarity():
    assert [p for p in flfalcon.PRESETS if needs_polarity(p)] == list(POLARITY_PRESETS)


@pytest.mark.parametrize("preset", POLARITY_PRESETS)
def test_guard_warns_once_on_a_generic_env(preset):
    caught = trained_warnings(preset, Line(), trials=3)
    assert len(caught) == 1
    text = str(caught[0].message)
    assert text.startswith(f"{preset} uses ")
    assert "polarity_rule='td_error'" in text  # the rule used instead
    assert "of 9 environments" in text and "docs/classic.md" in text  # what the suite measured
    assert "Use 'td-falcon'" in text and "PolarityFromProgress" in text


def test_guard_names_the_rule_in_force():
    (caught,) = trained_warnings("fl-falcon-polarizedq", Line(), polarity_rule="reward_increase")
    assert "polarity_rule='reward_increase'" in str(caught.message)
    assert "with the TD-error rule instead" in str(caught.message)


def test_guard_warns_once_per_agent_built():
    env = Line()
    assert len(trained_warnings("fl-falcon-polarizedq", env)) == 1
    assert len(trained_warnings("fl-falcon-polarizedq", env)) == 1


@pytest.mark.parametrize("preset", ("td-falcon", "td-falcon-rva", "q-learning", "monte-carlo"))
def test_guard_is_silent_for_presets_that_read_no_polarity(preset):
    assert trained_warnings(preset, Line()) == []


def test_guard_is_silent_where_the_polarity_is_given():
    wrapped = PolarityFromProgress(Line(), line_potential)
    assert env_reports_polarity(wrapped)
    assert env_reports_polarity(gym.wrappers.TimeLimit(wrapped, 10))  # under another wrapper
    assert trained_warnings("fl-falcon-polarizedq", wrapped) == []
    # An env that gives info["polarity"] without declaring it: found out on its first step.
    assert not env_reports_polarity(Line(env_polarity=1))
    assert trained_warnings("fl-falcon-polarizedq", Line(env_polarity=1)) == []
    # Switched off by an override: nothing reads a polarity.
    caught = trained_warnings(
        "fl-falcon-polarizedq", Line(), q_estimate="bounded", reward_vigilance_adaptation="none"
    )
    assert caught == []


@pytest.mark.parametrize(
    "env_id", ("flfalcon/Minefield-v0", "flfalcon/PursuitEvasion-v0", "flfalcon/PursuitEvasion-v1")
)
@pytest.mark.parametrize("preset", POLARITY_PRESETS)
def test_guard_is_silent_on_the_papers_domains(env_id, preset):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v0 says v1 is out
        env = gym.make(env_id)
    assert env_reports_polarity(env)
    assert trained_warnings(preset, env, trials=1) == []


def test_agents_command_marks_the_presets_that_need_a_polarity(capsys):
    assert main(["agents"]) == 0
    blocks = capsys.readouterr().out.split("\n")
    marked = {
        name
        for name in flfalcon.PRESETS
        for i, line in enumerate(blocks)
        if line.startswith(f"{name} ")
        and any("needs a polarity signal" in b for b in blocks[i + 1 : i + 4])
    }
    assert marked == set(POLARITY_PRESETS)


# ---------------------------------------------------------------- learning with the polarity


def grid_return(preset, wrapped, seed, size=6, trials=100, window=20):
    env = gym.wrappers.TimeLimit(Grid(size), 50)
    if wrapped:
        env = PolarityFromProgress(
            env, lambda obs, info: -((size - 1 - obs % size) + (size - 1 - obs // size))
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MissingPolarityWarning)
        agent = make_agent(preset, env, seed=seed)
        history = agent.learn(env, trials, seed=seed)
    return float(history.column("episode_return")[-window:].mean())


def test_polarizedq_with_a_distance_polarity_beats_random_and_itself_without():
    # A 6 x 6 grid, reward 1 at the far corner, 50 steps a trial, 100 trials; the mean return of
    # the last 20 trials over seeds 0-2. Measured: 1.00 with the wrapper; 0.03 without it, 0.13
    # for random play (seeds 0-4: 1.00, 0.03, 0.16). The margin, 0.5, is well inside both gaps.
    seeds = (0, 1, 2)
    with_polarity = np.mean([grid_return("fl-falcon-polarizedq", True, s) for s in seeds])
    without = np.mean([grid_return("fl-falcon-polarizedq", False, s) for s in seeds])
    random_play = np.mean([grid_return("monte-carlo", False, s) for s in seeds])
    assert with_polarity >= without + 0.5, (with_polarity, without)
    assert with_polarity >= random_play + 0.5, (with_polarity, random_play)
