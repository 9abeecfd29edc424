"""The paper's two baselines: tabular Q-learning and the Monte-Carlo random policy."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from flfalcon.agents.base import (
    SUCCESS,
    Agent,
    action_mask_of,
    check_action,
    check_reward,
    info_dict,
    outcome_of,
)
from flfalcon.agents.config import ParameterSet, _plain
from flfalcon.agents.encoding import ObservationEncoder, observation_key


@dataclass
class QLearningConfig(ParameterSet):
    """Tabular Q-learning with TD-FALCON's schedule and values, so the comparison is like for
    like: the same ε schedule, γ and initial Q. Its learning rate is its own: the
    2008 simulator's ``QAlpha``, 0.5."""

    kind = "Q-learning"

    td_learning_rate: float = 0.5  # α of Q-learning, the pack's QAlpha (release 0.1: 0.1)
    discount: float = 0.5  # γ
    initial_q: float = 0.5
    initial_epsilon: float = 0.5
    epsilon_decay: float = 0.0005
    min_epsilon: float = 0.005
    # The bootstrap value at a terminal, as TD-FALCON uses it [pack]; set both to 0.0 for the
    # textbook convention.
    success_terminal_value: float = 1.0
    failure_terminal_value: float = 0.0
    # epsilon_decay is subtracted after every trial (Table I) or, on other environments
    # (presets.GENERIC_Q_LEARNING_DEFAULTS, as FALCON's), after every "steps".
    epsilon_schedule: str = "trials"

    #: Fields added for other environments; at their default they keep the paper's behaviour.
    general_fields = ("epsilon_schedule",)

    def validate(self) -> None:
        if self.epsilon_schedule not in ("trials", "steps"):
            raise ValueError(
                "epsilon_schedule must be one of ('trials', 'steps'), got "
                f"{self.epsilon_schedule!r}"
            )
        for name in self.parameter_names():
            if name == "epsilon_schedule":
                continue
            value = _plain(getattr(self, name))
            setattr(self, name, value)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> QLearningConfig:
        cls.check_names(data)
        return cls(**data)


# How many distinct valid observations a baseline remembers before it starts afresh.
_REMEMBERED_OBSERVATIONS = 65536


def state_key(obs, dtype=None) -> bytes:
    """The exact discrete state: the observation's bytes (no generalisation at all).

    ``dtype`` is the observation space's: the same values give the same key whatever
    container they come in (a list, a float64 array, ...).
    """
    return np.ascontiguousarray(obs, dtype=dtype).tobytes()


def state_key_width(space: gym.spaces.Space) -> int:
    """Bytes of one state key (:meth:`ObservationEncoder.key`): an observation in the space's
    dtype for a Box or Discrete space, its flat values for any other."""
    if not isinstance(space, gym.spaces.Box | gym.spaces.Discrete):
        return len(ObservationEncoder(space).key(space.sample()))
    return np.zeros(space.shape or (), dtype=space.dtype).nbytes


def observation_check(space: gym.spaces.Space):
    """A function that raises ``ValueError``, saying what is wrong, for a bad observation.

    The checks are the FALCON encoder's (one module reads spaces). Observations recur (a fixed
    minefield has only so many), so the exact ones already found valid are remembered and not
    checked again.
    """
    check = ObservationEncoder(space).check
    valid: set[tuple] = set()

    def remembering_check(obs) -> None:
        key = observation_key(obs)
        if key is None:  # not a numeric array: the check says what is wrong
            check(obs)
            return
        if key not in valid:
            check(obs)
            if len(valid) >= _REMEMBERED_OBSERVATIONS:
                valid.clear()
            valid.add(key)

    return remembering_check


