"""Hyperparameter studies on Optuna: ``flfalcon tune`` and :func:`flfalcon.tune`.

A study tunes one system of an experiment file on that file's environment and protocol::

    flfalcon tune cartpole.toml --system td-falcon [--space space.toml] [--trials 40]
                  [--sweep-seeds 101,102,103] [--sampler tpe|random] [--pruner median|none]
                  [--storage URL] [--out DIR] [--workers N] [--backend local|ray]

**The objective** of a trial is the mean, over the sweep seeds (at least 3), of the area under
the greedy-evaluation curve: each sweep seed ``s`` is one run of the system exactly as
``flfalcon run`` makes run 1 of an experiment with ``seed = s`` (the same training and
evaluation seeds), evaluated greedily every ``evaluation.every`` trials
(:mod:`flfalcon.experiments.greedy`); its area is the mean of the evaluations' mean returns.
The sweep seeds must differ from the experiment's seed, whose runs are the reported ones; both
are recorded in the study and in the settings file.

**Pruning.** The seeds train side by side. At every evaluation checkpoint the trial reports the
mean over seeds of the area so far; the median pruner stops a trial whose value there is below
the median of the earlier trials' at the same checkpoint.

**Sampling.** TPE (multivariate, grouped for conditional parameters) or random search, seeded.
The generator is reseeded for every trial from the study's seed and the trial's position, so a
study stopped (Ctrl-C, ``kill -9``) and started again asks exactly the trials a study run
straight through asks: a trial cut short is asked again, with the same parameters, before any
new one.

**Storage** is Optuna's: by default a journal file ``DIR/study.journal``; any database URL
Optuna takes (``sqlite:///study.db``, ``postgresql://...``) may be given, and several
processes or machines can work on one study at once (``--workers``, or the same command
started elsewhere). A study remembers what it was made for (environment, system, space, seeds,
budget); opening it for anything else is refused before anything is written.

**Outputs** in ``DIR``: ``best.toml`` (the best trial's settings, which ``make_agent`` and
experiment files read back), ``trials.csv`` (one row per trial), ``importances.csv`` (Optuna's
fANOVA-free default evaluator; left out, and said so, with too few complete trials) and
``study.md`` (the command, the seeds, the budget and the best trial).
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from flfalcon.experiments.config import ConfigError, Experiment, SystemSpec, canonical_text
from flfalcon.experiments.greedy import EvaluationSpec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "FAMILIES",
    "ParameterSpec",
    "SearchSpace",
    "TuneReport",
    "default_space",
    "load_space",
    "parse_space",
    "read_settings",
    "tune",
]

FAMILIES = ("falcon", "q-learning", "sb3")
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "none")
MIN_SWEEP_SEEDS = 3
#: Evaluation of a study whose experiment file has no [evaluation] table: 10 checkpoints.
DEFAULT_EVAL_POINTS = 10
DEFAULT_EVAL_EPISODES = 5
#: Trials of random sampling before TPE models the results (Optuna's default).
TPE_STARTUP_TRIALS = 10
#: A study stops when this many trials in a row fail (a space the agent cannot take).
MAX_FAILURES_IN_A_ROW = 5
_ABANDONED = "abandoned"
_RERUN_OF = "rerun_of"


# -- search spaces


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter of a search space: a float or int range, or a list of choices."""

    name: str
    kind: str  # "float", "int" or "categorical"
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    choices: tuple = ()
    when: dict[str, Any] = field(default_factory=dict)  # sampled only where these hold

    def suggest(self, trial) -> Any:
        if self.kind == "categorical":
            return trial.suggest_categorical(self.name, list(self.choices))
        if self.kind == "int":
            return trial.suggest_int(self.name, int(self.low), int(self.high), log=self.log)
        return trial.suggest_float(self.name, float(self.low), float(self.high), log=self.log)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        if self.kind == "categorical":
            d["choices"] = list(self.choices)
        else:
            d["low"], d["high"] = self.low, self.high
            if self.log:
                d["log"] = True
        if self.when:
            d["when"] = dict(self.when)
        return d


@dataclass(frozen=True)
class SearchSpace:
    """A family's parameters to tune (or, for ``sb3``, rl-zoo3's sampler of the algorithm)."""

    family: str
    parameters: tuple[ParameterSpec, ...] = ()
    source: str = ""

    def sample(self, trial, n_actions: int = 2, preset: str = "") -> dict[str, Any]:
        """The trial's settings, by parameter name (conditional ones only where they apply)."""
        if self.family == "sb3":
            return _zoo_sample(trial, preset, n_actions)
        values: dict[str, Any] = {}
        for p in self.parameters:
            if all(values.get(k, _MISSING) == v for k, v in p.when.items()):
                values[p.name] = p.suggest(trial)
        return values

    def to_dict(self) -> dict[str, Any]:
        return {"family": self.family, "parameters": {p.name: p.to_dict() for p in self.parameters}}


