"""An experiment grid as a TOML file: the environment, the systems, the protocol, the figures.

``flfalcon reproduce minefield`` is nothing more than the shipped file
``flfalcon/experiments/presets/minefield.toml``; ``flfalcon run FILE.toml`` runs a file of the
user's own. The schema, with the shipped defaults::

    name = "minefield"                      # default output directory: results/<name>
    description = "..."

    [environment]
    id = "flfalcon/Minefield-v0"            # or "my_envs:MyEnv-v0", an env of your own (below)
    kwargs = { layout = "per_run" }         # keyword arguments of gymnasium.make

    [protocol]
    runs = 20
    trials = 2000                           # the budget of every run, in trials; or instead
    # timesteps = 500000                    # a budget in environment steps (exactly one of
                                            # trials and timesteps): a run ends after the
                                            # trial in which its steps reach it, so no trial
                                            # is cut and runs differ in their trials
    window = 100                            # moving window of every curve and summary rate
    seed = 2015                             # experiment seed; every run's seeds derive from it

    [systems.fl-falcon-polarizedq]          # the label: a file/directory name of the user's
    preset = "fl-falcon-polarizedq"         # default: the label
    name = "FL-FALCON-PolarizedQ"           # legend name; default: the preset's paper name
    overrides = { }                         # make_agent keyword arguments, by readable name
    tuned = false                           # true: start from the shipped tuned settings of
                                            # the preset on this environment; or a settings
                                            # file's path (a study's best.toml)

    [[figures]]
    name = "fig3_success_rate"              # figures/<name>.png
    metric = "success"                      # a column of the run CSVs
    ylabel = "Success rate (%)"
    percent = true                          # plot 100 x the value
    title = "..."
    band = "std"                            # shaded band: "std" (+-1 std) or "ci95"
    profile = false                         # also figures/<name>_profile.png: the share of
                                            # runs whose final score is above each threshold

    [summary]
    checkpoints = [100, 500, 1000, 2000]    # windowed success rate at these trials
    thresholds = [0.90, 0.95, 1.00]         # first trial whose window reaches these rates
    bootstrap_resamples = 10000

    [quick]                                 # what --quick changes
    runs = 2
    trials = 300                            # or timesteps = N: --quick's budget, of
                                            # either kind whatever the protocol's

    [evaluation]                            # optional: greedy evaluation during each run
    every = 10                              # trials between evaluations (and the last trial)
    # every_steps = 5000                    # or instead: after the trial in which the
                                            # run's steps first reach each multiple of it
                                            # (and after the last trial); exactly one of
                                            # every and every_steps
    episodes = 10                           # greedy episodes per evaluation, on seeds of
                                            # their own (flfalcon.experiments.greedy)

A step budget (``timesteps``) gives every system the same environment steps, so systems whose
trials differ in length are compared at equal experience; each run then has trials of its own
number. The summary's success rates at ``[summary].checkpoints`` (trials) are taken over the
runs that reach each checkpoint (its ``n`` says how many), the final cells over each run's last
trial (``at = "last"``); the figures draw against environment steps (see
:mod:`flfalcon.experiments.plotting`).

Unknown keys are refused, so a typo never silently falls back to a default.

An environment of your own: write a module that registers it with ``gymnasium.register``
(``my_envs.py``, beside the experiment file or anywhere on the Python path), and name it in the
id as gymnasium does, ``id = "my_envs:MyEnv-v0"``. :func:`load_experiment` puts the experiment
file's folder on ``sys.path`` (the local backend's workers inherit it; Ray's workers need the
module on their own path) and imports the module, so a module that cannot be imported, or that
registers no such id, is reported when the file is read, not in the middle of a run.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "ConfigError",
    "Experiment",
    "FigureSpec",
    "SummarySpec",
    "SystemSpec",
    "available_experiments",
    "config_differences",
    "experiment_file",
    "load_experiment",
    "parse_experiment",
    "paper_name",
]

#: Columns of a run CSV that a figure may plot (the numeric fields of ``TrialRecord``).
PLOTTABLE_METRICS = (
    "eval_return",  # the greedy evaluation's mean return, at each evaluation ([evaluation])
    "success",
    "steps",
    "episode_return",
    "code_population",
    "exploitation_rate",
    "epsilon",
    "reward_vigilance",
)
BANDS = ("std", "ci95")
YSCALES = ("linear", "log")
_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
#: Longest experiment name, system label or figure name: each names a file or a directory, and
#: the temporary files beside them need room within a file system's 255-byte names.
MAX_NAME_LENGTH = 100
#: Most bootstrap resamples a summary may ask for (each takes runs x 8 bytes at once).
MAX_BOOTSTRAP_RESAMPLES = 1_000_000
#: Deepest nesting of tables and arrays in environment arguments and overrides.
MAX_DEPTH = 20
#: Largest experiment file read (the shipped ones are under 3 kB).
MAX_EXPERIMENT_BYTES = 1 << 20

#: The paper's figure names, used when ``flfalcon.agents`` does not provide them.
_PAPER_NAMES = {
    "td-falcon": "TD-FALCON",
    "td-falcon-rva": "TD-FALCON-Reward-Vigilance-Adaptation",
    "fl-falcon-polarizedq": "FL-FALCON-PolarizedQ",
    "fl-falcon-estq": "FL-FALCON-estQ",
    "fl-falcon-certaintyq": "FL-FALCON-CertaintyQ",
    "td-falcon-qpolar-estq-bilearn": "TD-FALCON-QPolar-estQ-BiLearn",
    "td-falcon-qpolar-estq-bireward": "TD-FALCON-QPolar-estQ-BiReward",
    "q-learning": "Q-learning",
    "monte-carlo": "Monte-Carlo-Simulation",
}


class ConfigError(ValueError):
    """An experiment file or a command-line override that cannot be used; the message says why."""


def paper_name(preset: str) -> str:
    """The name a preset has in the paper's figures, e.g. ``"FL-FALCON-PolarizedQ"``."""
    try:
        from flfalcon.agents.presets import paper_name as agents_paper_name

        return agents_paper_name(preset)
    except (ImportError, ValueError):
        return _PAPER_NAMES.get(preset, preset)


