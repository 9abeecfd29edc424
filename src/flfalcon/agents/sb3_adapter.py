"""Stable-Baselines3 learners as flfalcon agents: ``sb3-dqn``, ``sb3-ppo``, ``sb3-maskable-ppo``,
``sb3-qrdqn``.

An adapter, so that the runner never learns SB3's API and the core install never imports torch:
this module is imported only when an ``sb3-*`` preset is built (``pip install "flfalcon[sb3]"``).

What it does, and why:

- **The budget is in trials or in steps, and episodes are whole.** ``learn(env, trials=N)``
  trains until N episodes have ended, ``learn(env, total_timesteps=N)`` until the episode in
  which the step count reaches N has ended (a callback watches every step and stops SB3 there),
  as for every other agent; each finished episode is recorded as a
  :class:`~flfalcon.agents.base.TrialRecord`.
- **The same step cap.** An environment with no time limit of its own (CliffWalking) gets
  :data:`~flfalcon.agents.base.DEFAULT_MAX_TRIAL_STEPS`, or ``learn``'s ``max_trial_steps``,
  as in :meth:`Agent.learn`: the episode is truncated there, a timeout.
- **Checked before anything is allocated.** Sizes (``buffer_size``, ``n_steps``,
  ``net_arch``...) must be positive integers, ``normalize`` a boolean, and the replay or
  rollout buffer and the networks must fit in this machine's memory; anything SB3 itself then
  refuses is a ``ValueError`` naming the preset.
- **The same environment seeds.** SB3 wraps the environment in a one-env ``DummyVecEnv``. Its
  first reset gets ``learn``'s ``seed`` and every later reset is unseeded, which is exactly what
  :meth:`Agent.learn` does; so with the runner's common random numbers run *k* of a deep learner
  sees the same minefield, and the same start cells, as run *k* of every other system.
- **The agent seed** seeds Python's, numpy's and torch's global generators (SB3's
  ``set_random_seed``) before the networks are built, and the action space's sampler. Torch runs
  on the CPU with one thread (``torch.set_num_threads(1)``, process-wide): a fixed seed then
  gives the same CSV, bit for bit (``tests/test_deep_rl.py``).
- **Columns without a meaning are NaN** (written ``nan``): ``code_population`` (a network has no
  code population; its size is fixed by ``policy_kwargs.net_arch``), ``exploitation_rate`` (SB3
  does not say which actions were greedy) and ``reward_vigilance``. ``epsilon`` holds DQN's and
  QR-DQN's exploration rate at the trial's first step; the PPO learners have none, so NaN.
- **Schedules in steps, not fractions.** SB3's ``exploration_fraction`` and ``"lin_..."``
  schedules are fractions of ``total_timesteps``, which a trial budget does not know ahead. So
  DQN's exploration takes ``exploration_steps`` (steps from ``exploration_initial_eps`` to
  ``exploration_final_eps``), and a ``"lin_<v>"`` learning rate or clip range decays over
  ``schedule_timesteps`` steps, then stays at its end value.
- **rl-zoo3's tuned values**: ``hyperparameters = "rl-zoo3"`` starts from the values rl-zoo3
  ships for the environment (its installed ``hyperparams/<algo>.yml``, entry ``env_id``), read
  and translated by :func:`zoo_hyperparameters`; other overrides apply on top.

An SB3 agent learns only through :meth:`SB3Agent.learn`: SB3 has no per-step learning hook, so
``observe`` refuses. ``act``/``predict`` work (masked for MaskablePPO). Saving goes through SB3
itself (``agent.model.save``): SB3's zip files unpickle objects when loaded, which flfalcon's own
model files never do, so ``save`` refuses rather than hide that.
"""

from __future__ import annotations

import ast
import copy
import inspect
import math
import os
from dataclasses import dataclass
from importlib import resources
from typing import Any

import gymnasium as gym
import numpy as np

