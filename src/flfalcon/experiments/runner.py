"""The experiment runner behind ``flfalcon reproduce`` and ``flfalcon run``.

:func:`run_experiment` takes an :class:`~flfalcon.experiments.config.Experiment` and an output
directory and

1. checks the environment and every system can be built (a bad override fails here, at once);
2. takes an exclusive lock on the directory (:class:`OutputLock`), held to the end: a second
   writer is refused, naming the holder's PID;
3. compares the experiment with the directory's manifest (validated; a damaged one is refused
   unless ``force``): a change in what defines the results is refused unless ``force`` (then
   runs that the new configuration would compute differently are moved to ``discarded/``, and
   the rest are kept);
4. skips every run whose CSV matches its checksum in the run log, so a stopped experiment
   resumes (a damaged CSV is set aside and computed again);
5. runs the rest on a backend (slowest systems first, made one task at a time), writing each
   run's CSV atomically and appending its record to the run log; the manifest is rewritten
   only when the status changes;
6. writes the summary and the figures once every run is complete.

SIGTERM and SIGHUP stop a run as Ctrl-C does: the manifest says ``interrupted``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import os
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from flfalcon.experiments.backends import (
    LocalBackend,
    RayBackend,
    RunFailed,
    SerialBackend,
    Task,
    TaskResult,
    default_workers,
)
from flfalcon.experiments.config import (
    ConfigError,
    Experiment,
    config_differences,
    parse_experiment,
)
from flfalcon.experiments.greedy import eval_path, evaluation_seed, read_eval
from flfalcon.experiments.plotting import plot_figures
from flfalcon.experiments.seeds import DERIVATION, run_seeds
from flfalcon.experiments.storage import (
    MANIFEST,
    RUN_LOG,
    STALE_RECORD,
    DamagedFile,
    LinkRefused,
    RunLog,
    atomic_write,
    read_manifest,
    read_run,
    read_run_log,
    remove_stale_temporaries,
    run_path,
    sha256_of,
    stored_runs,
    verify_run,
    write_manifest,
)
from flfalcon.experiments.summary import load_runs, write_summary
from flfalcon.files import check_no_link, open_no_follow

__all__ = [
    "BACKENDS",
    "ConfigChanged",
    "ExperimentInterrupted",
    "OutputLock",
    "RunReport",
    "TaskPlan",
    "make_backend",
    "run_experiment",
    "validate_experiment",
]

BACKENDS = ("local", "ray")
#: 2: per-run records in ``runs.jsonl`` (with checksums), none in the manifest. A format-1
#: directory resumes: its run CSVs are parsed in full and then recorded in the log.
MANIFEST_FORMAT = 2
#: Most runs per system without ``allow_many_runs`` (the paper uses 20).
MAX_RUNS = 10_000
#: Most trials per run without ``allow_many_trials`` (the shipped experiments use at most
#: 5,000): more is likely a typo, and a run holds its trials' records in memory until it ends.
MAX_TRIALS = 10_000_000
#: Most environment steps per run under a step budget without ``allow_many_timesteps``: more is
#: likely a typo (a run of one-step trials holds as many records as :data:`MAX_TRIALS`).
MAX_TIMESTEPS = 10_000_000

#: Relative cost of one trial, by preset, for scheduling the slowest systems first (a task
#: queue fed longest-first keeps both cores busy until the end). Rough measurements on the
#: minefield; an unknown preset counts as a FALCON one.
_TRIAL_COST = {
    "fl-falcon-certaintyq": 1.5,
    "td-falcon-qpolar-estq-bilearn": 1.1,
    "td-falcon": 1.0,
    "td-falcon-qpolar-estq-bireward": 0.95,
    "td-falcon-rva": 0.9,
    "fl-falcon-estq": 0.85,
    "fl-falcon-polarizedq": 0.6,
    "sb3-qrdqn": 40.0,
    "sb3-dqn": 25.0,
    "sb3-maskable-ppo": 12.0,
    "sb3-ppo": 10.0,
    "q-learning": 0.02,
    "monte-carlo": 0.015,
}


class ConfigChanged(ConfigError):
    """The experiment differs from the directory's manifest and ``force`` was not given."""


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM, SIGHUP: ``signum``) stopped the experiment; the complete runs are
    kept and the command resumes."""

    def __init__(self, completed: int, total: int, signum: int | None = None) -> None:
        super().__init__(f"{completed} of {total} runs complete")
        self.completed = completed
        self.total = total
        self.signum = signum


class OutputLock:
    """An exclusive advisory lock (``fcntl.flock``) on an output directory, held while it runs.

    The lock is on ``DIR/.flfalcon-lock``, which holds the holder's PID. The operating system
    releases it when the holder exits, however it exits, so a directory left ``"running"`` by a
    killed process is free again. A second writer is refused with one line naming the PID. On a
    platform without ``fcntl`` (Windows) there is no lock. A link in place of the lock file is
    refused (:class:`~flfalcon.files.LinkRefused`), never written through.
    """

    NAME = ".flfalcon-lock"

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / self.NAME
        self.fd: int | None = None

    def __enter__(self) -> OutputLock:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows
            return self
        fd = open_no_follow(self.path.parent, self.path, os.O_RDWR | os.O_CREAT)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise ConfigError(
                f"{self.path.parent} is in use by another flfalcon process (PID {holder}); wait "
                "for it to finish, stop it, or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the lock
            self.fd = None


@dataclass
class RunReport:
    out: Path
    total: int
    skipped: int
    completed: int
    discarded: list[Path] = field(default_factory=list)
    summary: tuple[Path, Path] | None = None
    figures: list[Path] = field(default_factory=list)
    seconds: float = 0.0


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _versions(backend: str) -> dict[str, str]:
    names = ["flfalcon", "numpy", "gymnasium", "matplotlib", "tqdm"]
    if backend == "ray":
        names.append("ray")
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def validate_experiment(experiment: Experiment) -> None:
    """Build the environment and every system once, so a bad name or override fails now."""
    import gymnasium as gym

    import flfalcon  # noqa: F401 - registers the environments
    from flfalcon.experiments.backends import _make_agent

    try:
        env = gym.make(experiment.env_id, **experiment.env_kwargs)
    except Exception as e:
        raise ConfigError(
            f"environment {experiment.env_id!r} with kwargs {experiment.env_kwargs}: {e}"
        ) from None
    try:
        for s in experiment.systems:
            try:
                _make_agent(s.preset, env, 0, s.overrides)
            except (ValueError, TypeError) as e:
                raise ConfigError(f"systems.{s.label} (preset {s.preset!r}): {e}") from None
    finally:
        env.close()


def make_backend(
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    start_method: str = "spawn",
):
    """``"local"`` (a process pool; ``workers=1`` runs in this process) or ``"ray"``."""
    if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    if backend == "local":
        if ray_address:
            raise ConfigError("--ray-address needs --backend ray")
        n = int(workers) if workers else default_workers()
        return SerialBackend() if n == 1 else LocalBackend(n, start_method=start_method)
    if backend == "ray":
        return RayBackend(address=ray_address, workers=workers)
    raise ConfigError(f"unknown backend {backend!r}; expected one of {', '.join(BACKENDS)}")


class TaskPlan:
    """The runs still to do, as :class:`Task` objects made one at a time (``len`` and ``iter``).

    Memory does not grow with the run count: only the complete runs are held, as a set. The
    order is the slowest systems first; among equals, the experiment's order, then run order.
    One exception: where the first task is a FALCON one, the runs of the systems that compile
    nothing (Monte-Carlo, Q-learning) come right after it. On a cold numba cache the first
    FALCON run on each worker compiles the step kernels for many seconds, each worker the same
    kernels; so the other workers first run what needs no compiling, and their first FALCON
    runs start later, on the kernels the first worker has cached by then. The order changes no
    result: every run has its own seeds.
    """

    def __init__(self, experiment: Experiment, done: set[tuple[str, int]]) -> None:
        self.experiment = experiment
        self.done = done
        order = {label: i for i, label in enumerate(experiment.labels)}
        self.systems = sorted(
            experiment.systems, key=lambda s: (-_TRIAL_COST.get(s.preset, 1.0), order[s.label])
        )
        in_config = sum(1 for label, k in done if label in order and 1 <= k <= experiment.runs)
        self._length = len(experiment.systems) * experiment.runs - in_config

    def __len__(self) -> int:
        return self._length

    def __bool__(self) -> bool:
        return self._length > 0

    def __iter__(self):
        first = next(self._tasks(self.systems), None)
        if first is None:
            return
        yield first
        if _compiles(first.preset):
            yield from self._tasks([s for s in self.systems if not _compiles(s.preset)])
            yield from self._tasks([s for s in self.systems if _compiles(s.preset)], skip=first)
        else:
            yield from self._tasks(self.systems, skip=first)

    def _tasks(self, systems, skip: Task | None = None):
        e = self.experiment
        for s in systems:
            for k in range(1, e.runs + 1):
                if (s.label, k) in self.done or (skip is not None and skip.key == (s.label, k)):
                    continue
                seeds = run_seeds(e.seed, k)
                evaluation = e.evaluation
                yield Task(
                    label=s.label,
                    run=k,
                    preset=s.preset,
                    overrides=dict(s.overrides),
                    env_id=e.env_id,
                    env_kwargs=dict(e.env_kwargs),
                    trials=e.trials,
                    env_seed=seeds.env_seed,
                    agent_seed=seeds.agent_seed,
                    window=e.window,
                    eval_every=(evaluation.every or 0) if evaluation else 0,
                    eval_episodes=evaluation.episodes if evaluation else 0,
                    eval_seed=_eval_seed(e, k) if evaluation else 0,
                    timesteps=e.timesteps,
                    eval_every_steps=(evaluation.every_steps or 0) if evaluation else 0,
                )


def _eval_seed(experiment: Experiment, k: int) -> int:
    """Run ``k``'s first evaluation seed, disjoint from its training seeds."""
    seeds = run_seeds(experiment.seed, k)
    episodes = experiment.evaluation.episodes if experiment.evaluation else 1
    return evaluation_seed(experiment.seed, k, (seeds.env_seed, seeds.agent_seed), episodes)


