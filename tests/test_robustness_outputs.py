"""Robustness of the output directory, the experiment file and the run log.

Symbolic links planted inside ``--out``, a CSV copied back from ``discarded/``, oversized or
special experiment files, absurd trial counts, a run log of hundreds of thousands of records,
and the classic suite's up-front checks. Every case is listed in ``docs/reliability.md``. The
experiments are the tiny ``base.toml`` of ``experiment_helpers`` (Minefield 8 x 8, 2 systems x
2 runs x 20 trials), so the file runs in well under a minute on two cores.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import pytest

from experiment_helpers import BASE_TOML, csv_bytes, one_line, run_cli
from flfalcon.cli import main
from flfalcon.experiments import load_experiment, run_experiment, storage
from flfalcon.files import atomic_write

VICTIM_TEXT = b"my thesis\nlast line"


def quiet(message: str) -> None:
    pass


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """base.toml and its uninterrupted result (one worker, in this process)."""
    folder = tmp_path_factory.mktemp("base")
    toml = folder / "base.toml"
    toml.write_text(BASE_TOML)
    reference = folder / "reference"
    run_experiment(load_experiment(toml), reference, workers=1, progress=False, log=quiet)
    assert len(csv_bytes(reference)) == 4
    return toml, reference


def victim(folder: Path) -> Path:
    path = folder / "victim.txt"
    path.write_bytes(VICTIM_TEXT)
    os.utime(path, (1_000_000_000, 1_000_000_000))
    return path


def untouched(path: Path) -> bool:
    return path.read_bytes() == VICTIM_TEXT and path.stat().st_mtime == 1_000_000_000


# -- symbolic links inside --out


def plant_file_link(out: Path, name: str, target: Path) -> None:
    (out / name).parent.mkdir(parents=True, exist_ok=True)
    (out / name).symlink_to(target)


@pytest.mark.parametrize(
    "name",
    [
        ".flfalcon-lock",
        "runs.jsonl",
        "manifest.json",
        "summary.csv",
        "summary.md",
        "runs/q/run-1.csv",
        "runs/mc/run-2.csv",
    ],
)
def test_a_file_link_inside_out_is_refused_and_its_target_untouched(name, base, tmp_path, capsys):
    toml, _ = base
    out = tmp_path / "sym"
    out.mkdir()
    target = victim(tmp_path)
    plant_file_link(out, name, target)
    status, lines = run_cli(capsys, "run", str(toml), "--out", str(out), "--workers", "1")
    assert status == 2
    line = one_line(lines)
    assert f"{out / name}: is a symbolic link" in line and "choose another --out" in line
    assert untouched(target)
    assert (out / name).is_symlink()
    assert not (out / "runs.jsonl").exists() or name == "runs.jsonl"


@pytest.mark.parametrize("name", ["runs/q", "runs", "figures", "discarded", "runs/old"])
def test_a_folder_link_inside_out_is_refused_and_receives_nothing(name, base, tmp_path, capsys):
    toml, reference = base
    out = tmp_path / "sym"
    shutil.copytree(reference, out)  # a complete directory: --force below would discard runs
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "run-1.csv").write_bytes(VICTIM_TEXT)
    if (out / name).exists():
        shutil.rmtree(out / name)
    (out / name).parent.mkdir(parents=True, exist_ok=True)
    (out / name).symlink_to(elsewhere, target_is_directory=True)
    status, lines = run_cli(
        capsys, "run", str(toml), "--out", str(out), "--workers", "1", "--seed", "2", "--force"
    )
    assert status == 2
    assert f"{out / name}: is a symbolic link" in one_line(lines)
    assert sorted(p.name for p in elsewhere.iterdir()) == ["run-1.csv"]
    assert (elsewhere / "run-1.csv").read_bytes() == VICTIM_TEXT


def test_writes_inside_out_follow_no_link_even_when_one_appears_after_the_checks(tmp_path):
    """The writes themselves (not only the start-up check) follow no link: a folder link that
    appears later, or a file link, is refused at the write."""
    from flfalcon.files import LinkRefused, open_no_follow

    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "runs" / "q").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(LinkRefused, match="is a symbolic link"):
        atomic_write(out / "runs" / "q" / "run-1.csv", "x", inside=out)
    assert list(elsewhere.iterdir()) == []
    target = victim(tmp_path)
    (out / "summary.csv").symlink_to(target)
    with pytest.raises(LinkRefused):
        atomic_write(out / "summary.csv", "x", inside=out)
    with pytest.raises(LinkRefused):
        open_no_follow(out, out / "summary.csv", os.O_RDWR | os.O_APPEND)
    assert untouched(target)
    assert [p.name for p in (out / "runs").iterdir()] == ["q"]  # no temporary file is left
    # The output directory itself may be a link: it is the path the user gave.
    linked = tmp_path / "linked-out"
    linked.symlink_to(out, target_is_directory=True)
    atomic_write(linked / "figures" / "a.png", b"png", inside=linked)
    assert (out / "figures" / "a.png").read_bytes() == b"png"


# -- a CSV copied back from discarded/


def test_a_csv_copied_back_from_discarded_is_not_trusted_on_resume(base, tmp_path, capsys):
    toml, seed_1 = base
    seed_2 = tmp_path / "seed-2"
    run_experiment(
        load_experiment(toml).with_changes(seed=2), seed_2, workers=1, progress=False, log=quiet
    )
    out = tmp_path / "out"
    shutil.copytree(seed_1, out)
    # Seed 2 with one run: every seed-1 run is set aside; runs.jsonl keeps their records.
    status, _ = run_cli(
        capsys, "run", str(toml), "--out", str(out), "--workers", "1", "--seed", "2",
        "--runs", "1", "--force", "--no-progress",
    )  # fmt: skip
    assert status == 0
    (discarded,) = (out / "discarded").iterdir()
    shutil.copy(discarded / "runs" / "q" / "run-2.csv", out / "runs" / "q" / "run-2.csv")
    status, lines = run_cli(
        capsys, "run", str(toml), "--out", str(out), "--workers", "1", "--seed", "2",
        "--force", "--no-progress",
    )  # fmt: skip
    assert status == 0
    assert any(
        "runs/q/run-2.csv is not a run of this configuration (its record in runs.jsonl is of a "
        "run made under another configuration" in line
        for line in lines
    ), lines
    assert csv_bytes(out) == csv_bytes(seed_2)
    assert (out / "summary.csv").read_bytes() == (seed_2 / "summary.csv").read_bytes()


def test_summary_refuses_a_run_whose_record_is_of_another_configuration(base, tmp_path, capsys):
    toml, reference = base
    out = tmp_path / "out"
    shutil.copytree(reference, out)
    log = out / "runs.jsonl"
    lines = log.read_text().splitlines()
    record = json.loads(lines[0])
    record["fingerprint"] = "0" * 16
    log.write_text("\n".join([*lines, json.dumps(record, sort_keys=True)]) + "\n")
    status, err = run_cli(capsys, "summary", str(out))
    assert status == 2
    assert "made under another configuration" in one_line(err)


# -- the experiment file


def limited_memory() -> None:
    """``Popen(preexec_fn=...)``: 2 GB of address space at most, so a read without bound fails
    in the child rather than exhausting the machine."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


