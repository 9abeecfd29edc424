"""Pursuit-Evasion v1 (flfalcon.envs.pursuit_evasion_v1) on hand-built scenarios, and the
three constraints of issue 16 that a test can pin: every legal start is winnable (an exact
solution of the game), the random policy completes 10-30 % of missions, and the state count.

Coordinates: a cell is (x, y), x = column (east +), y = row (south +), so north is -y.
Actions and sectors: 0 = N, 1 = NE, 2 = E, 3 = SE, 4 = S, 5 = SW, 6 = W, 7 = NW.
Default safe areas: A = x 3..5, y 10..12 (south-west); B = x 10..12, y 3..5 (north-east).
The rules shared with v0 are worked out by v0's tests' reference functions, imported here.
"""

from __future__ import annotations

import json
import tracemalloc
import warnings
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import flfalcon  # noqa: F401  (registers the ids)
from episode_records import run_trials, same_record
from flfalcon.envs import PURSUIT_EVASION_ID, PURSUIT_EVASION_V1_ID, register_environments
from flfalcon.envs.pursuit_evasion import default_safe_areas
from flfalcon.envs.pursuit_evasion_v1 import (
    ATTRIBUTES,
    OBSERVATION_LABELS,
    OBSERVATION_SIZE,
    PursuitEvasionV1Env,
)
from test_pursuit_evasion import (
    AREAS,
    PNG_MAGIC,
    STEPS,
    area_cells,
    chebyshev,
    in_areas,
    on_arena,
    place,
    reference_red_step,
    sector,
)

N, NE, E, SE, S, SW, W, NW = range(8)


# --------------------------------------------------------------------------- reference rules
# Worked out from coordinates alone, independently of the env's tables.


def shelter_range(cell, area) -> int:
    return min(chebyshev(cell, c) for c in area_cells(area))


def is_legal_start(blue, red, areas=AREAS, min_range=4) -> bool:
    """Both outside the areas, at range >= min_range, Blue strictly nearer to some area."""
    return (
        not in_areas(blue, areas)
        and not in_areas(red, areas)
        and chebyshev(blue, red) >= min_range
        and any(shelter_range(blue, a) < shelter_range(red, a) for a in areas)
    )


def reference_legal_starts(size=16, areas=AREAS, min_range=4):
    cells = [(x, y) for y in range(size) for x in range(size)]
    outside = [c for c in cells if not in_areas(c, areas)]
    ranges = {c: [shelter_range(c, a) for a in areas] for c in outside}
    return [
        (b, r)
        for b in outside
        for r in outside
        if chebyshev(b, r) >= min_range
        and any(x < y for x, y in zip(ranges[b], ranges[r], strict=True))
    ]


def safe_moves(blue, red, count, areas=AREAS, size=16, k=3) -> int:
    """How many moves end on the arena and safe from this step's touch."""
    n = 0
    for dx, dy in STEPS:
        dest = (blue[0] + dx, blue[1] + dy)
        if on_arena(dest, size) and (
            count + 1 <= k if in_areas(dest, areas) else chebyshev(dest, red) >= 2
        ):
            n += 1
    return n


def reference_observation(blue, red, count, areas=AREAS, size=16, k=3):
    obs = np.zeros(OBSERVATION_SIZE, dtype=np.float32)
    bearing = sector(red[0] - blue[0], red[1] - blue[1])
    obs[bearing] = 1.0
    obs[8] = chebyshev(blue, red) / (size - 1)
    for a, area in enumerate(areas):
        cells = area_cells(area)
        nearest = min(cells, key=lambda c: (c[0] - blue[0]) ** 2 + (c[1] - blue[1]) ** 2)
        index = 8 if blue in cells else sector(nearest[0] - blue[0], nearest[1] - blue[1])
        obs[9 + 9 * a + index] = 1.0
        obs[27 + a] = shelter_range(blue, area) / (size - 1)
        lead = min(max(shelter_range(red, area) - shelter_range(blue, area), -3), 3)
        obs[31 + a] = (lead + 3) / 6
    obs[29] = safe_moves(blue, red, count, areas, size, k) / 8
    obs[30] = max(k - count, 0) / k
    fx, fy = STEPS[(bearing + 4) % 8]
    room, cell = 0, blue
    while on_arena((cell[0] + fx, cell[1] + fy), size):
        room, cell = room + 1, (cell[0] + fx, cell[1] + fy)
    obs[33] = room / (size - 1)
    return obs


# --------------------------------------------------------------------------- API conformance


def test_check_env_passes_on_the_unwrapped_env_with_warnings_as_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(PURSUIT_EVASION_V1_ID)  # the latest version: no deprecation warning
        check_env(env.unwrapped)


def test_check_env_passes_on_the_made_env():
    env = gym.make(PURSUIT_EVASION_V1_ID, render_mode="ansi")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*different from the unwrapped.*")
        check_env(env)


