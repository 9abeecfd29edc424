"""Measure end-to-end training speed (minefield, pursuit) and the wall time of `reproduce`.

Run from the repository root::

    python benchmarks/bench_reproduce.py                # both experiments, both builds (~3-5 min)
    python benchmarks/bench_reproduce.py --experiments minefield --systems fl-falcon-polarizedq
    python benchmarks/bench_reproduce.py --manifest results/minefield/manifest.json
    python benchmarks/bench_reproduce.py --full         # also times the full reproductions

What is measured
----------------
* Per system of each shipped experiment (``minefield``: 9 systems x 20 runs x 2,000 trials;
  ``pursuit``: 7 x 20 x 500): one run, computed by ``flfalcon.experiments.backends.run_task``,
  the very function a reproduction worker runs for each (system, run): it builds the environment
  and the agent, trains, and formats the run's CSV. Seeds are run ``--run``'s (default 1) of the
  experiment seed. Each run is timed with ``time.perf_counter`` in this process.
* Two builds, interleaved system by system so they see the same machine load:

  - ``compiled``: the code as shipped, with the compiled FALCON step
    (:mod:`flfalcon.agents.falcon_step`);
  - ``search``: the reference, the previous implementation: the same compiled searches, with the
    step's bookkeeping, value rules and LEARN in Python. It is this code with the compiled step
    switched off while the agents are built (``falcon_step.AVAILABLE = False``).

  Each run's CPU seconds (``time.process_time``) are printed beside its wall time: on a shared
  machine they are the steadier measure. Both builds must produce the same CSV, byte for byte;
  the script checks it. A 5-trial run of
  each build first loads the compiled kernels, so no timed run pays for that.
  ``--repeats`` (default 3) repeats the headline system (``fl-falcon-polarizedq``).
* The full reproduction of each experiment is **estimated**, not run: the sum over systems of
  (runs x measured seconds per run), divided by the workers (default: every core). That assumes
  the workers run in parallel at the speed one process has now; on a busy machine it is a lower
  bound. ``--full`` also runs ``flfalcon reproduce NAME --out TMP --force --no-progress`` in a
  subprocess, as a fresh install would (an empty ``NUMBA_CACHE_DIR``: every worker compiles),
  then once more on the cache that left, as every later run goes; it times both wall clocks and
  checks both ``summary.csv`` against ``docs/figures/NAME_summary.csv``. The verdict reads the
  cold run (the minefield's target says "from a fresh install"; pursuit is held to the same).
* ``--manifest PATH`` reads the per-run seconds a finished reproduction recorded (in the
  ``runs.jsonl`` beside its ``manifest.json``, or in an older manifest itself) and prints them
  beside the measured ones.
* The cold start: a fresh process with an empty ``NUMBA_CACHE_DIR`` builds one agent of every
  FALCON preset and trains each for 2 minefield trials, so it compiles every kernel; then the
  same again with the cache that left. Wall and CPU seconds of both, and their difference, the
  compile a first run after installation pays in each worker (``--skip-cold-start`` skips it).

Targets (issue 17): ``flfalcon reproduce minefield`` from a fresh install on 2 cores at most
150 s (goal 60 s; it took about 285 s), ``flfalcon reproduce pursuit`` at most 35 s (goal 15 s;
about 70 s). The machine is shared, so absolute times are noise: the ratio of the two builds,
measured in the same run, is what counts. The script always exits 0; it is a report.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import flfalcon
from _common import FIRST_RUN, cold_and_warm, load_average, print_end
from flfalcon.agents import PRESET_TABLE, falcon_step
from flfalcon.experiments import experiment_file, load_experiment, run_seeds
from flfalcon.experiments.backends import Task, default_workers, run_task

EXPERIMENTS = ("minefield", "pursuit")
HEADLINE = "fl-falcon-polarizedq"
BUILDS = ("compiled", "search")
# Issue 17's rows: (the figure the issue started from, floor, goal), seconds of wall time.
TARGETS = {"minefield": (285.0, 150.0, 60.0), "pursuit": (70.0, 35.0, 15.0)}
REPOSITORY = Path(__file__).resolve().parent.parent


@contextlib.contextmanager
def build(name: str):
    """Agents built inside take the ``compiled`` step or the previous (``search``) one."""
    saved = falcon_step.AVAILABLE
    falcon_step.AVAILABLE = saved and name == "compiled"
    try:
        yield
    finally:
        falcon_step.AVAILABLE = saved


def task_for(experiment, label: str, run: int, trials: int, kernel: str | None) -> Task:
    system = experiment.system(label)
    seeds = run_seeds(experiment.seed, run)
    overrides = dict(system.overrides)
    if kernel is not None and PRESET_TABLE[system.preset].kind == "falcon":
        overrides["search_kernel"] = kernel
    return Task(
        label=label,
        run=run,
        preset=system.preset,
        overrides=overrides,
        env_id=experiment.env_id,
        env_kwargs=dict(experiment.env_kwargs),
        trials=trials,
        env_seed=seeds.env_seed,
        agent_seed=seeds.agent_seed,
        window=experiment.window,
    )


def steps_of(csv_text: str) -> int:
    return sum(int(row["steps"]) for row in csv.DictReader(io.StringIO(csv_text)))


def time_system(experiment, label: str, run: int, trials: int, repeats: int, kernel=None):
    """Seconds of each repetition per build, and the run's total environment steps.

    The builds alternate repetition by repetition; their CSVs must be identical.
    """
    seconds: dict[str, list[float]] = {b: [] for b in BUILDS}
    cpu: dict[str, list[float]] = {b: [] for b in BUILDS}
    csv_texts: set[str] = set()
    for _ in range(repeats):
        for name in BUILDS:
            task = task_for(experiment, label, run, trials, kernel)
            with build(name):
                start, start_cpu = time.perf_counter(), time.process_time()
                result = run_task(task)
                seconds[name].append(time.perf_counter() - start)
                cpu[name].append(time.process_time() - start_cpu)
            csv_texts.add(result.csv)
    if len(csv_texts) != 1:
        raise AssertionError(f"{label}: the builds or repetitions wrote different CSVs")
    return seconds, cpu, steps_of(csv_texts.pop())


def cold_start() -> dict[str, tuple[float, float]]:
    """Wall and CPU seconds of a fresh process that compiles every kernel, then of a cached one."""
    code = (
        "import resource, time\n"
        "start = time.perf_counter()\n"
        + FIRST_RUN
        + "usage = resource.getrusage(resource.RUSAGE_SELF)\n"
        "print(time.perf_counter() - start, usage.ru_utime + usage.ru_stime)\n"
    )
    out = {}
    names = ("cold (empty NUMBA_CACHE_DIR)", "warm (the cache it left)")
    for name, stdout in zip(names, cold_and_warm(code), strict=True):
        wall, cpu = (float(v) for v in stdout.split())
        out[name] = (wall, cpu)
    return out


def manifest_seconds(path: Path) -> dict[str, list[float]]:
    """Per-run seconds, from the run log beside the manifest (or a format-1 manifest's runs)."""
    data = json.loads(path.read_text(encoding="utf-8"))
    if data.get("format", 1) == 1:
        return {
            label: [float(r["seconds"]) for r in system["runs"].values() if "seconds" in r]
            for label, system in data["systems"].items()
        }
    latest = {}  # the last record of each run wins, as for the runner
    log = path.parent / data.get("run_log", "runs.jsonl")
    for line in log.read_text(encoding="utf-8").splitlines():
        with contextlib.suppress(ValueError):
            record = json.loads(line)
            latest[(record["system"], record["run"])] = record
    found: dict[str, list[float]] = {label: [] for label in data["systems"]}
    for (label, _), record in sorted(latest.items()):
        if label in found and "seconds" in record:
            found[label].append(float(record["seconds"]))
    return found


def run_full(experiment: str, workers: int) -> tuple[float, float, int, str]:
    """Time `flfalcon reproduce EXPERIMENT` as a fresh install runs it, then as any later run does.

    "Fresh" means an empty ``NUMBA_CACHE_DIR``, so every worker compiles the kernels as a first
    run after installation does; the second run, into another temporary directory, has the cache
    the first one left. Returns the two wall times, the worst exit status, and whether both
    summaries are byte-identical to the committed reference (``docs/figures/NAME_summary.csv``).
    """
    command = shutil.which("flfalcon", path=str(Path(sys.executable).parent)) or shutil.which(
        "flfalcon"
    )
    if command is None:
        raise SystemExit("--full needs the flfalcon command (pip install -e .)")
    cache = Path(tempfile.mkdtemp(prefix="flfalcon-numba-cache-"))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    reference = REPOSITORY / "docs" / "figures" / f"{experiment}_summary.csv"
    seconds, codes, comparisons = [], [], []
    try:
        for state in ("empty", "warm"):
            out = Path(tempfile.mkdtemp(prefix="flfalcon-reproduce-"))
            argv = [command, "reproduce", experiment, "--out", str(out), "--force", "--no-progress"]
            argv += ["--workers", str(workers)]
            print(f"running: NUMBA_CACHE_DIR={cache} ({state}) {' '.join(argv)}", flush=True)
            try:
                start = time.perf_counter()
                completed = subprocess.run(argv, stdout=subprocess.DEVNULL, env=env, check=False)
                seconds.append(time.perf_counter() - start)
                codes.append(completed.returncode)
                summary = out / "summary.csv"
                if not summary.is_file() or not reference.is_file():
                    comparisons.append("not compared (a summary is missing)")
                elif summary.read_bytes() == reference.read_bytes():
                    comparisons.append("byte-identical")
                else:
                    comparisons.append("DIFFERS")
            finally:
                shutil.rmtree(out, ignore_errors=True)
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    identical = (
        f"cold run {comparisons[0]}, warm run {comparisons[1]} "
        f"(against {reference.relative_to(REPOSITORY)})"
    )
    return seconds[0], seconds[1], max(codes, key=abs), identical


def fmt_minutes(seconds: float) -> str:
    minutes, rest = divmod(seconds, 60.0)
    return f"{seconds:,.1f} s ({int(minutes)} min {rest:04.1f} s)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--experiments",
        default=",".join(EXPERIMENTS),
        help="comma-separated experiments to measure (default minefield,pursuit)",
    )
    parser.add_argument(
        "--systems",
        help="comma-separated system labels to measure (default: all of each experiment)",
    )
    parser.add_argument(
        "--trials", type=int, help="trials per measured run (default: the experiment's)"
    )
    parser.add_argument(
        "--run", type=int, default=1, help="whose seeds: run index, 1-based (default 1)"
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help=f"repetitions of the {HEADLINE} run per build (default 3; median reported)",
    )
    parser.add_argument(
        "--repeat-all", action="store_true", help="repeat every system --repeats times"
    )
    parser.add_argument(
        "--search-kernel",
        choices=("numba", "numpy"),
        help="override the FALCON systems' search_kernel in the measured runs (default: the "
        "experiment's, i.e. numba when installed; numpy has no compiled step, so both builds "
        "are then the numpy path); --full always runs the experiments as shipped",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=default_workers(),
        help="workers of the (estimated or --full) reproduction (default: every core)",
    )
    parser.add_argument(
        "--manifest",
        type=Path,
        help="a finished minefield reproduction's manifest.json, to compare its per-run seconds",
    )
    parser.add_argument("--skip-cold-start", action="store_true", help="skip the cold start")
    parser.add_argument(
        "--full",
        action="store_true",
        help="also run and time the full `flfalcon reproduce` of each experiment (minutes)",
    )
    args = parser.parse_args(argv)
    began = time.perf_counter()
    names = [e.strip() for e in args.experiments.split(",") if e.strip()]
    if not names or set(names) - set(EXPERIMENTS):
        parser.error(f"--experiments takes a comma list of {EXPERIMENTS}")
    wanted = [s.strip() for s in args.systems.split(",") if s.strip()] if args.systems else None

    print("# End to end: trials per second per system, and `flfalcon reproduce`")
    try:
        import numba

        numba_text = f"numba {numba.__version__}"
    except ImportError:
        numba_text = "numba not installed"
    print(
        f"python {platform.python_version()} ({platform.python_implementation()}), "
        f"numpy {np.__version__}, flfalcon {flfalcon.__version__}, {numba_text}"
    )
    load = load_average()
    print(
        f"machine: {platform.platform()}, {platform.machine()}, {os.cpu_count()} CPUs"
        + (f", load average {load} at start" if load else "")
    )
    print(
        "builds: compiled (as shipped) and search (the previous step, the reference), "
        "alternating; absolute times are noise on a shared machine, the ratio is what counts"
    )
    print()

    verdicts = []
    for name in names:
        experiment = load_experiment(experiment_file(name))
        labels = list(experiment.labels)
        if wanted:
            labels = [label for label in labels if label in wanted]
            if not labels:
                print(f"{name}: none of --systems is in this experiment; skipped")
                continue
        trials = args.trials or experiment.trials
        print(
            f"## {name}: {len(experiment.labels)} systems x {experiment.runs} runs x "
            f"{experiment.trials} trials, {experiment.env_id}; measured: 1 run x {trials} trials "
            f"per system (seeds of run {args.run}); {HEADLINE} {args.repeats}x per build"
        )
        print()
        for name_of_build in BUILDS:  # load every compiled kernel before anything is timed
            with build(name_of_build):
                run_task(task_for(experiment, HEADLINE, args.run, 5, args.search_kernel))
        measured = {}
        for label in labels:
            repeats = args.repeats if (label == HEADLINE or args.repeat_all) else 1
            measured[label] = time_system(
                experiment, label, args.run, trials, max(1, repeats), args.search_kernel
            )
        recorded = manifest_seconds(args.manifest) if args.manifest and name == "minefield" else {}
        header = (
            "| system | steps | compiled s per run | search s per run | search / compiled | "
            "compiled µs/step | search µs/step | CPU s compiled | CPU s search | CPU ratio | "
            "reps |"
        )
        if recorded:
            header += " manifest s per run (median) |"
        print(header)
        print(
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
            + ("---:|" if recorded else "")
        )
        for label in labels:
            seconds, cpu, steps = measured[label]
            fast, slow = (statistics.median(seconds[b]) for b in BUILDS)
            fast_cpu, slow_cpu = (statistics.median(cpu[b]) for b in BUILDS)
            row = (
                f"| {label} | {steps:,} | {fast:.2f} | {slow:.2f} | {slow / fast:.2f}x | "
                f"{fast / steps * 1e6:,.0f} | {slow / steps * 1e6:,.0f} | {fast_cpu:.2f} | "
                f"{slow_cpu:.2f} | {slow_cpu / fast_cpu:.2f}x | {len(seconds['compiled'])} |"
            )
            if recorded:
                runs = recorded.get(label)
                row += f" {statistics.median(runs):.2f} |" if runs else " - |"
            print(row)
        print()
        scale = experiment.trials / trials
        complete = len(labels) == len(experiment.labels)
        estimates = {
            b: sum(statistics.median(s[b]) for s, _, _ in measured.values())
            * experiment.runs
            * scale
            / max(1, args.workers)
            for b in BUILDS
        }
        print(f"Full reproduction of {name} ({len(labels)} of {len(experiment.labels)} systems):")
        for b in BUILDS:
            print(
                f"  ESTIMATE (not measured), {b}: {fmt_minutes(estimates[b])} at the rates above "
                f"/ {args.workers} workers (a lower bound on a shared machine)"
                + ("" if complete else "; only the measured systems")
                + ("" if scale == 1 else f"; scaled x{scale:g} from {trials} trials per run")
            )
        print(f"  search / compiled: {estimates['search'] / estimates['compiled']:.2f}x")
        cpu_total = {
            b: sum(statistics.median(c[b]) for _, c, _ in measured.values()) for b in BUILDS
        }
        print(
            f"  CPU seconds of the measured runs (robust to other jobs): compiled "
            f"{cpu_total['compiled']:.1f} s, search {cpu_total['search']:.1f} s, "
            f"{cpu_total['search'] / cpu_total['compiled']:.2f}x"
        )
        if recorded:
            total = sum(sum(v) for v in recorded.values())
            print(
                f"  from {args.manifest}: {total:,.0f} s of recorded runs / {args.workers} "
                f"workers = {fmt_minutes(total / max(1, args.workers))}"
            )
        full = None
        if args.full:
            full, warm, code, identical = run_full(name, args.workers)
            status = "" if code == 0 else f" (exit status {code})"
            print(f"  MEASURED now (--full, cold numba cache): {fmt_minutes(full)} wall{status}")
            print(f"  MEASURED now (--full, again on the cache it left): {fmt_minutes(warm)} wall")
            print(f"  summary.csv: {identical}")
        print()
        if complete:
            start_figure, floor, goal = TARGETS[name]
            value = full if full is not None else estimates["compiled"]
            kind = f"measured cold ({warm:.0f} s warm)" if full is not None else "estimated"
            verdict = "GOAL" if value <= goal else "FLOOR" if value <= floor else "MISSED"
            verdicts.append(
                f"| `flfalcon reproduce {name}` | about {start_figure:.0f} s (issue); search "
                f"build {estimates['search']:.0f} s estimated in this run | <= {floor:.0f} s | "
                f"<= {goal:.0f} s | {value:.0f} s {kind} | {verdict} |"
            )

    if not args.skip_cold_start:
        print("Cold start (every FALCON preset built and trained 2 trials in a fresh process):")
        for label, (wall, cpu) in cold_start().items():
            print(f"  {label}: {wall:.1f} s wall, {cpu:.1f} s CPU")
        print()
    if verdicts:
        print("Targets of issue 17 (an estimate is a lower bound; only --full measures):")
        print("| measure | reference | floor | goal | this run | verdict |")
        print("|---|---|---|---|---|---|")
        for line in verdicts:
            print(line)
    print_end(began)
    return 0


if __name__ == "__main__":
    sys.exit(main())
