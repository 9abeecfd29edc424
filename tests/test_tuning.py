"""flfalcon tune: seeded studies, resume after kill -9, settings files, refused input."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import pytest

pytest.importorskip("optuna")

import flfalcon  # noqa: E402
from flfalcon.experiments import (  # noqa: E402
    ConfigError,
    parse_experiment,
    tuning,  # noqa: E402
)

SRC = str(Path(flfalcon.__file__).resolve().parents[1])


def _data():
    return {
        "name": "fl",
        "environment": {"id": "FrozenLake-v1", "kwargs": {"is_slippery": False}},
        "protocol": {"runs": 2, "trials": 20, "window": 5, "seed": 11},
        "systems": {"q-learning": {}, "td-falcon": {}},
        "evaluation": {"every": 10, "episodes": 2},
    }


SPACE = {
    "family": "q-learning",
    "parameters": {
        "td_learning_rate": {"low": 0.05, "high": 1.0, "log": True},
        "initial_epsilon": {"low": 0.05, "high": 1.0},
        "epsilon_schedule": {"choices": ["trials", "steps"]},
    },
}


def _tune(out, n_trials=3, **kwargs):
    kwargs.setdefault("space", tuning.parse_space(SPACE))
    kwargs.setdefault("sweep_seeds", (1, 2, 3))
    return tuning.tune(
        parse_experiment(_data()), "q-learning", out=out, n_trials=n_trials, progress=False,
        seed=5, **kwargs,
    )  # fmt: skip


def _trials(out: Path) -> list[dict]:
    with (out / "trials.csv").open() as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        row.pop("seconds")
    return rows


def _kept(rows: list[dict]) -> list[tuple]:
    """Each finished trial's parameters and value, in order (abandoned ones left out)."""
    return [
        (r["td_learning_rate"], r["initial_epsilon"], r["epsilon_schedule"], r["value"])
        for r in rows
        if r["state"] in ("COMPLETE", "PRUNED")
    ]


def test_a_seeded_sampler_asks_the_same_trials_twice(tmp_path):
    a, b = _tune(tmp_path / "a"), _tune(tmp_path / "b")
    assert _trials(tmp_path / "a") == _trials(tmp_path / "b")
    assert (a.best_value, a.best_params) == (b.best_value, b.best_params)
    other = tuning.tune(
        parse_experiment(_data()), "q-learning", out=tmp_path / "c", n_trials=3, seed=6,
        space=tuning.parse_space(SPACE), sweep_seeds=(1, 2, 3), progress=False,
    )  # fmt: skip
    assert other.best_params != a.best_params
    for name in ("best.toml", "trials.csv", "study.md"):
        assert (tmp_path / "a" / name).exists()
    text = (tmp_path / "a" / "best.toml").read_text()
    assert "Sweep seeds: [1, 2, 3]; report seed: 11" in text and "area under" in text