def _compiles(preset: str) -> bool:
    """Whether a run of ``preset`` compiles the FALCON step kernels (an unknown preset is
    taken to, as :data:`_TRIAL_COST` takes it for a FALCON one)."""
    from flfalcon.agents.presets import get_preset

    try:
        return get_preset(preset).kind == "falcon"
    except ValueError:
        return True


def _tasks(experiment: Experiment, todo: list[tuple[str, int]]) -> list[Task]:
    """The tasks of ``todo`` in the order the runner gives them to a backend."""
    all_runs = {(s.label, k) for s in experiment.systems for k in range(1, experiment.runs + 1)}
    return list(TaskPlan(experiment, all_runs - set(todo)))


class _Discarder:
    """Moves files to ``discarded/<time>/``, a folder of its own for every invocation."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.folder: Path | None = None

    def _make_folder(self) -> Path:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        # Two --force runs in the same second must not mix (or overwrite) their runs.
        for n in range(1, 10_000):
            folder = self.out / "discarded" / (stamp if n == 1 else f"{stamp}-{n}")
            check_no_link(self.out, folder.parent)
            try:
                folder.mkdir(parents=True)
            except FileExistsError:
                continue
            return folder
        raise OSError(f"{self.out / 'discarded'}: no free folder name for {stamp}")

    def __call__(self, paths: list[Path]) -> list[Path]:
        moved = []
        for p in paths:
            if self.folder is None:
                self.folder = self._make_folder()
            target = self.folder / p.relative_to(self.out)
            check_no_link(self.out, p)
            target.parent.mkdir(parents=True, exist_ok=True)
            check_no_link(self.out, target)
            p.replace(target)
            moved.append(target)
        return moved


#: What flfalcon writes at the top of an output directory (besides the lock file).
_OWN_NAMES = (MANIFEST, RUN_LOG, "summary.csv", "summary.md", "runs", "figures", "discarded")


def _refuse_links(out: Path) -> None:
    """Raise :class:`LinkRefused` if anything flfalcon reads or writes in ``out`` is a link.

    Checked before anything is touched, so a planted link fails the command at once rather
    than after the runs; the writes themselves follow no link either (``O_NOFOLLOW``).
    """
    for name in _OWN_NAMES:
        check_no_link(out, out / name)
    for folder in (out / "runs", out / "figures"):
        if not folder.is_dir():
            continue
        with os.scandir(folder) as entries:
            for entry in entries:
                if entry.is_symlink():
                    raise LinkRefused(Path(entry.path))
                if folder.name == "runs" and entry.is_dir(follow_symlinks=False):
                    with os.scandir(entry.path) as files:
                        for inner in files:
                            if inner.is_symlink():
                                raise LinkRefused(Path(inner.path))


def _present_runs(out: Path, experiment: Experiment) -> list[tuple[str, int]]:
    """The ``(system, run)`` of every run CSV of ``experiment`` present in ``out``."""
    return [
        (s.label, k)
        for s in experiment.systems
        for k, _ in stored_runs(out, s.label)
        if k <= experiment.runs
    ]


def _stored_csvs(out: Path) -> list[tuple[str, int, Path]]:
    found = []
    runs = out / "runs"
    if not runs.exists():
        return found
    for folder in sorted(p for p in runs.iterdir() if p.is_dir()):
        found.extend((folder.name, k, p) for k, p in stored_runs(out, folder.name))
    return found


def _reconcile(
    out: Path,
    experiment: Experiment,
    old: dict[str, Any] | None,
    force: bool,
    discard: _Discarder,
) -> list[Path]:
    """Refuse a changed configuration (unless ``force``); set aside runs that no longer apply.

    Returns the paths of runs moved to ``discarded/``.
    """
    stored = _stored_csvs(out)
    if old is None:
        if stored and not force:
            raise ConfigChanged(
                f"{out} holds {len(stored)} run files but no manifest.json, so their "
                "configuration is unknown; pass --force to set them aside (moved to "
                f"{out / 'discarded'}) and start afresh"
            )
        stale = [p for _, _, p in stored]
    else:
        old_experiment = old["experiment"]
        changes = config_differences(old_experiment, experiment.to_dict())
        # The same file can still mean other parameters: a preset's defaults may have changed
        # since the stored runs were made. Their fingerprints, stored when they ran, tell.
        stored_prints = {label: entry.get("fingerprint") for label, entry in old["systems"].items()}
        refitted = [
            s.label
            for s in experiment.systems
            if s.label in stored_prints
            and s.label in old_experiment.get("systems", {})
            and stored_prints[s.label] != experiment.fingerprint(s.label)
        ]
        if refitted and not changes:
            changes = [
                f"system {label}: its stored runs were made with other agent parameters "
                "(flfalcon's defaults have changed since)"
                for label in refitted
            ]
        if changes and not force:
            listed = "; ".join(changes)
            raise ConfigChanged(
                f"the configuration differs from {out / 'manifest.json'}: {listed}. "
                "Pass --force to replace it (runs it would compute differently are moved to "
                f"{out / 'discarded'}; the others are kept), or choose another --out"
            )
        try:
            previous = parse_experiment(old_experiment)
        except ConfigError:
            previous = None
        stale = []
        for label, k, p in stored:
            keep = (
                previous is not None
                and label in experiment.labels
                and label in previous.labels
                and k <= experiment.runs
                and previous.fingerprint(label) == experiment.fingerprint(label)
                and label not in refitted
            )
            if not keep:
                stale.append(p)
    # A set-aside run takes its greedy evaluation with it.
    stale += [e for p in list(stale) if (e := p.with_name("eval-" + p.name[4:])).exists()]
    if not stale:
        return []
    return discard(stale)


def _verify_stored(
    out: Path,
    experiment: Experiment,
    records: dict[tuple[str, int], dict[str, Any]],
    log: RunLog,
    discard: _Discarder,
    say: Callable[[str], None],
) -> tuple[set[tuple[str, int]], list[Path]]:
    """The complete runs of ``experiment`` in ``out``; damaged ones are set aside, and said so.

    A run CSV counts as complete if its SHA-256 matches its run-log record and the record's
    fingerprint is this configuration's, or, when it has no record (a directory from an older
    flfalcon, or a lost log), if it parses in full with the trials the experiment's budget makes;
    such a run is then recorded in the log.
    """
    done: set[tuple[str, int]] = set()
    damaged: list[Path] = []
    for s in experiment.systems:
        fingerprint = experiment.fingerprint(s.label)
        for k, path in stored_runs(out, s.label):
            if k > experiment.runs:
                continue
            record = records.get((s.label, k))
            problem = verify_run(path, experiment.trials, record, fingerprint, experiment.timesteps)
            if problem is None and experiment.evaluation is not None:
                problem = _eval_problem(out, experiment, s.label, k, record)
            if problem is None:
                done.add((s.label, k))
                if record is None:
                    log.append(_run_record(experiment, s.label, k, path, out))
                continue
            damaged.append(path)
            if eval_path(out, s.label, k).exists():
                damaged.append(eval_path(out, s.label, k))
            stale = problem.startswith(STALE_RECORD)
            state = "is not a run of this configuration" if stale else "is damaged"
            say(
                f"{path.relative_to(out)} {state} ({problem}); set aside in "
                f"{out / 'discarded'} and recomputed"
            )
    return done, discard(damaged)


def _eval_problem(
    out: Path, experiment: Experiment, label: str, k: int, record: dict[str, Any] | None
) -> str | None:
    """Why run ``k``'s evaluation file cannot be trusted, or None if it can."""
    path = eval_path(out, label, k)
    if not path.exists():
        return "its greedy evaluation file is missing"
    if record is not None and record.get("eval_sha256") is not None:
        if sha256_of(path) != record["eval_sha256"]:
            return "its evaluation file's SHA-256 differs from the one recorded in runs.jsonl"
        return None
    try:
        trials = read_eval(path)["trial"].tolist()
        steps = read_run(run_path(out, label, k))["steps"].tolist()
    except DamagedFile as e:
        return str(e)
    if trials != experiment.evaluation.run_checkpoints(steps):
        return "its evaluation file does not hold the evaluation checkpoints"
    return None