_MISSING = object()


def _family_of(preset: str) -> str:
    from flfalcon.agents.presets import get_preset

    try:
        kind = get_preset(preset).kind
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if kind not in FAMILIES:
        raise ConfigError(f"preset {preset!r} has nothing to tune (a {kind} system)")
    return kind


def _parameter_names(family: str) -> tuple[str, ...]:
    from flfalcon.agents.baselines import QLearningConfig
    from flfalcon.agents.config import FalconConfig

    return {"falcon": FalconConfig, "q-learning": QLearningConfig}[family].parameter_names()


def _number(where: str, value: Any) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return value


def parse_space(data: dict[str, Any], source: str = "the space") -> SearchSpace:
    """Validate a search space's TOML data (raises :class:`ConfigError` naming the field)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a table")
    unknown = sorted(set(data) - {"family", "parameters", "description"})
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]}; expected family, parameters")
    family = data.get("family")
    if family not in FAMILIES:
        raise ConfigError(f"{source}: family must be one of {', '.join(FAMILIES)}, got {family!r}")
    table = data.get("parameters", {})
    if family == "sb3":
        if table:
            raise ConfigError(
                f"{source}: an sb3 space takes no [parameters]: it samples with rl-zoo3's own "
                "samplers (rl_zoo3.hyperparams_opt)"
            )
        return SearchSpace("sb3", (), source)
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{source}: parameters must hold at least one [parameters.<name>] table")
    names = _parameter_names(family)
    specs = []
    for name, spec in table.items():
        where = f"parameters.{name}"
        if name not in names:
            raise ConfigError(
                f"{source}: unknown parameter {where} for the {family} family; expected any of "
                f"{', '.join(names)}"
            )
        if not isinstance(spec, dict):
            raise ConfigError(f"{source}: {where} must be a table")
        bad = sorted(set(spec) - {"low", "high", "log", "choices", "when"})
        if bad:
            raise ConfigError(
                f"{source}: unknown key {where}.{bad[0]}; expected low, high, log, choices, when"
            )
        when = spec.get("when", {})
        if not isinstance(when, dict) or any(k not in {s.name for s in specs} for k in when):
            raise ConfigError(
                f"{source}: {where}.when must name parameters listed before {name}, got {when!r}"
            )
        if "choices" in spec:
            if "low" in spec or "high" in spec:
                raise ConfigError(f"{source}: {where} has both choices and a range")
            choices = spec["choices"]
            if not isinstance(choices, list) or not choices:
                raise ConfigError(f"{source}: {where}.choices must be a non-empty list")
            specs.append(ParameterSpec(name, "categorical", choices=tuple(choices), when=when))
            continue
        if "low" not in spec or "high" not in spec:
            raise ConfigError(f"{source}: {where} needs low and high, or choices")
        low, high = _number(f"{where}.low", spec["low"]), _number(f"{where}.high", spec["high"])
        if not low < high:
            raise ConfigError(
                f"{source}: {where} is an empty or inverted range: low {low!r} is not below "
                f"high {high!r}"
            )
        log = spec.get("log", False)
        if not isinstance(log, bool):
            raise ConfigError(f"{source}: {where}.log must be true or false, got {log!r}")
        if log and low <= 0:
            raise ConfigError(f"{source}: {where}: a log range needs low > 0, got {low!r}")
        kind = "int" if isinstance(low, int) and isinstance(high, int) else "float"
        specs.append(ParameterSpec(name, kind, low, high, log, when=when))
    return SearchSpace(family, tuple(specs), source)


def _check_values(space: SearchSpace, preset: str) -> None:
    """Refuse a range end or choice the agent's own checks would refuse, before any trial."""
    from flfalcon.agents.presets import preset_config

    for p in space.parameters:
        values = p.choices if p.kind == "categorical" else (p.low, p.high)
        for v in values:
            try:
                preset_config(preset, **{p.name: v})
            except (TypeError, ValueError) as e:
                raise ConfigError(f"{space.source}: parameters.{p.name}: {e}") from None


