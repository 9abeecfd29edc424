"""Where runs execute: in this process, in a local process pool, or as Ray tasks.

One task is one (system, run): it builds the environment and the agent, trains for the
experiment's budget (trials, or environment steps) and returns the run's CSV text. A task is a
pure function of its fields -- the seeds come with it (see :mod:`flfalcon.experiments.seeds`) --
so every backend gives the same bytes. The driver writes the files: a Ray worker on another
machine needs no access to the output directory.

Workers report progress (trials, or steps under a step budget) in batches (at most about four
messages a second each), never per trial. A backend's ``run(tasks, progress)`` yields each
:class:`TaskResult` as it arrives, in completion order; closing the generator (or Ctrl-C) stops
every worker.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing as mp
import os
import queue
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from flfalcon.agents.base import TrainingHistory
from flfalcon.experiments.storage import budget_problem, csv_text

__all__ = [
    "BackendUnavailable",
    "LocalBackend",
    "RayBackend",
    "RunFailed",
    "RunRefused",
    "SerialBackend",
    "Task",
    "TaskResult",
    "default_workers",
    "run_task",
]

#: Seconds between two progress messages of one worker.
PROGRESS_INTERVAL = 0.25
#: How often Ray reruns a task whose worker died (a crash, an OOM kill, a lost node). A task is
#: a pure function of its seeds, so a rerun gives the same bytes. An exception raised by the
#: run itself is not retried: it would only happen again.
RAY_MAX_RETRIES = 3


class BackendUnavailable(RuntimeError):
    """The backend cannot be used here (e.g. Ray is not installed)."""


class RunFailed(RuntimeError):
    """A run raised an exception, or its worker died; the message holds the worker's traceback."""


class RunRefused(RunFailed):
    """A run stopped on a ``ValueError`` from training: flfalcon's checks of what the environment
    gives (a reward outside the declared ``reward_range``, an observation outside
    ``observation_bounds``). The message is that one line, naming the run, with no traceback:
    the cause is the configuration, not a bug."""


@dataclass(frozen=True)
class Task:
    """One (system, run) of an experiment, with everything needed to compute its CSV."""

    label: str
    run: int
    preset: str
    overrides: dict[str, Any]
    env_id: str
    env_kwargs: dict[str, Any]
    trials: int | None  # the budget in trials; None under a step budget (``timesteps``)
    env_seed: int
    agent_seed: int
    window: int = 100
    #: Greedy evaluation (flfalcon.experiments.greedy): every ``eval_every`` trials, or every
    #: ``eval_every_steps`` environment steps (both 0: none), ``eval_episodes`` episodes from
    #: seed ``eval_seed``.
    eval_every: int = 0
    eval_episodes: int = 0
    eval_seed: int = 0
    #: The budget in environment steps (``learn(total_timesteps=...)``); None: in trials.
    timesteps: int | None = None
    eval_every_steps: int = 0

    @property
    def evaluation(self):
        """The run's :class:`~flfalcon.experiments.config.EvaluationSpec`, or None."""
        from flfalcon.experiments.config import EvaluationSpec

        if self.eval_every:
            return EvaluationSpec(every=self.eval_every, episodes=self.eval_episodes)
        if self.eval_every_steps:
            return EvaluationSpec(every_steps=self.eval_every_steps, episodes=self.eval_episodes)
        return None

    @property
    def key(self) -> tuple[str, int]:
        return (self.label, self.run)

    def __str__(self) -> str:
        return f"{self.label} run {self.run}"


@dataclass(frozen=True)
class TaskResult:
    label: str
    run: int
    csv: str = field(repr=False)
    trials: int
    seconds: float
    final_success_rate: float
    final_code_population: int | None  # None: the system has no code population
    cpu_seconds: float = float("nan")  # CPU time of the worker process for this run
    eval_csv: str | None = field(default=None, repr=False)  # the greedy evaluations, if any
    final_eval_return: float | None = None
    steps: int = 0  # environment steps of the run, all trials

    @property
    def key(self) -> tuple[str, int]:
        return (self.label, self.run)


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _make_agent(preset: str, env, seed: int, overrides: dict[str, Any]):
    from flfalcon.agents import make_agent

    return make_agent(preset, env, seed=seed, **overrides)


class _Batcher:
    """The ``learn`` callback: counts trials (or, with ``steps``, environment steps) and hands
    them to ``report`` in batches."""

    def __init__(self, report: Callable[[int], None] | None, steps: bool = False) -> None:
        self.report = report
        self.steps = steps
        self.unreported = 0
        self.last = time.monotonic()

    def __call__(self, record) -> None:
        self.unreported += int(record.steps) if self.steps else 1
        if self.report is not None and time.monotonic() - self.last >= PROGRESS_INTERVAL:
            self.flush()

    def flush(self) -> None:
        if self.report is not None and self.unreported:
            self.report(self.unreported)
        self.unreported = 0
        self.last = time.monotonic()


