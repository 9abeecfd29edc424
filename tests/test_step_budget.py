"""An environment-step budget in experiment files: ``[protocol] timesteps`` and
``[evaluation] every_steps``.

Every experiment here is the 8 x 8 Minefield with two cheap systems (Q-learning, Monte-Carlo)
and a budget of a few hundred steps, so the file runs in seconds.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import tomllib

from experiment_helpers import BASE_TOML, csv_bytes
from flfalcon.cli import main
from flfalcon.experiments import ConfigError, load_experiment, parse_experiment, run_experiment
from flfalcon.experiments import backends as backends_module
from flfalcon.experiments.config import EvaluationSpec, canonical_text, resolved_parameters
from flfalcon.experiments.greedy import eval_path, read_eval
from flfalcon.experiments.plotting import curves_by_steps, plot_figures
from flfalcon.experiments.runner import ConfigChanged, ExperimentInterrupted
from flfalcon.experiments.storage import read_run, run_path
from flfalcon.experiments.summary import windowed_rate_at

BUDGET = 300
EVERY_STEPS = 100
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# The runner tests' tiny experiment with its trial budget replaced by a step budget, and a
# greedy evaluation, checkpoints and figures added.
STEP_TOML = BASE_TOML.replace('name = "base"', 'name = "steps"').replace(
    "trials = 20", f"timesteps = {BUDGET}"
) + (
    f"""\