@dataclass(frozen=True)
class EvaluationSpec:
    """The ``[evaluation]`` table: every ``every`` trials, or every ``every_steps`` environment
    steps (exactly one of the two), ``episodes`` greedy episodes."""

    every: int | None = None
    episodes: int = 10
    every_steps: int | None = None

    def __post_init__(self) -> None:
        if (self.every is None) == (self.every_steps is None):
            raise ConfigError(
                "evaluation needs exactly one of every (trials) and every_steps (environment "
                f"steps), got {'both' if self.every is not None else 'neither'}"
            )

    def checkpoints(self, trials: int) -> list[int]:
        """The trials after which a run of ``trials`` trials is evaluated, with ``every``:
        multiples of ``every``, and the last."""
        if self.every is None:
            raise ValueError("checkpoints() needs every; with every_steps, run_checkpoints()")
        points = list(range(self.every, trials + 1, self.every))
        if not points or points[-1] != trials:
            points.append(trials)
        return points

    def due(self, trial: int, steps_before: int, steps: int) -> bool:
        """Whether the run is evaluated after trial ``trial`` (1-based), which took its step
        count from ``steps_before`` to ``steps``: with ``every``, when ``trial`` is a multiple of
        it; with ``every_steps``, when the trial reached a multiple of it first (one evaluation
        however many multiples the trial passed). The last trial is evaluated besides."""
        if self.every is not None:
            return trial % self.every == 0
        return steps // self.every_steps > steps_before // self.every_steps

    def run_checkpoints(self, steps: Sequence[int]) -> list[int]:
        """The trials after which a run whose trials took ``steps`` steps each was evaluated:
        those :meth:`due`, and the last."""
        points, total = [], 0
        for trial, n in enumerate(steps, start=1):
            before, total = total, total + int(n)
            if self.due(trial, before, total) or trial == len(steps):
                points.append(trial)
        return points

    def to_dict(self) -> dict[str, int]:
        """The table as the file gives it (only the key of the kind given)."""
        if self.every is not None:
            return {"every": self.every, "episodes": self.episodes}
        return {"every_steps": self.every_steps, "episodes": self.episodes}


