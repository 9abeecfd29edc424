"""Tuned settings: one file per environment and system, as ``flfalcon tune`` writes them.

The shipped ones live in ``flfalcon/experiments/presets/tuned/<env>/<system>.toml`` (``<env>``
is the Gymnasium id with ``/`` written ``-``, e.g. ``CartPole-v1``,
``flfalcon-Minefield-v0``). Each starts with comment lines giving the study's command, its
seeds and its budget, then holds ``[tuned]`` (where the settings came from) and
``[overrides]`` (the agent's parameters, by the names ``make_agent`` takes). Settings for
the same id with other env kwargs (FrozenLake's 8x8 map) are a variant,
``<env>/<system>@<variant>.toml``; the one whose ``env_kwargs`` match the env's is used.
``make_agent(preset, env, tuned=True)`` applies the file of ``env``'s id; a settings file of
one's own (``best.toml`` of a study) is read by :func:`read_settings_file`.
"""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "TunedSettings",
    "read_settings_file",
    "same_env_kwargs",
    "tuned_environments",
    "tuned_settings",
]


class TunedSettings:
    """The parameters of one settings file, and where they came from."""

    def __init__(self, path: Path, tuned: dict[str, Any], overrides: dict[str, Any]) -> None:
        self.path = path
        self.tuned = tuned
        self.overrides = overrides

    def describe(self) -> str:
        """One line: the file, and the study behind it."""
        t = self.tuned
        seeds = t.get("sweep_seeds")
        return (
            f"tuned settings of {t.get('preset')} on {t.get('env_id')} from {self.path}"
            + (f" (study {t['study']!r}" if t.get("study") else " (")
            + (f", {t['study_trials']} trials" if t.get("study_trials") else "")
            + (f", sweep seeds {seeds}" if seeds else "")
            + ")"
        )


def _folder() -> Path:
    # A data folder, read by path: the agents layer imports nothing of flfalcon.experiments.
    return Path(str(resources.files("flfalcon"))) / "experiments" / "presets" / "tuned"


def env_folder_name(env_id: str) -> str:
    return env_id.replace("/", "-")


def read_settings_file(path: str | Path) -> TunedSettings:
    """A settings file's ``[tuned]`` and ``[overrides]``; a one-line ``ValueError`` if it is
    not one."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"no settings file {str(path)!r}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    if set(data) - {"tuned", "overrides"} or not isinstance(data.get("overrides"), dict):
        raise ValueError(f"{path}: a settings file holds a [tuned] and an [overrides] table")
    tuned = data.get("tuned", {})
    if not isinstance(tuned, dict):
        raise ValueError(f"{path}: [tuned] must be a table")
    return TunedSettings(path, tuned, dict(data["overrides"]))


def _settings_files(env_dir: Path, preset: str) -> list[Path]:
    """``<preset>.toml`` and its variants for other env kwargs, ``<preset>@<variant>.toml``."""
    return sorted(
        p
        for p in env_dir.iterdir()
        if p.is_file() and p.stem.split("@")[0] == preset and p.suffix == ".toml"
    )


def _constructor_defaults(env_id: str) -> dict[str, Any]:
    """The keyword defaults of the env's constructor, under the registered kwargs: what
    ``gymnasium.make(env_id)`` builds when a kwarg is not given."""
    import inspect

    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    try:
        spec = gym.spec(env_id)
        creator = spec.entry_point
        creator = load_env_creator(creator) if isinstance(creator, str) else creator
        signature = inspect.signature(creator)
    except Exception:  # an id gymnasium cannot resolve: compare the kwargs as given
        return {}
    defaults = {k: p.default for k, p in signature.parameters.items() if p.default is not p.empty}
    return {**defaults, **(spec.kwargs or {})}


def _describe_kwargs(kwargs: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in sorted(kwargs.items())) or "no kwargs"


def same_env_kwargs(made_on: dict[str, Any] | None, kwargs: dict[str, Any], env_id: str) -> bool:
    """Whether settings tuned with env kwargs ``made_on`` are for an env made with ``kwargs``.

    A kwarg given on one side only counts at the constructor's default, so settings tuned on
    ``FrozenLake-v1`` with ``map_name="4x4"`` are for ``gymnasium.make("FrozenLake-v1")``, and
    not for ``map_name="8x8"``. ``render_mode`` never counts. Settings that record no kwargs
    are for any.
    """
    if made_on is None:
        return True
    defaults = _constructor_defaults(env_id)
    missing = object()
    for key in (set(made_on) | set(kwargs)) - {"render_mode"}:
        a = made_on.get(key, defaults.get(key, missing))
        b = kwargs.get(key, defaults.get(key, missing))
        if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
            a, b = list(a), list(b)
        if a is missing or b is missing or a != b:
            return False
    return True


def tuned_environments(preset: str) -> list[str]:
    """The environments with shipped tuned settings of ``preset``: ids, with the env kwargs of
    a variant."""
    folder = _folder()
    if not folder.is_dir():
        return []
    found = []
    for env_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        for path in _settings_files(env_dir, preset):
            tuned = read_settings_file(path).tuned
            name = str(tuned.get("env_id", env_dir.name))
            if "@" in path.stem:
                name += f" ({_describe_kwargs(tuned.get('env_kwargs') or {})})"
            found.append(name)
    return found


def tuned_settings(
    preset: str, env_id: str | None, env_kwargs: dict[str, Any] | None = None
) -> TunedSettings:
    """The shipped tuned settings of ``preset`` on ``env_id`` made with ``env_kwargs``; a clear
    ``ValueError`` if there are none (naming the environments that have some).

    ``<env>/<preset>.toml`` and its variants ``<env>/<preset>@<variant>.toml`` are read, and
    the one tuned with the same env kwargs is used (:func:`same_env_kwargs`): settings tuned on
    FrozenLake's 4x4 map are never applied to its 8x8 map.
    """
    if env_id is None:
        raise ValueError("tuned=True needs an environment made by gymnasium.make (with a spec id)")
    env_kwargs = dict(env_kwargs or {})
    env_dir = _folder() / env_folder_name(env_id)
    candidates = _settings_files(env_dir, preset) if env_dir.is_dir() else []
    if not candidates:
        others = tuned_environments(preset)
        raise ValueError(
            f"no tuned settings of {preset} for {env_id}; "
            + (
                f"tuned settings of {preset} exist for {', '.join(others)}"
                if others
                else f"none are shipped for {preset}"
            )
        )
    made_on = []
    for path in candidates:
        settings = read_settings_file(path)
        if (
            settings.tuned.get("env_id", env_id) != env_id
            or settings.tuned.get("preset", preset) != preset
        ):
            raise ValueError(
                f"{path} is for {settings.tuned.get('preset')} on "
                f"{settings.tuned.get('env_id')}, not {preset} on {env_id}"
            )
        if same_env_kwargs(settings.tuned.get("env_kwargs"), env_kwargs, env_id):
            return settings
        made_on.append(_describe_kwargs(settings.tuned.get("env_kwargs") or {}))
    raise ValueError(
        f"no tuned settings of {preset} for {env_id} with {_describe_kwargs(env_kwargs)}; "
        f"those shipped for {env_id} were tuned with {'; '.join(made_on)}"
    )