def _driven_env(env):
    """The env the runner's loop steps: one of flfalcon's own envs without the wrappers that
    only check calls, where ``gymnasium.make`` added nothing else; otherwise ``env`` itself.

    ``OrderEnforcing`` and ``PassiveEnvChecker`` change nothing the agent sees, and the loop
    calls ``reset`` before ``step`` and passes valid actions; skipping them saves 1.4 µs of a
    Pursuit-Evasion step (docs/benchmarks.md). Any other wrapper (a time limit, an observation
    wrapper) may change what the agent sees, and an env from elsewhere keeps its checker.
    """
    import gymnasium as gym

    passive = (gym.wrappers.OrderEnforcing, gym.wrappers.PassiveEnvChecker)
    current = env
    while isinstance(current, gym.Wrapper):
        if not isinstance(current, passive):
            return env
        current = current.env
    return current if type(current).__module__.startswith("flfalcon.envs.") else env


def run_task(task: Task, report: Callable[[int], None] | None = None) -> TaskResult:
    """Train one system for one run and return its CSV; ``report(n)`` hears of trials done
    (of steps done, under a step budget)."""
    import gymnasium as gym

    from flfalcon.envs import register_environments

    register_environments()  # a fresh worker has imported only this module's package

    started = time.perf_counter()
    cpu_started = time.process_time()
    env = gym.make(task.env_id, **task.env_kwargs)
    evaluator = None
    try:
        driven = _driven_env(env)
        agent = _make_agent(task.preset, driven, task.agent_seed, task.overrides)
        batcher = _Batcher(report, steps=task.timesteps is not None)
        callback = batcher
        if task.evaluation is not None:
            evaluator = _Evaluator(task, agent, batcher)
            callback = evaluator
        try:
            history = agent.learn(
                driven,
                trials=task.trials,
                total_timesteps=task.timesteps,
                callback=callback,
                seed=task.env_seed,
            )
        except ValueError as e:
            raise RunRefused(f"{task}: {e}") from None
        batcher.flush()
    finally:
        env.close()
        if evaluator is not None:
            evaluator.close()
    records = list(history)
    steps = sum(int(r.steps) for r in records)
    problem = budget_problem([int(r.steps) for r in records], task.trials, task.timesteps)
    if problem is not None:
        raise RunFailed(f"{task}: learn() returned {problem}")
    tail = records[-task.window :]
    population = records[-1].code_population
    if isinstance(population, float) and math.isnan(population):
        population = None
    return TaskResult(
        label=task.label,
        run=task.run,
        csv=csv_text(records),
        trials=len(records),
        seconds=time.perf_counter() - started,
        final_success_rate=TrainingHistory(tail).success_rate(),  # NaN: success unknown
        final_code_population=None if population is None else int(population),
        cpu_seconds=time.process_time() - cpu_started,
        eval_csv=None if evaluator is None else evaluator.csv(),
        final_eval_return=None if evaluator is None else evaluator.rows[-1]["mean_return"],
        steps=steps,
    )


class _Evaluator:
    """The ``learn`` callback of a run with greedy evaluation: counts the trials and steps, and
    after each checkpoint trial evaluates the agent on an environment of its own."""

    def __init__(self, task: Task, agent, then: Callable) -> None:
        import gymnasium as gym

        from flfalcon.experiments.greedy import EvaluationSpec

        self.task, self.agent, self.then = task, agent, then
        self.spec: EvaluationSpec = task.evaluation
        self.env = gym.make(task.env_id, **task.env_kwargs)
        self.trials = self.steps = 0
        self.rows: list[dict] = []

    def _last(self) -> bool:
        """Whether the trial just counted is the run's last (``learn`` stops after it)."""
        if self.task.timesteps is not None:
            return self.steps >= self.task.timesteps
        return self.trials >= self.task.trials

    def __call__(self, record):
        from flfalcon.experiments.greedy import evaluate_greedy

        before = self.steps
        self.trials += 1
        self.steps += int(record.steps)
        if self.spec.due(self.trials, before, self.steps) or self._last():
            self.rows.append(
                evaluate_greedy(
                    self.agent,
                    _driven_env(self.env),
                    self.task.eval_episodes,
                    self.task.eval_seed,
                    self.trials,
                    self.steps,
                )
            )
        return self.then(record)

    def csv(self) -> str:
        from flfalcon.experiments.greedy import eval_csv_text

        return eval_csv_text(self.rows)

    def close(self) -> None:
        self.env.close()


