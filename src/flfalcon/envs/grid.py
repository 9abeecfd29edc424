"""Grid helpers the two domains share: compass sectors, and checks of actions and cells.

Cells are ``(x, y)`` with x the column (east +) and y the row (south +), so north is -y.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from flfalcon.envs.rendering import COMPASS_STEPS

#: The largest ``size`` of a grid environment [choice]: the geometry tables cost about 2 kB a
#: cell, so a 256 x 256 minefield builds in ~3 s and a 1,024 x 1,024 one took a minute and
#: 2 GB (docs/reliability.md); the 100,000 a tampered model file asked for would need 20 TB.
MAX_GRID_SIZE = 256


def cell_tables(size: int) -> tuple[list[tuple[int, int]], list[int]]:
    """The geometry a grid env indexes by: the ``(x, y)`` of every cell (= y * size + x), and
    the cell one step along each compass direction (at cell * 8 + direction), -1 off the grid."""
    xy = [(c % size, c // size) for c in range(size * size)]
    next_cell = []
    for x, y in xy:
        for dx, dy in COMPASS_STEPS:
            nx, ny = x + dx, y + dy
            next_cell.append(ny * size + nx if 0 <= nx < size and 0 <= ny < size else -1)
    return xy, next_cell


def is_int(value: Any) -> bool:
    """An integer, Python or numpy, that is not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def sector(dx: int, dy: int) -> int:
    """Compass sector (0 = N, clockwise) of the offset ``(dx, dy)`` from its signs; y grows south.

    The offset (0, 0) has no sector and reads as 0 (N); the caller decides what it means.
    """
    if dy < 0:
        return 0 if dx == 0 else (1 if dx > 0 else 7)
    if dy > 0:
        return 4 if dx == 0 else (3 if dx > 0 else 5)
    if dx > 0:
        return 2
    if dx < 0:
        return 6
    return 0


def coerce_action(action: Any, n_actions: int) -> int:
    """Slow path of ``step()``: accept numpy integers and 0-d integer arrays, reject the rest."""
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        action = action.item()
    if is_int(action) and 0 <= action < n_actions:
        return int(action)
    raise ValueError(f"action must be an integer in 0..{n_actions - 1}, got {action!r}")


def parse_cell(name: str, value: Any, size: int, surface: str = "grid") -> int:
    """Validate an ``(x, y)`` option on a ``size`` x ``size`` ``surface``; return its cell index."""
    try:
        x, y = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (x, y) pair of integers, got {value!r}") from None
    if not (is_int(x) and is_int(y)):
        raise ValueError(f"{name} must be an (x, y) pair of integers, got {value!r}")
    x, y = int(x), int(y)
    if not (0 <= x < size and 0 <= y < size):
        raise ValueError(
            f"{name} {(x, y)} is off the {size}x{size} {surface} (x and y must be in 0..{size - 1})"
        )
    return y * size + x


def check_render_mode(render_mode: str | None, modes: list[str]) -> None:
    """A constructor's ``render_mode``: None or one of the env's ``metadata["render_modes"]``."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")


def render_frame(env: gym.Env, started: bool):
    """Gymnasium's ``render()``: text for ``"ansi"``, an RGB array for ``"rgb_array"``.

    The env provides ``_render_text()`` and ``_render_rgb()``; ``started`` says whether a reset
    has placed anything to draw.
    """
    if env.render_mode is None:
        gym.logger.warn(
            "render() was called without a render_mode; pass render_mode='ansi' or "
            "'rgb_array' to the constructor or to gymnasium.make()."
        )
        return None
    if not started:
        raise ResetNeeded("call reset() before render()")
    if env.render_mode == "ansi":
        return env._render_text()
    return env._render_rgb()
