"""What every agent shares: the training loop, the per-trial history and the action mask.

The surface follows Stable-Baselines3 (``learn``, ``predict``, ``save``) with the per-step hooks
of Algorithm 2 made public (``act``, ``observe``, ``end_trial``), so a user can also drive the
agent from a loop of their own. An agent knows nothing of files or processes beyond its own
model file, whose format lives in :mod:`flfalcon.agents.model_file`.
"""

from __future__ import annotations

import contextlib
import csv
import math
import numbers
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np

from flfalcon.agents.model_file import model_path, space_to_json, write_model
from flfalcon.agents.success import episode_success

#: Outcome names of a trial. Environments of this package report them in ``info["outcome"]``.
SUCCESS = "success"
TIMEOUT = "timeout"
#: Steps after which ``learn`` ends a trial of an environment with no time limit of its own
#: [choice]: endless trials (CliffWalking has no limit) would otherwise never end.
DEFAULT_MAX_TRIAL_STEPS = 1000


@dataclass(frozen=True)
class TrialRecord:
    """One trial of training, as the history and the experiment CSVs hold it.

    Attributes
    ----------
    trial : int
        The trial's number, counted over the agent's whole training (from 1).
    outcome : str
        ``info["outcome"]`` where the env reports one (flfalcon's envs); otherwise
        ``"success"``, ``"failure"``, ``"terminated"`` (success unknown) or ``"timeout"``
        (:func:`trial_outcome`).
    success : bool or None
        :func:`~flfalcon.agents.success.episode_success`: None where the env has no known
        notion of success (an empty cell in a CSV).
    steps : int
        The trial's steps.
    episode_return : float
        The sum of its rewards.
    code_population : int or float
        The agent's code population after the trial (NaN: none).
    exploitation_rate : float
        The share of the trial's actions that exploited knowledge.
    epsilon : float
        The exploration rate at the trial's start.
    reward_vigilance : float
        The reward vigilance ρ³ at the trial's start.

    Notes
    -----
    NaN in a number field means the field has no meaning for the system: the baselines' reward
    vigilance; a Stable-Baselines3 learner's code population, exploitation rate and reward
    vigilance, and PPO's epsilon (:mod:`flfalcon.agents.sb3_adapter`).
    """

    trial: int
    outcome: str
    success: bool | None
    steps: int
    episode_return: float
    code_population: int | float  # float only as NaN: no code population
    exploitation_rate: float
    epsilon: float
    reward_vigilance: float


TRIAL_FIELDS = tuple(f.name for f in fields(TrialRecord))
_INT_FIELDS = ("trial", "steps")


def _csv_value(name: str, value) -> str:
    """One cell of a history CSV, written as the experiment run CSVs write it."""
    if name == "success":
        return "" if value is None else "1" if value else "0"
    if name in _INT_FIELDS:
        return str(int(value))
    if name == "code_population":
        return "nan" if isinstance(value, float) and math.isnan(value) else str(int(value))
    if name == "outcome":
        return str(value)
    return repr(float(value))


