"""The model file format: a JSON header and numpy arrays in an ``.npz`` archive, never pickle.

A model file is an ``.npz`` archive holding a ``header`` (UTF-8 JSON as a uint8 array) and the
agent's arrays. The header names the format and its version, the agent kind, the preset, the
configuration, the spaces and the learner's running state, so loading can check everything
before it builds anything. Arrays are read with ``allow_pickle=False``: a file holds data only,
and loading never runs code.

This module knows the archive and the header, and no agent: :class:`~flfalcon.agents.base.Agent`
writes through it, and :mod:`flfalcon.agents.persistence` reads through it and builds the agent.

A file is untrusted input, so nothing is decompressed before its size is known to be sane:
every entry's size in the zip directory and its ``.npy`` header (shape and dtype, read without
the data) must agree, and what they declare must fit in ``max_memory`` (:data:`MAX_MODEL_MEMORY`
by default) before a byte of data is read.
"""

from __future__ import annotations

import io
import json
import math
import os
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from flfalcon.files import atomic_write

FORMAT_NAME = "flfalcon-agent"
FORMAT_VERSION = 1

#: Default cap on the memory a loaded model may take, as its header and arrays declare it
#: (1 GB). A FALCON model of 10,000 nodes takes a few MB; raise the cap with
#: ``load_agent(path, max_memory=...)`` for a larger one.
MAX_MODEL_MEMORY = 10**9
#: Cap on the JSON header (16 MB): the spaces' bounds and labels are its only long entries.
MAX_HEADER_BYTES = 16 * 10**6


class ModelFileError(ValueError):
    """A model file is unreadable, of another format or version, or inconsistent."""


class LargeModelWarning(UserWarning):
    """A model was saved that takes more memory to load than :data:`MAX_MODEL_MEMORY`."""


# How a user raises the cap, named in the messages.
_RAISE_FLAG = "flfalcon play --max-model-bytes N"
#: What a Q-table entry costs in memory besides its arrays' bytes: the dict slot, the key
#: bytes object, the two row arrays and their tuple (measured on CPython 3.11: ~450 bytes).
Q_ENTRY_OVERHEAD = 512


#: What the observation encoder keeps per encoded value, for every kind of agent: bounds, a
#: one-hot flag and a label (tracemalloc: 190 to 700 bytes for Box, Discrete and MultiBinary).
_ENCODER_BYTES_PER_VALUE = 1024
#: What an agent keeps per action besides its arrays' rows: masks and action lists (9 bytes).
_BYTES_PER_ACTION = 16


def encoded_values(space: gym.spaces.Space) -> int:
    """Values the encoder makes of ``space``, counted from the space alone (nothing is built).

    A Box value is one, a Discrete(n) or a MultiDiscrete component of n values is n, a
    MultiBinary bit is two; a Tuple or Dict adds its parts. An exact Python integer, however
    large the counts.
    """
    if isinstance(space, gym.spaces.Discrete):
        return int(space.n)
    if isinstance(space, gym.spaces.MultiDiscrete):
        return sum(int(n) for n in np.asarray(space.nvec).ravel())
    if isinstance(space, gym.spaces.MultiBinary):
        return 2 * math.prod(int(n) for n in np.atleast_1d(space.n))
    if isinstance(space, gym.spaces.Box):
        return math.prod(int(n) for n in space.shape)
    if isinstance(space, gym.spaces.Tuple | gym.spaces.Dict):
        parts = space.spaces.values() if isinstance(space, gym.spaces.Dict) else space.spaces
        return sum(encoded_values(part) for part in parts)
    return 0  # the encoder names what it cannot read


#: Node slots a FALCON network allocates when it is made (FusionART's ``initial_capacity``).
FALCON_INITIAL_NODES = 64


def initial_network_bytes(input_size: int) -> int:
    """What a FALCON network of ``input_size`` inputs allocates when made: templates and
    scratch, :data:`FALCON_INITIAL_NODES` node slots of 8-byte floats each."""
    return 2 * input_size * FALCON_INITIAL_NODES * 8