from flfalcon.agents.base import (
    Agent,
    TrainingHistory,
    TrialRecord,
    action_mask_of,
    as_callback,
    check_single_env,
    training_budget,
    trial_outcome,
    trial_step_cap,
)

__all__ = [
    "ALGORITHMS",
    "SB3Agent",
    "make_sb3_agent",
    "zoo_hyperparameters",
]

#: How long a ``learn`` call may run in steps; the trial budget stops it long before.
_NO_STEP_LIMIT = 2**62


@dataclass(frozen=True)
class Algorithm:
    preset: str
    module: str  # where the class lives
    class_name: str
    zoo_file: str  # rl-zoo3's hyperparams/<zoo_file>.yml
    epsilon_greedy: bool  # DQN-style exploration rate
    masked: bool  # uses info["action_mask"]


ALGORITHMS = {
    a.preset: a
    for a in (
        Algorithm("sb3-dqn", "stable_baselines3", "DQN", "dqn", True, False),
        Algorithm("sb3-qrdqn", "sb3_contrib", "QRDQN", "qrdqn", True, False),
        Algorithm("sb3-ppo", "stable_baselines3", "PPO", "ppo", False, False),
        Algorithm("sb3-maskable-ppo", "sb3_contrib", "MaskablePPO", "ppo", False, True),
    )
}

#: Constructor arguments the adapter sets itself (or that a TOML file cannot express).
_RESERVED = {
    "policy",
    "env",
    "seed",
    "device",
    "verbose",
    "tensorboard_log",
    "_init_setup_model",
    "replay_buffer_class",
    "replay_buffer_kwargs",
    "rollout_buffer_class",
    "rollout_buffer_kwargs",
    "action_noise",
}
#: Keys of the adapter, on top of the SB3 class's constructor arguments.
_ADAPTER_KEYS = {"hyperparameters", "schedule_timesteps", "normalize"}
_EPSILON_KEYS = {"exploration_steps"}
#: Only these policy_kwargs: plain data a TOML file can hold.
_POLICY_KWARGS = {"net_arch", "n_quantiles", "normalize_images", "ortho_init", "activation_fn"}
#: ``policy_kwargs.activation_fn`` by name (rl-zoo3's samplers choose among these).
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


def _import_sb3(algorithm: Algorithm):
    try:
        import importlib

        module = importlib.import_module(algorithm.module)
    except ImportError:
        from flfalcon.install import extra_install_hint

        raise ValueError(
            f"preset {algorithm.preset!r} needs Stable-Baselines3, which is not installed: "
            f"{extra_install_hint('sb3')} (installs torch, stable-baselines3, sb3-contrib and "
            "rl-zoo3)"
        ) from None
    return getattr(module, algorithm.class_name)


def _torch_single_thread() -> None:
    import torch

    # One thread: bit-for-bit repeatable CPU arithmetic, and no oversubscription when the
    # runner already puts one worker on each core.
    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


# -- rl-zoo3


def _literal_dict_call(text: str, where: str) -> dict[str, Any]:
    """``"dict(net_arch=[256, 256], n_quantiles=10)"`` as a dict, without running any code."""
    try:
        node = ast.parse(text, mode="eval").body
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
            raise ValueError
        if node.func.id != "dict" or node.args:
            raise ValueError
        return {kw.arg: ast.literal_eval(kw.value) for kw in node.keywords}
    except (SyntaxError, ValueError):
        raise ValueError(
            f"{where}: {text!r} is not dict(...) of plain values; this adapter reads no code"
        ) from None