class TrainingHistory:
    """The records of :meth:`Agent.learn`, one per trial, with column access and export.

    Parameters
    ----------
    records : list of TrialRecord, optional
        The records to start from.
    """

    def __init__(self, records: list[TrialRecord] | None = None) -> None:
        self.records: list[TrialRecord] = list(records or [])

    def append(self, record: TrialRecord) -> None:
        """Add one trial's record."""
        self.records.append(record)

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[TrialRecord]:
        return iter(self.records)

    def __getitem__(self, index):
        return self.records[index]

    def column(self, name: str) -> np.ndarray:
        """One field over all trials, e.g. ``history.column("episode_return")``.

        Parameters
        ----------
        name : str
            One of :data:`TRIAL_FIELDS`.

        Returns
        -------
        numpy.ndarray
            ``success`` is boolean where every trial's success is known, and float (1.0, 0.0,
            NaN for unknown) otherwise.
        """
        if name not in TRIAL_FIELDS:
            raise ValueError(f"unknown column {name!r}; expected one of {TRIAL_FIELDS}")
        values = [getattr(r, name) for r in self.records]
        if name == "success" and any(v is None for v in values):
            return np.array([math.nan if v is None else float(v) for v in values])
        return np.array(values)

    def success_rate(self, window: int | None = None) -> float:
        """The share of successful trials, over the last ``window`` trials or all of them.

        Trials of unknown success are left out; NaN when none is known (or there are none).
        """
        records = self.records if window is None else self.records[-window:]
        known = [r.success for r in records if r.success is not None]
        return sum(known) / len(known) if known else math.nan

    def to_dicts(self) -> list[dict]:
        """The records as dicts, one per trial."""
        return [asdict(r) for r in self.records]

    def to_csv(self, path) -> Path:
        """Write the history as a CSV file, in the run CSVs' format; return its path.

        A header of :data:`TRIAL_FIELDS`, then one row per trial: ``success`` as 1, 0 or an
        empty cell (unknown), floats as Python writes them (``repr``, which reads back exactly).

        Parameters
        ----------
        path : str or os.PathLike
            The file to write (replaced if it exists).

        Returns
        -------
        pathlib.Path
        """
        path = Path(path)
        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(TRIAL_FIELDS)
            for r in self.records:
                writer.writerow([_csv_value(name, getattr(r, name)) for name in TRIAL_FIELDS])
        return path

    def to_pandas(self):
        """The history as a ``pandas.DataFrame``, one row per trial (needs pandas).

        ``success`` is a nullable boolean column (``<NA>`` for unknown).

        Returns
        -------
        pandas.DataFrame

        Raises
        ------
        ImportError
            When pandas is not installed.
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError(
                "TrainingHistory.to_pandas needs pandas, which is not installed: pip install "
                "pandas (or use history.to_csv(path) or history.to_dicts())"
            ) from None
        frame = pd.DataFrame(self.to_dicts(), columns=list(TRIAL_FIELDS))
        frame["success"] = frame["success"].astype("boolean")
        return frame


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
    if isinstance(space, gym.spaces.MultiDiscrete):
        return (
            "; a vector env (gymnasium.vector.VectorEnv) has a MultiDiscrete space of its envs' "
            "actions: pass a single env instead. Otherwise wrap the environment so that its "
            "actions are one Discrete space"
        )
    if isinstance(space, gym.spaces.Box):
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


def trial_outcome(
    env: gym.Env | None,
    info: Mapping,
    terminated: bool,
    truncated: bool,
    reward: float,
    episode_return: float,
) -> tuple[str, bool | None]:
    """The ``(outcome, success)`` of a training record, from an episode's last step.

    Parameters
    ----------
    env : gymnasium.Env or None
        The environment (for :func:`~flfalcon.agents.success.episode_success`'s table).
    info : dict
        The last step's ``info``.
    terminated, truncated : bool
        The last step's flags (a truncation by a step cap included).
    reward, episode_return : float
        The last reward and the sum of the episode's rewards.

    Returns
    -------
    tuple of (str, bool or None)
        ``success`` is :func:`~flfalcon.agents.success.episode_success`'s. ``outcome`` is
        ``info["outcome"]`` when the env reports one; otherwise ``"success"`` for a success,
        ``"failure"`` for a termination that is not one, ``"terminated"`` for a termination of
        unknown success, and ``"timeout"`` for a truncation.
    """
    success = episode_success(env, info, terminated, truncated, episode_return)
    if info.get("outcome") is not None:
        return str(info["outcome"]), success
    if success:
        return SUCCESS, success
    if terminated:
        return ("terminated" if success is None else "failure"), success
    return TIMEOUT, success


def checked_reset(env: gym.Env, seed: int | None = None) -> tuple:
    """``env.reset(seed=seed)``, with a clear error for a return that is not ``(obs, info)``.

    Parameters
    ----------
    env : gymnasium.Env
        The environment.
    seed : int or None
        The reset's seed.

    Returns
    -------
    tuple
        ``(obs, info)``, ``info`` a dict (``None`` becomes ``{}``).

    Raises
    ------
    ValueError
        When the reset returns anything but a pair (the old Gym API returns the observation
        alone).
    """
    result = env.reset(seed=seed)
    if not isinstance(result, tuple) or len(result) != 2:
        what = f"a {len(result)}-tuple" if isinstance(result, tuple) else type(result).__name__
        raise ValueError(
            f"env.reset must return (obs, info), got {what} (the old Gym API returns the "
            "observation alone)"
        )
    return result[0], info_dict(result[1])


def checked_step(env: gym.Env, action) -> tuple:
    """``env.step(action)``, with a clear error for a return that is not Gymnasium's.

    Parameters
    ----------
    env : gymnasium.Env
        The environment.
    action : int
        The action to take.

    Returns
    -------
    tuple
        ``(obs, reward, terminated, truncated, info)``, with ``info`` a dict (``None`` becomes
        ``{}``) and the flags plain bools.

    Raises
    ------
    ValueError
        When the step returns anything but a 5-tuple (a 4-tuple of the old Gym API, ``None``),
        or flags that are not single booleans (an array of a vector env).
    """
    result = env.step(action)
    if not isinstance(result, tuple) or len(result) != 5:
        what = (
            f"a {len(result)}-tuple"
            if isinstance(result, tuple)
            else "None"
            if result is None
            else type(result).__name__
        )
        hint = (
            " (the old Gym API's (obs, reward, done, info): Gymnasium's step returns "
            "terminated and truncated apart)"
            if isinstance(result, tuple) and len(result) == 4
            else ""
        )
        raise ValueError(
            f"env.step must return (obs, reward, terminated, truncated, info), got {what}{hint}"
        )
    obs, reward, terminated, truncated, info = result
    return (
        obs,
        reward,
        _flag(terminated, "terminated"),
        _flag(truncated, "truncated"),
        (info_dict(info)),
    )


def _flag(value, name: str) -> bool:
    """A step's ``terminated`` or ``truncated`` as a bool; anything but one boolean raises."""
    if type(value) is bool:  # what envs return: skip the checks
        return value
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value.item()
    if isinstance(value, bool | np.bool_) or (
        isinstance(value, int | np.integer) and value in (0, 1)
    ):
        return bool(value)
    shape = f" of shape {value.shape}" if isinstance(value, np.ndarray) else ""
    raise ValueError(
        f"env.step's {name} must be one boolean, got {type(value).__name__}{shape}: {value!r}"
        + (" (a vector env? pass a single env)" if shape else "")
    )


def check_single_env(env) -> None:
    """Refuse a vector env with an error that says so: the agents act in one env at a time.

    Raises
    ------
    ValueError
        When ``env`` is a ``gymnasium.vector.VectorEnv`` (or wraps one).
    """
    if isinstance(env, gym.vector.VectorEnv) or isinstance(
        getattr(env, "unwrapped", None), gym.vector.VectorEnv
    ):
        raise ValueError(
            f"flfalcon agents act in one environment at a time, got a vector env "
            f"({type(env).__name__} of {getattr(env, 'num_envs', '?')} envs): pass a single "
            "gymnasium.Env, e.g. gymnasium.make(id) instead of gymnasium.make_vec(id)"
        )


class Agent:
    """What every agent offers: ``learn``, ``predict``, ``save``, and the per-step hooks.

    Subclasses implement ``_act``, ``_predict``, ``observe`` and ``end_trial``, in action
    indices 0..n-1; :meth:`act` and :meth:`predict` add the action space's start.

    Parameters
    ----------
    action_space : gymnasium.spaces.Discrete
        The env's action space (any other space is refused, with a hint).
    seed : int, default 0
        Seeds the agent's generator ``rng`` (exploration, tie-breaks).

    Raises
    ------
    ValueError
        For an action space that is not ``Discrete`` (a vector env's ``MultiDiscrete`` among
        them), or a seed that is not a non-negative integer.
    """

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
        """The action to take in ``obs`` while training (exploring as the agent does).

        Parameters
        ----------
        obs : observation
            An observation of the agent's observation space.
        info : dict or None
            The env's ``info`` for ``obs`` (its ``"action_mask"`` is honoured).

        Returns
        -------
        int
            An action of the env's action space.
        """
        return self._act(obs, info) + self.action_start

    def predict(self, obs, info: dict | None = None, deterministic: bool = True) -> int:
        """The agent's action in ``obs``, learning nothing.

        Parameters
        ----------
        obs : observation
            One observation of the agent's observation space (one env, not a batch).
        info : dict or None
            The env's ``info`` for ``obs``: its ``"action_mask"`` limits the choice to the valid
            actions.
        deterministic : bool, default True
            ``True``: the greedy action, ties to the lowest. ``False``: the exploring policy,
            ε-greedy over the valid actions at the agent's current ε (FALCON, Q-learning; the
            random agent is random either way; a Stable-Baselines3 learner samples its own
            policy). The random choices come from the agent's generator.

        Returns
        -------
        int
            The action, not Stable-Baselines3's ``(action, state)`` tuple: flfalcon's agents
            keep no recurrent state, and one action is what ``env.step`` takes, so
            ``env.step(agent.predict(obs, info))`` works as it reads.
        """
        return self._predict(obs, info, deterministic) + self.action_start

    # -- to be provided by subclasses, in action indices 0..n_actions-1
    def _act(self, obs, info: dict | None) -> int:
        raise NotImplementedError

    def _predict(self, obs, info: dict | None, deterministic: bool) -> int:
        raise NotImplementedError

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
        """Learn from one step ``(obs, action, reward, next_obs)``, as ``env.step`` returned it.

        Parameters
        ----------
        obs, next_obs : observation
            The observations before and after the step.
        action : int
            The action taken (of the env's action space).
        reward : float
            The step's reward.
        terminated, truncated : bool
            The step's flags.
        info : dict or None
            The step's ``info``.
        """
        raise NotImplementedError

    def end_trial(self) -> None:
        """Close a trial (its end-of-trial updates, e.g. ε's decay); ``learn`` calls it."""
        self._trials_done += 1

    @property
    def code_population(self) -> int:
        """The number of learned codes (committed nodes, or table entries); 0 if none."""
        return 0

    @property
    def epsilon(self) -> float:
        """The current exploration rate ε (1.0 for an agent that always explores)."""
        return 1.0

    @property
    def reward_vigilance(self) -> float:
        """The current reward vigilance ρ³; NaN for an agent without one."""
        return math.nan

    def save(self, path):
        """Write the agent to an ``.npz`` model file (arrays + JSON, no pickle); return its path.

        Parameters
        ----------
        path : str or os.PathLike
            The file; ``.npz`` is appended if it lacks it.

        Returns
        -------
        pathlib.Path
            The file written; :func:`flfalcon.load_agent` reads it back.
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

        Parameters
        ----------
        env : gymnasium.Env
            The environment.
        trial : int
            The record's trial number.
        seed : int or None
            The reset's seed.
        max_steps : int or None
            End the trial as a truncation (a timeout) after that many steps.

        Returns
        -------
        TrialRecord
        """
        obs, info = checked_reset(env, seed)
        self._trial_steps = 0
        self._trial_exploited = 0
        epsilon, vigilance = self.epsilon, self.reward_vigilance
        episode_return, reward = 0.0, 0.0
        terminated = truncated = False
        steps = 0
        while not (terminated or truncated):
            action = self.act(obs, info)
            next_obs, reward, terminated, truncated, info = checked_step(env, action)
            steps += 1
            if max_steps is not None and steps >= max_steps and not terminated:
                truncated = True
            self.observe(obs, action, reward, next_obs, terminated, truncated, info)
            episode_return += float(reward)
            obs = next_obs
        outcome, success = trial_outcome(
            env, info, terminated, truncated, float(reward), episode_return
        )
        steps = self._trial_steps
        exploitation = self._trial_exploited / steps if steps else 0.0
        self.end_trial()
        return TrialRecord(
            trial=trial,
            outcome=outcome,
            success=success,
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
        trials: int | None = None,
        total_timesteps: int | None = None,
        callback=None,
        progress: bool = False,
        seed: int | None = None,
        max_trial_steps: int | None = None,
    ) -> TrainingHistory:
        """Train for a budget of trials or of steps; return one :class:`TrialRecord` per trial.

        Parameters
        ----------
        env : gymnasium.Env
            The environment (a single env, not a vector env).
        trials : int, optional
            Train for this many trials (episodes).
        total_timesteps : int, optional
            Train until this many environment steps have been taken in this call. A trial is
            never cut short: learning stops at the end of the trial in which the count reaches
            ``total_timesteps``, so the steps taken are at least ``total_timesteps`` and fewer
            than ``total_timesteps`` plus one trial's length (Stable-Baselines3 stops at exactly
            ``total_timesteps``, mid-episode; a FALCON trial ends with its own learning steps,
            and a cut one would be learned as a timeout). Exactly one of ``trials`` and
            ``total_timesteps`` must be given.
        callback : callable, BaseCallback or list, optional
            A plain function ``f(record) -> bool | None`` called after every trial (returning
            ``False`` stops training), a :class:`flfalcon.callbacks.BaseCallback`, or a list
            of either (run in order; training stops when any asks to).
        progress : bool, default False
            Show a tqdm progress bar, in trials or in steps as the budget is.
        seed : int or None
            Seeds the environment's first reset (with ``layout="per_run"`` that fixes the
            minefield for the whole run); later resets are unseeded and continue its generator.
        max_trial_steps : int or None
            End a trial after that many steps, as a timeout. Without it, the environment's own
            time limit (a ``TimeLimit`` wrapper, as ``gymnasium.make`` adds from the spec's
            ``max_episode_steps``) ends trials; an environment with neither gets
            :data:`DEFAULT_MAX_TRIAL_STEPS`.

        Returns
        -------
        TrainingHistory
            The records of this call's trials.

        Raises
        ------
        ValueError
            When both budgets or neither are given, a budget is not a non-negative integer, or
            ``env`` is a vector env.
        """
        check_single_env(env)
        budget, in_steps = training_budget(trials, total_timesteps)
        max_trial_steps = trial_step_cap(env, max_trial_steps)
        callbacks = as_callback(callback)
        history = TrainingHistory()
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=budget, unit="step" if in_steps else "trial")
        if callbacks is not None:
            callbacks.on_training_start(self, env)
        steps_done = 0
        try:
            while (steps_done if in_steps else len(history)) < budget:
                record = self.run_trial(
                    env,
                    self._trials_done + 1,
                    seed=seed if not history else None,
                    max_steps=max_trial_steps,
                )
                history.append(record)
                steps_done += record.steps
                if bar is not None:
                    bar.update(min(record.steps, budget - bar.n) if in_steps else 1)
                    rate = history.success_rate(100)
                    if not math.isnan(rate):
                        bar.set_postfix(success=f"{rate:.2f}")
                if callbacks is not None and callbacks.on_trial_end(record) is False:
                    break
        finally:
            if bar is not None:
                bar.close()
            if callbacks is not None:
                callbacks.on_training_end()
        return history