def memory_to_build(kind: Any, observation_space: gym.spaces.Space, n_actions: int):
    """``(bytes, what)``: the memory an agent of ``kind`` takes when built, before it learns.

    Every kind of agent encodes its observations (to check them), at about
    :data:`_ENCODER_BYTES_PER_VALUE` an encoded value. A FALCON network also allocates
    :func:`initial_network_bytes` for an input of at most twice the encoded values (complement
    coding), plus the actions and the two reward components.
    """
    values = encoded_values(observation_space)
    estimate = values * _ENCODER_BYTES_PER_VALUE + n_actions * _BYTES_PER_ACTION
    what = f"an observation space of {values} encoded values and {n_actions} actions"
    if kind == "falcon":
        input_size = 2 * values + n_actions + 2
        estimate += initial_network_bytes(input_size)
        what = f"a network of {input_size} inputs ({n_actions} actions)"
    return estimate, what


def memory_to_load(kind: Any, nbytes: dict[str, int], states: int = 0) -> int:
    """The memory :func:`flfalcon.load_agent` counts for a model's arrays before reading them.

    A FALCON model's arrays twice (the file's, then the network's copy); a Q table's arrays and
    :data:`Q_ENTRY_OVERHEAD` for each of its ``states``; the arrays themselves otherwise.
    """
    total = sum(nbytes.values())
    if kind == "falcon":
        return 2 * total
    if kind == "q-learning":
        return total + states * Q_ENTRY_OVERHEAD
    return total


class _PickledEntry(Exception):
    """An entry holds an object array: numpy would need pickle, which is never used."""


def describe_bytes(n: int) -> str:
    """``n`` bytes for a message: ``1.6 GB``, ``12.0 MB``, ``800 bytes``."""
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} bytes"


# ---------------------------------------------------------------- spaces


def space_to_json(space: gym.spaces.Space) -> dict[str, Any]:
    if isinstance(space, gym.spaces.MultiDiscrete):
        return {
            "type": "MultiDiscrete",
            "nvec": np.asarray(space.nvec).tolist(),
            "start": np.asarray(space.start).tolist(),
        }
    if isinstance(space, gym.spaces.MultiBinary):
        return {"type": "MultiBinary", "n": np.asarray(space.n).tolist()}
    if isinstance(space, gym.spaces.Tuple):
        return {"type": "Tuple", "spaces": [space_to_json(s) for s in space.spaces]}
    if isinstance(space, gym.spaces.Dict):
        return {
            "type": "Dict",
            "keys": list(space.spaces),
            "spaces": [space_to_json(s) for s in space.spaces.values()],
        }
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):
        # Integer bounds as integers: a float has 53 bits, and int64's max rounds up to 2**63.
        kind = float if space.dtype.kind == "f" else None
        return {
            "type": "Box",
            "low": np.asarray(space.low, dtype=kind).ravel().tolist(),
            "high": np.asarray(space.high, dtype=kind).ravel().tolist(),
            "shape": list(space.shape),
            "dtype": str(space.dtype),
        }
    raise ValueError(f"cannot save an agent for a {type(space).__name__} space")


def _box_bound(values: Any, dtype: np.dtype) -> np.ndarray:
    """A Box bound as saved, in its dtype: exactly, for integers saved as integers.

    Files of integer Boxes written before their bounds were saved as integers hold floats, and
    int64's extremes became +-2**63: such a value is taken to the dtype's own extreme.
    """
    if dtype.kind not in "iu" or not isinstance(values, list):
        return np.asarray(values, dtype=dtype)
    info = np.iinfo(dtype)
    exact = [
        int(min(max(v, info.min), info.max)) if type(v) is float and math.isfinite(v) else v
        for v in values
    ]
    return np.asarray(exact, dtype=dtype)


#: Parts a Tuple or Dict observation space of a model file may have, in all (a bound on work).
MAX_SPACE_PARTS = 10_000