def test_registration_is_idempotent_adds_no_time_limit_and_keeps_v0():
    register_environments()
    register_environments()
    spec = gym.spec(PURSUIT_EVASION_V1_ID)
    assert spec.entry_point == "flfalcon.envs.pursuit_evasion_v1:PursuitEvasionV1Env"
    assert spec.max_episode_steps is None
    env = gym.make(PURSUIT_EVASION_V1_ID, size=10, mission_steps=5, min_start_range=3)
    wrapper = env
    while wrapper is not env.unwrapped:
        assert not isinstance(wrapper, gym.wrappers.TimeLimit)
        wrapper = wrapper.env
    inner = env.unwrapped
    assert isinstance(inner, PursuitEvasionV1Env)
    assert (inner.size, inner.mission_steps, inner.min_start_range) == (10, 5, 3)
    assert inner.safe_areas == default_safe_areas(10)
    with pytest.warns(DeprecationWarning, match="upgrading to version `v1`"):
        v0 = gym.make(PURSUIT_EVASION_ID)  # Gymnasium's notice that a newer version exists
    assert type(v0.unwrapped).__name__ == "PursuitEvasionEnv"
    assert v0.observation_space.shape == (41,)


def test_spaces_metadata_defaults_and_labels():
    env = PursuitEvasionV1Env()
    assert env.observation_space == gym.spaces.Box(0.0, 1.0, (34,), np.float32)
    assert env.action_space == gym.spaces.Discrete(8)
    assert set(env.metadata["render_modes"]) == {"ansi", "rgb_array"}
    assert (env.size, env.mission_steps, env.max_shelter_steps, env.min_start_range) == (
        16,
        12,
        3,
        4,
    )
    assert env.safe_areas == AREAS
    assert env.one_hot_groups == ((0, 8), (9, 18), (18, 27))
    assert env.observation_labels == OBSERVATION_LABELS
    assert len(OBSERVATION_LABELS) == 34 == len(set(OBSERVATION_LABELS))
    assert OBSERVATION_LABELS[8:9] == ("enemy_range",)
    assert OBSERVATION_LABELS[27:] == (
        "shelter_a_range",
        "shelter_b_range",
        "escape_routes",
        "shelter_allowance",
        "shelter_a_lead",
        "shelter_b_lead",
        "run_room",
    )


def test_the_falcon_encoder_complement_codes_every_ordinal_attribute_and_copies_bearings():
    from flfalcon.agents.encoding import ObservationEncoder

    env = gym.make(PURSUIT_EVASION_V1_ID)
    encoder = ObservationEncoder.for_env(env)
    assert encoder.size == 2 * 8 + 26  # 8 ordinal values and their complements, 3 one-hots
    obs, _ = env.reset(options={"blue": (8, 8), "red": (8, 3)})
    state = encoder.encode(obs)
    ordinal = obs[27:34].tolist()
    assert state[:8].tolist() == pytest.approx([obs[8], *ordinal])
    assert state[8:16].tolist() == pytest.approx([1 - v for v in [obs[8], *ordinal]])
    assert state[16:].tolist() == obs[:8].tolist() + obs[9:27].tolist()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"size": 3}, "size must be an integer from 4 to 256"),
        ({"mission_steps": 0}, "mission_steps must be an integer >= 1"),
        ({"max_shelter_steps": 0}, "max_shelter_steps must be an integer >= 1"),
        ({"min_start_range": 9}, "min_start_range must be an integer from 1 to 8"),
        ({"render_mode": "human"}, "render_mode must be None or one of"),
        ({"safe_areas": [(1, 1, 2, 2)]}, "must hold exactly two safe areas, got 1"),
    ],
)
def test_constructor_rejects_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PursuitEvasionV1Env(**kwargs)


def test_info_holds_every_documented_key():
    env = PursuitEvasionV1Env()
    _, info = place(env, (8, 8), (8, 2))
    assert set(info) == {
        "action_mask",
        "polarity",
        "outcome",
        "range",
        "blue",
        "red",
        "shelter_steps",
        "elapsed",
    }
    assert info["polarity"] is None and info["outcome"] is None
    assert info["action_mask"].dtype == np.bool_ and info["action_mask"].shape == (8,)
    assert (info["range"], info["blue"], info["red"], info["elapsed"]) == (6, (8, 8), (8, 2), 0)


def test_step_before_reset_and_after_the_end_needs_a_reset():
    env = PursuitEvasionV1Env()
    with pytest.raises(ResetNeeded):
        env.step(N)
    place(env, (8, 8), (8, 7))
    assert env.step(N)[2]
    with pytest.raises(ResetNeeded):
        env.step(N)


# --------------------------------------------------------------------------- the action mask


