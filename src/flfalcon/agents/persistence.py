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
from flfalcon.agents.encoding import ObservationEncoder
from flfalcon.agents.falcon import FalconAgent
from flfalcon.files import atomic_write
from flfalcon.rules import QPolarState

FORMAT_NAME = "flfalcon-agent"
FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file is unreadable, of another format or version, or inconsistent."""


# ---------------------------------------------------------------- spaces


def _space_to_json(space: gym.spaces.Space) -> dict[str, Any]:
    if isinstance(space, gym.spaces.MultiDiscrete):
        return {
            "type": "MultiDiscrete",
            "nvec": np.asarray(space.nvec).tolist(),
            "start": np.asarray(space.start).tolist(),
        }
    if isinstance(space, gym.spaces.MultiBinary):
        return {"type": "MultiBinary", "n": np.asarray(space.n).tolist()}
    if isinstance(space, gym.spaces.Tuple):
        return {"type": "Tuple", "spaces": [_space_to_json(s) for s in space.spaces]}
    if isinstance(space, gym.spaces.Dict):
        return {
            "type": "Dict",
            "keys": list(space.spaces),
            "spaces": [_space_to_json(s) for s in space.spaces.values()],
        }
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
        if dtype.kind not in "biuf":
            raise ValueError(f"observation space dtype {dtype} is not numeric")
        low = np.asarray(data["low"], dtype=dtype).reshape(shape)
        high = np.asarray(data["high"], dtype=dtype).reshape(shape)
        return gym.spaces.Box(low, high, shape, dtype=dtype)
    if kind == "MultiDiscrete":
        return gym.spaces.MultiDiscrete(
            np.asarray(data["nvec"], dtype=np.int64), start=np.asarray(data["start"], np.int64)
        )
    if kind == "MultiBinary":
        return gym.spaces.MultiBinary(data["n"])
    if kind in ("Tuple", "Dict"):
        parts = data["spaces"]
        if not isinstance(parts, list) or len(parts) > 10_000:
            raise ValueError(f"a {kind} space needs a list of spaces, got {parts!r}")
        spaces = [_space_from_json(p) if isinstance(p, dict) else None for p in parts]
        if None in spaces:
            raise ValueError(f"a {kind} space holds a part that is not a space: {parts!r}")
        if kind == "Tuple":
            return gym.spaces.Tuple(spaces)
        keys = data["keys"]
        if not (isinstance(keys, list) and len(keys) == len(spaces)):
            raise ValueError(f"a Dict space needs one key per part, got {keys!r}")
        return gym.spaces.Dict(dict(zip(keys, spaces, strict=True)))
    raise ValueError(f"unknown observation space type {kind!r}")


def _key_width(space: gym.spaces.Space) -> int:
    """Bytes of one Q-learning state key: an observation in the space's dtype (state_key)."""
    if not isinstance(space, gym.spaces.Box | gym.spaces.Discrete):  # keyed by flat values
        return len(ObservationEncoder(space).key(space.sample()))
    return np.zeros(space.shape or (), dtype=space.dtype).nbytes


def _rng_state(agent: Agent) -> dict[str, Any]:
    return agent.rng.bit_generator.state


def _set_rng_state(agent: Agent, state: dict[str, Any]) -> None:
    try:
        agent.rng.bit_generator.state = state
    except (TypeError, ValueError, KeyError, OverflowError) as error:
        raise ValueError(f"invalid generator state: {error}") from error


# ---------------------------------------------------------------- save


