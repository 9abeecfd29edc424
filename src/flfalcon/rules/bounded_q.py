"""Bounded Q-learning: eqs. (2) and (3) of Teng & Tan 2015, and the terminal bootstrap.

TD-FALCON estimates Q(s, a) with Bounded Q-learning (Section III-B): the TD error (3)
is scaled by (1 - Q) in (2), so Q approaches 1 ever more slowly and stays in [0, 1].

Scalars in, Python floats out; numpy arrays work elementwise (e.g. a whole Q table).

Each equation's arithmetic is written once, in a plain-Python function on floats that the
compiled agent step (:mod:`flfalcon.agents.falcon_step`) compiles as it is (``*_scalar``); the
public functions call it and add the array handling.
"""

from __future__ import annotations

import numpy as np

from flfalcon.art.kernels import jitable

__all__ = [
    "assigned_terminal_q",
    "bootstrap_value",
    "bootstrap_value_scalar",
    "bounded_q_update",
    "bounded_q_update_scalar",
    "clip_unit_scalar",
    "temporal_difference_error",
    "temporal_difference_error_scalar",
]


def _as_output(value):
    """Return arrays as they are and anything scalar as a Python float."""
    return value if isinstance(value, np.ndarray) else float(value)


def _clip_unit(value):
    """Clip to [0, 1]: elementwise for arrays, a Python float for scalars."""
    # Arithmetic with any ndarray operand yields an ndarray, so one check covers all inputs;
    # builtin min/max keep the scalar hot path free of numpy call overhead.
    if isinstance(value, np.ndarray):
        return np.clip(value, 0.0, 1.0)
    return float(clip_unit_scalar(value))


@jitable
def clip_unit_scalar(value):
    """min(max(value, 0), 1) of one float: the clip that keeps Q in [0, 1]."""
    return min(max(value, 0.0), 1.0)


@jitable
def temporal_difference_error_scalar(reward, next_max_q, q, discount):
    """Eq. (3), TD_err = r + γ max_a' Q(s', a') - Q(s, a): the one definition of its arithmetic.

    Plain operators, so it serves floats (compiled or not) and numpy arrays alike.
    """
    return reward + discount * next_max_q - q


@jitable
def bounded_q_value(q, td_error, learning_rate):
    """Eq. (2) before its clip, Q + α TD_err (1 - Q): the one definition of its arithmetic."""
    return q + learning_rate * td_error * (1.0 - q)


@jitable
def bounded_q_update_scalar(q, td_error, learning_rate):
    """:func:`bounded_q_update` of floats, as the compiled agent step runs it."""
    return clip_unit_scalar(bounded_q_value(q, td_error, learning_rate))


@jitable
def bootstrap_value_scalar(next_max_q, terminated, success):
    """:func:`bootstrap_value` of one step: 1 at a success terminal, 0 at a failure one."""
    if terminated:
        return 1.0 if success else 0.0
    return next_max_q


@jitable
def assigned_terminal_q(reward, terminal_value, discount, outcome):
    """Q_new of a terminal step under ``terminal_update = "assign"``, which skips (2).

    With the outcome terminal values (``outcome`` true, the pack's code) the terminal value
    stands for the trial's outcome, and Q_new is that value itself: 1 at a success, 0 at a
    failure. With "no further reward" the terminal value is what follows the last reward, so
    Q_new = r + γ V, eq. (3)'s target: assigning V alone would drop the last step's reward.
    """
    if outcome:
        return terminal_value
    return reward + discount * terminal_value


def temporal_difference_error(reward, next_max_q, q, discount=0.5):
    """Temporal difference error of one transition.

    Eq. (3) of Teng & Tan 2015: TD_err = r + γ max_a' Q(s', a') - Q(s, a).

    Parameters
    ----------
    reward : float or ndarray
        Immediate reward r.
    next_max_q : float or ndarray
        max_a' Q(s', a'), the best estimated value of the next state s'. At a terminal
        step pass :func:`bootstrap_value` instead of a network read-out.
    q : float or ndarray
        Current estimate Q(s, a).
    discount : float, default 0.5
        Discount parameter γ ∈ [0, 1] (Table I).

    Returns
    -------
    float or ndarray
        TD_err; not clipped (it lies in [-1, 1 + γ] for inputs in [0, 1]).
    """
    return _as_output(temporal_difference_error_scalar(reward, next_max_q, q, discount))


def bounded_q_update(q, td_error, learning_rate=0.1):
    """Bounded Q-learning update of Q(s, a).

    Eq. (2) of Teng & Tan 2015: Q^new(s, a) = Q(s, a) + α TD_err (1 - Q(s, a)).

    Parameters
    ----------
    q : float or ndarray
        Current estimate Q(s, a).
    td_error : float or ndarray
        TD_err from :func:`temporal_difference_error`, eq. (3).
    learning_rate : float, default 0.1
        Learning parameter α ∈ [0, 1] (Table I).

    Returns
    -------
    float or ndarray
        Q^new(s, a), clipped to [0, 1].

    Notes
    -----
    The factor (1 - Q) bounds Q from above only for α TD_err ≤ 1; a large α with a
    positive TD error can still overshoot 1, and a negative one can undershoot 0, hence
    the clip.
    """
    return _clip_unit(bounded_q_value(q, td_error, learning_rate))


def bootstrap_value(next_max_q, terminated, success):
    """The value that stands for max_a' Q(s', a') in eq. (3).

    At a terminal step the next state has no future: a success terminal is worth the
    best possible value 1, a failure terminal (e.g. a mine) is worth 0. Otherwise the
    network's estimate ``next_max_q`` is used [the NTU 2008 simulator].

    Parameters
    ----------
    next_max_q : float or ndarray
        Estimated max_a' Q(s', a') of the next state s'.
    terminated : bool or ndarray of bool
        Whether the episode ended in a terminal state (Gymnasium's ``terminated``).
        A timeout or any other truncation is *not* terminal for bootstrapping: pass
        ``False`` for it, so the estimate of s' is used, as for any other step.
    success : bool or ndarray of bool
        Whether that terminal state is a success. Read only where ``terminated`` is true.

    Returns
    -------
    float or ndarray
        1.0 at a success terminal, 0.0 at a failure terminal, ``next_max_q`` otherwise.
    """
    if isinstance(next_max_q, np.ndarray) or np.ndim(terminated) or np.ndim(success):
        return np.where(terminated, np.where(success, 1.0, 0.0), next_max_q)
    return float(bootstrap_value_scalar(next_max_q, terminated, success))
