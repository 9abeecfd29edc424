"""A MiniGrid environment with a symbolic observation: what the task's state is made of.

MiniGrid (``pip install minigrid``, or ``flfalcon[classic]``) observes a 7 x 7 x 3 image of
object, colour and state indices. Scaled as a Box it would leave one index step 1/255 of the
range, and most of the image is walls. This wrapper observes instead the few values that make
up the state of the layouts it knows, and refuses every other layout, since there the agent's
cell alone would leave the task unlearnable without a word.

Observation Space
-----------------
A ``MultiDiscrete``; cells are (column, row), 0 at the top left, the outer walls included, and
the direction is MiniGrid's ``agent_dir`` (0 east, 1 south, 2 west, 3 north).

=========================  ===================================  ==============================
layout                     observation                          space
=========================  ===================================  ==============================
``MiniGrid-Empty-*``       agent column, row, direction         ``[width, height, 4]``
``MiniGrid-DoorKey-*``     the same, then: key carried (0/1),   ``[width, height, 4, 2, 3,
                           door state (0 open, 1 closed,        width, height, width,
                           2 locked), key column and row ((0,   height]``
                           0) while carried), door column and
                           row
=========================  ===================================  ==============================

The goal, which both missions name, is always in the bottom-right free cell
``(width - 2, height - 2)`` of these layouts, so its cell tells the agent nothing and is left
out. In DoorKey the dividing wall runs through the door's column, so the door's cell places the
wall too.

TD-FALCON learns ``MiniGrid-DoorKey-5x5-v0`` through this observation on its generic defaults:
``docs/experiments/minigrid-doorkey.toml`` runs it against random actions, and its header gives
the numbers of that run.

Action Space, Rewards, Episode End
----------------------------------
MiniGrid's own: ``Discrete(7)`` (left, right, forward, pickup, drop, toggle, done), reward
``1 - 0.9 * (steps / max_steps)`` on reaching the goal and 0 otherwise, truncation after
``max_steps`` (``4 * size**2`` for ``MiniGrid-Empty-*``, ``10 * size**2`` for DoorKey).

Arguments
---------
``env_id`` (``"MiniGrid-Empty-5x5-v0"``): the MiniGrid environment to wrap, one of the layouts
above (``MiniGrid-Empty-Random-*`` included); any other raises ``ValueError``. Each reset checks
that the grid holds only what the layout's observation describes, and raises otherwise. It must
be a registered id, without gymnasium's ``"module:Env"`` form, which imports the module (the id
may come from a model file): import the module that registers an environment first.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

__all__ = ["SymbolicState", "make_symbolic_minigrid"]

#: MiniGrid's door states, as its image encodes them.
DOOR_OPEN, DOOR_CLOSED, DOOR_LOCKED = 0, 1, 2


def _layouts() -> dict[type, tuple[str, frozenset[str]]]:
    """MiniGrid env class -> (layout name, the object types its grid may hold)."""
    from minigrid.envs import DoorKeyEnv, EmptyEnv

    return {
        EmptyEnv: ("empty", frozenset({"wall", "goal"})),
        DoorKeyEnv: ("doorkey", frozenset({"wall", "goal", "key", "door"})),
    }


class SymbolicState(gym.ObservationWrapper):
    """Observe a MiniGrid Empty or DoorKey room by its symbolic state (module docstring)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        base = env.unwrapped
        known = _layouts()
        if type(base) not in known:
            env_id = env.spec.id if env.spec is not None else type(base).__name__
            raise ValueError(
                f"flfalcon/MiniGridSymbolic-v0 observes MiniGrid-Empty-* and "
                f"MiniGrid-DoorKey-* layouts, got {env_id} ({type(base).__name__}), whose state "
                "it cannot represent; wrap that env's image observation instead, e.g. "
                "minigrid.wrappers.ImgObsWrapper"
            )
        self.layout, self._allowed = known[type(base)]
        w, h = base.width, base.height
        nvec = [w, h, 4] if self.layout == "empty" else [w, h, 4, 2, 3, w, h, w, h]
        self.observation_space = gym.spaces.MultiDiscrete(nvec)

    def observation(self, observation) -> np.ndarray:
        base = self.env.unwrapped
        x, y = base.agent_pos
        values = [int(x), int(y), int(base.agent_dir)]
        if self.layout == "doorkey":
            values.extend(self._key_and_door(base))
        return np.array(values, dtype=np.int64)

    def reset(self, **kwargs):
        obs, info = super().reset(**kwargs)
        self._check_grid(self.env.unwrapped)
        return obs, info

    def _check_grid(self, base) -> None:
        """Raise unless the new grid holds only what the observation describes."""
        goal = (base.width - 2, base.height - 2)
        counts: dict[str, int] = {}
        for index, cell in enumerate(base.grid.grid):
            if cell is None:
                continue
            where = (index % base.width, index // base.width)
            if cell.type not in self._allowed or (cell.type == "goal" and where != goal):
                raise ValueError(
                    f"the MiniGrid layout holds a {cell.type} at {where}, which "
                    f"flfalcon/MiniGridSymbolic-v0's {self.layout} observation does not describe"
                )
            counts[cell.type] = counts.get(cell.type, 0) + 1
        expected = {"goal": 1} if self.layout == "empty" else {"goal": 1, "key": 1, "door": 1}
        found = {kind: counts.get(kind, 0) for kind in expected}
        if found != expected:
            raise ValueError(
                f"the MiniGrid {self.layout} layout must hold {expected}, its grid holds {found}"
            )

    @staticmethod
    def _key_and_door(base) -> list[int]:
        carried = base.carrying is not None and base.carrying.type == "key"
        key = door = None
        for index, cell in enumerate(base.grid.grid):
            if cell is not None and cell.type in ("key", "door"):
                where = (index % base.width, index // base.width)
                if cell.type == "key":
                    key = where
                else:
                    door, door_object = where, cell
        if door is None:
            raise ValueError("the MiniGrid DoorKey layout has no door")
        if key is None and not carried:
            raise ValueError("the MiniGrid DoorKey layout has no key and the agent carries none")
        state = (
            DOOR_OPEN
            if door_object.is_open
            else DOOR_LOCKED
            if door_object.is_locked
            else DOOR_CLOSED
        )
        key_cell = (0, 0) if carried else key
        return [int(carried), state, *key_cell, *door]


def make_symbolic_minigrid(env_id: str = "MiniGrid-Empty-5x5-v0", **kwargs) -> gym.Env:
    """``gymnasium.make(env_id)`` (its own time limit included) observed symbolically."""
    try:
        import minigrid  # noqa: F401 - registers MiniGrid-* ids
    except ImportError as error:
        from flfalcon.install import extra_install_hint

        raise ImportError(
            "the MiniGrid environments need the minigrid package: " + extra_install_hint("classic")
        ) from error
    # gymnasium.make("mod:Env-v0") imports mod: the id may come from a model file.
    if not isinstance(env_id, str) or ":" in env_id or env_id not in gym.registry:
        raise ValueError(
            "env_id must be a registered environment id, without gymnasium's 'module:' prefix "
            f"(import the module that registers it first), got {env_id!r}"
        )
    return SymbolicState(gym.make(env_id, **kwargs))