@dataclass(frozen=True)
class SystemSpec:
    """One system of the grid: a preset plus overrides, under a label of the user's."""

    label: str
    preset: str
    name: str
    overrides: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FigureSpec:
    """One figure: the moving-window mean of ``metric`` over runs, one line per system."""

    name: str
    metric: str
    ylabel: str
    title: str = ""
    percent: bool = False
    band: str = "std"
    yscale: str = "linear"  # "log" keeps small populations readable beside Q-learning's table
    profile: bool = False  # also draw the final scores' performance profile


@dataclass(frozen=True)
class SummarySpec:
    checkpoints: tuple[int, ...] = (100, 500, 1000, 2000)
    thresholds: tuple[float, ...] = (0.90, 0.95, 1.00)
    bootstrap_resamples: int = 10_000


@dataclass(frozen=True)
class Experiment:
    """A fully resolved experiment: what ``run_experiment`` runs and the manifest records."""

    name: str
    env_id: str
    env_kwargs: dict[str, Any]
    systems: tuple[SystemSpec, ...]
    runs: int
    trials: int | None  # the budget in trials; None under a step budget
    window: int
    seed: int
    figures: tuple[FigureSpec, ...] = ()
    summary: SummarySpec = SummarySpec()
    description: str = ""
    quick: dict[str, int] = field(default_factory=dict)
    evaluation: EvaluationSpec | None = None
    timesteps: int | None = None  # the budget in environment steps; None under a trial budget

    @property
    def budget_text(self) -> str:
        """The budget of a run, e.g. ``"2000 trials"`` or ``"50000 steps"``."""
        return f"{self.trials} trials" if self.timesteps is None else f"{self.timesteps} steps"

    @property
    def last_at(self) -> str:
        """The summary's ``at`` of a run's final cells: the trial budget, or ``"last"`` (each
        run's last trial) under a step budget."""
        return str(self.trials) if self.timesteps is None else "last"

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(s.label for s in self.systems)

    def system(self, label: str) -> SystemSpec:
        for s in self.systems:
            if s.label == label:
                return s
        raise KeyError(label)

    def with_changes(
        self,
        runs: int | None = None,
        trials: int | None = None,
        seed: int | None = None,
        systems: list[str] | None = None,
        quick: bool = False,
        timesteps: int | None = None,
    ) -> Experiment:
        """This experiment with command-line changes: ``--quick`` first, then explicit values.

        A budget given (``trials``, ``timesteps``, or ``[quick]``'s) replaces the file's, of
        either kind: ``--timesteps`` turns a trial file into a step-budget one.
        """
        if trials is not None and timesteps is not None:
            raise ConfigError(
                f"--trials ({trials!r}) and --timesteps ({timesteps!r}) are two budgets; give one"
            )
        exp = self
        if quick:
            exp = replace(exp, runs=int(exp.quick.get("runs", exp.runs)))
            if "trials" in exp.quick:
                exp = replace(exp, trials=int(exp.quick["trials"]), timesteps=None)
            elif "timesteps" in exp.quick:
                exp = replace(exp, trials=None, timesteps=int(exp.quick["timesteps"]))
        if runs is not None:
            exp = replace(exp, runs=_positive_int("--runs", runs))
        if trials is not None:
            exp = replace(exp, trials=_positive_int("--trials", trials), timesteps=None)
        if timesteps is not None:
            exp = replace(exp, trials=None, timesteps=_positive_int("--timesteps", timesteps))
        if seed is not None:
            exp = replace(exp, seed=_seed("--seed", seed))
        if systems is not None:
            unknown = [s for s in systems if s not in exp.labels]
            if unknown:
                raise ConfigError(
                    f"unknown system {', '.join(map(repr, unknown))} in --agents; "
                    f"this experiment has {', '.join(exp.labels)}"
                )
            if not systems:
                raise ConfigError("--agents names no system")
            chosen = dict.fromkeys(systems)  # keep the user's order, drop repeats
            exp = replace(exp, systems=tuple(exp.system(s) for s in chosen))
        return exp

    def fingerprint(self, label: str) -> str:
        """Hash of everything that determines a run's CSV of system ``label``.

        It includes the agent's resolved parameters, defaults and all, so runs stored under
        other defaults (an older flfalcon) never pass for this configuration's.
        """
        s = self.system(label)
        defining = {
            "env_id": self.env_id,
            "env_kwargs": self.env_kwargs,
            "preset": s.preset,
            "overrides": s.overrides,
            "parameters": resolved_parameters(s.preset, s.overrides, self.env_id),
            "seed": self.seed,
        }
        # Each key only when set, so the runs of a trial budget keep their fingerprint.
        if self.timesteps is None:
            defining["trials"] = self.trials
        else:
            defining["timesteps"] = self.timesteps
        if self.evaluation is not None:  # absent otherwise: older runs keep their fingerprint
            defining["evaluation"] = self.evaluation.to_dict()
        return hashlib.sha256(canonical_text(defining).encode()).hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        """The experiment as TOML-shaped plain data (what the manifest stores)."""
        data = {
            "name": self.name,
            "description": self.description,
            "environment": {"id": self.env_id, "kwargs": copy.deepcopy(self.env_kwargs)},
            "protocol": {
                "runs": self.runs,
                **(
                    {"trials": self.trials}
                    if self.timesteps is None
                    else {"timesteps": self.timesteps}
                ),
                "window": self.window,
                "seed": self.seed,
            },
            "systems": {
                s.label: {
                    "preset": s.preset,
                    "name": s.name,
                    "overrides": copy.deepcopy(s.overrides),
                }
                for s in self.systems
            },
            "figures": [asdict(f) for f in self.figures],
            "summary": {
                "checkpoints": list(self.summary.checkpoints),
                "thresholds": list(self.summary.thresholds),
                "bootstrap_resamples": self.summary.bootstrap_resamples,
            },
            "quick": dict(self.quick),
        }
        if self.evaluation is not None:
            data["evaluation"] = self.evaluation.to_dict()
        return data


