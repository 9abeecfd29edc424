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
wall time, the medians, and the ratio commit / this checkout (above 1: this checkout is faster),
cold and warm; and whether every run's ``summary.csv`` is the same bytes.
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
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1, got {args.rounds}")
    with tempfile.TemporaryDirectory(prefix="flfalcon-reproduce-ab-") as tmp:
        tmp = Path(tmp)
        versions = {args.commit: commit_source(args.commit, tmp / "commit"), "this": HERE / "src"}
        times = {(name, phase): [] for name in versions for phase in ("cold", "warm")}
        summaries = set()
        for round_ in range(args.rounds):
            order = list(versions) if round_ % 2 == 0 else list(versions)[::-1]
            for name in order:
                cache = tmp / f"cache-{name}-{round_}"
                cache.mkdir()
                for phase in ("cold", "warm"):
                    out = tmp / f"out-{name}-{round_}-{phase}"
                    seconds = reproduce(versions[name], args.experiment, out, cache, args.quick)
                    times[name, phase].append(seconds)
                    summaries.add((out / "summary.csv").read_bytes())
                    print(f"round {round_ + 1} {name:>10} {phase}: {seconds:.1f} s", flush=True)
    print(f"\n`flfalcon reproduce {args.experiment}`, wall seconds, medians of {args.rounds}:")
    for phase in ("cold", "warm"):
        theirs = statistics.median(times[args.commit, phase])
        ours = statistics.median(times["this", phase])
        print(
            f"  {phase}: {args.commit} {theirs:.1f} s, this checkout {ours:.1f} s, "
            f"{args.commit} / this checkout {theirs / ours:.3f}"
        )
    print(f"every summary.csv the same bytes: {len(summaries) == 1}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