def test_action_mask_marks_moves_that_stay_on_the_arena():
    env = PursuitEvasionV1Env()
    _, info = place(env, (0, 7), (8, 8))  # SW, W, NW leave the arena
    np.testing.assert_array_equal(info["action_mask"], [1, 1, 1, 1, 1, 0, 0, 0])
    _, info = place(env, (15, 15), (8, 8))  # only N, W, NW stay on
    np.testing.assert_array_equal(info["action_mask"], [1, 0, 0, 0, 0, 0, 1, 1])
    _, info = place(env, (6, 11), (9, 9))  # safe areas and Red do not mask
    assert info["action_mask"].all()


def test_blue_moves_constantly_and_an_invalid_move_bumps_the_edge():
    env = PursuitEvasionV1Env()
    place(env, (8, 8), (0, 15))
    for action in range(8):
        before = env.blue
        _, _, _, _, info = env.step(action)
        assert info["blue"] == (before[0] + STEPS[action][0], before[1] + STEPS[action][1])
    place(env, (0, 7), (8, 7))
    _, _, terminated, _, info = env.step(W)
    assert (info["blue"], info["red"], info["elapsed"], terminated) == ((0, 7), (7, 7), 1, False)


# --------------------------------------------------------------------------- Red's rule


def test_red_steps_by_chebyshev_then_euclid_and_never_into_a_safe_area():
    env = PursuitEvasionV1Env()
    place(env, (8, 8), (4, 4))
    assert env.step(E)[4]["red"] == (5, 5)  # SE ties E on range, wins on Euclid
    place(env, (7, 8), (4, 8))
    assert env.step(E)[4]["red"] == (5, 8)  # E, NE and SE all leave range 3; E is nearest
    place(env, (4, 9), (4, 7))
    assert env.step(S)[4]["red"] == (4, 8)  # Blue into A at (4, 10)
    _, _, terminated, _, info = env.step(S)  # (4, 11): Red stops at A's edge
    assert (info["red"], terminated) == ((4, 9), False)


def test_red_follows_the_reference_rule_on_random_missions():
    env = PursuitEvasionV1Env()
    previous, checked = None, 0
    for entry in run_trials(env, 300, seed=5, policy_seed=6):
        info = entry[-1]
        if len(entry) == 5:
            ran_into_red = info["outcome"] == "eliminated" and info["blue"] == previous["red"]
            if ran_into_red or info["outcome"] == "overstayed":  # Red does not move
                expected = previous["red"]
            else:
                expected = reference_red_step(previous["red"], info["blue"])
            assert info["red"] == expected, (previous, info)
            checked += 1
        previous = info
    assert checked > 1000


@pytest.mark.parametrize(
    ("size", "areas"),
    [(16, AREAS), (9, ((0, 0, 2, 2), (4, 3, 3, 2)))],
    ids=["default", "9x9"],
)
def test_red_steps_as_the_reference_rule_from_every_cell_towards_every_cell(size, areas):
    """Every (Red, Blue) pair, Red outside the safe areas: the env's step (which takes the
    step along Blue's offset where Red may) against the rule worked out from coordinates."""
    env = PursuitEvasionV1Env(size=size, min_start_range=2, safe_areas=areas)
    cells = [(x, y) for y in range(size) for x in range(size)]
    index = {cell: cell[1] * size + cell[0] for cell in cells}
    blocked = 0  # pairs whose step along Blue's offset lands in a safe area
    for red in cells:
        if in_areas(red, areas):
            continue
        for blue in cells:
            if blue == red:
                continue
            towards = (red[0] + np.sign(blue[0] - red[0]), red[1] + np.sign(blue[1] - red[1]))
            blocked += in_areas(towards, areas)
            want = reference_red_step(red, blue, areas, size)
            assert env._xy[env._red_step(index[red], index[blue])] == want, (red, blue)
    assert blocked > 100  # the rule's own search, not only the straight step, was checked


def test_observations_match_the_reference_in_random_states():
    """Random (Blue, Red, sheltered steps) states, Blue inside the safe areas too."""
    env = PursuitEvasionV1Env()
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    cells = [(x, y) for y in range(16) for x in range(16)]
    inside = 0
    for _ in range(3000):
        blue, red = (cells[i] for i in rng.choice(len(cells), 2, replace=False))
        if in_areas(red, AREAS):
            continue
        count = int(rng.integers(0, 5)) if in_areas(blue, AREAS) else 0
        inside += in_areas(blue, AREAS)
        obs = env._observation(blue[1] * 16 + blue[0], red[1] * 16 + red[0], count)
        want = reference_observation(blue, red, count)
        np.testing.assert_allclose(obs, want, rtol=1e-6, err_msg=str((blue, red, count)))
    assert inside > 50


# --------------------------------------------------------------------------- the endings


