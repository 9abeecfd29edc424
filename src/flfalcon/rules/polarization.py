"""Q-value Polarization (QPolar): eq. (4) of Teng & Tan 2015 (Section IV-A).

QPolar replaces the Q^new(s, a) of eqs. (2)(3) with one of two running values: Q_g for
actions of polarity ε(s, a) = 1 and Q_b for polarity 0. Q_g is kept at least the polarity
margin Q_m above Q_b and at most ζ_g; Q_b at most Q_m below Q_g and at least ζ_b. The
values the network learns are therefore contrasted ("polarized") by the action's effect.

The running values belong to one agent; :class:`QPolarState` holds them and
:func:`qpolar_step` advances them by one learning step. All functions here take and
return scalars.
"""

from __future__ import annotations

from dataclasses import dataclass

from flfalcon.art.kernels import jitable

__all__ = [
    "QPOLAR_SCOPES",
    "QPOLAR_UPDATE_MODES",
    "QPolarState",
    "graded_polarization",
    "polarized_q",
    "qpolar_step",
    "qpolar_values",
    "update_bad_value",
    "update_good_value",
]

QPOLAR_UPDATE_MODES = ("both", "polarity")
"""Allowed values of ``update`` in :func:`qpolar_step`."""

QPOLAR_SCOPES = ("agent", "state_action")
"""What one pair of running values Q_g, Q_b belongs to: the agent, or each (state, action)."""


@jitable
def update_good_value(good, bad, q_new, margin=0.5, upper_bound=0.95):
    """Update the running Q-value of good (polarity 1) actions.

    Eq. (4) of Teng & Tan 2015: Q_g = {(Q_g + Q^new(s, a)) / 2 ∨ (Q_b + Q_m)} ∧ ζ_g,
    with ∨ = max and ∧ = min.

    Parameters
    ----------
    good : float
        Current Q_g.
    bad : float
        Current Q_b.
    q_new : float
        Q^new(s, a) from bounded Q-learning, eqs. (2)(3).
    margin : float, default 0.5
        Polarity margin Q_m (Table I).
    upper_bound : float, default 0.95
        Upper bound ζ_g of the Q-value (Table I).

    Returns
    -------
    float
        The new Q_g.
    """
    return float(min(max((good + q_new) / 2.0, bad + margin), upper_bound))


@jitable
def update_bad_value(bad, good, q_new, margin=0.5, lower_bound=0.10):
    """Update the running Q-value of bad (polarity 0) actions.

    Eq. (4) of Teng & Tan 2015: Q_b = {(Q_b + Q^new(s, a)) / 2 ∧ (Q_g - Q_m)} ∨ ζ_b,
    with ∨ = max and ∧ = min.

    Parameters
    ----------
    bad : float
        Current Q_b.
    good : float
        Q_g; within :func:`qpolar_step` (mode ``"both"``) this is the Q_g already updated
        in the same step.
    q_new : float
        Q^new(s, a) from bounded Q-learning, eqs. (2)(3).
    margin : float, default 0.5
        Polarity margin Q_m (Table I).
    lower_bound : float, default 0.10
        Lower bound ζ_b of the Q-value (Table I).

    Returns
    -------
    float
        The new Q_b.
    """
    return float(max(min((bad + q_new) / 2.0, good - margin), lower_bound))


@jitable
def polarized_q(polarity, good, bad):
    """The polarized Q-value that the network learns.

    Eq. (4) of Teng & Tan 2015: Q^new(s, a) = ε(s, a) Q_g + (1 - ε(s, a)) Q_b.

    Parameters
    ----------
    polarity : int or float
        Polarity ε(s, a) ∈ {0, 1} of action a in state s.
    good : float
        Q_g.
    bad : float
        Q_b.

    Returns
    -------
    float
        Q_g when ε = 1, Q_b when ε = 0.
    """
    return float(polarity * good + (1 - polarity) * bad)


@dataclass(frozen=True, slots=True)
class QPolarState:
    """The running values of QPolar, eq. (4) of Teng & Tan 2015.

    Parameters
    ----------
    good : float, default 0.75
        Q_g, the Q-value given to actions of polarity 1 (Table I initial value).
    bad : float, default 0.25
        Q_b, the Q-value given to actions of polarity 0 (Table I initial value).
    """

    good: float = 0.75
    bad: float = 0.25


