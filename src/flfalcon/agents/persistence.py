"""Loading agents from model files (and :func:`save_agent`, the same as ``agent.save``).

The file format itself, and the checks on the archive and its header, live in
:mod:`flfalcon.agents.model_file`; this module builds the agent the header describes, checks the
arrays' declared shapes against it before their data is read, and then the values. A file that
fails any check raises :class:`ModelFileError` naming the file; loading never runs code.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from flfalcon.agents.base import Agent
from flfalcon.agents.baselines import (
    QLearningAgent,
    QLearningConfig,
    RandomAgent,
    state_key_width,
)
from flfalcon.agents.config import FalconConfig
from flfalcon.agents.falcon import FalconAgent
from flfalcon.agents.model_file import (
    FORMAT_NAME,
    FORMAT_VERSION,
    MAX_MODEL_MEMORY,
    ModelArchive,
    ModelFileError,
    _short,
    check_env_spec,
    memory_to_build,
    memory_to_load,
    open_model,
    space_from_json,
)
from flfalcon.rules import QPolarState

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "MAX_MODEL_MEMORY", "ModelFileError"]
__all__ += ["load_agent", "save_agent"]


def _set_rng_state(agent: Agent, state: dict[str, Any]) -> None:
    try:
        agent.rng.bit_generator.state = state
    except (TypeError, ValueError, KeyError, OverflowError) as error:
        raise ValueError(f"invalid generator state: {error}") from error


def save_agent(agent: Agent, path: str | os.PathLike) -> Path:
    """Write ``agent`` to ``path`` (``.npz`` is appended if missing) and return the path."""
    if not isinstance(agent, Agent):
        raise ValueError(f"cannot save an agent of type {type(agent).__name__}")
    return agent.save(path)


# ---------------------------------------------------------------- load


def load_agent(path: str | os.PathLike, *, max_memory: int = MAX_MODEL_MEMORY) -> Agent:
    """Read an agent written by ``agent.save(path)``; a bad file raises :class:`ModelFileError`.

    ``max_memory`` (bytes, 1 GB by default) caps what the file's arrays may take once loaded,
    checked against their declared sizes before any data is decompressed.
    """
    archive = open_model(Path(path), max_memory)
    try:
        return _build(archive, max_memory)
    except ModelFileError:
        raise
    except RecursionError:  # e.g. a config value nested thousands deep
        raise ModelFileError(f"{str(archive.path)!r}: its header is nested too deeply") from None
    except Exception as error:  # KeyError, TypeError, ValueError, OverflowError, ...
        detail = f"missing entry {error}" if isinstance(error, KeyError) else str(error)
        raise ModelFileError(f"{str(archive.path)!r} is inconsistent: {detail}") from error


def _integer(header: dict[str, Any], name: str, low: int = 0) -> int:
    value = header[name]
    if type(value) is not int or value < low:
        raise ValueError(f"header entry {name!r} must be an integer >= {low}, got {value!r}")
    return value


def _unit(value: Any, name: str) -> float:
    if type(value) not in (int, float) or not 0.0 <= value <= 1.0:
        raise ValueError(f"header entry {name!r} must be a number in [0, 1], got {value!r}")
    return float(value)


def _check_header(header: dict[str, Any]) -> None:
    """The entries every kind of agent has: types and ranges, before anything is built.

    A bad entry raises ``ValueError``; :func:`load_agent` makes it a ``ModelFileError``
    naming the file.
    """
    for name, kind in (("observation_space", dict), ("rng_state", dict)):
        if not isinstance(header.get(name), kind):
            raise ValueError(
                f"header entry {name!r} must be a JSON object, got {header.get(name)!r}"
            )
    if header.get("kind") in ("falcon", "q-learning") and not isinstance(
        header.get("config"), dict
    ):
        raise ValueError(
            f"header entry 'config' must be a JSON object, got {header.get('config')!r}"
        )
    _integer(header, "n_actions", low=1)
    if "action_start" in header:
        value = header["action_start"]
        if type(value) is not int or abs(value) > 2**62:
            raise ValueError(f"header entry 'action_start' must be an integer, got {value!r}")
    _integer(header, "seed")
    if "trials_done" in header:
        _integer(header, "trials_done")
    if "epsilon" in header:
        _unit(header["epsilon"], "epsilon")
    preset = header.get("preset")
    if preset is not None and not isinstance(preset, str):
        raise ValueError(f"header entry 'preset' must be a string or null, got {preset!r}")
    check_env_spec(header.get("env_spec"))


def _build(archive: ModelArchive, max_memory: int) -> Agent:
    header, path = archive.header, archive.path
    kind = header.get("kind")
    _check_header(header)
    observation_space = space_from_json(header["observation_space"])
    action_space = gym.spaces.Discrete(header["n_actions"], start=header.get("action_start", 0))
    seed = header["seed"]
    _check_agent_size(kind, observation_space, header["n_actions"], archive, max_memory)
    if kind == "falcon":
        config = FalconConfig.from_dict(header["config"])
        labels = header.get("observation_labels")
        size = int(np.prod(observation_space.shape)) if observation_space.shape else None
        if labels is not None and not (
            isinstance(labels, list)
            and len(labels) == size
            and all(isinstance(label, str) for label in labels)
        ):
            raise ValueError(
                f"header entry 'observation_labels' must be null or {size} strings, got {labels!r}"
            )
        agent: Agent = FalconAgent(
            observation_space,
            action_space,
            config,
            seed,
            one_hot_groups=header.get("one_hot_groups") or (),
            observation_labels=header.get("observation_labels"),
        )
        names = ("templates", "confidence", "age")
        archive.require(names)
        expected = agent.network.input_size
        declared = archive.declared
        templates = declared["templates"]
        if len(templates.shape) != 2 or templates.shape[1] != expected:
            raise ModelFileError(
                f"{str(path)!r}: templates.npy declares shape {templates.shape}, the "
                f"configuration needs (n, {expected})"
            )
        n = templates.rows
        for name in ("confidence", "age"):
            if declared[name].shape != (n,):
                raise ModelFileError(
                    f"{str(path)!r}: {name}.npy declares shape {declared[name].shape}, the "
                    f"templates need ({n},)"
                )
        # The file's arrays, then the network's own copy of them.
        nbytes = {name: declared[name].nbytes for name in names}
        archive.check_memory(memory_to_load(kind, nbytes), max_memory, f"{n} nodes")
        arrays = archive.read(names)
        if np.any(np.asarray(arrays["confidence"]) > 1.0):  # NaN is refused by set_state
            raise ModelFileError(f"{str(path)!r}: node confidences must lie in [0, 1]")
        _check_ages(arrays["age"], header, config, path)
        agent.network.set_state(arrays["templates"], arrays["confidence"], arrays["age"])
        agent._epsilon = _unit(header["epsilon"], "epsilon")
        agent._reward_vigilance = _unit(header["reward_vigilance"], "reward_vigilance")
        qpolar = header["qpolar"]
        if not isinstance(qpolar, list) or len(qpolar) != 2:
            raise ValueError(f"header entry 'qpolar' must be [good, bad], got {qpolar!r}")
        good, bad = _unit(qpolar[0], "qpolar"), _unit(qpolar[1], "qpolar")
        if bad > good:  # QPolar keeps Q_b below Q_g
            raise ValueError(f"header entry 'qpolar' has Q_b = {bad} above Q_g = {good}")
        agent.qpolar = QPolarState(good, bad)
        _restore_running_bounds(agent, header.get("running_bounds"))
        _restore_reward_range(agent, header.get("observed_reward_range"))
    elif kind == "q-learning":
        config = QLearningConfig.from_dict(header["config"])
        agent = QLearningAgent(observation_space, action_space, config, seed)
        names = ("state_keys", "q_values", "learned")
        archive.require(names)
        declared = archive.declared
        keys = declared["state_keys"]
        n = keys.rows
        width = state_key_width(observation_space)
        if keys.dtype != np.uint8 or len(keys.shape) != 2 or (n and keys.shape[1] != width):
            raise ModelFileError(
                f"{str(path)!r}: state_keys must be uint8 of shape (n, {width}), got "
                f"{keys.dtype} {keys.shape}"
            )
        if declared["q_values"].shape != (n, agent.n_actions) or declared["learned"].shape != (
            n,
            agent.n_actions,
        ):
            raise ModelFileError(f"{str(path)!r}: Q table arrays have inconsistent shapes")
        nbytes = {name: declared[name].nbytes for name in names}
        archive.check_memory(
            memory_to_load(kind, nbytes, n), max_memory, f"a Q table of {n} states"
        )
        arrays = archive.read(names)
        keys, q, learned = arrays["state_keys"], arrays["q_values"], arrays["learned"]
        if q.dtype.kind not in "iuf" or learned.dtype != bool:
            raise ModelFileError(
                f"{str(path)!r}: q_values must be numbers and learned booleans, got "
                f"{q.dtype} and {learned.dtype}"
            )
        if not np.all(np.isfinite(q)):
            raise ModelFileError(f"{str(path)!r}: Q table holds NaN or inf")
        agent.table = {
            keys[i].tobytes(): (q[i].astype(float), learned[i].astype(bool)) for i in range(n)
        }
        if len(agent.table) != n:
            raise ModelFileError(f"{str(path)!r}: state_keys holds duplicate states")
        agent._entries = int(learned.sum())
        agent._epsilon = _unit(header["epsilon"], "epsilon")
    elif kind == "monte-carlo":
        archive.require(())
        agent = RandomAgent(observation_space, action_space, seed)
    else:
        raise ModelFileError(f"{str(path)!r} holds an unknown agent kind {kind!r}")
    agent.preset = header.get("preset")
    agent.env_spec = header.get("env_spec")
    agent._trials_done = header.get("trials_done", 0)
    _set_rng_state(agent, header["rng_state"])
    return agent


def _restore_running_bounds(agent: FalconAgent, state: Any) -> None:
    """The encoder's running bounds, as saved; null when the space has none."""
    encoder = agent.encoder
    if state is None:
        if encoder.running.size:
            raise ValueError("header entry 'running_bounds' is null, the space has running bounds")
        return
    if not encoder.running.size:
        raise ValueError("header entry 'running_bounds' is set, the space has no running bounds")
    if not isinstance(state, dict) or set(state) != {"low", "high", "seen"}:
        raise ValueError(
            f"header entry 'running_bounds' must be {{low, high, seen}}, got {_short(state)}"
        )
    _check_running_bounds(state, encoder.running.size, encoder.running_bounds_steps)
    encoder.set_bounds_state(state)