def test_red_eliminates_blue_by_touch():
    env = PursuitEvasionV1Env()
    place(env, (8, 8), (8, 5))
    _, _, terminated, _, info = env.step(N)  # (8, 7): Red to (8, 6), range 1
    assert (terminated, info["range"], info["polarity"]) == (False, 1, 0)
    obs, reward, terminated, truncated, info = env.step(E)  # (9, 7): Red steps onto Blue
    assert (reward, terminated, truncated, info["outcome"]) == (0.0, True, False, "eliminated")
    assert info["blue"] == info["red"] == (9, 7) and info["polarity"] == 0
    assert obs in env.observation_space


def test_blue_running_into_red_is_eliminated():
    env = PursuitEvasionV1Env()
    place(env, (8, 8), (8, 7))
    _, reward, terminated, _, info = env.step(N)
    assert (reward, terminated, info["outcome"], info["red"]) == (0.0, True, "eliminated", (8, 7))


def test_blue_is_safe_in_an_area_but_may_not_remain_in_it():
    env = PursuitEvasionV1Env()
    place(env, (6, 11), (6, 10))  # Red adjacent, north of Blue
    _, reward, terminated, _, info = env.step(W)  # into A at (5, 11), next to Red
    assert (terminated, info["red"], info["range"]) == (False, (6, 11), 1)
    assert reward == pytest.approx(16 / 17) and info["polarity"] == 1
    place(env, (2, 11), (15, 0))
    for _ in range(3):
        _, _, terminated, _, info = env.step(E)
        assert not terminated
    assert info["shelter_steps"] == 3
    obs, reward, terminated, _, info = env.step(W)  # a 4th step in a row inside
    assert (reward, terminated, info["outcome"], info["polarity"]) == (0.0, True, "overstayed", 0)
    assert obs in env.observation_space


def test_surviving_the_mission_completes_it():
    env = PursuitEvasionV1Env(mission_steps=3)
    place(env, (8, 8), (8, 6))
    for _ in range(2):
        _, reward, terminated, _, info = env.step(S)
        assert not terminated and reward == pytest.approx(2 / 3)  # range 2 kept
    _, reward, terminated, truncated, info = env.step(S)
    assert (reward, terminated, truncated, info["outcome"], info["polarity"]) == (
        1.0,
        True,
        False,
        "success",
        1,
    )


def test_elimination_on_the_last_step_is_not_a_success():
    env = PursuitEvasionV1Env(mission_steps=1)
    place(env, (8, 8), (8, 6))
    _, reward, _, _, info = env.step(N)
    assert (reward, info["outcome"]) == (0.0, "eliminated")


def test_rewards_stay_in_the_unit_interval_and_the_env_never_truncates():
    env = PursuitEvasionV1Env()
    for entry in run_trials(env, 300, seed=3, policy_seed=4):
        if len(entry) == 5:
            _, reward, terminated, truncated, info = entry
            assert 0.0 <= reward <= 1.0 and not truncated and info["polarity"] in (0, 1)
            if terminated:
                assert reward == (1.0 if info["outcome"] == "success" else 0.0)


# --------------------------------------------------------------------------- attributes

SECTOR_REDS = {N: (8, 3), NE: (9, 0), E: (13, 8), SE: (11, 11), S: (8, 14), SW: (2, 13)}
SECTOR_REDS |= {W: (1, 8), NW: (4, 4)}


@pytest.mark.parametrize("bearing", range(8))
def test_enemy_bearing_is_one_hot_in_all_eight_sectors_and_range_is_scaled(bearing):
    env = PursuitEvasionV1Env()
    obs, info = place(env, (8, 8), SECTOR_REDS[bearing])
    assert obs[0:8].sum() == 1.0 and int(np.argmax(obs[0:8])) == bearing
    assert obs[8] == pytest.approx(info["range"] / 15)


def test_shelter_bearings_are_one_hot_and_ranges_scaled():
    env = PursuitEvasionV1Env()
    obs, _ = place(env, (8, 8), (15, 15))
    # A's nearest cell (5, 10): SW, range 3; B's (10, 5): NE, range 3.
    assert int(np.argmax(obs[9:18])) == SW and int(np.argmax(obs[18:27])) == NE
    np.testing.assert_allclose(obs[27:29], [3 / 15, 3 / 15])
    obs, _ = place(env, (0, 0), (15, 15))  # A's nearest (3, 10): range 10, the farthest
    assert int(np.argmax(obs[9:18])) == SE and obs[27] == pytest.approx(10 / 15)
    obs, _ = place(env, (2, 11), (15, 0))
    obs, _, _, _, _ = env.step(E)  # (3, 11): inside A
    assert obs[9 + 8] == 1.0 and obs[9:17].sum() == 0.0 and obs[27] == 0.0


@pytest.mark.parametrize(
    ("blue", "red", "routes"),
    [
        ((8, 8), (0, 0), 8),  # Red far: every move
        ((8, 8), (8, 6), 5),  # N, NE, NW end next to Red
        ((6, 11), (6, 10), 5),  # W, SW, NW into A; S, SE at range 2
        ((0, 0), (15, 15), 3),  # a corner: 3 moves on the arena
        ((8, 15), (8, 14), 0),  # on the edge under Red: every move ends next to it
    ],
)
def test_escape_routes_count_the_moves_safe_from_this_steps_touch(blue, red, routes):
    env = PursuitEvasionV1Env()
    obs, _ = place(env, blue, red)
    assert obs[29] == pytest.approx(routes / 8)