def space_from_json(data: dict[str, Any], _budget: list[int] | None = None) -> gym.spaces.Space:
    budget = [MAX_SPACE_PARTS] if _budget is None else _budget
    budget[0] -= 1
    if budget[0] < 0:
        raise ValueError(f"an observation space may have at most {MAX_SPACE_PARTS} parts")
    kind = data.get("type") if isinstance(data, dict) else None
    if kind == "Discrete":
        return gym.spaces.Discrete(int(data["n"]), start=int(data.get("start", 0)))
    if kind == "Box":
        shape = tuple(int(s) for s in data["shape"])
        dtype = np.dtype(data["dtype"])
        if dtype.kind not in "biuf":
            raise ValueError(f"observation space dtype {dtype} is not numeric")
        low = _box_bound(data["low"], dtype).reshape(shape)
        high = _box_bound(data["high"], dtype).reshape(shape)
        return gym.spaces.Box(low, high, shape, dtype=dtype)
    if kind == "MultiDiscrete":
        return gym.spaces.MultiDiscrete(
            np.asarray(data["nvec"], dtype=np.int64), start=np.asarray(data["start"], np.int64)
        )
    if kind == "MultiBinary":
        return gym.spaces.MultiBinary(data["n"])
    if kind in ("Tuple", "Dict"):
        parts = data.get("spaces")
        if not isinstance(parts, list):
            raise ValueError(f"a {kind} space needs a list of spaces, got {_short(parts)}")
        spaces = [space_from_json(p, budget) for p in parts]
        if kind == "Tuple":
            return gym.spaces.Tuple(spaces)
        keys = data.get("keys")
        if not (
            isinstance(keys, list)
            and len(keys) == len(spaces)
            and all(isinstance(k, str) for k in keys)
        ):
            raise ValueError(f"a Dict space needs one string key per part, got {_short(keys)}")
        return gym.spaces.Dict(dict(zip(keys, spaces, strict=True)))
    raise ValueError(f"unknown observation space type {_short(kind)}")


# ---------------------------------------------------------------- the environment


def check_env_spec(spec: Any) -> None:
    """``spec`` is null or the environment a model was made for; anything else raises.

    ``{"id": str, "kwargs": {...}}`` with, optionally, ``"seed"`` (the training seed, an
    integer >= 0) and ``"max_episode_steps"`` (gymnasium's time limit, an integer >= 1 or
    null). ``play`` reads it; ``ValueError`` says which entry is wrong.
    """
    if spec is None:
        return
    if not (
        isinstance(spec, dict)
        and isinstance(spec.get("id"), str)
        and isinstance(spec.get("kwargs", {}), dict)
    ):
        raise ValueError(
            f'env_spec must be null or {{"id": str, "kwargs": {{...}}}}, got {_short(spec)}'
        )
    seed = spec.get("seed", 0)
    if type(seed) is not int or seed < 0:
        raise ValueError(f"env_spec.seed must be an integer >= 0, got {_short(seed)}")
    steps = spec.get("max_episode_steps")
    if steps is not None and (type(steps) is not int or steps < 1):
        raise ValueError(
            f"env_spec.max_episode_steps must be null or an integer >= 1, got {_short(steps)}"
        )


#: Environment arguments that name another environment, which the environment then makes with
#: ``gymnasium.make`` (``flfalcon/MiniGridSymbolic-v0``'s ``env_id``, as shimmy's wrappers').
WRAPPED_ENV_ARGUMENTS = ("env_id",)
#: The largest value a file may give an environment argument that sizes a grid or a picture
#: (a name holding ``size``, ``width``, ``height``, ``rows`` or ``cols``): flfalcon's own grids
#: cap ``size`` at the same value (``flfalcon.envs.grid.MAX_GRID_SIZE``).
MAX_FILE_GRID_DIMENSION = 256
_DIMENSION_WORDS = ("size", "width", "height", "rows", "cols")


def check_file_env_kwargs(kwargs: Any, chosen: Any = (), _where: str = "env_spec.kwargs") -> None:
    """Environment arguments read from a file: they may neither import code nor size a blow-up.

    An argument in :data:`WRAPPED_ENV_ARGUMENTS` must be an id without gymnasium's ``module:``
    prefix (``gymnasium.make("mod:Env-v0")`` imports ``mod`` first); the environment that makes
    it checks that it is registered. An integer argument whose name holds one of
    ``size``, ``width``, ``height``, ``rows`` or ``cols`` must be at most
    :data:`MAX_FILE_GRID_DIMENSION`, at any depth. The names in ``chosen`` are skipped at the
    top level: the user gives those. ``ValueError`` names the argument, its value and the rule.
    """
    if not isinstance(kwargs, dict):
        return
    for key, value in kwargs.items():
        if key in chosen:
            continue
        where = f"{_where}.{key}"
        if key in WRAPPED_ENV_ARGUMENTS and not (isinstance(value, str) and ":" not in value):
            raise ValueError(
                f"{where} = {_short(value)} is not an environment id without a module: a model "
                "file never imports one (gymnasium's 'module:' prefix)"
            )
        if (
            type(value) is int
            and value > MAX_FILE_GRID_DIMENSION
            and any(word in str(key).lower() for word in _DIMENSION_WORDS)
        ):
            raise ValueError(
                f"{where} = {value} is above the cap of {MAX_FILE_GRID_DIMENSION} on an "
                f"environment argument read from a file that sizes a grid (pass --env-kwargs "
                f"{key}=... to choose it yourself)"
            )
        if isinstance(value, dict):
            check_file_env_kwargs(value, (), where)


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ---------------------------------------------------------------- write


