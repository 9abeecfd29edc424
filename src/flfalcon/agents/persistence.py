"""Saving and loading agents: numpy arrays plus a JSON header, never pickle.

A model file is an ``.npz`` archive holding a ``header`` (UTF-8 JSON as a uint8 array) and the
agent's arrays. The header names the format and its version, the agent kind, the preset, the
configuration, the spaces and the learner's running state, so loading can check everything
before it builds anything. ``np.load(..., allow_pickle=False)`` means a file can hold data only:
loading never runs code.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from flfalcon.agents.base import Agent
from flfalcon.agents.baselines import QLearningAgent, QLearningConfig, RandomAgent
from flfalcon.agents.config import FalconConfig
from flfalcon.agents.falcon import FalconAgent
from flfalcon.rules import QPolarState

FORMAT_NAME = "flfalcon-agent"
FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file is unreadable, of another format or version, or inconsistent."""


# ---------------------------------------------------------------- spaces


def _space_to_json(space: gym.spaces.Space) -> dict[str, Any]:
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):
        return {
            "type": "Box",
            "low": np.asarray(space.low, dtype=float).ravel().tolist(),
            "high": np.asarray(space.high, dtype=float).ravel().tolist(),
            "shape": list(space.shape),
            "dtype": str(space.dtype),
        }
    raise ValueError(f"cannot save an agent for a {type(space).__name__} space")


def _space_from_json(data: dict[str, Any]) -> gym.spaces.Space:
    kind = data.get("type")
    if kind == "Discrete":
        return gym.spaces.Discrete(int(data["n"]), start=int(data.get("start", 0)))
    if kind == "Box":
        shape = tuple(int(s) for s in data["shape"])
        dtype = np.dtype(data["dtype"])
        low = np.asarray(data["low"], dtype=dtype).reshape(shape)
        high = np.asarray(data["high"], dtype=dtype).reshape(shape)
        return gym.spaces.Box(low, high, shape, dtype=dtype)
    raise ModelFileError(f"unknown observation space type {kind!r} in model file")


def _rng_state(agent: Agent) -> dict[str, Any]:
    return agent.rng.bit_generator.state


def _set_rng_state(agent: Agent, state: dict[str, Any]) -> None:
    try:
        agent.rng.bit_generator.state = state
    except (TypeError, ValueError, KeyError) as error:
        raise ModelFileError(f"model file has an invalid generator state: {error}") from error


# ---------------------------------------------------------------- save


