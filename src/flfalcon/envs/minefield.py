"""The Minefield Navigation Task (MNT) of Teng & Tan (WI-IAT 2015), section V-A."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from flfalcon.envs.grid import (
    MAX_GRID_SIZE,
    cell_tables,
    check_render_mode,
    coerce_action,
    is_int,
    parse_cell,
    render_frame,
    sector,
)
from flfalcon.envs.rendering import (
    COMPASS_ARROWS,
    COMPASS_NAMES,
    blank_canvas,
    draw_arrow,
    draw_cross,
    draw_disc,
    draw_grid_lines,
    fill_cell,
    text_grid,
)

__all__ = [
    "ACTION_TURNS",
    "BEARING_NAMES",
    "BEARING_SLICE",
    "LAYOUTS",
    "N_ACTIONS",
    "N_BEARINGS",
    "N_SONARS",
    "OBSERVATION_LABELS",
    "OBSERVATION_SIZE",
    "SONAR_SLICE",
    "MinefieldEnv",
]

#: Turn of each action in 45-degree steps (negative = anticlockwise = left):
#: action 0 = -90, 1 = -45, 2 = 0, 3 = +45, 4 = +90 degrees.
ACTION_TURNS: tuple[int, ...] = (-2, -1, 0, 1, 2)
N_ACTIONS = 5
N_SONARS = 5
N_BEARINGS = 8
OBSERVATION_SIZE = N_SONARS + N_BEARINGS
#: Where the sonar readings and the one-hot target bearing sit in an observation.
SONAR_SLICE = slice(0, N_SONARS)
BEARING_SLICE = slice(N_SONARS, OBSERVATION_SIZE)
LAYOUTS = ("per_run", "per_trial")
#: The relative target bearings in the order of ``obs[5:13]``.
BEARING_NAMES: tuple[str, ...] = (
    "front", "front_right", "right", "back_right", "back", "back_left", "left", "front_left"
)  # fmt: skip
#: A name for every observation component, read by anything that explains an observation
#: (an agent's rules): ``sonar_<direction>`` for the readings, and ``bearing=<value>`` for each
#: component of the one-hot bearing, so that a set component reads as ``bearing = left``.
OBSERVATION_LABELS: tuple[str, ...] = (
    "sonar_left", "sonar_front_left", "sonar_front", "sonar_front_right", "sonar_right",
) + tuple(f"bearing={name}" for name in BEARING_NAMES)  # fmt: skip

_OPTION_KEYS = frozenset({"mines", "target", "start", "heading"})


class MinefieldEnv(gym.Env):
    """An autonomous vehicle steers through a minefield to a target [paper §V-A].

    ## Description
    A ``size`` x ``size`` grid (16 x 16) holds ``n_mines`` mines (10) and one target
    [paper §V-A]. The vehicle starts at a random vacant cell and has ``max_steps`` steps (30)
    to reach the target without stepping onto a mine [paper §V-A; pack]. It senses the
    minefield with five sonars and a coarse bearing of the target, and each step turns and
    then moves one cell.

    Sources: "[paper]" is Teng & Tan, WI-IAT 2015, §V-A; "[pack]" is the NTU Minefield
    Navigation Simulator (2008), the Java code behind Tan, Lu & Xiao, IEEE TNN 2008;
    "[choice]" marks what neither fixes, which this environment decides and documents here.

    **Coordinates** [choice]: a cell is ``(x, y)`` with ``x`` the column (0 = west edge,
    growing east) and ``y`` the row (0 = north edge, growing south), so north is decreasing
    ``y``. Headings are the 8 compass directions, 0 = N, 1 = NE, 2 = E, ..., 7 = NW,
    clockwise [pack]; a diagonal heading steps diagonally, e.g. NE is ``(+1, -1)``.

    ## Action Space
    ``Discrete(5)``: turn relative to the heading, then step one cell along the new heading
    [pack]:

    - 0: turn -90 degrees (left)
    - 1: turn -45 degrees (half left)
    - 2: straight on
    - 3: turn +45 degrees (half right)
    - 4: turn +90 degrees (right)

    An action whose step would leave the grid is *invalid* [pack]; ``info["action_mask"]``
    marks the valid ones. An invalid action is still carried out as far as it can be: the
    vehicle turns but stays in its cell, and the step counts towards ``max_steps`` [choice].
    An action outside the space raises ``ValueError``.

    **No valid action** [pack: the vehicle turns 180 degrees]: this happens only in a corner
    with the heading pointing diagonally out of the grid (e.g. at ``(0, 0)`` heading NW). The
    environment never hands the agent such a state: whenever a step (or a reset) would leave
    the vehicle in one, it turns the vehicle 180 degrees in place as part of that same step,
    without using a further step, and returns the observation and mask of the reversed
    heading [choice: the exact moment of the pack's turn]. ``info["action_mask"]`` therefore
    always has at least one valid action.

    ## Observation Space
    ``Box(0, 1, (13,), float32)`` [paper §V-A; pack]:

    - ``obs[0:5]`` -- sonar readings, left to right: -90 (left), -45 (left diagonal), 0 (front),
      +45 (right diagonal), +90 (right) degrees from the heading. Each is ``s = 1 / d``, where
      ``d`` is the number of steps along that direction (diagonals step diagonally) to the
      first mine or the first cell off the grid: the boundary reads as a mine just outside
      the grid, and the range is unlimited [paper; pack]. So ``s = 1`` means the next cell is
      a mine or off the grid. The target is no obstacle.
    - ``obs[5:13]`` -- one-hot relative target bearing, ``index = (sector - heading + 8) % 8``
      where ``sector`` is the compass sector of the target from the signs of
      ``(dx, dy) = target - position`` [pack]: 0 front, 1 front-right, 2 right, 3 back-right,
      4 back, 5 back-left, 6 left, 7 front-left (the paper's order). On the target itself
      (only in a terminal observation) the index is 0 [choice].

    The complement coding of the sonar readings belongs to the agent, not here. The class
    attribute ``observation_labels`` names every component (``sonar_left`` ...
    ``sonar_right``, then ``bearing=front`` ... ``bearing=front_left``), so that whatever
    explains an observation can use the environment's own words.

    ## Starting State
    With ``layout="per_run"`` the mines and the target are drawn once and kept for every
    trial [paper §V-A]; with ``layout="per_trial"`` they are drawn again every reset [pack].
    Mines are drawn first, uniformly without replacement; the target is then drawn among the
    cells left [choice]. Each reset the vehicle starts at a uniformly random vacant cell (not a
    mine, not the target) [paper]. Its heading points at the target's sector, with diagonals
    snapped to N or S [pack]: N if the target lies north (``dy < 0``), S if south, else E or W.

    Which resets redraw the layout under ``"per_run"`` [choice]: the first reset, and every
    reset given an explicit ``seed``; a reset with ``seed=None`` keeps the current layout and
    draws only a new start. So ``reset(seed=s)`` always reproduces the same layout and start.

    ``reset(options=...)`` sets any part by hand; the rest is drawn (or kept) as above:

    - ``"mines"``: a sequence of ``(x, y)`` cells (any number, up to ``size**2 - 2``);
    - ``"target"``: an ``(x, y)`` cell;
    - ``"start"``: an ``(x, y)`` vacant cell, for this trial only;
    - ``"heading"``: an int 0..7, for this trial only (reversed if it leaves no valid action,
      see above).

    Parts drawn at random avoid the given ones (random mines never land on a given target or
    start). Given mines and target become the layout that ``"per_run"`` keeps. A kept part
    must agree with a given one (e.g. new mines must miss the kept target).

    A bad option raises ``ValueError`` saying what is wrong: a cell off the grid, duplicate
    mines, too many mines, a mine on the target, a start on a mine or on the target, a heading
    outside 0..7, an unknown key. A value of ``None`` counts as not given.

    ## Rewards
    [pack]: 1 on reaching the target; 0 on stepping onto a mine; otherwise ``1 / (1 + rd)``,
    ``rd`` the Chebyshev distance (``max(|dx|, |dy|)``) from the vehicle to the target --
    also on the step that runs out of time and on an invalid (turn-only) step.

    ## Episode End
    - Termination (``terminated=True``): the vehicle reaches the target (outcome
      ``"success"``) or steps onto a mine (outcome ``"mine"``) [paper; pack].
    - Truncation (``truncated=True``): the ``max_steps``-th step ends elsewhere (outcome
      ``"timeout"``) [paper; pack]. A timeout fails the trial but is a time limit, not a
      terminal state. The environment truncates itself; it needs no ``TimeLimit`` wrapper.

    Stepping after the episode has ended raises ``gymnasium.error.ResetNeeded``.

    ## Information
    ``reset()`` and ``step()`` return a fresh dict with:

    - ``"action_mask"``: ``np.ndarray`` of 5 bools, True where the action's step stays on the
      grid [pack]; mines do not mask actions.
    - ``"polarity"``: 1 if the step reached the target or brought the vehicle strictly closer
      (Chebyshev) to it, else 0 -- a mine is 0 even when it is closer [paper: the polarity is
      "aligned to the reward function"; the exact rule is a choice]. ``None`` after
      ``reset()``, where no step was taken [choice].
    - ``"outcome"``: ``"success"``, ``"mine"``, ``"timeout"``, or ``None`` while the trial runs.
    - ``"distance"``: Chebyshev distance (int) from the vehicle to the target.
    - ``"position"``: the vehicle's cell ``(x, y)``.
    - ``"heading"``: the vehicle's heading, 0..7 (0 = N, clockwise).
    - ``"target"``: the target's cell ``(x, y)``.

    ## Arguments
    ```python
    import flfalcon  # registers the id
    import gymnasium as gym

    env = gym.make("flfalcon/Minefield-v0", size=16, n_mines=10, max_steps=30,
                   layout="per_run", render_mode="ansi")
    ```

    - ``size`` (16) [paper]: side of the square grid, 2 to 256 (``MAX_GRID_SIZE``, a cap on
      memory: a model file cannot ask for a grid that fills it).
    - ``n_mines`` (10) [paper]: mines drawn at random, 0 to ``size**2 - 2`` (a cell each
      for the target and a vacant start).
    - ``max_steps`` (30) [paper; pack]: steps per trial before a timeout, at least 1.
    - ``layout`` (``"per_run"``) [paper]: ``"per_run"`` keeps mines and target across resets;
      ``"per_trial"`` draws them again every reset, as the pack does.
    - ``render_mode``: ``None``, ``"ansi"`` (text grid: arrow = vehicle and heading, ``*``
      mine, ``T`` target, ``o`` path) or ``"rgb_array"`` (numpy-drawn image, 32 px a cell:
      blue arrow vehicle, dark disc mine, green square target, light blue path, red cross on
      a hit mine).

    ## References
    - Teng, T.-H. & Tan, A.-H. (2015). Fast Reinforcement Learning under Uncertainties with
      Self-Organizing Neural Networks. IEEE/WIC/ACM WI-IAT 2015, section V-A.
    - Tan, A.-H., Lu, N. & Xiao, D. (2008). Integrating Temporal Difference Methods and
      Self-Organizing Neural Networks for Reinforcement Learning With Delayed Evaluative
      Feedback. IEEE Transactions on Neural Networks 19(2); and its Minefield Navigation
      Simulator (NTU, 2008), "the pack".

    ## Version History
    - v0: Initial version.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}
    # One of the paper's domains: make_agent keeps Table I's values here (agents.presets).
    paper_domain = True
    # Every trial ends by itself (max_steps / the mission's length): learn adds no step cap.
    time_limited = True
    #: Observation components that form a one-hot code (the bearing), as (start, stop) pairs.
    #: A describing attribute only: encoders may complement-code the rest, not these.
    one_hot_groups = ((BEARING_SLICE.start, BEARING_SLICE.stop),)
    #: Names of the observation components (``OBSERVATION_LABELS``), a describing attribute
    #: like ``one_hot_groups``: an agent's rules read ``sonar_front = 0.5``, ``bearing = left``.
    observation_labels = OBSERVATION_LABELS

    def __init__(
        self,
        size: int = 16,
        n_mines: int = 10,
        max_steps: int = 30,
        layout: str = "per_run",
        render_mode: str | None = None,
    ) -> None:
        if not is_int(size) or not 2 <= size <= MAX_GRID_SIZE:
            raise ValueError(f"size must be an integer from 2 to {MAX_GRID_SIZE}, got {size!r}")
        size = int(size)
        n_cells = size * size
        if not is_int(n_mines) or not 0 <= n_mines <= n_cells - 2:
            raise ValueError(
                f"n_mines must be an integer from 0 to {n_cells - 2} on a {size}x{size} grid "
                f"(one cell each for the target and a vacant start), got {n_mines!r}"
            )
        if not is_int(max_steps) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        if layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.size = size
        self.n_mines = int(n_mines)
        self.max_steps = int(max_steps)
        self.layout = layout
        self.render_mode = render_mode

        self.observation_space = spaces.Box(0.0, 1.0, (OBSERVATION_SIZE,), np.float32)
        self.action_space = spaces.Discrete(N_ACTIONS)

        # Geometry tables, indexed by cell * 8 + direction with cell = y * size + x.
        self._xy, self._next_cell = cell_tables(size)  # _next_cell: -1 off the grid
        self._masks: list[np.ndarray] = []  # per cell * 8 + heading, read-only
        self._dead_end: list[bool] = []
        for cell in range(n_cells):
            for heading in range(8):
                mask = np.array(
                    [self._next_cell[cell * 8 + ((heading + t) & 7)] >= 0 for t in ACTION_TURNS]
                )
                mask.flags.writeable = False
                self._masks.append(mask)
                self._dead_end.append(not mask.any())
        self._reward_by_distance = [1.0 / (1.0 + d) for d in range(size)]

        # Layout, set by reset().
        self._mine_cells: frozenset[int] | None = None
        self._target_cell = -1
        self._target_xy = (-1, -1)
        self._mine_at: list[bool] = [False] * n_cells
        self._obs_cache: list[np.ndarray | None] = []  # per cell * 8 + heading
        self._sonar_cache: list[float] = []  # per cell * 8 + direction

        # Trial state.
        self._cell = -1
        self._heading = 0
        self._distance = 0
        self._elapsed = 0
        self._done = True
        self._outcome: str | None = None
        self._path: list[int] = []

    # ------------------------------------------------------------------ public state

    @property
    def mines(self) -> tuple[tuple[int, int], ...]:
        """The mines' cells ``(x, y)``, in row-major order (empty before the first reset)."""
        cells = self._mine_cells or ()
        return tuple(self._xy[c] for c in sorted(cells))

    @property
    def target(self) -> tuple[int, int] | None:
        """The target's cell ``(x, y)``, or None before the first reset."""
        return None if self._target_cell < 0 else self._target_xy

    @property
    def position(self) -> tuple[int, int] | None:
        """The vehicle's cell ``(x, y)``, or None before the first reset."""
        return None if self._cell < 0 else self._xy[self._cell]

    @property
    def heading(self) -> int:
        """The vehicle's heading, 0..7 (0 = N, clockwise)."""
        return self._heading

    @property
    def elapsed_steps(self) -> int:
        """Steps taken in the current trial."""
        return self._elapsed

    # ------------------------------------------------------------------ Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        given = self._parse_options(options)
        redraw = self.layout == "per_trial" or seed is not None or self._mine_cells is None
        mines = given.get("mines")
        target = given.get("target")
        start = given.get("start")
        if mines is None and not redraw:
            mines = self._mine_cells
        if target is None and not redraw:
            target = self._target_cell
        self._check_layout(mines, target, start)

        rng = self.np_random
        n_cells = self.size * self.size
        if mines is None:
            avoid = {c for c in (target, start) if c is not None}
            if avoid:
                candidates = [c for c in range(n_cells) if c not in avoid]
                picks = rng.choice(len(candidates), size=self.n_mines, replace=False)
                mines = frozenset(candidates[i] for i in picks.tolist())
            else:
                mines = frozenset(rng.choice(n_cells, size=self.n_mines, replace=False).tolist())
        if target is None:  # uniform over the cells left, by rejection
            target = int(rng.integers(n_cells))
            while target in mines or target == start:
                target = int(rng.integers(n_cells))
        self._set_layout(mines, target)

        if start is None:  # uniform over the vacant cells, by rejection
            mine_at = self._mine_at
            start = int(rng.integers(n_cells))
            while mine_at[start] or start == target:
                start = int(rng.integers(n_cells))
        x, y = self._xy[start]
        tx, ty = self._target_xy
        heading = given.get("heading")
        if heading is None:
            heading = 0 if ty < y else (4 if ty > y else (2 if tx > x else 6))
        if self._dead_end[start * 8 + heading]:
            heading = (heading + 4) & 7

        self._cell = start
        self._heading = heading
        self._distance = max(abs(tx - x), abs(ty - y))
        self._elapsed = 0
        self._done = False
        self._outcome = None
        self._path = [start]
        return self._observation(start, heading), {
            "action_mask": self._masks[start * 8 + heading].copy(),
            "polarity": None,
            "outcome": None,
            "distance": self._distance,
            "position": (x, y),
            "heading": heading,
            "target": self._target_xy,
        }

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise ResetNeeded("the trial has ended (or never began): call reset() first")
        if action.__class__ is not int or not 0 <= action < N_ACTIONS:
            action = coerce_action(action, N_ACTIONS)
        heading = (self._heading + action + 6) & 7  # turn by action - 2 eighths of a circle
        cell = self._next_cell[self._cell * 8 + heading]
        if cell < 0:  # invalid: turn but stay
            cell = self._cell
        else:
            self._cell = cell
            self._path.append(cell)
        self._elapsed += 1
        x, y = self._xy[cell]
        tx, ty = self._target_xy
        distance = max(abs(tx - x), abs(ty - y))
        terminated = truncated = False
        if cell == self._target_cell:
            reward, polarity, outcome, terminated = 1.0, 1, "success", True
        elif self._mine_at[cell]:
            reward, polarity, outcome, terminated = 0.0, 0, "mine", True
        else:
            reward = self._reward_by_distance[distance]
            polarity = 1 if distance < self._distance else 0
            outcome = None
            if self._elapsed >= self.max_steps:
                outcome, truncated = "timeout", True
            if self._dead_end[cell * 8 + heading]:
                heading = (heading + 4) & 7
        self._heading = heading
        self._distance = distance
        self._outcome = outcome
        self._done = terminated or truncated
        index = cell * 8 + heading
        row = self._obs_cache[index]
        if row is None:
            row = self._observation_row(cell, heading)
        return (
            row.copy(),
            reward,
            terminated,
            truncated,
            {
                "action_mask": self._masks[index].copy(),
                "polarity": polarity,
                "outcome": outcome,
                "distance": distance,
                "position": (x, y),
                "heading": heading,
                "target": self._target_xy,
            },
        )

    def render(self) -> str | np.ndarray | None:
        return render_frame(self, started=self._cell >= 0)

    # ------------------------------------------------------------------ internals

    def _observation(self, cell: int, heading: int) -> np.ndarray:
        row = self._obs_cache[cell * 8 + heading]
        if row is None:
            row = self._observation_row(cell, heading)
        return row.copy()

    def _observation_row(self, cell: int, heading: int) -> np.ndarray:
        """Compute, cache (read-only) and return the observation at ``cell`` facing ``heading``."""
        values = [0.0] * OBSERVATION_SIZE
        sonar, next_cell, mine_at = self._sonar_cache, self._next_cell, self._mine_at
        for k in range(N_SONARS):
            direction = (heading + ACTION_TURNS[k]) & 7
            index = cell * 8 + direction
            reading = sonar[index]
            if reading == 0.0:  # not cached: walk to the first mine or off-grid cell
                d, c = 0, cell
                while True:
                    d += 1
                    c = next_cell[c * 8 + direction]
                    if c < 0 or mine_at[c]:
                        break
                reading = sonar[index] = 1.0 / d
            values[k] = reading
        x, y = self._xy[cell]
        tx, ty = self._target_xy
        # On the target there is no direction: index 0 [choice].
        bearing = 0 if (x, y) == (tx, ty) else (sector(tx - x, ty - y) - heading) & 7
        values[N_SONARS + bearing] = 1.0
        row = np.array(values, dtype=np.float32)
        row.flags.writeable = False
        self._obs_cache[cell * 8 + heading] = row
        return row

    def _set_layout(self, mines: frozenset[int], target: int) -> None:
        if mines == self._mine_cells and target == self._target_cell:
            return  # unchanged: keep the observation cache
        n_cells = self.size * self.size
        self._mine_cells = mines
        self._target_cell = target
        self._target_xy = self._xy[target]
        self._mine_at = [False] * n_cells
        for c in mines:
            self._mine_at[c] = True
        self._obs_cache = [None] * (n_cells * 8)
        self._sonar_cache = [0.0] * (n_cells * 8)  # 0.0 = not yet computed

    def _cell_option(self, name: str, value: Any) -> int:
        return parse_cell(name, value, self.size, "grid")

    def _parse_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """Validate reset options one by one; return cells as indices, ``None`` values dropped."""
        if options is None:
            return {}
        if not isinstance(options, Mapping):
            raise ValueError(
                f"options must be a dict with any of {sorted(_OPTION_KEYS)}, got {options!r}"
            )
        unknown = set(options) - _OPTION_KEYS
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; expected any of {sorted(_OPTION_KEYS)}"
            )
        given: dict[str, Any] = {}
        if options.get("mines") is not None:
            try:
                raw = list(options["mines"])
            except TypeError:
                raise ValueError(
                    f"mines must be a sequence of (x, y) cells, got {options['mines']!r}"
                ) from None
            limit = self.size * self.size - 2
            if len(raw) > limit:
                raise ValueError(
                    f"too many mines: {len(raw)} given, a {self.size}x{self.size} grid holds at "
                    f"most {limit} (one cell each for the target and a vacant start)"
                )
            cells = [self._cell_option(f"mine #{i}", m) for i, m in enumerate(raw)]
            if len(set(cells)) != len(cells):
                dupes = sorted({self._xy[c] for c in cells if cells.count(c) > 1})
                raise ValueError(f"duplicate mines at {dupes}")
            given["mines"] = frozenset(cells)
        for key in ("target", "start"):
            if options.get(key) is not None:
                given[key] = self._cell_option(key, options[key])
        heading = options.get("heading")
        if heading is not None:
            if not is_int(heading) or not 0 <= heading < 8:
                raise ValueError(f"heading must be an integer in 0..7 (0 = N), got {heading!r}")
            given["heading"] = int(heading)
        return given

    def _check_layout(
        self, mines: frozenset[int] | None, target: int | None, start: int | None
    ) -> None:
        """Raise ValueError if the given (or kept) parts of the layout collide."""
        if mines is not None and target is not None and target in mines:
            raise ValueError(f"a mine is on the target {self._xy[target]}")
        if start is not None:
            if target is not None and start == target:
                raise ValueError(f"start {self._xy[start]} is on the target; it must be vacant")
            if mines is not None and start in mines:
                raise ValueError(f"start {self._xy[start]} is on a mine; it must be vacant")

    def _render_text(self) -> str:
        size = self.size
        cells = [["."] * size for _ in range(size)]
        for c in self._path[:-1]:
            x, y = self._xy[c]
            cells[y][x] = "o"
        for x, y in self.mines:
            cells[y][x] = "*"
        tx, ty = self._target_xy
        cells[ty][tx] = "T"
        x, y = self._xy[self._cell]
        cells[y][x] = COMPASS_ARROWS[self._heading]
        status = (
            f"step {self._elapsed}/{self.max_steps}  position {(x, y)}  "
            f"heading {COMPASS_NAMES[self._heading]}  target {(tx, ty)}  "
            f"distance {self._distance}  outcome {self._outcome or '-'}"
        )
        legend = f"{COMPASS_ARROWS[self._heading]} vehicle  * mine  T target  o path"
        return f"{text_grid(cells)}\n{status}\n{legend}\n"

    def _render_rgb(self) -> np.ndarray:
        px = 32
        canvas = blank_canvas(self.size, self.size, px)
        for c in self._path:
            x, y = self._xy[c]
            fill_cell(canvas, x, y, px, (200, 225, 255))
        tx, ty = self._target_xy
        fill_cell(canvas, tx, ty, px, (40, 170, 70), margin=0.1)
        for x, y in self.mines:
            draw_disc(canvas, x, y, px, (50, 50, 50), radius=0.33)
        x, y = self._xy[self._cell]
        draw_arrow(canvas, x, y, px, self._heading, (30, 90, 220))
        if self._mine_at[self._cell]:
            draw_cross(canvas, x, y, px, (220, 30, 30))
        draw_grid_lines(canvas, px)
        return canvas