def model_path(path: str | os.PathLike) -> Path:
    """Where a model saved as ``path`` goes: ``.npz`` is appended if missing."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        raise ValueError(f"a model file needs a file name, got the folder {str(path)!r}")
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    return path


def write_model(path: str | os.PathLike, header: dict[str, Any], arrays: dict) -> Path:
    """Write ``header`` (with the format's name and version) and ``arrays``; return the path."""
    path = model_path(path)
    header = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, **header}
    encoded = np.frombuffer(json.dumps(header, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, header=encoded, **arrays)
    # A full disk or a missing folder raises an OSError naming the file; an older model is kept.
    atomic_write(path, buffer.getvalue(), make_parents=False)
    states = arrays["state_keys"].shape[0] if "state_keys" in arrays else 0
    nbytes = {name: np.asarray(array).nbytes for name, array in arrays.items()}
    with zipfile.ZipFile(buffer) as archive:  # load_agent caps the entries' total size too
        entries = sum(info.file_size for info in archive.infolist())
    try:
        space = space_from_json(header["observation_space"])
        built, _ = memory_to_build(header.get("kind"), space, header["n_actions"])
    except (KeyError, TypeError, ValueError):  # load_agent names what is wrong
        built = 0
    needed = max(memory_to_load(header.get("kind"), nbytes, states), entries, built)
    if needed > MAX_MODEL_MEMORY:  # read at each call: the cap load_agent has by default
        warnings.warn(
            f"{str(path)!r} takes about {describe_bytes(needed)} to load, above the default cap "
            f"of {describe_bytes(MAX_MODEL_MEMORY)}: load it with load_agent(path, "
            f"max_memory=...) or {_RAISE_FLAG}",
            LargeModelWarning,
            stacklevel=3,
        )
    return path


# ---------------------------------------------------------------- read


@dataclass(frozen=True)
class DeclaredArray:
    """An array as its ``.npy`` header declares it, before any of its data is read."""

    shape: tuple[int, ...]
    dtype: np.dtype

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape, dtype=object)) * self.dtype.itemsize

    @property
    def rows(self) -> int:
        return self.shape[0] if self.shape else 0


