"""The equations of Fusion ART (Algorithm 1 of Teng & Tan 2015), one small pure function each.

Every function works on one node or on all nodes at once: templates are ``(..., d)`` arrays and
per-field quantities are ``(..., K)`` arrays, so the engine scores every node in one vectorized
pass with exactly the arithmetic the tests check by hand.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flfalcon.art.kernels import jitable

#: ψ of Algorithm 1, step 10: how far above the failed node's match the state vigilance is raised.
MATCH_TRACKING_STEP = 0.001


def fuzzy_and(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Fuzzy AND, (p ∧ q)_i = min(p_i, q_i) (Algorithm 1, step 2)."""
    return np.minimum(p, q)


def fuzzy_or(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Fuzzy OR, (p ∨ q)_i = max(p_i, q_i) (used by eq. (7))."""
    return np.maximum(p, q)


def norm(p: np.ndarray) -> np.ndarray:
    """City-block norm |p| = Σ_i p_i over the last axis (Algorithm 1, step 2).

    The components are added strictly left to right. numpy's own ``sum`` switches between
    pairwise and sequential order with the array layout, and the search compares a match
    against vigilance 1.0 exactly, so every norm in the package is summed in this one order.
    """
    p = np.asarray(p, dtype=float)
    if p.shape[-1] == 0:
        return np.zeros(p.shape[:-1])
    if p.ndim == 1:  # plain floats: the same additions without numpy call overhead
        return np.float64(left_to_right_sum(p.tolist(), 0, p.shape[0]))
    total = p[..., 0].copy()
    for i in range(1, p.shape[-1]):
        total += p[..., i]
    return total


@jitable
def left_to_right_sum(values, start, stop):
    """values[start] + values[start + 1] + ... + values[stop - 1], added strictly left to right
    (0.0 for none): :func:`norm` of one vector, the order it fixes. Python passes a list of
    floats; compiled code (a template field's norm, an encoded state's) an array.
    """
    if stop <= start:
        return 0.0
    total = values[start]
    for i in range(start + 1, stop):
        total += values[i]
    return total


@jitable
def choice_term(overlap, template_norm, choice_parameter, contribution):
    """One field's term of the choice function, γ^k |x^k ∧ w_j^k| / (α^k + |w_j^k|)."""
    return contribution * overlap / (choice_parameter + template_norm)


def choice_function(
    overlaps: Sequence[np.ndarray | float],
    template_norms: Sequence[np.ndarray | float],
    choice_parameters: Sequence[float],
    contributions: Sequence[float],
) -> np.ndarray:
    """Code activation, Algorithm 1 step 2: T_j = Σ_k γ^k |x^k ∧ w_j^k| / (α^k + |w_j^k|).

    Each argument holds one entry per field taking part in the choice: ``overlaps[k]`` is
    |x^k ∧ w_j^k| and ``template_norms[k]`` is |w_j^k|, as scalars for one node or as arrays over
    all nodes. The fields are added in the order given.
    """
    total = 0.0
    for overlap, template_norm, alpha, gamma in zip(
        overlaps, template_norms, choice_parameters, contributions, strict=True
    ):
        total = total + choice_term(overlap, template_norm, alpha, gamma)
    return total


def match_function(overlap: np.ndarray | float, input_norm: np.ndarray | float) -> np.ndarray:
    """Template matching, Algorithm 1 step 6: m_j^k = |x^k ∧ w_j^k| / |x^k|.

    A field whose input is all zeros (|x^k| = 0) matches every template perfectly, m = 1
    [choice]: it carries no information to mismatch on.
    """
    overlap = np.asarray(overlap, dtype=float)
    input_norm = np.asarray(input_norm, dtype=float)
    if input_norm.ndim == 0:
        # One field: the common case in the search, kept free of masking work.
        return overlap / input_norm if input_norm > 0.0 else np.ones_like(overlap)
    input_norm = np.broadcast_to(input_norm, overlap.shape)
    safe = np.where(input_norm > 0.0, input_norm, 1.0)
    return np.where(input_norm > 0.0, overlap / safe, 1.0)


def tracked_state_vigilance(
    state_vigilance: float, state_match: float, step: float = MATCH_TRACKING_STEP
) -> float:
    """Match tracking, Algorithm 1 step 10: ρ^1 ← max(ρ^1, min(m_J^1 + ψ, 1)).

    The paper writes only ρ^1 = min(m + ψ, 1); the outer max keeps the state vigilance from ever
    going down within one search, as the 2008 reference simulator does.
    """
    return np.maximum(state_vigilance, np.minimum(state_match + step, 1.0))


def _clip_unit(values: np.ndarray) -> np.ndarray:
    """np.clip(values, 0, 1), at a third of its call overhead on a short template."""
    return np.minimum(np.maximum(0.0, values), 1.0)


def standard_template_learning(
    inputs: np.ndarray, template: np.ndarray, learning_rate: np.ndarray | float
) -> np.ndarray:
    """Template learning, eq. (1): w ← (1 − β) w + β (x ∧ w).

    Mathematically the template can only go down (x ∧ w ≤ w), which is what makes ART learning
    stable; rounding of the convex combination can overshoot w by one ulp, so the result is capped
    at the old template.
    """
    new = template_mix(template, fuzzy_and(inputs, template), learning_rate)
    return _clip_unit(np.minimum(new, template))


def bidirectional_template_learning(
    inputs: np.ndarray, template: np.ndarray, learning_rate: np.ndarray | float
) -> np.ndarray:
    """Bi-directional template learning (BiLearn), eq. (7): w ← (1 − β)(x ∨ w) + β (x ∧ w).

    With β = 1 this is exactly eq. (1); with β < 1 the template can move up towards the input as
    well as down, following the trend of a fluctuating Q value.
    """
    new = template_mix(fuzzy_or(inputs, template), fuzzy_and(inputs, template), learning_rate)
    return _clip_unit(new)


@jitable
def template_mix(outer, inner, learning_rate):
    """(1 − β) outer + β inner: the arithmetic of eqs. (1) and (7), written once.

    Eq. (1) mixes the template w with x ∧ w; eq. (7) mixes x ∨ w with x ∧ w. Plain operators,
    so one template component (compiled or not) or whole arrays go through the same code.
    """
    return (1.0 - learning_rate) * outer + learning_rate * inner


@jitable
def standard_template_learning_scalar(x, w, learning_rate):
    """:func:`standard_template_learning` of one component, as the compiled agent step runs it."""
    return min(max(0.0, min(template_mix(w, min(x, w), learning_rate), w)), 1.0)


@jitable
def bidirectional_template_learning_scalar(x, w, learning_rate):
    """:func:`bidirectional_template_learning` of one component, as compiled code runs it."""
    return min(max(0.0, template_mix(max(x, w), min(x, w), learning_rate)), 1.0)


@jitable
def reinforced_confidence(confidence: np.ndarray | float, reinforcement_rate: float):
    """Confidence reinforcement (§III-C): c ← c + η (1 − c)."""
    return confidence + reinforcement_rate * (1.0 - confidence)


def decayed_confidence(confidence: np.ndarray | float, decay_rate: float):
    """Confidence decay after every trial (§III-C): c ← c − ζ c."""
    return confidence - decay_rate * confidence


def prunable(
    confidence: np.ndarray, age: np.ndarray, confidence_threshold: float, age_threshold: int
) -> np.ndarray:
    """Pruning rule (§III-C): a node goes when c_j < c^rec and σ_j ≥ σ^old."""
    return (confidence < confidence_threshold) & (age >= age_threshold)
