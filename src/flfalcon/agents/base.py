"""What every agent shares: the training loop, the per-trial history and the action mask.

The surface follows Stable-Baselines3 (``learn``, ``predict``, ``save``) with the per-step hooks
of Algorithm 2 made public (``act``, ``observe``, ``end_trial``), so a user can also drive the
agent from a loop of their own. An agent knows nothing of files or processes beyond its own
model file, whose format lives in :mod:`flfalcon.agents.model_file`.
"""

from __future__ import annotations

import contextlib
import math
import numbers
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, fields

import gymnasium as gym
import numpy as np

from flfalcon.agents.model_file import model_path, space_to_json, write_model

#: Outcome names of a trial. Environments of this package report them in ``info["outcome"]``.
SUCCESS = "success"
TIMEOUT = "timeout"
#: Steps after which ``learn`` ends a trial of an environment with no time limit of its own
#: [choice]: endless trials (CliffWalking has no limit) would otherwise never end.
DEFAULT_MAX_TRIAL_STEPS = 1000


@dataclass(frozen=True)
class TrialRecord:
    """One trial of training, as the history and the experiment CSVs hold it.

    NaN in a number field means the field has no meaning for the system: the baselines' reward
    vigilance; a Stable-Baselines3 learner's code population, exploitation rate and reward
    vigilance, and PPO's epsilon (:mod:`flfalcon.agents.sb3_adapter`).
    """

    trial: int
    outcome: str
    success: bool
    steps: int
    episode_return: float
    code_population: int | float  # float only as NaN: no code population
    exploitation_rate: float
    epsilon: float
    reward_vigilance: float


TRIAL_FIELDS = tuple(f.name for f in fields(TrialRecord))


class TrainingHistory:
    """The records of :meth:`Agent.learn`, one per trial, with column access."""

    def __init__(self, records: list[TrialRecord] | None = None) -> None:
        self.records: list[TrialRecord] = list(records or [])

    def append(self, record: TrialRecord) -> None:
        self.records.append(record)

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[TrialRecord]:
        return iter(self.records)

    def __getitem__(self, index):
        return self.records[index]

    def column(self, name: str) -> np.ndarray:
        """One field over all trials, e.g. ``history.column("success")``."""
        if name not in TRIAL_FIELDS:
            raise ValueError(f"unknown column {name!r}; expected one of {TRIAL_FIELDS}")
        return np.array([getattr(r, name) for r in self.records])

    def success_rate(self, window: int | None = None) -> float:
        """Share of successful trials, over the last ``window`` trials or all of them."""
        successes = self.column("success")
        if window is not None:
            successes = successes[-window:]
        return float(successes.mean()) if successes.size else math.nan

    def to_dicts(self) -> list[dict]:
        return [asdict(r) for r in self.records]


def info_dict(info) -> Mapping:
    """The env's ``info``: a dict, or None for an empty one; anything else raises."""
    if type(info) is dict:  # what envs return: one type check instead of an ABC's
        return info
    if info is None:
        return {}
    if not isinstance(info, Mapping):
        raise ValueError(f"info must be a dict (the env's info) or None, got {info!r}")
    return info


def check_action(action, n_actions: int, start: int = 0) -> int:
    """The index (0..n_actions-1) of an action of ``Discrete(n_actions, start)``.

    Anything but an integer in start..start+n_actions-1 raises ``ValueError``.
    """
    if type(action) is int and start <= action < start + n_actions:  # the usual case, cheaply
        return action - start
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action.item()
    if (
        isinstance(action, bool | np.bool_)
        or not isinstance(action, int | np.integer)
        or not start <= action < start + n_actions
    ):
        raise ValueError(
            f"action must be an integer in {start}..{start + n_actions - 1}, got {action!r}"
        )
    return int(action) - start


def check_reward(reward) -> float:
    """``reward`` as a float; anything but a finite real number raises ``ValueError``."""
    if type(reward) is float and math.isfinite(reward):  # what envs return: skip the checks
        return reward
    if isinstance(reward, np.ndarray) and reward.shape == ():
        reward = reward.item()
    value = math.nan
    if isinstance(reward, numbers.Real) and not isinstance(reward, bool | np.bool_):
        with contextlib.suppress(OverflowError):  # an int beyond any float stays NaN
            value = float(reward)
    if not math.isfinite(value):
        raise ValueError(f"reward must be a finite number, got {reward!r}")
    return value