def zoo_hyperparameters(preset: str, env_id: str) -> dict[str, Any]:
    """rl-zoo3's tuned hyperparameters for ``preset`` on ``env_id``, in this adapter's terms.

    Read from rl-zoo3's installed ``rl_zoo3/hyperparams/{dqn,qrdqn,ppo}.yml`` (sb3-maskable-ppo
    uses PPO's entry) and translated, since the budget here is in trials and one environment:

    - ``n_timesteps`` (rl-zoo3's budget) is dropped, but it is the horizon of the schedules:
      ``exploration_fraction`` becomes ``exploration_steps = round(fraction * n_timesteps)``, and
      a ``"lin_<v>"`` value decays over ``schedule_timesteps = n_timesteps``;
    - ``n_envs`` parallel environments become one, with ``n_steps * n_envs`` steps per rollout
      (the same amount of data per update);
    - ``policy_kwargs`` (a ``"dict(...)"`` string) is read as literals, never evaluated;
    - ``normalize: true`` wraps the environment in SB3's ``VecNormalize`` (observations and
      rewards; the CSVs still record the environment's own rewards).
    """
    algorithm = _algorithm(preset)
    import yaml

    try:
        folder = resources.files("rl_zoo3") / "hyperparams"
    except ModuleNotFoundError:
        from flfalcon.install import extra_install_hint

        raise ValueError(
            f"hyperparameters = 'rl-zoo3' needs rl-zoo3: {extra_install_hint('sb3')}"
        ) from None
    path = folder / f"{algorithm.zoo_file}.yml"
    table = yaml.safe_load(path.read_text(encoding="utf-8"))
    if env_id not in table:
        raise ValueError(
            f"rl-zoo3 ships no {algorithm.zoo_file} hyperparameters for {env_id!r} "
            f"({path}); set them in overrides instead"
        )
    zoo = dict(table[env_id])
    where = f"rl-zoo3 {algorithm.zoo_file}.yml [{env_id}]"
    horizon = int(zoo.pop("n_timesteps"))
    out: dict[str, Any] = {}
    n_envs = int(zoo.pop("n_envs", 1))
    policy = zoo.pop("policy", "MlpPolicy")
    if policy != "MlpPolicy":
        raise ValueError(f"{where}: policy {policy!r}; this adapter builds MlpPolicy only")
    if "exploration_fraction" in zoo:
        out["exploration_steps"] = round(float(zoo.pop("exploration_fraction")) * horizon)
    if "policy_kwargs" in zoo:
        out["policy_kwargs"] = _literal_dict_call(zoo.pop("policy_kwargs"), where)
    if "normalize" in zoo:
        normalize = zoo.pop("normalize")
        if not isinstance(normalize, bool):
            raise ValueError(f"{where}: normalize {normalize!r}; only true/false is read")
        out["normalize"] = normalize
    if "n_steps" in zoo:
        out["n_steps"] = int(zoo.pop("n_steps")) * n_envs
    for key, value in zoo.items():
        out[key] = value
    if any(isinstance(v, str) and v.startswith("lin_") for v in out.values()):
        out["schedule_timesteps"] = horizon
    return out


# -- configuration


def _algorithm(preset: str) -> Algorithm:
    if preset not in ALGORITHMS:
        raise ValueError(f"unknown SB3 preset {preset!r}; expected one of {', '.join(ALGORITHMS)}")
    return ALGORITHMS[preset]


def _allowed_keys(algorithm: Algorithm, cls) -> set[str]:
    names = set(inspect.signature(cls.__init__).parameters) - {"self", "args", "kwargs"}
    keys = (names - _RESERVED) | _ADAPTER_KEYS
    if algorithm.epsilon_greedy:
        keys = (keys - {"exploration_fraction"}) | _EPSILON_KEYS
    return keys


class _StepSchedule:
    """A value that moves linearly from ``start`` to ``end`` over ``steps`` environment steps of
    ``model`` (then stays at ``end``). SB3 calls schedules with the fraction of
    ``total_timesteps`` left, which a trial budget leaves undefined; this reads the step count."""

    def __init__(self, start: float, end: float, steps: int) -> None:
        self.start, self.end, self.steps = float(start), float(end), int(steps)
        self.model = None

    def value_at(self, step: int) -> float:
        if self.steps <= 0 or step >= self.steps:
            return self.end
        return self.start + (self.end - self.start) * (step / self.steps)

    def __call__(self, _progress_remaining: float) -> float:
        return self.value_at(self.model.num_timesteps if self.model is not None else 0)


