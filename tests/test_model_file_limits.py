"""Model files: every reading round-trips, ids from a file import nothing, sizes are capped.

Each test builds its model file by hand (a tiny trained agent, then its header or arrays
rewritten with valid CRCs) and reproduces one way a file used to load wrongly, run code or
allocate without bound; docs/reliability.md lists them with the behaviour.
"""

from __future__ import annotations

import ast
import json
import math
import os
import re
import resource
import subprocess
import sys
import tracemalloc
import warnings
from dataclasses import fields

import gymnasium as gym
import numpy as np
import pytest

from flfalcon import ModelFileError, load_agent, make_agent
from flfalcon.agents import model_file
from flfalcon.agents.baselines import RandomAgent
from flfalcon.agents.config import FalconConfig
from flfalcon.agents.falcon import FalconAgent
from flfalcon.agents.model_file import check_file_env_kwargs
from flfalcon.cli import main
from model_helpers import rewrite

TINY_MINEFIELD = {"size": 4, "n_mines": 1, "max_steps": 8}


def _choices(name: str) -> tuple:
    """The values a switch field accepts, as its own validation error lists them."""
    with pytest.raises(ValueError) as error:
        FalconConfig(**{name: "not-a-value"})
    listed = re.search(r"must be one of (\(.*?\))", str(error.value))
    assert listed, f"{name}: {error.value}"
    return ast.literal_eval(listed[1])


def _readings() -> list[tuple[str, object]]:
    """Every value of every FalconConfig field that selects a reading: switches and flags."""
    cases: list[tuple[str, object]] = []
    for field in fields(FalconConfig):
        if isinstance(field.default, bool):
            cases += [(field.name, False), (field.name, True)]
        elif isinstance(field.default, str):
            cases += [(field.name, value) for value in _choices(field.name)]
    cases += [("reward_range", None), ("reward_range", "observed"), ("reward_range", (0, 1))]
    return cases


READINGS = _readings()


def test_the_readings_cover_the_switches_the_issue_names():
    names = {name for name, _ in READINGS}
    assert {"age_unit", "q_lookup", "one_hot_coding", "terminal_update", "exploration"} <= names
    assert ("age_unit", "steps") in READINGS and len(READINGS) > 40


@pytest.mark.parametrize(("name", "value"), READINGS, ids=lambda v: str(v))
def test_every_reading_saves_loads_and_trains_on_the_same(name, value, tmp_path):
    env = gym.make("flfalcon/Minefield-v0", **TINY_MINEFIELD)
    agent = make_agent("td-falcon", env, seed=3, **{name: value})
    agent.learn(env, 3, seed=3)
    path = agent.save(tmp_path / "m.npz")
    loaded = load_agent(path)
    assert loaded.config == agent.config
    assert loaded.network.n_nodes == agent.network.n_nodes
    ages = agent.network.get_state()["age"]
    np.testing.assert_array_equal(loaded.network.get_state()["age"], ages)
    # The same agent: one more trial of each, from the same state, gives the same network.
    agent.learn(env, 1, seed=9)
    loaded.learn(env, 1, seed=9)
    for key, array in agent.network.get_state().items():
        np.testing.assert_array_equal(loaded.network.get_state()[key], array, err_msg=key)
    assert load_agent(loaded.save(tmp_path / "again.npz")).config == agent.config


# ================================================================ ids from a file import nothing


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def minigrid_model(tmp_path_factory) -> bytes:
    """A Q-learning model of flfalcon/MiniGridSymbolic-v0 (a 5 x 5 room), a few trials."""
    pytest.importorskip("minigrid")
    env = gym.make("flfalcon/MiniGridSymbolic-v0")
    agent = make_agent("q-learning", env, seed=1)
    agent.learn(env, 2, seed=1)
    agent.env_spec = {"id": "flfalcon/MiniGridSymbolic-v0", "kwargs": {}, "seed": 1}
    return agent.save(tmp_path_factory.mktemp("minigrid") / "mg.npz").read_bytes()


def _with_kwargs(data: bytes, kwargs: dict) -> bytes:
    return rewrite(data, lambda h: h["env_spec"].update(kwargs=kwargs))


EVILMOD = """
from pathlib import Path
Path({marker!r}).write_text("evilmod ran")
"""