# -- canonical values: one comparison for the config check and the fingerprint


def _canonical(value: Any) -> Any:
    """``value`` with each number in one form: an integral float as its int (``1.0`` -> ``1``).

    TOML's ``1.0`` and ``1`` give the same agent, so they must neither count as a change nor
    change the fingerprint; ``true`` stays a boolean, distinct from ``1``.
    """
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
        return int(value)
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    return value


def canonical_text(value: Any) -> str:
    """The canonical JSON text of plain data (NaN and infinities as JSON's ``NaN`` tokens)."""
    return json.dumps(_canonical(value), sort_keys=True, separators=(",", ":"))


def _plain(where: str, value: Any, depth: int = 0) -> Any:
    """Refuse what a manifest cannot store and read back: dates, times, deep nesting."""
    if depth > MAX_DEPTH:
        raise ConfigError(f"{where} is nested more than {MAX_DEPTH} levels deep")
    if isinstance(value, dict):
        return {k: _plain(f"{where}.{k}", v, depth + 1) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(f"{where}[{i}]", v, depth + 1) for i, v in enumerate(value)]
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    raise ConfigError(
        f"{where} must be a string, number, boolean, array or table, got "
        f"{type(value).__name__} {value!r}"
    )


# -- parsing


def _where(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _check_keys(table: Any, allowed: set[str], path: str, required: set[str] = frozenset()):
    if not isinstance(table, dict):
        raise ConfigError(f"{path or 'the file'} must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown key {', '.join(_where(path, k) for k in unknown)}; "
            f"expected {', '.join(sorted(allowed))}"
        )
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"missing key {', '.join(_where(path, k) for k in missing)}")


