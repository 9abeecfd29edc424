"""Robustness, round 2 (issue 18): the experiment runner.

Locking of the output directory, resource bounds, resume integrity, manifest validation, the
start-up clean-up, config comparison, signals, Ray, and the small cases of the issue's Low list.
Every case here is listed in ``docs/reliability.md`` ("Round 2 (issue 18): the experiment
runner"). Experiments are the issue's ``base.toml`` (Minefield 8 x 8, 2 systems x 2 runs x 20
trials), so the file runs in well under a minute on two cores (the Ray cases, which start Ray,
take longer and are skipped when Ray is not installed).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from experiment_helpers import BASE_TOML, csv_bytes, default_sigint, one_line, run_cli
from flfalcon.experiments import (
    ExperimentInterrupted,
    load_experiment,
    parse_experiment,
    run_experiment,
)
from flfalcon.experiments.summary import summarize, windowed_rate_at

REPO = Path(__file__).resolve().parents[1]


def quiet(message: str) -> None:
    pass


def base_toml(folder: Path, text: str = BASE_TOML, name: str = "base.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def results(out: Path) -> dict[str, bytes]:
    found = csv_bytes(out)
    for name in ("summary.csv", "summary.md"):
        found[name] = (out / name).read_bytes()
    return found


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """base.toml and its uninterrupted result (one worker, in this process)."""
    folder = tmp_path_factory.mktemp("base")
    toml = base_toml(folder)
    reference = folder / "reference"
    run_experiment(load_experiment(toml), reference, workers=1, progress=False, log=quiet)
    assert len(csv_bytes(reference)) == 4
    return toml, reference


def fresh_copy(reference: Path, target: Path) -> Path:
    import shutil

    shutil.copytree(reference, target)
    return target


# A Minefield that sleeps at each reset when FLFALCON_TEST_SLOW is set (in a child process), so
# a run lasts long enough to be signalled or locked against; it also accepts a float ``noise``
# argument, which it ignores (for NaN / inf / dates in the environment kwargs).
SLOW_ENV = """
import os
import time

import gymnasium as gym

from flfalcon.envs.minefield import MinefieldEnv


class SlowMinefield(MinefieldEnv):
    def __init__(self, noise=0.0, **kwargs):
        super().__init__(**kwargs)
        self.noise = noise

    def reset(self, *, seed=None, options=None):
        if os.environ.get("FLFALCON_TEST_SLOW"):
            time.sleep(float(os.environ["FLFALCON_TEST_SLOW"]))
        return super().reset(seed=seed, options=options)


if "SlowMinefield-v0" not in gym.registry:
    gym.register("SlowMinefield-v0", entry_point=SlowMinefield)