def load_space(path: str | Path) -> SearchSpace:
    """A search space from a TOML file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"no search space file {str(path)!r}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    return parse_space(data, str(path))


def default_space(family: str) -> SearchSpace:
    """The shipped search space of ``family`` (``presets/spaces/<family>.toml``)."""
    if family not in FAMILIES:
        raise ConfigError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    path = resources.files("flfalcon.experiments") / "presets" / "spaces" / f"{family}.toml"
    return parse_space(tomllib.loads(path.read_text(encoding="utf-8")), f"spaces/{family}.toml")


# -- rl-zoo3's samplers for the SB3 learners

_ZOO_ALGORITHM = {
    "sb3-dqn": "dqn",
    "sb3-qrdqn": "qrdqn",
    "sb3-ppo": "ppo",
    "sb3-maskable-ppo": "ppo",
}


def _zoo_sample(trial, preset: str, n_actions: int) -> dict[str, Any]:
    """rl-zoo3's sampler of the preset's algorithm, as rl-zoo3 calls it, then its converter."""
    try:
        from rl_zoo3 import hyperparams_opt
    except ImportError:
        from flfalcon.install import extra_install_hint

        raise ConfigError(
            f"tuning an sb3 system needs rl-zoo3: {extra_install_hint('sb3')}"
        ) from None
    algo = _ZOO_ALGORITHM[preset]
    args = {"using_her_replay_buffer": False, "her_kwargs": {}}
    if algo == "qrdqn":
        args["sample_qrdqn"] = True
    # The sampler returns converted hyperparameters; the study stores the sampled ones
    # (trial.params), which zoo_settings converts again when the settings are read back.
    hyperparams_opt.HYPERPARAMS_SAMPLER[algo](trial, n_actions, 1, args)
    return dict(trial.params)


def zoo_settings(preset: str, sampled: dict[str, Any], step_horizon: int) -> dict[str, Any]:
    """The SB3 keyword arguments of rl-zoo3's sampled values (its own converter); the
    activation function is passed by name (``policy_kwargs.activation_fn``).

    rl-zoo3 gives DQN's exploration as a fraction of the run's steps; a run here is a number of
    trials, so the fraction is taken of ``step_horizon``, the most steps the run can take
    (trials x the environment's step limit), and passed as ``exploration_steps``.
    """
    from rl_zoo3 import hyperparams_opt

    algo = _ZOO_ALGORITHM[preset]
    converted = hyperparams_opt.HYPERPARAMS_CONVERTER[algo](dict(sampled))
    if "exploration_fraction" in converted:
        fraction = converted.pop("exploration_fraction")
        converted["exploration_steps"] = max(1, round(fraction * step_horizon))
    policy = dict(converted.get("policy_kwargs", {}))
    if "activation_fn" in policy:
        policy["activation_fn"] = policy["activation_fn"].__name__
    if policy:
        converted["policy_kwargs"] = policy
    return converted


# -- the settings file


def settings_text(
    preset: str,
    env_id: str,
    env_kwargs: dict,
    overrides: dict[str, Any],
    header: list[str],
    meta: dict[str, Any],
) -> str:
    """A settings file: comment lines (``header``), ``[tuned]`` (where they came from) and
    ``[overrides]`` (the agent's parameters)."""
    lines = [f"# {h}" if h else "#" for h in header]
    lines += ["", "[tuned]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in {"preset": preset, "env_id": env_id}.items()]
    lines.append(f"env_kwargs = {_toml_value(env_kwargs)}")
    lines += [f"{k} = {_toml_value(v)}" for k, v in meta.items()]
    lines += ["", "[overrides]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in sorted(overrides.items())]
    return "\n".join(lines) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f'"{k}" = {_toml_value(x)}' for k, x in v.items()) + " }"
    raise ConfigError(f"cannot write {v!r} to a settings file")


def read_settings(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(tuned, overrides)`` of a settings file: where they came from, and the parameters."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"no settings file {str(path)!r}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    unknown = sorted(set(data) - {"tuned", "overrides"})
    if unknown or not isinstance(data.get("overrides"), dict):
        raise ConfigError(f"{path}: a settings file holds [tuned] and [overrides] tables")
    return data.get("tuned", {}), dict(data["overrides"])


# -- one trial: the system on each sweep seed, side by side


class _SeedRun:
    """Run 1 of the experiment with seed ``seed``, trained from checkpoint to checkpoint."""

    def __init__(self, experiment: Experiment, system: SystemSpec, overrides, seed: int) -> None:
        import gymnasium as gym

        from flfalcon.envs import register_environments
        from flfalcon.experiments.backends import _driven_env, _make_agent
        from flfalcon.experiments.greedy import evaluation_seed
        from flfalcon.experiments.seeds import run_seeds

        register_environments()
        seeds = run_seeds(seed, 1)
        ev = experiment.evaluation
        self.env = gym.make(experiment.env_id, **experiment.env_kwargs)
        self.eval_env = gym.make(experiment.env_id, **experiment.env_kwargs)
        self.driven, self.eval_driven = _driven_env(self.env), _driven_env(self.eval_env)
        self.agent = _make_agent(system.preset, self.driven, seeds.agent_seed, overrides)
        self.env_seed = seeds.env_seed
        self.eval_seed = evaluation_seed(seed, 1, (seeds.env_seed, seeds.agent_seed), ev.episodes)
        self.episodes = ev.episodes
        self.trials = self.steps = 0
        self.returns: list[float] = []

    def advance_to(self, trial: int) -> None:
        from flfalcon.experiments.greedy import evaluate_greedy

        history = self.agent.learn(
            self.driven, trial - self.trials, seed=self.env_seed if self.trials == 0 else None
        )
        self.trials = trial
        self.steps += sum(int(r.steps) for r in history)
        row = evaluate_greedy(
            self.agent, self.eval_driven, self.episodes, self.eval_seed, trial, self.steps
        )
        self.returns.append(row["mean_return"])

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()


def _objective(setup: _Setup):
    import optuna

    def objective(trial) -> float:
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", os.getpid())
        params = setup.space.sample(trial, setup.n_actions, setup.system.preset)
        overrides = {**setup.system.overrides, **params}
        if setup.space.family == "sb3":
            settings = zoo_settings(setup.system.preset, params, setup.step_horizon)
            overrides = {**setup.system.overrides, **settings}
        runs = [_SeedRun(setup.experiment, setup.system, overrides, s) for s in setup.sweep_seeds]
        try:
            value = math.nan
            for point in setup.checkpoints:
                for r in runs:
                    r.advance_to(point)
                areas = [sum(r.returns) / len(r.returns) for r in runs]
                value = sum(areas) / len(areas)
                trial.report(value, point)
                if setup.prune and trial.should_prune():
                    trial.set_user_attr("seed_areas", areas)
                    raise optuna.TrialPruned(f"pruned at trial {point}")
            trial.set_user_attr("seed_areas", areas)
            trial.set_user_attr("seed_final_returns", [r.returns[-1] for r in runs])
            trial.set_user_attr("seed_steps", [r.steps for r in runs])
            trial.set_user_attr(
                "final_code_population",
                [float(getattr(r.agent, "code_population", math.nan)) for r in runs],
            )
            return value
        finally:
            for r in runs:
                r.close()

    return objective


# -- the study


@dataclass
class _Setup:
    experiment: Experiment
    system: SystemSpec
    space: SearchSpace
    sweep_seeds: tuple[int, ...]
    checkpoints: list[int]
    n_actions: int
    step_horizon: int  # the most environment steps one run can take
    prune: bool
    sampler: str
    pruner: str
    seed: int
    storage: str
    study_name: str
    out: Path
    command: str = ""

    def identity(self) -> dict[str, Any]:
        """What a study is made for: reopening it for anything else is refused."""
        e = self.experiment
        return {
            "env_id": e.env_id,
            "env_kwargs": e.env_kwargs,
            "preset": self.system.preset,
            "base_overrides": self.system.overrides,
            "family": self.space.family,
            "space": self.space.to_dict(),
            "sweep_seeds": list(self.sweep_seeds),
            "report_seed": e.seed,
            "trials": e.trials,
            "evaluation": {"every": e.evaluation.every, "episodes": e.evaluation.episodes},
            "sampler": self.sampler,
            "pruner": self.pruner,
            "seed": self.seed,
        }


class _IndexedSeeding:
    """Reseeds a sampler before each trial from the study seed and the trial's position among
    the trials that were not abandoned, so a resumed study asks what a straight one asks."""

    def _reseed(self, study, trial) -> None:
        import numpy as np

        position = sum(
            1
            for t in study.get_trials(deepcopy=False)
            if t.number < trial.number and not t.user_attrs.get(_ABANDONED)
        )
        state = np.random.SeedSequence([self._flfalcon_seed, position]).generate_state(1)[0]
        for rng in self._flfalcon_rngs():
            rng.rng.seed(int(state))


def _make_sampler(name: str, seed: int, n_params_hint: int):
    import optuna

    if name == "random":

        class Random(_IndexedSeeding, optuna.samplers.RandomSampler):
            def _flfalcon_rngs(self):
                return [self._rng]

            def before_trial(self, study, trial):
                self._reseed(study, trial)
                super().before_trial(study, trial)

        sampler = Random(seed=seed)
    else:

        class TPE(_IndexedSeeding, optuna.samplers.TPESampler):
            def _flfalcon_rngs(self):
                return [self._rng, self._random_sampler._rng]

            def before_trial(self, study, trial):
                self._reseed(study, trial)
                super().before_trial(study, trial)

        with _quiet_experimental():
            sampler = TPE(
                seed=seed,
                multivariate=True,
                group=True,
                constant_liar=True,
                n_startup_trials=TPE_STARTUP_TRIALS,
            )
    sampler._flfalcon_seed = int(seed)
    return sampler


@contextlib.contextmanager
def _quiet_experimental():
    import warnings

    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        yield


def _make_pruner(name: str):
    import optuna

    if name == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=0)


def _open_storage(storage: str, out: Path | None = None):
    """An Optuna storage from a URL, or a journal file from a path; one line if it cannot.

    A journal file inside the output directory ``out`` (the default) is refused if it, or a
    folder between ``out`` and it, is a symbolic link: nothing is written through a link.
    """
    import optuna

    from flfalcon.files import check_no_link

    if "://" not in storage and out is not None:
        # Absolute, not resolved: resolving would follow the very link being looked for.
        path, root = Path(os.path.abspath(storage)), Path(os.path.abspath(out))
        if path.is_relative_to(root):
            check_no_link(root, path)
    try:
        if "://" in storage:
            return optuna.storages.RDBStorage(storage)
        path = Path(storage)
        path.parent.mkdir(parents=True, exist_ok=True)
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        return JournalStorage(JournalFileBackend(str(path)))
    except Exception as e:  # Optuna and SQLAlchemy raise many kinds
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"cannot open the study storage {storage!r}: {reason}") from None


def _load_or_create(setup: _Setup):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = _open_storage(setup.storage, setup.out)
    identity = setup.identity()
    sampler = _make_sampler(setup.sampler, setup.seed, len(setup.space.parameters))
    pruner = _make_pruner(setup.pruner)
    names = optuna.get_all_study_names(storage)
    if setup.study_name in names:
        study = optuna.load_study(
            study_name=setup.study_name, storage=storage, sampler=sampler, pruner=pruner
        )
        stored = study.user_attrs.get("flfalcon")
        if stored is None:
            raise ConfigError(
                f"study {setup.study_name!r} in {setup.storage} was not made by flfalcon tune; "
                "choose another --study-name"
            )
        if canonical_text(stored) != canonical_text(identity):
            changed = [
                k for k in identity if canonical_text(stored.get(k)) != canonical_text(identity[k])
            ]
            first = changed[0]
            raise ConfigError(
                f"study {setup.study_name!r} in {setup.storage} was made for {first} = "
                f"{canonical_text(stored.get(first))}, not {canonical_text(identity[first])}; "
                "choose another --study-name or --out (the study is left as it is)"
            )
        return study
    study = optuna.create_study(
        study_name=setup.study_name,
        storage=storage,
        sampler=sampler,
        pruner=pruner,
        direction="maximize",
    )
    study.set_user_attr("flfalcon", identity)
    study.set_user_attr("objective", OBJECTIVE_TEXT)
    return study


OBJECTIVE_TEXT = (
    "mean over the sweep seeds of the area under the greedy-evaluation curve (the mean of the "
    "evaluations' mean returns)"
)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _recover(study) -> list[int]:
    """Trials left running by a process of this machine that is gone (``kill -9``), and trials
    cut short by Ctrl-C: marked abandoned (and failed), and asked again with the same
    parameters before any new trial. Returns their numbers."""
    from optuna.trial import TrialState

    storage = study._storage
    host = socket.gethostname()
    trials = study.get_trials(deepcopy=False)
    rerun = {t.user_attrs.get(_RERUN_OF) for t in trials}
    recovered = []
    for t in trials:
        if t.state == TrialState.RUNNING:
            pid = t.user_attrs.get("pid")
            if t.user_attrs.get("host", host) != host or (pid is not None and _pid_alive(pid)):
                continue  # another machine's, or a live process's
            storage.set_trial_user_attr(t._trial_id, _ABANDONED, True)
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        elif not (t.state == TrialState.FAIL and t.user_attrs.get(_ABANDONED)):
            continue
        if t.number not in rerun:
            study.enqueue_trial(t.params, user_attrs={_RERUN_OF: t.number})
            recovered.append(t.number)
    return recovered


def _finished(study) -> int:
    from optuna.trial import TrialState

    done = (TrialState.COMPLETE, TrialState.PRUNED)
    return sum(1 for t in study.get_trials(deepcopy=False) if t.state in done)


def _work(setup: _Setup, n_trials: int, on_trial: Callable[[Any], None] | None = None) -> None:
    """Ask and run trials until the study has ``n_trials`` complete or pruned ones."""
    import optuna
    from optuna.trial import TrialState

    study = _load_or_create(setup)
    objective = _objective(setup)
    failures, last_error = 0, ""
    while _finished(study) < n_trials:
        if failures >= MAX_FAILURES_IN_A_ROW:
            from flfalcon.experiments.backends import RunFailed

            raise RunFailed(
                f"{failures} trials in a row failed; the last: {last_error} (see trials.csv)"
            )
        trial = study.ask()
        try:
            value = objective(trial)
        except optuna.TrialPruned:
            study.tell(trial, state=TrialState.PRUNED)
        except KeyboardInterrupt:
            with contextlib.suppress(Exception):
                study._storage.set_trial_user_attr(trial._trial_id, _ABANDONED, True)
                study.tell(trial, state=TrialState.FAIL)
            raise
        except Exception as e:  # a bad combination of settings: recorded, and go on
            last_error = str(e).splitlines()[0][:300] if str(e) else type(e).__name__
            study._storage.set_trial_user_attr(trial._trial_id, "error", str(e)[:500])
            study.tell(trial, state=TrialState.FAIL)
            failures += 1
            continue
        else:
            study.tell(trial, value)
        failures = 0
        if on_trial is not None:
            on_trial(study)


def _worker_main(setup: _Setup, n_trials: int) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver stops us
    _work(setup, n_trials)


@dataclass
class TuneReport:
    out: Path
    study_name: str
    storage: str
    best_value: float | None
    best_params: dict[str, Any]
    n_complete: int
    n_pruned: int
    n_failed: int
    settings: Path | None
    trials_csv: Path
    importances: Path | None
    summary: Path
    recovered: list[int] = field(default_factory=list)
    #: Every complete trial scored the same: ``settings`` is the first one's, no better.
    tied: bool = False


def tune(
    experiment: Experiment | str | Path,
    system: str,
    space: SearchSpace | str | Path | None = None,
    out: str | Path | None = None,
    n_trials: int = 20,
    sweep_seeds: tuple[int, ...] | list[int] | None = None,
    sampler: str = "tpe",
    pruner: str = "median",
    seed: int = 0,
    storage: str | None = None,
    study_name: str | None = None,
    workers: int = 1,
    backend: str = "local",
    trials: int | None = None,
    progress: bool = True,
    command: str = "",
) -> TuneReport:
    """Tune ``system`` of ``experiment`` (an :class:`Experiment` or a TOML path); see the
    module docstring. Returns where everything was written and the best trial."""
    from flfalcon.experiments.config import load_experiment

    if not isinstance(experiment, Experiment):
        experiment = load_experiment(experiment)
    if trials is not None:
        experiment = experiment.with_changes(trials=trials)
    setup = _prepare(
        experiment, system, space, out, sweep_seeds, sampler, pruner, seed, storage, study_name
    )
    setup.command = command
    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ConfigError(f"n_trials must be a positive integer, got {n_trials!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    if backend not in ("local", "ray"):
        raise ConfigError(f"backend must be local or ray, got {backend!r}")
    study = _load_or_create(setup)  # refuses a study made for something else, writing nothing
    setup.out.mkdir(parents=True, exist_ok=True)
    recovered = _recover(study)
    bar = _Bar(n_trials, setup.study_name, progress, _finished(study))
    try:
        if workers == 1:
            _work(setup, n_trials, bar.update)
        elif backend == "ray":
            _run_on_ray(setup, n_trials, workers, bar)
        else:
            _run_on_pool(setup, n_trials, workers, bar)
    finally:
        bar.close()
        report = write_outputs(setup, study)
    report.recovered = recovered
    return report


def _prepare(experiment, system, space, out, sweep_seeds, sampler, pruner, seed, storage, name):
    import gymnasium as gym

    from flfalcon.envs import register_environments

    register_environments()
    if experiment.timesteps is not None:
        raise ConfigError(
            f"protocol.timesteps: a study trains by trials, got a budget of {experiment.timesteps} "
            "steps; give the file protocol.trials, or pass --run-trials"
        )
    if experiment.evaluation is not None and experiment.evaluation.every is None:
        raise ConfigError(
            "evaluation.every_steps: a study evaluates every evaluation.every trials, got "
            f"every_steps = {experiment.evaluation.every_steps}; give evaluation.every instead"
        )
    if system not in experiment.labels:
        raise ConfigError(
            f"unknown system {system!r}; this experiment has {', '.join(experiment.labels)}"
        )
    spec = experiment.system(system)
    family = _family_of(spec.preset)
    if space is None:
        space = default_space(family)
    elif not isinstance(space, SearchSpace):
        space = load_space(space)
    if space.family != family:
        raise ConfigError(
            f"{space.source}: the space is for the {space.family} family, but system {system!r} "
            f"(preset {spec.preset!r}) is a {family} system"
        )
    if family != "sb3":
        _check_values(space, spec.preset)
    if sweep_seeds is None:
        sweep_seeds = tuple(experiment.seed + 1000 + i for i in range(MIN_SWEEP_SEEDS))
    sweep_seeds = tuple(sweep_seeds)
    if len(sweep_seeds) < MIN_SWEEP_SEEDS or len(set(sweep_seeds)) != len(sweep_seeds):
        raise ConfigError(
            f"sweep_seeds must be at least {MIN_SWEEP_SEEDS} distinct seeds, "
            f"got {list(sweep_seeds)}"
        )
    if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in sweep_seeds):
        raise ConfigError(f"sweep_seeds must be non-negative integers, got {list(sweep_seeds)}")
    if experiment.seed in sweep_seeds:
        raise ConfigError(
            f"sweep_seeds {list(sweep_seeds)} hold the experiment's seed {experiment.seed}, "
            "whose runs are the reported ones; choose sweep seeds apart from it"
        )
    if sampler not in SAMPLERS:
        raise ConfigError(f"sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
    if pruner not in PRUNERS:
        raise ConfigError(f"pruner must be one of {', '.join(PRUNERS)}, got {pruner!r}")
    if experiment.evaluation is None:
        every = max(1, experiment.trials // DEFAULT_EVAL_POINTS)
        experiment = _with_evaluation(experiment, EvaluationSpec(every, DEFAULT_EVAL_EPISODES))
    env = gym.make(experiment.env_id, **experiment.env_kwargs)
    try:
        n_actions = int(getattr(env.action_space, "n", 2))
        limit = getattr(env.spec, "max_episode_steps", None) if env.spec else None
    finally:
        env.close()
    from flfalcon.agents.base import DEFAULT_MAX_TRIAL_STEPS

    step_horizon = experiment.trials * int(limit or DEFAULT_MAX_TRIAL_STEPS)
    out = Path(out) if out is not None else Path("results") / f"tune-{experiment.name}-{system}"
    return _Setup(
        experiment=experiment,
        system=spec,
        space=space,
        sweep_seeds=sweep_seeds,
        checkpoints=experiment.evaluation.checkpoints(experiment.trials),
        n_actions=n_actions,
        step_horizon=step_horizon,
        prune=pruner != "none",
        sampler=sampler,
        pruner=pruner,
        seed=int(seed),
        storage=storage or str(out / "study.journal"),
        study_name=name or f"{experiment.name}-{system}",
        out=out,
    )


def _with_evaluation(experiment: Experiment, spec: EvaluationSpec) -> Experiment:
    from dataclasses import replace

    return replace(experiment, evaluation=spec)


# -- parallel workers


def _run_on_pool(setup: _Setup, n_trials: int, workers: int, bar: _Bar) -> None:
    import multiprocessing as mp

    context = mp.get_context("spawn")
    processes = [
        context.Process(target=_worker_main, args=(setup, n_trials), daemon=True)
        for _ in range(workers)
    ]
    for p in processes:
        p.start()
    study = _load_or_create(setup)
    try:
        while any(p.is_alive() for p in processes):
            time.sleep(1.0)
            bar.update(study)
    finally:
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=10)
        failed = [p.exitcode for p in processes if p.exitcode not in (0, None, -15)]
    bar.update(study)
    if failed:
        from flfalcon.experiments.backends import RunFailed

        raise RunFailed(f"{len(failed)} study worker(s) exited with status {failed}")


def _run_on_ray(setup: _Setup, n_trials: int, workers: int, bar: _Bar) -> None:
    from flfalcon.experiments.backends import _import_ray

    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(_work)
        refs = [remote.remote(setup, n_trials) for _ in range(workers)]
        study = _load_or_create(setup)
        pending = list(refs)
        while pending:
            _, pending = ray.wait(pending, timeout=1.0)
            bar.update(study)
        ray.get(refs)
    finally:
        if started:
            ray.shutdown()


class _Bar:
    def __init__(self, total: int, name: str, enabled: bool, done: int) -> None:
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=min(done, total), unit="trial", desc=name)

    def update(self, study) -> None:
        if self.bar is None:
            return
        self.bar.update(max(0, min(_finished(study), self.bar.total) - self.bar.n))
        with contextlib.suppress(ValueError):
            self.bar.set_postfix_str(f"best {study.best_value:.4g}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# -- outputs


def _trials_csv(study) -> str:
    trials = study.get_trials(deepcopy=False)
    names = sorted({k for t in trials for k in t.params})
    attrs = ["seed_areas", "seed_final_returns", "seed_steps", "final_code_population"]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(
        ["number", "state", "value", "last_checkpoint", "seconds", *names, *attrs, _RERUN_OF]
    )
    for t in trials:
        seconds = (
            (t.datetime_complete - t.datetime_start).total_seconds()
            if t.datetime_complete and t.datetime_start
            else ""
        )
        writer.writerow(
            [
                t.number,
                t.state.name,
                "" if t.value is None else repr(float(t.value)),
                max(t.intermediate_values, default=""),
                seconds if seconds == "" else f"{seconds:.1f}",
                *[_csv_value(t.params.get(n, "")) for n in names],
                *[" ".join(map(_csv_value, t.user_attrs.get(a, []))) for a in attrs],
                t.user_attrs.get(_RERUN_OF, ""),
            ]
        )
    return buffer.getvalue()


def _csv_value(v: Any) -> str:
    return repr(float(v)) if isinstance(v, float) else str(v)


def _importances(study) -> tuple[str | None, str]:
    """Optuna's parameter importances as CSV text, or None and why not."""
    import optuna
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if len(complete) < 3:
        return None, f"{len(complete)} complete trial(s): too few for importances"
    if _tied(study):  # Optuna would spread the importance evenly: a number that means nothing
        return None, "not computed: every complete trial has the same objective"
    try:
        with _quiet_experimental():
            values = optuna.importance.get_param_importances(study)
    except Exception as e:  # e.g. every trial has the same value
        return None, f"importances not computed: {str(e).splitlines()[0] if str(e) else e}"
    text = "parameter,importance\n" + "".join(f"{k},{v!r}\n" for k, v in values.items())
    return text, f"{len(complete)} complete trials"


def _tied(study) -> bool:
    """Whether two or more trials completed and all scored the same: the objective then tells
    none of the settings apart (MountainCar where no run ever reaches the flag)."""
    from optuna.trial import TrialState

    values = [t.value for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    return len(values) >= 2 and len(set(values)) == 1


def _best(study):
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if not complete:
        return None
    return max(complete, key=lambda t: (t.value, -t.number))


def write_outputs(setup: _Setup, study) -> TuneReport:
    """Write ``trials.csv``, ``importances.csv``, ``best.toml`` and ``study.md``."""
    from optuna.trial import TrialState

    from flfalcon.experiments.storage import atomic_write

    out = setup.out
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "trials.csv", _trials_csv(study), inside=out)
    importances, why = _importances(study)
    if importances is not None:
        atomic_write(out / "importances.csv", importances, inside=out)
    else:  # an earlier write's importances no longer hold (unlink removes a link, not its target)
        (out / "importances.csv").unlink(missing_ok=True)
    states = [t.state for t in study.get_trials(deepcopy=False)]
    counts = {s: states.count(s) for s in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)}
    best = _best(study)
    settings = None
    e = setup.experiment
    header = settings_header(setup, study, best)
    if best is not None:
        meta = {
            "family": setup.space.family,
            "study": setup.study_name,
            "value": float(best.value),
            "trial": best.number,
            "sweep_seeds": list(setup.sweep_seeds),
            "report_seed": e.seed,
            "trials": e.trials,
            "evaluation_every": e.evaluation.every,
            "evaluation_episodes": e.evaluation.episodes,
            "study_trials": counts[TrialState.COMPLETE] + counts[TrialState.PRUNED],
        }
        params = {**setup.system.overrides, **best.params}
        if setup.space.family == "sb3":  # rl-zoo3's sampled values, converted as it does
            meta["sampled"] = canonical_text(best.params)
            settings = zoo_settings(setup.system.preset, best.params, setup.step_horizon)
            params = {**setup.system.overrides, **settings}
        settings = out / "best.toml"
        atomic_write(
            settings,
            settings_text(
                e.system(setup.system.label).preset, e.env_id, e.env_kwargs, params, header, meta
            ),
            inside=out,
        )
    lines = [f"# Study {setup.study_name}", ""] + [h for h in header] + [""]
    lines.append(
        f"Trials: {counts[TrialState.COMPLETE]} complete, {counts[TrialState.PRUNED]} pruned, "
        f"{counts[TrialState.FAIL]} failed. Importances: {why}."
    )
    tied = _tied(study)
    if tied:
        lines += [
            "",
            f"**Every complete trial scored {best.value:.6g}**: the objective tells none of "
            f"these settings apart, so best.toml holds the first trial's, trial {best.number}'s, "
            "which are no better than any other's. A longer run, another objective or another "
            "space may tell them apart.",
        ]
    if best is not None:
        lines += ["", f"Best trial {best.number}: {best.value:.6g}", ""]
        lines += [f"- `{k}` = {v!r}" for k, v in sorted(best.params.items())]
    if importances is not None:
        lines += ["", "| parameter | importance |", "|---|---:|"]
        for line in importances.splitlines()[1:]:
            k, v = line.split(",")
            lines.append(f"| {k} | {float(v):.3f} |")
    atomic_write(out / "study.md", "\n".join(lines) + "\n", inside=out)
    return TuneReport(
        out=out,
        study_name=setup.study_name,
        storage=setup.storage,
        best_value=None if best is None else float(best.value),
        best_params={} if best is None else dict(best.params),
        n_complete=counts[TrialState.COMPLETE],
        n_pruned=counts[TrialState.PRUNED],
        n_failed=counts[TrialState.FAIL],
        settings=settings,
        tied=tied,
        trials_csv=out / "trials.csv",
        importances=out / "importances.csv" if importances is not None else None,
        summary=out / "study.md",
    )


def settings_header(setup: _Setup, study, best) -> list[str]:
    e = setup.experiment
    ev = e.evaluation
    n = _finished(study)
    return [
        f"Tuned settings of {setup.system.preset} on {e.env_id}"
        + (f" {canonical_text(e.env_kwargs)}" if e.env_kwargs else ""),
        f"Study: {setup.command or '(flfalcon.tune)'}",
        f"Study {setup.study_name!r}: {n} finished trials ({setup.sampler} sampler, seed "
        f"{setup.seed}; {setup.pruner} pruner)",
        f"Budget per trial: {len(setup.sweep_seeds)} sweep seeds x {e.trials} training trials; "
        f"greedy evaluation every {ev.every} trials, {ev.episodes} episodes",
        f"Sweep seeds: {list(setup.sweep_seeds)}; report seed: {e.seed} (disjoint)",
        f"Objective: {OBJECTIVE_TEXT}",
        "" if best is None else f"Best: trial {best.number}, objective {best.value:.6g}",
    ]