def _positive_int(where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{where} must be a positive integer, got {value!r}")
    return int(value)


def _seed(where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ConfigError(f"{where} must be a non-negative integer, got {value!r}")
    return int(value)


def _string(where: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a string, got {value!r}")
    return value


def _name_length(what: str, name: str) -> None:
    if len(name) > MAX_NAME_LENGTH:
        raise ConfigError(
            f"{what} {name[:20]!r}... is {len(name)} characters long, expected at most "
            f"{MAX_NAME_LENGTH} (it names a file)"
        )


def resolved_parameters(
    preset: str, overrides: dict[str, Any], env_id: str | None = None
) -> dict[str, Any] | None:
    """Every parameter the agent of ``preset`` with ``overrides`` runs with, defaults included.

    On an environment that is not one of the paper's (``env_id``'s entry point is not one of
    flfalcon's paper domains) ``make_agent`` starts a FALCON preset from the generic defaults,
    and so does this. The fields for any environment that keep their default (the paper's
    behaviour) are left out, so that runs stored before those fields existed keep their
    fingerprint. None for a system without parameters (the random policy) or whose preset
    flfalcon's own agents do not know (an adapter's system, which checks its own).
    """
    from flfalcon.agents import presets
    from flfalcon.agents.baselines import QLearningConfig
    from flfalcon.agents.config import GENERAL_FIELDS, FalconConfig

    if preset not in presets.PRESETS:
        return None
    kind = presets.get_preset(preset).kind
    if env_id is not None and not _is_paper_domain_id(env_id):
        # As make_agent does; the reward range it finds on the env is not known here, but the
        # environment's id and arguments are part of the fingerprint anyway.
        if kind == "falcon":
            overrides = {**presets.GENERIC_DEFAULTS, **overrides}
        elif kind == "q-learning":
            overrides = {**presets.GENERIC_Q_LEARNING_DEFAULTS, **overrides}
    try:
        config = presets.preset_config(preset, **overrides)
    except (TypeError, ValueError):  # reported where the experiment is validated
        return None
    if config is None:
        return None
    data = config.to_dict()
    general = {FalconConfig: GENERAL_FIELDS, QLearningConfig: QLearningConfig.general_fields}
    default = type(config)().to_dict()
    for name in general.get(type(config), ()):
        if data[name] == default[name]:
            del data[name]
    return data


def _is_paper_domain_id(env_id: str) -> bool:
    """Whether the registered ``env_id`` is one of the paper's domains.

    The same test as ``agents.presets.is_paper_domain``, on the class the id's entry point names
    (``paper_domain = True``), so that no environment has to be built.
    """
    import gymnasium as gym

    from flfalcon.envs import register_environments

    register_environments()
    try:
        creator = gym.envs.registration.load_env_creator(gym.spec(env_id).entry_point)
    except Exception:  # an unknown id: reported where the experiment is validated
        return False
    return bool(getattr(creator, "paper_domain", False))


def _system(
    label: str, table: Any, env_id: str = "", env_kwargs: dict[str, Any] | None = None
) -> SystemSpec:
    where = f"systems.{label}"
    _name_length("system label", label)
    if not _LABEL.match(label):
        raise ConfigError(
            f"system label {label!r} must start with a letter or digit and hold only letters, "
            "digits, '.', '_' and '-' (it names a directory)"
        )
    _check_keys(table, {"preset", "name", "overrides", "tuned"}, where)
    preset = _string(f"{where}.preset", table.get("preset", label))
    name = _string(f"{where}.name", table.get("name", paper_name(preset)))
    overrides = table.get("overrides", {})
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}.overrides must be a table, got {overrides!r}")
    overrides = _plain(f"{where}.overrides", overrides)
    if "tuned" in table:
        tuned = _tuned_overrides(where, preset, env_id, env_kwargs or {}, table["tuned"])
        overrides = {**tuned, **overrides}
    return SystemSpec(label=label, preset=preset, name=name, overrides=dict(overrides))


def _tuned_overrides(
    where: str, preset: str, env_id: str, env_kwargs: dict[str, Any], value: Any
) -> dict[str, Any]:
    """``tuned = true``: the shipped tuned settings of the preset on the environment;
    ``tuned = "FILE"``: a settings file (a study's best.toml). Overrides win over both."""
    from flfalcon.agents.tuned import read_settings_file, same_env_kwargs, tuned_settings

    try:
        if value is True:
            return dict(tuned_settings(preset, env_id, env_kwargs).overrides)
        if value is False:
            return {}
        if not isinstance(value, str):
            raise ValueError(f"must be true, false or a settings file's path, got {value!r}")
        settings = read_settings_file(value)
    except ValueError as e:
        raise ConfigError(f"{where}.tuned: {e}") from None
    made_for = (settings.tuned.get("preset", preset), settings.tuned.get("env_id", env_id))
    if made_for != (preset, env_id):
        raise ConfigError(
            f"{where}.tuned: {value} holds settings of {made_for[0]} on {made_for[1]}, not of "
            f"{preset} on {env_id}"
        )
    made_on = settings.tuned.get("env_kwargs")
    if not same_env_kwargs(made_on, env_kwargs, env_id):
        raise ConfigError(
            f"{where}.tuned: {value} holds settings tuned with env kwargs {made_on}, not with "
            f"this experiment's {env_kwargs}"
        )
    return _plain(f"{where}.tuned", dict(settings.overrides))


def _figure(i: int, table: Any) -> FigureSpec:
    where = f"figures[{i}]"
    _check_keys(
        table,
        {"name", "metric", "ylabel", "title", "percent", "band", "yscale", "profile"},
        where,
        required={"name", "metric"},
    )
    name = _string(f"{where}.name", table["name"])
    _name_length(f"{where}.name", name)
    if not _LABEL.match(name):
        raise ConfigError(f"{where}.name {name!r} must be a plain file name")
    metric = _string(f"{where}.metric", table["metric"])
    if metric not in PLOTTABLE_METRICS:
        raise ConfigError(
            f"{where}.metric must be one of {', '.join(PLOTTABLE_METRICS)}, got {metric!r}"
        )
    band = _string(f"{where}.band", table.get("band", "std"))
    if band not in BANDS:
        raise ConfigError(f"{where}.band must be one of {', '.join(BANDS)}, got {band!r}")
    percent = table.get("percent", False)
    if not isinstance(percent, bool):
        raise ConfigError(f"{where}.percent must be true or false, got {percent!r}")
    profile = table.get("profile", False)
    if not isinstance(profile, bool):
        raise ConfigError(f"{where}.profile must be true or false, got {profile!r}")
    yscale = _string(f"{where}.yscale", table.get("yscale", "linear"))
    if yscale not in YSCALES:
        raise ConfigError(f"{where}.yscale must be one of {', '.join(YSCALES)}, got {yscale!r}")
    return FigureSpec(
        name=name,
        metric=metric,
        ylabel=_string(f"{where}.ylabel", table.get("ylabel", metric)),
        title=_string(f"{where}.title", table.get("title", "")),
        percent=percent,
        band=band,
        yscale=yscale,
        profile=profile,
    )


def _summary(table: Any) -> SummarySpec:
    _check_keys(table, {"checkpoints", "thresholds", "bootstrap_resamples"}, "summary")
    default = SummarySpec()
    checkpoints = table.get("checkpoints", list(default.checkpoints))
    thresholds = table.get("thresholds", list(default.thresholds))
    if not isinstance(checkpoints, list):
        raise ConfigError(f"summary.checkpoints must be a list, got {checkpoints!r}")
    if not isinstance(thresholds, list):
        raise ConfigError(f"summary.thresholds must be a list, got {thresholds!r}")
    cps = tuple(_positive_int("summary.checkpoints", c) for c in checkpoints)
    ths = []
    for t in thresholds:
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t <= 1:
            raise ConfigError(f"summary.thresholds must hold rates in (0, 1], got {t!r}")
        ths.append(float(t))
    resamples = _positive_int(
        "summary.bootstrap_resamples",
        table.get("bootstrap_resamples", default.bootstrap_resamples),
    )
    if resamples > MAX_BOOTSTRAP_RESAMPLES:
        raise ConfigError(
            f"summary.bootstrap_resamples must be at most {MAX_BOOTSTRAP_RESAMPLES:,}, "
            f"got {resamples:,}"
        )
    return SummarySpec(
        checkpoints=tuple(sorted(set(cps))),
        thresholds=tuple(sorted(set(ths))),
        bootstrap_resamples=resamples,
    )


def _one_of(table: dict[str, Any], where: str, first: str, second: str) -> str:
    """Which of the two keys ``table`` gives; a :class:`ConfigError` naming both if it gives
    neither or both."""
    given = [k for k in (first, second) if k in table]
    if len(given) != 1:
        raise ConfigError(
            f"{where} needs exactly one of {where}.{first} and {where}.{second}, got "
            + ("both" if given else "neither")
        )
    return given[0]


def _evaluation(table: Any) -> EvaluationSpec:
    _check_keys(table, {"every", "every_steps", "episodes"}, "evaluation")
    key = _one_of(table, "evaluation", "every", "every_steps")
    return EvaluationSpec(
        **{key: _positive_int(f"evaluation.{key}", table[key])},
        episodes=_positive_int("evaluation.episodes", table.get("episodes", 10)),
    )


def parse_experiment(data: dict[str, Any], default_name: str = "experiment") -> Experiment:
    """Validate TOML-shaped data into an :class:`Experiment` (raises :class:`ConfigError`)."""
    _check_keys(
        data,
        {
            "name",
            "description",
            "environment",
            "protocol",
            "systems",
            "figures",
            "summary",
            "quick",
            "evaluation",
        },
        "",
        required={"environment", "protocol", "systems"},
    )
    name = _string("name", data.get("name", default_name))
    _name_length("name", name)
    if not _LABEL.match(name):
        raise ConfigError(f"name {name!r} must be a plain file name (it names a directory)")

    env = data["environment"]
    _check_keys(env, {"id", "kwargs"}, "environment", required={"id"})
    env_id = _string("environment.id", env["id"])
    env_kwargs = env.get("kwargs", {})
    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"environment.kwargs must be a table, got {env_kwargs!r}")
    if "render_mode" in env_kwargs:
        raise ConfigError("environment.kwargs.render_mode: experiments run without rendering")
    env_kwargs = _plain("environment.kwargs", env_kwargs)

    protocol = data["protocol"]
    _check_keys(
        protocol, {"runs", "trials", "timesteps", "window", "seed"}, "protocol", required={"runs"}
    )
    runs = _positive_int("protocol.runs", protocol["runs"])
    budget = _one_of(protocol, "protocol", "trials", "timesteps")
    trials = timesteps = None
    if budget == "trials":
        trials = _positive_int("protocol.trials", protocol["trials"])
    else:
        timesteps = _positive_int("protocol.timesteps", protocol["timesteps"])
    window = _positive_int("protocol.window", protocol.get("window", 100))
    seed = _seed("protocol.seed", protocol.get("seed", 0))

    systems_table = data["systems"]
    if not isinstance(systems_table, dict) or not systems_table:
        raise ConfigError("systems must hold at least one [systems.<label>] table")
    systems = tuple(
        _system(label, table, env_id, env_kwargs) for label, table in systems_table.items()
    )

    figures_list = data.get("figures", [])
    if not isinstance(figures_list, list):
        raise ConfigError("figures must be an array of tables ([[figures]])")
    figures = tuple(_figure(i, f) for i, f in enumerate(figures_list))
    if len({f.name for f in figures}) != len(figures):
        raise ConfigError("figures: two figures have the same name")

    evaluation = _evaluation(data["evaluation"]) if "evaluation" in data else None
    if evaluation is None:
        for i, f in enumerate(figures):
            if f.metric == "eval_return":
                raise ConfigError(
                    f"figures[{i}].metric 'eval_return' needs an [evaluation] table "
                    "(e.g. every = 10, episodes = 10)"
                )

    quick = data.get("quick", {})
    _check_keys(quick, {"runs", "trials", "timesteps"}, "quick")
    if "trials" in quick and "timesteps" in quick:
        raise ConfigError("quick needs at most one of quick.trials and quick.timesteps, got both")
    quick = {k: _positive_int(f"quick.{k}", v) for k, v in quick.items()}

    return Experiment(
        name=name,
        description=_string("description", data.get("description", "")),
        env_id=env_id,
        env_kwargs=dict(env_kwargs),
        systems=systems,
        runs=runs,
        trials=trials,
        window=window,
        seed=seed,
        figures=figures,
        summary=_summary(data.get("summary", {})),
        quick=quick,
        evaluation=evaluation,
        timesteps=timesteps,
    )


def _read_experiment_text(path: Path) -> str:
    """The text of an experiment file: a regular file of at most :data:`MAX_EXPERIMENT_BYTES`.

    A device (``/dev/zero``), a FIFO or a folder is refused before it is read, and so is a file
    that is, or grows, larger than the cap, so a read never runs without bound.
    """
    import os
    import stat

    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
        raise ConfigError(f"{path}: {kind}; an experiment file is a TOML file")
    with os.fdopen(fd, "rb") as f:
        data = f.read(MAX_EXPERIMENT_BYTES + 1)
    if len(data) > MAX_EXPERIMENT_BYTES:
        raise ConfigError(
            f"{path}: larger than {MAX_EXPERIMENT_BYTES:,} bytes, the limit for an experiment file"
        )
    return data.decode("utf-8")


def load_experiment(path: str | Path) -> Experiment:
    """Read and validate an experiment file; errors name the file and what is wrong."""
    path = Path(path)
    try:
        data = tomllib.loads(_read_experiment_text(path))
    except FileNotFoundError:
        raise ConfigError(f"no experiment file {str(path)!r}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{path}: not UTF-8 text (TOML must be): {e.reason} at byte {e.start}"
        ) from None
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML: nested too deeply") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from None
    try:
        experiment = parse_experiment(data, default_name=path.stem)
        import_environment_module(experiment.env_id, path.resolve().parent)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    return experiment


def import_environment_module(env_id: str, folder: Path | None = None) -> None:
    """For an id ``"module:Env-v0"``, import the module that registers the environment.

    ``folder`` (the experiment file's) is put first on ``sys.path`` unless it is there already,
    so that a module beside the file is found, by this process and by the workers it spawns.
    Only experiment files, which the user writes, come here: a manifest's or a model file's
    id is never imported. Raises :class:`ConfigError` when the module cannot be imported or
    does not register the id.
    """
    module, _, name = env_id.rpartition(":")
    if not module:
        return
    import importlib

    import gymnasium as gym

    if folder is not None and str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    where = (
        f"the experiment file's folder ({folder}) and the Python path"
        if folder
        else ("the Python path")
    )
    try:
        importlib.import_module(module)
    except ImportError as error:
        raise ConfigError(
            f"environment.id {env_id!r}: cannot import module {module!r} "
            f"({type(error).__name__}: {error}); it is looked for in {where}"
        ) from None
    except Exception as error:  # the user's module itself failed
        raise ConfigError(
            f"environment.id {env_id!r}: importing module {module!r} raised "
            f"{type(error).__name__}: {error}"
        ) from None
    if name not in gym.registry:
        raise ConfigError(
            f"environment.id {env_id!r}: module {module!r} registers no environment {name!r} "
            "(call gymnasium.register(id=..., entry_point=...) in it)"
        )


def available_experiments() -> tuple[str, ...]:
    """Names of the shipped experiment files (``reproduce NAME``)."""
    folder = resources.files("flfalcon.experiments") / "presets"
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def experiment_file(name: str) -> Path:
    """Path of the shipped experiment ``name`` (e.g. ``"minefield"``), to run or to copy."""
    names = available_experiments()
    if name not in names:
        raise ConfigError(f"unknown experiment {name!r}; shipped: {', '.join(names)}")
    return Path(str(resources.files("flfalcon.experiments") / "presets" / f"{name}.toml"))


# -- comparing an experiment against a manifest

#: Parts of an experiment that only change how results are shown, never the run CSVs.
_PRESENTATION = ("name", "description", "figures", "summary", "quick", "window")


def _result_defining(d: dict[str, Any]) -> dict[str, Any]:
    systems = {
        label: {"preset": s.get("preset"), "overrides": s.get("overrides", {})}
        for label, s in d.get("systems", {}).items()
    }
    protocol = {k: v for k, v in d.get("protocol", {}).items() if k != "window"}
    defining = {"environment": d.get("environment"), "protocol": protocol, "systems": systems}
    if "evaluation" in d:
        defining["evaluation"] = d["evaluation"]
    return defining


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    # An empty table flattens to nothing, so ``overrides = {}`` equals no overrides at all.
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def _show(v: Any) -> str:
    if v is _MISSING:
        return "(absent)"
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    return json.dumps(v)


_MISSING = object()


def config_differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What changed between two ``Experiment.to_dict()`` results, in the parts that define results.

    Each entry reads ``"protocol.trials: 2000 -> 300"``. Systems added or removed, and changed
    environment arguments, presets, overrides, runs, the budget (trials or timesteps) or seed all
    count; the figures, the summary settings, the window and the names do not, as they only
    change how results are shown.
    """
    a, b = _flatten(_result_defining(old)), _flatten(_result_defining(new))
    changes = []
    old_systems = set(old.get("systems", {}))
    new_systems = set(new.get("systems", {}))
    for label in [s for s in new.get("systems", {}) if s not in old_systems]:
        changes.append(f"system added: {label}")
    for label in [s for s in old.get("systems", {}) if s not in new_systems]:
        changes.append(f"system removed: {label}")
    for key in sorted(set(a) | set(b)):
        head = key.split(".")
        if head[0] == "systems" and (head[1] not in old_systems or head[1] not in new_systems):
            continue
        va, vb = a.get(key, _MISSING), b.get(key, _MISSING)
        if va is _MISSING or vb is _MISSING or canonical_text(va) != canonical_text(vb):
            changes.append(f"{key}: {_show(va)} -> {_show(vb)}")
    return changes
