"""The paper's benchmark domains as Gymnasium environments. They know nothing of FALCON."""

import gymnasium

from flfalcon.envs.polarity import PolarityFromProgress, progress_polarity

__all__ = [
    "MINEFIELD_ID",
    "MINIGRID_SYMBOLIC_ID",
    "PURSUIT_EVASION_ID",
    "PURSUIT_EVASION_V1_ID",
    "PolarityFromProgress",
    "progress_polarity",
    "register_environments",
]

MINEFIELD_ID = "flfalcon/Minefield-v0"
PURSUIT_EVASION_ID = "flfalcon/PursuitEvasion-v0"
PURSUIT_EVASION_V1_ID = "flfalcon/PursuitEvasion-v1"
MINIGRID_SYMBOLIC_ID = "flfalcon/MiniGridSymbolic-v0"


def register_environments() -> None:
    """Register ``flfalcon/...`` ids with Gymnasium; safe to call more than once.

    ``flfalcon/Minefield-v0`` is :class:`flfalcon.envs.minefield.MinefieldEnv`. It is registered
    without ``max_episode_steps``: the environment truncates itself after ``max_steps``, so
    ``gymnasium.make`` adds no ``TimeLimit`` wrapper and ``make(..., max_steps=n)`` just works.

    ``flfalcon/PursuitEvasion-v0`` is :class:`flfalcon.envs.pursuit_evasion.PursuitEvasionEnv`,
    likewise without ``max_episode_steps``: its mission ends by itself after ``mission_steps``.
    ``flfalcon/PursuitEvasion-v1`` is its revision
    :class:`flfalcon.envs.pursuit_evasion_v1.PursuitEvasionV1Env`, registered the same way.

    ``flfalcon/MiniGridSymbolic-v0`` is a MiniGrid Empty or DoorKey room observed by its
    symbolic state: the agent's cell and heading, and in DoorKey the key and the door
    (:mod:`flfalcon.envs.minigrid_symbolic`; needs ``minigrid``). It keeps MiniGrid's own
    time limit.
    """
    for env_id, entry_point, limit in _REGISTRY:
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, **limit)


# id, entry point, and the time limit gymnasium.make adds: none for the paper's domains, which
# end their trials themselves; MiniGrid's own for the MiniGrid room (the registry's default).
_REGISTRY = (
    (MINEFIELD_ID, "flfalcon.envs.minefield:MinefieldEnv", {"max_episode_steps": None}),
    (
        PURSUIT_EVASION_ID,
        "flfalcon.envs.pursuit_evasion:PursuitEvasionEnv",
        {"max_episode_steps": None},
    ),
    (
        PURSUIT_EVASION_V1_ID,
        "flfalcon.envs.pursuit_evasion_v1:PursuitEvasionV1Env",
        {"max_episode_steps": None},
    ),
    (MINIGRID_SYMBOLIC_ID, "flfalcon.envs.minigrid_symbolic:make_symbolic_minigrid", {}),
)
