"""Whether an episode succeeded: one rule for training records, ``play``, ``evaluate``, summaries.

An environment says what success is in one of three ways, tried in this order:

1. ``info["is_success"]`` on the episode's last step, the key Gymnasium-Robotics and
   Stable-Baselines3 use;
2. ``info["outcome"]``, which flfalcon's own environments (the minefield, Pursuit-Evasion)
   report: the episode succeeded when it is ``"success"``;
3. a rule for the environments of the classic suite, recognised by the class of the unwrapped
   environment (see :data:`SUCCESS_RULES`).

Any other environment has no known notion of success, and :func:`episode_success` returns
``None`` ("unknown") rather than a guess: a run CSV then leaves its ``success`` cell empty, and a
summary reads ``NA`` for the success rate.

The rules of the table, each the goal the environment's own documentation states:

==================================  =============================================================
Environment (unwrapped class)       Success
==================================  =============================================================
CartPole (``CartPoleEnv``)          the pole is still up when the episode is cut (truncated, not
                                    terminated): termination means the pole fell or the cart left
Acrobot (``AcrobotEnv``)            terminated: the free end reached the target height
MountainCar (``MountainCarEnv``,    terminated: the car reached the flag
``Continuous_MountainCarEnv``)
FrozenLake (``FrozenLakeEnv``)      terminated with a positive return: the goal (a hole ends the
                                    episode with 0)
CliffWalking (``CliffWalkingEnv``)  terminated: only the goal ends the episode
Taxi (``TaxiEnv``)                  terminated: only a drop-off at the destination ends it
Blackjack (``BlackjackEnv``)        a positive return: the hand was won
MiniGrid (``MiniGridEnv``)          terminated with a positive return: the mission was completed
                                    (lava ends the episode with 0)
==================================  =============================================================
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import gymnasium as gym

__all__ = ["SUCCESS_RULES", "episode_success", "success_rule_of"]

#: A rule: ``(terminated, truncated, episode_return) -> success``.
SuccessRule = Callable[[bool, bool, float], bool]


def _pole_still_up(terminated: bool, truncated: bool, episode_return: float) -> bool:
    return truncated and not terminated


def _goal_reached(terminated: bool, truncated: bool, episode_return: float) -> bool:
    return terminated


def _goal_with_reward(terminated: bool, truncated: bool, episode_return: float) -> bool:
    return terminated and episode_return > 0


def _won(terminated: bool, truncated: bool, episode_return: float) -> bool:
    return episode_return > 0


#: The classic suite's rules: ``(package, class name) -> rule``. The package is the first part
#: of the module the class is defined in, so a user's class of the same name is not taken for
#: Gymnasium's.
SUCCESS_RULES: dict[tuple[str, str], SuccessRule] = {
    ("gymnasium", "CartPoleEnv"): _pole_still_up,
    ("gymnasium", "AcrobotEnv"): _goal_reached,
    ("gymnasium", "MountainCarEnv"): _goal_reached,
    ("gymnasium", "Continuous_MountainCarEnv"): _goal_reached,
    ("gymnasium", "FrozenLakeEnv"): _goal_with_reward,
    ("gymnasium", "CliffWalkingEnv"): _goal_reached,
    ("gymnasium", "TaxiEnv"): _goal_reached,
    ("gymnasium", "BlackjackEnv"): _won,
    ("minigrid", "MiniGridEnv"): _goal_with_reward,
}


def success_rule_of(env: gym.Env | None) -> SuccessRule | None:
    """The table's rule for ``env`` (or a subclass of a listed class), or None if it has none.

    Parameters
    ----------
    env : gymnasium.Env or None
        The environment, wrapped or not; its unwrapped class decides.

    Returns
    -------
    callable or None
        ``rule(terminated, truncated, episode_return) -> bool``, or None.
    """
    if env is None:
        return None
    base = getattr(env, "unwrapped", env)
    for cls in type(base).__mro__:
        rule = SUCCESS_RULES.get((cls.__module__.split(".", 1)[0], cls.__name__))
        if rule is not None:
            return rule
    return None


def episode_success(
    env: gym.Env | None,
    info: Mapping | None,
    terminated: bool,
    truncated: bool,
    episode_return: float,
) -> bool | None:
    """Whether the episode that just ended succeeded, or None where the env has no such notion.

    Parameters
    ----------
    env : gymnasium.Env or None
        The environment the episode ran in (used only for the table of rules; None skips it).
    info : dict or None
        The ``info`` of the episode's last step.
    terminated, truncated : bool
        The last step's flags, including a truncation by ``learn``'s or ``evaluate_policy``'s
        step cap.
    episode_return : float
        The sum of the episode's rewards.

    Returns
    -------
    bool or None
        ``info["is_success"]`` when given; else, where ``info`` has an ``"outcome"`` key (the
        environments of this package), whether it is ``"success"``; else the rule of
        :data:`SUCCESS_RULES` for the environment; else None (unknown).

    Examples
    --------
    >>> import gymnasium as gym
    >>> env = gym.make("MountainCar-v0")
    >>> episode_success(env, {}, terminated=True, truncated=False, episode_return=-117.0)
    True
    >>> episode_success(None, {}, terminated=True, truncated=False, episode_return=1.0) is None
    True
    """
    info = info if info is not None else {}
    flag = info.get("is_success")
    if flag is not None:
        return bool(flag)
    if "outcome" in info:
        return info["outcome"] == "success"
    rule = success_rule_of(env)
    if rule is None:
        return None
    return bool(rule(bool(terminated), bool(truncated), float(episode_return)))
