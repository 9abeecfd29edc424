"""Observation encoders: a Gymnasium observation becomes FALCON's state vector in [0, 1].

- A bounded ``Box`` is scaled to [0, 1] and complement-coded, x -> (x, 1 - x), so that fuzzy AND
  learns an interval per component. Components the environment declares one-hot (through the
  attribute ``one_hot_groups`` of its unwrapped env: ``((start, stop), ...)``) are copied as they
  are: a one-hot code needs no complement (SPEC §2).
- A ``Discrete(n)`` observation becomes a one-hot vector of n values.

For Minefield the result is SPEC §2's 18 values: 5 sonar readings, their 5 complements, and the
8-way one-hot target bearing.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np


def observation_key(obs) -> tuple | None:
    """An observation's exact identity, for caches: its dtype, shape and bytes.

    None for anything but a numeric array (bool, int or float), which is checked afresh each
    time. dtype and shape are part of the key, so bytes read as another dtype are another key.
    """
    try:
        array = np.asarray(obs)
    except (TypeError, ValueError):  # e.g. a ragged list
        return None
    if array.dtype.kind not in "biuf":
        return None
    return (array.dtype.str, array.shape, array.tobytes())


class ObservationEncoder:
    """Encode and check observations of one observation space."""

    def __init__(
        self, observation_space: gym.spaces.Space, one_hot_groups: Sequence[Sequence[int]] = ()
    ) -> None:
        self.space = observation_space
        if isinstance(observation_space, gym.spaces.Discrete):
            self.kind = "discrete"
            self.n_values = int(observation_space.n)
            self.start = int(observation_space.start)
            self.size = self.n_values
            return
        if not isinstance(observation_space, gym.spaces.Box):
            raise ValueError(
                "the agent needs a bounded Box or a Discrete observation space, got "
                f"{type(observation_space).__name__}"
            )
        low = np.asarray(observation_space.low, dtype=float).ravel()
        high = np.asarray(observation_space.high, dtype=float).ravel()
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("the agent needs a bounded Box observation space (finite low/high)")
        self.kind = "box"
        self.shape = tuple(observation_space.shape)
        self.low, self.high = low, high
        self.span = np.where(high > low, high - low, 1.0)
        one_hot = np.zeros(low.size, dtype=bool)
        for start, stop in one_hot_groups:
            if not 0 <= start < stop <= low.size:
                raise ValueError(f"one-hot group ({start}, {stop}) is outside 0..{low.size}")
            one_hot[start:stop] = True
        self.continuous = np.flatnonzero(~one_hot)
        self.one_hot = np.flatnonzero(one_hot)
        self.size = 2 * self.continuous.size + self.one_hot.size
        self._order = np.concatenate((self.continuous, self.one_hot))

    @classmethod
    def for_env(cls, env: gym.Env) -> ObservationEncoder:
        groups = getattr(env.unwrapped, "one_hot_groups", ())
        return cls(env.observation_space, groups)

    def encode(self, obs) -> np.ndarray:
        """The state vector of one observation; a bad observation raises ``ValueError``."""
        try:
            array = np.asarray(obs)
        except (TypeError, ValueError) as error:  # e.g. a ragged list
            raise ValueError(f"observation must be numeric, got {obs!r}") from error
        if self.kind == "discrete":
            value = array
            if value.shape != () or not np.issubdtype(value.dtype, np.integer):
                raise ValueError(
                    f"observation must be one integer of Discrete({self.n_values}), got {obs!r}"
                )
            index = int(value) - self.start
            if not 0 <= index < self.n_values:
                raise ValueError(
                    f"observation {int(value)} is outside Discrete({self.n_values}, "
                    f"start={self.start})"
                )
            state = np.zeros(self.n_values)
            state[index] = 1.0
            return state
        # Bool, int and float arrays are read as floats; text, complex, dates and objects are
        # refused rather than parsed or truncated.
        if array.dtype.kind not in "biuf":
            raise ValueError(
                f"observation must be numeric (bool, int or float), got dtype {array.dtype}: "
                f"{obs!r}"
            )
        values = array.astype(float)
        if values.shape != self.shape:
            raise ValueError(
                f"observation has shape {values.shape}, the agent expects {self.shape}"
            )
        values = values.ravel()
        # One check covers NaN too (it fails both comparisons); the message is worked out
        # only when something is wrong.
        if not ((values >= self.low) & (values <= self.high)).all():
            self._raise_bad_values(values)
        # x ≤ high implies x - low ≤ high - low in floating point, so this stays in [0, 1].
        picked = ((values - self.low) / self.span)[self._order]
        n = self.continuous.size
        state = np.empty(self.size)
        state[:n] = picked[:n]
        np.subtract(1.0, picked[:n], out=state[n : 2 * n])
        state[2 * n :] = picked[n:]
        return state

    def _raise_bad_values(self, values: np.ndarray) -> None:
        if not np.all(np.isfinite(values)):
            bad = np.flatnonzero(~np.isfinite(values)).tolist()
            raise ValueError(f"observation has NaN or inf at positions {bad}")
        outside = (values < self.low) | (values > self.high)
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(
            f"observation value {values[i]} at position {i} is outside the space's bounds "
            f"[{self.low[i]}, {self.high[i]}]"
        )

    def intervals(self, state_template: np.ndarray) -> list[tuple[float, float]]:
        """The observation intervals a complement-coded state template stands for.

        A template (u, 1 - v) accepts the scaled values in [u, v]; it is mapped back to the
        observation's own units. One-hot components are reported as [w, w].
        """
        if self.kind == "discrete":
            return [(float(w), float(w)) for w in state_template]
        n = self.continuous.size
        result = []
        for i, component in enumerate(self.continuous):
            lower, upper = state_template[i], 1.0 - state_template[n + i]
            scale, offset = self.span[component], self.low[component]
            result.append((float(offset + lower * scale), float(offset + upper * scale)))
        for j in range(self.one_hot.size):
            w = float(state_template[2 * n + j])
            result.append((w, w))
        return result
