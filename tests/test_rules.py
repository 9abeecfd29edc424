"""Value rules (flfalcon.rules) against hand-worked numbers and their invariants.

Every hand-worked case spells out its arithmetic; symbols follow Teng & Tan 2015.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flfalcon.rules import (
    QPOLAR_UPDATE_MODES,
    QPolarState,
    bidirectional_vigilance,
    bootstrap_value,
    bounded_q_update,
    certainty,
    certainty_q,
    default_polarity,
    downward_vigilance,
    polarized_q,
    qpolar_step,
    temporal_difference_error,
    update_bad_value,
    update_good_value,
    upward_vigilance,
)

unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
polarities = st.sampled_from([0, 1])
TOL = 1e-12


# ---------------------------------------------------------------- bounded Q, eqs. (2)(3)


def test_bounded_q_zero_td_error_leaves_q_unchanged():
    # q = 0.5, r = 0.2, max Q(s') = 0.6, γ = 0.5: TD = 0.2 + 0.5*0.6 - 0.5 = 0.0
    td = temporal_difference_error(0.2, 0.6, 0.5, discount=0.5)
    assert td == pytest.approx(0.0, abs=TOL)
    # Q_new = 0.5 + 0.1 * 0.0 * (1 - 0.5) = 0.5
    assert bounded_q_update(0.5, td, learning_rate=0.1) == pytest.approx(0.5)


def test_bounded_q_positive_td_error():
    # q = 0.4, r = 0.5, max Q(s') = 0.8, γ = 0.5: TD = 0.5 + 0.4 - 0.4 = 0.5
    td = temporal_difference_error(0.5, 0.8, 0.4, discount=0.5)
    assert td == pytest.approx(0.5)
    # Q_new = 0.4 + 0.1 * 0.5 * (1 - 0.4) = 0.4 + 0.03 = 0.43
    assert bounded_q_update(0.4, td, learning_rate=0.1) == pytest.approx(0.43)


def test_bounded_q_defaults_are_table_one():
    # Defaults γ = 0.5, α = 0.1: same case as above must give the same numbers.
    td = temporal_difference_error(0.5, 0.8, 0.4)
    assert td == pytest.approx(0.5)
    assert bounded_q_update(0.4, td) == pytest.approx(0.43)


def test_bounded_q_failure_terminal():
    # Mine: q = 0.8, r = 0, bootstrap 0: TD = 0 + 0.5*0 - 0.8 = -0.8
    next_value = bootstrap_value(0.7, terminated=True, success=False)
    td = temporal_difference_error(0.0, next_value, 0.8)
    assert td == pytest.approx(-0.8)
    # Q_new = 0.8 + 0.1 * (-0.8) * (1 - 0.8) = 0.8 - 0.016 = 0.784
    assert bounded_q_update(0.8, td) == pytest.approx(0.784)


def test_bounded_q_success_terminal():
    # Target: q = 0.6, r = 1, bootstrap 1: TD = 1 + 0.5*1 - 0.6 = 0.9
    next_value = bootstrap_value(0.2, terminated=True, success=True)
    td = temporal_difference_error(1.0, next_value, 0.6)
    assert td == pytest.approx(0.9)
    # Q_new = 0.6 + 0.1 * 0.9 * (1 - 0.6) = 0.6 + 0.036 = 0.636
    assert bounded_q_update(0.6, td) == pytest.approx(0.636)


def test_bootstrap_value_terminal_handling():
    assert bootstrap_value(0.6, terminated=True, success=True) == 1.0
    assert bootstrap_value(0.6, terminated=True, success=False) == 0.0
    # A timeout is truncation, not termination: the estimate of s' is used.
    assert bootstrap_value(0.6, terminated=False, success=False) == 0.6
    # success is read only at a terminal step.
    assert bootstrap_value(0.6, terminated=False, success=True) == 0.6


def test_bootstrap_value_elementwise():
    out = bootstrap_value(
        np.array([0.6, 0.6, 0.6]),
        np.array([True, True, False]),
        np.array([True, False, False]),
    )
    np.testing.assert_allclose(out, [1.0, 0.0, 0.6])


def test_bounded_q_clips_below_zero():
    # q = 0.2, TD = -20, α = 0.1: 0.2 + 0.1 * (-20) * 0.8 = 0.2 - 1.6 = -1.4 -> 0
    assert bounded_q_update(0.2, -20.0, 0.1) == 0.0


def test_bounded_q_clips_above_one():
    # q = 0.5, TD = 2, α = 1: 0.5 + 1 * 2 * 0.5 = 1.5 -> 1
    assert bounded_q_update(0.5, 2.0, 1.0) == 1.0


def test_bounded_q_elementwise_on_arrays():
    # The three cases above, at once: 0.5, 0.43, and -1.4 clipped to 0.
    out = bounded_q_update(np.array([0.5, 0.4, 0.2]), np.array([0.0, 0.5, -20.0]), 0.1)
    assert isinstance(out, np.ndarray)
    np.testing.assert_allclose(out, [0.5, 0.43, 0.0])
    td = temporal_difference_error(np.array([0.2, 0.5]), np.array([0.6, 0.8]), np.array([0.5, 0.4]))
    np.testing.assert_allclose(td, [0.0, 0.5], atol=TOL)


def test_scalar_results_are_python_floats():
    assert type(temporal_difference_error(np.float64(0.5), 0.8, 0.4)) is float
    assert type(bounded_q_update(np.float64(0.4), 0.5)) is float
    assert type(bootstrap_value(np.float64(0.4), False, False)) is float
    assert type(downward_vigilance(np.float64(1.0), 0.6)) is float
    assert type(upward_vigilance(np.float64(0.3), 0.9)) is float
    assert type(bidirectional_vigilance(1.0, np.float64(0.6), 1)) is float
    assert type(certainty([0.1, 0.2], 0)) is float
    assert type(certainty_q(np.float64(0.6), 1, 0.2)) is float
    _, value = qpolar_step(QPolarState(), np.float64(0.9), 1)
    assert type(value) is float


@given(q=unit, reward=unit, next_max_q=unit, discount=unit, learning_rate=unit)
def test_bounded_q_stays_in_unit_interval(q, reward, next_max_q, discount, learning_rate):
    td = temporal_difference_error(reward, next_max_q, q, discount)
    assert 0.0 <= bounded_q_update(q, td, learning_rate) <= 1.0


# ------------------------------------------------------------------------ QPolar, eq. (4)


def test_update_good_value_branches():
    # Average wins: max((0.75 + 0.9)/2 = 0.825, 0.25 + 0.5 = 0.75) = 0.825 < 0.95
    assert update_good_value(0.75, 0.25, 0.9) == pytest.approx(0.825)
    # Margin wins: max((0.75 + 0.1)/2 = 0.425, 0.4 + 0.5 = 0.9) = 0.9 < 0.95
    assert update_good_value(0.75, 0.4, 0.1) == pytest.approx(0.9)
    # Cap wins: max((0.9375 + 1)/2 = 0.96875, 0.8) = 0.96875 -> min with 0.95 = 0.95
    assert update_good_value(0.9375, 0.3, 1.0) == pytest.approx(0.95)


def test_update_bad_value_branches():
    # Average wins: min((0.25 + 0.3)/2 = 0.275, 0.9 - 0.5 = 0.4) = 0.275 > 0.10
    assert update_bad_value(0.25, 0.9, 0.3) == pytest.approx(0.275)
    # Margin wins: min((0.25 + 0.9)/2 = 0.575, 0.75 - 0.5 = 0.25) = 0.25 > 0.10
    assert update_bad_value(0.25, 0.75, 0.9) == pytest.approx(0.25)
    # Floor wins: min((0.12 + 0.0)/2 = 0.06, 0.4) = 0.06 -> max with 0.10 = 0.10
    assert update_bad_value(0.12, 0.9, 0.0) == pytest.approx(0.10)


def test_polarized_q_selects_by_polarity():
    # ε Q_g + (1 - ε) Q_b
    assert polarized_q(1, 0.8, 0.2) == pytest.approx(0.8)
    assert polarized_q(0, 0.8, 0.2) == pytest.approx(0.2)


# Steps (Q_new, ε): (1.0, 1), (0.0, 0), (0.0, 0); Table I: Q_m 0.5, ζ_g 0.95, ζ_b 0.10.
QPOLAR_STEPS = [(1.0, 1), (0.0, 0), (0.0, 0)]


def test_qpolar_three_steps_update_both():
    # Start Q_g = 0.75, Q_b = 0.25. Q_g first; Q_b then uses the new Q_g.
    # 1: Q_g = min(max((0.75 + 1)/2 = 0.875, 0.25 + 0.5 = 0.75), 0.95)     = 0.875
    #    Q_b = max(min((0.25 + 1)/2 = 0.625, 0.875 - 0.5 = 0.375), 0.10)    = 0.375
    #    out ε = 1 -> Q_g = 0.875
    # 2: Q_g = min(max((0.875 + 0)/2 = 0.4375, 0.375 + 0.5 = 0.875), 0.95) = 0.875
    #    Q_b = max(min((0.375 + 0)/2 = 0.1875, 0.875 - 0.5 = 0.375), 0.10) = 0.1875
    #    out ε = 0 -> Q_b = 0.1875
    # 3: Q_g = min(max((0.875 + 0)/2 = 0.4375, 0.1875 + 0.5 = 0.6875), 0.95) = 0.6875
    #    Q_b = max(min((0.1875 + 0)/2 = 0.09375, 0.6875 - 0.5 = 0.1875), 0.10) = 0.10
    #    out ε = 0 -> Q_b = 0.10
    expected = [((0.875, 0.375), 0.875), ((0.875, 0.1875), 0.1875), ((0.6875, 0.10), 0.10)]
    state = QPolarState()
    assert (state.good, state.bad) == (0.75, 0.25)
    for (q_new, polarity), ((good, bad), out) in zip(QPOLAR_STEPS, expected, strict=True):
        state, value = qpolar_step(state, q_new, polarity, update="both")
        assert state.good == pytest.approx(good)
        assert state.bad == pytest.approx(bad)
        assert value == pytest.approx(out)


def test_qpolar_three_steps_update_polarity():
    # Start Q_g = 0.75, Q_b = 0.25. Only the side the polarity selects moves.
    # 1: ε = 1: Q_g = min(max((0.75 + 1)/2 = 0.875, 0.25 + 0.5 = 0.75), 0.95) = 0.875
    #           Q_b stays 0.25;                                       out Q_g = 0.875
    # 2: ε = 0: Q_b = max(min((0.25 + 0)/2 = 0.125, 0.875 - 0.5 = 0.375), 0.10) = 0.125
    #           Q_g stays 0.875;                                      out Q_b = 0.125
    # 3: ε = 0: Q_b = max(min((0.125 + 0)/2 = 0.0625, 0.375), 0.10)   = 0.10
    #           Q_g stays 0.875;                                      out Q_b = 0.10
    expected = [((0.875, 0.25), 0.875), ((0.875, 0.125), 0.125), ((0.875, 0.10), 0.10)]
    state = QPolarState()
    for (q_new, polarity), ((good, bad), out) in zip(QPOLAR_STEPS, expected, strict=True):
        state, value = qpolar_step(state, q_new, polarity, update="polarity")
        assert state.good == pytest.approx(good)
        assert state.bad == pytest.approx(bad)
        assert value == pytest.approx(out)


def test_qpolar_default_mode_is_both():
    state, value = qpolar_step(QPolarState(), 1.0, 1)
    # Step 1 of the "both" sequence: Q_b moved to 0.375 too.
    assert (state.good, state.bad) == pytest.approx((0.875, 0.375))
    assert value == pytest.approx(0.875)


def test_qpolar_state_is_frozen():
    state = QPolarState()
    with pytest.raises(AttributeError):
        state.good = 0.5


def test_qpolar_unknown_update_mode():
    with pytest.raises(ValueError, match="both") as info:
        qpolar_step(QPolarState(), 0.5, 1, update="good-only")
    for mode in QPOLAR_UPDATE_MODES:
        assert repr(mode) in str(info.value)
    assert "'good-only'" in str(info.value)


@st.composite
def qpolar_setups(draw):
    """Parameters with ζ_b + Q_m ≤ ζ_g and a start state inside the bounds and the margin."""
    # Drawn in steps of 1/1024, exact in binary, so the constraints hold without rounding.
    lower = draw(st.integers(0, 512))
    margin = draw(st.integers(0, 1024 - lower))
    upper = draw(st.integers(lower + margin, 1024))
    bad = draw(st.integers(lower, upper - margin))
    good = draw(st.integers(bad + margin, upper))
    return QPolarState(good / 1024, bad / 1024), margin / 1024, upper / 1024, lower / 1024


def _check_qpolar_invariants(start, margin, upper_bound, lower_bound, steps, mode):
    state = start
    for q_new, polarity in steps:
        state, value = qpolar_step(state, q_new, polarity, margin, upper_bound, lower_bound, mode)
        assert state.good <= upper_bound
        assert state.bad >= lower_bound
        assert state.good - state.bad >= margin - TOL
        assert 0.0 <= state.bad <= state.good <= 1.0
        assert value == (state.good if polarity == 1 else state.bad)


steps_strategy = st.lists(st.tuples(unit, polarities), min_size=1, max_size=30)


@given(steps=steps_strategy, mode=st.sampled_from(QPOLAR_UPDATE_MODES))
def test_qpolar_invariants_table_one(steps, mode):
    _check_qpolar_invariants(QPolarState(), 0.5, 0.95, 0.10, steps, mode)


@given(setup=qpolar_setups(), steps=steps_strategy, mode=st.sampled_from(QPOLAR_UPDATE_MODES))
def test_qpolar_invariants_any_valid_parameters(setup, steps, mode):
    start, margin, upper_bound, lower_bound = setup
    _check_qpolar_invariants(start, margin, upper_bound, lower_bound, steps, mode)


# ------------------------------------------------------------------- CertaintyQ, eq. (5)

# Q(s, ·) = [0, 0.25, 0.5, 0.75, 1], T = 0.5 -> Q/T = [0, 0.5, 1, 1.5, 2]
# e^(Q/T) = [1, 1.648721, 2.718282, 4.481689, 7.389056], sum = 17.237748
FIVE_Q = [0.0, 0.25, 0.5, 0.75, 1.0]


@pytest.mark.parametrize(
    ("action", "expected"),
    [
        (0, 1.0 / 17.237748),  # 0.058012
        (2, 2.718282 / 17.237748),  # 0.157694
        (4, 7.389056 / 17.237748),  # 0.428656
    ],
)
def test_certainty_softmax_five_actions(action, expected):
    assert certainty(FIVE_Q, action, temperature=0.5) == pytest.approx(expected, rel=1e-6)


def test_certainty_default_temperature_is_half():
    assert certainty(FIVE_Q, 4) == pytest.approx(7.389056 / 17.237748, rel=1e-6)


def test_certainty_is_numerically_stable():
    # e^(1000/0.5) overflows; after the max shift: C = 1 / (1 + e^-2000) = 1.0
    assert certainty([1000.0, 0.0], 0, temperature=0.5) == pytest.approx(1.0)
    assert certainty([1000.0, 0.0], 1, temperature=0.5) == pytest.approx(0.0)


def test_certainty_q_hand_numbers():
    # ε = 1: min(0.6 + 1 * 0.2, 0.95) = 0.8
    assert certainty_q(0.6, 1, 0.2) == pytest.approx(0.8)
    # ε = 0: min(0.6 + 0 * 0.2, 0.95) = 0.6
    assert certainty_q(0.6, 0, 0.2) == pytest.approx(0.6)


def test_certainty_q_clips_at_upper_bound():
    # ε = 1: min(0.9 + 0.428656, 0.95) = min(1.328656, 0.95) = 0.95
    assert certainty_q(0.9, 1, 0.428656) == pytest.approx(0.95)
    # The cap applies whatever the polarity, as (5) is written: min(0.97 + 0, 0.95)
    assert certainty_q(0.97, 0, 0.3) == pytest.approx(0.95)
    # A different ζ_g: min(0.9 + 0.2, 0.99) = 0.99
    assert certainty_q(0.9, 1, 0.2, upper_bound=0.99) == pytest.approx(0.99)


@given(
    q_values=st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=10),
    temperature=st.floats(0.05, 1.0),
)
def test_certainty_sums_to_one(q_values, temperature):
    values = [certainty(q_values, a, temperature) for a in range(len(q_values))]
    assert math.fsum(values) == pytest.approx(1.0)
    assert all(0.0 <= v <= 1.0 for v in values)
    # The most valued action is the most certain one.
    best = int(np.argmax(q_values))
    assert values[best] == max(values)


# ------------------------------------------------ reward vigilance, eq. (6) and BiReward


def test_downward_vigilance_hand_numbers():
    # ρ = 1.0, Q = 0.6: 0.5*1.0 + 0.5*0.95*0.6 = 0.5 + 0.285 = 0.785; min(0.785, 1.0)
    assert downward_vigilance(1.0, 0.6) == pytest.approx(0.785)
    # ρ = 0.3, Q = 0.9: 0.15 + 0.5*0.95*0.9 = 0.15 + 0.4275 = 0.5775; min(0.5775, 0.3)
    assert downward_vigilance(0.3, 0.9) == pytest.approx(0.3)
    # Other ν, α_l: ρ = 1.0, Q = 0.6, ν = 0.8, α_l = 0.5: 0.8 + 0.2*0.5*0.6 = 0.86
    assert downward_vigilance(1.0, 0.6, adaptation_rate=0.8, lower_scale=0.5) == pytest.approx(0.86)


def test_upward_vigilance_hand_numbers():
    # ρ = 0.3, Q = 0.9: 0.15 + 0.5*1.05*0.9 = 0.15 + 0.4725 = 0.6225; max(0.6225, 0.3)
    assert upward_vigilance(0.3, 0.9) == pytest.approx(0.6225)
    # ρ = 1.0, Q = 0.6: 0.5 + 0.5*1.05*0.6 = 0.5 + 0.315 = 0.815; max(0.815, 1.0)
    assert upward_vigilance(1.0, 0.6) == pytest.approx(1.0)


def test_bidirectional_vigilance_both_polarities():
    # ρ = 0.8, Q = 0.8:
    #   ρ- = min(0.4 + 0.5*0.95*0.8 = 0.4 + 0.38 = 0.78, 0.8) = 0.78
    #   ρ+ = max(0.4 + 0.5*1.05*0.8 = 0.4 + 0.42 = 0.82, 0.8) = 0.82
    assert bidirectional_vigilance(0.8, 0.8, 1) == pytest.approx(0.78)
    assert bidirectional_vigilance(0.8, 0.8, 0) == pytest.approx(0.82)
    # ρ = 1.0, Q = 0.6: ρ- = 0.785 (as above), ρ+ = max(0.815, 1.0) = 1.0
    assert bidirectional_vigilance(1.0, 0.6, 1) == pytest.approx(0.785)
    assert bidirectional_vigilance(1.0, 0.6, 0) == pytest.approx(1.0)


def test_vigilance_clipped_to_unit_interval():
    # ρ = 0.99, Q = 1.0: 0.495 + 0.5*1.05*1.0 = 0.495 + 0.525 = 1.02; max(1.02, 0.99) -> 1.0
    assert upward_vigilance(0.99, 1.0) == 1.0
    assert bidirectional_vigilance(0.99, 1.0, 0) == 1.0
    # ρ = 0.1, Q = -1: 0.05 + 0.5*0.95*(-1) = 0.05 - 0.475 = -0.425; min(-0.425, 0.1) -> 0.0
    assert downward_vigilance(0.1, -1.0) == 0.0
    assert bidirectional_vigilance(0.1, -1.0, 1) == 0.0


def test_vigilance_elementwise_on_arrays():
    rho = np.array([1.0, 0.3, 0.99])
    q = np.array([0.6, 0.9, 1.0])
    # Third column, ρ = 0.99, Q = 1: ρ- = min(0.495 + 0.475 = 0.97, 0.99) = 0.97;
    # ρ+ = 1.02 clipped to 1.0 (as in test_vigilance_clipped_to_unit_interval).
    np.testing.assert_allclose(downward_vigilance(rho, q), [0.785, 0.3, 0.97])
    np.testing.assert_allclose(upward_vigilance(rho, q), [1.0, 0.6225, 1.0])
    np.testing.assert_allclose(
        bidirectional_vigilance(rho, q, np.array([1, 0, 0])), [0.785, 0.6225, 1.0]
    )


rates = st.floats(0.0, 1.0)


@given(vigilance=unit, q=unit, nu=rates, lower_scale=st.floats(0.0, 2.0))
def test_downward_vigilance_never_increases(vigilance, q, nu, lower_scale):
    out = downward_vigilance(vigilance, q, nu, lower_scale)
    assert 0.0 <= out <= vigilance


@given(vigilance=unit, q=unit, nu=rates, upper_scale=st.floats(0.0, 2.0))
def test_upward_vigilance_never_decreases(vigilance, q, nu, upper_scale):
    out = upward_vigilance(vigilance, q, nu, upper_scale)
    assert vigilance <= out <= 1.0


@given(vigilance=unit, q=unit, polarity=polarities)
def test_bidirectional_picks_side_by_polarity(vigilance, q, polarity):
    out = bidirectional_vigilance(vigilance, q, polarity)
    side = downward_vigilance if polarity == 1 else upward_vigilance
    assert out == side(vigilance, q)


# ------------------------------------------------------------------ default polarity rule


def test_default_polarity():
    assert default_polarity(0.5, 0.4, False) == 1  # reward rose
    assert default_polarity(0.4, 0.5, False) == 0  # reward fell
    assert default_polarity(0.5, 0.5, False) == 0  # no progress: strictly greater needed
    assert default_polarity(0.0, 0.5, False) == 0  # failure (e.g. a mine)
    assert default_polarity(1.0, 1.0, True) == 1  # success terminal, even without a rise


def test_default_polarity_first_step():
    # Nothing to compare against: 0 unless the step succeeds.
    assert default_polarity(0.5, None, False) == 0
    assert default_polarity(1.0, None, True) == 1
    assert default_polarity(0.5, None, False, first_step_polarity=1) == 1
