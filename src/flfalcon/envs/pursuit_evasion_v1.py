"""Pursuit-Evasion v1 (Teng & Tan, WI-IAT 2015, section V-B): v0's game, legal starts every
perfect Blue wins, and multi-valued situation-awareness attributes."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from flfalcon.envs import pursuit_evasion as v0
from flfalcon.envs.grid import sector
from flfalcon.envs.pursuit_evasion import (
    ENEMY_BEARING_SLICE,
    ENEMY_RANGE_INDEX,
    SHELTER_BEARING_SLICES,
    SHELTER_RANGE_SLICE,
    PursuitEvasionEnv,
)

__all__ = [
    "ATTRIBUTES",
    "ENEMY_BEARING_SLICE",
    "ENEMY_RANGE_INDEX",
    "ESCAPE_ROUTES_INDEX",
    "OBSERVATION_LABELS",
    "OBSERVATION_SIZE",
    "RUN_ROOM_INDEX",
    "SHELTER_ALLOWANCE_INDEX",
    "SHELTER_BEARING_SLICES",
    "SHELTER_LEAD_CAP",
    "SHELTER_LEAD_SLICE",
    "SHELTER_RANGE_SLICE",
    "PursuitEvasionV1Env",
]

#: ``shelter_lead`` is capped at +-3: "3 steps or more ahead (behind)".
SHELTER_LEAD_CAP = 3

# Where each attribute sits in an observation (see the class docstring). The four perception
# attributes sit where v0 has them; the rest follow, one value each.
ESCAPE_ROUTES_INDEX = 29
SHELTER_ALLOWANCE_INDEX = 30
SHELTER_LEAD_SLICE = slice(31, 33)
RUN_ROOM_INDEX = 33
OBSERVATION_SIZE = 34

#: The eight attribute types of the situation-awareness model: (name, layer).
ATTRIBUTES: tuple[tuple[str, str], ...] = (
    ("enemy_bearing", "perception"),
    ("enemy_range", "perception"),
    ("shelter_bearings", "perception"),
    ("shelter_ranges", "perception"),
    ("escape_routes", "comprehension"),
    ("shelter_allowance", "comprehension"),
    ("shelter_leads", "comprehension"),
    ("run_room", "projection"),
)

#: One name per observation component, in order (the perception part is v0's).
OBSERVATION_LABELS: tuple[str, ...] = v0.OBSERVATION_LABELS[: SHELTER_RANGE_SLICE.stop] + (
    "escape_routes",
    "shelter_allowance",
    "shelter_a_lead",
    "shelter_b_lead",
    "run_room",
)


class PursuitEvasionV1Env(PursuitEvasionEnv):
    """Blue evades a deterministic Red pursuer, using two safe areas [paper §V-B; reconstruction].

    v1 of :class:`~flfalcon.envs.pursuit_evasion.PursuitEvasionEnv`, built from every constraint
    the paper's text and figures give. **The design below -- every rule, argument
    default and attribute -- was fixed from those constraints, the exact solver and the uniformly
    random policy alone, before any learner ran on v1.** Nothing here was set on a learner's
    result.

    ## Description
    The paper gives: a Blue agent (the learner) evades a hostile Red agent that eliminates it
    by touch; there are two safe areas where Blue is safe, which Blue -- "moving constantly" --
    may enter to evade Red "but does not remain in"; Red's pursuit is deterministic; Blue acts
    in 8 compass directions; the state is a situation-awareness (SA) model of "eight types of
    multi-valued attributes" on the enemy and the terrain, 4 of perception, 3 of comprehension
    and 1 of projection, "up to around 2.86x10^10 possible states"; the feedback says how
    effective the evasion was; the success measure is "mission completion"; several systems
    reach 100 % completion (Fig. 6); a random policy completes 10-30 % [paper §V-B]. Everything
    else is a **reconstruction**, marked [choice].

    What v1 changes from v0, and why (v0's other rules already meet the paper's, and are kept):

    - **Legal starts** [choice, from Fig. 6's 100 %]: Blue starts strictly nearer than Red to
      at least one safe area. An exact solution (see Episode End) shows that a perfect Blue
      then evades for ever from *every* legal start, so the ceiling is 100 %. On v0, which
      also lets Red start between Blue and both areas, it is 94.5 %.
    - **Multi-valued attributes** [paper: "multi-valued"]: an ordinal attribute (a range, a
      count, an allowance, a lead) is one scaled value, which the agents complement-code, so
      neighbouring values are near in the fuzzy-ART sense; one-hot codes only for the bearings,
      which have no order. v0's 8 escape flags become one count, its 2 cut-off flags two
      leads, and its run room is no longer capped at 3.
    - **Mission length** [choice, set on the random policy]: 12 steps (see Episode End).

    **Arena** [choice, as v0]: a ``size`` x ``size`` grid (16 x 16, the minefield's size). A cell
    is ``(x, y)``, ``x`` the column (0 = west edge, growing east), ``y`` the row (0 = north
    edge, growing south), so north is decreasing ``y``. Chebyshev distance (``max(|dx|,
    |dy|)``, the number of 8-way moves) is "range" throughout.

    **Safe areas** [paper: two; placement and size are a choice, as v0]: two rectangles, by
    default the 3 x 3 squares ``(x, y, width, height) = (3, 10, 3, 3)`` (south-west) and
    ``(10, 3, 3, 3)`` (north-east), fixed for every trial. Red never enters a safe-area cell,
    so Blue cannot be touched there [choice: how "Blue is safe" is enforced].

    **May not stay** [paper: "does not remain in it"; the rule is a choice, as v0]: Blue may end
    at most ``max_shelter_steps`` (3) *consecutive* steps inside safe areas -- exactly enough
    to cross a 3 x 3 area. The step that would be the 4th in a row inside ends the mission as a
    failure (outcome ``"overstayed"``). Leaving resets the count; Blue may re-enter at once.

    **Red's pursuit** [paper: deterministic; the rule is a choice, as v0]: after Blue's move,
    Red takes one 8-way step (the same speed as Blue) or stands still, choosing among the cells
    on the arena and outside the safe areas the one nearest to Blue by Chebyshev distance, ties
    broken by squared Euclidean distance, then by the order N, NE, E, SE, S, SW, W, NW, stand
    still. Red moving onto Blue's cell is the touch that eliminates Blue [paper: by touch]. No
    randomness. Red is greedy, with no path planning: a safe area between the two can hold it
    up, and a perfect Blue uses that, weaving in and out of an area.

    **One step** [choice, as v0]: (1) Blue moves [paper: constantly, one of 8 directions]; if
    it lands on Red it is eliminated (it ran into Red); if it ends a ``max_shelter_steps +
    1``-th consecutive step in a safe area it has overstayed. (2) Otherwise Red moves; if Red
    lands on Blue, Blue is eliminated. (3) Otherwise, if this was step ``mission_steps``, the
    mission is completed. Since Red covers one cell a step, Blue is safe from this step's touch
    exactly when it ends its move inside a safe area or at range >= 2 from Red.

    ## Action Space
    ``Discrete(8)``: move one cell N, NE, E, SE, S, SW, W, NW (0..7, clockwise from north)
    [paper]. Blue moves every step [paper]. A move off the arena is *invalid*
    (``info["action_mask"]``); if taken anyway Blue bumps the edge and stays put, and the step
    counts (time, the safe-area count, Red's move) [choice, as v0 and the minefield]. A corner
    still leaves 3 valid moves. An action outside the space raises ``ValueError``.

    ## Observation Space
    ``Box(0, 1, (34,), float32)``: the 8 SA attribute types [paper: their number, layers and
    that they are multi-valued; which attributes, their values and encodings are choices].
    The nominal attributes (the bearings) are one-hot groups, declared in ``one_hot_groups``;
    every ordinal one is a single value scaled to [0, 1], which the agents complement-code
    [paper: "multi-valued"; choice: the scaling]. Ranges are divided by ``size - 1`` wherever
    they appear, so one unit of range reads the same in every attribute. ``observation_labels``
    names every component. "Area a/b" are the first/second safe area. All of it is computed
    after the step, from Blue's and Red's cells and Blue's count of steps in safe areas.
    The number of values is that of the default arena (``attribute_cardinalities``).

    Perception (what is there):

    1. ``enemy_bearing`` -- ``obs[0:8]``, one-hot (nominal): compass sector of Red from Blue,
       from the signs of ``(dx, dy) = red - blue``: 0 N, 1 NE, 2 E, 3 SE, 4 S, 5 SW, 6 W, 7 NW.
       **8 values.** (Red on Blue -- only in the terminal observation of an elimination --
       reads 0.)
    2. ``enemy_range`` -- ``obs[8]`` = ``range / (size - 1)``: Chebyshev range to Red, 1..15.
       **15 values** (0 only in an elimination's terminal observation).
    3. ``shelter_bearings`` -- ``obs[9:18]`` (area a) and ``obs[18:27]`` (area b), one-hot
       (nominal): the sector, from Blue, of the area's nearest cell (Blue's cell clamped into
       the rectangle), 0..7 as above, or 8 = inside it. **9 x 9 = 81 values.**
    4. ``shelter_ranges`` -- ``obs[27]`` (a), ``obs[28]`` (b) = ``d / (size - 1)``: Chebyshev
       range from Blue to the area's nearest cell, 0 (inside) .. 10 on the default layout.
       **11 x 11 = 121 values.**

    Comprehension (what it means):

    5. ``escape_routes`` -- ``obs[29]`` = ``n / 8``: the number of moves that are on the arena
       and safe from this step's touch -- they end inside a safe area without overstaying, or
       at range >= 2 from Red. An exact one-step look-ahead, counted. **9 values** (0..8).
    6. ``shelter_allowance`` -- ``obs[30]`` = ``a / max_shelter_steps``: how many more steps
       Blue may end inside safe areas, ``a = max_shelter_steps - count``; ``a =
       max_shelter_steps`` exactly when Blue is outside. **4 values** (0..3).
    7. ``shelter_leads`` -- ``obs[31]`` (a), ``obs[32]`` (b) = ``(l + 3) / 6``: who wins the
       race to the area -- ``l`` = Red's Chebyshev range to the area's nearest cell minus
       Blue's, capped to -3..3 ("3 or more steps behind / ahead"): ``l > 0`` when Blue gets
       there first, ``l < 0`` when Red stands between Blue and it. **7 x 7 = 49 values.** The
       cap [choice] is the 3-step horizon of the shelter allowance; uncapped, ``l`` runs
       -9..10 on the default layout.

    Projection (what comes next):

    8. ``run_room`` -- ``obs[33]`` = ``n / (size - 1)``: ``n`` = steps Blue can still flee
       straight away from Red (the compass direction opposite ``enemy_bearing``) before the
       arena's edge stops it -- how soon a straight flight gets cornered. **15 values**
       (0..14: Red is behind Blue, so Blue is never on the edge it flees from; 15 only in an
       elimination's terminal observation).

    **State count** (the product of the attribute cardinalities, as the paper counts "up to"):
    ``8 x 15 x 81 x 121 x 9 x 4 x 49 x 15 = 31,120,135,200 ~ 3.11 x 10^10`` on the defaults,
    9 % above the paper's "around 2.86 x 10^10"; ``state_count`` gives it for any arguments.
    Each cardinality counts the values the attribute actually takes on the arena (the tests
    enumerate every situation to check it), not a wider nominal domain. It comes this near
    because the ordinal attributes keep their whole natural range (ranges 1..15 and 0..10, the
    run room 0..14, counts 0..8 and 0..3); the one cap, on the leads, is what keeps it from
    2.5 x 10^11. Most combinations cannot occur together: every attribute derives from Blue's
    cell, Red's cell and the count, at most ``256 x 256 x 4`` situations on the default arena.

    ## Starting State
    [choice]: a **legal start** is a pair of cells for Blue and Red, both outside the safe
    areas, at range >= ``min_start_range`` (4, a quarter of the side), with Blue strictly
    nearer than Red (Chebyshev range to the area's nearest cell) to at least one safe area --
    ``shelter_leads`` has a value above the middle. On the default arena there are 37,446 legal
    starts (v0 draws from 48,246, some of which no Blue can win); each reset draws one uniformly
    (``legal_starts`` lists them). Blue therefore starts more often near a safe area, where
    more Red cells leave it the lead (27 to 202 partners a cell), and never in the two corners
    farthest from both areas, ``(0, 0)`` and ``(15, 15)``: no Red cell is farther than 10 from
    either area. The count of steps in safe areas starts at 0. The safe areas are fixed
    (``safe_areas``).

    ``reset(options=...)`` builds a scenario by hand, for this trial only:

    - ``"blue"``: Blue's cell ``(x, y)``, outside the safe areas;
    - ``"red"``: Red's cell ``(x, y)``, outside the safe areas and not on Blue;
    - ``"safe_areas"``: two ``(x, y, width, height)`` rectangles inside the arena, not
      overlapping.

    Given one of Blue and Red, the other is drawn uniformly among the cells that make a legal
    start with it; given both, they are taken as they are (any range, Red may cut Blue off).
    A bad option raises ``ValueError`` saying what is wrong (off the arena, inside a safe area,
    Red on Blue, a malformed or overlapping area, no legal start, an unknown key). A value of
    ``None`` counts as not given.

    ## Rewards
    [paper: the feedback "indicates the effectiveness of the evasive maneuvers"; the function
    is a choice, as v0], always in [0, 1]: 1 on completing the mission; 0 on elimination or
    overstaying; otherwise ``delta / (1 + delta)``: ``delta`` is the range from Red after its
    move (1..15, so 0.5..0.9375), or ``size`` while Blue is inside a safe area (16/17 ~ 0.941).

    ## Episode End
    - Termination (``terminated=True``): the mission is completed -- Blue survives
      ``mission_steps`` steps -- (outcome ``"success"``, reward 1), Blue is eliminated
      (``"eliminated"``, 0) or overstays in a safe area (``"overstayed"``, 0) [paper: mission
      completion is the success measure; its definition is a choice]. The last step
      terminates; this environment never truncates and needs no ``TimeLimit`` wrapper.
    - Stepping after the episode has ended raises ``gymnasium.error.ResetNeeded``.

    **Ceiling** (constraint 1; an exact solution of the game by backward induction over Blue's
    cell, Red's cell and the count, ``python docs/experiments/pursuit_optimal.py --version v1``
    -- a property of the rules, not a learner): from every one of the 37,446 legal starts a
    perfect Blue evades for ever, so it completes 100 % of missions of any length (the backup
    reaches its fixed point after 12 backward steps). The same holds on the smaller arenas the
    tests solve with their own copy of the rules.

    **Difficulty** (constraint 2; [choice]: set on the uniformly random valid policy alone,
    never on a learner): ``mission_steps`` is the length whose random completion rate is
    nearest the middle (20 %) of the paper's 10-30 % Monte-Carlo band. Measured on the
    defaults, 20 runs x 500 missions (run ``k``: first reset ``seed=k``, policy generator
    ``default_rng(1000 + k)``; ``python docs/experiments/pursuit_random.py --steps
    10,11,12,13,14,16``): at 12 steps, success 16.2 %, eliminated 79.2 %, overstayed 4.6 %,
    8.6 steps a mission. The same 10,000 missions at other lengths: 10 steps 32.6 %, 11 steps
    24.1 %, 13 steps 9.7 %, 14 steps 4.3 %, 16 steps 0.9 %. 11 steps (24.1 %) is 0.3 points
    farther from 20 % than 12 (16.2 %); both lie in the band. The legal starts make a random
    Blue live a little longer than on v0 (20.1 % at 11 steps there). 100 runs x 500 missions
    (``--runs 100``): 15.8 % at 12 steps, 24.3 % at 11, 9.4 % at 13.

    ## Information
    ``reset()`` and ``step()`` return a fresh dict with:

    - ``"action_mask"``: ``np.ndarray`` of 8 bools, True where the move stays on the arena.
    - ``"polarity"``: 1 if the mission was completed, or Blue ended the step inside a safe
      area, or Red is no nearer than before the step (range not reduced); 0 on elimination,
      overstaying, or when Red gained on Blue [paper: "aligned to the reward function"; the
      rule is a choice, as v0]. ``None`` after ``reset()``.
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

    env = gym.make("flfalcon/PursuitEvasion-v1", size=16, mission_steps=12,
                   max_shelter_steps=3, min_start_range=4, safe_areas=None,
                   render_mode="ansi")
    ```

    - ``size`` (16) [choice]: side of the square arena, 4 to 256 (``MAX_GRID_SIZE``); memory
      grows as the cells, not their pairs (291 MB peak RSS at 256, imports included).
    - ``mission_steps`` (12) [choice, set on the random policy]: steps Blue must survive, at
      least 1.
    - ``max_shelter_steps`` (3) [choice]: most consecutive steps Blue may end in safe areas,
      at least 1.
    - ``min_start_range`` (4) [choice]: least starting range from Red to Blue, 1 to
      ``size // 2``.
    - ``safe_areas`` (``None`` = :func:`~flfalcon.envs.pursuit_evasion.default_safe_areas`)
      [choice]: two ``(x, y, width, height)`` rectangles.
    - ``render_mode``: ``None``, ``"ansi"`` or ``"rgb_array"``, drawn as v0 draws them (text
      grid: ``B`` Blue, ``R`` Red, ``#`` safe area, ``o``/``+`` the paths, ``X`` an
      elimination, ``!`` an overstay; image: 32 px a cell).

    ## References
    - Teng, T.-H. & Tan, A.-H. (2015). Fast Reinforcement Learning under Uncertainties with
      Self-Organizing Neural Networks. IEEE/WIC/ACM WI-IAT 2015, section V-B, Figs. 6-8.
    - Endsley, M. R. (1995). Toward a Theory of Situation Awareness in Dynamic Systems. Human
      Factors 37(1) -- the perception / comprehension / projection layers.

    ## Version History
    - v1: legal starts that a perfect Blue always wins; multi-valued ordinal attributes (an
      escape-route count, shelter leads, an uncapped run room) in 34 components; 12 steps.
      The dynamics, reward, polarity and information are v0's.
    - v0: Initial version.
    """

    # ``one_hot_groups`` (the bearings) is v0's: they sit in the same components.
    #: One name per observation component (for an agent's IF-THEN rules).
    observation_labels = OBSERVATION_LABELS

    def __init__(
        self,
        size: int = 16,
        mission_steps: int = 12,
        max_shelter_steps: int = 3,
        min_start_range: int = 4,
        safe_areas: Any = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(
            size=size,
            mission_steps=mission_steps,
            max_shelter_steps=max_shelter_steps,
            min_start_range=min_start_range,
            safe_areas=safe_areas,
            render_mode=render_mode,
        )
        self.observation_space = spaces.Box(0.0, 1.0, (OBSERVATION_SIZE,), np.float32)

    # ------------------------------------------------------------------ public state

    @property
    def legal_starts(self) -> list[tuple[tuple[int, int], tuple[int, int]]]:
        """Every legal start ``(blue, red)`` on the safe areas in use, as ``(x, y)`` cells."""
        xy, outside = self._xy, self._start_cells.tolist()
        return [
            (xy[outside[b]], xy[r])
            for b in range(len(outside))
            for r in self._start_partners(b, blue=True).tolist()
        ]

    @property
    def attribute_cardinalities(self) -> dict[str, int]:
        """Number of values each SA attribute type takes on the arena (see the docstring)."""
        bearings = ranges = 1
        for a in (0, 1):
            bearings *= len(set(self._shelter_bearing[a]))
            ranges *= len(set(self._shelter_range[a]))
        return {
            "enemy_bearing": 8,
            "enemy_range": self.size - 1,
            "shelter_bearings": bearings,
            "shelter_ranges": ranges,
            "escape_routes": 8 + 1,
            "shelter_allowance": self.max_shelter_steps + 1,
            "shelter_leads": (2 * SHELTER_LEAD_CAP + 1) ** 2,
            "run_room": self.size - 1,
        }

    # ------------------------------------------------------------------ starts

    _LAYOUT_TABLES = (
        *v0.PursuitEvasionEnv._LAYOUT_TABLES,
        "_start_cells",
        "_start_xy",
        "_start_ranges",
        "_start_index",
        "_start_offsets",
        "_blue_components",
    )

    def _build_layout(self) -> None:
        super()._build_layout()
        # The legal starts of this layout, ordered by Blue's cell, then Red's: kept as each
        # Blue cell's first index into that order, and each cell's partners computed when
        # needed, so that memory grows as the cells, not as their pairs (size^4).
        outside = self._start_cells = np.array(self._outside)
        self._start_xy = np.array(self._xy)[outside]  # (cells outside, 2)
        self._start_ranges = np.array(self._shelter_range)[:, outside]  # (2, cells outside)
        self._start_index = np.full(self.size * self.size, -1)  # cell -> index among outside
        self._start_index[outside] = np.arange(outside.size)
        self._start_offsets = np.concatenate(([0], np.cumsum(self._count_partners())))
        # Per cell: the components that depend on Blue's cell alone (the shelter bearings and
        # ranges), the rest 0.0; _observation starts from a copy.
        self._blue_components = []
        for cell in range(self.size * self.size):
            values = [0.0] * OBSERVATION_SIZE
            for a in (0, 1):
                values[SHELTER_BEARING_SLICES[a].start + self._shelter_bearing[a][cell]] = 1.0
                values[SHELTER_RANGE_SLICE.start + a] = (
                    self._shelter_range[a][cell] * self._range_scale
                )
            self._blue_components.append(values)

    def _count_partners(self) -> np.ndarray:
        """How many Red cells make a legal start with each Blue cell outside, without pairs.

        Red is a partner when it is far (range >= ``min_start_range``) and Blue leads: not
        (Red's ranges to both areas <= Blue's). So the count is the far cells less the far ones
        Blue does not lead: all cells outside by their two ranges (a cumulative table), less the
        near ones, counted over the window of offsets below ``min_start_range``.
        """
        size, m = self.size, self.min_start_range
        cells = self._start_cells
        is_outside = np.zeros(size * size, dtype=bool)
        is_outside[cells] = True
        is_outside = is_outside.reshape(size, size)  # [y, x]: cell = y * size + x
        r0, r1 = (np.array(r).reshape(size, size) for r in self._shelter_range)
        table = np.zeros((r0.max() + 1, r1.max() + 1), dtype=np.int64)
        np.add.at(table, (r0[is_outside], r1[is_outside]), 1)
        not_led = table.cumsum(axis=0).cumsum(axis=1)[r0, r1]  # cells with both ranges <= mine
        near = np.zeros((size, size), dtype=np.int64)
        near_not_led = np.zeros((size, size), dtype=np.int64)
        for dy in range(1 - m, m):
            for dx in range(1 - m, m):
                here = (
                    slice(max(0, -dy), size - max(0, dy)),
                    slice(max(0, -dx), size - max(0, dx)),
                )
                there = (
                    slice(max(0, dy), size - max(0, -dy)),
                    slice(max(0, dx), size - max(0, -dx)),
                )
                neighbour = is_outside[there]
                near[here] += neighbour
                near_not_led[here] += neighbour & (r0[there] <= r0[here]) & (r1[there] <= r1[here])
        partners = (cells.size - near) - (not_led - near_not_led)
        return partners.ravel()[cells]

    def _start_mask(self, indices: np.ndarray, blue: bool) -> np.ndarray:
        """``(len(indices), cells outside)``: which cells make a legal start with each of
        ``indices`` (indices among the cells outside), as Blue's partners when ``blue``, else
        as Red's. Range >= ``min_start_range``, and Blue strictly nearer to a safe area."""
        xy, ranges = self._start_xy, self._start_ranges
        spread = np.abs(xy[indices][:, None, :] - xy[None, :, :]).max(axis=2)
        given = ranges[:, indices, None]
        leads = (given < ranges[:, None, :]) if blue else (ranges[:, None, :] < given)
        return (spread >= self.min_start_range) & leads.any(axis=0)

    def _start_partners(self, index: int, blue: bool) -> np.ndarray:
        """The cells (in order) that make a legal start with the ``index``-th cell outside."""
        mask = self._start_mask(np.array([index]), blue)[0]
        return self._start_cells[np.flatnonzero(mask)]

    def _draw_starts(self, blue: int | None, red: int | None) -> tuple[int, int]:
        """A legal start drawn uniformly; a given cell restricts it to the starts that hold it."""
        if blue is not None and red is not None:
            return blue, red
        if blue is None and red is None:
            i = int(self.np_random.integers(int(self._start_offsets[-1])))
            index = int(np.searchsorted(self._start_offsets, i, side="right")) - 1
            red = self._start_partners(index, blue=True)[i - self._start_offsets[index]]
            return int(self._start_cells[index]), int(red)
        given, name = (blue, "blue") if red is None else (red, "red")
        index = int(self._start_index[given])
        partners = [] if index < 0 else self._start_partners(index, blue=red is None).tolist()
        if not partners:
            raise ValueError(
                f"no legal start holds {name} {self._xy[given]}: no cell outside the safe "
                f"areas is at range >= {self.min_start_range} from it with Blue strictly "
                "nearer than Red to a safe area"
            )
        drawn = partners[int(self.np_random.integers(len(partners)))]
        return (given, drawn) if red is None else (drawn, given)

    # ------------------------------------------------------------------ attributes

    def _observation(self, blue: int, red: int, count: int) -> np.ndarray:
        """The SA attributes of Blue at ``blue``, Red at ``red``, ``count`` steps sheltered."""
        values = self._blue_components[blue][:]
        bx, by = self._xy[blue]
        rx, ry = self._xy[red]
        bearing = sector(rx - bx, ry - by)
        values[bearing] = 1.0
        values[ENEMY_RANGE_INDEX] = max(abs(rx - bx), abs(ry - by)) * self._range_scale
        cap = SHELTER_LEAD_CAP
        for a in (0, 1):
            ranges = self._shelter_range[a]
            lead = min(max(ranges[red] - ranges[blue], -cap), cap)
            values[SHELTER_LEAD_SLICE.start + a] = (lead + cap) / (2 * cap)
        values[ESCAPE_ROUTES_INDEX] = len(self._escape_moves(blue, rx, ry, count)) / 8
        # An overstay's terminal observation (count = max + 1) reads 0, like the last allowed step.
        allowance = max(self.max_shelter_steps - count, 0)
        values[SHELTER_ALLOWANCE_INDEX] = allowance / self.max_shelter_steps
        room = self._flight_room[blue * 8 + ((bearing + 4) & 7)]
        values[RUN_ROOM_INDEX] = room * self._range_scale
        return np.array(values, dtype=np.float32)