def _declared_array(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> DeclaredArray | None:
    """The shape and dtype of a ``.npy`` entry, read from its first bytes; None if not ``.npy``."""
    with archive.open(info) as handle:
        try:
            version = np.lib.format.read_magic(handle)
        except ValueError:
            return None
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
        else:
            raise ValueError(f"{info.filename} has .npy version {version}")
        header_length = handle.tell()
    declared = DeclaredArray(tuple(int(s) for s in shape), np.dtype(dtype))
    if declared.dtype.hasobject:
        raise _PickledEntry(info.filename)
    if info.file_size != header_length + declared.nbytes:
        raise ValueError(
            f"{info.filename} holds {info.file_size} bytes, its .npy header declares "
            f"{header_length} + {declared.nbytes} ({declared.shape} {declared.dtype})"
        )
    return declared


class ModelArchive:
    """An opened model file: its header and the arrays it declares, whose data is read on demand."""

    def __init__(self, path: Path, header: dict[str, Any], declared: dict[str, DeclaredArray]):
        self.path = path
        self.header = header
        self.declared = declared

    def require(self, names: tuple[str, ...]) -> None:
        missing = [n for n in names if n not in self.declared]
        if missing:
            raise ModelFileError(f"{str(self.path)!r} lacks the arrays {missing}")
        extra = sorted(set(self.declared) - set(names))
        if extra:
            raise ModelFileError(f"{str(self.path)!r} holds unexpected arrays {extra}")

    def check_memory(self, estimate: int, max_memory: int, what: str) -> None:
        if estimate > max_memory:
            raise ModelFileError(
                f"{str(self.path)!r}: {what} would take about {describe_bytes(estimate)} in "
                f"memory, above the cap of {describe_bytes(max_memory)} (load_agent(path, "
                f"max_memory=...) or {_RAISE_FLAG} raises it)"
            )

    def read(self, names: tuple[str, ...]) -> dict[str, np.ndarray]:
        """The data of ``names``, each already checked against its declared shape."""
        try:
            with np.load(self.path, allow_pickle=False) as archive:
                arrays = {name: archive[name] for name in names}
        except Exception as error:  # the file changed under us, or numpy disagrees
            raise ModelFileError(
                f"{str(self.path)!r} is not a readable flfalcon model file (a .npz archive): "
                f"{type(error).__name__}: {error}"
            ) from error
        for name, value in arrays.items():
            expected = self.declared[name]
            if value.shape != expected.shape or value.dtype != expected.dtype:
                raise ModelFileError(f"{str(self.path)!r}: {name}.npy changed while reading")
        return arrays


def open_model(path: str | os.PathLike, max_memory: int = MAX_MODEL_MEMORY) -> ModelArchive:
    """Check ``path``'s archive and header, and read the header; no array data is read yet."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {str(path)!r} does not exist")
    try:
        declared, header_bytes = _check_archive(path, max_memory)
    except ModelFileError:
        raise
    except _PickledEntry as error:
        # An object array would need pickle: the file wants to run code.
        raise ModelFileError(
            f"{str(path)!r} is not a flfalcon model file: it holds pickled objects, which "
            "are never loaded"
        ) from error
    except Exception as error:
        # A damaged archive can fail anywhere in zipfile or numpy's .npy parser, with
        # BadZipFile, EOFError, OSError, but also NotImplementedError (a "compression method"),
        # RuntimeError ("encrypted") or tokenize errors from the .npy header.
        raise ModelFileError(
            f"{str(path)!r} is not a readable flfalcon model file (a .npz archive): "
            f"{type(error).__name__}: {error}"
        ) from error
    return ModelArchive(path, _parse_header(path, header_bytes), declared)


def _check_archive(path: Path, max_memory: int) -> tuple[dict[str, DeclaredArray], bytes]:
    with zipfile.ZipFile(path) as archive:
        infos = archive.infolist()
        # The sizes the zip directory declares, before anything is decompressed.
        total = sum(info.file_size for info in infos)
        for info in infos:
            limit = MAX_HEADER_BYTES if info.filename == "header.npy" else max_memory
            if info.file_size > limit:
                raise ModelFileError(
                    f"{str(path)!r}: its entry {info.filename} declares "
                    f"{describe_bytes(info.file_size)}, above the cap of {describe_bytes(limit)}"
                    + (
                        ""
                        if limit == MAX_HEADER_BYTES
                        else f" (load_agent(path, max_memory=...) or {_RAISE_FLAG})"
                    )
                )
        if total > max_memory:
            raise ModelFileError(
                f"{str(path)!r}: its entries declare {describe_bytes(total)} in all, above the "
                f"cap of {describe_bytes(max_memory)} (load_agent(path, max_memory=...) or "
                f"{_RAISE_FLAG})"
            )
        # Every member's CRC (streamed, bounded by the sizes above): numpy reads only the bytes
        # its .npy header asks for, so a flipped header length would otherwise give shifted
        # data without any CRC check.
        damaged = archive.testzip()
        if damaged is not None:
            raise ModelFileError(
                f"{str(path)!r} is corrupt: its entry {damaged!r} fails the archive's CRC check"
            )
        declared: dict[str, DeclaredArray] = {}
        not_arrays: list[str] = []
        for info in infos:
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            array = _declared_array(archive, info)
            if array is None:
                not_arrays.append(name)
            else:
                declared[name] = array
        # numpy would hand back a member that is not in .npy format as raw bytes.
        if not_arrays:
            raise ModelFileError(
                f"{str(path)!r} is not a flfalcon model file: its entries {sorted(not_arrays)} "
                "are not .npy arrays"
            )
        if "header" not in declared:
            raise ModelFileError(
                f"{str(path)!r} is an .npz archive but not a flfalcon model file: no 'header' "
                f"entry (found {sorted(declared)})"
            )
        header = declared.pop("header")
        if header.dtype != np.uint8 or len(header.shape) != 1:
            raise ModelFileError(f"{str(path)!r} has a malformed header")
        with np.load(path, allow_pickle=False) as npz:
            header_bytes = npz["header"].tobytes()
    return declared, header_bytes


def _parse_header(path: Path, raw: bytes) -> dict[str, Any]:
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ModelFileError(f"{str(path)!r} has a corrupt header: {error}") from error
    except RecursionError:
        raise ModelFileError(f"{str(path)!r}: its header is nested too deeply") from None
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
    return header