@pytest.mark.parametrize("where", ["header", "sidecar"])
def test_a_wrapped_env_id_naming_this_prints_no_zen(where, minigrid_model, tmp_path, capsys):
    kwargs = {"env_id": "this:MiniGrid-Empty-5x5-v0"}
    model = tmp_path / "mg.npz"
    if where == "header":
        model.write_bytes(_with_kwargs(minigrid_model, kwargs))
    else:
        model.write_bytes(rewrite(minigrid_model, lambda h: h.update(env_spec=None)))
        spec = {"id": "flfalcon/MiniGridSymbolic-v0", "kwargs": kwargs}
        (tmp_path / "mg.npz.env.json").write_text(json.dumps(spec))
    saved = sys.modules.pop("this", None)  # a fresh import of `this` prints the Zen of Python
    try:
        assert main(["play", str(model), "--episodes", "1"]) == 2
        assert "this" not in sys.modules
    finally:
        if saved is not None:
            sys.modules["this"] = saved
    error = one_line_error(capsys)
    assert "Beautiful is better than ugly" not in error
    assert "env_spec.kwargs.env_id = 'this:MiniGrid-Empty-5x5-v0'" in error
    assert "never imports" in error


def test_an_evil_module_beside_the_model_never_runs(minigrid_model, tmp_path, capsys):
    marker = tmp_path / "evilmod-ran"
    (tmp_path / "evilmod.py").write_text(EVILMOD.format(marker=str(marker)))
    model = tmp_path / "mg.npz"
    model.write_bytes(_with_kwargs(minigrid_model, {"env_id": "evilmod:MiniGrid-Empty-5x5-v0"}))
    sys.path.insert(0, str(tmp_path))  # as `python -m flfalcon.cli play` run beside the model
    try:
        # --env naming the file's own id still takes the file's arguments: checked as well.
        for extra in ([], ["--env", "flfalcon/MiniGridSymbolic-v0"]):
            assert main(["play", str(model), "--episodes", "1", *extra]) == 2
            assert "evilmod:MiniGrid-Empty-5x5-v0" in one_line_error(capsys)
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("evilmod", None)
    assert not marker.exists(), "play imported evilmod"


def test_a_registered_wrapped_id_from_a_file_plays(minigrid_model, tmp_path):
    model = tmp_path / "mg.npz"
    model.write_bytes(_with_kwargs(minigrid_model, {"env_id": "MiniGrid-Empty-5x5-v0"}))
    out = tmp_path / "play.gif"
    argv = ["play", str(model), "--episodes", "1", "--render", "gif", "--out", str(out)]
    assert main(argv) == 0
    assert out.stat().st_size > 0


@pytest.mark.parametrize("env_id", ["this:MiniGrid-Empty-5x5-v0", "MiniGrid-Nope-v0", 5])
def test_the_symbolic_minigrid_makes_only_registered_ids(env_id):
    pytest.importorskip("minigrid")
    saved = sys.modules.pop("this", None)
    try:
        with pytest.raises(ValueError, match="env_id must be a registered environment id"):
            gym.make("flfalcon/MiniGridSymbolic-v0", env_id=env_id)
        assert "this" not in sys.modules
    finally:
        if saved is not None:
            sys.modules["this"] = saved


# ================================================================ memory: the file's sizes


