"""A MiniGrid environment with a symbolic observation: the agent's cell and heading.

MiniGrid (``pip install minigrid``, or ``flfalcon[classic]``) observes a 7 x 7 x 3 image of
object, colour and state indices. Scaled as a Box it would leave one index step 1/255 of the
range, and most of the image is walls. In the empty rooms the whole state is the agent's
position and direction, so this wrapper observes exactly that.

Observation Space
-----------------
``MultiDiscrete([width, height, 4])``: column, row (0 at the top left, the outer walls
included) and direction (0 east, 1 south, 2 west, 3 north, MiniGrid's ``agent_dir``).

Action Space, Rewards, Episode End
----------------------------------
MiniGrid's own: ``Discrete(7)`` (only left, right and forward act in an empty room), reward
``1 - 0.9 * (steps / max_steps)`` on reaching the goal and 0 otherwise, truncation after
``max_steps`` (``4 * size**2`` for ``MiniGrid-Empty-*``).

Arguments
---------
``env_id`` (``"MiniGrid-Empty-5x5-v0"``): the MiniGrid environment to wrap; any MiniGrid env
works, but only in the empty rooms is position and direction the whole state. It must be a
registered id, without gymnasium's ``"module:Env"`` form, which imports the module (the id may
come from a model file): import the module that registers an environment first.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

__all__ = ["SymbolicPosition", "make_symbolic_minigrid"]


class SymbolicPosition(gym.ObservationWrapper):
    """Observe ``(column, row, direction)`` of a MiniGrid agent."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        base = env.unwrapped
        self.observation_space = gym.spaces.MultiDiscrete([base.width, base.height, 4])

    def observation(self, observation) -> np.ndarray:
        base = self.env.unwrapped
        x, y = base.agent_pos
        return np.array([x, y, base.agent_dir], dtype=np.int64)


def make_symbolic_minigrid(env_id: str = "MiniGrid-Empty-5x5-v0", **kwargs) -> gym.Env:
    """``gymnasium.make(env_id)`` (its own time limit included) observed symbolically."""
    try:
        import minigrid  # noqa: F401 - registers MiniGrid-* ids
    except ImportError as error:
        raise ImportError(
            "the MiniGrid environments need the minigrid package: pip install 'flfalcon[classic]'"
        ) from error
    # gymnasium.make("mod:Env-v0") imports mod: the id may come from a model file.
    if not isinstance(env_id, str) or ":" in env_id or env_id not in gym.registry:
        raise ValueError(
            "env_id must be a registered environment id, without gymnasium's 'module:' prefix "
            f"(import the module that registers it first), got {env_id!r}"
        )
    return SymbolicPosition(gym.make(env_id, **kwargs))
