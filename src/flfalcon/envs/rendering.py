"""Small numpy-only drawing helpers shared by the grid-world environments.

Everything here works on a plain ``(height, width, 3)`` ``uint8`` RGB array and on cells
addressed as ``(x, y)``: ``x`` is the column (growing east, to the right) and ``y`` the row
(growing south, downwards), so north is decreasing ``y`` -- the convention of every
``flfalcon`` grid environment. Compass directions are indexed 0 = N, 1 = NE, ..., 7 = NW,
clockwise.

No pygame, no matplotlib: an environment's ``render()`` must work on a headless machine and
cost nothing to import.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Color = tuple[int, int, int]

#: One arrow character per compass direction, 0 = N, clockwise.
COMPASS_ARROWS: tuple[str, ...] = ("↑", "↗", "→", "↘", "↓", "↙", "←", "↖")

#: Short compass names, 0 = N, clockwise.
COMPASS_NAMES: tuple[str, ...] = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")

#: Unit steps ``(dx, dy)`` per compass direction, with north = decreasing ``y``.
COMPASS_STEPS: tuple[tuple[int, int], ...] = (
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
)

WHITE: Color = (255, 255, 255)
BLACK: Color = (0, 0, 0)
GRID_GRAY: Color = (190, 190, 190)


def blank_canvas(width_cells: int, height_cells: int, cell_px: int, color: Color = WHITE):
    """A ``(height_cells * cell_px, width_cells * cell_px, 3)`` uint8 image of ``color``."""
    canvas = np.empty((height_cells * cell_px, width_cells * cell_px, 3), dtype=np.uint8)
    canvas[:, :] = color
    return canvas


def draw_grid_lines(canvas: np.ndarray, cell_px: int, color: Color = GRID_GRAY) -> None:
    """Draw one-pixel lines between cells and round the outer border, in place."""
    canvas[::cell_px, :] = color
    canvas[:, ::cell_px] = color
    canvas[-1, :] = color
    canvas[:, -1] = color


def _cell_view(canvas: np.ndarray, x: int, y: int, cell_px: int) -> np.ndarray:
    return canvas[y * cell_px : (y + 1) * cell_px, x * cell_px : (x + 1) * cell_px]


def _cell_coords(cell_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates inside one cell, relative to the cell's centre, in cells."""
    centres = (np.arange(cell_px) + 0.5) / cell_px - 0.5
    return centres[np.newaxis, :], centres[:, np.newaxis]  # (u: across, v: down)


def fill_cell(
    canvas: np.ndarray, x: int, y: int, cell_px: int, color: Color, margin: float = 0.0
) -> None:
    """Fill cell ``(x, y)`` with ``color``, leaving ``margin`` (a fraction of the cell) free."""
    inset = int(round(margin * cell_px))
    view = _cell_view(canvas, x, y, cell_px)
    view[inset : cell_px - inset, inset : cell_px - inset] = color


def draw_disc(
    canvas: np.ndarray, x: int, y: int, cell_px: int, color: Color, radius: float = 0.35
) -> None:
    """Draw a filled disc centred in cell ``(x, y)``; ``radius`` is a fraction of the cell."""
    u, v = _cell_coords(cell_px)
    _cell_view(canvas, x, y, cell_px)[u * u + v * v <= radius * radius] = color


def draw_cross(
    canvas: np.ndarray, x: int, y: int, cell_px: int, color: Color, width: float = 0.12
) -> None:
    """Draw an X across cell ``(x, y)``; ``width`` is the stroke width as a fraction of the cell."""
    u, v = _cell_coords(cell_px)
    half = width / 2
    inside = (np.abs(u) <= 0.4) & (np.abs(v) <= 0.4)
    stroke = (np.abs(u - v) <= half * 1.42) | (np.abs(u + v) <= half * 1.42)
    _cell_view(canvas, x, y, cell_px)[inside & stroke] = color


def draw_arrow(
    canvas: np.ndarray, x: int, y: int, cell_px: int, direction: int, color: Color
) -> None:
    """Draw an arrow (head and shaft) in cell ``(x, y)`` along compass ``direction`` (0 = N)."""
    dx, dy = COMPASS_STEPS[direction % 8]
    norm = (dx * dx + dy * dy) ** 0.5
    u, v = _cell_coords(cell_px)
    along = (u * dx + v * dy) / norm  # pixel axes: y grows downwards, like the grid's rows
    across = np.abs(u * dy - v * dx) / norm
    head = (along >= 0.0) & (along <= 0.42) & (across <= 0.7 * (0.42 - along))
    shaft = (along >= -0.38) & (along <= 0.0) & (across <= 0.09)
    _cell_view(canvas, x, y, cell_px)[head | shaft] = color


def text_grid(cells: Sequence[Sequence[str]], border: bool = True) -> str:
    """Join a row-major grid of one-character strings into text, optionally framed.

    ``cells[y][x]`` is the character of cell ``(x, y)``. Cells are separated by a space so the
    grid keeps its aspect ratio in a terminal.
    """
    lines = [" ".join(row) for row in cells]
    if border:
        width = len(lines[0]) if lines else 0
        edge = "+" + "-" * (width + 2) + "+"
        lines = [edge] + [f"| {line} |" for line in lines] + [edge]
    return "\n".join(lines)