"""

SLOW_TOML = BASE_TOML.replace('"flfalcon/Minefield-v0"', '"SlowMinefield-v0"')

#: Runs the flfalcon command with the slow environment registered (argv from the command line).
SLOW_MAIN = (
    "import sys, flfalcon_slow_env; from flfalcon.cli import main; sys.exit(main(sys.argv[1:]))"
)


@pytest.fixture
def slow(tmp_path, monkeypatch):
    """A slow experiment file, and how to start the command on it in a child process."""
    (tmp_path / "flfalcon_slow_env.py").write_text(SLOW_ENV)
    monkeypatch.syspath_prepend(str(tmp_path))
    import flfalcon_slow_env  # noqa: F401 - registers SlowMinefield-v0 here too

    toml = base_toml(tmp_path, SLOW_TOML, "slow.toml")

    def start(out: Path, *extra: str, delay: str = "0.1", **popen) -> subprocess.Popen:
        env = dict(os.environ, FLFALCON_TEST_SLOW=delay)
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), *sys.path[1:]])
        argv = ["run", str(toml), "--out", str(out), "--workers", "1", "--no-progress", *extra]
        return subprocess.Popen(
            [sys.executable, "-c", SLOW_MAIN, *argv],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=default_sigint,
            **popen,
        )

    return toml, start


def wait_for_manifest(out: Path, proc: subprocess.Popen, extra: float = 0.3) -> None:
    deadline = time.monotonic() + 60
    while not (out / "manifest.json").exists() and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(0.02)
    time.sleep(extra)
    assert proc.poll() is None, "the run ended before the test could act on it"


# ================================================================ High 1: a lock on --out


def test_a_second_writer_is_refused_naming_the_holder_and_a_crash_releases_the_lock(
    slow, tmp_path, capsys
):
    toml, start = slow
    out = tmp_path / "X"
    holder = start(out)
    try:
        wait_for_manifest(out, holder)
        status, err = run_cli(capsys, "run", str(toml), "--out", str(out), "--seed", "2")
        line = one_line(err)
        assert status == 2, line
        assert re.search(rf"in use by another flfalcon process \(PID {holder.pid}\)", line), line
        assert (
            json.loads((out / "manifest.json").read_text())["experiment"]["protocol"]["seed"] == 1
        )
    finally:
        holder.kill()  # a crash: the OS releases the lock
        holder.wait()
    assert json.loads((out / "manifest.json").read_text())["status"] == "running"  # stale
    status, err = run_cli(
        capsys, "run", str(toml), "--out", str(out), "--workers", "1", "--no-progress"
    )
    assert status == 0, err
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


# ================================================================ High 4: large counts


def count_manifest_writes(monkeypatch) -> list[str]:
    written: list[str] = []
    real_replace = os.replace

    def replace(src, dst, *args, **kwargs):
        if Path(dst).name == "manifest.json":
            written.append(str(dst))
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", replace)
    return written


def test_the_manifest_is_not_rewritten_after_every_run(tmp_path, monkeypatch):
    experiment = load_experiment(base_toml(tmp_path)).with_changes(runs=40, trials=1)
    written = count_manifest_writes(monkeypatch)
    report = run_experiment(experiment, tmp_path / "out", workers=1, progress=False, log=quiet)
    assert report.completed == 80
    assert len(written) <= 3, f"{len(written)} manifest writes for 80 runs"


def test_absurd_run_counts_are_refused_in_one_line_before_any_work(base, tmp_path):
    toml, _ = base
    out = tmp_path / "out"
    # Under a 3 GB address-space limit, so that the old behaviour (16 GB) fails fast, not the host.
    limit = "import resource; resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30)); "
    code = limit + "import sys; from flfalcon.cli import main; sys.exit(main(sys.argv[1:]))"
    argv = ["run", str(toml), "--out", str(out), "--runs", "1000000000", "--no-progress"]
    proc = subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and "--allow-many-runs" in lines[0], lines
    assert "1000000000" in lines[0] and "10000" in lines[0].replace(",", ""), lines
    assert not (out / "runs").exists()


def test_memory_before_the_first_run_does_not_grow_with_the_run_count(base, tmp_path, monkeypatch):
    toml, _ = base
    from flfalcon.experiments import backends

    peak = {}

    def run(self, tasks, progress):
        peak["bytes"] = tracemalloc.get_traced_memory()[1]
        peak["tasks"] = len(tasks)
        raise KeyboardInterrupt
        yield  # a generator, like the real one

    monkeypatch.setattr(backends.SerialBackend, "run", run)
    experiment = load_experiment(toml).with_changes(runs=10**9)
    tracemalloc.start()
    try:
        with pytest.raises(ExperimentInterrupted):
            run_experiment(
                experiment,
                tmp_path / "out",
                workers=1,
                progress=False,
                log=quiet,
                allow_many_runs=True,
            )
    finally:
        tracemalloc.stop()
    assert peak["tasks"] == 2 * 10**9
    assert peak["bytes"] < 30 * 2**20, f"{peak['bytes'] / 2**20:.0f} MB before the first run"
    assert (tmp_path / "out" / "manifest.json").stat().st_size < 20_000


# ================================================================ Medium 5: damaged run CSVs


def cut_bytes(data: bytes) -> bytes:
    return data[:-5]


def garbage_row(data: bytes) -> bytes:
    lines = data.split(b"\n")
    lines[3] = b"x,y,z,garbage"
    return b"\n".join(lines)


def nul_byte(data: bytes) -> bytes:
    return data[:40] + b"\x00" + data[41:]


def flipped_digit(data: bytes) -> bytes:
    # Still a well-formed CSV with the right rows: only a checksum can tell.
    lines = data.split(b"\n")
    fields = lines[5].split(b",")
    fields[2] = b"7" if fields[2] != b"7" else b"8"  # the steps column
    lines[5] = b",".join(fields)
    return b"\n".join(lines)


@pytest.mark.parametrize("damage", [cut_bytes, garbage_row, nul_byte, flipped_digit])
@pytest.mark.parametrize("force", [False, True])
def test_a_damaged_run_csv_is_reported_in_one_line_and_recomputed(
    damage, force, base, tmp_path, capsys
):
    toml, reference = base
    out = fresh_copy(reference, tmp_path / "out")
    victim = out / "runs" / "q" / "run-1.csv"
    victim.write_bytes(damage(victim.read_bytes()))

    for command in ("summary", "plot"):
        status, err = run_cli(capsys, command, str(out))
        line = one_line(err)
        assert status == 2, line
        assert "runs/q/run-1.csv" in line and " is damaged (" in line, line

    argv = ["run", str(toml), "--out", str(out), "--workers", "1", "--no-progress"]
    status, err = run_cli(capsys, *argv, *(["--force"] if force else []))
    assert status == 0, err
    damaged = [line for line in err if " is damaged (" in line]
    assert len(damaged) == 1 and "runs/q/run-1.csv" in damaged[0], err
    assert results(out) == results(reference)
    set_aside = list((out / "discarded").rglob("run-1.csv"))
    assert [p.read_bytes() for p in set_aside] == [
        damage((reference / "runs/q/run-1.csv").read_bytes())
    ]


# ================================================================ Medium 6: damaged manifest

NESTED = "[" * 100_000 + "]" * 100_000


@pytest.mark.parametrize(
    "text",
    [
        "[]",
        '{"versions": "x"}',
        "MANIFEST with versions x",
        "MANIFEST with systems []",
        "MANIFEST with experiment []",
        "MANIFEST with status 3",
        NESTED,
        "{not json",
    ],
)
def test_a_manifest_of_the_wrong_shape_gives_one_line_and_force_recovers(
    text, base, tmp_path, capsys
):
    toml, reference = base
    out = fresh_copy(reference, tmp_path / "out")
    manifest = json.loads((out / "manifest.json").read_text())
    if text.startswith("MANIFEST with "):
        key, value = text[len("MANIFEST with ") :].split(" ", 1)
        manifest[key] = json.loads(value) if value[0] in "[{0123456789" else value
        text = json.dumps(manifest)
    (out / "manifest.json").write_text(text)

    for argv in (["summary", str(out)], ["plot", str(out)], ["run", str(toml), "--out", str(out)]):
        status, err = run_cli(capsys, *argv)
        line = one_line(err)
        assert status == 2, (argv, line)
        assert "manifest.json" in line, line
    argv = ["run", str(toml), "--out", str(out), "--workers", "1", "--no-progress", "--force"]
    status, err = run_cli(capsys, *argv)
    assert status == 0, err
    assert results(out) == results(reference)
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


# ================================================================ Medium 7: the start-up clean-up


def test_the_start_up_clean_up_removes_only_flfalcons_own_temporaries(base, tmp_path, capsys):
    toml, reference = base
    out = fresh_copy(reference, tmp_path / "out")
    mine = [
        out / ".tmp-notes.txt",
        out / "notes" / ".tmp-draft",
        out / "runs" / "q" / ".tmp-mine",
        out / "runs" / ".tmp-run-1.csv.abcdefgh",  # not a folder flfalcon writes temporaries in
    ]
    for p in mine:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("the user's own file")
    # A real leftover: a process that dies between writing a temporary file and renaming it.
    leftover_code = (
        "import os, sys; from flfalcon import files; "
        "os.replace = lambda *a: os._exit(0); files.atomic_write(sys.argv[1], 'x')"
    )
    target = out / "runs" / "q" / "run-1.csv"
    subprocess.run([sys.executable, "-c", leftover_code, str(target)], check=True)
    leftovers = [
        p for p in target.parent.iterdir() if p.name not in ("run-1.csv", "run-2.csv", ".tmp-mine")
    ]
    assert len(leftovers) == 1, leftovers

    argv = ["run", str(toml), "--out", str(out), "--workers", "1", "--no-progress"]
    status, err = run_cli(capsys, *argv)
    assert status == 0, err
    for p in mine:
        assert p.read_text() == "the user's own file", p
    assert not leftovers[0].exists()


# ================================================================ Medium 11, 12: config comparison

FALCON_TOML = (
    BASE_TOML
    + """\