def _linear(value: Any, key: str, horizon: int | None) -> float | _StepSchedule:
    """A number, or ``"lin_<v>"``: from ``v`` down to 0 over ``horizon`` steps (rl-zoo3's
    ``lin_`` is SB3's linear schedule from ``v`` at the start to 0 at the end)."""
    if isinstance(value, str) and value.startswith("lin_"):
        if horizon is None:
            raise ValueError(f"{key} = {value!r} needs schedule_timesteps (its horizon in steps)")
        try:
            start = float(value[len("lin_") :])
        except ValueError:
            raise ValueError(f"{key} must be a number or 'lin_<number>', got {value!r}") from None
        return _StepSchedule(start, 0.0, horizon)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key} must be a number or 'lin_<number>', got {value!r}")
    return float(value)


def resolve_hyperparameters(
    preset: str, env_id: str | None, overrides: dict[str, Any]
) -> dict[str, Any]:
    """The hyperparameters a system runs with: rl-zoo3's (if asked for), then ``overrides``."""
    algorithm = _algorithm(preset)
    cls = _import_sb3(algorithm)
    allowed = _allowed_keys(algorithm, cls)
    unknown = sorted(set(overrides) - allowed)
    if unknown:
        hint = (
            " (the budget is in trials, so give exploration_steps instead of exploration_fraction)"
            if "exploration_fraction" in unknown
            else ""
        )
        raise ValueError(
            f"unknown parameter(s) {unknown} for preset {preset!r}{hint}; expected any of "
            f"{', '.join(sorted(allowed))}"
        )
    base: dict[str, Any] = {}
    source = overrides.get("hyperparameters", "sb3-defaults")
    if source == "rl-zoo3":
        if env_id is None:
            raise ValueError("hyperparameters = 'rl-zoo3' needs an environment with a spec id")
        base = zoo_hyperparameters(preset, env_id)
    elif source != "sb3-defaults":
        raise ValueError(f"hyperparameters must be 'sb3-defaults' or 'rl-zoo3', got {source!r}")
    merged = {**base, **{k: v for k, v in overrides.items() if k != "hyperparameters"}}
    policy_kwargs = merged.get("policy_kwargs", {})
    if not isinstance(policy_kwargs, dict):
        raise ValueError(f"policy_kwargs must be a table, got {policy_kwargs!r}")
    bad = sorted(set(policy_kwargs) - _POLICY_KWARGS)
    if bad:
        raise ValueError(
            f"policy_kwargs {bad} are not supported; expected any of "
            f"{', '.join(sorted(_POLICY_KWARGS))}"
        )
    check_hyperparameters(merged)
    return merged


#: Integer hyperparameters and their smallest value (SB3 accepts some of the others silently,
#: or fails later, deep inside a training step).
_INTEGER_MINIMUM = {
    "buffer_size": 1,
    "batch_size": 1,
    "n_steps": 1,
    "n_epochs": 1,
    "learning_starts": 0,
    "target_update_interval": 1,
    "stats_window_size": 1,
}