class SerialBackend:
    """Runs every task in this process, one after the other (``--workers 1``)."""

    name = "serial"

    def run(self, tasks: Sequence[Task], progress: Callable[[int], None]) -> Iterator[TaskResult]:
        for task in tasks:
            try:
                result = run_task(task, progress)
            except (KeyboardInterrupt, RunFailed):
                raise
            except Exception as e:
                raise RunFailed(f"{task} failed:\n{traceback.format_exc()}") from e
            yield result


# -- local process pool


def _worker_main(worker_id: int, tasks, results, parent_pid: int) -> None:
    """A pool worker: takes tasks until the sentinel; exits by itself if the driver is gone."""
    # Ctrl-C reaches the whole process group; only the driver reacts, then stops us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def orphaned() -> bool:
        return os.getppid() != parent_pid

    def report(n: int) -> None:
        if orphaned():  # the driver was killed: don't compute what nobody will write
            os._exit(1)
        results.put(("progress", worker_id, n))

    while True:
        try:
            task = tasks.get(timeout=1.0)
        except queue.Empty:
            if orphaned():
                return
            continue
        if task is None:
            return
        results.put(("start", worker_id, task.key))
        try:
            result = run_task(task, report)
        except RunRefused as e:
            results.put(("refused", worker_id, task.key, str(e)))
            return
        except BaseException:
            results.put(("error", worker_id, task.key, traceback.format_exc()))
            return
        results.put(("done", worker_id, result))