[systems.f]
preset = "td-falcon"
overrides = { state_vigilance = 1.0 }
"""
)


def test_an_override_rewritten_in_another_form_keeps_the_finished_runs(tmp_path):
    out = tmp_path / "out"
    first = load_experiment(base_toml(tmp_path, FALCON_TOML))
    run_experiment(first, out, workers=1, progress=False, log=quiet)
    rewritten = FALCON_TOML.replace("state_vigilance = 1.0", "state_vigilance = 1")
    second = load_experiment(base_toml(tmp_path, rewritten, "rewritten.toml"))
    report = run_experiment(second, out, workers=1, progress=False, log=quiet)
    assert (report.skipped, report.completed, report.discarded) == (6, 0, [])
    # ... and the two forms do compute the same runs.
    fresh = tmp_path / "fresh"
    run_experiment(second, fresh, workers=1, progress=False, log=quiet)
    assert csv_bytes(fresh) == csv_bytes(out)


def test_a_different_override_type_is_still_a_change(tmp_path):
    from flfalcon.experiments.config import config_differences

    a = parse_experiment({**_base_data(), "systems": {"q": {"overrides": {"x": True}}}})
    b = parse_experiment({**_base_data(), "systems": {"q": {"overrides": {"x": 1}}}})
    assert config_differences(a.to_dict(), b.to_dict()) == ["systems.q.overrides.x: true -> 1"]
    assert a.fingerprint("q") != b.fingerprint("q")


def _base_data() -> dict:
    import tomllib

    return tomllib.loads(BASE_TOML)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_nan_or_inf_in_the_environment_kwargs_resumes(value, slow, tmp_path):
    data = _base_data()
    data["environment"] = {"id": "SlowMinefield-v0", "kwargs": {"size": 8, "noise": float(value)}}
    experiment = parse_experiment(data)
    out = tmp_path / "out"
    run_experiment(experiment, out, workers=1, progress=False, log=quiet)
    report = run_experiment(experiment, out, workers=1, progress=False, log=quiet)
    assert (report.skipped, report.completed, report.discarded) == (4, 0, [])
    assert "summary.md" in {p.name for p in out.iterdir()}


# ================================================================ Medium 14: Ray


def needs_ray():
    return pytest.importorskip("ray", reason="Ray is not installed (pip install 'flfalcon[ray]')")


def test_an_unreachable_ray_address_fails_within_a_bounded_time_in_one_line(base, tmp_path):
    needs_ray()
    toml, _ = base
    argv = ["run", str(toml), "--out", str(tmp_path / "o"), "--backend", "ray"]
    argv += ["--ray-address", "127.0.0.1:1", "--no-progress"]
    started = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "flfalcon.cli", *argv], capture_output=True, text=True, timeout=90
    )
    assert time.monotonic() - started < 60
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert len(lines) == 1 and "127.0.0.1:1" in lines[0], lines


def test_the_ray_extra_has_what_the_ray_client_address_in_the_help_needs():
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert any(re.match(r"ray\[[^]]*client[^]]*\]", r) for r in extras["ray"]), extras["ray"]


def test_ctrl_c_during_a_ray_run_leaves_no_process_and_no_running_manifest(tmp_path):
    needs_ray()
    psutil = pytest.importorskip("psutil")  # a dependency of Ray
    toml = base_toml(tmp_path, BASE_TOML.replace('preset = "q-learning"', 'preset = "td-falcon"'))
    out = tmp_path / "out"
    argv = ["run", str(toml), "--out", str(out), "--backend", "ray", "--workers", "2"]
    # Long enough that the runs are still going when the signal comes, however fast the step
    # (20,000 of these 8 x 8 trials took under 5 s with the compiled step).
    argv += ["--trials", "1000000", "--no-progress"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "flfalcon.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    try:
        wait_for_manifest(out, proc, extra=0.0)
        deadline = time.monotonic() + 60
        children = []
        while time.monotonic() < deadline:  # wait for Ray's workers to be training
            children = psutil.Process(proc.pid).children(recursive=True)
            if sum("ray::" in " ".join(c.cmdline()) for c in children if c.is_running()) >= 2:
                break
            time.sleep(0.2)
        time.sleep(1.0)
        children = psutil.Process(proc.pid).children(recursive=True)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C does
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    # Ray's agents notice on their own that the raylet is gone: about a minute under heavy load.
    _, alive = psutil.wait_procs(children, timeout=120)
    assert not alive, [" ".join(p.cmdline()) for p in alive]


# ================================================================ Low: parse-time checks


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b'name = "caf\xe9"\n', "not UTF-8"),
        (b"x = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
        (
            BASE_TOML.replace("max_steps = 20", "max_steps = 20, when = 1979-05-27").encode(),
            "environment.kwargs.when",
        ),
        (
            (BASE_TOML + "overrides = { start = 07:32:00 }\n").encode(),
            "systems.mc.overrides.start",
        ),
    ],
    ids=["latin-1", "nested", "date-in-kwargs", "time-in-overrides"],
)
def test_bad_toml_files_give_one_line(content, message, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    status, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"))
    line = one_line(err)
    assert status == 2 and message in line, line


def test_a_date_is_refused_even_where_the_environment_would_accept_it(slow, tmp_path, capsys):
    text = SLOW_TOML.replace("max_steps = 20", "max_steps = 20, noise = 1979-05-27")
    path = base_toml(tmp_path, text, "date.toml")
    status, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"))
    line = one_line(err)
    assert status == 2 and "environment.kwargs.noise" in line, line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("[summary]\nbootstrap_resamples = 1000000000000\n", "summary.bootstrap_resamples"),
        ("[systems.q]\n", None),  # placeholder, replaced below
        ('[[figures]]\nname = "' + "f" * 300 + '"\nmetric = "success"\n', "figures[0].name"),
    ],
    ids=["resamples", "label", "figure-name"],
)
def test_absurd_sizes_are_refused_at_parse_time_before_compute(change, message, tmp_path, capsys):
    if message is None:
        text, message = BASE_TOML.replace("[systems.q]", f"[systems.{'q' * 300}]"), "system label"
    else:
        text = BASE_TOML + change
    path = base_toml(tmp_path, text)
    started = time.monotonic()
    status, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"))
    line = one_line(err)
    assert status == 2 and message in line, line
    assert len(line) < 600, line
    assert not (tmp_path / "o").exists()  # refused before anything was computed
    assert time.monotonic() - started < 10


# ================================================================ Low: discards, signals, workers


def test_two_forced_runs_in_the_same_second_keep_both_sets_aside(base, tmp_path, monkeypatch):
    toml, reference = base
    out = fresh_copy(reference, tmp_path / "out")
    from flfalcon.experiments import runner

    class FrozenClock(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=tz)

    monkeypatch.setattr(runner._dt, "datetime", FrozenClock)
    experiment = load_experiment(toml)
    for seed in (2, 3):
        changed = experiment.with_changes(seed=seed)
        run_experiment(changed, out, workers=1, force=True, progress=False, log=quiet)
    set_aside = sorted((out / "discarded").rglob("*.csv"))
    assert len(set_aside) == 8, set_aside
    assert {p.read_bytes() for p in set_aside} >= set(csv_bytes(reference).values())


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_sigterm_and_sighup_leave_the_manifest_interrupted(signum, slow, tmp_path):
    _, start = slow
    out = tmp_path / "out"
    proc = start(out)
    wait_for_manifest(out, proc)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err, err
    assert "run the same command again to resume" in err
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    assert not list(out.rglob(".tmp-*"))


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="reads /proc/<pid>/maps")
@pytest.mark.parametrize("delay", [0.0, 0.1, 0.3])
def test_ctrl_c_during_the_imports_prints_no_traceback(delay, tmp_path):
    command = [sys.executable, "-m", "flfalcon.cli", "agents"]
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))  # a cold cache: slow imports
    proc = subprocess.Popen(
        command,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=default_sigint,
    )
    # numpy's core library is mapped once flfalcon's imports have begun (nothing imports numpy
    # before flfalcon/__init__.py); before that it is Python's own start-up, not flfalcon's.
    maps = Path(f"/proc/{proc.pid}/maps")
    deadline = time.monotonic() + 30
    while proc.poll() is None and time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            if "_multiarray_umath" in maps.read_text():
                break
        time.sleep(0.002)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert "Traceback" not in err, err
    assert proc.returncode in (0, 130), (proc.returncode, err)  # 0: it was done before


def test_workers_are_capped_at_the_tasks_and_the_cores(base, tmp_path, monkeypatch):
    toml, reference = base
    import multiprocessing.context

    from flfalcon.experiments.backends import default_workers

    started = []
    real_start = multiprocessing.context.SpawnProcess.start

    def start(self):
        started.append(self.name)
        return real_start(self)

    monkeypatch.setattr(multiprocessing.context.SpawnProcess, "start", start)
    messages = []
    experiment = load_experiment(toml)
    run_experiment(
        experiment, tmp_path / "out", workers=10_000, progress=False, log=messages.append
    )
    expected = min(4, default_workers())
    assert len(started) <= expected, started
    assert f"{expected} workers" in messages[0] or expected == 1, messages
    assert csv_bytes(tmp_path / "out") == csv_bytes(reference)


# ================================================================ Low: summary, window, plots


def test_the_summary_says_no_data_for_a_system_without_a_complete_run(base, tmp_path, capsys):
    _, reference = base
    out = fresh_copy(reference, tmp_path / "out")
    for p in (out / "runs" / "mc").iterdir():
        p.unlink()
    status, err = run_cli(capsys, "summary", str(out))
    assert status == 0, err
    md = (out / "summary.md").read_text()
    mc_rows = [line for line in md.splitlines() if line.startswith("| Monte-Carlo-Simulation |")]
    assert len(mc_rows) == 2 and "never" not in mc_rows[1] and "no data" in mc_rows[1], mc_rows
    rows = [line.split(",") for line in (out / "summary.csv").read_text().splitlines()]
    first = [r for r in rows if r[0] == "mc" and r[2] == "first_trial_reaching"]
    assert first and all(r[6:] == ["NA"] * 4 for r in first), first


def per_run_rates(out: Path) -> list[tuple[str, int, float]]:
    """Every window-dependent rate the runner keeps per run (in the manifest or its run log)."""
    found = []

    def visit(value, label=None, run=None):
        if isinstance(value, dict):
            if "final_success_rate" in value:
                found.append(
                    (value.get("system", label), value.get("run", run), value["final_success_rate"])
                )
            for k, v in value.items():
                visit(v, k if label is None and isinstance(v, dict) else label, run)

    manifest = json.loads((out / "manifest.json").read_text())
    for label, system in manifest["systems"].items():
        for k, entry in system.get("runs", {}).items():
            if "final_success_rate" in entry:
                found.append((label, int(k), entry["final_success_rate"]))
    for p in out.glob("*.jsonl"):
        for line in p.read_text().splitlines():
            entry = json.loads(line)
            if "final_success_rate" in entry:
                found.append((entry["system"], entry["run"], entry["final_success_rate"]))
    return found


def test_changing_the_window_on_resume_leaves_no_rate_of_the_old_window(base, tmp_path):
    toml, reference = base
    out = fresh_copy(reference, tmp_path / "out")
    experiment = load_experiment(toml)
    narrower = parse_experiment(
        {**experiment.to_dict(), "protocol": {**experiment.to_dict()["protocol"], "window": 3}}
    )
    report = run_experiment(narrower, out, workers=1, progress=False, log=quiet)
    assert report.skipped == 4
    from flfalcon.experiments.storage import read_run

    for label, k, rate in per_run_rates(out):
        success = read_run(out / "runs" / label / f"run-{k}.csv")["success"]
        assert rate == windowed_rate_at(success, len(success), 3), (label, k, rate)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["experiment"]["protocol"]["window"] == 3


def many_systems_experiment(n: int):
    data = _base_data()
    data["systems"] = {f"s{i}": {"preset": "monte-carlo", "name": f"S{i}"} for i in range(n)}
    data["figures"] = [{"name": "success", "metric": "success"}]
    return parse_experiment(data)


def fake_runs(experiment, trials=20):
    rng = np.random.default_rng(0)
    run = {
        "success": rng.random(trials) < 0.5,
        "code_population": np.zeros(trials, dtype=np.int64),
        "exploitation_rate": np.zeros(trials),
    }
    return {s.label: [run, run] for s in experiment.systems}


@pytest.mark.parametrize("n", [11, 20, 21, 45])
def test_plot_colours_never_repeat(n, monkeypatch):
    from matplotlib.axes import Axes

    from flfalcon.experiments.plotting import plot_figure

    colours = []
    real_plot = Axes.plot

    def plot(self, *args, **kwargs):
        from matplotlib.colors import to_hex

        colours.append(to_hex(kwargs["color"], keep_alpha=True))
        return real_plot(self, *args, **kwargs)

    monkeypatch.setattr(Axes, "plot", plot)
    experiment = many_systems_experiment(n)
    plot_figure(experiment, experiment.figures[0], fake_runs(experiment))
    assert len(colours) == n and len(set(colours)) == n, colours


def test_a_pipe_in_a_system_name_does_not_break_the_summary_table():
    from flfalcon.experiments.summary import summary_markdown

    data = _base_data()
    data["systems"]["q"]["name"] = "Q | tabular"
    experiment = parse_experiment(data)
    md = summary_markdown(experiment, summarize(experiment, fake_runs(experiment)))
    for line in md.splitlines():
        if line.startswith("| System |"):
            expected = len(re.split(r"(?<!\\)\|", line))
        elif line.startswith("| Q "):
            assert len(re.split(r"(?<!\\)\|", line)) == expected, line
            assert "Q \\| tabular" in line, line


def test_checksums_are_recorded_for_every_complete_run(base):
    _, reference = base
    recorded = {}
    for p in reference.glob("*.jsonl"):
        for line in p.read_text().splitlines():
            entry = json.loads(line)
            recorded[entry["file"]] = entry["sha256"]
    actual = {
        str(p.relative_to(reference)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted((reference / "runs").rglob("*.csv"))
    }
    assert recorded == actual


def as_format_1(out: Path) -> None:
    """Turn a result directory into what flfalcon wrote before issue 18 (manifest format 1)."""
    manifest = json.loads((out / "manifest.json").read_text())
    experiment = parse_experiment(manifest["experiment"])
    manifest["format"] = 1
    manifest.pop("run_log"), manifest.pop("complete_runs")
    manifest["seeds"]["runs"] = {
        str(k): {"env_seed": 0, "agent_seed": 0} for k in range(1, experiment.runs + 1)
    }
    for label, system in manifest["systems"].items():
        system["runs"] = {
            str(k): {"status": "complete", "file": f"runs/{label}/run-{k}.csv"}
            for k in range(1, experiment.runs + 1)
        }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    (out / "runs.jsonl").unlink()


@pytest.mark.parametrize("damage", [None, garbage_row], ids=["intact", "garbage-row"])
def test_a_directory_of_the_previous_format_resumes(damage, base, tmp_path, capsys):
    toml, reference = base
    out = fresh_copy(reference, tmp_path / "out")
    as_format_1(out)
    if damage is not None:
        victim = out / "runs" / "mc" / "run-2.csv"
        victim.write_bytes(damage(victim.read_bytes()))
    argv = ["run", str(toml), "--out", str(out), "--workers", "1", "--no-progress"]
    status, err = run_cli(capsys, *argv)
    assert status == 0, err
    assert f"resuming: {3 if damage else 4} of 4 runs" in "\n".join(err), err
    assert results(out) == results(reference)
    assert len((out / "runs.jsonl").read_text().splitlines()) == 4  # each run now recorded


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="POSIX signal masks")
def test_a_ctrl_c_while_the_workers_start_is_not_lost():
    """The local pool starts its workers with SIGINT blocked in the driver's thread: a Ctrl-C
    in that window still interrupts the driver (it was ignored, and the run went on to its
    end), and the children started there inherit the block."""
    from flfalcon.experiments.backends import _sigint_deferred

    # Python's own handler, even if this suite was started with SIGINT ignored (default_sigint).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), _sigint_deferred():
            assert signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])