def _is_integer(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def _layer_sizes(net_arch: Any) -> list[list[int]]:
    """``net_arch`` as lists of layer sizes (one list, or ``pi``/``vf``/``qf`` lists)."""
    expected = "a list of positive integers (layer sizes), or a table of such lists (pi, vf)"
    lists = list(net_arch.values()) if isinstance(net_arch, dict) else [net_arch]
    if isinstance(net_arch, dict) and (not net_arch or set(net_arch) - {"pi", "vf", "qf"}):
        raise ValueError(f"policy_kwargs.net_arch must be {expected}, got {net_arch!r}")
    for sizes in lists:
        if not isinstance(sizes, list) or not all(_is_integer(v) and v >= 1 for v in sizes):
            raise ValueError(f"policy_kwargs.net_arch must be {expected}, got {net_arch!r}")
    return [[int(v) for v in sizes] for sizes in lists]


def check_hyperparameters(h: dict[str, Any]) -> None:
    """Refuse sizes and switches SB3 would take badly, before anything is built.

    Raises ``ValueError`` naming the parameter, what it must be and what came.
    """
    for key, minimum in _INTEGER_MINIMUM.items():
        if key in h and not (_is_integer(h[key]) and h[key] >= minimum):
            what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
            raise ValueError(f"{key} must be {what}, got {h[key]!r}")
    if "gradient_steps" in h and not (
        _is_integer(h["gradient_steps"]) and (h["gradient_steps"] >= 1 or h["gradient_steps"] == -1)
    ):
        raise ValueError(
            f"gradient_steps must be a positive integer, or -1 (as many as steps collected), "
            f"got {h['gradient_steps']!r}"
        )
    if "train_freq" in h:
        freq = h["train_freq"]
        pair = isinstance(freq, list | tuple) and len(freq) == 2
        ok = (_is_integer(freq) and freq >= 1) or (
            pair and _is_integer(freq[0]) and freq[0] >= 1 and freq[1] in ("step", "episode")
        )
        if not ok:
            raise ValueError(
                "train_freq must be a positive integer, or [n, 'step'] / [n, 'episode'] with n a "
                f"positive integer, got {freq!r}"
            )
    if "normalize" in h and not isinstance(h["normalize"], bool):
        raise ValueError(f"normalize must be true or false, got {h['normalize']!r}")
    policy_kwargs = h.get("policy_kwargs", {})
    if "net_arch" in policy_kwargs:
        _layer_sizes(policy_kwargs["net_arch"])
    if "n_quantiles" in policy_kwargs and not (
        _is_integer(policy_kwargs["n_quantiles"]) and policy_kwargs["n_quantiles"] >= 1
    ):
        raise ValueError(
            f"policy_kwargs.n_quantiles must be a positive integer, got "
            f"{policy_kwargs['n_quantiles']!r}"
        )


def _physical_memory() -> int | None:
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):  # not every platform says
        return None


def _gigabytes(n: float) -> str:
    return f"{n / 1e9:,.1f} GB" if n >= 1e8 else f"{n / 1e6:,.1f} MB"


def memory_estimate(algorithm: Algorithm, h: dict[str, Any], env: gym.Env) -> dict[str, float]:
    """Bytes the buffers and the networks of a model would take, by part (a lower bound).

    The replay buffer (DQN, QR-DQN: two observations, the action and three float32 scalars a
    transition) or the rollout buffer (PPO: float32 observations and six float32 scalars a
    step); the networks' float32 parameters, with their gradients and Adam's two moments (and
    DQN's target network). SB3's defaults apply where ``h`` says nothing.
    """
    from gymnasium.spaces.utils import flatdim

    obs_space, n_actions = env.observation_space, int(getattr(env.action_space, "n", 1))
    obs_values = int(np.prod(obs_space.shape)) if obs_space.shape else 1
    try:
        features = flatdim(obs_space)
    except (TypeError, ValueError, NotImplementedError):
        features = obs_values
    obs_bytes = obs_values * max(1, np.dtype(obs_space.dtype or np.float32).itemsize)
    out: dict[str, float] = {}
    if algorithm.epsilon_greedy:
        size = int(h.get("buffer_size", 1_000_000))
        out[f"a replay buffer of {size:,} transitions"] = size * (2.0 * obs_bytes + 8 + 12)
    else:
        size = int(h.get("n_steps", 2048))
        out[f"a rollout buffer of {size:,} steps"] = size * (4.0 * obs_values + 8 + 24)
    arch = h.get("policy_kwargs", {}).get("net_arch")
    default = [64, 64]
    outputs = n_actions * int(h.get("policy_kwargs", {}).get("n_quantiles", 1))
    if algorithm.epsilon_greedy:
        nets, copies = [(arch if isinstance(arch, list) else default, outputs)], 5
    else:  # PPO: a policy and a value network
        if isinstance(arch, dict):
            pi, vf = arch.get("pi", []), arch.get("vf", [])
        else:
            pi = vf = arch if arch is not None else default
        nets, copies = [(pi, n_actions), (vf, 1)], 4
    parameters = 0
    for hidden, head in nets:
        widths = [features, *hidden, head]
        parameters += sum((a + 1) * b for a, b in zip(widths, widths[1:], strict=False))
    out[f"networks of {parameters:,} parameters"] = parameters * 4.0 * copies
    return out


