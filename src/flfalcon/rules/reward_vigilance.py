"""Reward vigilance adaptation: eq. (6) and BiReward of Teng & Tan 2015 (Section IV-B).

The reward vigilance ρ^{c3} is the least Q-value a node needs to resonate in the reward
field. Eq. (6) only lowers it (from a high start); the Bi-directional Adaptation
(BiReward) lowers it after a good action (polarity 1) and raises it after a bad one
(polarity 0). The signal Q is the polarized Q^new (PolarizedQ) or the learned Q(s, a)
(estQ); choosing between them is the agent's business.

Every result is clipped to [0, 1]. Scalars in, Python floats out; numpy arrays
work elementwise.
"""

from __future__ import annotations

import numpy as np

from flfalcon.art.kernels import jitable
from flfalcon.rules.bounded_q import _clip_unit, clip_unit_scalar

__all__ = [
    "bidirectional_vigilance",
    "commit_tolerant_vigilance",
    "bidirectional_vigilance_scalar",
    "downward_vigilance",
    "downward_vigilance_scalar",
    "upward_vigilance",
    "upward_vigilance_scalar",
]


@jitable
def adaptation_target(vigilance, q, adaptation_rate, scale):
    """ν ρ^{c3} + (1 - ν) α Q(s, a), the target of both adaptations, with α = α_l or α_u.

    The one definition of the arithmetic of eq. (6) and BiReward.
    """
    return adaptation_rate * vigilance + (1.0 - adaptation_rate) * scale * q


@jitable
def downward_vigilance_scalar(vigilance, q, adaptation_rate, lower_scale):
    """:func:`downward_vigilance` of floats, as the compiled agent step runs it."""
    target = adaptation_target(vigilance, q, adaptation_rate, lower_scale)
    return clip_unit_scalar(min(target, vigilance))


@jitable
def upward_vigilance_scalar(vigilance, q, adaptation_rate, upper_scale):
    """:func:`upward_vigilance` of floats, as the compiled agent step runs it."""
    target = adaptation_target(vigilance, q, adaptation_rate, upper_scale)
    return clip_unit_scalar(max(target, vigilance))


@jitable
def bidirectional_vigilance_scalar(
    vigilance, q, polarity, adaptation_rate, lower_scale, upper_scale
):
    """:func:`bidirectional_vigilance` of floats, as the compiled agent step runs it."""
    down = downward_vigilance_scalar(vigilance, q, adaptation_rate, lower_scale)
    up = upward_vigilance_scalar(vigilance, q, adaptation_rate, upper_scale)
    return clip_unit_scalar(polarity * down + (1 - polarity) * up)


def _any_array(*values) -> bool:
    return any(isinstance(v, np.ndarray) for v in values)


def downward_vigilance(vigilance, q, adaptation_rate=0.5, lower_scale=0.95):
    """Adapt the reward vigilance downwards towards a suppressed Q.

    Eq. (6) of Teng & Tan 2015: ρ^{c3-} = {ν ρ^{c3} + (1 - ν) α_l Q(s, a)} ∧ ρ^{c3},
    with ∧ = min.

    Parameters
    ----------
    vigilance : float or ndarray
        Current reward vigilance ρ^{c3} ∈ [0, 1].
    q : float or ndarray
        The signal Q(s, a) (PolarizedQ or estQ).
    adaptation_rate : float, default 0.5
        Adaptation rate ν (Table I).
    lower_scale : float, default 0.95
        α_l, which suppresses Q for the downward adaptation (Table I).

    Returns
    -------
    float or ndarray
        ρ^{c3-} ∈ [0, 1]; never above ``vigilance``.
    """
    if _any_array(vigilance, q, adaptation_rate, lower_scale):
        target = adaptation_target(vigilance, q, adaptation_rate, lower_scale)
        return _clip_unit(np.minimum(target, vigilance))
    return float(downward_vigilance_scalar(vigilance, q, adaptation_rate, lower_scale))


