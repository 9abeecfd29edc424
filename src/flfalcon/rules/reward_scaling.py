"""Rewards of any range, with any discount, for bounded Q-learning (2)(3).

Bounded Q-learning keeps every Q in [0, 1] (Teng & Tan 2015, §III-B). That suits the paper's
domains, whose rewards already lie in [0, 1], and no other: a reward of -1 a step drives every
Q to 0. These functions give the affine reward map under which any task's values fit [0, 1]
and keep their order, and the value of a terminal state under it.

The map (derivation)
--------------------
Let every one-step reward lie in [r_lo, r_hi], and let L = min(r_lo, 0), H = max(r_hi, 0),
H > L. With the discount γ < 1, map each reward by

    r' = a r + b,   a = (1 - γ) / (H - L),   b = -a L.

1. *Bounded.* r ∈ [L, H] gives r' ∈ [0, 1 - γ], so any discounted sum of mapped rewards lies in
   [0, (1 - γ) Σ_t γ^t] = [0, 1]: every Q the rule can reach is a value of the task, and the
   clip in (2) never acts on a correctly bounded estimate.
2. *Episodic tasks.* An episode that ends after T steps is the infinite sequence r_0, ...,
   r_{T-1}, 0, 0, ...: after the end no reward comes. The zero rewards map to b as well, so the
   state after a terminal step is worth Σ_t γ^t b = b / (1 - γ) = -L / (H - L), not 0 and not
   1. That is :func:`terminal_value`, and the reason the range must contain 0: "no further
   reward" is itself one of the rewards.
3. *Policy invariance.* For every policy and every state-action pair, the mapped return is
   G' = Σ_t γ^t (a r_t + b) = a G + b / (1 - γ), with a > 0. So Q'(s, a) = a Q(s, a) +
   b / (1 - γ): the map keeps the order of returns, and with it the greedy policy and the
   optimal one. An affine map without the matching terminal value is *not* invariant: with
   the terminal bootstrapping 0, a task paying r' ≥ 0 every step makes staying alive worth more
   than reaching the goal.
4. *Discount.* The factor (1 - γ) is what keeps the sum in [0, 1]: with γ = 0.99 the rewards are
   scaled by about 1/100 of their range.

Hand-worked (CliffWalking, rewards -1 and -100, γ = 0.9): L = -100, H = 0, a = 0.001, b = 0.1;
a step of -1 maps to 0.099, the cliff to 0, and the terminal value is 1: reaching the goal is
worth the most, as it should, since every further step costs.

Under the map, the factor (1 - Q) of (2) is no longer needed (:func:`mapped_q_update`).

With no map in force (the paper's domains), the rewards are used as they are and the terminal
value of "no further reward" is 0.
"""

from __future__ import annotations

import math

from flfalcon.art.kernels import jitable

__all__ = [
    "RewardMap",
    "mapped_q_update",
    "reward_map",
    "scaled_reward",
    "terminal_value",
    "unscaled_value",
    "widened_map",
]


class RewardMap(tuple):
    """``(scale, offset, low, high)``: r' = scale r + offset for rewards in [low, high]."""

    __slots__ = ()

    def __new__(cls, scale: float, offset: float, low: float, high: float):
        return super().__new__(cls, (scale, offset, low, high))

    def __getnewargs__(self):  # so that copy and pickle rebuild it from its four numbers
        return tuple(self)

    scale = property(lambda self: self[0])
    offset = property(lambda self: self[1])
    low = property(lambda self: self[2])
    high = property(lambda self: self[3])


def reward_map(reward_low: float, reward_high: float, discount: float) -> RewardMap:
    """The affine map r' = a r + b for one-step rewards in [reward_low, reward_high].

    a = (1 - γ) / (H - L), b = -a L, with L = min(reward_low, 0), H = max(reward_high, 0)
    (module docstring). ``low`` and ``high`` of the result are L and H.
    """
    low, high = float(reward_low), float(reward_high)
    if not (math.isfinite(low) and math.isfinite(high)) or low > high:
        raise ValueError(
            f"reward_range must be two finite numbers (low, high) with low <= high, got "
            f"({reward_low!r}, {reward_high!r})"
        )
    if not 0.0 <= discount < 1.0:
        raise ValueError(f"a reward map needs a discount in [0, 1), got {discount!r}")
    low, high = min(low, 0.0), max(high, 0.0)
    if high == low:  # every reward is 0: any positive scale keeps the order
        high = 1.0
    scale = (1.0 - discount) / (high - low)
    # A span that overflows (1e308 - -1e308) scales every reward to 0, so nothing is learned; a
    # subnormal one (1e-320) makes the scale inf: both are refused, not learned from.
    if not (math.isfinite(scale) and scale > 0.0 and math.isfinite(scale * high - scale * low)):
        raise ValueError(
            f"the reward range [{low!r}, {high!r}] has no usable map: its scale "
            f"(1 - discount) / (high - low) is {scale!r}, not a positive finite number; "
            "rescale the rewards (e.g. gymnasium.wrappers.TransformReward)"
        )
    return RewardMap(scale, -scale * low, low, high)


def scaled_reward(reward: float, mapping: RewardMap) -> float:
    """r' = a r + b (module docstring, step 1), in [0, 1 - γ] for r in the map's range."""
    return mapping.scale * reward + mapping.offset


def terminal_value(mapping: RewardMap | None, discount: float) -> float:
    """The value of the state after a terminal step: no further reward, mapped.

    b / (1 - γ) = -L / (H - L) (module docstring, step 2); 0 with no map in force.
    """
    if mapping is None:
        return 0.0
    return mapping.offset / (1.0 - discount)


def unscaled_value(q: float, mapping: RewardMap, discount: float) -> float:
    """A mapped value Q' back in the task's units: Q = (Q' - b / (1 - γ)) / a (step 3)."""
    return (q - mapping.offset / (1.0 - discount)) / mapping.scale


def widened_map(
    mapping: RewardMap, reward: float, discount: float
) -> tuple[RewardMap, float, float]:
    """The map for a range widened to include ``reward``, and how old values move into it.

    Returns ``(new_map, k, c)`` such that a value Q' of the old map is k Q' + c in the new one:
    k = a_new / a_old ∈ (0, 1] and c = (b_new - k b_old) / (1 - γ), from step 3 applied to
    both maps. The move is increasing and affine, so it commutes with min and max: a fuzzy-ART
    reward template (w, 1 - u) of the interval [w, u] becomes exactly that of [k w + c, k u + c].
    """
    new = reward_map(min(mapping.low, reward), max(mapping.high, reward), discount)
    k = new.scale / mapping.scale
    c = (new.offset - k * mapping.offset) / (1.0 - discount)
    return new, k, c


@jitable
def mapped_q_update(q, td_error, learning_rate=0.1):
    """Q-learning's own update, Q ← Q + α TD_err, for mapped rewards [choice].

    Under the map every target r' + γ max Q(s', ·) lies in [0, (1 - γ) + γ] = [0, 1] when the
    Q values do, so Q + α (target - Q), a convex combination of Q and the target for α ≤ 1,
    stays in [0, 1] by itself. The factor (1 - Q) of eq. (2) then only slows learning near
    Q = 1, which is where the map puts most values of a task that pays a little every step
    (the values of CliffWalking sit in [0.97, 0.99] at γ = 0.9: (1 - Q) is 1/50 there).
    The result is clipped to [0, 1] against rounding only.
    """
    return float(min(max(q + learning_rate * td_error, 0.0), 1.0))
