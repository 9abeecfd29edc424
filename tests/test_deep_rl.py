"""Stable-Baselines3 learners as experiment systems (issue 14): the adapter, end to end.

Every SB3 experiment here is tiny (two runs of a dozen minefield trials, 16-unit networks), so
the file stays within a minute or so on two cores. Tests that need the ``sb3`` extra skip when
it is not installed; the core-install tests run always.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import flfalcon  # noqa: F401 - registers the environments
from flfalcon.agents import make_agent
from flfalcon.agents.base import TRIAL_FIELDS
from flfalcon.experiments import ConfigError, parse_experiment, run_experiment
from flfalcon.experiments.storage import read_run, read_run_log, run_path
from flfalcon.experiments.summary import (
    first_trial_reaching,
    load_runs,
    summarize,
    windowed_rate_at,
)

try:
    import sb3_contrib  # noqa: F401
    import stable_baselines3  # noqa: F401

    HAVE_SB3 = True
except ImportError:
    HAVE_SB3 = False

needs_sb3 = pytest.mark.skipif(
    not HAVE_SB3, reason="the sb3 extra is not installed (pip install 'flfalcon[sb3]')"
)

MINEFIELD = {"size": 16, "n_mines": 10, "max_steps": 30, "layout": "per_run"}
SMALL_NET = {"net_arch": [16, 16]}
#: Small settings of each learner, so that they learn (a little) within a dozen trials.
TINY = {
    "sb3-dqn": {
        "learning_starts": 20,
        "buffer_size": 500,
        "batch_size": 16,
        "gamma": 0.9,
        "exploration_steps": 100,
        "target_update_interval": 50,
        "policy_kwargs": SMALL_NET,
    },
    "sb3-qrdqn": {
        "learning_starts": 20,
        "buffer_size": 500,
        "batch_size": 16,
        "exploration_steps": 100,
        "policy_kwargs": {"net_arch": [16, 16], "n_quantiles": 5},
    },
    "sb3-ppo": {"n_steps": 32, "batch_size": 16, "n_epochs": 2, "policy_kwargs": SMALL_NET},
    "sb3-maskable-ppo": {
        "n_steps": 32,
        "batch_size": 16,
        "n_epochs": 2,
        "policy_kwargs": SMALL_NET,
    },
}


def experiment(systems: dict[str, dict], trials: int = 12, runs: int = 2, seed: int = 3):
    return parse_experiment(
        {
            "name": "tiny-deep-rl",
            "environment": {"id": "flfalcon/Minefield-v0", "kwargs": dict(MINEFIELD)},
            "protocol": {"runs": runs, "trials": trials, "window": 5, "seed": seed},
            "systems": systems,
            "figures": [
                {"name": "success", "metric": "success", "percent": True},
                {"name": "population", "metric": "code_population"},
            ],
            "summary": {"checkpoints": [5, 10]},
        }
    )


def run(exp, out, **kwargs):
    return run_experiment(exp, out, progress=False, log=lambda m: None, **kwargs)


# -- the core install stays without torch


def test_the_core_install_imports_no_torch_and_no_sb3():
    code = (
        "import sys, gymnasium as gym, flfalcon, flfalcon.experiments, flfalcon.cli\n"
        "from flfalcon.agents import make_agent\n"
        "env = gym.make('flfalcon/Minefield-v0')\n"
        "make_agent('fl-falcon-polarizedq', env).learn(env, 2, seed=0)\n"
        "make_agent('q-learning', env).learn(env, 2, seed=0)\n"
        "bad = [m for m in ('torch', 'stable_baselines3', 'sb3_contrib', 'rl_zoo3') "
        "if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_an_sb3_system_without_the_extra_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import raises ImportError
    env = gym.make("flfalcon/Minefield-v0")
    # The hint names how this flfalcon was installed (a source checkout here): tests/test_install.py
    with pytest.raises(ValueError, match=r'needs Stable-Baselines3.*pip install .*\[sb3\]"'):
        make_agent("sb3-dqn", env)


def test_step_schedule_moves_linearly_then_holds():
    from flfalcon.agents.sb3_adapter import _StepSchedule

    s = _StepSchedule(1.0, 0.2, 100)
    assert s.value_at(0) == 1.0
    assert s.value_at(50) == pytest.approx(0.6)
    assert s.value_at(100) == 0.2
    assert s.value_at(10_000) == 0.2
    assert _StepSchedule(0.5, 0.1, 0).value_at(0) == 0.1  # no schedule: the end value at once


def test_zoo_policy_kwargs_are_read_as_literals_never_run():
    from flfalcon.agents.sb3_adapter import _literal_dict_call

    assert _literal_dict_call("dict(net_arch=[256, 256], n_quantiles=10)", "x") == {
        "net_arch": [256, 256],
        "n_quantiles": 10,
    }
    for text in ("dict(activation_fn=nn.ReLU)", "__import__('os').getcwd()", "[1, 2]"):
        with pytest.raises(ValueError, match="reads no code"):
            _literal_dict_call(text, "x")


# -- with the sb3 extra


@needs_sb3
@pytest.mark.parametrize("preset", list(TINY))
def test_each_sb3_system_runs_writes_valid_csvs_and_resumes(preset, tmp_path):
    exp = experiment({"deep": {"preset": preset, "overrides": TINY[preset]}})
    report = run(exp, tmp_path, workers=1)
    assert report.completed == 2
    paths = [run_path(tmp_path, "deep", k) for k in (1, 2)]
    first = [p.read_bytes() for p in paths]
    for p in paths:
        assert p.read_text().splitlines()[0] == ",".join(TRIAL_FIELDS)
        data = read_run(p)
        assert list(data["trial"]) == list(range(1, 13))
        assert (data["steps"] >= 1).all() and (data["steps"] <= 30).all()
        assert list(data["success"]) == [o == "success" for o in data["outcome"]]
        # Columns without meaning for a network are NaN, never a made-up number.
        assert np.isnan(data["code_population"]).all()
        assert np.isnan(data["exploitation_rate"]).all()
        assert np.isnan(data["reward_vigilance"]).all()
        if preset in ("sb3-dqn", "sb3-qrdqn"):  # the exploration rate, from 1 downwards
            assert data["epsilon"][0] == 1.0
            assert (np.diff(data["epsilon"]) <= 0).all() and data["epsilon"][-1] < 1.0
        else:
            assert np.isnan(data["epsilon"]).all()
    # Each complete run's record (the run log beside the manifest) holds no made-up population,
    # and the run's CPU time.
    records = read_run_log(tmp_path)
    for k in (1, 2):
        assert records[("deep", k)]["final_code_population"] is None
        assert records[("deep", k)]["cpu_seconds"] > 0
    # Resume: one run lost; the rerun computes it again, to the same bytes, and keeps the other.
    paths[1].unlink()
    report = run(exp, tmp_path, workers=1)
    assert (report.skipped, report.completed) == (1, 1)
    assert [p.read_bytes() for p in paths] == first
    assert "| NA |" in (tmp_path / "summary.md").read_text()  # the code population cell


@needs_sb3
def test_a_fixed_seed_gives_identical_csvs_in_a_pool_of_two_workers(tmp_path):
    """Bit for bit: serial against two spawned workers, every SB3 learner (torch on the CPU,
    one thread, seeded before the networks are built)."""
    systems = {p: {"preset": p, "overrides": TINY[p]} for p in TINY}
    exp = experiment(systems, trials=10, runs=1, seed=11)
    run(exp, tmp_path / "serial", workers=1)
    run(exp, tmp_path / "pool", workers=2)
    for label in systems:
        a = run_path(tmp_path / "serial", label, 1).read_bytes()
        b = run_path(tmp_path / "pool", label, 1).read_bytes()
        assert a == b, label


@needs_sb3
def test_ray_gives_the_same_bytes_as_the_local_run(tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'flfalcon[ray]')")
    exp = experiment({"dqn": {"preset": "sb3-dqn", "overrides": TINY["sb3-dqn"]}}, trials=8)
    run(exp, tmp_path / "local", workers=1)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="error")
    try:
        run(exp, tmp_path / "ray", backend="ray")
    finally:
        ray.shutdown()
    for k in (1, 2):
        assert (
            run_path(tmp_path / "ray", "dqn", k).read_bytes()
            == run_path(tmp_path / "local", "dqn", k).read_bytes()
        )


class _StartRecorder(gym.Wrapper):
    """Records the observation and mine cells of every reset."""

    def __init__(self, env):
        super().__init__(env)
        self.starts = []

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.starts.append((obs.tobytes(), self.env.unwrapped._mine_cells))
        return obs, info


@needs_sb3
@pytest.mark.parametrize("preset", ["sb3-dqn", "sb3-maskable-ppo"])
def test_sb3_learners_see_the_same_minefields_and_starts_as_every_other_system(preset):
    """Common random numbers: the same env seed gives the SB3 learner the same layout and the
    same start of every trial as a core agent, whatever either does in between."""
    trials = 15
    starts = {}
    for name in ("monte-carlo", preset):
        env = _StartRecorder(gym.make("flfalcon/Minefield-v0", **MINEFIELD))
        agent = make_agent(name, env, seed=5, **TINY.get(name, {}))
        agent.learn(env, trials, seed=123)
        starts[name] = env.starts[:trials]  # SB3 resets once more after the last trial
    assert starts[preset] == starts["monte-carlo"]
    assert len({mines for _, mines in starts[preset]}) == 1  # one layout for the run


@needs_sb3
def test_their_summary_rows_are_computed_like_every_other_systems(tmp_path):
    systems = {
        "dqn": {"preset": "sb3-dqn", "overrides": TINY["sb3-dqn"]},
        "q-learning": {},
    }
    exp = experiment(systems, trials=12)
    run(exp, tmp_path, workers=1)
    runs = load_runs(tmp_path, exp)
    rows = {(r.system, r.metric, r.at): r.stat for r in summarize(exp, runs)}
    for label in systems:
        data = runs[label]
        for t in (5, 10, 12):
            rates = [windowed_rate_at(d["success"], t, 5) for d in data]
            assert rows[(label, "success_rate", str(t))].mean == pytest.approx(np.mean(rates))
        firsts = [first_trial_reaching(d["success"], 0.9, 5) for d in data]
        assert rows[(label, "first_trial_reaching", "0.9")].n == sum(f is not None for f in firsts)
    assert rows[("dqn", "final_code_population", "12")].n == 0  # NaN: no code population
    assert rows[("q-learning", "final_code_population", "12")].n == 2
    assert math.isnan(rows[("dqn", "final_exploitation_rate", "12")].mean)


@needs_sb3
def test_bad_sb3_overrides_fail_when_the_experiment_is_checked(tmp_path):
    cases = [
        ({"learning_rat": 0.1}, "learning_rat"),
        ({"exploration_fraction": 0.2}, "exploration_steps instead of exploration_fraction"),
        ({"policy_kwargs": {"activation_fn": "swish"}}, "activation_fn must be one of"),
        ({"hyperparameters": "mine"}, "'sb3-defaults' or 'rl-zoo3'"),
        ({"exploration_steps": -1}, "exploration_steps must be a non-negative integer"),
        ({"learning_rate": "lin_0.001"}, "needs schedule_timesteps"),
        ({"hyperparameters": "rl-zoo3"}, "rl-zoo3 ships no dqn hyperparameters"),
    ]
    for overrides, message in cases:
        exp = experiment({"d": {"preset": "sb3-dqn", "overrides": overrides}})
        with pytest.raises(ConfigError, match=message):
            run(exp, tmp_path / "x")


@needs_sb3
def test_an_sb3_agent_learns_only_in_learn_and_is_not_saved_as_a_model_file(tmp_path):
    env = gym.make("flfalcon/Minefield-v0", **MINEFIELD)
    agent = make_agent("sb3-maskable-ppo", env, seed=1, **TINY["sb3-maskable-ppo"])
    obs, info = env.reset(seed=0)
    action = agent.predict(obs, info)
    assert info["action_mask"][action]  # masked: never an invalid action
    with pytest.raises(TypeError, match="learns only in learn"):
        agent.observe(obs, action, 0.5, obs, False, False, info)
    with pytest.raises(TypeError, match="model.save"):
        agent.save(tmp_path / "m.npz")


@needs_sb3
def test_rl_zoo3_values_are_read_from_its_files_and_translated():
    pytest.importorskip("rl_zoo3")
    from flfalcon.agents.sb3_adapter import zoo_hyperparameters

    # rl_zoo3/hyperparams/dqn.yml, CartPole-v1 (rl-zoo3 2.9): exploration_fraction 0.16 of
    # n_timesteps 5e4 -> 8,000 steps; policy_kwargs "dict(net_arch=[256, 256])".
    dqn = zoo_hyperparameters("sb3-dqn", "CartPole-v1")
    assert dqn["learning_rate"] == 0.0023 and dqn["exploration_steps"] == 8000
    assert dqn["policy_kwargs"] == {"net_arch": [256, 256]} and dqn["train_freq"] == 256
    # ppo.yml, CartPole-v1: 8 envs x 32 steps -> one env, 256 steps; lin_0.001 over 1e5 steps.
    ppo = zoo_hyperparameters("sb3-ppo", "CartPole-v1")
    assert ppo["n_steps"] == 256 and ppo["schedule_timesteps"] == 100_000
    assert ppo["learning_rate"] == "lin_0.001" and "n_envs" not in ppo
    # MountainCar-v0: normalize -> VecNormalize; the CSV keeps the environment's own returns.
    env = gym.make("MountainCar-v0")
    agent = make_agent("sb3-ppo", env, seed=0, hyperparameters="rl-zoo3")
    history = agent.learn(env, 1, seed=0)
    assert history[0].episode_return == -200.0 and history[0].steps == 200


def test_a_deep_rl_run_csv_reads_back_with_nan_code_population(tmp_path):
    from flfalcon.agents.base import TrialRecord
    from flfalcon.experiments.storage import csv_text

    records = [
        TrialRecord(1, "success", True, 4, 1.5, math.nan, math.nan, math.nan, math.nan),
        TrialRecord(2, "mine", False, 2, 0.5, math.nan, math.nan, 0.5, math.nan),
    ]
    path = Path(tmp_path) / "run-1.csv"
    path.write_text(csv_text(records))
    assert path.read_text().splitlines()[1] == "1,success,1,4,1.5,nan,nan,nan,nan"
    data = read_run(path)
    assert np.isnan(data["code_population"]).all() and list(data["epsilon"][1:]) == [0.5]