[evaluation]
every_steps = {EVERY_STEPS}
episodes = 3
[summary]
checkpoints = [10, 27, 30, 1000]
[[figures]]
name = "success"
metric = "success"
[[figures]]
name = "eval"
metric = "eval_return"
"""
)
assert f"timesteps = {BUDGET}" in STEP_TOML and "trials =" not in STEP_TOML


def step_data() -> dict:
    return tomllib.loads(STEP_TOML)


def outputs(out) -> dict[str, bytes]:
    """Every run and evaluation CSV and the summary, by relative path."""
    found = csv_bytes(out)
    for name in ("summary.csv", "summary.md"):
        found[name] = (out / name).read_bytes()
    return found


def quiet(message: str) -> None:
    pass


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """The step-budget experiment run straight through, in this process."""
    folder = tmp_path_factory.mktemp("steps")
    (folder / "steps.toml").write_text(STEP_TOML)
    out = folder / "straight"
    report = run_experiment(
        load_experiment(folder / "steps.toml"), out, workers=1, progress=False, log=quiet
    )
    assert report.completed == 4
    return folder / "steps.toml", out


def stored(out) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    return {(label, k): read_run(run_path(out, label, k)) for label in ("q", "mc") for k in (1, 2)}


# -- the budget


def test_every_run_ends_in_the_trial_whose_steps_reach_the_budget(straight):
    _, out = straight
    lengths = set()
    for key, run in stored(out).items():
        total = int(run["steps"].sum())
        assert total >= BUDGET, key
        assert total - int(run["steps"][-1]) < BUDGET, key  # the last trial reached it
        lengths.add(len(run["trial"]))
    assert len(lengths) > 1, "the runs should differ in trials (what the rest tests)"


def test_the_run_log_records_each_runs_trials_steps_and_budget(straight):
    import json

    _, out = straight
    runs = stored(out)
    for line in (out / "runs.jsonl").read_text().splitlines():
        record = json.loads(line)
        run = runs[(record["system"], record["run"])]
        assert record["timesteps"] == BUDGET
        assert record["trials"] == len(run["trial"])
        assert record["steps"] == int(run["steps"].sum())


def test_two_runs_and_one_or_two_workers_give_the_same_bytes(straight, tmp_path):
    toml, out = straight
    again = tmp_path / "again"
    run_experiment(load_experiment(toml), again, workers=1, progress=False, log=quiet)
    assert outputs(again) == outputs(out)
    pool = tmp_path / "pool"
    run_experiment(load_experiment(toml), pool, workers=2, progress=False, log=quiet)
    assert outputs(pool) == outputs(out)
    assert len(csv_bytes(out)) == 8  # 4 runs, 4 evaluation files


def test_an_interrupted_experiment_resumes_to_the_same_bytes(straight, tmp_path, monkeypatch):
    toml, out = straight
    real = backends_module.run_task
    calls = []

    def interrupted_on_the_third(task, report=None):
        calls.append(task.key)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task, report)

    monkeypatch.setattr(backends_module, "run_task", interrupted_on_the_third)
    resumed = tmp_path / "resumed"
    with pytest.raises(ExperimentInterrupted, match="2 of 4 runs complete"):
        run_experiment(load_experiment(toml), resumed, workers=1, progress=False, log=quiet)
    assert len(list(resumed.glob("runs/*/run-*.csv"))) == 2
    monkeypatch.setattr(backends_module, "run_task", real)
    report = run_experiment(load_experiment(toml), resumed, workers=1, progress=False, log=quiet)
    assert (report.skipped, report.completed) == (2, 2)
    assert outputs(resumed) == outputs(out)


def test_runs_without_their_log_are_checked_against_the_budget(straight, tmp_path):
    """A lost runs.jsonl: each run CSV must be the run the step budget makes; one cut short by
    its last trial is set aside and computed again."""
    import shutil

    toml, out = straight
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "runs.jsonl").unlink()
    cut = run_path(copy, "q", 1)
    lines = cut.read_text().splitlines(keepends=True)
    cut.write_text("".join(lines[:-1]))
    said = []
    report = run_experiment(load_experiment(toml), copy, workers=1, progress=False, log=said.append)
    assert (report.skipped, report.completed) == (3, 1)
    message = next(m for m in said if "run-1.csv" in m and "runs/q" in m)
    assert f"expected at least {BUDGET}" in message
    assert outputs(copy) == outputs(out)


def test_a_changed_budget_is_refused_without_force(straight, tmp_path):
    toml, out = straight
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    changed = load_experiment(toml).with_changes(timesteps=BUDGET + 1)
    with pytest.raises(ConfigChanged, match=f"protocol.timesteps: {BUDGET} -> {BUDGET + 1}"):
        run_experiment(changed, copy, workers=1, progress=False, log=quiet)
    by_trials = load_experiment(toml).with_changes(trials=20)
    with pytest.raises(ConfigChanged, match=r"protocol.trials: \(absent\) -> 20"):
        run_experiment(by_trials, copy, workers=1, progress=False, log=quiet)


# -- greedy evaluation every M steps


@pytest.mark.parametrize(
    ("steps", "expected"),
    [
        # cumulative 4, 8, 12, 37, 40: 10 first reached in trial 3; trial 4 passes 20 and 30
        # (one evaluation); 40 in trial 5, the last.
        ([4, 4, 4, 25, 3], [3, 4, 5]),
        # cumulative 10, 15, 19: 10 reached exactly in trial 1; the last trial besides.
        ([10, 5, 4], [1, 3]),
        # never a multiple: only the last trial.
        ([3, 3], [2]),
    ],
)
def test_every_steps_checkpoints_by_hand(steps, expected):
    assert EvaluationSpec(every_steps=10).run_checkpoints(steps) == expected


def test_every_trials_checkpoints_of_a_ragged_run():
    assert EvaluationSpec(every=2).run_checkpoints([5, 5, 5, 5, 5]) == [2, 4, 5]


def test_each_run_is_evaluated_where_its_steps_first_reach_each_multiple(straight):
    _, out = straight
    for (label, k), run in stored(out).items():
        ends = np.cumsum(run["steps"])
        expected = {
            int(np.argmax(ends >= m)) + 1 for m in range(EVERY_STEPS, ends[-1] + 1, EVERY_STEPS)
        }
        expected.add(len(ends))
        rows = read_eval(eval_path(out, label, k))
        assert rows["trial"].tolist() == sorted(expected), (label, k)
        assert rows["steps"].tolist() == [int(ends[t - 1]) for t in rows["trial"]]


# -- summary and figures on runs of different lengths


def summary_cells(out) -> dict[tuple[str, str, str], dict[str, str]]:
    import csv

    with (out / "summary.csv").open() as f:
        return {(r["system"], r["metric"], r["at"]): r for r in csv.DictReader(f)}


def test_summary_rates_are_over_the_runs_that_reach_each_checkpoint(straight):
    _, out = straight
    cells = summary_cells(out)
    runs = stored(out)
    partial = 0
    for label in ("q", "mc"):
        data = [runs[(label, k)] for k in (1, 2)]
        for t in (10, 27, 30):
            reaching = [d for d in data if len(d["trial"]) >= t]
            cell = cells[(label, "success_rate", str(t))]
            assert (int(cell["runs"]), int(cell["n"])) == (2, len(reaching))
            if reaching:
                mean = np.mean([windowed_rate_at(d["success"], t, 10) for d in reaching])
                assert float(cell["mean"]) == pytest.approx(mean, rel=1e-5)
            else:
                assert cell["mean"] == "NA"
            partial += 0 < len(reaching) < 2
        last = cells[(label, "success_rate", "last")]
        mean = np.mean([windowed_rate_at(d["success"], len(d["trial"]), 10) for d in data])
        assert float(last["mean"]) == pytest.approx(mean, rel=1e-5)
        assert float(cells[(label, "trials", "last")]["mean"]) == np.mean(
            [len(d["trial"]) for d in data]
        )
        assert float(cells[(label, "steps", "last")]["mean"]) == np.mean(
            [d["steps"].sum() for d in data]
        )
        assert (label, "eval_return", "last") in cells
    assert partial, "a checkpoint reached by some runs only (what the rule is about)"
    assert not any(at == "1000" for _, _, at in cells)  # no run gets there: left out


def test_summary_and_plot_commands_work_on_ragged_runs(straight, tmp_path, capsys):
    import shutil

    _, out = straight
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "summary.csv").unlink()
    shutil.rmtree(copy / "figures")
    assert main(["summary", str(copy)]) == 0
    text = capsys.readouterr().out
    assert "last trial" in text and "Trials and steps per run" in text
    assert (copy / "summary.csv").read_bytes() == (out / "summary.csv").read_bytes()
    assert main(["plot", str(copy)]) == 0
    for name in ("success", "eval"):
        assert (copy / "figures" / f"{name}.png").read_bytes().startswith(PNG_MAGIC)


def test_curves_against_steps_by_hand():
    # Run 1: trials end at steps 5, 10, 15; run 2 at 10, 20. Window 1, budget 15. Every run's
    # first full window has ended by step 10; from there the mean is read where a trial ends.
    runs = [
        {"steps": np.array([5, 5, 5]), "success": np.array([1.0, 0.0, 1.0])},
        {"steps": np.array([10, 10]), "success": np.array([1.0, 1.0])},
    ]
    x, mean, lo, hi = curves_by_steps(runs, "success", 1, "std", 15)
    assert x.tolist() == [10, 15]
    assert mean.tolist() == [0.5, 1.0]  # at 10: (0 + 1) / 2; at 15: (1 + 1) / 2
    assert lo.tolist() == [0.0, 1.0] and hi.tolist() == [1.0, 1.0]  # clipped to the runs' range


def test_figures_of_a_step_budget_are_drawn(straight):
    toml, out = straight
    paths = plot_figures(out, load_experiment(toml))
    assert [p.name for p in paths] == ["success.png", "eval.png"]
    assert all(p.read_bytes().startswith(PNG_MAGIC) for p in paths)


# -- files without a step budget are as before


def test_a_trial_file_keeps_its_dict_and_fingerprint():
    data = tomllib.loads(BASE_TOML)
    data["evaluation"] = {"every": 5, "episodes": 2}
    e = parse_experiment(data)
    d = e.to_dict()
    assert list(d["protocol"]) == ["runs", "trials", "window", "seed"]
    assert d["evaluation"] == {"every": 5, "episodes": 2}
    # The fingerprint's defining fields, as they were before a step budget existed.
    s = e.system("q")
    defining = {
        "env_id": e.env_id,
        "env_kwargs": e.env_kwargs,
        "preset": s.preset,
        "overrides": s.overrides,
        "parameters": resolved_parameters(s.preset, s.overrides, e.env_id),
        "trials": 20,
        "seed": 1,
        "evaluation": {"every": 5, "episodes": 2},
    }
    assert e.fingerprint("q") == hashlib.sha256(canonical_text(defining).encode()).hexdigest()[:16]


def test_a_step_file_reads_back_from_its_manifest_dict():
    e = parse_experiment(step_data())
    assert (e.trials, e.timesteps) == (None, BUDGET)
    assert e.evaluation.every_steps == EVERY_STEPS and e.evaluation.every is None
    assert parse_experiment(e.to_dict()) == e
    assert e.fingerprint("q") != e.with_changes(timesteps=BUDGET + 1).fingerprint("q")


def test_command_line_budgets_replace_the_files_of_either_kind():
    trials_file = parse_experiment(tomllib.loads(BASE_TOML))
    by_steps = trials_file.with_changes(timesteps=500)
    assert (by_steps.trials, by_steps.timesteps) == (None, 500)
    assert by_steps.with_changes(trials=7).timesteps is None
    data = step_data()
    data["quick"] = {"runs": 1, "timesteps": 50}
    quick = parse_experiment(data).with_changes(quick=True)
    assert (quick.runs, quick.trials, quick.timesteps) == (1, None, 50)
    data["quick"] = {"trials": 5}
    quick = parse_experiment(data).with_changes(quick=True)
    assert (quick.trials, quick.timesteps) == (5, None)


# -- bad input: one line naming the field, what was expected and what came


def _protocol(**changes):
    data = step_data()
    data["protocol"].pop("timesteps")
    data["protocol"].update(changes)
    return data


def _evaluation(**table):
    data = step_data()
    data["evaluation"] = table
    return data


def _quick(**table):
    data = step_data()
    data["quick"] = table
    return data


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            _protocol(),
            "protocol needs exactly one of protocol.trials and protocol.timesteps, got neither",
        ),
        (
            _protocol(trials=10, timesteps=10),
            "protocol needs exactly one of protocol.trials and protocol.timesteps, got both",
        ),
        (_protocol(timesteps=0), "protocol.timesteps must be a positive integer, got 0"),
        (_protocol(timesteps=1.5), "protocol.timesteps must be a positive integer, got 1.5"),
        (_protocol(timesteps="300"), "protocol.timesteps must be a positive integer, got '300'"),
        (_protocol(timesteps=True), "protocol.timesteps must be a positive integer, got True"),
        (
            _evaluation(episodes=3),
            "evaluation needs exactly one of evaluation.every and evaluation.every_steps, "
            "got neither",
        ),
        (
            _evaluation(every=2, every_steps=50),
            "evaluation needs exactly one of evaluation.every and evaluation.every_steps, got both",
        ),
        (_evaluation(every_steps=-5), "evaluation.every_steps must be a positive integer, got -5"),
        (
            _quick(trials=5, timesteps=50),
            "quick needs at most one of quick.trials and quick.timesteps, got both",
        ),
        (_quick(timesteps=0), "quick.timesteps must be a positive integer, got 0"),
    ],
)
def test_bad_budgets_are_refused_in_one_line(data, message):
    with pytest.raises(ConfigError) as caught:
        parse_experiment(data)
    assert str(caught.value) == message


def test_both_command_line_budgets_are_refused():
    with pytest.raises(ConfigError, match=r"^--trials \(5\) and --timesteps \(9\) are two budgets"):
        parse_experiment(step_data()).with_changes(trials=5, timesteps=9)
    with pytest.raises(ConfigError, match=r"^--timesteps must be a positive integer, got 0$"):
        parse_experiment(step_data()).with_changes(timesteps=0)


def test_a_step_budget_over_the_limit_is_refused(tmp_path):
    from flfalcon.experiments.runner import MAX_TIMESTEPS

    e = parse_experiment(step_data()).with_changes(timesteps=MAX_TIMESTEPS + 1)
    with pytest.raises(ConfigError, match="more than the limit .* --allow-many-timesteps"):
        run_experiment(e, tmp_path / "out", workers=1, progress=False, log=quiet)
    assert not (tmp_path / "out").exists()


def test_the_cli_takes_timesteps_and_refuses_what_it_cannot_use(tmp_path, capsys):
    toml = tmp_path / "base.toml"
    toml.write_text(BASE_TOML)
    out = tmp_path / "out"
    argv = ["run", str(toml), "--out", str(out), "--workers", "1", "--no-progress"]
    assert main([*argv, "--timesteps", "120"]) == 0
    capsys.readouterr()
    for k in (1, 2):
        steps = read_run(run_path(out, "q", k))["steps"]
        assert steps.sum() >= 120 > steps[:-1].sum()
    assert main([*argv, "--timesteps", "0"]) == 2
    assert "--timesteps" in capsys.readouterr().err
    assert main(["reproduce", "classic", "--timesteps", "100", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "reproduce classic takes --trials, not --timesteps" in err


def test_a_study_refuses_a_step_budget(tmp_path):
    pytest.importorskip("optuna")
    from flfalcon.experiments.tuning import tune

    with pytest.raises(ConfigError, match=f"^protocol.timesteps: .* {BUDGET} steps"):
        tune(parse_experiment(step_data()), "q", out=tmp_path / "study", progress=False)
    data = step_data()
    data["protocol"] = {"runs": 1, "trials": 10, "seed": 1}
    with pytest.raises(ConfigError, match=r"^evaluation.every_steps: .* every_steps = 100"):
        tune(parse_experiment(data), "q", out=tmp_path / "study", progress=False)
    assert not (tmp_path / "study").exists()


def test_trial_checkpoints_need_an_every():
    with pytest.raises(ValueError, match="needs every"):
        EvaluationSpec(every_steps=10).checkpoints(20)