@contextlib.contextmanager
def _sigint_deferred():
    """Start workers so that Ctrl-C reaches the driver but not the starting children.

    SIGINT is blocked in this thread, not ignored: an ignored Ctrl-C in this window was lost,
    and the run went on to its end. Now it reaches the driver at once (through another of its
    threads) or when the block ends. Children, started from this thread, inherit the block (a
    worker then ignores SIGINT), so Ctrl-C during their start-up cannot print a traceback from
    them. Where signals cannot be blocked (Windows), SIGINT is ignored in the window instead.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if hasattr(signal, "pthread_sigmask"):
        previous_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous_mask)
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class LocalBackend:
    """A pool of worker processes on this machine, fed from one task queue (slowest first).

    [choice] The start method is ``"spawn"`` on every platform: a worker is a fresh
    interpreter, so no lock or thread of the driver (tqdm's monitor, Ray's, the user's) is
    copied into it, and Linux, macOS and Windows behave alike. It costs about 0.3 s per worker,
    once per experiment. ``start_method="fork"`` or ``"forkserver"`` can be passed instead.
    As with any spawn-based pool, a script that calls ``run_experiment`` itself must do so under
    ``if __name__ == "__main__":`` (the ``flfalcon`` command already does).
    """

    name = "local"

    def __init__(self, workers: int | None = None, start_method: str = "spawn") -> None:
        self.workers = int(workers) if workers else default_workers()
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers!r}")
        self.start_method = start_method

    def run(self, tasks: Sequence[Task], progress: Callable[[int], None]) -> Iterator[TaskResult]:
        """Run ``tasks`` (anything with ``len`` and ``iter``; read lazily, a few ahead)."""
        if not tasks:
            return
        context = mp.get_context(self.start_method)
        task_queue = context.Queue()
        result_queue = context.Queue()
        n = min(self.workers, len(tasks))
        pending = iter(tasks)
        labels: dict[tuple[str, int], str] = {}  # tasks queued or running, not yet done
        ended = []

        def feed(count: int) -> None:
            # Only a few tasks ahead of the workers: memory does not grow with the run count.
            for _ in range(count):
                task = next(pending, None)
                if task is None:
                    if not ended:  # once: one sentinel per worker
                        ended.append(True)
                        for _ in range(n):
                            task_queue.put(None)
                    return
                labels[task.key] = str(task)
                task_queue.put(task)

        feed(2 * n)
        workers = []
        try:
            with _sigint_deferred():
                for i in range(n):
                    p = context.Process(
                        target=_worker_main,
                        args=(i, task_queue, result_queue, os.getpid()),
                        name=f"flfalcon-worker-{i}",
                        daemon=True,
                    )
                    p.start()
                    workers.append(p)
            running: dict[int, tuple[str, int]] = {}
            remaining = len(tasks)
            while remaining:
                try:
                    message = result_queue.get(timeout=0.5)
                except queue.Empty:
                    for i, p in enumerate(workers):
                        if not p.is_alive() and i in running:
                            raise RunFailed(
                                f"the worker running {labels[running[i]]} died "
                                f"(exit code {p.exitcode})"
                            ) from None
                    if not any(p.is_alive() for p in workers):
                        raise RunFailed("every worker exited with runs left to do") from None
                    continue
                kind, worker = message[0], message[1]
                if kind == "progress":
                    progress(message[2])
                elif kind == "start":
                    running[worker] = message[2]
                elif kind == "error":
                    raise RunFailed(f"{labels[message[2]]} failed:\n{message[3]}")
                elif kind == "refused":
                    raise RunRefused(message[3])
                elif kind == "done":
                    result = message[2]
                    running.pop(worker, None)
                    labels.pop(result.key, None)
                    remaining -= 1
                    feed(1)
                    yield result
        finally:
            for p in workers:
                if p.is_alive():
                    p.terminate()
            for p in workers:
                p.join(timeout=5)
            for q in (task_queue, result_queue):
                q.cancel_join_thread()
                q.close()


# -- Ray


def _import_ray():
    try:
        import ray
    except ImportError:
        from flfalcon.install import extra_install_hint

        raise BackendUnavailable(
            "the ray backend needs Ray, which is not installed: install flfalcon[ray] "
            f"({extra_install_hint('ray')})"
        ) from None
    return ray


class _ProgressCounter:
    """A Ray actor that sums the trials the tasks report; the driver takes the sum."""

    def __init__(self) -> None:
        self.count = 0

    def add(self, n: int) -> None:
        self.count += n

    def take(self) -> int:
        n, self.count = self.count, 0
        return n


#: Seconds to wait for a Ray cluster's address to accept a connection before giving up.
RAY_CONNECT_TIMEOUT = 10.0


def _check_reachable(address: str) -> None:
    """Fail in bounded time, in one line, if ``host:port`` (or ``ray://host:port``) is closed.

    ``ray.init`` itself retries an unreachable address for minutes. ``auto`` and other forms
    without a port are left to Ray.
    """
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), RAY_CONNECT_TIMEOUT):
            pass
    except OSError as e:
        reason = "timed out" if isinstance(e, TimeoutError) else (e.strerror or str(e)).lower()
        raise BackendUnavailable(
            f"cannot reach the Ray cluster at {address}: {reason} "
            f"(waited at most {RAY_CONNECT_TIMEOUT:g} s)"
        ) from None


def _ray_task(task: Task, counter) -> TaskResult:
    return run_task(task, lambda n: counter.add.remote(n))


class RayBackend:
    """Ray tasks, one per (system, run), each asking one CPU.

    With no ``address`` it starts a local Ray instance (``num_cpus=workers``, no dashboard) and
    shuts it down at the end; with one (e.g. ``"auto"`` or ``"ray://host:10001"``) it joins that
    cluster, whose nodes need flfalcon installed. If Ray is already initialised in this process
    it is used as it is and left running. ``workers`` also caps the tasks in flight.
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        self.address = address
        self.workers = int(workers) if workers else None
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers!r}")
        _import_ray()
        if address:
            _check_reachable(address)  # before anything is written

    def _init(self, ray) -> bool:
        if ray.is_initialized():
            return False
        if self.address:
            try:
                ray.init(address=self.address, logging_level=logging.WARNING)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise BackendUnavailable(
                    f"cannot join the Ray cluster at {self.address}: {e}"
                ) from e
        else:
            ray.init(
                num_cpus=self.workers or default_workers(),
                include_dashboard=False,
                logging_level=logging.WARNING,
                log_to_driver=False,
            )
        return True

    def run(self, tasks: Sequence[Task], progress: Callable[[int], None]) -> Iterator[TaskResult]:
        if not tasks:
            return
        ray = _import_ray()
        started = self._init(ray)
        refs: dict[Any, Task] = {}
        try:
            remote_task = ray.remote(
                num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False
            )(_ray_task)
            counter = ray.remote(num_cpus=0)(_ProgressCounter).remote()
            todo = iter(tasks)  # read lazily: memory does not grow with the run count
            limit = self.workers or len(tasks)
            exhausted = False
            while not exhausted or refs:
                while not exhausted and len(refs) < limit:
                    task = next(todo, None)
                    if task is None:
                        exhausted = True
                        break
                    refs[remote_task.remote(task, counter)] = task
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
                done_trials = ray.get(counter.take.remote())
                if done_trials:
                    progress(done_trials)
                for ref in ready:
                    task = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as e:
                        cause = getattr(e, "cause", None)  # RayTaskError: the task's own error
                        if isinstance(cause, RunRefused):
                            raise RunRefused(str(cause)) from None
                        raise RunFailed(f"{task} failed on Ray:\n{e}") from e
                    yield result
        finally:
            for ref in refs:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