def save_agent(agent: Agent, path: str | os.PathLike) -> Path:
    """Write ``agent`` to ``path`` (``.npz`` is appended if missing) and return the path."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise ValueError(f"a model file needs a file name, got the folder {str(path)!r}")
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    header: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "preset": agent.preset,
        "seed": agent.seed,
        "n_actions": agent.n_actions,
        "action_start": agent.actions.start,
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
        header["running_bounds"] = agent.encoder.bounds_state()
        header["observed_reward_range"] = agent.rewards.state()
        arrays.update(agent.network.get_state())
    elif isinstance(agent, QLearningAgent):
        header["kind"] = "q-learning"
        header["config"] = agent.config.to_dict()
        header["epsilon"] = agent.epsilon
        keys = list(agent.table)
        # An empty table still has the keys' width (numpy cannot infer -1 from nothing).
        arrays["state_keys"] = np.array(
            [np.frombuffer(k, dtype=np.uint8) for k in keys], dtype=np.uint8
        ).reshape(len(keys), -1 if keys else _key_width(agent.observation_space))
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
    # A full disk or a missing folder raises an OSError naming the file; an older model is kept.
    atomic_write(path, buffer.getvalue(), make_parents=False)
    return path


# ---------------------------------------------------------------- load


def _read(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    if not path.is_file():
        raise ModelFileError(f"model file {str(path)!r} does not exist")
    try:
        # Every member's CRC first: numpy reads only the bytes its .npy header asks for, so a
        # flipped header length would otherwise give shifted data without any CRC check.
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
        if damaged is not None:
            raise ModelFileError(
                f"{str(path)!r} is corrupt: its entry {damaged!r} fails the archive's CRC check"
            )
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except ModelFileError:
        raise
    except ValueError as error:
        if "allow_pickle" in str(error):
            # numpy refuses object arrays without pickle: the file wants to run code.
            raise ModelFileError(
                f"{str(path)!r} is not a flfalcon model file: it holds pickled objects, which "
                "are never loaded"
            ) from error
        raise ModelFileError(
            f"{str(path)!r} is not a readable flfalcon model file (a .npz archive): {error}"
        ) from error
    except Exception as error:
        # A damaged archive can fail anywhere in zipfile or numpy's .npy parser, with
        # BadZipFile, EOFError, OSError, but also NotImplementedError (a "compression method"),
        # RuntimeError ("encrypted") or tokenize errors from the .npy header.
        raise ModelFileError(
            f"{str(path)!r} is not a readable flfalcon model file (a .npz archive): "
            f"{type(error).__name__}: {error}"
        ) from error
    if "header" not in arrays:
        raise ModelFileError(
            f"{str(path)!r} is an .npz archive but not a flfalcon model file: no 'header' "
            f"entry (found {sorted(arrays)})"
        )
    # numpy hands back a member that is not in .npy format as raw bytes (never unpickled).
    not_arrays = sorted(name for name, value in arrays.items() if not isinstance(value, np.ndarray))
    if not_arrays:
        raise ModelFileError(
            f"{str(path)!r} is not a flfalcon model file: its entries {not_arrays} are not "
            ".npy arrays"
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
    version = header.get("format_version")
    if type(version) is not int or version != FORMAT_VERSION:
        raise ModelFileError(
            f"{str(path)!r} has model format version {version!r}; this "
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
    except Exception as error:  # KeyError, TypeError, ValueError, OverflowError, ...
        detail = f"missing entry {error}" if isinstance(error, KeyError) else str(error)
        raise ModelFileError(f"{str(path)!r} is inconsistent: {detail}") from error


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
    _integer(header, "seed")
    if "trials_done" in header:
        _integer(header, "trials_done")
    if "epsilon" in header:
        _unit(header["epsilon"], "epsilon")
    preset = header.get("preset")
    if preset is not None and not isinstance(preset, str):
        raise ValueError(f"header entry 'preset' must be a string or null, got {preset!r}")
    spec = header.get("env_spec")
    if spec is not None and not (
        isinstance(spec, dict)
        and isinstance(spec.get("id"), str)
        and isinstance(spec.get("kwargs", {}), dict)
    ):
        raise ValueError(
            'header entry \'env_spec\' must be null or {"id": str, "kwargs": {...}}, got '
            f"{spec!r}"
        )


def _build(header: dict[str, Any], arrays: dict[str, np.ndarray], path: Path) -> Agent:
    kind = header.get("kind")
    _check_header(header)
    observation_space = _space_from_json(header["observation_space"])
    start = header.get("action_start", 0)
    if type(start) is not int:
        raise ValueError(f"header entry 'action_start' must be an integer, got {start!r}")
    action_space = gym.spaces.Discrete(header["n_actions"], start=start)
    seed = header["seed"]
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
        _require(arrays, ("templates", "confidence", "age"), path)
        expected = agent.network.input_size
        if arrays["templates"].ndim != 2 or arrays["templates"].shape[1] != expected:
            raise ModelFileError(
                f"{str(path)!r}: templates have shape {arrays['templates'].shape}, the "
                f"configuration needs (n, {expected})"
            )
        if np.any(np.asarray(arrays["confidence"]) > 1.0):  # NaN is refused by set_state
            raise ModelFileError(f"{str(path)!r}: node confidences must lie in [0, 1]")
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
        if header.get("running_bounds") is not None:
            agent.encoder.set_bounds_state(header["running_bounds"])
        observed = header.get("observed_reward_range")
        if observed is not None:
            if not (
                isinstance(observed, list)
                and len(observed) == 2
                and all(type(v) in (int, float) for v in observed)
            ):
                raise ValueError(
                    f"header entry 'observed_reward_range' must be [low, high], got {observed!r}"
                )
            agent.rewards.set_state(observed)
    elif kind == "q-learning":
        config = QLearningConfig.from_dict(header["config"])
        agent = QLearningAgent(observation_space, action_space, config, seed)
        _require(arrays, ("state_keys", "q_values", "learned"), path)
        keys, q, learned = arrays["state_keys"], arrays["q_values"], arrays["learned"]
        n = keys.shape[0] if keys.ndim else 0
        width = _key_width(observation_space)
        if keys.dtype != np.uint8 or keys.ndim != 2 or (n and keys.shape[1] != width):
            raise ModelFileError(
                f"{str(path)!r}: state_keys must be uint8 of shape (n, {width}), got "
                f"{keys.dtype} {keys.shape}"
            )
        if q.shape != (n, agent.n_actions) or learned.shape != (n, agent.n_actions):
            raise ModelFileError(f"{str(path)!r}: Q table arrays have inconsistent shapes")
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
        agent = RandomAgent(observation_space, action_space, seed)
    else:
        raise ModelFileError(f"{str(path)!r} holds an unknown agent kind {kind!r}")
    agent.preset = header.get("preset")
    agent.env_spec = header.get("env_spec")
    agent._trials_done = header.get("trials_done", 0)
    _set_rng_state(agent, header["rng_state"])
    return agent