def _budget_value(value, name: str) -> int:
    """A budget as an int; a float, a string or a bool is refused, not truncated."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def training_budget(trials, total_timesteps) -> tuple[int, bool]:
    """The budget of a ``learn`` call: ``(amount, in_steps)``.

    Parameters
    ----------
    trials, total_timesteps : int or None
        ``learn``'s arguments; exactly one must be given.

    Returns
    -------
    tuple of (int, bool)
        The amount, and whether it counts steps (else trials).

    Raises
    ------
    ValueError
        When both or neither are given, or the one given is not a non-negative integer
        (``2.9`` and ``"2"`` are refused rather than read as 2).
    """
    if (trials is None) == (total_timesteps is None):
        raise ValueError(
            "learn needs exactly one budget, trials=N or total_timesteps=N, got "
            + ("both" if trials is not None else "neither")
        )
    if trials is not None:
        return _budget_value(trials, "trials"), False
    return _budget_value(total_timesteps, "total_timesteps"), True


def trial_step_cap(env: gym.Env, max_trial_steps) -> int | None:
    """The step cap of a training trial: ``max_trial_steps``, or none where the env has a time
    limit of its own, else :data:`DEFAULT_MAX_TRIAL_STEPS`.

    Parameters
    ----------
    env : gymnasium.Env
        The environment.
    max_trial_steps : int or None
        The cap the caller gave.

    Returns
    -------
    int or None

    Raises
    ------
    ValueError
        When ``max_trial_steps`` is neither None nor a positive integer.
    """
    if max_trial_steps is not None and (
        isinstance(max_trial_steps, bool)
        or not isinstance(max_trial_steps, int | np.integer)
        or max_trial_steps < 1
    ):
        raise ValueError(
            f"max_trial_steps must be a positive integer or None, got {max_trial_steps!r}"
        )
    if max_trial_steps is None and not has_time_limit(env):
        return DEFAULT_MAX_TRIAL_STEPS
    return None if max_trial_steps is None else int(max_trial_steps)


class _FunctionCallback:
    """An old-style callback ``f(record) -> bool | None`` behind the callback methods."""

    def __init__(self, function) -> None:
        self.function = function

    def on_training_start(self, agent, env, metrics: dict | None = None) -> None:
        pass

    def on_trial_end(self, record: TrialRecord) -> bool:
        return self.function(record) is not False

    def on_training_end(self) -> None:
        pass


class _CallbackGroup:
    """Callbacks run in order; training goes on while every one of them says so."""

    def __init__(self, callbacks: list) -> None:
        self.callbacks = callbacks

    def on_training_start(self, agent, env, metrics: dict | None = None) -> None:
        shared = metrics if metrics is not None else {}  # one dict for the whole list
        for c in self.callbacks:
            c.on_training_start(agent, env, shared)

    def on_trial_end(self, record: TrialRecord) -> bool:
        go_on = True
        for c in self.callbacks:  # every one sees the trial, even after one asks to stop
            go_on = (c.on_trial_end(record) is not False) and go_on
        return go_on

    def on_training_end(self) -> None:
        for c in self.callbacks:
            c.on_training_end()


def as_callback(callback):
    """``learn``'s ``callback`` argument as one object with the callback methods, or None.

    Parameters
    ----------
    callback : None, callable, callback object or list of them
        A callback object has ``on_training_start(agent, env, metrics)``,
        ``on_trial_end(record) -> bool`` and ``on_training_end()``
        (:class:`flfalcon.callbacks.BaseCallback`); a plain
        callable is called as ``f(record)`` after every trial.

    Returns
    -------
    object or None

    Raises
    ------
    ValueError
        For anything else.
    """
    if callback is None:
        return None
    if isinstance(callback, list | tuple):
        return _CallbackGroup([as_callback(c) for c in callback if c is not None])
    if callable(getattr(callback, "on_trial_end", None)):
        return callback
    if callable(callback):
        return _FunctionCallback(callback)
    raise ValueError(
        "callback must be a function f(record), a flfalcon.callbacks.BaseCallback or a list of "
        f"them, got {callback!r}"
    )
