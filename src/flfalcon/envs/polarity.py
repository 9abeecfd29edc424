"""A per-step polarity for any environment: ``info["polarity"]`` from a potential's progress.

FL-FALCON's QPolar (4), Certainty-Q (5) and BiReward read a polarity ε(s, a) ∈ {0, 1} for every
step, "obtained using a polarization function aligned to the reward function" (Teng & Tan 2015,
Section IV-A). The paper's domains define it by progress: a minefield step that brings the
vehicle closer to the target has polarity 1. :class:`PolarityFromProgress` gives any
environment that polarity from a potential the user names, such as minus the distance to a
goal.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any

import gymnasium as gym

__all__ = ["PolarityFromProgress", "progress_polarity"]


def progress_polarity(potential_before: float, potential_after: float) -> int:
    """The polarity of a step that moved the potential from ``potential_before`` to
    ``potential_after``: 1 where it rose, 0 where it fell or stayed.

    A step that keeps the potential is not progress, as a minefield step that leaves the
    vehicle as far from the target is not.
    """
    return 1 if potential_after > potential_before else 0


class PolarityFromProgress(gym.Wrapper):
    """Set ``info["polarity"]`` on every step from the progress of a potential.

    The ``info["polarity"]`` protocol, as every FALCON agent of this package reads it:

    - ``info["polarity"]`` is 1 (a good step: the action moved the task on) or 0 (it did not);
      ``True``/``False`` and the floats 1.0/0.0 read the same; any other value raises a
      ``ValueError`` at the agent's learning step.
    - It is read from the ``info`` of ``step``, for the step just taken; ``reset``'s ``info``
      is not read.
    - ``None``, or no key, means the env gives no polarity for that step; the agent's
      ``polarity_rule`` stands in (on an env that is not the paper's, the TD error's sign).
    - An env (or wrapper) that gives it on every step can say so with the class attribute
      ``reports_polarity = True``; :func:`~flfalcon.agents.make_agent` then knows before the
      first step that no stand-in is needed.

    This wrapper gives polarity 1 where the step raised the potential, ``potential(obs, info)``
    of the observation and info after the step against those before it (from ``reset`` or the
    previous step), and 0 where it lowered or kept it (:func:`progress_polarity`). That holds
    on a terminal step too: give the goal the highest potential and reaching it is 1. It
    replaces any ``info["polarity"]`` the env gives itself.

    Parameters
    ----------
    env : gymnasium.Env
        The environment to wrap.
    potential : callable ``(obs, info) -> float``
        The potential of a state, higher nearer the goal: ``lambda obs, info: -distance``.
        It takes the observation and info ``reset``/``step`` return; a potential that needs
        the env's internals can close over the env (``env.unwrapped.agent_pos`` in MiniGrid).
        A value that is not a finite real number raises a ``ValueError`` naming it.

    Examples
    --------
    >>> import gymnasium as gym
    >>> from flfalcon.envs import PolarityFromProgress
    >>> env = gym.make("FrozenLake-v1", is_slippery=False)
    >>> def potential(obs, info):  # minus the Manhattan distance to the goal, cell 15
    ...     return -(abs(obs // 4 - 3) + abs(obs % 4 - 3))
    >>> env = PolarityFromProgress(env, potential)
    >>> _ = env.reset(seed=0)
    >>> env.step(2)[4]["polarity"]  # one cell right: closer
    1
    """

    reports_polarity = True

    def __init__(self, env: gym.Env, potential: Callable[[Any, dict], float]) -> None:
        if not callable(potential):
            raise TypeError(
                f"potential must be a callable (obs, info) -> float, got {type(potential).__name__}"
            )
        super().__init__(env)
        self.potential = potential
        self._last_potential: float | None = None

    def _potential_of(self, obs, info) -> float:
        value = self.potential(obs, info)
        if (
            isinstance(value, bool)
            or not isinstance(value, numbers.Real)
            or not math.isfinite(float(value))
        ):
            raise ValueError(f"potential(obs, info) must return a finite number, got {value!r}")
        return float(value)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_potential = self._potential_of(obs, info)
        return obs, info

    def step(self, action):
        if self._last_potential is None:
            raise gym.error.ResetNeeded("PolarityFromProgress: call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        after = self._potential_of(obs, info)
        info = dict(info)
        info["polarity"] = progress_polarity(self._last_potential, after)
        self._last_potential = after
        return obs, reward, terminated, truncated, info