def _check_memory(preset: str, algorithm: Algorithm, h: dict[str, Any], env: gym.Env) -> None:
    available = _physical_memory()
    if available is None:
        return
    parts = memory_estimate(algorithm, h, env)
    total = sum(parts.values())
    if total > available:
        what = ", ".join(f"{name} {_gigabytes(n)}" for name, n in parts.items())
        raise ValueError(
            f"preset {preset!r} would need at least {_gigabytes(total)} of memory ({what}), "
            f"more than this machine's {_gigabytes(available)}; make buffer_size, n_steps or "
            "policy_kwargs.net_arch smaller"
        )


class _StepCap(gym.Wrapper):
    """Truncates an episode after ``limit`` steps (``None``: never), as :meth:`Agent.learn`'s
    ``max_trial_steps`` does; ``learn`` sets the limit for each call."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.limit: int | None = None
        self.steps = 0

    def reset(self, **kwargs):
        self.steps = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if self.limit is not None and self.steps >= self.limit and not terminated:
            truncated = True
        return obs, reward, terminated, truncated, info


class _MaskMemory(gym.Wrapper):
    """Keeps the latest ``info["action_mask"]`` (every action if the env gives none), which
    sb3-contrib's ``ActionMasker`` hands to MaskablePPO for the current observation."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.n_actions = int(env.action_space.n)
        self.mask = np.ones(self.n_actions, dtype=bool)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.mask = action_mask_of(info, self.n_actions)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.mask = action_mask_of(info, self.n_actions)
        return obs, reward, terminated, truncated, info


def _last_mask(env: _MaskMemory) -> np.ndarray:
    return env.mask


# -- the agent