def test_escape_routes_and_allowance_inside_a_safe_area():
    env = PursuitEvasionV1Env()
    obs, _ = place(env, (2, 11), (15, 0))
    assert obs[30] == 1.0
    for step in (1, 2, 3):
        obs, _, _, _, _ = env.step(E)
        assert obs[30] == pytest.approx((3 - step) / 3)
    # At (5, 11) with no allowance left only the moves out of A are routes: NE, E, SE.
    assert obs[29] == pytest.approx(3 / 8)
    obs, _, _, _, _ = env.step(E)  # out: the allowance is whole again
    assert obs[30] == 1.0


@pytest.mark.parametrize(
    ("blue", "red", "leads"),
    [
        ((8, 8), (8, 3), (3, -1)),  # A: Red 7 - Blue 3 = 4, capped; B: Red 2 - 3
        ((8, 8), (4, 8), (-1, 3)),  # A: Red 2 - 3; B: Red 6 - 3
        ((8, 8), (13, 2), (3, -2)),  # A: Red 8 - 3, capped; B: Red 1 - 3
        ((8, 8), (8, 13), (0, 3)),  # A: Red 3 - 3, level; B: Red 8 - 3, capped
        ((15, 15), (6, 12), (-3, -3)),  # A: Red 1 - Blue 10, B: Red 7 - Blue 10: both capped
    ],
)
def test_shelter_leads_say_who_wins_the_race_to_each_area(blue, red, leads):
    env = PursuitEvasionV1Env()
    obs, _ = place(env, blue, red)
    for a in (0, 1):
        lead = shelter_range(red, AREAS[a]) - shelter_range(blue, AREAS[a])
        assert min(max(lead, -3), 3) == leads[a]  # the hand-worked value
        assert obs[31 + a] == pytest.approx((leads[a] + 3) / 6)


@pytest.mark.parametrize(
    ("blue", "red", "room"),
    [
        ((8, 8), (8, 3), 7),  # flee S: 7 cells, no cap
        ((8, 14), (8, 3), 1),
        ((8, 15), (8, 3), 0),  # on the edge
        ((1, 1), (0, 0), 14),  # flee SE from Red in the corner: the most there is
        ((1, 13), (8, 8), 1),  # Red NE, flee SW: x room 1, y room 2 -> 1
        ((13, 8), (2, 8), 2),
    ],
)
def test_run_room_counts_steps_of_straight_flight_before_the_edge(blue, red, room):
    env = PursuitEvasionV1Env()
    obs, _ = place(env, blue, red)
    assert obs[33] == pytest.approx(room / 15)


def test_observations_match_the_reference_on_random_missions():
    env = PursuitEvasionV1Env()
    for entry in run_trials(env, 200, seed=11, policy_seed=12):
        obs, info = entry[0], entry[-1]
        want = reference_observation(info["blue"], info["red"], info["shelter_steps"])
        np.testing.assert_allclose(obs, want, rtol=1e-6, err_msg=json.dumps(info, default=str))
        assert obs in env.observation_space


def test_reward_and_polarity_follow_the_range():
    env = PursuitEvasionV1Env()
    place(env, (8, 8), (8, 3))
    _, reward, _, _, info = env.step(S)  # Red to (8, 4): range 5, was 5
    assert (reward, info["polarity"]) == (pytest.approx(5 / 6), 1)
    _, reward, _, _, info = env.step(N)  # Red to (8, 5): range 3
    assert (reward, info["polarity"]) == (pytest.approx(3 / 4), 0)


# --------------------------------------------------------------------------- constraint 3


def test_eight_attribute_types_four_three_one_and_the_state_count():
    assert [name for name, _ in ATTRIBUTES] == list(PursuitEvasionV1Env().attribute_cardinalities)
    assert Counter(layer for _, layer in ATTRIBUTES) == {
        "perception": 4,
        "comprehension": 3,
        "projection": 1,
    }
    env = PursuitEvasionV1Env()
    assert list(env.attribute_cardinalities.values()) == [8, 15, 81, 121, 9, 4, 49, 15]
    assert env.state_count == 8 * 15 * 81 * 121 * 9 * 4 * 49 * 15 == 31_120_135_200
    assert abs(env.state_count / 2.86e10 - 1) < 0.10  # the paper: "around 2.86 x 10^10"


