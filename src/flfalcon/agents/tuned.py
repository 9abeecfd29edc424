"""Tuned settings: one file per environment and system, as ``flfalcon tune`` writes them.

The shipped ones live in ``flfalcon/experiments/presets/tuned/<env>/<system>.toml`` (``<env>``
is the Gymnasium id with ``/`` written ``-``, e.g. ``CartPole-v1``,
``flfalcon-Minefield-v0``). Each starts with comment lines giving the study's command, its
seeds and its budget, then holds ``[tuned]`` (where the settings came from) and
``[overrides]`` (the agent's parameters, by the names ``make_agent`` takes).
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

__all__ = ["TunedSettings", "read_settings_file", "tuned_environments", "tuned_settings"]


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


def tuned_environments(preset: str) -> list[str]:
    """The environment ids with shipped tuned settings of ``preset``."""
    folder = _folder()
    if not folder.is_dir():
        return []
    found = []
    for env_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        path = env_dir / f"{preset}.toml"
        if path.is_file():
            found.append(str(read_settings_file(path).tuned.get("env_id", env_dir.name)))
    return found


def tuned_settings(preset: str, env_id: str | None) -> TunedSettings:
    """The shipped tuned settings of ``preset`` on ``env_id``; a clear ``ValueError`` if there
    are none (naming the environments that have some)."""
    if env_id is None:
        raise ValueError("tuned=True needs an environment made by gymnasium.make (with a spec id)")
    path = _folder() / env_folder_name(env_id) / f"{preset}.toml"
    if not path.is_file():
        others = tuned_environments(preset)
        raise ValueError(
            f"no tuned settings of {preset} for {env_id}; "
            + (
                f"tuned settings of {preset} exist for {', '.join(others)}"
                if others
                else f"none are shipped for {preset}"
            )
        )
    settings = read_settings_file(path)
    if (
        settings.tuned.get("env_id", env_id) != env_id
        or settings.tuned.get("preset", preset) != preset
    ):
        raise ValueError(
            f"{path} is for {settings.tuned.get('preset')} on "
            f"{settings.tuned.get('env_id')}, not {preset} on {env_id}"
        )
    return settings
