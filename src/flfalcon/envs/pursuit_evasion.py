"""The Pursuit-Evasion (PE) domain of Teng & Tan (WI-IAT 2015), section V-B -- a reconstruction."""

from __future__ import annotations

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
    COMPASS_NAMES,
    COMPASS_STEPS,
    blank_canvas,
    draw_cross,
    draw_disc,
    draw_grid_lines,
    fill_cell,
    text_grid,
)

__all__ = [
    "ATTRIBUTES",
    "CUT_OFF_SLICE",
    "ENEMY_BEARING_SLICE",
    "ENEMY_RANGE_INDEX",
    "ESCAPE_ROUTES_SLICE",
    "INSIDE",
    "N_ACTIONS",
    "OBSERVATION_LABELS",
    "OBSERVATION_SIZE",
    "OUTCOMES",
    "RUN_ROOM_CAP",
    "RUN_ROOM_INDEX",
    "SHELTER_ALLOWANCE_INDEX",
    "SHELTER_BEARING_SLICES",
    "SHELTER_RANGE_SLICE",
    "PursuitEvasionEnv",
    "default_safe_areas",
]

N_ACTIONS = 8
#: The shelter-bearing value meaning "Blue is inside this safe area" (after the 8 sectors).
INSIDE = 8
#: ``run_room`` is capped here: 3 means "3 steps or more".
RUN_ROOM_CAP = 3

# Where each attribute sits in an observation (see the class docstring).
ENEMY_BEARING_SLICE = slice(0, 8)
ENEMY_RANGE_INDEX = 8
SHELTER_BEARING_SLICES = (slice(9, 18), slice(18, 27))
SHELTER_RANGE_SLICE = slice(27, 29)
ESCAPE_ROUTES_SLICE = slice(29, 37)
SHELTER_ALLOWANCE_INDEX = 37
CUT_OFF_SLICE = slice(38, 40)
RUN_ROOM_INDEX = 40
OBSERVATION_SIZE = 41

#: The eight attribute types of the situation-awareness model: (name, layer).
ATTRIBUTES: tuple[tuple[str, str], ...] = (
    ("enemy_bearing", "perception"),
    ("enemy_range", "perception"),
    ("shelter_bearings", "perception"),
    ("shelter_ranges", "perception"),
    ("escape_routes", "comprehension"),
    ("shelter_allowance", "comprehension"),
    ("cut_off", "comprehension"),
    ("run_room", "projection"),
)

#: One name per observation component, in order.
OBSERVATION_LABELS: tuple[str, ...] = (
    tuple(f"enemy_bearing={d}" for d in COMPASS_NAMES)
    + ("enemy_range",)
    + tuple(f"shelter_a_bearing={d}" for d in (*COMPASS_NAMES, "inside"))
    + tuple(f"shelter_b_bearing={d}" for d in (*COMPASS_NAMES, "inside"))
    + ("shelter_a_range", "shelter_b_range")
    + tuple(f"escape_{d}" for d in COMPASS_NAMES)
    + ("shelter_allowance", "cut_off_a", "cut_off_b", "run_room")
)

OUTCOMES = ("success", "eliminated", "overstayed")

_OPTION_KEYS = frozenset({"blue", "red", "safe_areas"})

# Tables an env builds from its size and its safe areas, kept for the next env built alike: the
# runner makes a new env for every run, and building them took about 25 ms, where a whole
# 500-trial run of a FALCON agent takes about a second. They are read, never written, once
# made. Keyed by what they are made from.
_SHARED_TABLES: dict[tuple, dict[str, Any]] = {}
_MAX_SHARED_TABLES = 32  # layouts; a reset's own safe areas add one each