def _check_running_bounds(state: dict[str, Any], size: int, steps: int) -> None:
    """Bounds the encoder could have reached: before any value, none (+inf, -inf); after, the
    range of finite values seen, low <= high, grown over at most ``steps`` encodings."""
    low, high, seen = state["low"], state["high"], state["seen"]
    numbers = all(
        isinstance(part, list) and len(part) == size and all(type(v) in (int, float) for v in part)
        for part in (low, high)
    )
    if not numbers or type(seen) is not int or not 0 <= seen <= steps:
        raise ValueError(
            f"header entry 'running_bounds' must hold {size} lows, {size} highs and a count "
            f"from 0 to running_bounds_steps = {steps}, got {_short(state)}"
        )
    if seen == 0:
        ok = all(v == math.inf for v in low) and all(v == -math.inf for v in high)
    else:
        ok = all(
            math.isfinite(a) and math.isfinite(b) and a <= b for a, b in zip(low, high, strict=True)
        )
    if not ok:
        raise ValueError(
            f"header entry 'running_bounds' has bounds no encoder reaches after {seen} "
            f"observations (NaN, inf or low > high): {_short(state)}"
        )


def _restore_reward_range(agent: FalconAgent, state: Any) -> None:
    """The observed reward range, as saved; null unless ``reward_range = "observed"``."""
    observed = agent.rewards.mode == "observed"
    if state is None:
        if observed:
            raise ValueError("header entry 'observed_reward_range' is null, the agent needs one")
        return
    if not observed:
        raise ValueError("header entry 'observed_reward_range' is set, the agent has no such range")
    if not (
        isinstance(state, list)
        and len(state) == 2
        and all(type(v) in (int, float) and math.isfinite(v) for v in state)
        and state[0] <= 0.0 <= 1.0 <= state[1]
    ):
        raise ValueError(
            "header entry 'observed_reward_range' must be [low, high] with low <= 0 and "
            f"high >= 1, got {_short(state)}"
        )
    agent.rewards.set_state(state)
    agent._follow_reward_map()


def _check_agent_size(
    kind: Any,
    observation_space: gym.spaces.Space,
    n_actions: int,
    archive: ModelArchive,
    max_memory: int,
) -> None:
    """The header's own counts, before any agent is built: what they size must fit the cap."""
    estimate, what = memory_to_build(kind, observation_space, n_actions)
    archive.check_memory(estimate, max_memory, what)


def _check_ages(age: np.ndarray, header: dict[str, Any], config: FalconConfig, path: Path) -> None:
    """Ages fit in int64; counted in trials (``age_unit``), none exceeds the trials done.

    A node ages by one each trial, from 0 when it is made. With ``age_unit = "steps"`` it
    ages once a learning step, and the file does not record the steps done: no bound then.
    """
    if age.dtype.kind not in "iu":
        return  # set_state names the dtype
    if age.size and age.max() > np.iinfo(np.int64).max:
        raise ModelFileError(f"{str(path)!r}: node ages must fit in 64-bit integers")
    trials = header.get("trials_done")
    if config.age_unit != "trials":
        return
    if age.size and trials is not None and int(age.max()) > trials:
        raise ModelFileError(
            f"{str(path)!r}: the nodes have ages up to {int(age.max())} trials, but the agent "
            f"was trained for {trials}"
        )