def test_a_study_killed_mid_trial_resumes_to_the_same_best_trial(tmp_path):
    straight = _tune(tmp_path / "straight")
    script = textwrap.dedent(
        f"""
        import os, signal, sys
        sys.path.insert(0, {SRC!r})
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from flfalcon.experiments import tuning
        import test_tuning as t
        advance = tuning._SeedRun.advance_to
        calls = []
        def dying(self, trial):
            calls.append(trial)
            if len(calls) == 3 * 2 + 2:  # in the second trial, after a checkpoint's first seed
                os.kill(os.getpid(), signal.SIGKILL)
            advance(self, trial)
        tuning._SeedRun.advance_to = dying
        t._tune({str(tmp_path / "killed")!r})
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=300)
    assert done.returncode == -9, done.stderr.decode()[-2000:]
    resumed = _tune(tmp_path / "killed")
    assert resumed.recovered == [1]
    assert (resumed.best_value, resumed.best_params) == (straight.best_value, straight.best_params)
    rows = _trials(tmp_path / "killed")
    assert _kept(rows) == _kept(_trials(tmp_path / "straight"))
    assert [r["state"] for r in rows] == ["COMPLETE", "FAIL", "COMPLETE", "COMPLETE"]
    assert rows[2]["rerun_of"] == "1"


def test_the_settings_file_round_trips_through_make_agent(tmp_path, monkeypatch, capsys):
    report = _tune(tmp_path / "s", n_trials=1)
    from flfalcon.agents.tuned import read_settings_file

    settings = read_settings_file(report.settings)
    assert settings.overrides == report.best_params
    env = gym.make("FrozenLake-v1", is_slippery=False)
    agent = flfalcon.make_agent("q-learning", env, **settings.overrides)
    for name, value in report.best_params.items():
        assert getattr(agent.config, name) == value
    # Shipped as presets/tuned/<env>/<system>.toml: make_agent(tuned=True) reads it.
    import flfalcon.agents.tuned as tuned_module

    folder = tmp_path / "tuned"
    (folder / "FrozenLake-v1").mkdir(parents=True)
    (folder / "FrozenLake-v1" / "q-learning.toml").write_text(report.settings.read_text())
    monkeypatch.setattr(tuned_module, "_folder", lambda: folder)
    capsys.readouterr()
    agent = flfalcon.make_agent("q-learning", env, tuned=True)
    line = capsys.readouterr().err.strip()
    assert line.startswith("tuned settings of q-learning on FrozenLake-v1 from ")
    assert "\n" not in line
    assert agent.config.td_learning_rate == report.best_params["td_learning_rate"]
    with pytest.raises(
        ValueError, match="no tuned settings of q-learning for CartPole-v1; .* Froz"
    ):
        flfalcon.make_agent("q-learning", gym.make("CartPole-v1"), tuned=True)
    # ... and experiment files: tuned = true, or a settings file's path.
    data = _data()
    data["systems"] = {"q": {"preset": "q-learning", "tuned": True}}
    assert parse_experiment(data).system("q").overrides == report.best_params
    data["systems"] = {"q": {"preset": "q-learning", "tuned": str(report.settings)}}
    assert parse_experiment(data).system("q").overrides == report.best_params
    data["environment"] = {"id": "CartPole-v1"}
    with pytest.raises(ConfigError, match="systems.q.tuned: .* on FrozenLake-v1, not of"):
        parse_experiment(data)


def _one_line_error(call, match):
    with pytest.raises(ConfigError, match=match) as info:
        call()
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"alpha": {"low": 0.1, "high": 0.5}}, "unknown parameter parameters.alpha"),
        ({"discount": {"low": 0.9, "high": 0.9}}, "parameters.discount is an empty or inverted"),
        ({"discount": {"low": 0.99, "high": 0.5}}, "parameters.discount is an empty or inverted"),
        ({"discount": {"low": 0.5, "high": 1.5}}, "parameters.discount: .*discount must lie"),
    ],
)
def test_bad_spaces_get_one_line_errors(tmp_path, change, match):
    space = {"family": "q-learning", "parameters": change}
    _one_line_error(lambda: _tune(tmp_path, space=tuning.parse_space(space)), match)


def test_bad_studies_get_one_line_errors_and_an_existing_study_loses_nothing(tmp_path):
    _tune(tmp_path, n_trials=1)
    journal = tmp_path / "study.journal"
    before = journal.read_bytes()
    falcon_space = tuning.default_space("falcon")
    _one_line_error(
        lambda: _tune(tmp_path, space=falcon_space), "the space is for the falcon family"
    )
    _one_line_error(
        lambda: _tune(tmp_path, storage="postgresql://nobody@127.0.0.1:1/none"),
        "cannot open the study storage",
    )
    data = _data()
    data["environment"]["kwargs"] = {"is_slippery": True}
    _one_line_error(
        lambda: tuning.tune(
            parse_experiment(data),
            "q-learning",
            out=tmp_path,
            n_trials=2,
            progress=False,
            space=tuning.parse_space(SPACE),
            sweep_seeds=(1, 2, 3),
            seed=5,
        ),  # fmt: skip
        "was made for env_kwargs",
    )
    _one_line_error(lambda: _tune(tmp_path, sweep_seeds=(1, 2, 11)), "experiment's seed 11")
    assert journal.read_bytes() == before


def test_the_command(tmp_path, capsys):
    from flfalcon.cli import main

    experiment = tmp_path / "fl.toml"
    experiment.write_text(
        textwrap.dedent(
            """
            [environment]
            id = "FrozenLake-v1"
            kwargs = { is_slippery = false }
            [protocol]
            runs = 2
            trials = 10
            seed = 11
            [systems.q-learning]
            [evaluation]
            every = 5
            episodes = 1
            """
        )
    )
    out = tmp_path / "out"
    args = ["tune", str(experiment), "--system", "q-learning", "--trials", "1", "--out", str(out)]
    assert main([*args, "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "best objective" in err and "area under the greedy-evaluation curve" in err
    assert main([*args, "--system", "nope"]) == 2
    assert "unknown system 'nope'" in capsys.readouterr().err
    assert os.path.exists(out / "best.toml")


def test_a_sweep_seed_is_run_1_of_the_experiment_with_that_seed(tmp_path):
    from flfalcon.experiments import run_experiment
    from flfalcon.experiments.greedy import read_eval

    data = {
        "name": "c",
        "environment": {"id": "CartPole-v1"},
        "protocol": {"runs": 1, "trials": 30, "window": 5, "seed": 77},
        "systems": {"td-falcon": {"overrides": {"state_vigilance": 0.8}}},
        "evaluation": {"every": 10, "episodes": 3},
    }
    experiment = parse_experiment(data)
    run_experiment(experiment, tmp_path, workers=1, progress=False, log=lambda m: None)
    run = tuning._SeedRun(experiment, experiment.system("td-falcon"), {"state_vigilance": 0.8}, 77)
    for point in (10, 20, 30):
        run.advance_to(point)
    stored = read_eval(tmp_path / "runs" / "td-falcon" / "eval-1.csv")["mean_return"].tolist()
    assert run.returns == stored


def test_a_study_whose_every_trial_fails_stops_with_the_reason(tmp_path, monkeypatch):
    from flfalcon.experiments.backends import RunFailed

    def failing(self, trial):
        raise ValueError("the agent refused this combination")

    monkeypatch.setattr(tuning._SeedRun, "advance_to", failing)
    with pytest.raises(RunFailed, match="5 trials in a row failed; the last: the agent refused"):
        _tune(tmp_path, n_trials=2)
    rows = _trials(tmp_path)
    assert [r["state"] for r in rows] == ["FAIL"] * 5


def test_tuned_settings_are_used_only_with_the_env_kwargs_they_were_tuned_with(
    tmp_path, monkeypatch, capsys
):
    # FrozenLake's 4x4 and 8x8 maps share one id: each map gets its own file, and a map
    # with none is refused rather than given the other map's settings.
    import flfalcon.agents.tuned as tuned_module

    folder = tmp_path / "tuned" / "FrozenLake-v1"
    folder.mkdir(parents=True)

    def settings(kwargs: str, rate: float) -> str:
        return (
            f'[tuned]\npreset = "q-learning"\nenv_id = "FrozenLake-v1"\nenv_kwargs = {kwargs}\n'
            f"[overrides]\ntd_learning_rate = {rate}\n"
        )

    (folder / "q-learning.toml").write_text(settings('{ map_name = "4x4" }', 0.25))
    (folder / "q-learning@8x8.toml").write_text(settings('{ map_name = "8x8" }', 0.75))
    monkeypatch.setattr(tuned_module, "_folder", lambda: folder.parent)
    small = flfalcon.make_agent("q-learning", gym.make("FrozenLake-v1"), tuned=True)
    assert small.config.td_learning_rate == 0.25
    large = gym.make("FrozenLake-v1", map_name="8x8")
    assert flfalcon.make_agent("q-learning", large, tuned=True).config.td_learning_rate == 0.75
    # is_slippery=True is the constructor's default, so it matches a file that omits it ...
    explicit = gym.make("FrozenLake-v1", map_name="8x8", is_slippery=True)
    assert flfalcon.make_agent("q-learning", explicit, tuned=True).config.td_learning_rate == 0.75
    # ... and is_slippery=False does not.
    with pytest.raises(ValueError, match="is_slippery=False.*tuned with map_name='4x4'; map_name"):
        flfalcon.make_agent("q-learning", gym.make("FrozenLake-v1", is_slippery=False), tuned=True)
    assert "FrozenLake-v1 (map_name='8x8')" in tuned_module.tuned_environments("q-learning")
    data = _data()
    data["environment"] = {"id": "FrozenLake-v1", "kwargs": {"map_name": "8x8"}}
    data["systems"] = {"q": {"preset": "q-learning", "tuned": True}}
    assert parse_experiment(data).system("q").overrides == {"td_learning_rate": 0.75}
    data["systems"] = {"q": {"preset": "q-learning", "tuned": str(folder / "q-learning.toml")}}
    with pytest.raises(ConfigError, match="tuned with env kwargs .*4x4.*, not with"):
        parse_experiment(data)


@pytest.mark.parametrize("name", ["study.journal", "trials.csv"])
def test_a_link_in_the_study_folder_is_refused_and_its_target_untouched(tmp_path, name):
    from flfalcon.files import LinkRefused

    target = tmp_path / "elsewhere.txt"
    target.write_text("keep me\n")
    out = tmp_path / "study"
    out.mkdir()
    (out / name).symlink_to(target)
    with pytest.raises(LinkRefused, match="symbolic link"):
        _tune(out, n_trials=1)
    assert target.read_text() == "keep me\n"


def test_a_study_whose_trials_all_tie_says_so_and_reports_no_importances(tmp_path, monkeypatch):
    # As on MountainCar, where no run reaches the flag: every evaluation returns the same.
    def constant(self, trial):
        self.returns.append(-200.0)

    monkeypatch.setattr(tuning._SeedRun, "advance_to", constant)
    (tmp_path / "importances.csv").write_text("parameter,importance\nstale,1.0\n")
    report = _tune(tmp_path, n_trials=3)
    assert report.tied and report.best_value == -200.0
    assert report.importances is None and not (tmp_path / "importances.csv").exists()
    text = (tmp_path / "study.md").read_text()
    assert "Every complete trial scored -200" in text
    assert "not computed: every complete trial has the same objective" in text
    calls = []

    def rising(self, trial):  # every evaluation higher than the last: no two trials tie
        calls.append(trial)
        self.returns.append(float(len(calls)))

    monkeypatch.setattr(tuning._SeedRun, "advance_to", rising)
    varied = _tune(tmp_path / "varied", n_trials=3)
    assert not varied.tied and varied.importances is not None