class SB3Agent(Agent):
    """An SB3 model behind flfalcon's agent surface; see the module docstring."""

    #: evaluate_policy plays the agent itself: SB3's predict changes nothing, and a copy of
    #: its networks (and environments) would cost more than the evaluation.
    copy_to_evaluate = False

    def __init__(
        self,
        preset: str,
        env: gym.Env,
        seed: int = 0,
        hyperparameters: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(env.action_space, seed)
        self.algorithm = _algorithm(preset)
        self.preset = preset
        self.observation_space = env.observation_space
        spec = getattr(env, "spec", None)
        # A deep copy: SB3 adds entries to policy_kwargs, and the caller's dict (an experiment's
        # overrides, which its fingerprint hashes) must stay as it was.
        self.hyperparameters = resolve_hyperparameters(
            preset, spec.id if spec is not None else None, copy.deepcopy(hyperparameters or {})
        )
        self.config = None
        self._cls = _import_sb3(self.algorithm)
        self._env = None
        self._vec_env = None
        self._cap: _StepCap | None = None
        self._trials_done = 0
        self._learned_once = False
        self.model = self._build_model(env)

    # construction

    def _wrap(self, env: gym.Env):
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        self._cap = inner = _StepCap(env)
        if self.algorithm.masked:
            from sb3_contrib.common.wrappers import ActionMasker

            inner = ActionMasker(_MaskMemory(inner), _last_mask)
        vec = DummyVecEnv([lambda: inner])
        if self.hyperparameters.get("normalize", False):
            vec = VecNormalize(vec, gamma=float(self.hyperparameters.get("gamma", 0.99)))
        self._env, self._vec_env = env, vec
        return vec

    def _build_model(self, env: gym.Env):
        from stable_baselines3.common.utils import set_random_seed

        _torch_single_thread()
        h = copy.deepcopy(self.hyperparameters)
        horizon = h.pop("schedule_timesteps", None)
        if horizon is not None and (
            isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1
        ):
            raise ValueError(f"schedule_timesteps must be a positive integer, got {horizon!r}")
        h.pop("normalize", None)
        schedules: list[_StepSchedule] = []
        for key in ("learning_rate", "clip_range"):
            if key in h:
                h[key] = _linear(h[key], key, horizon)
                if isinstance(h[key], _StepSchedule):
                    schedules.append(h[key])
        exploration = None
        if self.algorithm.epsilon_greedy:
            steps = h.pop("exploration_steps", 10_000)
            if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
                raise ValueError(f"exploration_steps must be a non-negative integer, got {steps!r}")
            exploration = _StepSchedule(
                h.get("exploration_initial_eps", 1.0), h.get("exploration_final_eps", 0.05), steps
            )
        activation = h.get("policy_kwargs", {}).get("activation_fn")
        if activation is not None:
            import torch

            names = {**_ACTIVATIONS, **{v: v for v in _ACTIVATIONS.values()}}
            if activation not in names:
                raise ValueError(
                    f"policy_kwargs.activation_fn must be one of {', '.join(names)}, "
                    f"got {activation!r}"
                )
            h["policy_kwargs"]["activation_fn"] = getattr(torch.nn, names[activation])
        if "train_freq" in h and isinstance(h["train_freq"], list):
            h["train_freq"] = tuple(h["train_freq"])  # TOML has no tuples: [4, "episode"]
        _check_memory(self.preset, self.algorithm, h, env)  # before SB3 allocates anything
        # Networks are initialised from torch's global generator, so seed before building.
        set_random_seed(self.seed)
        vec = self._wrap(env)
        try:
            model = self._cls("MlpPolicy", vec, seed=None, device="cpu", verbose=0, **h)
        except (
            TypeError,
            ValueError,
            AssertionError,
            NotImplementedError,
            RuntimeError,
            MemoryError,
            KeyError,
            IndexError,
        ) as e:
            # SB3 and torch say what they refuse (a Tuple observation space, a negative layer
            # size) in these; each is the user's configuration, not a bug, so one line.
            reason = str(e) or type(e).__name__
            raise ValueError(f"preset {self.preset!r}: {reason}") from None
        model.action_space.seed(self.seed)
        for schedule in schedules:  # SB3 wraps them in FloatSchedule, which calls them
            schedule.model = model
        if exploration is not None:
            exploration.model = model
            model.exploration_schedule = exploration
            model.exploration_rate = exploration.value_at(0)
        return model

    # the Agent surface

    @property
    def code_population(self) -> float:
        return math.nan  # a network has no code population

    @property
    def epsilon(self) -> float:
        if self.algorithm.epsilon_greedy:
            return float(self.model.exploration_rate)
        return math.nan

    def _predict(self, obs, info, deterministic: bool) -> int:
        obs = np.asarray(obs, dtype=self.observation_space.dtype)
        if self._vec_env is not None and self.hyperparameters.get("normalize", False):
            obs = self._vec_env.normalize_obs(obs)
        if self.algorithm.masked:
            mask = action_mask_of(info, self.n_actions)
            action, _ = self.model.predict(obs, deterministic=deterministic, action_masks=mask)
        else:
            action, _ = self.model.predict(obs, deterministic=deterministic)
        # SB3 answers in the environment's actions; Agent.predict adds the start back.
        return int(np.asarray(action).item()) - self.action_start

    def _act(self, obs, info) -> int:
        """The training-time policy's choice (sampled); it learns nothing from it."""
        return self._predict(obs, info, deterministic=False)

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
        raise TypeError(
            f"{self.preset} learns only in learn(): Stable-Baselines3 has no per-step learning hook"
        )

    def save(self, path):
        raise TypeError(
            f"{self.preset} is not saved as a flfalcon model file: use agent.model.save(path), "
            "Stable-Baselines3's own zip format (which unpickles objects when loaded)"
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
        """Train for ``trials`` episodes or ``total_timesteps`` steps; one record per episode.

        The arguments are :meth:`Agent.learn`'s: exactly one budget, and a step budget ends at
        the end of the episode in which the count reaches it. ``seed`` seeds the environment's
        first reset. A further ``learn`` call continues the same model, environment state and
        step count. An episode is truncated after ``max_trial_steps`` steps (a timeout);
        without it, the environment's own time limit ends episodes, and an environment with
        none gets :data:`~flfalcon.agents.base.DEFAULT_MAX_TRIAL_STEPS`, as in
        :meth:`Agent.learn`.
        """
        check_single_env(env)
        budget, in_steps = training_budget(trials, total_timesteps)
        cap = trial_step_cap(env, max_trial_steps)
        callbacks = as_callback(callback)
        history = TrainingHistory()
        if budget == 0:
            return history
        _torch_single_thread()
        if env is not self._env:
            self.model.set_env(self._wrap(env))
            self._learned_once = False
        self._cap.limit = cap
        if seed is not None:
            self._vec_env.seed(int(seed))
        recorder = _make_recorder(self, budget, in_steps, history, callbacks, progress)
        if callbacks is not None:
            callbacks.on_training_start(self, env)
        try:
            self.model.learn(
                total_timesteps=_NO_STEP_LIMIT,
                callback=recorder,
                reset_num_timesteps=not self._learned_once,
            )
        finally:
            self._learned_once = True
            recorder.close()
            if callbacks is not None:
                callbacks.on_training_end()
        return history


def _make_recorder(agent: SB3Agent, budget, in_steps, history, callbacks, progress):
    from stable_baselines3.common.callbacks import BaseCallback

    class TrialRecorder(BaseCallback):
        """Turns SB3's steps into trials; stops SB3 at the end of the episode that spends the
        budget (``budget`` episodes, or steps when ``in_steps``)."""

        def __init__(self) -> None:
            super().__init__(verbose=0)
            self.steps = 0
            self.steps_done = 0
            self.episode_return = 0.0
            self.epsilon = math.nan
            self.bar = None
            if progress:
                from tqdm.auto import tqdm

                self.bar = tqdm(total=budget, unit="step" if in_steps else "trial")

        def _on_step(self) -> bool:
            if self.steps == 0:  # the rate this trial's first action was chosen with
                self.epsilon = agent.epsilon
            normalizer = self.model.get_vec_normalize_env()
            rewards = (
                normalizer.get_original_reward()
                if normalizer is not None
                else self.locals["rewards"]
            )
            reward = float(rewards[0])
            self.steps += 1
            self.episode_return += reward
            if not bool(self.locals["dones"][0]):
                return True
            info = self.locals["infos"][0]
            truncated = bool(info.get("TimeLimit.truncated", False))
            outcome, success = trial_outcome(
                agent._env, info, not truncated, truncated, reward, self.episode_return
            )
            agent._trials_done += 1
            record = TrialRecord(
                trial=agent._trials_done,
                outcome=outcome,
                success=success,
                steps=self.steps,
                episode_return=self.episode_return,
                code_population=math.nan,
                exploitation_rate=math.nan,
                epsilon=float(self.epsilon),
                reward_vigilance=math.nan,
            )
            history.append(record)
            self.steps_done += self.steps
            if self.bar is not None:
                self.bar.update(min(self.steps, budget - self.bar.n) if in_steps else 1)
            self.steps, self.episode_return = 0, 0.0
            if callbacks is not None and callbacks.on_trial_end(record) is False:
                return False
            return (self.steps_done if in_steps else len(history)) < budget

        def close(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return TrialRecorder()


def make_sb3_agent(preset: str, env: gym.Env, seed: int = 0, **overrides) -> SB3Agent:
    """Build the SB3 system ``preset`` for ``env``; ``overrides`` as in an experiment file."""
    return SB3Agent(preset, env, seed=seed, hyperparameters=overrides)