def _run_record(
    experiment: Experiment,
    label: str,
    k: int,
    path: Path,
    out: Path,
    result: TaskResult | None = None,
) -> dict[str, Any]:
    seeds = run_seeds(experiment.seed, k)
    record: dict[str, Any] = {
        "system": label,
        "run": k,
        "file": str(path.relative_to(out)),
        "sha256": sha256_of(path) if result is None else _sha256_text(result.csv),
        "trials": experiment.trials,
        "fingerprint": experiment.fingerprint(label),
        "env_seed": seeds.env_seed,
        "agent_seed": seeds.agent_seed,
    }
    if experiment.timesteps is not None:  # the budget, and the trials and steps it made
        steps = read_run(path)["steps"] if result is None else None
        record["timesteps"] = experiment.timesteps
        record["trials"] = result.trials if result is not None else len(steps)
        record["steps"] = result.steps if result is not None else int(steps.sum())
    if experiment.evaluation is not None:
        epath = eval_path(out, label, k)
        record["eval_file"] = str(epath.relative_to(out))
        record["eval_sha256"] = (
            sha256_of(epath)
            if result is None or result.eval_csv is None
            else _sha256_text(result.eval_csv)
        )
        record["eval_seed"] = _eval_seed(experiment, k)
        if result is not None and result.final_eval_return is not None:
            record["final_eval_return"] = result.final_eval_return
    if result is not None:
        # No windowed rate here: the window may change on a resume; the summary has the rates.
        record["seconds"] = round(result.seconds, 3)
        record["cpu_seconds"] = round(result.cpu_seconds, 3)
        record["final_code_population"] = result.final_code_population
    return record