def default_safe_areas(size: int) -> tuple[tuple[int, int, int, int], ...]:
    """The two default safe areas on a ``size`` x ``size`` arena, as ``(x, y, width, height)``.

    Two ``s`` x ``s`` squares, ``s = max(1, 3 * size // 16)``, one in the south-west quarter at
    ``(s, size - 2s)`` and one in the north-east quarter at ``(size - 2s, s)`` [choice]. On the
    default 16 x 16 arena: ``(3, 10, 3, 3)`` and ``(10, 3, 3, 3)``.
    """
    s = max(1, 3 * size // 16)
    return ((s, size - 2 * s, s, s), (size - 2 * s, s, s, s))


class PursuitEvasionEnv(gym.Env):
    """Blue evades a deterministic Red pursuer, using two safe areas [paper §V-B; reconstruction].

    ## Description
    The paper gives: a Blue agent (the learner) evades a hostile Red agent that eliminates it
    by touch; there are two safe areas where Blue is safe, which Blue -- "moving constantly" --
    may enter to evade Red "but does not remain in"; Red's pursuit is deterministic; Blue acts
    in 8 compass directions; the state is a situation-awareness (SA) model of 8 attribute types
    on the enemy and the terrain, 4 of perception, 3 of comprehension and 1 of projection, "up
    to around 2.86x10^10 possible states"; the feedback says how effective the evasion was; the
    success measure is "mission completion" [paper §V-B]. Everything else here is a
    **reconstruction** -- marked [choice] -- decided by this environment and documented below
    [choice]. The difficulty is set on the uniformly random valid policy alone (see Episode
    End), never on a learner's result.

    **Arena** [choice]: a ``size`` x ``size`` grid (16 x 16, the minefield's size). A cell is
    ``(x, y)``, ``x`` the column (0 = west edge, growing east), ``y`` the row (0 = north edge,
    growing south), so north is decreasing ``y``. Chebyshev distance (``max(|dx|, |dy|)``, the
    number of 8-way moves) is "range" throughout.

    **Safe areas** [paper: two; placement and size are a choice]: two rectangles, by default the
    3 x 3 squares ``(x, y, width, height) = (3, 10, 3, 3)`` (south-west) and ``(10, 3, 3, 3)``
    (north-east), fixed for every trial. Red never enters a safe-area cell, so Blue cannot be
    touched there [choice: how "Blue is safe" is enforced].

    **May not stay** [paper: "does not remain in it"; the rule is a choice]: Blue may end at
    most ``max_shelter_steps`` (3) *consecutive* steps inside safe areas -- exactly enough to
    cross a 3 x 3 area. The step that would be the 4th in a row inside ends the mission as a
    failure (outcome ``"overstayed"``). Leaving resets the count; Blue may re-enter at once.

    **Red's pursuit** [paper: deterministic; the rule is a choice]: after Blue's move, Red takes
    one 8-way step (the same speed as Blue) or stands still, choosing among the cells on the
    arena and outside the safe areas the one nearest to Blue by Chebyshev distance, ties broken
    by squared Euclidean distance, then by the order N, NE, E, SE, S, SW, W, NW, stand still.
    Red moving onto Blue's cell is the touch that eliminates Blue. No randomness. Red is greedy,
    with no path planning: a safe area between the two can hold it up (standing still can be
    its nearest cell), and a perfect Blue uses that. The Euclidean tie-break makes Red line up
    with Blue orthogonally, its most effective chase: in the open a same-speed Blue can only
    keep its range by fleeing straight away, until an edge or corner stops it.

    **One step** [choice]: (1) Blue moves; if it lands on Red it is eliminated (it ran into Red);
    if it ends a ``max_shelter_steps + 1``-th consecutive step in a safe area it has overstayed.
    (2) Otherwise Red moves; if Red lands on Blue, Blue is eliminated. (3) Otherwise, if this
    was step ``mission_steps``, the mission is completed. Since Red covers one cell a step,
    Blue is safe from this step's touch exactly when it ends its move inside a safe area or at
    range >= 2 from Red.

    ## Action Space
    ``Discrete(8)``: move one cell N, NE, E, SE, S, SW, W, NW (0..7, clockwise from north)
    [paper]. Blue moves every step [paper]. A move off the arena is *invalid*
    (``info["action_mask"]``); if taken anyway Blue bumps the edge and stays put, and the step
    counts (time, the safe-area count, Red's move) [choice, as the minefield does]. A corner
    still leaves 3 valid moves. An action outside the space raises ``ValueError``.

    ## Observation Space
    ``Box(0, 1, (41,), float32)``: the 8 SA attribute types [paper: their number and layers;
    which attributes, their values and encodings are choices]. Nominal attributes (bearings)
    are one-hot groups, declared in ``one_hot_groups``; ordinal ones are scaled to [0, 1] and
    flags are 0/1 -- the agent complement-codes those. ``observation_labels`` names every
    component. "Area a/b" are the first/second safe area. All of it is computed after the step,
    from Blue's and Red's cells and Blue's count of steps in safe areas.

    Perception (what is there):

    1. ``enemy_bearing`` -- ``obs[0:8]``, one-hot: compass sector of Red from Blue, from the
       signs of ``(dx, dy) = red - blue`` (as the minefield's target bearing): 0 N, 1 NE, 2 E,
       3 SE, 4 S, 5 SW, 6 W, 7 NW. **8 values.** (Red on Blue -- only in the terminal
       observation of an elimination -- reads 0.)
    2. ``enemy_range`` -- ``obs[8]`` = ``range / (size - 1)``: Chebyshev range to Red,
       1..size-1. **15 values** (0 only in an elimination's terminal observation).
    3. ``shelter_bearings`` -- ``obs[9:18]`` (area a) and ``obs[18:27]`` (area b), one-hot:
       the sector, from Blue, of the area's nearest cell -- Blue's cell clamped into the
       rectangle, the Euclidean-nearest cell (0..7 as above) -- or 8 = inside it.
       **9 x 9 = 81 values.**
    4. ``shelter_ranges`` -- ``obs[27]`` (a), ``obs[28]`` (b) = ``d / (size - 1)``: Chebyshev
       range from Blue to the area's nearest cell, 0 (inside) .. size-1. **16 x 16 = 256
       values** (the domain; on the default layout only 0..10 occur).

    Comprehension (what it means):

    5. ``escape_routes`` -- ``obs[29:37]``, one 0/1 flag per move N..NW: 1 if the move is on
       the arena and safe from this step's touch -- it ends inside a safe area without
       overstaying, or at range >= 2 from Red -- else 0. An exact one-step look-ahead.
       **2^8 = 256 values.**
    6. ``shelter_allowance`` -- ``obs[37]`` = ``a / max_shelter_steps``: how many more steps
       Blue may end inside safe areas, ``a = max_shelter_steps - count``; ``a =
       max_shelter_steps`` exactly when Blue is outside. **4 values** (0..3).
    7. ``cut_off`` -- ``obs[38]`` (a), ``obs[39]`` (b), 0/1: 1 if Red is strictly nearer than
       Blue to the area (Chebyshev range to its nearest cell), i.e. Red stands between Blue and
       that shelter. **2 x 2 = 4 values.**

    Projection (what comes next):

    8. ``run_room`` -- ``obs[40]`` = ``min(n, 3) / 3``: ``n`` = steps Blue can still flee
       straight away from Red (the compass direction opposite ``enemy_bearing``) before the
       arena's edge stops it -- how soon a straight flight gets cornered. **4 values** (0, 1,
       2, "3 or more").

    **State count** (the product of the attribute domains, as the paper counts "up to"):
    ``8 x 15 x 81 x 256 x 256 x 4 x 4 x 4 = 40,768,634,880 ~ 4.08 x 10^10`` on the defaults
    (paper: about 2.86 x 10^10); ``state_count`` gives it for any arguments. Most combinations
    cannot occur together: every attribute derives from Blue's cell, Red's cell and the count,
    at most ``256 x 256 x 4`` situations on the default arena.

    ## Starting State
    [choice]: Blue starts at a uniformly random cell outside the safe areas; Red at a uniformly
    random cell outside the safe areas at range >= ``min_start_range`` (4, a quarter of the
    side) from Blue. The count of steps in safe areas starts at 0. The safe areas are fixed
    (``safe_areas``).

    ``reset(options=...)`` builds a scenario by hand, for this trial only; the rest is drawn as
    above (a drawn Blue or Red keeps ``min_start_range`` from a given one):

    - ``"blue"``: Blue's cell ``(x, y)``, outside the safe areas;
    - ``"red"``: Red's cell ``(x, y)``, outside the safe areas and not on Blue (any range);
    - ``"safe_areas"``: two ``(x, y, width, height)`` rectangles inside the arena, not
      overlapping.

    A bad option raises ``ValueError`` saying what is wrong (off the arena, inside a safe area,
    Red on Blue, a malformed or overlapping area, no cell for Red far enough away, an unknown
    key). A value of ``None`` counts as not given.

    ## Rewards
    [paper: the feedback "indicates the effectiveness of the evasive maneuvers"; the function
    is a choice], always in [0, 1]: 1 on completing the mission; 0 on elimination or
    overstaying; otherwise ``delta / (1 + delta)``, the mirror of the minefield's
    ``1 / (1 + rd)``: ``delta`` is the range from Red after its move (1..15, so 0.5..0.9375),
    or ``size`` while Blue is inside a safe area (16/17 ~ 0.941: out of reach counts as
    farther than the arena allows).

    ## Episode End
    - Termination (``terminated=True``): the mission is completed -- Blue survives
      ``mission_steps`` steps -- (outcome ``"success"``, reward 1), Blue is eliminated
      (``"eliminated"``, 0) or overstays in a safe area (``"overstayed"``, 0) [paper: mission
      completion is the success measure; its definition is a choice]. Surviving the mission is
      its goal, not a time limit, so the last step terminates; this environment never
      truncates and needs no ``TimeLimit`` wrapper.
    - Stepping after the episode has ended raises ``gymnasium.error.ResetNeeded``.

    **Difficulty** [choice: set on the uniformly random policy alone, never on a learner]:
    ``mission_steps`` is 11 so that the uniformly random valid policy completes 10-30 % of
    missions, as the paper's Monte-Carlo baseline does (10-30 %). Measured on the defaults,
    20 runs x 500 missions (run ``k``: first reset ``seed=k``, policy generator
    ``default_rng(1000 + k)``): success 20.1 %, eliminated 75.9 %, overstayed 4.0 %, 8.1 steps
    a mission; 20 runs x 100 missions: 20.0 %. The same 2,000 missions at other lengths:
    10 steps 28.8 %, 12 steps 12.9 %, 13 steps 8.2 %, 15 steps 1.3 %, 20 steps 0.1 % -- a
    random Blue rarely outlives Red's approach. ``min_start_range`` was fixed beforehand at a
    quarter of the side; it moves the rate little (at 11 steps: 18.4 % at 2, 25.0 % at 6).

    **Ceiling** (an exact solution of the game by backward induction over Blue's cell, Red's
    cell and the count -- a property of the rules, not a learner, and not used to set
    anything): a perfect Blue completes 94.5 % of the random starts (45,486 of the 48,246
    possible (Blue, Red) start pairs, weighted by their probability); from those it can evade
    for ever, weaving in and out of a safe area. The other starts are lost whatever Blue does:
    Blue starts near the NW or SE corner, far from both safe areas, with Red cutting it off.
    So no system can average above about 94 % mission completion here.

    ## Information
    ``reset()`` and ``step()`` return a fresh dict with:

    - ``"action_mask"``: ``np.ndarray`` of 8 bools, True where the move stays on the arena.
    - ``"polarity"``: 1 if the mission was completed, or Blue ended the step inside a safe
      area, or Red is no nearer than before the step (range not reduced); 0 on elimination,
      overstaying, or when Red gained on Blue [paper: "aligned to the reward function"; the
      rule is a choice]. ``None`` after ``reset()``.
    - ``"outcome"``: ``"success"``, ``"eliminated"``, ``"overstayed"``, or ``None`` while the
      mission runs.
    - ``"range"``: Chebyshev range (int) from Blue to Red.
    - ``"blue"``, ``"red"``: the agents' cells ``(x, y)``.
    - ``"shelter_steps"``: consecutive steps Blue has ended inside safe areas (0 outside).
    - ``"elapsed"``: steps taken in this mission.

    ## Arguments
    ```python
    import flfalcon  # registers the id
    import gymnasium as gym

    env = gym.make("flfalcon/PursuitEvasion-v0", size=16, mission_steps=11,
                   max_shelter_steps=3, min_start_range=4, safe_areas=None,
                   render_mode="ansi")
    ```

    - ``size`` (16) [choice]: side of the square arena, 4 to 256 (``MAX_GRID_SIZE``, a cap on
      memory: a model file cannot ask for an arena that fills it).
    - ``mission_steps`` (11) [choice, set on the random policy]: steps Blue must survive, at
      least 1.
    - ``max_shelter_steps`` (3) [choice]: most consecutive steps Blue may end in safe areas,
      at least 1.
    - ``min_start_range`` (4) [choice]: least starting range from Red to Blue, 1 to
      ``size // 2``.
    - ``safe_areas`` (``None`` = :func:`default_safe_areas`) [choice]: two ``(x, y, width,
      height)`` rectangles.
    - ``render_mode``: ``None``, ``"ansi"`` (text grid: ``B`` Blue, ``R`` Red, ``#`` safe
      area, ``o`` Blue's path, ``+`` Red's path, ``X`` an elimination, ``!`` an overstay) or
      ``"rgb_array"`` (numpy-drawn image, 32 px a cell: blue disc Blue, red disc Red, green
      safe areas, light blue/red paths, a cross on an elimination or overstay).

    ## References
    - Teng, T.-H. & Tan, A.-H. (2015). Fast Reinforcement Learning under Uncertainties with
      Self-Organizing Neural Networks. IEEE/WIC/ACM WI-IAT 2015, section V-B.
    - Endsley, M. R. (1995). Toward a Theory of Situation Awareness in Dynamic Systems. Human
      Factors 37(1) -- the perception / comprehension / projection layers.

    ## Version History
    - v1 (:class:`flfalcon.envs.pursuit_evasion_v1.PursuitEvasionV1Env`): the same game, with
      starts a perfect Blue always wins, multi-valued attributes and 12 steps. v0 is unchanged.
    - v0: Initial version.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}
    # One of the paper's domains: make_agent keeps Table I's values here (agents.presets).
    paper_domain = True
    # Every trial ends by itself (max_steps / the mission's length): learn adds no step cap.
    time_limited = True
    #: Observation components that form one-hot codes (the bearings), as (start, stop) pairs.
    #: A describing attribute only: encoders may complement-code the rest, not these.
    one_hot_groups = (
        (ENEMY_BEARING_SLICE.start, ENEMY_BEARING_SLICE.stop),
        (SHELTER_BEARING_SLICES[0].start, SHELTER_BEARING_SLICES[0].stop),
        (SHELTER_BEARING_SLICES[1].start, SHELTER_BEARING_SLICES[1].stop),
    )
    #: One name per observation component (for an agent's IF-THEN rules).
    observation_labels = OBSERVATION_LABELS

    def __init__(
        self,
        size: int = 16,
        mission_steps: int = 11,
        max_shelter_steps: int = 3,
        min_start_range: int = 4,
        safe_areas: Any = None,
        render_mode: str | None = None,
    ) -> None:
        if not is_int(size) or not 4 <= size <= MAX_GRID_SIZE:
            raise ValueError(f"size must be an integer from 4 to {MAX_GRID_SIZE}, got {size!r}")
        size = int(size)
        if not is_int(mission_steps) or mission_steps < 1:
            raise ValueError(f"mission_steps must be an integer >= 1, got {mission_steps!r}")
        if not is_int(max_shelter_steps) or max_shelter_steps < 1:
            raise ValueError(
                f"max_shelter_steps must be an integer >= 1, got {max_shelter_steps!r}"
            )
        if not is_int(min_start_range) or not 1 <= min_start_range <= size // 2:
            raise ValueError(
                f"min_start_range must be an integer from 1 to {size // 2} on a {size}x{size} "
                f"arena, got {min_start_range!r}"
            )
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.size = size
        self.mission_steps = int(mission_steps)
        self.max_shelter_steps = int(max_shelter_steps)
        self.min_start_range = int(min_start_range)
        self.render_mode = render_mode
        self._default_areas = self._parse_areas(
            "safe_areas", default_safe_areas(size) if safe_areas is None else safe_areas
        )

        self.observation_space = spaces.Box(0.0, 1.0, (OBSERVATION_SIZE,), np.float32)
        self.action_space = spaces.Discrete(N_ACTIONS)

        # Geometry tables, indexed by cell (= y * size + x) or cell * 8 + direction.
        self._share(("arena", size), self._ARENA_TABLES, self._build_arena)

        # Safe-area tables, set by _set_areas().
        self._areas: tuple[tuple[int, int, int, int], ...] = ()
        self._area_of: list[int] = []  # per cell: index of its safe area, -1 outside
        self._outside: list[int] = []  # the cells outside every safe area
        self._shelter_bearing: tuple[list[int], ...] = ()  # per area, per cell: 0..8
        self._shelter_range: tuple[list[int], ...] = ()  # per area, per cell
        self._red_moves: list[list[tuple[int, int, int]]] = []  # per cell: (cell, x, y)
        self._blue_steps: list[list[tuple[int, bool, int, int]]] = []  # see _set_areas
        self._set_areas(self._default_areas)

        # Mission state.
        self._blue = -1
        self._red = -1
        self._count = 0  # consecutive steps ended inside safe areas
        self._range = 0
        self._elapsed = 0
        self._done = True
        self._outcome: str | None = None
        self._blue_path: list[int] = []
        self._red_path: list[int] = []

    # ------------------------------------------------------------------ public state

    @property
    def safe_areas(self) -> tuple[tuple[int, int, int, int], ...]:
        """The safe areas in use, as ``(x, y, width, height)`` rectangles."""
        return self._areas

    @property
    def blue(self) -> tuple[int, int] | None:
        """Blue's cell ``(x, y)``, or None before the first reset."""
        return None if self._blue < 0 else self._xy[self._blue]

    @property
    def red(self) -> tuple[int, int] | None:
        """Red's cell ``(x, y)``, or None before the first reset."""
        return None if self._red < 0 else self._xy[self._red]

    @property
    def elapsed_steps(self) -> int:
        """Steps taken in the current mission."""
        return self._elapsed

    @property
    def attribute_cardinalities(self) -> dict[str, int]:
        """Number of values of each SA attribute type (the domains the docstring lists)."""
        return {
            "enemy_bearing": 8,
            "enemy_range": self.size - 1,
            "shelter_bearings": 9 * 9,
            "shelter_ranges": self.size * self.size,
            "escape_routes": 2**8,
            "shelter_allowance": self.max_shelter_steps + 1,
            "cut_off": 2 * 2,
            "run_room": RUN_ROOM_CAP + 1,
        }

    @property
    def state_count(self) -> int:
        """The product of the attribute cardinalities (v0: 40,768,634,880 on the defaults)."""
        count = 1
        for n in self.attribute_cardinalities.values():
            count *= n
        return count

    # ------------------------------------------------------------------ Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        given = self._parse_options(options)
        self._done = True  # until this reset has succeeded
        self._set_areas(given.get("safe_areas", self._default_areas))
        area_of = self._area_of
        blue, red = given.get("blue"), given.get("red")
        for name, cell in (("blue", blue), ("red", red)):
            if cell is not None and area_of[cell] >= 0:
                raise ValueError(
                    f"{name} {self._xy[cell]} is inside safe area #{area_of[cell]} "
                    f"{self._areas[area_of[cell]]}; it must start outside"
                )
        if blue is not None and blue == red:
            raise ValueError(f"red {self._xy[red]} is on blue; they must start apart")

        blue, red = self._draw_starts(blue, red)
        self._blue, self._red = blue, red
        self._count = 0
        self._range = self._chebyshev(blue, red)
        self._elapsed = 0
        self._done = False
        self._outcome = None
        self._blue_path = [blue]
        self._red_path = [red]
        return self._observation(blue, red, 0), self._info(None, None)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise ResetNeeded("the mission has ended (or never began): call reset() first")
        if action.__class__ is not int or not 0 <= action < N_ACTIONS:
            action = coerce_action(action, N_ACTIONS)
        blue, red = self._blue, self._red
        moved = self._next_cell[blue * 8 + action]
        if moved >= 0:  # an invalid move bumps the edge: Blue stays put
            blue = moved
        self._blue_path.append(blue)
        self._elapsed += 1
        sheltered = self._area_of[blue] >= 0
        count = self._count + 1 if sheltered else 0
        outcome = None
        if blue == red:
            outcome = "eliminated"
        elif count > self.max_shelter_steps:
            outcome = "overstayed"
        else:
            red = self._red_step(red, blue)
            self._red_path.append(red)
            if red == blue:
                outcome = "eliminated"
            elif self._elapsed >= self.mission_steps:
                outcome = "success"
        distance = self._chebyshev(blue, red)
        if outcome is None:
            reward = self._shelter_reward if sheltered else self._reward_by_range[distance]
            polarity = 1 if sheltered or distance >= self._range else 0
        elif outcome == "success":
            reward, polarity = 1.0, 1
        else:
            reward, polarity = 0.0, 0
        self._blue, self._red = blue, red
        self._count = count
        self._range = distance
        self._outcome = outcome
        terminated = outcome is not None
        self._done = terminated
        return (
            self._observation(blue, red, count),
            reward,
            terminated,
            False,
            self._info(polarity, outcome),
        )

    def render(self) -> str | np.ndarray | None:
        return render_frame(self, started=self._blue >= 0)

    # ------------------------------------------------------------------ dynamics

    def _chebyshev(self, a: int, b: int) -> int:
        ax, ay = self._xy[a]
        bx, by = self._xy[b]
        return max(abs(ax - bx), abs(ay - by))

    def _red_step(self, red: int, blue: int) -> int:
        """Red's deterministic pursuit step towards ``blue`` (see the class docstring)."""
        bx, by = self._xy[blue]
        rx, ry = self._xy[red]
        if red != blue:
            # The step along the signs of Blue's offset shrinks each nonzero offset by one and
            # leaves a zero one at zero; every other step leaves one offset larger, the other
            # no smaller, so it is the one smallest (Chebyshev, squared Euclid) of all nine:
            # where Red may take it, the loop below would end there too. (It lies between Red
            # and Blue, so on the arena.)
            toward = self._next_cell[red * 8 + sector(bx - rx, by - ry)]
            if self._area_of[toward] < 0:
                return toward
        best, best_key = red, None
        for cell, x, y in self._red_moves[red]:  # N..NW, then standing still
            dx, dy = x - bx, y - by
            key = (max(abs(dx), abs(dy)), dx * dx + dy * dy)
            if best_key is None or key < best_key:
                best, best_key = cell, key
        return best

    def _info(self, polarity: int | None, outcome: str | None) -> dict[str, Any]:
        return {
            "action_mask": self._masks[self._blue].copy(),
            "polarity": polarity,
            "outcome": outcome,
            "range": self._range,
            "blue": self._xy[self._blue],
            "red": self._xy[self._red],
            "shelter_steps": self._count,
            "elapsed": self._elapsed,
        }

    def _observation(self, blue: int, red: int, count: int) -> np.ndarray:
        """The SA attributes of Blue at ``blue``, Red at ``red``, ``count`` steps sheltered."""
        values = [0.0] * OBSERVATION_SIZE
        bx, by = self._xy[blue]
        rx, ry = self._xy[red]
        bearing = sector(rx - bx, ry - by)
        values[bearing] = 1.0
        values[ENEMY_RANGE_INDEX] = max(abs(rx - bx), abs(ry - by)) * self._range_scale
        for a in (0, 1):
            bearings, ranges = self._shelter_bearing[a], self._shelter_range[a]
            values[SHELTER_BEARING_SLICES[a].start + bearings[blue]] = 1.0
            values[SHELTER_RANGE_SLICE.start + a] = ranges[blue] * self._range_scale
            if ranges[red] < ranges[blue]:
                values[CUT_OFF_SLICE.start + a] = 1.0
        for d in self._escape_moves(blue, rx, ry, count):
            values[ESCAPE_ROUTES_SLICE.start + d] = 1.0
        # An overstay's terminal observation (count = max + 1) reads 0, like the last allowed step.
        allowance = max(self.max_shelter_steps - count, 0)
        values[SHELTER_ALLOWANCE_INDEX] = allowance / self.max_shelter_steps
        values[RUN_ROOM_INDEX] = self._run_room[blue * 8 + ((bearing + 4) & 7)]
        return np.array(values, dtype=np.float32)

    def _escape_moves(self, blue: int, rx: int, ry: int, count: int) -> list[int]:
        """The moves (0..7) from ``blue`` that are on the arena and safe from this step's touch
        by Red at ``(rx, ry)``: into a safe area without overstaying, or to range >= 2 from Red."""
        can_shelter = count < self.max_shelter_steps
        moves = []
        for d, sheltered, x, y in self._blue_steps[blue]:
            if can_shelter if sheltered else (abs(x - rx) >= 2 or abs(y - ry) >= 2):
                moves.append(d)
        return moves

    # ------------------------------------------------------------------ layout

    def _draw_starts(self, blue: int | None, red: int | None) -> tuple[int, int]:
        """Blue's and Red's starting cells; those not given (``None``) are drawn."""
        if blue is None:
            blue = self._draw_start(red, "red")
        if red is None:
            red = self._draw_start(blue, "blue")
        return blue, red

    def _draw_start(self, other: int | None, other_name: str) -> int:
        """A uniformly random cell outside the safe areas, at range >= ``min_start_range`` from
        ``other`` (if given); by rejection, with an exhaustive fallback so it always ends."""
        rng, outside, xy = self.np_random, self._outside, self._xy
        if other is None:
            return outside[int(rng.integers(len(outside)))]
        ox, oy = xy[other]
        limit = self.min_start_range
        for _ in range(32):
            cell = outside[int(rng.integers(len(outside)))]
            x, y = xy[cell]
            if abs(x - ox) >= limit or abs(y - oy) >= limit:
                return cell
        far = [c for c in outside if max(abs(xy[c][0] - ox), abs(xy[c][1] - oy)) >= limit]
        if not far:
            raise ValueError(
                f"no cell outside the safe areas is at range >= {limit} from "
                f"{other_name} {xy[other]}"
            )
        return far[int(rng.integers(len(far)))]

    # ------------------------------------------------------------------ tables

    #: What :meth:`_build_arena` and :meth:`_build_layout` make, by attribute name.
    _ARENA_TABLES = (
        "_xy",
        "_next_cell",
        "_masks",
        "_flight_room",
        "_run_room",
        "_range_scale",
        "_reward_by_range",
        "_shelter_reward",
    )
    _LAYOUT_TABLES = (
        "_area_of",
        "_outside",
        "_shelter_bearing",
        "_shelter_range",
        "_blue_steps",
        "_red_moves",
    )

    def _share(self, key: tuple, names: tuple[str, ...], build) -> None:
        """Set the tables ``names``: those of an env built alike (``key``), or ``build()``'s."""
        key = (type(self), *key)
        tables = _SHARED_TABLES.get(key)
        if tables is None:
            build()
            if len(_SHARED_TABLES) >= _MAX_SHARED_TABLES:
                _SHARED_TABLES.clear()
            _SHARED_TABLES[key] = {name: getattr(self, name) for name in names}
        else:
            self.__dict__.update(tables)

    def _build_arena(self) -> None:
        """The geometry tables of the arena: cells, moves, action masks, flight room."""
        size = self.size
        n_cells = size * size
        self._xy, self._next_cell = cell_tables(size)  # _next_cell: -1 off the arena
        self._masks: list[np.ndarray] = []  # per cell, read-only
        for cell in range(n_cells):
            mask = np.array([self._next_cell[cell * 8 + d] >= 0 for d in range(8)])
            mask.flags.writeable = False
            self._masks.append(mask)
        # Per cell * 8 + direction: the steps straight along the direction before the edge.
        self._flight_room: list[int] = []
        for x, y in self._xy:
            for dx, dy in COMPASS_STEPS:
                room = []
                if dx:
                    room.append(size - 1 - x if dx > 0 else x)
                if dy:
                    room.append(size - 1 - y if dy > 0 else y)
                self._flight_room.append(min(room))
        self._run_room = [min(room, RUN_ROOM_CAP) / RUN_ROOM_CAP for room in self._flight_room]
        self._range_scale = 1.0 / (size - 1)
        self._reward_by_range = [d / (1.0 + d) for d in range(size)]
        self._shelter_reward = size / (1.0 + size)

    def _set_areas(self, areas: tuple[tuple[int, int, int, int], ...]) -> None:
        if areas == self._areas:
            return
        self._areas = areas
        key = ("layout", self.size, self.min_start_range, areas)
        self._share(key, self._LAYOUT_TABLES, self._build_layout)

    def _build_layout(self) -> None:
        """The tables of the safe areas in use (``self._areas``)."""
        areas = self._areas
        size = self.size
        n_cells = size * size
        self._area_of = [-1] * n_cells
        bearings: list[list[int]] = []
        ranges: list[list[int]] = []
        for a, (x0, y0, w, h) in enumerate(areas):
            x1, y1 = x0 + w - 1, y0 + h - 1
            bearing_a, range_a = [], []
            for cell, (x, y) in enumerate(self._xy):
                dx = min(max(x, x0), x1) - x  # towards the area's nearest cell
                dy = min(max(y, y0), y1) - y
                if dx == 0 and dy == 0:
                    self._area_of[cell] = a
                    bearing_a.append(INSIDE)
                else:
                    bearing_a.append(sector(dx, dy))
                range_a.append(max(abs(dx), abs(dy)))
            bearings.append(bearing_a)
            ranges.append(range_a)
        self._outside = [c for c in range(n_cells) if self._area_of[c] < 0]
        self._shelter_bearing = tuple(bearings)
        self._shelter_range = tuple(ranges)
        # Per cell: Blue's moves on the arena, as (direction, into a safe area, x, y), and
        # Red's, which never enter a safe area, as (cell, x, y).
        self._blue_steps = []
        self._red_moves = []
        for cell in range(n_cells):
            steps, moves = [], []
            for d in range(8):
                c = self._next_cell[cell * 8 + d]
                if c < 0:
                    continue
                sheltered = self._area_of[c] >= 0
                steps.append((d, sheltered, *self._xy[c]))
                if not sheltered:
                    moves.append((c, *self._xy[c]))
            moves.append((cell, *self._xy[cell]))  # standing still, last
            self._blue_steps.append(steps)
            self._red_moves.append(moves)

    # ------------------------------------------------------------------ validation

    def _parse_areas(self, name: str, value: Any) -> tuple[tuple[int, int, int, int], ...]:
        """Validate two ``(x, y, width, height)`` rectangles inside the arena, not overlapping."""
        try:
            raw = [tuple(area) for area in value]
        except TypeError:
            raise ValueError(
                f"{name} must be two (x, y, width, height) rectangles, got {value!r}"
            ) from None
        if len(raw) != 2:
            raise ValueError(f"{name} must hold exactly two safe areas, got {len(raw)}")
        areas = []
        for i, area in enumerate(raw):
            if len(area) != 4 or not all(is_int(v) for v in area):
                raise ValueError(
                    f"safe area #{i} must be (x, y, width, height) integers, got {area!r}"
                )
            x, y, w, h = (int(v) for v in area)
            if w < 1 or h < 1:
                raise ValueError(f"safe area #{i} {area} must have width and height >= 1")
            if x < 0 or y < 0 or x + w > self.size or y + h > self.size:
                raise ValueError(
                    f"safe area #{i} {area} does not fit in the {self.size}x{self.size} arena"
                )
            areas.append((x, y, w, h))
        (ax, ay, aw, ah), (bx, by, bw, bh) = areas
        if ax < bx + bw and bx < ax + aw and ay < by + bh and by < ay + ah:
            raise ValueError(f"safe areas {areas[0]} and {areas[1]} overlap")
        if self.size * self.size - aw * ah - bw * bh < 2:
            raise ValueError(
                f"safe areas {areas[0]} and {areas[1]} leave fewer than 2 cells outside them "
                "for Blue and Red to start in"
            )
        return tuple(areas)

    def _cell_option(self, name: str, value: Any) -> int:
        return parse_cell(name, value, self.size, "arena")

    def _parse_options(self, options: dict[str, Any] | None) -> dict[str, Any]:
        """Validate reset options one by one; return cells as indices, ``None`` values dropped."""
        if not options:
            return {}
        unknown = set(options) - _OPTION_KEYS
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {sorted(unknown)}; expected any of {sorted(_OPTION_KEYS)}"
            )
        given: dict[str, Any] = {}
        if options.get("safe_areas") is not None:
            given["safe_areas"] = self._parse_areas("safe_areas", options["safe_areas"])
        for key in ("blue", "red"):
            if options.get(key) is not None:
                given[key] = self._cell_option(key, options[key])
        return given

    # ------------------------------------------------------------------ rendering

    def _render_text(self) -> str:
        size = self.size
        cells = [["."] * size for _ in range(size)]
        for cell, a in enumerate(self._area_of):
            if a >= 0:
                x, y = self._xy[cell]
                cells[y][x] = "#"
        for c in self._red_path[:-1]:
            x, y = self._xy[c]
            cells[y][x] = "+"
        for c in self._blue_path[:-1]:
            x, y = self._xy[c]
            cells[y][x] = "o"
        rx, ry = self._xy[self._red]
        bx, by = self._xy[self._blue]
        cells[ry][rx] = "R"
        mark = {"eliminated": "X", "overstayed": "!"}.get(self._outcome or "", "B")
        cells[by][bx] = mark
        status = (
            f"step {self._elapsed}/{self.mission_steps}  blue {(bx, by)}  red {(rx, ry)}  "
            f"range {self._range}  sheltered {self._count}/{self.max_shelter_steps}  "
            f"outcome {self._outcome or '-'}"
        )
        legend = (
            "B blue  R red  # safe area  o blue's path  + red's path  X eliminated  ! overstayed"
        )
        return f"{text_grid(cells)}\n{status}\n{legend}\n"

    def _render_rgb(self) -> np.ndarray:
        px = 32
        canvas = blank_canvas(self.size, self.size, px)
        for cell, a in enumerate(self._area_of):
            if a >= 0:
                x, y = self._xy[cell]
                fill_cell(canvas, x, y, px, (170, 225, 170))
        for c in self._red_path:
            x, y = self._xy[c]
            fill_cell(canvas, x, y, px, (255, 215, 215), margin=0.3)
        for c in self._blue_path:
            x, y = self._xy[c]
            fill_cell(canvas, x, y, px, (200, 225, 255), margin=0.3)
        rx, ry = self._xy[self._red]
        bx, by = self._xy[self._blue]
        draw_disc(canvas, rx, ry, px, (210, 40, 40), radius=0.38)
        draw_disc(canvas, bx, by, px, (30, 90, 220), radius=0.3)
        if self._outcome == "eliminated":
            draw_cross(canvas, bx, by, px, (20, 20, 20))
        elif self._outcome == "overstayed":
            draw_cross(canvas, bx, by, px, (230, 140, 0))
        draw_grid_lines(canvas, px)
        return canvas
