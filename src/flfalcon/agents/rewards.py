"""Where an agent's rewards come from and how they reach bounded Q-learning (2)(3).

:class:`RewardScaler` applies :mod:`flfalcon.rules.reward_scaling` for one agent, in one of three
modes, set by ``FalconConfig.reward_range``:

- ``None`` (the paper's domains): rewards are used as they are. Bounded Q-learning needs them in
  [0, 1]; any other reward raises, saying what to pass, instead of being saturated silently.
- ``(low, high)``, declared by the user or found on the environment by :func:`find_reward_range`:
  the fixed affine map. A reward outside the declared range raises.
- ``"observed"``: the map of the smallest range holding [0, 1] and every reward seen so far.
  When a reward widens it, every stored reward template is moved into the new map exactly
  (:func:`~flfalcon.rules.reward_scaling.widened_map`), so what a node has learned keeps its
  meaning in the task's units.
"""

from __future__ import annotations

import math

import gymnasium as gym

from flfalcon.rules import reward_map, scaled_reward, terminal_value, widened_map

__all__ = ["RewardScaler", "find_reward_range"]

_HINT = (
    "pass reward_range=(low, high), the lowest and highest reward one step can give, or "
    'reward_range="observed" to learn it from the rewards seen'
)


class RewardScaler:
    """One agent's reward map; ``scaled(reward, network)`` is the reward that (3) uses."""

    def __init__(self, reward_range, discount: float) -> None:
        self.mode = (
            "none"
            if reward_range is None
            else "observed"
            if reward_range == "observed"
            else "range"
        )
        self.discount = float(discount)
        if self.mode == "none":
            self.mapping = None
        elif self.mode == "observed":
            self.mapping = reward_map(0.0, 1.0, discount)
        else:
            self.mapping = reward_map(reward_range[0], reward_range[1], discount)
            self._declared = (float(reward_range[0]), float(reward_range[1]))

    @property
    def terminal_value(self) -> float:
        """The value of no further reward under the current map (0 without one)."""
        return terminal_value(self.mapping, self.discount)

    def scaled(self, reward: float, network=None) -> float:
        """The reward as (3) uses it; widens an observed range (moving ``network``'s Q) first."""
        if self.mode == "none":
            if not 0.0 <= reward <= 1.0:
                raise ValueError(
                    f"reward {reward} is outside [0, 1], which bounded Q-learning (2)(3) needs "
                    f"to keep Q in [0, 1]; {_HINT}"
                )
            return reward
        if self.mode == "range":
            low, high = self._declared
            if not low <= reward <= high:
                raise ValueError(
                    f"reward {reward} is outside the declared reward_range [{low}, {high}]; "
                    "pass a range that holds every reward of the environment"
                )
        elif not self.mapping.low <= reward <= self.mapping.high:
            self.mapping, k, c = widened_map(self.mapping, reward, self.discount)
            if network is not None and network.n_nodes:
                # R = (Q, 1 - Q) templates: w1 -> k w1 + c, and w2 = 1 - u -> 1 - (k u + c).
                network.map_field(2, (k, k), (c, 1.0 - k - c))
        return scaled_reward(reward, self.mapping)

    def state(self) -> list[float] | None:
        """The observed range, for a model file."""
        return [self.mapping.low, self.mapping.high] if self.mode == "observed" else None

    def set_state(self, state) -> None:
        if self.mode != "observed" or state is None:
            return
        low, high = state
        self.mapping = reward_map(low, high, self.discount)


def find_reward_range(env: gym.Env) -> tuple[float, float] | None:
    """The reward range an environment declares, if any: ``(low, high)`` or None.

    Looked for, outermost first, on every wrapper and the base env: a
    ``gymnasium.wrappers.ClipReward``'s bounds, ``metadata["reward_range"]``, and a
    ``reward_range`` attribute (Gymnasium before 1.0 had one on every env, (-inf, inf) by
    default, which says nothing and is skipped). A range with an infinite end is skipped too.
    """
    current = env
    while current is not None:
        candidates = []
        if isinstance(current, gym.wrappers.ClipReward):
            args = getattr(current, "_saved_kwargs", {})  # RecordConstructorArgs keeps them
            candidates.append((args.get("min_reward"), args.get("max_reward")))
        metadata = getattr(current, "metadata", None)
        if isinstance(metadata, dict):
            candidates.append(metadata.get("reward_range"))
        candidates.append(current.__dict__.get("reward_range"))
        candidates.append(getattr(type(current), "reward_range", None))
        for candidate in candidates:
            found = _finite_range(candidate)
            if found is not None:
                return found
        current = getattr(current, "env", None)
    return None


def _finite_range(candidate) -> tuple[float, float] | None:
    try:
        low, high = (float(v) for v in candidate)
    except (TypeError, ValueError):
        return None
    if math.isfinite(low) and math.isfinite(high) and low <= high:
        return (low, high)
    return None