def upward_vigilance(vigilance, q, adaptation_rate=0.5, upper_scale=1.05):
    """Adapt the reward vigilance upwards towards a boosted Q.

    BiReward, Section IV-B of Teng & Tan 2015:
    ρ^{c3+} = {ν ρ^{c3} + (1 - ν) α_u Q(s, a)} ∨ ρ^{c3}, with ∨ = max.

    Parameters
    ----------
    vigilance : float or ndarray
        Current reward vigilance ρ^{c3} ∈ [0, 1].
    q : float or ndarray
        The signal Q(s, a) (PolarizedQ or estQ).
    adaptation_rate : float, default 0.5
        Adaptation rate ν (Table I).
    upper_scale : float, default 1.05
        α_u, which boosts Q for the upward adaptation (Table I).

    Returns
    -------
    float or ndarray
        ρ^{c3+} ∈ [0, 1]; never below ``vigilance``. The clip matters: α_u > 1 can
        push the unclipped value above 1.
    """
    if _any_array(vigilance, q, adaptation_rate, upper_scale):
        target = adaptation_target(vigilance, q, adaptation_rate, upper_scale)
        return _clip_unit(np.maximum(target, vigilance))
    return float(upward_vigilance_scalar(vigilance, q, adaptation_rate, upper_scale))


def bidirectional_vigilance(
    vigilance,
    q,
    polarity,
    adaptation_rate=0.5,
    lower_scale=0.95,
    upper_scale=1.05,
):
    """Bi-directional Adaptation (BiReward) of the reward vigilance.

    Section IV-B of Teng & Tan 2015:
    ρ^{c3(new)} = ε(s, a) ρ^{c3-} + (1 - ε(s, a)) ρ^{c3+}, with ρ^{c3-} from eq. (6)
    (:func:`downward_vigilance`) and ρ^{c3+} from :func:`upward_vigilance`.

    Parameters
    ----------
    vigilance : float or ndarray
        Current reward vigilance ρ^{c3} ∈ [0, 1].
    q : float or ndarray
        The signal Q(s, a) (PolarizedQ or estQ).
    polarity : int, float or ndarray
        Polarity ε(s, a) ∈ {0, 1}: 1 adapts downwards, 0 upwards.
    adaptation_rate : float, default 0.5
        Adaptation rate ν (Table I).
    lower_scale : float, default 0.95
        α_l (Table I).
    upper_scale : float, default 1.05
        α_u (Table I).

    Returns
    -------
    float or ndarray
        ρ^{c3(new)} ∈ [0, 1].
    """
    if not _any_array(vigilance, q, polarity, adaptation_rate, lower_scale, upper_scale):
        return float(
            bidirectional_vigilance_scalar(
                vigilance, q, polarity, adaptation_rate, lower_scale, upper_scale
            )
        )
    down = downward_vigilance(vigilance, q, adaptation_rate, lower_scale)
    up = upward_vigilance(vigilance, q, adaptation_rate, upper_scale)
    # Both sides are already in [0, 1]; the clip only guards a polarity outside [0, 1].
    return _clip_unit(polarity * down + (1 - polarity) * up)


@jitable
def commit_tolerant_vigilance(vigilance, tolerance):
    """The reward vigilance LEARN uses when a node may differ from Q^new by ``tolerance``.

    Beyond the paper: min(ρ^{c3}, 1 - τ). With R = (Q, 1 - Q) and a node's reward template
    (w, 1 - w) the reward field's match is 1 - |w - Q|, so a node of the same state and action
    whose Q lies within τ of Q^new always resonates: BiReward's raised ρ^{c3} then commits a
    second node for a (state, action) only where the values differ by more than τ. τ = 0
    returns ρ^{c3} unchanged (the paper); τ = 1 gives 0, which never splits a node by its
    reward field.

    Parameters
    ----------
    vigilance : float
        ρ^{c3}, fixed or adapted, ∈ [0, 1].
    tolerance : float
        τ ∈ [0, 1].

    Returns
    -------
    float
        The reward vigilance of LEARN.
    """
    return min(vigilance, 1.0 - tolerance)
