"""The experiment runner: seeds, storage, summary numbers, resume, refusal, backends, plots.

Every experiment here is tiny (a few runs of a few dozen trials) so the file stays well under a
minute on two cores; the Ray test starts a 2-CPU local instance and shuts it down.
"""

from __future__ import annotations

import importlib.util
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomllib

from experiment_helpers import csv_bytes, default_sigint
from flfalcon.agents.base import TRIAL_FIELDS, TrialRecord
from flfalcon.experiments import (
    ConfigChanged,
    ConfigError,
    experiment_file,
    load_experiment,
    parse_experiment,
    run_experiment,
    run_seeds,
)
from flfalcon.experiments.config import config_differences
from flfalcon.experiments.plotting import plot_figures
from flfalcon.experiments.storage import atomic_write, csv_text, read_run, run_path
from flfalcon.experiments.summary import (
    bootstrap_interval,
    first_trial_reaching,
    load_runs,
    moving_mean,
    summarize,
    windowed_rate_at,
    write_summary,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def tiny_data(trials: int = 30, runs: int = 2, systems=("fl-falcon-polarizedq", "q-learning")):
    return {
        "name": "tiny",
        "environment": {"id": "flfalcon/Minefield-v0", "kwargs": {"layout": "per_run"}},
        "protocol": {"runs": runs, "trials": trials, "window": 10, "seed": 7},
        "systems": {s: {} for s in systems},
        "figures": [
            {"name": "success", "metric": "success", "ylabel": "Success (%)", "percent": True},
            {"name": "population", "metric": "code_population", "ylabel": "Nodes"},
        ],
        "summary": {"checkpoints": [10, 20, 100]},
    }


def tiny(**kwargs):
    return parse_experiment(tiny_data(**kwargs))


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The tiny experiment with a 2-worker local pool: what the other backends must match."""
    out = tmp_path_factory.mktemp("reference")
    report = run_experiment(tiny(), out, workers=2, progress=False, log=lambda m: None)
    assert report.completed == 4 and report.skipped == 0
    return out


# -- seeds


def test_run_seeds_depend_only_on_seed_and_run():
    assert run_seeds(7, 1) == run_seeds(7, 1)
    seeds = {run_seeds(7, k).env_seed for k in range(1, 21)}
    assert len(seeds) == 20
    assert run_seeds(7, 1) != run_seeds(8, 1)
    assert run_seeds(7, 1).env_seed != run_seeds(7, 1).agent_seed
    with pytest.raises(ValueError):
        run_seeds(7, 0)


def test_manifest_records_seeds_and_status(reference):
    import json

    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["status"] == "complete"
    assert manifest["versions"]["flfalcon"]
    assert manifest["complete_runs"] == {"done": 4, "of": 4}
    assert manifest["experiment"]["protocol"] == {"runs": 2, "trials": 30, "window": 10, "seed": 7}
    # Each run's record, seeds included, is a line of the run log.
    lines = (reference / "runs.jsonl").read_text().splitlines()
    records = {(r["system"], r["run"]): r for r in map(json.loads, lines)}
    assert len(lines) == 4 and set(records) == {
        (s, k) for s in ("q-learning", "fl-falcon-polarizedq") for k in (1, 2)
    }
    record = records[("q-learning", 2)]
    assert record["file"] == "runs/q-learning/run-2.csv" and record["trials"] == 30
    assert {"env_seed": record["env_seed"], "agent_seed": record["agent_seed"]} == vars(
        run_seeds(7, 2)
    )


# -- storage


def record(trial, success, population=5, vigilance=0.1):
    return TrialRecord(
        trial=trial,
        outcome="success" if success else "mine",
        success=success,
        steps=3,
        episode_return=0.1 + 0.2,
        code_population=population,
        exploitation_rate=1 / 3,
        epsilon=0.5,
        reward_vigilance=vigilance,
    )


def test_csv_is_exact_and_reads_back(tmp_path):
    records = [record(1, True), record(2, False, vigilance=math.nan)]
    text = csv_text(records)
    assert text.splitlines()[0] == ",".join(TRIAL_FIELDS)
    assert text.splitlines()[1] == "1,success,1,3,0.30000000000000004,5,0.3333333333333333,0.5,0.1"
    assert text.splitlines()[2].endswith(",nan")
    path = tmp_path / "run-1.csv"
    atomic_write(path, text)
    assert [p.name for p in tmp_path.iterdir()] == ["run-1.csv"]  # no temp file left
    columns = read_run(path)
    assert columns["success"].tolist() == [True, False]
    assert columns["episode_return"][0] == 0.1 + 0.2
    assert math.isnan(columns["reward_vigilance"][1])


# -- summary numbers on hand-made runs


def write_hand_made_runs(out: Path, experiment, successes: dict[str, list[list[bool]]]):
    for label, runs in successes.items():
        for k, run in enumerate(runs, start=1):
            records = [record(t, s, population=t) for t, s in enumerate(run, start=1)]
            atomic_write(run_path(out, label, k), csv_text(records))


def test_windowed_rates_and_first_trials():
    success = np.array([True] * 5 + [False] * 5 + [True] * 10)
    # Before a full window: the mean so far.
    assert windowed_rate_at(success, 3, 10) == 1.0
    assert windowed_rate_at(success, 10, 10) == 0.5
    assert windowed_rate_at(success, 15, 10) == 0.5
    assert windowed_rate_at(success, 21, 10) != windowed_rate_at(success, 21, 10)  # NaN
    assert np.allclose(moving_mean(success, 10)[[0, 9, 19]], [1.0, 0.5, 1.0])
    # Trial 1 alone is 100 %, but only full windows count: the first full 100 % is trial 20.
    assert first_trial_reaching(success, 1.0, 10) == 20
    assert first_trial_reaching(success, 0.9, 10) == 19
    assert first_trial_reaching(success[:15], 1.0, 10) is None
    assert first_trial_reaching(np.ones(5, bool), 1.0, 10) is None


def test_bootstrap_interval_is_seeded_and_ordered():
    values = [0.2, 0.5, 0.9, 0.4, 0.7]
    lo, hi = bootstrap_interval(values, 2000, seed=3)
    assert lo < np.mean(values) < hi
    assert min(values) <= lo and hi <= max(values)
    assert (lo, hi) == bootstrap_interval(values, 2000, seed=3)
    assert bootstrap_interval([0.4], 2000, seed=3) == (0.4, 0.4)


def test_summary_on_hand_made_runs(tmp_path):
    data = tiny_data(trials=150, runs=3, systems=("a", "b"))
    data["protocol"]["window"] = 100
    data["systems"] = {"a": {"preset": "td-falcon", "name": "A"}, "b": {"preset": "q-learning"}}
    data["summary"] = {"checkpoints": [100, 500], "thresholds": [0.9, 1.0]}
    experiment = parse_experiment(data)
    # System a: run k fails its first 10*k trials, then always succeeds.
    a = [[t > 10 * k for t in range(1, 151)] for k in (1, 2, 3)]
    # System b: alternates; 50 % everywhere, never 90 %.
    b = [[t % 2 == 0 for t in range(1, 151)] for _ in range(3)]
    write_hand_made_runs(tmp_path, experiment, {"a": a, "b": b})
    runs = load_runs(tmp_path, experiment)
    rows = {(r.system, r.metric, r.at): r for r in summarize(experiment, runs)}

    # Checkpoint 500 lies beyond the 150 trials: left out; the last trial is added.
    assert ("a", "success_rate", "500") not in rows
    assert ("a", "success_rate", "150") in rows
    at100 = rows[("a", "success_rate", "100")].stat
    assert at100.mean == pytest.approx(0.8)  # runs at 0.9, 0.8, 0.7
    assert at100.std == pytest.approx(0.1)
    assert 0.7 - 1e-9 <= at100.ci_low < at100.mean < at100.ci_high <= 0.9 + 1e-9
    # 100 %: the first full window of successes ends 100 trials after the last failure.
    first = rows[("a", "first_trial_reaching", "1")].stat
    assert (first.n, first.mean) == (3, pytest.approx((110 + 120 + 130) / 3))
    assert 110 - 1e-9 <= first.ci_low < first.mean < first.ci_high <= 130 + 1e-9
    # 90 %: at most 10 failures in the window: trials 100, 110, 120.
    assert rows[("a", "first_trial_reaching", "0.9")].stat.mean == pytest.approx(110)
    assert rows[("b", "first_trial_reaching", "0.9")].stat.n == 0
    assert rows[("a", "final_code_population", "150")].stat.mean == 150
    assert rows[("b", "success_rate", "100")].stat.mean == 0.5

    csv_path, md_path = write_summary(tmp_path, experiment)
    text = csv_path.read_text()
    assert "b,Q-learning,first_trial_reaching,0.9,3,0,never,never,never,never" in text
    assert "| A |" in md_path.read_text() and "never" in md_path.read_text()


# -- configuration


def test_shipped_minefield_experiment():
    exp = load_experiment(experiment_file("minefield"))
    assert (exp.runs, exp.trials, exp.window) == (20, 2000, 100)
    assert len(exp.systems) == 9
    assert exp.system("td-falcon-rva").name == "TD-FALCON-Reward-Vigilance-Adaptation"
    assert [f.name for f in exp.figures] == ["fig3_success_rate", "fig4_code_population"]
    assert [f.metric for f in exp.figures] == ["success", "code_population"]
    # Q-learning's table dwarfs the FALCON populations: Fig. 4 uses a log scale.
    assert [f.yscale for f in exp.figures] == ["linear", "log"]
    quick = exp.with_changes(quick=True)
    assert quick.runs < exp.runs and quick.trials < exp.trials


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["protocol"].update(trails=5), "protocol.trails"),
        (lambda d: d["protocol"].update(runs=0), "protocol.runs must be a positive integer"),
        (lambda d: d["figures"][0].update(metric="speed"), "figures[0].metric"),
        (lambda d: d["systems"].update({"bad label": {}}), "system label"),
        (lambda d: d.pop("environment"), "missing key environment"),
        (lambda d: d["figures"][1].update(yscale="sideways"), "figures[1].yscale must be one of"),
    ],
)
def test_bad_configuration_is_refused(change, message):
    data = tiny_data()
    change(data)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_experiment(data)


def test_config_differences_name_each_change():
    old = tiny().to_dict()
    new_data = tiny_data(trials=40)
    new_data["systems"]["fl-falcon-polarizedq"] = {"overrides": {"state_vigilance": 0.9}}
    new_data["systems"].pop("q-learning")
    new_data["systems"]["td-falcon"] = {}
    new_data["protocol"]["window"] = 20  # only presentation: not a change
    changes = config_differences(old, parse_experiment(new_data).to_dict())
    assert "protocol.trials: 30 -> 40" in changes
    assert "system added: td-falcon" in changes
    assert "system removed: q-learning" in changes
    assert "systems.fl-falcon-polarizedq.overrides.state_vigilance: (absent) -> 0.9" in changes
    assert not any("window" in c for c in changes)


def test_unknown_override_fails_before_running(tmp_path):
    data = tiny_data()
    data["systems"]["q-learning"] = {"overrides": {"no_such_parameter": 1}}
    with pytest.raises(ConfigError, match="systems.q-learning"):
        run_experiment(parse_experiment(data), tmp_path / "x", workers=1, progress=False)
    assert not (tmp_path / "x").exists()


# -- determinism across backends


def test_one_worker_gives_the_same_bytes_as_two(reference, tmp_path):
    run_experiment(tiny(), tmp_path, workers=1, progress=False, log=lambda m: None)
    assert csv_bytes(tmp_path) == csv_bytes(reference)
    assert len(csv_bytes(tmp_path)) == 4
    for name in ("summary.csv", "summary.md"):
        assert (tmp_path / name).read_bytes() == (reference / name).read_bytes()


def test_every_system_sees_the_same_layout_in_run_k(reference):
    # Common random numbers: run k of every system gets the same seeds; runs differ.
    from flfalcon.experiments.runner import _tasks

    tasks = _tasks(tiny(), [(s, k) for s in ("fl-falcon-polarizedq", "q-learning") for k in (1, 2)])
    seeds = {(t.label, t.run): (t.env_seed, t.agent_seed) for t in tasks}
    assert seeds[("fl-falcon-polarizedq", 1)] == seeds[("q-learning", 1)]
    assert seeds[("q-learning", 1)] != seeds[("q-learning", 2)]
    assert tasks[0].label == "fl-falcon-polarizedq"  # the slow system is scheduled first
    a = read_run(reference / "runs" / "q-learning" / "run-1.csv")
    b = read_run(reference / "runs" / "q-learning" / "run-2.csv")
    assert not np.array_equal(a["steps"], b["steps"])


def test_the_runs_that_compile_nothing_follow_the_first_falcon_run():
    # While the first worker compiles the step kernels, the others run Monte-Carlo and
    # Q-learning; then the FALCON runs follow, slowest system first.
    from flfalcon.experiments.runner import TaskPlan

    systems = ("fl-falcon-polarizedq", "q-learning", "td-falcon", "monte-carlo")
    experiment = tiny(runs=3, systems=systems)
    order = [t.key for t in TaskPlan(experiment, set())]
    assert order[:7] == [("td-falcon", 1)] + [("q-learning", k) for k in (1, 2, 3)] + [
        ("monte-carlo", k) for k in (1, 2, 3)
    ]
    assert order[7:] == [("td-falcon", 2), ("td-falcon", 3)] + [
        ("fl-falcon-polarizedq", k) for k in (1, 2, 3)
    ]
    # Resumed: the complete runs are left out, and the first run left leads.
    done = {("td-falcon", 1), ("td-falcon", 2), ("q-learning", 2)}
    plan = TaskPlan(experiment, done)
    order = [t.key for t in plan]
    assert len(order) == len(plan) == 9
    assert order[:5] == [("td-falcon", 3), ("q-learning", 1), ("q-learning", 3)] + [
        ("monte-carlo", k) for k in (1, 2)
    ]
    # Without a FALCON system first, the order is slowest first throughout.
    cheap = tiny(runs=2, systems=("monte-carlo", "q-learning"))
    assert [t.key for t in TaskPlan(cheap, set())] == [
        ("q-learning", 1), ("q-learning", 2), ("monte-carlo", 1), ("monte-carlo", 2)
    ]  # fmt: skip


def test_ray_gives_the_same_bytes_as_the_local_pool(reference, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'flfalcon[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="error")
    try:
        run_experiment(tiny(), tmp_path, backend="ray", progress=False, log=lambda m: None)
    finally:
        ray.shutdown()
    assert csv_bytes(tmp_path) == csv_bytes(reference)
    assert (tmp_path / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()


# -- resume, refusal, force


def test_rerun_skips_complete_runs(reference, tmp_path):
    import shutil

    shutil.copytree(reference, tmp_path, dirs_exist_ok=True)
    (tmp_path / "runs" / "q-learning" / "run-2.csv").unlink()
    before = csv_bytes(tmp_path)
    report = run_experiment(tiny(), tmp_path, workers=1, progress=False, log=lambda m: None)
    assert (report.skipped, report.completed) == (3, 1)
    after = csv_bytes(tmp_path)
    assert all(after[k] == v for k, v in before.items())
    assert after == csv_bytes(reference)


def test_fingerprint_follows_the_resolved_parameters(monkeypatch):
    """A preset whose defaults change (as issue 15 changed the Q(s, a) lookup) gets another
    fingerprint for the same experiment file; the random policy, without parameters, does not."""
    from flfalcon.agents import presets

    experiment = tiny(systems=("fl-falcon-polarizedq", "monte-carlo"))
    before = {s: experiment.fingerprint(s) for s in experiment.labels}
    real = presets.preset_config

    def old_defaults(name, **overrides):
        config = real(name, **overrides)
        if config is not None and hasattr(config, "q_lookup"):
            config.q_lookup = "hybrid"
        return config

    monkeypatch.setattr(presets, "preset_config", old_defaults)
    assert experiment.fingerprint("fl-falcon-polarizedq") != before["fl-falcon-polarizedq"]
    assert experiment.fingerprint("monte-carlo") == before["monte-carlo"]


def test_runs_made_under_other_defaults_are_refused_then_replaced(reference, tmp_path):
    """The same experiment file, but its FALCON runs were stored under other agent parameters
    (their stored fingerprint differs): resuming must not mix the two."""
    import json
    import shutil

    shutil.copytree(reference, tmp_path, dirs_exist_ok=True)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["systems"]["fl-falcon-polarizedq"]["fingerprint"] = "0" * 16
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    pattern = r"system fl-falcon-polarizedq: its stored runs were made with other agent parameters"
    with pytest.raises(ConfigChanged, match=pattern):
        run_experiment(tiny(), tmp_path, workers=1, progress=False)
    assert csv_bytes(tmp_path) == csv_bytes(reference)  # nothing touched
    report = run_experiment(
        tiny(), tmp_path, workers=1, force=True, progress=False, log=lambda m: None
    )
    # Q-learning's runs are kept; the FALCON runs are set aside and computed again.
    assert (report.skipped, report.completed, len(report.discarded)) == (2, 2, 2)
    assert csv_bytes(tmp_path) == csv_bytes(reference)


def test_changed_configuration_is_refused_without_force(reference, tmp_path):
    import shutil

    shutil.copytree(reference, tmp_path, dirs_exist_ok=True)
    changed = tiny_data()
    changed["systems"]["fl-falcon-polarizedq"] = {"overrides": {"state_vigilance": 0.8}}
    pattern = r"systems\.fl-falcon-polarizedq\.overrides\.state_vigilance: \(absent\) -> 0\.8"
    with pytest.raises(ConfigChanged, match=pattern):
        run_experiment(parse_experiment(changed), tmp_path, workers=1, progress=False)
    assert csv_bytes(tmp_path) == csv_bytes(reference)  # nothing touched

    # With force: the changed system's runs are set aside and rerun, the others kept.
    report = run_experiment(
        parse_experiment(changed),
        tmp_path,
        workers=1,
        force=True,
        progress=False,
        log=lambda m: None,
    )
    assert (report.skipped, report.completed, len(report.discarded)) == (2, 2, 2)
    assert all("discarded" in str(p) for p in report.discarded)
    now = csv_bytes(tmp_path)
    ref = csv_bytes(reference)
    assert now["runs/q-learning/run-1.csv"] == ref["runs/q-learning/run-1.csv"]
    assert now["runs/fl-falcon-polarizedq/run-1.csv"] != ref["runs/fl-falcon-polarizedq/run-1.csv"]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "flfalcon.cli", *args]


def test_resume_after_sigkill_gives_identical_results(tmp_path):
    data = tiny_data(trials=80, runs=3, systems=("td-falcon", "fl-falcon-polarizedq"))
    toml = tmp_path / "exp.toml"
    toml.write_text(_toml(data))
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    args = ["run", str(toml), "--workers", "2", "--no-progress"]
    proc = subprocess.Popen(
        _cli(*args, "--out", str(killed)), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 60
    complete = []
    while time.monotonic() < deadline and proc.poll() is None:
        complete = list((killed / "runs").rglob("run-*.csv")) if (killed / "runs").exists() else []
        if complete:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 1 <= len(complete) < 6, "the kill must land after some runs and before the last"

    assert subprocess.run(_cli(*args, "--out", str(killed)), capture_output=True).returncode == 0
    run_experiment(parse_experiment(data), clean, workers=1, progress=False, log=lambda m: None)
    assert csv_bytes(killed) == csv_bytes(clean)
    assert len(csv_bytes(clean)) == 6
    for name in ("summary.csv", "summary.md"):
        assert (killed / name).read_bytes() == (clean / name).read_bytes()
    assert not list(killed.rglob(".tmp-*"))


def test_ctrl_c_stops_cleanly_with_exit_130(tmp_path):
    # Far longer than the test waits, so a run is still going when the signal comes however
    # fast the step is (with 20,000 trials a loaded full-suite run once finished first).
    data = tiny_data(trials=2_000_000, runs=2, systems=("td-falcon",))
    toml = tmp_path / "exp.toml"
    toml.write_text(_toml(data))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        _cli("run", str(toml), "--out", str(out), "--workers", "2", "--no-progress"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    deadline = time.monotonic() + 30
    while not (out / "manifest.json").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # workers started and training
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C does: the whole group
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    assert "run the same command again to resume" in err
    assert "Traceback" not in err
    assert not list(out.rglob("*.csv"))  # nothing partial
    assert '"status": "interrupted"' in (out / "manifest.json").read_text()


# -- figures


def test_plot_from_stored_runs_alone(reference, tmp_path):
    import shutil

    shutil.copytree(reference, tmp_path, dirs_exist_ok=True)
    shutil.rmtree(tmp_path / "figures")
    experiment = load_experiment_from(tmp_path)
    paths = plot_figures(tmp_path, experiment)
    assert [p.name for p in paths] == ["success.png", "population.png"]
    for p in paths:
        assert p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000


def load_experiment_from(out: Path):
    from flfalcon.experiments import experiment_of

    return experiment_of(out)


def _toml(data: dict) -> str:
    """Just enough TOML for these tests' experiment dicts."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines = [f'name = "{data["name"]}"', "[environment]", f'id = "{data["environment"]["id"]}"']
    lines.append(f"kwargs = {value(data['environment']['kwargs'])}")
    lines.append("[protocol]")
    lines += [f"{k} = {value(v)}" for k, v in data["protocol"].items()]
    for label, table in data["systems"].items():
        lines.append(f"[systems.{label}]")
        lines += [f"{k} = {value(v)}" for k, v in table.items()]
    for figure in data.get("figures", []):
        lines.append("[[figures]]")
        lines += [f"{k} = {value(v)}" for k, v in figure.items()]
    if "summary" in data:
        lines.append("[summary]")
        lines += [f"{k} = {value(v)}" for k, v in data["summary"].items()]
    return "\n".join(lines) + "\n"


def test_atomic_write_gives_the_usual_file_permissions(tmp_path):
    # mkstemp creates 0600 files; results must be readable like any other file the user makes.
    umask = os.umask(0)
    os.umask(umask)
    target = tmp_path / "out.csv"
    atomic_write(target, "a,b\n")
    assert target.read_text() == "a,b\n"
    if os.name == "posix":
        assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_run_steps_flfalcons_own_env_without_the_checking_wrappers_and_the_same_results(
    monkeypatch,
):
    import gymnasium as gym

    from flfalcon.experiments import backends

    minefield = gym.make("flfalcon/Minefield-v0")
    assert backends._driven_env(minefield) is minefield.unwrapped
    # A time limit changes what the agent sees, and an env from elsewhere keeps its checker.
    limited = gym.make("flfalcon/Minefield-v0", max_episode_steps=5)
    assert backends._driven_env(limited) is limited
    cartpole = gym.make("CartPole-v1")
    assert backends._driven_env(cartpole) is cartpole
    # The unwrapped env trains exactly as the wrapped one: the same run, byte for byte.
    task = backends.Task(
        "fl", 1, "fl-falcon-polarizedq", {}, "flfalcon/PursuitEvasion-v1", {}, 40, 7, 8
    )
    unwrapped = backends.run_task(task).csv
    monkeypatch.setattr(backends, "_driven_env", lambda env: env)
    assert backends.run_task(task).csv == unwrapped


def test_experiment_files_name_summaries_of_their_own_environment():
    # A file that says its outputs match docs/figures/X_summary.csv must name the summary of
    # its own environment: X_summary.md says which environment it was run on.
    root = Path(__file__).resolve().parents[1]
    files = [
        *root.glob("src/flfalcon/experiments/presets/**/*.toml"),
        *root.glob("docs/experiments/*.toml"),
    ]
    named = 0
    for path in files:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
        if "environment" not in data:  # tuned settings and search spaces: no experiment
            continue
        env_id = data["environment"]["id"]
        for summary in re.findall(r"docs/figures/[\w/-]+_summary\.csv", text):
            report = (root / summary).with_suffix(".md").read_text(encoding="utf-8")
            assert f"Environment `{env_id}`" in report, (path.name, summary, env_id)
            named += 1
    assert named >= 1


CUSTOM_ENV_MODULE = '''
import gymnasium as gym


class OneStep(gym.Env):
    """One state, two actions; action 1 pays 1 and ends the trial, action 0 pays 0."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 0, float(action == 1), True, False, {}


if "DefectsOneStep-v0" not in gym.registry:  # imported again by a later test
    gym.register(id="DefectsOneStep-v0", entry_point=OneStep)
'''

CUSTOM_ENV_EXPERIMENT = """
name = "custom"
[environment]
id = "{id}"
[protocol]
runs = 2
trials = 3
window = 2
[systems.td-falcon]
preset = "td-falcon"
[summary]
checkpoints = []
thresholds = []
"""


def test_an_experiment_runs_an_env_from_a_module_beside_its_file(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "path", list(sys.path))  # the folder is put on it
    monkeypatch.delitem(sys.modules, "defects_envs", raising=False)
    (tmp_path / "defects_envs.py").write_text(CUSTOM_ENV_MODULE, encoding="utf-8")
    path = tmp_path / "custom.toml"
    path.write_text(CUSTOM_ENV_EXPERIMENT.format(id="defects_envs:DefectsOneStep-v0"), "utf-8")
    experiment = load_experiment(path)
    assert experiment.env_id == "defects_envs:DefectsOneStep-v0"
    assert str(tmp_path) in sys.path
    # Two spawned workers import the module from the same folder.
    report = run_experiment(
        experiment, tmp_path / "out", workers=2, progress=False, log=lambda m: None
    )
    assert report is not None
    for run in (1, 2):
        columns = read_run(run_path(tmp_path / "out", "td-falcon", run))
        assert columns["trial"].tolist() == [1, 2, 3]


@pytest.mark.parametrize(
    ("env_id", "message"),
    [
        ("defects_no_such_module:Foo-v0", "cannot import module 'defects_no_such_module'"),
        ("defects_envs:NotRegistered-v0", "registers no environment 'NotRegistered-v0'"),
    ],
)
def test_an_env_module_that_cannot_serve_is_named_when_the_file_is_read(
    tmp_path, monkeypatch, env_id, message
):
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.delitem(sys.modules, "defects_envs", raising=False)
    (tmp_path / "defects_envs.py").write_text(CUSTOM_ENV_MODULE, encoding="utf-8")
    path = tmp_path / "custom.toml"
    path.write_text(CUSTOM_ENV_EXPERIMENT.format(id=env_id), encoding="utf-8")
    with pytest.raises(ConfigError, match=re.escape(message)) as caught:
        load_experiment(path)
    assert str(path) in str(caught.value)  # the error names the file


def test_compare_summaries_rounds_a_results_directory_as_summary_md(reference, capsys):
    # From a results directory the after values are the unrounded means, rounded once, as
    # summary.md rounds them (a summary.csv holds 6 significant digits: 0.9495 read 95.0 there
    # where summary.md printed 94.9).
    from flfalcon.experiments.runner import experiment_of

    path = Path(__file__).resolve().parents[1] / "docs" / "experiments" / "compare_summaries.py"
    spec = importlib.util.spec_from_file_location("compare_summaries", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(str(reference / "summary.csv"), str(reference))
    lines = capsys.readouterr().out.splitlines()
    experiment = experiment_of(reference)
    rows = summarize(experiment, load_runs(reference, experiment))
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    checked = 0
    for r in rows:
        if r.metric == "success_rate":
            line = next(x for x in lines if x.startswith(f"| {r.name} |"))
            cells = [c.strip() for c in line.strip("|").split("|")]
            after = cells[header.index(f"success {r.at}")].split(" → ")[1]
            assert after == f"{100 * r.stat.mean:.1f}", (r.name, r.at, line)
            checked += 1
    assert checked == 6  # 2 systems x 3 checkpoints