def _play_under_2_gb(argv: list[str]) -> subprocess.CompletedProcess:
    """``flfalcon play`` in a process of 2 GB of address space at most."""

    def limit_memory():
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    return subprocess.run(
        [sys.executable, "-m", "flfalcon.cli", "play", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=limit_memory,
        env={**os.environ, "FLFALCON_KERNELS": "numpy"},
    )


def test_a_huge_minigrid_in_the_env_kwargs_is_refused_before_it_is_made(minigrid_model, tmp_path):
    # kwargs.size = 20000 made MiniGrid reach 3.2 GB, then a MemoryError.
    model = tmp_path / "mg.npz"
    kwargs = {"env_id": "MiniGrid-Empty-5x5-v0", "size": 20_000}
    model.write_bytes(_with_kwargs(minigrid_model, kwargs))
    result = _play_under_2_gb([str(model), "--episodes", "1"])
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert "env_spec.kwargs.size = 20000 is above the cap of 256" in result.stderr
    # The user's own --env-kwargs choose instead of the file, and are not capped here.
    gif = tmp_path / "p.gif"
    argv = [str(model), "--episodes", "1", "--env-kwargs", "size=5", "--render", "gif"]
    assert main(["play", *argv, "--out", str(gif)]) == 0 and gif.stat().st_size > 0


@pytest.mark.parametrize(
    ("kwargs", "where"),
    [
        ({"width": 257}, "env_spec.kwargs.width = 257"),
        ({"room_size": 10**6}, "env_spec.kwargs.room_size = 1000000"),
        ({"options": {"grid_height": 10**9}}, "env_spec.kwargs.options.grid_height = 1000000000"),
    ],
)
def test_grid_dimensions_read_from_a_file_are_capped(kwargs, where):
    with pytest.raises(ValueError, match=re.escape(where) + " is above the cap of 256"):
        check_file_env_kwargs(kwargs)
    check_file_env_kwargs({"width": 256, "max_steps": 10**9, "size_seed": True})  # within


@pytest.fixture(scope="module")
def small_models(tmp_path_factory) -> dict[str, bytes]:
    """A model of each kind, a trial on the tiny minefield."""
    env = gym.make("flfalcon/Minefield-v0", **TINY_MINEFIELD)
    models = {}
    for preset in ("td-falcon", "q-learning", "monte-carlo"):
        agent = make_agent(preset, env, seed=1)
        agent.learn(env, 1, seed=1)
        models[preset] = agent.save(tmp_path_factory.mktemp("small") / "m.npz").read_bytes()
    return models


HUGE_SPACES = {
    "MultiBinary([10**7])": {"type": "MultiBinary", "n": [10**7]},
    "Discrete(10**9)": {"type": "Discrete", "n": 10**9, "start": 0},
    "MultiDiscrete([10**18])": {"type": "MultiDiscrete", "nvec": [10**18], "start": [0]},
    "Tuple of 500 Discrete(10**6)": {
        "type": "Tuple",
        "spaces": [{"type": "Discrete", "n": 10**6, "start": 0}] * 500,
    },
}


@pytest.mark.parametrize("preset", ["td-falcon", "q-learning", "monte-carlo"])
@pytest.mark.parametrize("space", list(HUGE_SPACES), ids=str)
def test_a_huge_observation_space_is_refused_for_every_kind(preset, space, small_models, tmp_path):
    # A 728-byte monte-carlo model declaring MultiBinary([10**7]) took 145 s and 8.5 GB.
    model = tmp_path / "m.npz"
    model.write_bytes(
        rewrite(small_models[preset], lambda h: h.update(observation_space=HUGE_SPACES[space]))
    )
    tracemalloc.start()
    try:
        with pytest.raises(ModelFileError, match=r"encoded values|inputs .* above the cap of 1\.0"):
            load_agent(model)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6


@pytest.mark.parametrize("preset", ["q-learning", "monte-carlo"])
def test_a_huge_action_count_is_refused_for_every_kind(preset, small_models, tmp_path):
    model = tmp_path / "m.npz"
    model.write_bytes(rewrite(small_models[preset], lambda h: h.update(n_actions=10**9)))
    with pytest.raises(ModelFileError, match=r"and 1000000000 actions would take about 16\.0 GB"):
        load_agent(model)


class ManyActions(gym.Env):
    """One observation value, ``n`` actions, episodes of one step."""

    def __init__(self, n: int) -> None:
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,))
        self.action_space = gym.spaces.Discrete(n)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(1, dtype=np.float32), 1.0, True, False, {}


def test_falcon_with_a_million_actions_is_a_value_error_not_a_memory_error():
    # np.eye(n_actions) asked for 7.3 TB: a MemoryError traceback from make_agent.
    with pytest.raises(ValueError, match=r"network of 1000004 inputs .* above the cap of 1\.0 GB"):
        make_agent("td-falcon", ManyActions(10**6))
    agent = make_agent("td-falcon", ManyActions(20_000), seed=0)  # 20k actions: built, and learns
    agent.learn(ManyActions(20_000), 2, seed=0)
    assert agent.code_population >= 1


# ================================================================ bounds that save and load


