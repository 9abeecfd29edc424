"""Evaluating a trained agent: ``evaluate_policy``, with Stable-Baselines3's signature.

The agent plays whole episodes with :meth:`~flfalcon.agents.base.Agent.predict` and learns
nothing. The episodes are capped like :meth:`~flfalcon.agents.base.Agent.learn`'s trials, and
their success is judged by :func:`~flfalcon.agents.success.episode_success`, the rule the
training records use.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Iterator

import gymnasium as gym
import numpy as np

from flfalcon.agents.base import (
    DEFAULT_MAX_TRIAL_STEPS,
    Agent,
    check_single_env,
    checked_reset,
    checked_step,
    has_time_limit,
)
from flfalcon.agents.success import episode_success

__all__ = ["evaluate_policy", "evaluation_copy", "play_episode", "step_cap", "success_rate"]

#: The stream of the generator an evaluation draws from, apart from the agent's training one.
_EVALUATION_STREAM = 0xE7A1


def _positive_int(value, name: str, allow_none: bool = True) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _seed(value, name: str = "seed") -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer or None, got {value!r}")
    return int(value)


def step_cap(env: gym.Env, max_episode_steps: int | None) -> int | None:
    """The step cap of an episode: ``max_episode_steps`` if given, else none where the env has a
    time limit of its own, else :data:`~flfalcon.agents.base.DEFAULT_MAX_TRIAL_STEPS`.

    Parameters
    ----------
    env : gymnasium.Env
        The environment.
    max_episode_steps : int or None
        A cap given by the caller.

    Returns
    -------
    int or None
        The cap, or None when the env's own time limit ends its episodes.
    """
    cap = _positive_int(max_episode_steps, "max_episode_steps")
    if cap is None and not has_time_limit(env):
        cap = DEFAULT_MAX_TRIAL_STEPS
    return cap


def evaluation_copy(agent: Agent) -> Agent:
    """The agent to play evaluation episodes with: a copy, where the agent allows one.

    Acting changes some of an agent's state even without learning: a FALCON agent's running
    observation bounds grow with every observation it encodes, until they are frozen. A copy
    keeps an evaluation in the middle of training from changing the training. An agent whose
    class sets ``copy_to_evaluate = False`` (a Stable-Baselines3 learner, whose ``predict``
    changes nothing and whose networks are costly to copy) plays itself.

    Parameters
    ----------
    agent : Agent
        The agent to evaluate.

    Returns
    -------
    Agent
        ``copy.deepcopy(agent)``, or ``agent`` itself.
    """
    if not getattr(agent, "copy_to_evaluate", True):
        return agent
    return copy.deepcopy(agent)


@contextlib.contextmanager
def _evaluation_generator(agent: Agent, seed: int | None) -> Iterator[None]:
    """Give the agent a generator of its own while it evaluates, so that an evaluation draws
    the same choices wherever training stands, and leaves the training stream as it was."""
    saved = agent.rng
    entropy = [agent.seed, _EVALUATION_STREAM] + ([seed] if seed is not None else [])
    agent.rng = np.random.default_rng(entropy)
    try:
        yield
    finally:
        agent.rng = saved


def play_episode(
    agent: Agent,
    env: gym.Env,
    seed: int | None = None,
    deterministic: bool = True,
    max_episode_steps: int | None = None,
    on_step=None,
) -> tuple[float, int, bool | None]:
    """Play one episode with ``agent.predict``, learning nothing.

    Parameters
    ----------
    agent : Agent
        The agent.
    env : gymnasium.Env
        The environment; it is reset with ``seed``.
    seed : int or None
        The reset's seed.
    deterministic : bool
        Passed to :meth:`~flfalcon.agents.base.Agent.predict`.
    max_episode_steps : int or None
        The step cap, as :func:`step_cap` resolves it; reaching it is a truncation.
    on_step : callable, optional
        ``on_step(obs, info, done)``, called at the reset and after every step (``play``
        renders there).

    Returns
    -------
    tuple of (float, int, bool or None)
        The episode's return, its length in steps and its success
        (:func:`~flfalcon.agents.success.episode_success`).
    """
    cap = step_cap(env, max_episode_steps)
    obs, info = checked_reset(env, seed)
    terminated = truncated = False
    steps, total = 0, 0.0
    if on_step is not None:
        on_step(obs, info, False)
    while not (terminated or truncated):
        action = agent.predict(obs, info, deterministic=deterministic)
        obs, reward, terminated, truncated, info = checked_step(env, action)
        steps += 1
        total += float(reward)
        if cap is not None and steps >= cap and not terminated:
            truncated = True
        if on_step is not None:
            on_step(obs, info, terminated or truncated)
    return total, steps, episode_success(env, info, terminated, truncated, total)


def evaluate_policy(
    agent: Agent,
    env: gym.Env,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
    return_episode_rewards: bool = False,
    max_episode_steps: int | None = None,
):
    """Play ``n_eval_episodes`` episodes with the agent's policy and report their returns.

    The signature and results follow Stable-Baselines3's ``evaluate_policy``. The agent learns
    nothing: it plays through a copy (:func:`evaluation_copy`), which draws any random choice
    (ties and exploration with ``deterministic=False``, a random agent's actions) from a
    generator of its own, so an evaluation in the middle of training leaves the training as it
    would have been without it.

    Parameters
    ----------
    agent : Agent
        A trained agent (any preset).
    env : gymnasium.Env
        The environment to evaluate on: a single env, not a vector env.
    n_eval_episodes : int, default 10
        How many episodes to play.
    deterministic : bool, default True
        ``True`` plays the greedy policy; ``False`` the exploring one
        (:meth:`~flfalcon.agents.base.Agent.predict`).
    seed : int or None
        Episode ``i`` (from 0) resets with seed ``seed + i``; with None every reset is unseeded
        and continues the env's generator.
    return_episode_rewards : bool, default False
        Return the per-episode values instead of their mean and standard deviation.
    max_episode_steps : int or None
        Cap every episode at this many steps (a truncation). Without it the env's own time limit
        ends episodes, and an env with none is capped at
        :data:`~flfalcon.agents.base.DEFAULT_MAX_TRIAL_STEPS`, as in ``learn``.

    Returns
    -------
    tuple
        ``(mean_return, std_return)`` (population standard deviation, as SB3's), or with
        ``return_episode_rewards=True`` ``(episode_returns, episode_lengths,
        episode_successes)``: lists of floats, ints and ``bool`` or ``None`` (success unknown
        for the env, :func:`~flfalcon.agents.success.episode_success`).

    Examples
    --------
    >>> import gymnasium as gym
    >>> import flfalcon
    >>> env = gym.make("FrozenLake-v1", is_slippery=False)
    >>> agent = flfalcon.make_agent("td-falcon", env)
    >>> _ = agent.learn(env, trials=50, seed=0)
    >>> mean, std = flfalcon.evaluate_policy(agent, env, n_eval_episodes=5, seed=0)
    """
    check_single_env(env)
    n = _positive_int(n_eval_episodes, "n_eval_episodes", allow_none=False)
    seed = _seed(seed)
    step_cap(env, max_episode_steps)  # refuses a bad cap before any episode runs
    returns: list[float] = []
    lengths: list[int] = []
    successes: list[bool | None] = []
    player = evaluation_copy(agent)
    with _evaluation_generator(player, seed):
        for i in range(n):
            total, steps, success = play_episode(
                player,
                env,
                seed=None if seed is None else seed + i,
                deterministic=bool(deterministic),
                max_episode_steps=max_episode_steps,
            )
            returns.append(total)
            lengths.append(steps)
            successes.append(success)
    if return_episode_rewards:
        return returns, lengths, successes
    return float(np.mean(returns)), float(np.std(returns))


def success_rate(successes: list[bool | None]) -> float:
    """The share of successes among episodes of known success; NaN if none is known.

    Parameters
    ----------
    successes : list of bool or None
        Per-episode successes, as :func:`evaluate_policy` returns them.

    Returns
    -------
    float
    """
    known = [s for s in successes if s is not None]
    return sum(known) / len(known) if known else math.nan
