"""``flfalcon reproduce`` at this checkout against another commit, cold and warm, taking turns.

Run from the repository root (a git checkout)::

    python benchmarks/bench_reproduce_ab.py 03a5ec1                       # pursuit, 3 rounds
    python benchmarks/bench_reproduce_ab.py 03a5ec1 --experiment minefield --rounds 1
    python benchmarks/bench_reproduce_ab.py HEAD~1 --experiment minefield --quick --rounds 1

The wall time of a whole reproduction on this shared machine drifts by a quarter within an hour,
so two versions timed an hour apart cannot be compared. Here they take turns: in each round the
commit runs, then this checkout (the other way round in odd rounds), each first on an empty
``NUMBA_CACHE_DIR`` (a first run after installation: every worker compiles) and then again on the
cache that left (any later run). The commit's ``src`` is taken with ``git archive`` into a
temporary folder and put first on ``PYTHONPATH``; every run is a fresh ``flfalcon reproduce
EXPERIMENT --force --no-progress`` process with its own output directory. Printed: each run's
wall time, the medians and means, and the ratio commit / this checkout (above 1: this checkout
is faster), cold and warm; and whether the ``summary.csv`` of every run is the same bytes, within
each version and between the two.

An experiment the commit called by another name (``flfalcon reproduce pursuit`` ran
Pursuit-Evasion v0 before v1 took the name; ``pursuit-v0`` runs it now) is given with
``--commit-experiment``; ``--cold-only`` leaves out the warm runs (for a commit whose runs take
many minutes)::

    python benchmarks/bench_reproduce_ab.py 7ed06f5 --experiment pursuit-v0 \
        --commit-experiment pursuit --rounds 2
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent


def commit_source(commit: str, folder: Path) -> Path:
    """``src`` of ``commit``, unpacked under ``folder``; the path to put on ``PYTHONPATH``."""
    folder.mkdir(parents=True)
    archive = folder / "src.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "archive", commit, "src"], stdout=out, check=True, cwd=HERE)
    with tarfile.open(archive) as tar:
        tar.extractall(folder, filter="data")
    return folder / "src"


def reproduce(source: Path, experiment: str, out: Path, cache: Path, quick: bool) -> float:
    """Wall seconds of one ``flfalcon reproduce`` with ``source`` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(source), "NUMBA_CACHE_DIR": str(cache)}
    code = "import sys; from flfalcon.cli import main; sys.exit(main())"
    command = [sys.executable, "-c", code, "reproduce", experiment]
    command += ["--out", str(out), "--force", "--no-progress"] + (["--quick"] if quick else [])
    started = time.perf_counter()
    subprocess.run(command, env=env, check=True, capture_output=True, text=True)
    return time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("commit", help="the commit to compare against (any git revision)")
    parser.add_argument("--experiment", default="pursuit", help="default: pursuit")
    parser.add_argument("--rounds", type=int, default=3, help="default: 3")
    parser.add_argument("--quick", action="store_true", help="pass --quick to reproduce")
    parser.add_argument(
        "--commit-experiment", help="the experiment's name at the commit (default: the same)"
    )
    parser.add_argument("--cold-only", action="store_true", help="no warm runs")
    args = parser.parse_args()
    experiments = {args.commit: args.commit_experiment or args.experiment, "this": args.experiment}
    phases = ("cold",) if args.cold_only else ("cold", "warm")
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1, got {args.rounds}")
    with tempfile.TemporaryDirectory(prefix="flfalcon-reproduce-ab-") as tmp:
        tmp = Path(tmp)
        versions = {args.commit: commit_source(args.commit, tmp / "commit"), "this": HERE / "src"}
        times = {(name, phase): [] for name in versions for phase in phases}
        summaries = {name: set() for name in versions}
        for round_ in range(args.rounds):
            order = list(versions) if round_ % 2 == 0 else list(versions)[::-1]
            for name in order:
                cache = tmp / f"cache-{name}-{round_}"
                cache.mkdir()
                for phase in phases:
                    out = tmp / f"out-{name}-{round_}-{phase}"
                    seconds = reproduce(versions[name], experiments[name], out, cache, args.quick)
                    times[name, phase].append(seconds)
                    summaries[name].add((out / "summary.csv").read_bytes())
                    print(f"round {round_ + 1} {name:>10} {phase}: {seconds:.1f} s", flush=True)
    print(f"\n`flfalcon reproduce {args.experiment}`, wall seconds over {args.rounds} rounds:")
    for phase in phases:
        for average in (statistics.median, statistics.mean):
            theirs = average(times[args.commit, phase])
            ours = average(times["this", phase])
            print(
                f"  {phase}, {average.__name__}s: {args.commit} {theirs:.1f} s, this checkout "
                f"{ours:.1f} s, {args.commit} / this checkout {theirs / ours:.3f}"
            )
    for name in versions:
        print(f"every summary.csv of {name} the same bytes: {len(summaries[name]) == 1}")
    print(f"both versions' the same bytes: {summaries[args.commit] == summaries['this']}")
    reference = HERE / "docs" / "figures" / f"{args.experiment.replace('-', '_')}_summary.csv"
    if reference.exists():
        same = summaries["this"] == {reference.read_bytes()}
        print(f"this checkout's the reference's ({reference.relative_to(HERE)}): {same}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