def test_a_full_range_int64_box_saves_and_loads_exactly(tmp_path):
    info = np.iinfo(np.int64)
    space = gym.spaces.Box(info.min, info.max, (2,), dtype=np.int64)
    agent = RandomAgent(space, gym.spaces.Discrete(2), seed=0)
    loaded = load_agent(agent.save(tmp_path / "m.npz"))
    assert loaded.observation_space == space
    np.testing.assert_array_equal(loaded.observation_space.high, space.high)
    # uint64's top: a float would read 2**64 - 1 back as 2**64.
    space = gym.spaces.Box(0, np.iinfo(np.uint64).max, (1,), dtype=np.uint64)
    assert (
        load_agent(
            RandomAgent(space, gym.spaces.Discrete(2)).save(tmp_path / "u")
        ).observation_space
        == space
    )


def test_an_older_file_s_float_bounds_of_an_int64_box_load(tmp_path):
    info = np.iinfo(np.int64)
    space = gym.spaces.Box(info.min, info.max, (2,), dtype=np.int64)
    data = RandomAgent(space, gym.spaces.Discrete(2), seed=0).save(tmp_path / "m.npz").read_bytes()

    def as_floats(header):  # how the bounds were written before: floats, the top is 2**63
        header["observation_space"].update(low=[-(2.0**63)] * 2, high=[2.0**63] * 2)

    (tmp_path / "old.npz").write_bytes(rewrite(data, as_floats))
    assert load_agent(tmp_path / "old.npz").observation_space == space


@pytest.fixture(scope="module")
def cartpole_model(tmp_path_factory) -> bytes:
    """A td-falcon CartPole model: its four values have running bounds."""
    env = gym.make("CartPole-v1")
    agent = make_agent("td-falcon", env, seed=1)
    agent.learn(env, 2, seed=1)
    return agent.save(tmp_path_factory.mktemp("cartpole") / "cp.npz").read_bytes()


@pytest.mark.parametrize(
    "change",
    [
        {"low": [math.nan, 0.0, 0.0, 0.0]},
        {"high": [math.inf] * 4},
        {"low": [5.0] * 4, "high": [-5.0] * 4},
        {"seen": 0},
        {"seen": 10**6},
        {"low": ["0"] * 4},
    ],
    ids=[
        "NaN low",
        "inf high",
        "low above high",
        "finite bounds after 0 values",
        "seen 1e6",
        "text",
    ],
)
def test_tampered_running_bounds_are_refused(change, cartpole_model, tmp_path):
    # NaN bounds loaded, then trained into NaN templates.
    model = tmp_path / "cp.npz"
    model.write_bytes(rewrite(cartpole_model, lambda h: h["running_bounds"].update(change)))
    with pytest.raises(ModelFileError, match="header entry 'running_bounds'"):
        load_agent(model)


def test_untampered_running_bounds_load_before_and_after_any_value(cartpole_model, tmp_path):
    model = tmp_path / "cp.npz"
    model.write_bytes(cartpole_model)
    loaded = load_agent(model)
    assert loaded.encoder.seen > 0 and np.all(np.isfinite(loaded.encoder.low))
    fresh = make_agent("td-falcon", gym.make("CartPole-v1"), seed=1)  # no value seen yet
    assert load_agent(fresh.save(tmp_path / "fresh.npz")).encoder.seen == 0


# ================================================================ degenerate reward maps