def test_each_cardinality_is_the_number_of_values_the_attribute_takes():
    """Enumerate every situation of the default arena (Blue anywhere, Red outside the areas,
    every count Blue can have there) and count the distinct values of each attribute."""
    env = PursuitEvasionV1Env()
    env.reset(seed=0)
    size, k = env.size, env.max_shelter_steps
    cells = [(x, y) for y in range(size) for x in range(size)]
    columns = {
        "enemy_bearing": slice(0, 8),
        "enemy_range": slice(8, 9),
        "shelter_bearings": (slice(9, 18), slice(18, 27)),
        "shelter_ranges": (slice(27, 28), slice(28, 29)),
        "escape_routes": slice(29, 30),
        "shelter_allowance": slice(30, 31),
        "shelter_leads": (slice(31, 32), slice(32, 33)),
        "run_room": slice(33, 34),
    }
    seen = {name: [set(), set()] for name in columns}
    for blue in cells:
        counts = range(1, k + 1) if in_areas(blue, AREAS) else (0,)
        b = blue[1] * size + blue[0]
        for red in cells:
            if red == blue or in_areas(red, AREAS):
                continue
            r = red[1] * size + red[0]
            for count in counts:
                obs = env._observation(b, r, count)
                for name, where in columns.items():
                    for i, part in enumerate(where if isinstance(where, tuple) else (where,)):
                        seen[name][i].add(obs[part].tobytes())
    taken = {name: len(a) * max(len(b), 1) for name, (a, b) in seen.items()}
    assert taken == env.attribute_cardinalities


# --------------------------------------------------------------------------- starts and seeding


def test_legal_starts_are_exactly_the_reference_rule():
    env = PursuitEvasionV1Env()
    env.reset(seed=0)
    assert sorted(env.legal_starts) == sorted(reference_legal_starts())
    assert len(env.legal_starts) == 37_446


@pytest.mark.parametrize(
    ("size", "areas", "min_range"),
    [
        (6, ((0, 0, 2, 2), (4, 3, 2, 3)), 1),
        (9, ((1, 5, 3, 2), (6, 0, 2, 4)), 3),
        (12, ((0, 9, 3, 3), (9, 0, 3, 3)), 6),
    ],
)
def test_the_legal_starts_of_any_arena_are_counted_and_drawn_by_the_reference_rule(
    size, areas, min_range
):
    # Counted per Blue cell without listing the pairs; drawn as the pairs listed in order.
    env = PursuitEvasionV1Env(size=size, safe_areas=areas, min_start_range=min_range)
    env.reset(seed=0)
    pairs = reference_legal_starts(size, areas, min_range)
    assert env.legal_starts == pairs  # Blue's cell (row by row), then Red's
    assert int(env._start_offsets[-1]) == len(pairs)
    n = len(pairs)
    for seed in range(20):
        env.reset(seed=seed)
        i = int(np.random.default_rng(seed).integers(n))  # the draw reset makes
        assert (env.blue, env.red) == pairs[i]