def save_agent(agent: Agent, path: str | os.PathLike) -> Path:
    """Write ``agent`` to ``path`` (``.npz`` is appended if missing) and return the path."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    header: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "preset": agent.preset,
        "seed": agent.seed,
        "n_actions": agent.n_actions,
        "observation_space": _space_to_json(agent.observation_space),
        "trials_done": agent._trials_done,
        "rng_state": _rng_state(agent),
        "env_spec": getattr(agent, "env_spec", None),
    }
    arrays: dict[str, np.ndarray] = {}
    if isinstance(agent, FalconAgent):
        header["kind"] = "falcon"
        header["config"] = agent.config.to_dict()
        header["one_hot_groups"] = [list(g) for g in agent.one_hot_groups]
        header["observation_labels"] = (
            list(agent.observation_labels) if agent.observation_labels is not None else None
        )
        header["epsilon"] = agent.epsilon
        header["reward_vigilance"] = agent.reward_vigilance
        header["qpolar"] = [agent.qpolar.good, agent.qpolar.bad]
        arrays.update(agent.network.get_state())
    elif isinstance(agent, QLearningAgent):
        header["kind"] = "q-learning"
        header["config"] = agent.config.to_dict()
        header["epsilon"] = agent.epsilon
        keys = list(agent.table)
        arrays["state_keys"] = np.array(
            [np.frombuffer(k, dtype=np.uint8) for k in keys], dtype=np.uint8
        ).reshape(len(keys), -1)
        arrays["q_values"] = np.array([agent.table[k][0] for k in keys]).reshape(
            len(keys), agent.n_actions
        )
        arrays["learned"] = np.array([agent.table[k][1] for k in keys], dtype=bool).reshape(
            len(keys), agent.n_actions
        )
    elif isinstance(agent, RandomAgent):
        header["kind"] = "monte-carlo"
        header["config"] = None
    else:
        raise ValueError(f"cannot save an agent of type {type(agent).__name__}")
    encoded = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, header=encoded, **arrays)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as handle:
        handle.write(buffer.getvalue())
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path


# ---------------------------------------------------------------- load


def _read(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not path.is_file():
        raise ModelFileError(f"model file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except ValueError as error:
        # numpy refuses object arrays without pickle: the file wants to run code.
        raise ModelFileError(
            f"{str(path)!r} is not a flfalcon model file: it holds pickled objects, which are "
            "never loaded"
        ) from error
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise ModelFileError(
            f"{str(path)!r} is not a readable flfalcon model file (a .npz archive): {error}"
        ) from error
    if "header" not in arrays:
        raise ModelFileError(
            f"{str(path)!r} is an .npz archive but not a flfalcon model file: no 'header' "
            f"entry (found {sorted(arrays)})"
        )
    raw = arrays.pop("header")
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise ModelFileError(f"{str(path)!r} has a malformed header")
    try:
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ModelFileError(f"{str(path)!r} has a corrupt header: {error}") from error
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise ModelFileError(
            f"{str(path)!r} is not a flfalcon model file (format {header.get('format')!r}, "
            f"expected {FORMAT_NAME!r})"
            if isinstance(header, dict)
            else f"{str(path)!r} has a malformed header"
        )
    if header.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{str(path)!r} has model format version {header.get('format_version')!r}; this "
            f"flfalcon reads version {FORMAT_VERSION}"
        )
    return header, arrays


def _require(arrays: dict[str, np.ndarray], names: tuple[str, ...], path: Path) -> None:
    missing = [n for n in names if n not in arrays]
    if missing:
        raise ModelFileError(f"{str(path)!r} lacks the arrays {missing}")


def load_agent(path: str | os.PathLike) -> Agent:
    """Read an agent written by ``agent.save(path)``; a bad file raises :class:`ModelFileError`."""
    path = Path(path)
    header, arrays = _read(path)
    try:
        return _build(header, arrays, path)
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError) as error:
        raise ModelFileError(f"{str(path)!r} is inconsistent: {error}") from error


def _build(header: dict[str, Any], arrays: dict[str, np.ndarray], path: Path) -> Agent:
    kind = header.get("kind")
    observation_space = _space_from_json(header["observation_space"])
    action_space = gym.spaces.Discrete(int(header["n_actions"]))
    seed = int(header["seed"])
    if kind == "falcon":
        config = FalconConfig.from_dict(header["config"])
        agent: Agent = FalconAgent(
            observation_space,
            action_space,
            config,
            seed,
            one_hot_groups=header.get("one_hot_groups") or (),
            observation_labels=header.get("observation_labels"),
        )
        _require(arrays, ("templates", "confidence", "age"), path)
        expected = agent.network.input_size
        if arrays["templates"].ndim != 2 or arrays["templates"].shape[1] != expected:
            raise ModelFileError(
                f"{str(path)!r}: templates have shape {arrays['templates'].shape}, the "
                f"configuration needs (n, {expected})"
            )
        agent.network.set_state(arrays["templates"], arrays["confidence"], arrays["age"])
        agent._epsilon = float(header["epsilon"])
        agent._reward_vigilance = float(header["reward_vigilance"])
        good, bad = header["qpolar"]
        agent.qpolar = QPolarState(float(good), float(bad))
    elif kind == "q-learning":
        config = QLearningConfig.from_dict(header["config"])
        agent = QLearningAgent(observation_space, action_space, config, seed)
        _require(arrays, ("state_keys", "q_values", "learned"), path)
        keys, q, learned = arrays["state_keys"], arrays["q_values"], arrays["learned"]
        n = keys.shape[0]
        if q.shape != (n, agent.n_actions) or learned.shape != (n, agent.n_actions):
            raise ModelFileError(f"{str(path)!r}: Q table arrays have inconsistent shapes")
        if not np.all(np.isfinite(q)):
            raise ModelFileError(f"{str(path)!r}: Q table holds NaN or inf")
        agent.table = {
            keys[i].tobytes(): (q[i].astype(float), learned[i].astype(bool)) for i in range(n)
        }
        agent._entries = int(learned.sum())
        agent._epsilon = float(header["epsilon"])
    elif kind == "monte-carlo":
        agent = RandomAgent(observation_space, action_space, seed)
    else:
        raise ModelFileError(f"{str(path)!r} holds an unknown agent kind {kind!r}")
    agent.preset = header.get("preset")
    agent.env_spec = header.get("env_spec")
    agent._trials_done = int(header.get("trials_done", 0))
    _set_rng_state(agent, header["rng_state"])
    return agent
