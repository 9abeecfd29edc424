"""Reward vigilance adaptation: eq. (6) and BiReward of Teng & Tan 2015 (Section IV-B).

The reward vigilance ρ^{c3} is the least Q-value a node needs to resonate in the reward
field. Eq. (6) only lowers it (from a high start); the Bi-directional Adaptation
(BiReward) lowers it after a good action (polarity 1) and raises it after a bad one
(polarity 0). The signal Q is the polarized Q^new (PolarizedQ) or the learned Q(s, a)
(estQ); choosing between them is the agent's business.

Every result is clipped to [0, 1] (SPEC §3). Scalars in, Python floats out; numpy arrays
work elementwise.
"""

from __future__ import annotations

import numpy as np

from flfalcon.rules.bounded_q import _clip_unit

__all__ = ["bidirectional_vigilance", "downward_vigilance", "upward_vigilance"]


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
    target = adaptation_rate * vigilance + (1.0 - adaptation_rate) * lower_scale * q
    if isinstance(target, np.ndarray):
        return _clip_unit(np.minimum(target, vigilance))
    return _clip_unit(min(target, vigilance))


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
    target = adaptation_rate * vigilance + (1.0 - adaptation_rate) * upper_scale * q
    if isinstance(target, np.ndarray):
        return _clip_unit(np.maximum(target, vigilance))
    return _clip_unit(max(target, vigilance))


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
    down = downward_vigilance(vigilance, q, adaptation_rate, lower_scale)
    up = upward_vigilance(vigilance, q, adaptation_rate, upper_scale)
    # Both sides are already in [0, 1]; the clip only guards a polarity outside [0, 1].
    return _clip_unit(polarity * down + (1 - polarity) * up)