def test_building_a_64_cell_arena_does_not_list_its_pairs_of_cells():
    # A (cells outside)^2 table of pairs: 1.3 GB peak at size 64, more than 6 GB at 96.
    tracemalloc.start()
    try:
        PursuitEvasionV1Env(size=64).reset(seed=0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100e6


def test_random_starts_are_legal_and_spread_over_the_legal_starts():
    env = PursuitEvasionV1Env()
    env.reset(seed=0)
    pairs = set()
    for _ in range(400):
        _, info = env.reset()
        assert is_legal_start(info["blue"], info["red"]) and info["shelter_steps"] == 0
        pairs.add((info["blue"], info["red"]))
    assert len(pairs) > 390


def test_a_given_cell_draws_the_other_among_its_legal_partners():
    env = PursuitEvasionV1Env()
    env.reset(seed=0)
    for _ in range(50):
        _, info = env.reset(options={"blue": (1, 1)})  # far from both areas
        assert info["blue"] == (1, 1) and is_legal_start((1, 1), info["red"])
        _, info = env.reset(options={"red": (4, 9)})  # right next to A
        assert info["red"] == (4, 9) and is_legal_start(info["blue"], (4, 9))
    _, info = place(env, (0, 0), (2, 2))  # both given: taken as they are, though Red cuts off
    assert (info["blue"], info["red"], info["range"]) == ((0, 0), (2, 2), 2)


def test_no_legal_start_for_a_given_cell_raises():
    env = PursuitEvasionV1Env()
    env.reset(seed=0)
    # (0, 0) is at range 10 from both areas, and no Red cell is farther from either: Blue
    # never starts in the two corners farthest from both areas.
    assert {b for b, _ in env.legal_starts} >= {(1, 0), (0, 1), (14, 15)}
    assert not {(0, 0), (15, 15)} & {b for b, _ in env.legal_starts}
    with pytest.raises(ValueError, match=r"no legal start holds blue \(0, 0\)"):
        env.reset(options={"blue": (0, 0)})
    with pytest.raises(ResetNeeded):
        env.step(N)


def test_same_seed_gives_the_same_missions():
    first = run_trials(PursuitEvasionV1Env(), 30, seed=7, policy_seed=1)
    second = run_trials(PursuitEvasionV1Env(), 30, seed=7, policy_seed=1)
    other = run_trials(PursuitEvasionV1Env(), 30, seed=8, policy_seed=1)
    assert same_record(first, second)
    assert not same_record(first, other)


def test_given_safe_areas_hold_for_that_trial_only_with_their_own_legal_starts():
    env = PursuitEvasionV1Env()
    areas = [(0, 0, 2, 2), (13, 13, 3, 3)]
    obs, info = env.reset(seed=0, options={"safe_areas": areas})
    assert env.safe_areas == tuple(areas) and is_legal_start(info["blue"], info["red"], areas)
    np.testing.assert_allclose(obs, reference_observation(info["blue"], info["red"], 0, areas))
    assert sorted(env.legal_starts) == sorted(reference_legal_starts(areas=areas))
    env.reset()
    assert env.safe_areas == AREAS and len(env.legal_starts) == 37_446


def test_an_env_built_like_another_shares_its_tables_and_one_built_otherwise_does_not():
    first = PursuitEvasionV1Env()
    other_areas = ((0, 0, 2, 2), (13, 13, 3, 3))
    other = PursuitEvasionV1Env(safe_areas=other_areas)
    again = PursuitEvasionV1Env()
    assert again._red_moves is first._red_moves and again._next_cell is first._next_cell
    assert other._red_moves is not first._red_moves and other._next_cell is first._next_cell
    smaller = PursuitEvasionV1Env(size=9, min_start_range=2)
    assert smaller._next_cell is not first._next_cell
    for env, areas in ((again, AREAS), (other, other_areas), (first, AREAS)):
        obs, info = env.reset(seed=4)
        assert is_legal_start(info["blue"], info["red"], areas)
        want = reference_observation(info["blue"], info["red"], 0, areas)
        np.testing.assert_allclose(obs, want, rtol=1e-6)
    # A reset's own safe areas, then the env's defaults again.
    obs, info = first.reset(seed=1, options={"safe_areas": other_areas})
    np.testing.assert_allclose(
        obs, reference_observation(info["blue"], info["red"], 0, other_areas)
    )
    assert first._red_moves is other._red_moves
    first.reset(seed=1)
    assert first._red_moves is again._red_moves and len(first.legal_starts) == 37_446


# --------------------------------------------------------------------------- constraint 1


def solve_for_ever(size, areas, k=3):
    """An exact solution from the reference rules alone: the (blue, red, count) states from
    which some Blue policy survives for ever (the backup's greatest fixed point), as a dict
    of sets of cells. Blue moves (staying on the arena), then Red replies by its rule."""
    cells = [(x, y) for y in range(size) for x in range(size)]
    reds = [c for c in cells if not in_areas(c, areas)]
    moves = {
        b: [d for d in ((b[0] + dx, b[1] + dy) for dx, dy in STEPS) if on_arena(d, size)]
        for b in cells
    }
    reply = {(r, b): reference_red_step(r, b, areas, size) for r in reds for b in cells}
    alive = {(b, r, c) for b in cells for r in reds if r != b for c in range(k + 1)}
    while True:
        kept = set()
        for b, r, c in alive:
            for b2 in moves[b]:
                c2 = c + 1 if in_areas(b2, areas) else 0
                if b2 == r or c2 > k:
                    continue
                r2 = reply[(r, b2)]
                if r2 != b2 and (b2, r2, c2) in alive:
                    kept.add((b, r, c))
                    break
        if kept == alive:
            return alive
        alive = kept


@pytest.mark.parametrize(("size", "min_range"), [(6, 2), (8, 4)], ids=["6x6", "8x8"])
def test_a_perfect_blue_evades_for_ever_from_every_legal_start_on_a_small_arena(size, min_range):
    env = PursuitEvasionV1Env(size=size, min_start_range=min_range)
    env.reset(seed=0)
    areas = env.safe_areas
    winnable = solve_for_ever(size, areas)
    starts = env.legal_starts
    assert starts and sorted(starts) == sorted(reference_legal_starts(size, areas, min_range))
    lost = [(b, r) for b, r in starts if (b, r, 0) not in winnable]
    assert lost == []
    # The solver can fail: of the starts v0 also allows, where Red cuts Blue off from both
    # areas, some are lost whatever Blue does.
    cells = [(x, y) for y in range(size) for x in range(size)]
    cut_off = [
        (b, r)
        for b in cells
        for r in cells
        if not (in_areas(b, areas) or in_areas(r, areas) or is_legal_start(b, r, areas, min_range))
        and chebyshev(b, r) >= min_range
    ]
    assert cut_off and any((b, r, 0) not in winnable for b, r in cut_off)


# --------------------------------------------------------------------------- constraint 2


def test_uniformly_random_valid_policy_completes_10_to_30_percent_of_missions():
    """20 runs x 100 missions on fixed seeds, the difficulty target (measured: 15.6 %)."""
    outcomes = {"success": 0, "eliminated": 0, "overstayed": 0}
    for run in range(20):
        for entry in run_trials(PursuitEvasionV1Env(), 100, seed=run, policy_seed=1000 + run):
            if len(entry) == 5 and entry[2]:
                outcomes[entry[4]["outcome"]] += 1
    missions = sum(outcomes.values())
    assert missions == 2000
    rate = outcomes["success"] / missions
    print(f"\nrandom valid policy, 2000 missions: {outcomes}, success rate {rate:.3f}")
    assert 0.10 <= rate <= 0.30


# --------------------------------------------------------------------------- rendering


def test_ansi_render_shows_blue_red_safe_areas_and_paths():
    env = PursuitEvasionV1Env(render_mode="ansi")
    place(env, (8, 8), (8, 2))
    env.step(S)  # Blue (8, 9), Red (8, 3)
    env.step(S)  # Blue (8, 10), Red (8, 4)
    text = env.render()
    rows = [line[2:-2].split(" ") for line in text.splitlines()[1:17]]
    assert rows[10][8] == "B" and rows[4][8] == "R"
    assert rows[8][8] == "o" and rows[2][8] == "+"
    assert sum(row.count("#") for row in rows) == 18
    assert "step 2/12" in text and "range 6" in text


def test_rgb_render_draws_each_piece_in_its_cell():
    env = PursuitEvasionV1Env(render_mode="rgb_array")
    place(env, (8, 8), (8, 2))
    env.step(S)
    image = env.render()
    assert image.dtype == np.uint8 and image.shape == (16 * 32, 16 * 32, 3)

    def centre(x, y):
        return tuple(int(v) for v in image[y * 32 + 16, x * 32 + 16])

    blue, red, safe = centre(8, 9), centre(8, 3), centre(4, 11)
    assert blue[2] > 150 and blue[0] < 100
    assert red[0] > 150 and red[2] < 100
    assert safe[1] > 200 and safe[0] < 200
    assert centre(0, 15) == (255, 255, 255)


# --------------------------------------------------------------------------- the experiment files


def test_reproduce_pursuit_runs_v1_with_the_exploration_schedule_of_fig7():
    from flfalcon.experiments import available_experiments, experiment_file, load_experiment

    assert {"pursuit", "pursuit-v0"} <= set(available_experiments())
    exp = load_experiment(experiment_file("pursuit"))
    assert (exp.name, exp.env_id) == ("pursuit", PURSUIT_EVASION_V1_ID)
    assert (exp.runs, exp.trials, exp.window, exp.seed) == (20, 500, 20, 2015)
    assert exp.env_kwargs == {
        "size": 16,
        "mission_steps": 12,
        "max_shelter_steps": 3,
        "min_start_range": 4,
    }
    for system in exp.systems:
        if system.preset == "monte-carlo":
            assert system.overrides == {}
        else:  # 0.5 - 0.005 * 99 = 0.005, the floor, from trial 100 on
            assert system.overrides == {"initial_epsilon": 0.5, "epsilon_decay": 0.005}
    assert len(exp.systems) == 7
    gym.make(exp.env_id, **exp.env_kwargs)


def test_pursuit_v0_keeps_v0s_experiment_exactly():
    from flfalcon.experiments import experiment_file, load_experiment
    from flfalcon.experiments.config import config_differences

    v0 = load_experiment(experiment_file("pursuit-v0"))
    assert (v0.env_id, v0.env_kwargs["mission_steps"]) == (PURSUIT_EVASION_ID, 11)
    assert all(system.overrides == {} for system in v0.systems)
    v1 = load_experiment(experiment_file("pursuit"))
    # Only the environment and the epsilon overrides differ between the two.
    changes = config_differences(v0.to_dict(), v1.to_dict())
    assert sorted({c.split(":")[0].split(".")[0] for c in changes}) == ["environment", "systems"]
    assert all(
        c.startswith("environment.")
        or c.endswith(("initial_epsilon: (absent) -> 0.5", "epsilon_decay: (absent) -> 0.005"))
        for c in changes
    )


def test_flfalcon_run_runs_the_v0_file(tmp_path, capsys):
    from flfalcon.cli import main
    from flfalcon.experiments import experiment_file

    out = tmp_path / "pe0"
    argv = ["run", str(experiment_file("pursuit-v0")), "--runs", "1", "--trials", "4"]
    argv += ["--agents", "td-falcon", "--out", str(out), "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    assert "PursuitEvasion-v0" in capsys.readouterr().out
    assert len((out / "runs" / "td-falcon" / "run-1.csv").read_text().splitlines()) == 5
    assert (out / "figures" / "fig6_mission_completion.png").read_bytes()[:8] == PNG_MAGIC
