"""Model files: every reading round-trips, ids from a file import nothing, sizes are capped.

Each test builds its model file by hand (a tiny trained agent, then its header or arrays
rewritten with valid CRCs) and reproduces one way a file used to load wrongly, run code or
allocate without bound; docs/reliability.md lists them with the behaviour.
"""

from __future__ import annotations

import ast
import json
import os
import re
import resource
import subprocess
import sys
from dataclasses import fields

import gymnasium as gym
import numpy as np
import pytest

from flfalcon import load_agent, make_agent
from flfalcon.agents.config import FalconConfig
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