class QLearningAgent(Agent):
    """Tabular Q-learning on the exact observation; code population = learned (s, a) entries."""

    def __init__(
        self,
        observation_space: gym.spaces.Space,
        action_space: gym.spaces.Space,
        config: QLearningConfig | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(action_space, seed)
        self.observation_space = observation_space
        self._check = observation_check(observation_space)
        self._key = ObservationEncoder(observation_space).key
        self.config = config if config is not None else QLearningConfig()
        self.config.validate()
        self._epsilon = float(self.config.initial_epsilon)
        # state key -> (Q values of every action, which entries have been learned)
        self.table: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self._entries = 0

    @classmethod
    def for_env(cls, env: gym.Env, config: QLearningConfig | None = None, seed: int = 0):
        return cls(env.observation_space, env.action_space, config, seed)

    @property
    def code_population(self) -> int:
        return self._entries

    @property
    def epsilon(self) -> float:
        return self._epsilon

    def q_values(self, obs) -> np.ndarray:
        self._check(obs)
        row = self.table.get(self._key(obs))
        return row[0].copy() if row is not None else np.full(self.n_actions, self.config.initial_q)

    def _greedy(self, obs, mask, deterministic: bool) -> tuple[int, bool]:
        row = self.table.get(self._key(obs))
        if row is None or not row[1].any():
            return -1, False
        q = np.where(mask, row[0], -np.inf) if mask.any() else row[0]
        best = np.flatnonzero(q == q.max())
        if deterministic or best.size == 1:
            return int(best[0]), True
        return int(best[self.rng.integers(best.size)]), True

    def _act(self, obs, info: dict | None = None) -> int:
        self._check(obs)
        mask = action_mask_of(info, self.n_actions)
        if self.rng.random() >= self._epsilon:
            action, known = self._greedy(obs, mask, deterministic=False)
            if known:
                self._count_step(exploited=True)
                return action
        self._count_step(exploited=False)
        return self.random_valid_action(mask)

    def _predict(self, obs, info: dict | None = None, deterministic: bool = True) -> int:
        """The greedy action (ties to the lowest), or with ``deterministic=False`` the
        ε-greedy choice of :meth:`act` (ties at random), learning nothing."""
        self._check(obs)
        mask = action_mask_of(info, self.n_actions)
        if not deterministic and self.rng.random() < self._epsilon:
            return self.random_valid_action(mask)
        action, known = self._greedy(obs, mask, deterministic)
        if known:
            return action
        if deterministic:
            return int(np.flatnonzero(mask)[0]) if mask.any() else 0
        return self.random_valid_action(mask)

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
        c = self.config
        action = check_action(action, self.n_actions, self.action_start)
        reward = check_reward(reward)
        self._check(obs)
        self._check(next_obs)
        info = info_dict(info)
        if terminated:
            success = outcome_of(info, terminated, truncated, reward) == SUCCESS
            next_max = c.success_terminal_value if success else c.failure_terminal_value
        else:
            mask = action_mask_of(info, self.n_actions)
            next_q = self.q_values(next_obs)
            next_max = float(next_q[mask].max() if mask.any() else next_q.max())
        key = self._key(obs)
        row = self.table.get(key)
        if row is None:
            row = (np.full(self.n_actions, c.initial_q), np.zeros(self.n_actions, dtype=bool))
            self.table[key] = row
        q, learned = row
        updated = q[action] + c.td_learning_rate * (reward + c.discount * next_max - q[action])
        if not math.isfinite(updated):  # rewards near 1e308: inf would poison the table
            raise ValueError(
                f"Q-learning's value of action {action} overflowed to {updated} with reward "
                f"{reward!r}; rescale the rewards (e.g. gymnasium.wrappers.TransformReward)"
            )
        q[action] = updated
        if c.epsilon_schedule == "steps":
            self._epsilon = max(self._epsilon - c.epsilon_decay, c.min_epsilon)
        if not learned[action]:
            learned[action] = True
            self._entries += 1

    def end_trial(self) -> None:
        c = self.config
        if c.epsilon_schedule == "trials":
            self._epsilon = max(self._epsilon - c.epsilon_decay, c.min_epsilon)
        super().end_trial()

    def _model_entries(self) -> tuple[str, dict, dict[str, np.ndarray]]:
        """What the model file holds beyond every agent's entries: the Q table as arrays."""
        keys = list(self.table)
        # An empty table still has the keys' width (numpy cannot infer -1 from nothing).
        state_keys = np.array(
            [np.frombuffer(k, dtype=np.uint8) for k in keys], dtype=np.uint8
        ).reshape(len(keys), -1 if keys else state_key_width(self.observation_space))
        arrays = {
            "state_keys": state_keys,
            "q_values": np.array([self.table[k][0] for k in keys]).reshape(
                len(keys), self.n_actions
            ),
            "learned": np.array([self.table[k][1] for k in keys], dtype=bool).reshape(
                len(keys), self.n_actions
            ),
        }
        return "q-learning", {"config": self.config.to_dict(), "epsilon": self.epsilon}, arrays


class RandomAgent(Agent):
    """The Monte-Carlo baseline: a uniformly random valid action every step, no learning."""

    def __init__(self, observation_space, action_space, seed: int = 0) -> None:
        super().__init__(action_space, seed)
        self.observation_space = observation_space
        self._check = observation_check(observation_space)
        self.config = None

    @classmethod
    def for_env(cls, env: gym.Env, config=None, seed: int = 0):
        return cls(env.observation_space, env.action_space, seed)

    def _act(self, obs, info: dict | None = None) -> int:
        self._check(obs)
        self._count_step(exploited=False)
        return self.random_valid_action(action_mask_of(info, self.n_actions))

    def _predict(self, obs, info: dict | None = None, deterministic: bool = True) -> int:
        """A uniformly random valid action, whatever ``deterministic``: that is its policy."""
        self._check(obs)
        return self.random_valid_action(action_mask_of(info, self.n_actions))

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
        # Nothing is learned, but bad input is still refused, as every agent does.
        check_action(action, self.n_actions, self.action_start)
        check_reward(reward)
        self._check(obs)
        self._check(next_obs)
        info_dict(info)

    def _model_entries(self) -> tuple[str, dict, dict[str, np.ndarray]]:
        return "monte-carlo", {"config": None}, {}
