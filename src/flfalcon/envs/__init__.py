"""The paper's benchmark domains as Gymnasium environments. They know nothing of FALCON."""

import gymnasium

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

    ``flfalcon/MiniGridSymbolic-v0`` is a MiniGrid room observed by the agent's cell and heading
    (:mod:`flfalcon.envs.minigrid_symbolic`; needs ``minigrid``). It keeps MiniGrid's own
    time limit.
    """
    if MINEFIELD_ID not in gymnasium.registry:
        gymnasium.register(
            id=MINEFIELD_ID,
            entry_point="flfalcon.envs.minefield:MinefieldEnv",
            max_episode_steps=None,
        )
    if PURSUIT_EVASION_ID not in gymnasium.registry:
        gymnasium.register(
            id=PURSUIT_EVASION_ID,
            entry_point="flfalcon.envs.pursuit_evasion:PursuitEvasionEnv",
            max_episode_steps=None,
        )
    if PURSUIT_EVASION_V1_ID not in gymnasium.registry:
        gymnasium.register(
            id=PURSUIT_EVASION_V1_ID,
            entry_point="flfalcon.envs.pursuit_evasion_v1:PursuitEvasionV1Env",
            max_episode_steps=None,
        )
    if MINIGRID_SYMBOLIC_ID not in gymnasium.registry:
        gymnasium.register(
            id=MINIGRID_SYMBOLIC_ID,
            entry_point="flfalcon.envs.minigrid_symbolic:make_symbolic_minigrid",
        )