def qpolar_step(
    state,
    q_new,
    polarity,
    margin=0.5,
    upper_bound=0.95,
    lower_bound=0.10,
    update="both",
):
    """Advance QPolar by one learning step and return the polarized Q-value.

    Eq. (4) of Teng & Tan 2015: update Q_g and Q_b with Q^new(s, a), then output
    ε(s, a) Q_g + (1 - ε(s, a)) Q_b.

    Parameters
    ----------
    state : QPolarState
        The agent's current Q_g and Q_b.
    q_new : float
        Q^new(s, a) from bounded Q-learning, eqs. (2)(3).
    polarity : int or float
        Polarity ε(s, a) ∈ {0, 1}.
    margin : float, default 0.5
        Polarity margin Q_m (Table I).
    upper_bound : float, default 0.95
        Upper bound ζ_g (Table I).
    lower_bound : float, default 0.10
        Lower bound ζ_b (Table I).
    update : {"both", "polarity"}, default "both"
        Which running values this step updates. The paper gives both update formulas
        without saying when each applies [choice]:

        - ``"both"`` (the literal reading): Q_g and Q_b are both updated every step,
          Q_g first; the Q_b update then uses the new Q_g.
        - ``"polarity"``: only the value the polarity selects is updated (Q_g when
          ε = 1, Q_b when ε = 0); the other keeps its value.

    Returns
    -------
    new_state : QPolarState
        The updated Q_g and Q_b.
    value : float
        The polarized Q^new(s, a), from the updated values.

    Raises
    ------
    ValueError
        If ``update`` is not one of :data:`QPOLAR_UPDATE_MODES`.

    Notes
    -----
    With ζ_b + Q_m ≤ ζ_g and a starting state with ζ_b ≤ Q_b, Q_g ≤ ζ_g and
    Q_g - Q_b ≥ Q_m (the Table I values qualify), both modes keep all three relations
    for every Q^new.
    """
    if update not in QPOLAR_UPDATE_MODES:
        raise ValueError(f"update must be one of {QPOLAR_UPDATE_MODES}, got {update!r}")
    good, bad, value = qpolar_values(
        state.good,
        state.bad,
        q_new,
        polarity,
        margin,
        upper_bound,
        lower_bound,
        update == "polarity",
    )
    return QPolarState(good, bad), value


@jitable
def qpolar_values(good, bad, q_new, polarity, margin, upper_bound, lower_bound, polarity_only):
    """:func:`qpolar_step` on plain floats: the new Q_g, Q_b and the polarized Q^new.

    ``polarity_only`` is the ``update="polarity"`` mode. The compiled agent step calls this
    same function.
    """
    if not polarity_only:
        new_good = update_good_value(good, bad, q_new, margin, upper_bound)
        new_bad = update_bad_value(bad, new_good, q_new, margin, lower_bound)
    elif polarity:
        new_good = update_good_value(good, bad, q_new, margin, upper_bound)
        new_bad = bad
    else:
        new_good = good
        new_bad = update_bad_value(bad, good, q_new, margin, lower_bound)
    return new_good, new_bad, polarized_q(polarity, new_good, new_bad)


@jitable
def graded_polarization(q_new, polarized, strength):
    """Move Q^new(s, a) a fraction of the way to its polarized value, keeping it graded.

    Beyond the paper: Q = Q^new + κ (Q_pol - Q^new), with κ = ``strength`` ∈ [0, 1] and Q_pol
    the value eq. (4) (or (5)) gives. κ = 1 returns Q_pol itself, eq. (4) bit for bit; κ = 0
    returns Q^new, bounded Q-learning (2)(3) alone. In between, Q keeps the order Q^new gives
    the actions (what a greedy policy needs) and is still pulled towards Q_g or Q_b.

    Parameters
    ----------
    q_new : float
        Q^new(s, a) from bounded Q-learning, eqs. (2)(3).
    polarized : float
        The polarized value, :func:`polarized_q` (or Certainty-Q's (5)).
    strength : float
        κ ∈ [0, 1].

    Returns
    -------
    float
        The graded value.
    """
    if strength == 1.0:  # eq. (4) exactly: q_new + (polarized - q_new) can differ in the last bit
        return polarized
    return q_new + strength * (polarized - q_new)