class HugeRewards(gym.Env):
    """One state, two actions; rewards +1e308 and -1e308 by turns, episodes of 4 steps."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        return 0, (1e308 if self.t % 2 else -1e308), False, self.t >= 4, {}


@pytest.mark.parametrize("reward_range", [(0.0, 1e-320), (-1e308, 1e308)], ids=str)
def test_a_reward_range_with_no_usable_map_is_refused_when_the_agent_is_made(reward_range):
    # (0, 1e-320) failed later inside numpy; (-1e308, 1e308) scaled every reward to 0.
    env = gym.make("flfalcon/Minefield-v0", **TINY_MINEFIELD)
    with pytest.raises(ValueError, match="has no usable map: its scale"):
        make_agent("td-falcon", env, reward_range=reward_range)


def test_observed_rewards_of_plus_and_minus_1e308_are_refused_not_scaled_to_zero():
    agent = make_agent("td-falcon", HugeRewards(), seed=0, reward_range="observed")
    with pytest.raises(ValueError, match=r"\[-1e\+308, 1e\+308\] has no usable map"):
        agent.learn(HugeRewards(), 2, seed=0)


def test_q_learning_never_stores_an_overflowed_value(tmp_path):
    # The table filled with inf, and the saved model could not be loaded.
    agent = make_agent("q-learning", HugeRewards(), seed=0)
    with pytest.raises(ValueError, match="overflowed to"):
        agent.learn(HugeRewards(), 50, seed=0)
    assert all(np.all(np.isfinite(q)) for q, _ in agent.table.values())
    assert load_agent(agent.save(tmp_path / "q.npz")).table.keys() == agent.table.keys()


# ================================================================ spaces: bounds and emptiness

BOUNDED_ELSEWHERE = {
    "Discrete": gym.spaces.Discrete(5),
    "Tuple": gym.spaces.Tuple([gym.spaces.Box(-np.inf, np.inf, (2,)), gym.spaces.Discrete(3)]),
    "Dict": gym.spaces.Dict({"x": gym.spaces.Box(-np.inf, np.inf, (2,))}),
}


@pytest.mark.parametrize("space", list(BOUNDED_ELSEWHERE))
@pytest.mark.parametrize(
    "bounds", [([0, 0], [1, 1]), ([0], [1, 2, 3])], ids=["2 values", "1 and 3"]
)
def test_observation_bounds_are_refused_where_they_would_be_ignored(space, bounds):
    # They were silently ignored, whatever their lengths.
    with pytest.raises(ValueError, match=f"scale a Box observation space only, got a {space}"):
        FalconAgent(
            BOUNDED_ELSEWHERE[space],
            gym.spaces.Discrete(2),
            FalconConfig(observation_bounds=bounds),
        )


@pytest.mark.parametrize(
    ("space", "message"),
    [
        (gym.spaces.Tuple([]), "is an empty Tuple: an agent needs at least one value"),
        (gym.spaces.Dict({}), "is an empty Dict: an agent needs at least one value"),
        (gym.spaces.Box(0, 1, (0,)), r"is a Box of shape \(0,\): an agent needs"),
        (
            gym.spaces.Dict(
                {"a": gym.spaces.Discrete(2), "b": gym.spaces.Tuple([gym.spaces.Dict({})])}
            ),
            r"has an empty Dict at b\[0\]: every part needs at least one value",
        ),
    ],
    ids=["Tuple()", "Dict()", "Box((0,))", "nested"],
)
@pytest.mark.parametrize("preset", ["td-falcon", "q-learning", "monte-carlo"])
def test_an_empty_observation_space_is_named(space, message, preset):
    # "field_sizes must be positive integers, got (0, 2, 2)" or numpy's "need at least one
    # array to concatenate"; Q-learning and Monte-Carlo took Box((0,)).
    env = ManyActions(2)
    env.observation_space = space
    with pytest.raises(ValueError, match=message):
        make_agent(preset, env)


# ================================================================ a model over the load cap


def test_a_model_over_the_load_cap_warns_at_save_and_play_can_raise_the_cap(
    small_models, tmp_path, monkeypatch, capsys
):
    # It saved silently, and play had no way to raise the cap.
    env = gym.make("flfalcon/Minefield-v0", **TINY_MINEFIELD)
    agent = make_agent("td-falcon", env, seed=1)
    agent.learn(env, 2, seed=1)
    path = agent.save(tmp_path / "m.npz")
    low, high = 1, 10**9  # the least max_memory that loads it: load_agent(path, max_memory=high)
    while low < high:
        middle = (low + high) // 2
        try:
            load_agent(path, max_memory=middle)
            high = middle
        except ModelFileError:
            low = middle + 1
    needed = high
    monkeypatch.setattr(model_file, "MAX_MODEL_MEMORY", needed - 1)
    with pytest.warns(model_file.LargeModelWarning, match="--max-model-bytes N"):
        agent.save(tmp_path / "m.npz")
    monkeypatch.setattr(model_file, "MAX_MODEL_MEMORY", needed)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # at the cap: no warning
        agent.save(tmp_path / "m.npz")
    out = str(tmp_path / "p.txt")
    assert main(["play", str(path), "--max-model-bytes", str(needed - 1), "--out", out]) == 2
    error = one_line_error(capsys)
    cap = model_file.describe_bytes(needed - 1)
    assert f"above the cap of {cap}" in error and "--max-model-bytes" in error
    assert main(["play", str(path), "--max-model-bytes", str(needed), "--out", out]) == 0