def action_mask_of(info: dict | None, n_actions: int) -> np.ndarray:
    """``info["action_mask"]`` as booleans, or every action valid when the env gives none."""
    info = info_dict(info)
    mask = info.get("action_mask")
    if mask is None:
        return np.ones(n_actions, dtype=bool)
    if type(mask) is np.ndarray and mask.dtype == np.bool_ and mask.shape == (n_actions,):
        return mask  # what np.asarray would return: the array itself
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (n_actions,):
        raise ValueError(
            f"info['action_mask'] must hold {n_actions} booleans, got shape {mask.shape}"
        )
    return mask


def has_time_limit(env: gym.Env) -> bool:
    """Whether the env ends its own episodes after a number of steps (a ``TimeLimit`` wrapper).

    flfalcon's own environments end every trial themselves (``max_steps``) and say so with
    ``time_limited = True`` on the unwrapped env.
    """
    current = env
    while current is not None:
        if isinstance(current, gym.wrappers.TimeLimit):
            return True
        current = getattr(current, "env", None)
    return bool(getattr(getattr(env, "unwrapped", env), "time_limited", False))


def _action_space_hint(space) -> str:
    """What to do about an action space the agents cannot take."""
    if isinstance(space, gym.spaces.MultiDiscrete | gym.spaces.Box):
        return (
            "; wrap the environment so that its actions are one Discrete space (e.g. "
            "gymnasium.wrappers.DiscretizeAction for a Box)"
        )
    return ""


def outcome_of(info: dict, terminated: bool, truncated: bool, reward: float) -> str | None:
    """The trial's outcome: ``info["outcome"]`` when the env reports it.

    Otherwise [choice]: a termination with a positive reward is a success, any other
    termination a ``"failure"``, a truncation a timeout. This suits the toy-text domains,
    whose goal is the only rewarded terminal.
    """
    if info.get("outcome") is not None:
        return str(info["outcome"])
    if terminated:
        return SUCCESS if reward > 0 else "failure"
    if truncated:
        return TIMEOUT
    return None


