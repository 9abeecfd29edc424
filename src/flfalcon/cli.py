"""The ``flfalcon`` command: reproduce the paper's experiments, run your own, train and watch.

::

    flfalcon reproduce minefield [--runs 20] [--trials 2000] [--agents a,b,...] [--out DIR]
                                 [--workers N] [--backend local|ray] [--ray-address ADDR]
                                 [--seed S] [--quick] [--force]
    flfalcon run EXPERIMENT.toml [same options]
    flfalcon plot DIR            redraw the figures from the stored runs
    flfalcon summary DIR         rewrite summary.csv / summary.md from the stored runs
    flfalcon agents              the presets and their switches
    flfalcon tune EXPERIMENT --system LABEL [--space FILE] [--trials N] ...   (flfalcon[tune])
    flfalcon train ENV_ID --agent NAME (--trials N | --total-timesteps N) --save model.npz
                 [--csv-log FILE] [--tensorboard-log DIR]
    flfalcon play model.npz [--episodes K] [--render ansi|gif] [--out FILE] [--max-steps N]
    flfalcon evaluate model.npz [--env ENV_ID] [--episodes N] [--seed S] [--stochastic]
    flfalcon demo

Exit status: 0 done, 1 a run failed or a file could not be written (e.g. a full disk), 2 a
usage or configuration error (one line on stderr; also an output directory in use by another
flfalcon process), 130 interrupted by Ctrl-C, 143 by SIGTERM, 129 by SIGHUP (the complete runs
are kept and the same command resumes).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

__all__ = ["main"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """A mistake on the command line; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (and still exit status 2)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number_type(convert, accepts, expected: str):
    """An argparse type: ``convert(text)``, refused unless ``accepts(value)``."""

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            value = None
        if value is None or not accepts(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


_positive_int = _number_type(int, lambda v: v >= 1, "a positive integer")
_non_negative_int = _number_type(int, lambda v: v >= 0, "a non-negative integer")
_positive_float = _number_type(float, lambda v: 0 < v < math.inf, "a positive number")


#: The slowest GIF ``play`` writes: a GIF frame time is a 16-bit count of 1/100 s (655.35 s at
#: most), and the last frame of an episode is held 4 frame times.
MIN_GIF_FPS = 0.01


def _gif_fps(text: str) -> float:
    value = _positive_float(text)
    if value < MIN_GIF_FPS:
        raise argparse.ArgumentTypeError(
            f"expected at least {MIN_GIF_FPS} frames per second (a GIF holds a frame for 655 s "
            f"at most), got {text!r}"
        )
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {text!r}") from None
    if not 0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {text!r}")
    return value


def _value(text: str) -> Any:
    """A command-line value: JSON if it parses (numbers, true/false, lists), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_assignments(items: list[str] | None, what: str) -> dict[str, Any]:
    """``--env-kwargs`` / ``--param`` values: a JSON object, or ``key=value`` pairs."""
    out: dict[str, Any] = {}
    for item in items or []:
        item = item.strip()
        if item.startswith("{"):
            try:
                data = json.loads(item)
            except json.JSONDecodeError as e:
                raise UsageError(f"{what}: not a JSON object: {e}") from None
            if not isinstance(data, dict):
                raise UsageError(f"{what}: expected a JSON object, got {item!r}")
            out.update(data)
            continue
        for pair in item.replace(",", " ").split():
            key, sep, value = pair.partition("=")
            if not sep or not key:
                raise UsageError(f"{what}: expected key=value or a JSON object, got {pair!r}")
            out[key] = _value(value)
    return out


# -- reproduce / run


def _add_run_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("what to run (overrides the experiment file)")
    g.add_argument("--runs", type=_positive_int, help="runs per system (minefield: 20)")
    g.add_argument("--trials", type=_positive_int, help="trials per run (minefield: 2000)")
    g.add_argument(
        "--timesteps",
        type=_positive_int,
        help="a budget of environment steps per run instead of trials (each run ends with the "
        "trial in which its steps reach it)",
    )
    g.add_argument(
        "--agents",
        metavar="A,B,...",
        help="only these systems, by label (the preset names for minefield; see `flfalcon agents`)",
    )
    g.add_argument("--seed", type=_non_negative_int, help="experiment seed (minefield: 2015)")
    g.add_argument(
        "--quick",
        action="store_true",
        help="the file's small [quick] setting (minefield: 2 runs x 300 trials, about a minute); "
        "default output results/<name>-quick",
    )
    g = p.add_argument_group("where and how")
    g.add_argument("--out", metavar="DIR", help="output directory (default results/<name>)")
    g.add_argument(
        "--workers",
        type=_positive_int,
        help="parallel workers (default: every core; 1 runs in this process)",
    )
    g.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool on this machine (default); ray: Ray tasks "
        "(needs flfalcon[ray])",
    )
    g.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="join this Ray cluster (e.g. auto, ray://host:10001); default: start a local one",
    )
    g.add_argument(
        "--force",
        action="store_true",
        help="accept a configuration that differs from DIR/manifest.json (runs it would "
        "compute differently are moved to DIR/discarded/)",
    )
    g.add_argument(
        "--allow-many-runs",
        action="store_true",
        help="accept more than 10,000 runs per system (refused otherwise, as a likely typo)",
    )
    g.add_argument(
        "--allow-many-trials",
        action="store_true",
        help="accept more than 10,000,000 trials per run (refused otherwise, as a likely typo)",
    )
    g.add_argument(
        "--allow-many-timesteps",
        action="store_true",
        help="accept a budget of more than 10,000,000 steps per run (refused otherwise, as a "
        "likely typo)",
    )
    g.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run(experiment_path: Path, source: str, args) -> int:
    from flfalcon.experiments import load_experiment, run_experiment

    experiment = load_experiment(experiment_path)
    agents = None
    if args.agents is not None:
        agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    experiment = experiment.with_changes(
        runs=args.runs,
        trials=args.trials,
        seed=args.seed,
        systems=agents,
        quick=args.quick,
        timesteps=args.timesteps,
    )
    out = (
        Path(args.out)
        if args.out
        else Path("results") / (experiment.name + ("-quick" if args.quick else ""))
    )
    if args.ray_address and args.backend != "ray":
        raise UsageError("--ray-address needs --backend ray")
    report = run_experiment(
        experiment,
        out,
        backend=args.backend,
        workers=args.workers,
        ray_address=args.ray_address,
        force=args.force,
        progress=not args.no_progress,
        source=source,
        allow_many_runs=args.allow_many_runs,
        allow_many_trials=args.allow_many_trials,
        allow_many_timesteps=args.allow_many_timesteps,
    )
    print(
        f"done: {report.total} runs ({report.completed} new, {report.skipped} resumed) in "
        f"{report.seconds:.1f} s",
        file=sys.stderr,
    )
    if report.summary:
        print(report.summary[1].read_text(encoding="utf-8"))
        print(f"summary: {report.summary[0]}, {report.summary[1]}", file=sys.stderr)
    for path in report.figures:
        print(f"figure: {path}", file=sys.stderr)
    return EXIT_OK


def cmd_reproduce(args) -> int:
    from flfalcon.experiments import experiment_file

    if args.experiment == "classic":
        return _run_classic(args)
    path = experiment_file(args.experiment)
    return _run(path, f"flfalcon:{args.experiment}", args)


def _run_classic(args) -> int:
    """The classic suite: each shipped presets/classic/*.toml into DIR/<name>, then the table.

    Everything is checked before the first run: ``--agents`` must name systems of the suite,
    and every environment and system must build (a missing extra such as minigrid fails here,
    not after the other environments have run).
    """
    from flfalcon.experiments.classic import classic_experiments, write_classic_summary
    from flfalcon.experiments.config import ConfigError
    from flfalcon.experiments.runner import validate_experiment
    from flfalcon.files import check_no_link

    out = (
        Path(args.out)
        if args.out
        else Path("results") / ("classic" + ("-quick" if args.quick else ""))
    )
    if args.timesteps is not None:
        raise UsageError(
            "reproduce classic takes --trials, not --timesteps (its tables and figures are by "
            "trials); run one of its files with `flfalcon run FILE --timesteps N` instead"
        )
    suite = classic_experiments()
    wanted = None
    if args.agents is not None:
        wanted = [a.strip() for a in args.agents.split(",") if a.strip()]
        known = list(dict.fromkeys(label for _, e in suite for label in e.labels))
        unknown = [a for a in wanted if a not in known]
        if unknown:
            raise UsageError(
                f"unknown system {', '.join(map(repr, unknown))} in --agents; the classic suite "
                f"has {', '.join(known)}"
            )
        if not wanted:
            raise UsageError("--agents names no system")
    planned = []
    for path, experiment in suite:
        agents = None
        if wanted is not None:  # only the systems an environment has
            agents = [a for a in wanted if a in experiment.labels]
            if not agents:
                continue
        changed = experiment.with_changes(
            runs=args.runs, trials=args.trials, seed=args.seed, quick=args.quick, systems=agents
        )
        try:
            validate_experiment(changed)
        except ConfigError as e:
            raise ConfigError(f"classic/{path.name}: {e} (nothing was run)") from None
        planned.append((path, changed, agents))
    for _, changed, _ in planned:  # each experiment's folder is flfalcon's, never a link
        check_no_link(out, out / changed.name)
    experiments = []
    for path, changed, agents in planned:
        sub_args = argparse.Namespace(
            **{**vars(args), "out": str(out / changed.name)},
        )
        sub_args.agents = ",".join(agents) if agents else None
        _run(path, f"flfalcon:classic/{path.name}", sub_args)
        experiments.append(changed)
    csv_path, md_path, figures = write_classic_summary(out, experiments)
    print(md_path.read_text(encoding="utf-8"))
    print(f"summary: {csv_path}, {md_path}", file=sys.stderr)
    for path in figures:
        print(f"figure: {path}", file=sys.stderr)
    return EXIT_OK


def cmd_run(args) -> int:
    path = Path(args.experiment)
    return _run(path, str(path.resolve()), args)


def cmd_plot(args) -> int:
    from flfalcon.experiments import experiment_of
    from flfalcon.experiments.plotting import plot_figures

    experiment = experiment_of(args.dir)
    paths = plot_figures(Path(args.dir), experiment)
    if not paths:
        print(f"{args.dir}: the experiment names no [[figures]]", file=sys.stderr)
    for path in paths:
        print(path)
    return EXIT_OK


def cmd_summary(args) -> int:
    from flfalcon.experiments import experiment_of
    from flfalcon.experiments.summary import write_summary

    experiment = experiment_of(args.dir)
    csv_path, md_path = write_summary(Path(args.dir), experiment)
    print(md_path.read_text(encoding="utf-8"))
    print(f"summary: {csv_path}, {md_path}", file=sys.stderr)
    return EXIT_OK


def _experiment_path(name: str) -> Path:
    """A path, or a shipped experiment: ``minefield``, ``classic/cartpole``."""
    path = Path(name)
    if path.exists() or name.endswith(".toml"):
        return path
    from flfalcon.experiments import experiment_file
    from flfalcon.experiments.classic import classic_files

    if name.startswith("classic/"):
        for p in classic_files():
            if p.stem == name.split("/", 1)[1]:
                return p
    return experiment_file(name)  # a ConfigError naming the shipped ones


def _seed_list(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(
            f"--sweep-seeds must be integers separated by commas, got {text!r}"
        ) from None
    return seeds


def cmd_tune(args) -> int:
    try:
        import optuna  # noqa: F401
    except ImportError:
        from flfalcon.install import extra_install_hint

        raise UsageError(f"flfalcon tune needs Optuna: {extra_install_hint('tune')}") from None
    from flfalcon.experiments.tuning import OBJECTIVE_TEXT, tune

    path = _experiment_path(args.experiment)
    report = tune(
        path,
        args.system,
        space=args.space,
        out=args.out,
        n_trials=args.trials,
        sweep_seeds=_seed_list(args.sweep_seeds),
        sampler=args.sampler,
        pruner=args.pruner,
        seed=args.seed,
        storage=args.storage,
        study_name=args.study_name,
        workers=args.workers,
        backend=args.backend,
        trials=args.run_trials,
        progress=not args.no_progress,
        command="flfalcon " + " ".join(sys.argv[1:]) if sys.argv[1:2] == ["tune"] else "",
    )
    print(report.summary.read_text(encoding="utf-8"))
    print(
        f"study {report.study_name}: {report.n_complete} complete, {report.n_pruned} pruned, "
        f"{report.n_failed} failed trials in {report.storage}",
        file=sys.stderr,
    )
    if report.tied:
        print(
            f"every complete trial scored {report.best_value:.6g}: the objective tells none of "
            "the settings apart, and the settings file holds the first trial's",
            file=sys.stderr,
        )
    if report.best_value is not None:
        print(f"best objective {report.best_value:.6g} ({OBJECTIVE_TEXT})", file=sys.stderr)
        print(f"settings: {report.settings}", file=sys.stderr)
    print(f"trials: {report.trials_csv}", file=sys.stderr)
    return EXIT_OK


# -- agents / train / play / demo


def cmd_agents(args) -> int:
    import flfalcon.agents as agents

    sb3 = tuple(getattr(agents, "SB3_PRESETS", ()))
    width = max(len(n) for n in agents.PRESETS + sb3)
    for name in agents.PRESETS + sb3:
        preset = agents.PRESET_TABLE.get(name) if hasattr(agents, "PRESET_TABLE") else None
        paper = agents.paper_name(name) if hasattr(agents, "paper_name") else ""
        print(f"{name:<{width}}  {paper}")
        description = getattr(preset, "description", "")
        if description:
            print(f"{'':<{width}}  {description}")
        switches = agents.preset_switches(name)
        text = ", ".join(f"{k}={v}" for k, v in switches.items()) or "(no switches)"
        if name in sb3:
            text += "; needs flfalcon[sb3]; overrides are SB3's hyperparameters"
        print(f"{'':<{width}}  {text}")
        if name not in sb3 and agents.needs_polarity(name):
            print(
                f"{'':<{width}}  needs a polarity signal: info['polarity'] from the env, or "
                "flfalcon.envs.PolarityFromProgress (docs/choices.md); warns without one"
            )
    return EXIT_OK


def _make_env(env_id: str, kwargs: dict[str, Any], render_mode: str | None = None):
    import gymnasium as gym

    import flfalcon  # noqa: F401 - registers flfalcon/... ids

    if "render_mode" in kwargs:  # "human" would fail deep in a training step
        raise UsageError("--env-kwargs: render_mode is not an environment argument here")
    try:
        with warnings.catch_warnings():
            # A render mode the env lacks is refused by the caller in one line, not warned of.
            warnings.filterwarnings("ignore", message=r".*render_mode")
            if render_mode is not None:
                return gym.make(env_id, render_mode=render_mode, **kwargs)
            return gym.make(env_id, **kwargs)
    except Exception as e:  # unknown id, bad kwargs: the user's input, not a bug
        raise UsageError(f"cannot make environment {env_id!r} with {kwargs}: {e}") from None


def _registered(env_id: str) -> bool:
    """An id gymnasium already knows: making it imports nothing (no ``module:`` prefix)."""
    import gymnasium as gym

    import flfalcon  # noqa: F401 - registers flfalcon/... ids

    return ":" not in env_id and env_id in gym.registry


def _make_agent(name: str, env, seed: int, params: dict[str, Any]):
    import flfalcon.agents as agents

    try:
        return agents.make_agent(name, env, seed=seed, **params)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from None


def cmd_train(args) -> int:
    if Path(args.save).name in ("", ".", ".."):  # before training, not after
        raise UsageError(f"--save needs a file name, got {args.save!r}")
    env_kwargs = parse_assignments(args.env_kwargs, "--env-kwargs")
    params = parse_assignments(args.param, "--param")
    env = _make_env(args.env_id, env_kwargs)
    agent = _make_agent(args.agent, env, args.seed, params)
    callbacks = _training_loggers(args)
    started = time.perf_counter()
    try:
        history = agent.learn(
            env,
            trials=args.trials,
            total_timesteps=args.total_timesteps,
            callback=callbacks or None,
            progress=args.progress,
            seed=args.seed,
        )
    except ValueError as e:  # a bad step from the env, a reward out of range...
        raise UsageError(f"training {args.agent} on {args.env_id}: {e}") from None
    seconds = time.perf_counter() - started
    env.close()
    spec = getattr(agent, "env_spec", None)
    # The training seed fixes a per-run layout; `play` replays it by default.
    spec = dict(spec or {"id": args.env_id, "kwargs": env_kwargs}, seed=args.seed)
    agent.env_spec = spec
    saved = Path(agent.save(args.save) or args.save)
    window = min(100, len(history))
    steps = sum(r.steps for r in history)
    print(
        f"trained {args.agent} on {args.env_id} for {len(history)} trials ({steps} steps) in "
        f"{seconds:.1f} s: {_success_text(history.success_rate(window), window)}, mean return "
        f"over the last {window} trials {_mean_return(history, window):.3f}, code population "
        f"{agent.code_population}"
    )
    print(f"saved {saved}")
    return EXIT_OK


def _success_text(rate: float, window: int) -> str:
    """A success rate for a summary line, or what is known about it."""
    if math.isnan(rate):
        return "success unknown (the environment reports none)"
    return f"success rate over the last {window} trials {rate:.1%}"


def _mean_return(history, window: int) -> float:
    returns = [r.episode_return for r in history.records[-window:]]
    return sum(returns) / len(returns) if returns else math.nan


def _training_loggers(args) -> list:
    """``train``'s ``--csv-log`` and ``--tensorboard-log`` as callbacks."""
    from flfalcon.callbacks import CSVLogger, TensorBoardLogger

    loggers = []
    if args.csv_log:
        loggers.append(CSVLogger(args.csv_log))
    if args.tensorboard_log:
        try:
            loggers.append(TensorBoardLogger(args.tensorboard_log))
        except ImportError as e:
            raise UsageError(str(e)) from None
    return loggers


#: The largest ``.env.json`` sidecar ``play`` reads: an environment id and its arguments.
_MAX_SIDECAR_BYTES = 1 << 20


def _read_sidecar(sidecar: Path) -> dict[str, Any]:
    """The ``MODEL.npz.env.json`` beside a model without an ``env_spec``, checked like one."""
    from flfalcon.agents.model_file import check_env_spec

    try:
        if sidecar.stat().st_size > _MAX_SIDECAR_BYTES:
            raise UsageError(f"{sidecar} is larger than {_MAX_SIDECAR_BYTES} bytes")
        spec = json.loads(sidecar.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise UsageError(f"{sidecar} is not UTF-8 text") from None
    except json.JSONDecodeError as e:
        raise UsageError(f"{sidecar} is not valid JSON: {e}") from None
    except RecursionError:
        raise UsageError(f"{sidecar} is nested too deeply") from None
    if not isinstance(spec, dict):
        raise UsageError(
            f'{sidecar} must be a JSON object like {{"id": ..., "kwargs": {{...}}}}, got '
            f"{type(spec).__name__}"
        )
    try:
        check_env_spec(spec)
    except ValueError as e:
        raise UsageError(f"{sidecar}: {e}") from None
    return spec


def _env_spec_of(agent, model: Path, args) -> tuple[str, dict[str, Any], int]:
    """The environment to play: ``--env``, or the one the model (or its sidecar) names.

    A file is untrusted: the id it names must already be registered, so that making it imports
    nothing (gymnasium imports the ``module`` of ``"module:Env-v0"`` first). An id given with
    ``--env`` is the user's own choice and may name a module.
    """
    from flfalcon.agents.model_file import check_file_env_kwargs

    spec = getattr(agent, "env_spec", None) or {}
    source = str(model)
    sidecar = Path(str(model) + ".env.json")
    if not spec and sidecar.exists():
        spec, source = _read_sidecar(sidecar), str(sidecar)
    env_id = args.env or spec.get("id")
    if not env_id:
        raise UsageError(f"{model} does not record its environment; pass --env ENV_ID")
    if not args.env and not _registered(env_id):
        raise UsageError(
            f"{source}: {env_id!r} is not a registered environment, and a model file never "
            "imports a module (gymnasium's 'module:' prefix); pass --env ENV_ID to choose it"
        )
    same = not args.env or args.env == spec.get("id")
    kwargs = dict(spec.get("kwargs", {})) if same else {}
    if same and spec.get("max_episode_steps") is not None:  # gymnasium's time limit
        kwargs["max_episode_steps"] = spec["max_episode_steps"]
    chosen = parse_assignments(args.env_kwargs, "--env-kwargs")
    try:  # the file's own arguments: no module to import, no grid to blow up
        check_file_env_kwargs(kwargs, chosen)
    except ValueError as e:
        raise UsageError(f"{source}: {e}") from None
    kwargs.update(chosen)
    seed = args.seed if args.seed is not None else spec.get("seed", 0)
    return env_id, kwargs, seed


class _GifStream:
    """An animated GIF written frame by frame: memory does not grow with the frames.

    Pillow's ``save(save_all=True)`` keeps every frame until the end (200 episodes took
    8.5 GB). Here each frame is encoded and written at once, as Pillow would: only the
    rectangle that changed since the previous frame (the only frame kept), with its own colour
    table, so the pixels stay exact.
    """

    def __init__(self, handle, frame_ms: int) -> None:
        self.handle = handle
        self.frame_ms = frame_ms
        self.frames = 0
        self.previous = None

    def add(self, frame, hold: int = 1) -> None:
        """Append one ``(height, width, 3)`` uint8 frame, shown ``hold`` frame times."""
        import numpy as np
        from PIL import GifImagePlugin, Image

        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        duration = self.frame_ms * hold
        if self.previous is None:
            left, top, box = 0, 0, frame
        else:
            changed = np.any(frame != self.previous, axis=2)
            rows, columns = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(0))
            if rows.size == 0:  # the same picture: one unchanged pixel keeps the timing
                rows, columns = np.array([0]), np.array([0])
            top, left = int(rows[0]), int(columns[0])
            box = frame[top : rows[-1] + 1, left : columns[-1] + 1]
        image = Image.fromarray(box).convert("P", palette=Image.Palette.ADAPTIVE)
        if self.previous is None:
            header, _ = GifImagePlugin.getheader(image, info={"loop": 0, "duration": duration})
            self.handle.write(b"".join(header))
        chunks = GifImagePlugin.getdata(
            image, offset=(left, top), duration=duration, disposal=1, include_color_table=True
        )
        for chunk in chunks:
            self.handle.write(chunk)
        self.previous = frame.copy()  # an env may draw into the same buffer each time
        self.frames += 1

    def close(self) -> None:
        self.handle.write(b";")  # the GIF trailer


def cmd_play(args) -> int:
    import flfalcon.agents as agents
    from flfalcon.experiments.runner import _stopping_on_termination
    from flfalcon.files import atomic_stream, remove_orphaned_temporaries

    model = Path(args.model)
    if not model.exists():
        raise UsageError(f"no model file {str(model)!r}")
    gif = args.render == "gif"
    out = Path(args.out or "play.gif") if gif else (Path(args.out) if args.out else None)
    if gif and out.suffix.lower() != ".gif":  # before the episodes, not after
        raise UsageError(f"--out {out}: --render gif writes a GIF, give a .gif file name")
    try:
        memory = {"max_memory": args.max_model_bytes} if args.max_model_bytes else {}
        agent = agents.load_agent(model, **memory)
    except (ValueError, OSError) as e:
        raise UsageError(f"{model}: cannot load the model: {e}") from None
    env_id, kwargs, seed = _env_spec_of(agent, model, args)
    mode = "rgb_array" if gif else "ansi"
    env = _make_env(env_id, kwargs, render_mode=mode)
    modes = list(env.metadata.get("render_modes", []))
    if mode not in modes:
        env.close()
        other = " (try --render gif)" if "rgb_array" in modes and not gif else ""
        raise UsageError(f"{env_id} has no {mode!r} render mode, only {modes}{other}")
    if (
        env.observation_space != agent.observation_space
        or getattr(env.action_space, "n", None) != agent.n_actions
    ):
        env.close()
        raise UsageError(
            f"{model} was trained on observations {agent.observation_space} and "
            f"{agent.n_actions} actions; {env_id} gives {env.observation_space} and "
            f"{env.action_space}"
        )
    cap = _play_step_cap(env, args)
    if out is not None:  # what a play killed while writing here (SIGKILL) left behind
        remove_orphaned_temporaries(out)
    with contextlib.ExitStack() as stack:
        stack.callback(env.close)
        # SIGTERM and SIGHUP stop the play as Ctrl-C does, removing the temporary file. Set
        # before the first render: pygame's SDL otherwise takes SIGTERM for a window's "quit"
        # event, which an rgb_array render never reads, so the play went on.
        stack.enter_context(_stopping_on_termination())
        # Frames and text go to the file as they come (through a temporary file, so a failed
        # play leaves none): memory stays the same however many episodes are played.
        handle = stack.enter_context(atomic_stream(out)) if out is not None else None
        stream = _GifStream(handle, max(1, round(1000 / args.fps))) if gif else None
        successes = _play_episodes(agent, env, seed, args, handle, stream, cap)
        if stream is not None:
            stream.close()
    print(_successes_text(successes, env_id))
    if gif:
        print(f"wrote {out} ({stream.frames} frames)")
    elif out is not None:
        print(f"wrote {out}")
    return EXIT_OK


def _play_step_cap(env, args) -> int | None:
    """The step cap of ``play`` and ``evaluate``: ``--max-steps``, else learn's (none where the
    env has a time limit of its own, else 1,000 steps), said once when it applies."""
    from flfalcon.agents.evaluation import step_cap

    cap = step_cap(env, args.max_steps)
    if cap is not None and args.max_steps is None:
        print(
            f"{env.spec.id if env.spec else 'the environment'} has no time limit of its own: "
            f"episodes end after {cap} steps, as in training (--max-steps to change it)"
        )
    return cap


def _successes_text(successes: list, env_id: str) -> str:
    """``play``/``evaluate``'s last line: how many episodes succeeded, of those known."""
    known = [s for s in successes if s is not None]
    if not known:
        return (
            f"success unknown: {env_id} reports none (no info['is_success'] or "
            "info['outcome'], and no rule of flfalcon.agents.success for it)"
        )
    text = f"{sum(known)}/{len(known)} episodes succeeded"
    if len(known) < len(successes):
        text += f" ({len(successes) - len(known)} of unknown success)"
    return text


def _play_episodes(agent, env, seed: int, args, handle, stream, cap: int | None) -> list:
    from flfalcon.agents.evaluation import play_episode

    successes = []
    for episode in range(1, args.episodes + 1):
        last = {"steps": -1, "info": {}}

        def show(obs, info, done, episode=episode, last=last):
            last["steps"] += 1
            last["info"] = info
            frame = env.render()
            if stream is not None:
                stream.add(frame, hold=4 if done else 1)  # hold an episode's last frame
                return
            block = f"episode {episode}/{args.episodes}, step {last['steps']}\n{frame}\n"
            if handle is not None:
                handle.write(block.encode("utf-8"))
            else:
                print(block, flush=True)
                if args.delay and not done:
                    time.sleep(args.delay)

        try:
            total, steps, success = play_episode(
                agent,
                env,
                seed=seed if episode == 1 else None,
                max_episode_steps=cap,
                on_step=show,
            )
        except ValueError as e:  # the env's step returned something that is not Gymnasium's
            raise UsageError(str(e)) from None
        successes.append(success)
        outcome = last["info"].get("outcome") or {True: "success", False: "failure"}.get(
            success, "ended"
        )
        line = f"episode {episode}: {outcome} after {steps} steps, return {total:.3f}"
        if handle is not None and stream is None:
            handle.write((line + "\n").encode("utf-8"))
        else:
            print(line)
    return successes


def _add_max_steps(p) -> None:
    p.add_argument(
        "--max-steps",
        type=_positive_int,
        metavar="N",
        help="end an episode after N steps (default: the env's time limit, else 1000)",
    )


def cmd_evaluate(args) -> int:
    import flfalcon.agents as agents
    from flfalcon.agents.evaluation import evaluate_policy, success_rate

    model = Path(args.model)
    if not model.exists():
        raise UsageError(f"no model file {str(model)!r}")
    try:
        agent = agents.load_agent(model)
    except (ValueError, OSError) as e:
        raise UsageError(f"{model}: cannot load the model: {e}") from None
    env_id, kwargs, seed = _env_spec_of(agent, model, args)
    env = _make_env(env_id, kwargs)
    with contextlib.ExitStack() as stack:
        stack.callback(env.close)
        if (
            env.observation_space != agent.observation_space
            or getattr(env.action_space, "n", None) != agent.n_actions
        ):
            raise UsageError(
                f"{model} was trained on observations {agent.observation_space} and "
                f"{agent.n_actions} actions; {env_id} gives {env.observation_space} and "
                f"{env.action_space}"
            )
        cap = _play_step_cap(env, args)
        try:
            returns, lengths, successes = evaluate_policy(
                agent,
                env,
                n_eval_episodes=args.episodes,
                deterministic=not args.stochastic,
                seed=seed,
                return_episode_rewards=True,
                max_episode_steps=cap,
            )
        except ValueError as e:
            raise UsageError(str(e)) from None
    n = len(returns)
    mean = sum(returns) / n
    std = math.sqrt(sum((r - mean) ** 2 for r in returns) / n)
    policy = "exploring" if args.stochastic else "greedy"
    print(
        f"{model.name} on {env_id}, {n} episodes ({policy}, seeds {seed}..{seed + n - 1}): "
        f"mean return {mean:.3f} +/- {std:.3f}, mean length {sum(lengths) / n:.1f} steps"
    )
    rate = success_rate(successes)
    if not math.isnan(rate):
        print(f"success rate {rate:.1%}; " + _successes_text(successes, env_id))
    else:
        print(_successes_text(successes, env_id))
    return EXIT_OK


def cmd_demo(args) -> int:
    from flfalcon.envs import MINEFIELD_ID

    env = _make_env(MINEFIELD_ID, {"layout": "per_run"})
    agent = _make_agent(args.agent, env, args.seed, {})
    print(f"training {args.agent} on {MINEFIELD_ID} (16 x 16, 10 mines) for {args.trials} trials")
    history = agent.learn(env, args.trials, progress=True, seed=args.seed)
    env.close()
    window = min(100, len(history))
    print(f"success rate over the last {window} trials: {history.success_rate(window):.1%}")
    print(f"code population: {agent.code_population}")
    return EXIT_OK


# -- the parser


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flfalcon",
        description="FL-FALCON, TD-FALCON and Fusion ART (Teng & Tan, WI-IAT 2015): reproduce the "
        "paper's experiments, run your own grids, train and watch agents.",
        epilog="Run `flfalcon COMMAND --help` for a command's options.",
    )
    from flfalcon import __version__

    parser.add_argument("--version", action="version", version=f"flfalcon {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "reproduce",
        help="run one of the paper's experiments (a shipped experiment file)",
        description="Run one of the paper's experiments. `reproduce minefield` runs the shipped "
        "file flfalcon/experiments/presets/minefield.toml (Figs. 3 and 4): 9 systems x 20 runs "
        "x 2,000 trials; `reproduce pursuit` runs pursuit.toml (Figs. 6-8, on v1 of our "
        "reconstruction of the domain): 7 systems x 20 runs x 500 trials; `reproduce "
        "pursuit-v0` runs the same on v0. Outputs under DIR: manifest.json, "
        "runs/<system>/run-<k>.csv, summary.csv, summary.md, figures/*.png. Running the same "
        "command again resumes.",
    )
    from flfalcon.experiments.config import available_experiments

    p.add_argument(
        "experiment",
        metavar="EXPERIMENT",
        help="a shipped experiment: "
        + ", ".join(available_experiments())
        + ", or classic (the suite of Gymnasium environments, docs/classic.md)",
    )
    _add_run_options(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser(
        "run",
        help="run an experiment file of your own (TOML)",
        description="Run the experiment grid of a TOML file, with the same outputs and "
        "resume/refusal rules as `reproduce`. Start from a copy of the shipped minefield.toml "
        "(python -c 'import flfalcon.experiments as e; print(e.experiment_file(\"minefield\"))').",
    )
    p.add_argument("experiment", metavar="EXPERIMENT.toml")
    _add_run_options(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "plot",
        help="redraw an experiment's figures from its stored runs",
        description="Redraw DIR/figures/*.png from DIR/manifest.json and DIR/runs/ alone.",
    )
    p.add_argument("dir", metavar="DIR")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser(
        "summary",
        help="rewrite an experiment's summary from its stored runs",
        description="Rewrite DIR/summary.csv and DIR/summary.md from the stored runs, and print "
        "the markdown.",
    )
    p.add_argument("dir", metavar="DIR")
    p.set_defaults(func=cmd_summary)

    p = sub.add_parser(
        "tune",
        help="tune a system's hyperparameters on an experiment's environment (Optuna)",
        description="Search a system's hyperparameters with Optuna on the environment and "
        "protocol of an experiment file (or a shipped one: minefield, classic/cartpole, ...). "
        "Objective: the mean over the sweep seeds (at least 3, apart from the experiment's "
        "seed) of the area under the greedy-evaluation curve. The study is stored (default "
        "DIR/study.journal) and resumes when the same command runs again. Outputs: "
        "DIR/best.toml, DIR/trials.csv, DIR/importances.csv, DIR/study.md. Needs "
        "flfalcon[tune].",
    )
    p.add_argument("experiment", metavar="EXPERIMENT", help="an experiment file or a shipped name")
    p.add_argument("--system", required=True, metavar="LABEL", help="the system to tune")
    p.add_argument(
        "--space", metavar="FILE", help="a search space (TOML); default: the family's shipped one"
    )
    p.add_argument("--trials", type=_positive_int, default=20, help="finished trials (default 20)")
    p.add_argument(
        "--run-trials", type=_positive_int, help="training trials per run (default: the file's)"
    )
    p.add_argument(
        "--sweep-seeds", metavar="S,S,S", help="default: the file's seed + 1000, 1001, 1002"
    )
    p.add_argument("--sampler", choices=("tpe", "random"), default="tpe")
    p.add_argument("--pruner", choices=("median", "none"), default="median")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="the sampler's seed")
    p.add_argument("--storage", metavar="URL", help="an Optuna storage URL or a journal file")
    p.add_argument("--study-name", metavar="NAME", help="default: <experiment>-<system>")
    p.add_argument("--out", metavar="DIR", help="default results/tune-<experiment>-<system>")
    p.add_argument(
        "--workers", type=_positive_int, default=1, help="processes working on the study"
    )
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser(
        "agents",
        help="list the presets and their switches",
        description="List every preset: its name in the paper, and the switches it sets on top "
        "of the Table I defaults.",
    )
    p.set_defaults(func=cmd_agents)

    p = sub.add_parser(
        "train",
        help="train one agent and save it",
        description="Train a preset on a Gymnasium environment and save the model (.npz, with "
        "the environment id, kwargs and seed, for `flfalcon play`).",
    )
    p.add_argument("env_id", metavar="ENV_ID", help="e.g. flfalcon/Minefield-v0")
    p.add_argument("--agent", required=True, metavar="NAME", help="a preset (flfalcon agents)")
    budget = p.add_mutually_exclusive_group(required=True)
    budget.add_argument("--trials", type=_positive_int, help="training trials")
    budget.add_argument(
        "--total-timesteps",
        type=_positive_int,
        metavar="N",
        help="train for N environment steps instead (the last trial is played to its end)",
    )
    p.add_argument("--save", required=True, metavar="PATH", help="model file, e.g. model.npz")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="agent and environment seed")
    p.add_argument(
        "--env-kwargs",
        action="append",
        metavar="KW",
        help="environment arguments: a JSON object or key=value pairs, e.g. layout=per_run",
    )
    p.add_argument(
        "--param",
        action="append",
        metavar="K=V",
        help="override an agent parameter by name, e.g. --param state_vigilance=0.9",
    )
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    p.add_argument(
        "--csv-log", metavar="FILE", help="write one row of metrics per trial (flfalcon.callbacks)"
    )
    p.add_argument(
        "--tensorboard-log",
        metavar="DIR",
        help="write TensorBoard events here (needs tensorboardX: flfalcon[tensorboard])",
    )
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "play",
        help="watch a trained agent",
        description="Run a saved agent greedily: as text in the terminal (--render ansi) or as "
        "an animated GIF (--render gif). With a per-run layout the first episode is reset with "
        "the training seed, so the agent plays the minefield it learned.",
    )
    p.add_argument("model", metavar="MODEL.npz")
    p.add_argument("--episodes", type=_positive_int, default=3, help="episodes (default 3)")
    p.add_argument("--render", choices=("ansi", "gif"), default="ansi", help="default ansi")
    p.add_argument("--out", metavar="FILE", help="write here (gif default: play.gif)")
    p.add_argument("--env", metavar="ENV_ID", help="environment, if the model does not record it")
    p.add_argument("--env-kwargs", action="append", metavar="KW", help="as for train")
    p.add_argument("--seed", type=_non_negative_int, help="first reset's seed (default: training)")
    p.add_argument(
        "--fps", type=_gif_fps, default=4.0, help="GIF frames per second (default 4, at least 0.01)"
    )
    p.add_argument(
        "--delay", type=_non_negative_float, default=0.0, help="seconds between text frames"
    )
    _add_max_steps(p)
    p.add_argument(
        "--max-model-bytes",
        type=_positive_int,
        metavar="N",
        help="memory the model may take once loaded (default 1000000000, 1 GB)",
    )
    p.set_defaults(func=cmd_play)

    p = sub.add_parser(
        "evaluate",
        help="evaluate a trained agent: mean return and success",
        description="Play a saved agent for --episodes episodes, learning nothing, and print "
        "the mean and standard deviation of the return, the mean length and the success rate "
        "(where the environment says what success is). Episode i resets with seed S + i.",
    )
    p.add_argument("model", metavar="MODEL.npz")
    p.add_argument("--env", metavar="ENV_ID", help="environment (default: the model's own)")
    p.add_argument("--env-kwargs", action="append", metavar="KW", help="as for train")
    p.add_argument("--episodes", type=_positive_int, default=10, help="episodes (default 10)")
    p.add_argument(
        "--seed", type=_non_negative_int, help="first episode's seed (default: training)"
    )
    p.add_argument(
        "--stochastic",
        action="store_true",
        help="play the exploring (epsilon-greedy) policy instead of the greedy one",
    )
    _add_max_steps(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "demo",
        help="train FL-FALCON-PolarizedQ on the minefield for a moment",
        description="Train fl-falcon-polarizedq on Minefield-v0 for 200 trials with a progress "
        "bar; print the success rate over the last 100 trials and the code population.",
    )
    p.add_argument("--trials", type=_positive_int, default=200, help="default 200")
    p.add_argument("--seed", type=_non_negative_int, default=0)
    p.add_argument("--agent", default="fl-falcon-polarizedq", metavar="NAME")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``flfalcon`` command; returns the exit status."""
    import signal

    startup = signal.getsignal(signal.SIGINT)
    if not getattr(startup, "flfalcon_startup", False):
        startup = None
    try:
        status = _main(argv)
    finally:
        if argv is None:
            # The command's own process: its work is done, and the interpreter's shutdown
            # (numba's is slow) would meet a Ctrl-C with the default action, death by SIGINT
            # (exit -2). Nothing is left to interrupt, so the rest of the way ignores it.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        elif startup is not None:  # a Ctrl-C after main() returns, too, ends quietly
            signal.signal(signal.SIGINT, startup)
    if argv is None and "ray" in sys.modules:
        # The command's own process, after a Ray run: Ray is shut down and every file is
        # written, but Ray's threads can crash the interpreter's finalization (a segfault after
        # Ctrl-C, now and then). Nothing is left to finalize, so leave at once.
        import os

        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(status)
    return status


def _main(argv: list[str] | None) -> int:
    import signal

    # flfalcon/__init__.py made Ctrl-C quiet while the package imported; they are done.
    if getattr(signal.getsignal(signal.SIGINT), "flfalcon_startup", False):
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as e:  # --help, --version, usage errors
            return int(e.code or 0) if not isinstance(e.code, str) else EXIT_USAGE

        from flfalcon.experiments.backends import BackendUnavailable, RunFailed
        from flfalcon.experiments.config import ConfigError
        from flfalcon.experiments.runner import ExperimentInterrupted
    except KeyboardInterrupt:  # Ctrl-C while the rest of the package imports
        print("\ninterrupted", file=sys.stderr)
        return EXIT_INTERRUPTED

    try:
        return args.func(args)
    except (UsageError, ConfigError, BackendUnavailable) as e:
        print(f"flfalcon {args.command}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except ExperimentInterrupted as e:
        print(
            f"\ninterrupted: {e.completed} of {e.total} runs are complete and kept; run the same "
            "command again to resume",
            file=sys.stderr,
        )
        return 128 + e.signum if e.signum else EXIT_INTERRUPTED
    except RunFailed as e:
        print(f"flfalcon {args.command}: a run failed: {e}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM / SIGHUP (which carry their number)
        print("\ninterrupted", file=sys.stderr)
        signum = getattr(e, "signum", None)
        return 128 + signum if signum else EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `flfalcon agents | head`: the reader left; not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as e:  # a full disk, a missing folder: one line naming the file
        import errno

        from flfalcon.files import LinkRefused

        if isinstance(e, LinkRefused):  # a link planted in --out: the user's setup, exit 2
            print(f"flfalcon {args.command}: error: {e.filename}: {e.strerror}", file=sys.stderr)
            return EXIT_USAGE

        where = f"{e.filename}: " if e.filename else ""
        reason = (e.strerror or str(e)).lower()
        hint = ""
        if e.errno == errno.ENOSPC and args.command in ("reproduce", "run"):
            hint = "; free some space and run the same command again (complete runs are kept)"
        print(f"flfalcon {args.command}: error: {where}{reason}{hint}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