@pytest.mark.parametrize("path", ["/dev/zero", "/dev/null", "FOLDER", "FIFO"])
def test_a_special_file_as_the_experiment_is_refused_at_once(path, tmp_path):
    if path == "FOLDER":
        path = str(tmp_path)
    elif path == "FIFO":
        if not hasattr(os, "mkfifo"):
            pytest.skip("no FIFOs here")
        path = str(tmp_path / "fifo.toml")
        os.mkfifo(path)  # nobody writes: a read would block for ever
    elif not Path(path).exists():
        pytest.skip(f"no {path} here")
    status, lines = run_subprocess("run", path, "--out", str(tmp_path / "out"))
    assert status == 2
    line = one_line(lines)
    assert ("not a regular file" in line or "a folder" in line) and "TOML file" in line
    assert not (tmp_path / "out").exists()


def test_an_experiment_file_above_the_size_limit_is_refused(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_text(BASE_TOML + "#" * (1 << 20))
    status, lines = run_cli(capsys, "run", str(big), "--out", str(tmp_path / "out"))
    assert status == 2
    assert "larger than 1,048,576 bytes, the limit for an experiment file" in one_line(lines)
    small = tmp_path / "small.toml"
    small.write_text(BASE_TOML + "#" * 1000)
    assert load_experiment(small).trials == 20


# -- trials


def run_subprocess(*argv: str, timeout: float = 120) -> tuple[int, list[str]]:
    """``python -m flfalcon.cli ARGV`` under a memory limit (Linux): exit status, stderr lines.

    A child, so that a command that would read or run without bound fails on its own.
    """
    proc = subprocess.run(
        [sys.executable, "-m", "flfalcon.cli", *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=limited_memory if sys.platform.startswith("linux") else None,
    )
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    return proc.returncode, proc.stderr.strip().splitlines()


@pytest.mark.parametrize("trials", ["100000000000000000000000", "10000001"])
def test_absurd_trial_counts_are_refused_in_one_line_before_any_work(trials, base, tmp_path):
    toml, _ = base
    text = BASE_TOML.replace("trials = 20", f"trials = {trials}")
    path = tmp_path / "many.toml"
    path.write_text(text)
    out = tmp_path / "out"
    status, lines = run_subprocess("run", str(path), "--out", str(out), "--workers", "1")
    assert status == 2
    assert (
        f"{trials} trials per run is more than the limit of 10,000,000; pass --allow-many-trials"
        in one_line(lines)
    )
    assert not out.exists()
    status, lines = run_subprocess(
        "run", str(toml), "--trials", trials, "--out", str(out), "--workers", "1"
    )
    assert status == 2 and "--allow-many-trials" in one_line(lines)


# -- the run log


def padded_log(reference: Path, out: Path, n: int, before: bool) -> int:
    """``reference`` copied to ``out``, its runs.jsonl padded with ``n`` records of runs that
    are not there (before or after the real ones); returns the log's size."""
    shutil.copytree(reference, out)
    log = out / "runs.jsonl"
    real = log.read_bytes()
    first = json.loads(real.splitlines()[0])
    pad = b"".join(
        json.dumps(
            {**first, "system": "old", "run": i, "file": f"runs/old/run-{i}.csv"},
            sort_keys=True,
            separators=(",", ":"),
        ).encode()
        + b"\n"
        for i in range(1, n + 1)
    )
    log.write_bytes(pad + real if before else real + pad)
    return log.stat().st_size


@pytest.mark.parametrize("before", [True, False], ids=["padding-first", "padding-last"])
def test_resuming_reads_the_run_log_only_as_far_as_needed(before, base, tmp_path, monkeypatch):
    toml, reference = base
    out = tmp_path / "out"
    size = padded_log(reference, out, 100_000, before)
    assert size > 25_000_000
    parsed = []
    real_loads = storage.json.loads

    def loads(text, **kwargs):
        if isinstance(text, bytes) and b'"sha256"' in text:  # a line of the run log
            parsed.append(text)
        return real_loads(text, **kwargs)

    monkeypatch.setattr(storage.json, "loads", loads)
    experiment = load_experiment(toml)
    tracemalloc.start()
    try:
        report = run_experiment(experiment, out, workers=1, progress=False, log=quiet)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert report.skipped == 4 and report.completed == 0
    assert csv_bytes(out) == csv_bytes(reference)
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()
    # Each present run's record is parsed (by the resume and by the summary), not 100,000 others.
    assert len(parsed) <= 8, len(parsed)
    assert peak < 8_000_000, peak  # the log is 29 MB
    assert (out / "runs.jsonl").stat().st_size == size  # nothing cut, nothing added


def test_the_run_log_drops_only_a_cut_last_line_reading_only_its_end(tmp_path):
    out = tmp_path
    lines = [json.dumps({"system": "q", "run": k, "sha256": "x" * 64}) for k in (1, 2)]
    whole = ("\n".join(lines) + "\n").encode()
    (out / "runs.jsonl").write_bytes(whole + b"x" * 5_000_000 + b'{"system": "q", "ru')
    tracemalloc.start()
    try:
        with storage.RunLog(out):
            pass
        records = storage.read_run_log(out)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert (out / "runs.jsonl").read_bytes() == whole
    assert peak < 3_000_000, peak  # read back from the end in blocks, not as a whole
    assert sorted(records) == [("q", 1), ("q", 2)]
    assert storage.read_run_log(out, [("q", 2)]) == {("q", 2): json.loads(lines[1])}


def test_the_run_log_keeps_the_latest_record_and_skips_overlong_lines(tmp_path):
    records = [
        {"system": "q", "run": 1, "sha256": "a"},
        {"system": "q", "run": 1, "sha256": "b"},
        {"system": "q", "run": 2, "sha256": "c"},
    ]
    text = b"".join(json.dumps(r, separators=(",", ":")).encode() + b"\n" for r in records)
    huge = b'{"system":"q","run":2,"sha256":"' + b"z" * (3 << 20) + b'"}\n'
    (tmp_path / "runs.jsonl").write_bytes(text + huge + b"not json\n")
    got = storage.read_run_log(tmp_path)
    assert got == {("q", 1): records[1], ("q", 2): records[2]}
    assert storage.read_run_log(tmp_path, [("q", 1)]) == {("q", 1): records[1]}


# -- the classic suite checks everything before its first run


def test_reproduce_classic_refuses_an_unknown_agent_like_minefield(tmp_path, capsys):
    out = tmp_path / "classic"
    status, lines = run_cli(capsys, "reproduce", "classic", "--agents", "typo", "--out", str(out))
    assert status == 2
    line = one_line(lines)
    assert "unknown system 'typo' in --agents; the classic suite has" in line
    assert "q-learning" in line
    assert not out.exists()
    status, lines = run_cli(capsys, "reproduce", "minefield", "--agents", "typo", "--out", str(out))
    assert status == 2 and "unknown system 'typo' in --agents" in one_line(lines)


def test_reproduce_classic_without_minigrid_fails_before_the_first_run(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setitem(sys.modules, "minigrid", None)  # import minigrid raises ImportError
    out = tmp_path / "classic"
    status, lines = run_cli(
        capsys, "reproduce", "classic", "--quick", "--runs", "1", "--trials", "2", "--out", str(out)
    )
    assert status == 2
    line = one_line(lines)
    from flfalcon.install import extra_install_hint

    assert "classic/minigrid.toml" in line and extra_install_hint("classic") in line
    assert "nothing was run" in line
    assert not out.exists()


# -- play: signals, temporary files, frame rates


def train(tmp_path: Path, env_id: str, name: str, *extra: str) -> Path:
    model = tmp_path / name
    argv = ["train", env_id, "--agent", "q-learning", "--trials", "2", "--save", str(model)]
    assert main([*argv, *extra]) == 0
    return model


@pytest.fixture(scope="module")
def minefield_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("model")
    return train(folder, "flfalcon/Minefield-v0", "mf.npz", "--env-kwargs", "size=8,n_mines=3")


def test_a_gif_frame_rate_too_slow_for_the_format_is_refused_before_the_episodes(
    minefield_model, tmp_path, capsys
):
    out = tmp_path / "slow.gif"
    argv = ["play", str(minefield_model), "--render", "gif", "--out", str(out)]
    status, lines = run_cli(capsys, *argv, "--fps", "0.001")
    assert status == 2
    assert "argument --fps: expected at least 0.01 frames per second" in one_line(lines)
    assert not out.exists()
    status, _ = run_cli(capsys, *argv, "--fps", "0.01", "--episodes", "1")
    assert status == 0 and out.read_bytes()[:6] == b"GIF89a"


def orphan(folder: Path, target: str, random: str = "abcdefgh") -> Path:
    path = folder / f".tmp-{target}.{random}.flfalcon-tmp"
    path.write_bytes(b"x" * 1000)
    return path


def test_play_removes_the_temporary_files_a_killed_play_left(minefield_model, tmp_path, capsys):
    import fcntl

    out = tmp_path / "play.txt"
    left = orphan(tmp_path, "play.txt")
    gif_left = orphan(tmp_path, "play.gif")  # another target's: not this play's to remove
    users = tmp_path / ".tmp-notes"
    users.write_text("mine")
    busy = orphan(tmp_path, "play.txt", "busy0000")  # a play still writing holds its lock
    with busy.open("rb") as holder:
        fcntl.flock(holder.fileno(), fcntl.LOCK_EX)
        status, _ = run_cli(capsys, "play", str(minefield_model), "--out", str(out))
    assert status == 0 and out.exists()
    assert not left.exists()
    assert busy.exists() and gif_left.exists() and users.read_text() == "mine"


def test_sigkill_during_play_then_play_again_leaves_no_temporary_file(minefield_model, tmp_path):
    import signal

    out = tmp_path / "long.txt"
    argv = [sys.executable, "-m", "flfalcon.cli", "play", str(minefield_model)]
    proc = subprocess.Popen([*argv, "--episodes", "100000000", "--out", str(out)])
    try:
        temporaries = wait_for(lambda: list(tmp_path.glob(".tmp-long.txt.*")), proc)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert temporaries[0].exists()
    subprocess.run([*argv, "--episodes", "1", "--out", str(out)], check=True, timeout=120)
    assert out.exists()
    assert not list(tmp_path.glob(".tmp-*"))


def wait_for(found, proc: subprocess.Popen, timeout: float = 120):
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = found()
        if value:
            return value
        assert proc.poll() is None, "the play ended early"
        time.sleep(0.1)
    raise AssertionError("timed out")


def test_sigterm_stops_a_pygame_rendered_gif_play_and_removes_its_temporary(tmp_path):
    import signal

    pytest.importorskip("pygame", reason="CartPole renders with pygame")
    model = train(tmp_path, "CartPole-v1", "cp.npz")
    out = tmp_path / "cp.gif"
    proc = subprocess.Popen(
        [sys.executable, "-m", "flfalcon.cli", "play", str(model), "--render", "gif"]
        + ["--episodes", "100000", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        (temporary,) = wait_for(lambda: list(tmp_path.glob(".tmp-cp.gif.*")), proc)
        wait_for(lambda: temporary.stat().st_size > 2000, proc)  # frames are being rendered
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err
    assert not temporary.exists() and not out.exists()


# -- training stopped by a reward outside reward_range


BAD_RANGE = '{"reward_range": [0, 0.5]}'
BAD_RANGE_TOML = """\
name = "bad-range"
[environment]
id = "CartPole-v1"
[protocol]
runs = 2
trials = 2
seed = 1
[systems.td]
preset = "td-falcon"
overrides = { reward_range = [0, 0.5] }
"""


@pytest.mark.parametrize(
    ("param", "message"),
    [
        (
            BAD_RANGE,
            r"reward 1\.0 is outside the declared reward_range \[0\.0, 0\.5\]; pass a range that "
            r"holds every reward of the environment",
        ),
        (
            '{"observation_bounds": [[0, 0, 0, 0], [0.1, 0.1, 0.1, 0.1]]}',
            r"observation value \S+ at position \d is outside the space's bounds \[0\.0, 0\.1\]",
        ),
    ],
    ids=["reward_range", "observation_bounds"],
)
def test_a_value_outside_the_declared_range_stops_train_in_one_line(
    param, message, tmp_path, capsys
):
    argv = ["train", "CartPole-v1", "--agent", "td-falcon", "--trials", "2"]
    status, lines = run_cli(capsys, *argv, "--save", str(tmp_path / "x.npz"), "--param", param)
    assert status == 2
    prefix = "flfalcon train: error: training td-falcon on CartPole-v1: "
    assert re.fullmatch(re.escape(prefix) + message, one_line(lines)), lines
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_reward_outside_reward_range_stops_run_in_one_line(workers, tmp_path, capsys):
    toml = tmp_path / "bad.toml"
    toml.write_text(BAD_RANGE_TOML)
    out = tmp_path / "out"
    argv = ["run", str(toml), "--out", str(out), "--workers", workers, "--no-progress"]
    status, lines = run_cli(capsys, *argv)
    assert status == 1
    line = one_line([x for x in lines if not x.startswith("bad-range: ")])
    assert re.fullmatch(
        r"flfalcon run: a run failed: td run [12]: reward 1\.0 is outside the declared "
        r"reward_range \[0\.0, 0\.5\]; pass a range that holds every reward of the environment",
        line,
    ), line
    assert json.loads((out / "manifest.json").read_text())["status"] == "failed"