class Agent:
    """Base class: subclasses implement ``act``, ``predict``, ``observe`` and ``end_trial``."""

    #: The preset name this agent was built from, if any (set by ``make_agent``).
    preset: str | None = None
    #: ``{"id": ..., "kwargs": {...}}`` of the Gymnasium env it was made for, if known.
    env_spec: dict | None = None

    def __init__(self, action_space: gym.spaces.Space, seed: int = 0) -> None:
        if not isinstance(action_space, gym.spaces.Discrete):
            raise ValueError(
                f"the agent needs a Discrete action space, got {type(action_space).__name__}"
                + _action_space_hint(action_space)
            )
        self.n_actions = int(action_space.n)
        # Agents work with action indices 0..n-1; act() and predict() hand the environment
        # index + start, and observe() takes the environment's action back to its index.
        self.action_start = int(action_space.start)
        self.action_space = gym.spaces.Discrete(self.n_actions, start=self.action_start)
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        self._trial_steps = 0
        self._trial_exploited = 0
        self._trials_done = 0

    def act(self, obs, info: dict | None = None) -> int:
        """The action to take in ``obs`` while training (exploring as the agent does)."""
        return self._act(obs, info) + self.action_start

    def predict(self, obs, info: dict | None = None, deterministic: bool = True) -> int:
        """The greedy action in ``obs``, without exploration or learning."""
        return self._predict(obs, info, deterministic) + self.action_start

    # -- to be provided by subclasses, in action indices 0..n_actions-1
    def _act(self, obs, info: dict | None) -> int:
        raise NotImplementedError

    def _predict(self, obs, info: dict | None, deterministic: bool) -> int:
        raise NotImplementedError

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
        raise NotImplementedError

    def end_trial(self) -> None:
        self._trials_done += 1

    @property
    def code_population(self) -> int:
        return 0

    @property
    def epsilon(self) -> float:
        return 1.0

    @property
    def reward_vigilance(self) -> float:
        return math.nan

    def save(self, path):
        """Write the agent to an ``.npz`` model file (arrays + JSON, no pickle); return its path.

        ``.npz`` is appended if ``path`` lacks it. :func:`flfalcon.load_agent` reads it back.
        """
        path = model_path(path)
        kind, entries, arrays = self._model_entries()
        header = {
            "kind": kind,
            "preset": self.preset,
            "seed": self.seed,
            "n_actions": self.n_actions,
            # Only when it is not 0, so files of spaces without a start keep their bytes.
            **({"action_start": self.action_start} if self.action_start else {}),
            "observation_space": space_to_json(self.observation_space),
            "trials_done": self._trials_done,
            "rng_state": self.rng.bit_generator.state,
            "env_spec": self.env_spec,
            **entries,
        }
        return write_model(path, header, arrays)

    def _model_entries(self) -> tuple[str, dict, dict[str, np.ndarray]]:
        """The agent's kind, its own header entries and its arrays, for :meth:`save`."""
        raise ValueError(f"cannot save an agent of type {type(self).__name__}")

    # -- shared
    def random_valid_action(self, mask: np.ndarray) -> int:
        """A uniformly random valid action index; every action if none is valid."""
        valid = mask.nonzero()[0]  # flatnonzero's indices for a 1-D mask, without its ravel
        if valid.size == 0:
            valid = np.arange(self.n_actions)
        return int(valid[self.rng.integers(valid.size)])

    def _count_step(self, exploited: bool) -> None:
        self._trial_steps += 1
        self._trial_exploited += int(exploited)

    def run_trial(
        self, env: gym.Env, trial: int, seed: int | None = None, max_steps: int | None = None
    ) -> TrialRecord:
        """One training trial of Algorithm 2: act, observe and learn until the episode ends.

        ``max_steps`` ends the trial as a truncation (a timeout) after that many steps.
        """
        obs, info = env.reset(seed=seed)
        self._trial_steps = 0
        self._trial_exploited = 0
        epsilon, vigilance = self.epsilon, self.reward_vigilance
        episode_return, outcome = 0.0, None
        terminated = truncated = False
        steps = 0
        while not (terminated or truncated):
            action = self.act(obs, info)
            next_obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            if max_steps is not None and steps >= max_steps and not terminated:
                truncated = True
            self.observe(obs, action, reward, next_obs, terminated, truncated, info)
            episode_return += float(reward)
            outcome = outcome_of(info, terminated, truncated, float(reward))
            obs = next_obs
        steps = self._trial_steps
        exploitation = self._trial_exploited / steps if steps else 0.0
        self.end_trial()
        return TrialRecord(
            trial=trial,
            outcome=outcome or TIMEOUT,
            success=outcome == SUCCESS,
            steps=steps,
            episode_return=episode_return,
            code_population=self.code_population,
            exploitation_rate=exploitation,
            epsilon=float(epsilon),
            reward_vigilance=float(vigilance),
        )

    def learn(
        self,
        env: gym.Env,
        trials: int,
        callback: Callable[[TrialRecord], bool | None] | None = None,
        progress: bool = False,
        seed: int | None = None,
        max_trial_steps: int | None = None,
    ) -> TrainingHistory:
        """Train for ``trials`` trials and return one :class:`TrialRecord` per trial.

        ``seed`` seeds the environment's first reset (with ``layout="per_run"`` that fixes the
        minefield for the whole run); later resets are unseeded and continue its generator.
        ``callback(record)`` runs after every trial; returning ``False`` stops training early.
        ``max_trial_steps`` ends a trial after that many steps, as a timeout. Without it, the
        environment's own time limit (a ``TimeLimit`` wrapper, as ``gymnasium.make`` adds from
        the spec's ``max_episode_steps``) ends trials; an environment with neither gets
        :data:`DEFAULT_MAX_TRIAL_STEPS`.
        """
        if int(trials) < 0:
            raise ValueError(f"trials must be a non-negative integer, got {trials!r}")
        if max_trial_steps is not None and (
            isinstance(max_trial_steps, bool)
            or not isinstance(max_trial_steps, int | np.integer)
            or max_trial_steps < 1
        ):
            raise ValueError(
                f"max_trial_steps must be a positive integer or None, got {max_trial_steps!r}"
            )
        if max_trial_steps is None and not has_time_limit(env):
            max_trial_steps = DEFAULT_MAX_TRIAL_STEPS
        history = TrainingHistory()
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=int(trials), unit="trial")
        try:
            for t in range(int(trials)):
                record = self.run_trial(
                    env,
                    self._trials_done + 1,
                    seed=seed if t == 0 else None,
                    max_steps=max_trial_steps,
                )
                history.append(record)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(success=f"{history.success_rate(100):.2f}")
                if callback is not None and callback(record) is False:
                    break
        finally:
            if bar is not None:
                bar.close()
        return history