def _sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@contextlib.contextmanager
def _stopping_on_termination():
    """SIGTERM and SIGHUP stop the experiment as Ctrl-C does (the manifest says interrupted)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def stop(signum, frame):
        raise _Terminated(signum)

    for name in ("SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is not None:
            previous[signum] = signal.signal(signum, stop)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


class _Terminated(KeyboardInterrupt):
    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _effective_workers(backend: str, workers: int | None, ray_address: str | None, n: int):
    """The workers to start: at most one per task, and (on this machine) one per core."""
    cores = default_workers()
    if backend == "ray" and ray_address:
        return min(workers, max(n, 1)) if workers else None  # a cluster's cores are its own
    return max(1, min(workers or cores, cores, max(n, 1)))


def run_experiment(
    experiment: Experiment,
    out: str | Path,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    force: bool = False,
    progress: bool = True,
    source: str | None = None,
    log: Callable[[str], None] | None = None,
    start_method: str = "spawn",
    allow_many_runs: bool = False,
    allow_many_trials: bool = False,
    allow_many_timesteps: bool = False,
) -> RunReport:
    """Run (or resume) ``experiment`` into ``out``; see the module docstring.

    Raises :class:`ConfigError` (bad experiment, or :class:`ConfigChanged`, or ``out`` in use by
    another process), :class:`ExperimentInterrupted` on Ctrl-C, SIGTERM or SIGHUP, and
    :class:`RunFailed` if a run raises. More than :data:`MAX_RUNS` runs per system are refused
    unless ``allow_many_runs``, more than :data:`MAX_TRIALS` trials per run unless
    ``allow_many_trials``, and a step budget of more than :data:`MAX_TIMESTEPS` steps unless
    ``allow_many_timesteps``.
    """
    started = time.perf_counter()
    say = log or (lambda message: print(message, file=sys.stderr))
    out = Path(out)
    if experiment.runs > MAX_RUNS and not allow_many_runs:
        raise ConfigError(
            f"{experiment.runs} runs per system is more than the limit of {MAX_RUNS:,}; pass "
            "--allow-many-runs (allow_many_runs=True) if you mean it"
        )
    if experiment.trials is not None and experiment.trials > MAX_TRIALS and not allow_many_trials:
        raise ConfigError(
            f"{experiment.trials} trials per run is more than the limit of {MAX_TRIALS:,}; pass "
            "--allow-many-trials (allow_many_trials=True) if you mean it"
        )
    if (
        experiment.timesteps is not None
        and experiment.timesteps > MAX_TIMESTEPS
        and not allow_many_timesteps
    ):
        raise ConfigError(
            f"{experiment.timesteps} timesteps per run is more than the limit of "
            f"{MAX_TIMESTEPS:,}; pass --allow-many-timesteps (allow_many_timesteps=True) if you "
            "mean it"
        )
    validate_experiment(experiment)
    make_backend(backend, workers, ray_address, start_method)  # fails now if it cannot work

    out.mkdir(parents=True, exist_ok=True)
    with OutputLock(out), _stopping_on_termination():
        return _run_locked(
            experiment,
            out,
            backend,
            workers,
            ray_address,
            force,
            progress,
            source,
            say,
            start_method,
            started,
        )


def _run_locked(
    experiment: Experiment,
    out: Path,
    backend: str,
    workers: int | None,
    ray_address: str | None,
    force: bool,
    progress: bool,
    source: str | None,
    say: Callable[[str], None],
    start_method: str,
    started: float,
) -> RunReport:
    _refuse_links(out)
    folders = [out, out / "runs", out / "figures"]
    folders += [out / "runs" / label for label in experiment.labels]
    remove_stale_temporaries(folders)
    discard = _Discarder(out)
    try:
        old = read_manifest(out)
    except DamagedFile as e:
        if not force:
            raise ConfigError(
                f"{e}; pass --force to set it and the runs aside (moved to {out / 'discarded'}) "
                "and start afresh, or choose another --out"
            ) from None
        discard([out / MANIFEST])
        old = None
    discarded = _reconcile(out, experiment, old, force, discard)  # may refuse: before any move
    if old is None and (out / RUN_LOG).exists():
        discard([out / RUN_LOG])  # its runs' configuration is unknown
    records = read_run_log(out, _present_runs(out, experiment))

    with RunLog(out) as run_log:
        verified, damaged = _verify_stored(out, experiment, records, run_log, discard, say)
        discarded += damaged
        del records
        plan = TaskPlan(experiment, verified)
        total = len(experiment.systems) * experiment.runs
        n_workers = _effective_workers(backend, workers, ray_address, len(plan))
        runner = make_backend(backend, n_workers, ray_address, start_method)
        say(
            f"{experiment.name}: {len(experiment.systems)} systems x {experiment.runs} runs x "
            f"{experiment.budget_text} -> {out} ({runner.name} backend"
            + (f", {runner.workers} workers)" if getattr(runner, "workers", None) else ")")
        )
        if discarded:
            say(f"set aside {len(discarded)} run(s) that no longer match, in {out / 'discarded'}")

        manifest: dict[str, Any] = {
            "format": MANIFEST_FORMAT,
            "tool": "flfalcon",
            "source": source,
            "experiment": experiment.to_dict(),
            "versions": _versions(backend),
            "seeds": {
                "experiment_seed": experiment.seed,
                "derivation": DERIVATION,
                "runs": f"each run's env_seed and agent_seed are in {RUN_LOG}",
            },
            "run_log": RUN_LOG,
            "systems": {
                s.label: {"preset": s.preset, "fingerprint": experiment.fingerprint(s.label)}
                for s in experiment.systems
            },
            "status": "running",
            "created": (old or {}).get("created", _now()),
            "updated": _now(),
            "last_invocation": {
                "backend": runner.name,
                "workers": getattr(runner, "workers", 1),
                "ray_address": ray_address,
                "argv": sys.argv,
            },
        }
        if old and old["versions"].get("flfalcon") != manifest["versions"].get("flfalcon"):
            say(
                f"note: {out} was started with flfalcon {old['versions'].get('flfalcon')}; "
                f"this is {manifest['versions'].get('flfalcon')}"
            )

        def set_status(status: str, error: str | None = None) -> None:
            manifest["status"], manifest["updated"] = status, _now()
            complete = len(plan.done)
            manifest["complete_runs"] = {"done": complete, "of": total}
            if error is None:
                manifest.pop("error", None)
            else:
                manifest["error"] = error
            write_manifest(out, manifest)

        done = plan.done
        skipped = sum(1 for label, k in done if label in experiment.labels)
        set_status("running")
        report = RunReport(out=out, total=total, skipped=skipped, completed=0)
        report.discarded = discarded
        if report.skipped:
            say(f"resuming: {report.skipped} of {report.total} runs already complete in {out}")

        bar = None
        if progress and plan:
            from tqdm.auto import tqdm

            in_steps = experiment.timesteps is not None
            bar = tqdm(
                total=len(plan) * (experiment.timesteps if in_steps else experiment.trials),
                unit="step" if in_steps else "trial",
                desc=experiment.name,
                smoothing=0.05,
                mininterval=0.5,
                dynamic_ncols=True,
            )
            bar.set_postfix_str(f"runs {report.skipped}/{report.total}")

        def on_progress(n: int) -> None:
            if bar is not None:  # clamped: Ray may deliver a batch after its run's result
                bar.update(min(n, bar.total - bar.n))

        done_trials = 0
        try:
            with contextlib.closing(runner.run(plan, on_progress)) as results:
                for result in results:
                    path = run_path(out, result.label, result.run)
                    if result.eval_csv is not None:  # first: a run CSV vouches for both
                        atomic_write(
                            eval_path(out, result.label, result.run), result.eval_csv, inside=out
                        )
                    atomic_write(path, result.csv, inside=out)
                    run_log.append(
                        _run_record(experiment, result.label, result.run, path, out, result)
                    )
                    done.add((result.label, result.run))
                    report.completed += 1
                    # Steps past the budget (the last trial's rest) are not counted: the bar
                    # ends at its total.
                    done_trials += (
                        result.trials
                        if experiment.timesteps is None
                        else min(result.steps, experiment.timesteps)
                    )
                    if bar is not None:
                        bar.update(max(0, done_trials - bar.n))  # Ray may report after the result
                        bar.set_postfix_str(
                            f"runs {report.skipped + report.completed}/{report.total}"
                        )
        except KeyboardInterrupt as e:
            with _signals_held():
                set_status("interrupted")
            raise ExperimentInterrupted(
                report.skipped + report.completed, report.total, getattr(e, "signum", None)
            ) from None
        except RunFailed as e:
            set_status("failed", str(e))
            raise
        except OSError as e:  # e.g. a full disk: the complete runs stay, a rerun resumes
            with contextlib.suppress(OSError):  # the disk may still be full
                set_status("failed", str(e))
            raise
        finally:
            if bar is not None:
                bar.close()

    set_status("complete")
    runs = load_runs(out, experiment)  # read once for both (every run's CSV)
    report.summary = write_summary(out, experiment, runs)
    report.figures = plot_figures(out, experiment, runs)
    report.seconds = time.perf_counter() - started
    return report


@contextlib.contextmanager
def _signals_held():
    """A second Ctrl-C (or SIGTERM) while the manifest is being marked is held till it is done."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    names = ("SIGINT", "SIGTERM", "SIGHUP")
    signums = [getattr(signal, n) for n in names if hasattr(signal, n)]
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in signums}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def experiment_of(out: str | Path) -> Experiment:
    """The experiment recorded in ``out/manifest.json`` (for ``plot`` and ``summary``)."""
    manifest = read_manifest(Path(out))  # a DamagedFile (a ConfigError) if damaged
    if manifest is None:
        raise ConfigError(f"{out} has no manifest.json; is it an experiment directory?")
    try:
        return parse_experiment(manifest["experiment"])
    except (KeyError, ConfigError) as e:
        raise ConfigError(
            f"{Path(out) / 'manifest.json'}: cannot read the experiment: {e}"
        ) from None
