"""Gymnasium spaces as FALCON's fields: the one place that reads an observation or action space.

Every observation space becomes one flat list of components, each either *continuous* or part
of a *one-hot group*, and the state vector is ``(c, 1 - c, h)``: the continuous components
scaled to [0, 1], their complements, and the one-hot codes. Fuzzy AND then learns an interval
per continuous component and a set of values per group.

=================================  =============================================================
space                              components
=================================  =============================================================
``Box`` with finite bounds         each value, scaled by its bounds; components the env declares
                                   one-hot (``one_hot_groups = ((start, stop), ...)`` on its
                                   unwrapped env) are copied as they are
``Box`` with infinite or huge      scaled by user-given ``bounds``, or by *running bounds*
bounds (``|low|`` or ``|high|``    [choice]: the range of the values seen in the first
> 1e6, e.g. CartPole)              ``running_bounds_steps`` encodings, then frozen; a later
                                   value outside is clipped to them, counted in ``clipped``,
                                   and warned about the first time
``Discrete(n, start=k)``           one group of n: value ``k + i`` sets the i-th bit
``MultiDiscrete(nvec, start)``     one group per component
``MultiBinary(n)``                 one group of 2 per bit (``bit = 0``, ``bit = 1``)
``Tuple``, ``Dict``                their parts in order (a ``Dict`` in its keys' order), each
                                   encoded as above; labels ``name[i]`` / ``key.sub``
=================================  =============================================================

For Minefield the result is the 2008 simulator's 18 values: 5 sonar readings, their 5
complements, and the 8-way one-hot target bearing.

Actions are the agents' own business (:class:`~flfalcon.agents.base.Agent`: a
``Discrete(n, start=k)`` space, network index i for the env's action k + i).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from flfalcon.art import kernels
from flfalcon.art.equations import left_to_right_sum, norm

__all__ = ["HUGE_BOUND", "ObservationEncoder", "observation_key"]

#: A Box bound beyond this magnitude is treated as unbounded [choice]: scaling by a span of
#: 1e38 (float32's max, as CartPole declares) would leave no resolution at all.
HUGE_BOUND = 1e6
#: Encodings over which running bounds grow before they are frozen [choice].
RUNNING_BOUNDS_STEPS = 1000
#: When :meth:`ObservationEncoder.inseparable_states_message` is asked, in learning steps, and
#: what "clearly cannot separate states" means there [choice]: at least this many continuous
#: components (an image's pixels), and no more than this many nodes per action.
SEPARATION_CHECK_STEPS = 1000
SEPARATION_MIN_COMPONENTS = 64
SEPARATION_NODES_PER_ACTION = 2


def observation_key(obs) -> tuple | None:
    """An observation's exact identity, for caches: its dtype, shape and bytes.

    None for anything but a numeric array (bool, int or float), which is checked afresh each
    time. dtype and shape are part of the key, so bytes read as another dtype are another key.
    """
    if type(obs) is np.ndarray:  # what envs return: np.asarray would hand back obs itself
        array = obs
    else:
        try:
            array = np.asarray(obs)
        except (TypeError, ValueError):  # e.g. a ragged list, or a tuple of arrays
            return None
    if array.dtype.kind not in "biuf":
        return None
    return (array.dtype.str, array.shape, array.tobytes())


def _scale_box_into(values, low, high, span, order, n_continuous, state) -> float:
    """:meth:`ObservationEncoder.encode` of a bounded Box, in one compiled pass.

    Fills ``state`` with ``(c, 1 - c, h)`` from the flat ``values`` and returns its norm |state|
    (summed as :func:`~flfalcon.art.equations.norm` sums it, so the same bits); returns -1.0,
    leaving ``state`` unfinished, when a value is outside its bounds or NaN, so that the
    numpy path can raise with its message. Each value is widened to float64 as ``astype(float)``
    widens it and goes through the same two operations, ``(v - low) / span`` then ``1 - c``, so
    the state is bit for bit the numpy path's (``tests/test_general_envs.py`` holds it there).
    """
    for i in range(values.size):
        value = float(values[i])
        if not (value >= low[i] and value <= high[i]):  # NaN fails both
            return -1.0
    for k in range(order.size):
        i = order[k]
        scaled = (float(values[i]) - low[i]) / span[i]
        if k < n_continuous:
            state[k] = scaled
            state[n_continuous + k] = 1.0 - scaled
        else:  # a one-hot component, after the continuous ones and their complements
            state[n_continuous + k] = scaled
    return left_to_right_sum(state, 0, state.size)


# Encoding a new observation was about six numpy calls, 5 µs for Pursuit-Evasion's 34 values,
# met on most of its steps (docs/benchmarks.md).
scale_box_into = kernels.compile_kernel(_scale_box_into) if kernels.AVAILABLE else None
_NATIVE_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))  # what numba reads as they are


class _Layout:
    """The flat components of a space: bounds, one-hot flags, labels and how to read values."""

    def __init__(self) -> None:
        self.low: list[float] = []
        self.high: list[float] = []
        self.one_hot: list[bool] = []
        self.labels: list[str] = []
        # (label, first component, values): one per group made from a discrete space.
        self.groups: list[tuple[str, int, np.ndarray]] = []
        self.readers: list = []  # each takes the part's observation and returns its values

    def add(self, low, high, one_hot, labels) -> int:
        first = len(self.low)
        self.low.extend(float(v) for v in low)
        self.high.extend(float(v) for v in high)
        self.one_hot.extend(bool(v) for v in one_hot)
        self.labels.extend(labels)
        return first


def _numeric(obs, what: str) -> np.ndarray:
    try:
        array = np.asarray(obs)
    except (TypeError, ValueError) as error:  # e.g. a ragged list
        raise ValueError(f"{what} must be numeric, got {obs!r}") from error
    # Bool, int and float arrays are read as floats; text, complex, dates and objects are
    # refused rather than parsed or truncated.
    if array.dtype.kind not in "biuf":
        raise ValueError(
            f"{what} must be numeric (bool, int or float), got dtype {array.dtype}: {obs!r}"
        )
    return array


def _one_hot_reader(name: str, n: np.ndarray, start: np.ndarray, shape: tuple):
    """Values of a Discrete / MultiDiscrete part: one group of n_i bits per component."""
    offsets = np.concatenate(([0], np.cumsum(n)[:-1]))
    total = int(n.sum())
    what = f"observation {name}" if name else "observation"

    def read(obs) -> np.ndarray:
        value = _numeric(obs, what)
        if value.shape != shape or value.dtype.kind not in "iub":
            raise ValueError(
                f"{what} must be {'one integer' if shape == () else f'integers of shape {shape}'}"
                f" of the space, got {obs!r}"
            )
        index = value.astype(np.int64).ravel() - start
        if np.any(index < 0) or np.any(index >= n):
            i = int(np.flatnonzero((index < 0) | (index >= n))[0])
            raise ValueError(
                f"{what} value {int(value.ravel()[i])} is outside {start[i]}..{start[i] + n[i] - 1}"
            )
        bits = np.zeros(total)
        bits[offsets + index] = 1.0
        return bits

    return read


def _add_space(layout: _Layout, space, name: str, one_hot_groups, labels, bounds) -> None:
    """Append ``space``'s components to ``layout``, depth first."""
    if isinstance(space, gym.spaces.Discrete | gym.spaces.MultiDiscrete | gym.spaces.MultiBinary):
        if isinstance(space, gym.spaces.Discrete):
            n, start, shape = np.array([space.n]), np.array([space.start]), ()
            names = [name or "state"]
        elif isinstance(space, gym.spaces.MultiDiscrete):
            n = np.asarray(space.nvec, dtype=np.int64).ravel()
            start = np.asarray(space.start, dtype=np.int64).ravel()
            shape = tuple(space.shape)
            names = [f"{name or 'obs'}[{i}]" for i in range(n.size)]
        else:
            shape = tuple(space.shape)
            size = int(np.prod(shape))
            n, start = np.full(size, 2), np.zeros(size, dtype=np.int64)
            names = [f"{name or 'obs'}[{i}]" for i in range(size)]
        n, start = n.astype(np.int64), start.astype(np.int64)
        first = len(layout.low)
        for label, count, begin in zip(names, n, start, strict=True):
            values = np.arange(begin, begin + count)
            layout.groups.append((label, first, values))
            layout.add(
                np.zeros(count), np.ones(count), np.ones(count), [f"{label}={v}" for v in values]
            )
            first += int(count)
        layout.readers.append(_one_hot_reader(name, n, start, shape))
        return
    if isinstance(space, gym.spaces.Box):
        low = np.asarray(space.low, dtype=float).ravel()
        high = np.asarray(space.high, dtype=float).ravel()
        if bounds is not None:
            # A number bounds every component: (0, 10) reads as the README writes it.
            user_low, user_high = (
                np.full(low.shape, float(b)) if np.ndim(b) == 0 else np.asarray(b, float).ravel()
                for b in bounds
            )
            if user_low.shape != low.shape or user_high.shape != low.shape:
                raise ValueError(
                    f"observation bounds must give {low.size} lows and {low.size} highs (or one "
                    f"number each, for every component), got {user_low.size} and "
                    f"{user_high.size}"
                )
            if not (np.all(np.isfinite(user_low)) and np.all(user_high > user_low)):
                raise ValueError("observation bounds must be finite, with every high above low")
            low, high = user_low, user_high
        one_hot = np.zeros(low.size, dtype=bool)
        for start, stop in one_hot_groups:
            if not 0 <= start < stop <= low.size:
                raise ValueError(f"one-hot group ({start}, {stop}) is outside 0..{low.size}")
            one_hot[start:stop] = True
        if labels is not None:
            names = [str(label) for label in labels]
        elif name:
            names = [f"{name}[{i}]" for i in range(low.size)]
        else:
            names = [f"x[{i}]" for i in range(low.size)]
        layout.add(low, high, one_hot, names)
        shape = tuple(space.shape)
        what = f"observation {name}" if name else "observation"

        def read(obs) -> np.ndarray:
            values = _numeric(obs, what).astype(float)
            if values.shape != shape:
                raise ValueError(f"{what} has shape {values.shape}, the agent expects {shape}")
            return values.ravel()

        layout.readers.append(read)
        return
    if isinstance(space, gym.spaces.Tuple | gym.spaces.Dict):
        keyed = isinstance(space, gym.spaces.Dict)
        keys = list(space.spaces) if keyed else list(range(len(space.spaces)))
        parts = _Layout()
        for key in keys:
            part = space.spaces[key]
            label = (f"{name}.{key}" if name else str(key)) if keyed else f"{name or 'obs'}[{key}]"
            _add_space(parts, part, label, (), None, None)
        first = len(layout.low)
        layout.add(parts.low, parts.high, parts.one_hot, parts.labels)
        layout.groups.extend((g, first + i, v) for g, i, v in parts.groups)
        readers, kind = parts.readers, type(space).__name__

        def read(obs) -> np.ndarray:
            if keyed:
                if not isinstance(obs, dict) or set(obs) != set(keys):
                    got = sorted(obs) if isinstance(obs, dict) else type(obs).__name__
                    raise ValueError(f"observation must be a dict with keys {keys}, got {got}")
                items = [obs[k] for k in keys]
            else:
                if not isinstance(obs, tuple | list) or len(obs) != len(keys):
                    raise ValueError(
                        f"observation must be a {kind} of {len(keys)} parts, got {obs!r}"
                    )
                items = list(obs)
            return np.concatenate([r(o) for r, o in zip(readers, items, strict=True)])

        layout.readers.append(read)
        return
    raise ValueError(
        f"the agent cannot encode a {type(space).__name__} observation space; it takes Box, "
        "Discrete, MultiDiscrete, MultiBinary, and Tuple or Dict of these (wrap the "
        "environment, e.g. with gymnasium.wrappers.FlattenObservation)"
    )


def _empty_part(space, path: str = "") -> tuple[str, str] | None:
    """The first part of ``space`` that holds no value, as ``(path, what)``: a Tuple or Dict of
    no parts, or a Box of size 0 (path ``""`` for the space itself); None when there is none."""
    if isinstance(space, gym.spaces.Tuple | gym.spaces.Dict):
        if not space.spaces:
            return path, f"an empty {type(space).__name__}"
        keyed = isinstance(space, gym.spaces.Dict)
        for key, part in space.spaces.items() if keyed else enumerate(space.spaces):
            found = _empty_part(part, f"{path}.{key}" if keyed else f"{path}[{key}]")
            if found is not None:
                return found
    elif isinstance(space, gym.spaces.Box) and space.low.size == 0:
        return path, f"a Box of shape {space.shape}"
    return None


class ObservationEncoder:
    """Encode and check observations of one observation space (see the module docstring).

    Parameters
    ----------
    observation_space : the env's observation space.
    one_hot_groups : ``(start, stop)`` ranges of a ``Box`` that are one-hot codes already.
    labels : names of a ``Box``'s components, for rules; otherwise taken from the space.
    bounds : ``(low, high)`` to scale a ``Box`` by instead of its own bounds (required sense for
        unbounded components; used for all of them when given): two numbers, for every
        component, or on each side a list of one per component.
    running_bounds_steps : encodings over which the running bounds of unbounded components grow.
    compiled : encode a float Box observation with the compiled :func:`scale_box_into` where
        numba is there (the same bits as the numpy path, which is kept as the reference).
    """

    def __init__(
        self,
        observation_space: gym.spaces.Space,
        one_hot_groups: Sequence[Sequence[int]] = (),
        labels: Sequence[str] | None = None,
        bounds=None,
        running_bounds_steps: int = RUNNING_BOUNDS_STEPS,
        compiled: bool = True,
    ) -> None:
        self.space = observation_space
        if bounds is not None and not isinstance(observation_space, gym.spaces.Box):
            # Not silently ignored: only a Box is scaled (a Tuple's parts are not given any).
            raise ValueError(
                "observation_bounds scale a Box observation space only, got a "
                f"{type(observation_space).__name__} space (flatten it first, e.g. with "
                "gymnasium.wrappers.FlattenObservation, to bound its values)"
            )
        empty = _empty_part(observation_space)
        if empty is not None:  # not numpy's "need at least one array to concatenate"
            path, what = empty
            raise ValueError(
                f"the observation space {observation_space} is {what}: an agent needs at least "
                "one value to observe"
                if not path
                else f"the observation space {observation_space} has {what} at "
                f"{path.lstrip('.')}: every part needs at least one value"
            )
        layout = _Layout()
        _add_space(layout, observation_space, "", one_hot_groups, labels, bounds)
        self.kind = type(observation_space).__name__.lower()
        if isinstance(observation_space, gym.spaces.Discrete):
            self.kind = "discrete"
            self.n_values, self.start = int(observation_space.n), int(observation_space.start)
        elif isinstance(observation_space, gym.spaces.Box):
            self.kind = "box"
            self.shape = tuple(observation_space.shape)
        self._read = layout.readers[0]
        self.labels = layout.labels
        self.groups = layout.groups
        low, high = np.array(layout.low), np.array(layout.high)
        one_hot = np.array(layout.one_hot, dtype=bool)
        # Components with no usable declared bounds get running bounds (see the module doc).
        with np.errstate(invalid="ignore"):
            declared = (np.abs(low) <= HUGE_BOUND) & (np.abs(high) <= HUGE_BOUND)
        self.running = np.flatnonzero(~declared & ~one_hot)
        self.running_bounds_steps = int(running_bounds_steps)
        self.seen = 0  # encodings so far, while running bounds grow
        self.clipped = 0  # values clipped to frozen running bounds
        self.low, self.high = low, high
        if self.running.size:
            self.low, self.high = low.copy(), high.copy()
            self.low[self.running], self.high[self.running] = np.inf, -np.inf
        self.span = np.where(self.high > self.low, self.high - self.low, 1.0)
        self._fixed = np.setdiff1d(np.arange(low.size), self.running)
        self.continuous = np.flatnonzero(~one_hot)
        self.one_hot = np.flatnonzero(one_hot)
        self.size = 2 * self.continuous.size + self.one_hot.size
        self._order = np.concatenate((self.continuous, self.one_hot))
        # Running bounds move and clip, so only a Box with fixed bounds takes the compiled pass.
        self._compiled = (
            compiled and scale_box_into is not None and self.kind == "box" and not self.running.size
        )

    @classmethod
    def for_env(cls, env: gym.Env, **kwargs) -> ObservationEncoder:
        groups = getattr(env.unwrapped, "one_hot_groups", ())
        return cls(env.observation_space, groups, **kwargs)

    @property
    def frozen(self) -> bool:
        """Whether an observation's encoding can no longer change (running bounds are set)."""
        return self.running.size == 0 or self.seen >= self.running_bounds_steps

    def inseparable_states_message(self, n_nodes: int, n_actions: int, steps: int) -> str | None:
        """A warning when the encoding clearly cannot tell the states apart, else None.

        Clearly: a state of at least :data:`SEPARATION_MIN_COMPONENTS` continuous values that
        has left the network at most :data:`SEPARATION_NODES_PER_ACTION` nodes per action after
        ``steps`` learning steps. That is what an image does: a ``Box(0, 255, (7, 7, 3))``
        scaled by its bounds changes by a few hundredths between two states, which every node
        matches above any usual state vigilance, so each action keeps one node for all of them.
        """
        components = self.continuous.size
        if components < SEPARATION_MIN_COMPONENTS:
            return None
        if n_nodes > SEPARATION_NODES_PER_ACTION * n_actions:
            return None
        return (
            f"after {steps} learning steps the network has {n_nodes} nodes for {n_actions} "
            f"actions: its {components}-value {self.kind} observation, scaled by its bounds, "
            "barely changes between states, so the states share nodes and cannot be told "
            "apart. Observe the task's state instead (a symbolic wrapper, such as "
            "flfalcon/MiniGridSymbolic-v0 for MiniGrid), or raise state_vigilance"
        )

    def values(self, obs) -> np.ndarray:
        """The observation's flat component values, checked against the space."""
        return self._read(obs)

    def check(self, obs) -> None:
        """Raise ``ValueError``, saying what is wrong, for an observation outside the space.

        Components under running bounds need only be finite: they have no bounds to break.
        """
        values = self._read(obs)
        if not np.all(np.isfinite(values)):
            self._raise_bad_values(values)
        fixed = self._fixed
        if not ((values[fixed] >= self.low[fixed]) & (values[fixed] <= self.high[fixed])).all():
            self._raise_bad_values(values)

    def key(self, obs) -> bytes:
        """The exact observation as bytes, for a table keyed by state (no generalisation).

        A Box or Discrete observation is read in the space's dtype, so the same values give the
        same key whatever container they come in; any other space by its flat values.
        """
        if self.kind in ("box", "discrete"):
            return np.ascontiguousarray(obs, dtype=self.space.dtype).tobytes()
        return self._read(obs).tobytes()

    def encode(self, obs) -> np.ndarray:
        """The state vector of one observation; a bad observation raises ``ValueError``."""
        compiled = self._encode_compiled(obs)
        return compiled[0] if compiled is not None else self._encode_numpy(obs)

    def encode_with_norm(self, obs) -> tuple[np.ndarray, float]:
        """:meth:`encode` and the state's norm |x| (:func:`~flfalcon.art.equations.norm`),
        which the compiled pass sums as it goes (a Pursuit-Evasion state 1.5 µs sooner)."""
        compiled = self._encode_compiled(obs)
        if compiled is not None:
            return compiled
        state = self._encode_numpy(obs)
        return state, float(norm(state))

    def _encode_compiled(self, obs) -> tuple[np.ndarray, float] | None:
        """(state, |state|) from the compiled pass, or None where the numpy path must run."""
        if (
            self._compiled
            and type(obs) is np.ndarray
            and obs.dtype in _NATIVE_FLOATS  # other dtypes, and any bad input, take numpy's path
            and obs.shape == self.shape
        ):
            state = np.empty(self.size)
            flat = obs if obs.ndim == 1 else obs.ravel()
            n = self.continuous.size
            total = scale_box_into(flat, self.low, self.high, self.span, self._order, n, state)
            if total >= 0.0:
                return state, total
        return None

    def _encode_numpy(self, obs) -> np.ndarray:
        """:meth:`encode` in numpy: the reference, and every observation the compiled pass
        does not take."""
        values = self._read(obs)
        if self.running.size:
            values = self._running_bounds(values)
        # One check covers NaN too (it fails both comparisons); the message is worked out
        # only when something is wrong.
        elif not ((values >= self.low) & (values <= self.high)).all():
            self._raise_bad_values(values)
        # x ≤ high implies x - low ≤ high - low in floating point, so this stays in [0, 1].
        picked = ((values - self.low) / self.span)[self._order]
        n = self.continuous.size
        state = np.empty(self.size)
        state[:n] = picked[:n]
        np.subtract(1.0, picked[:n], out=state[n : 2 * n])
        state[2 * n :] = picked[n:]
        return state

    def _running_bounds(self, values: np.ndarray) -> np.ndarray:
        if not np.all(np.isfinite(values)):
            self._raise_bad_values(values)
        fixed = self._fixed
        if not ((values[fixed] >= self.low[fixed]) & (values[fixed] <= self.high[fixed])).all():
            self._raise_bad_values(values)
        r = self.running
        if self.seen < self.running_bounds_steps:
            self.seen += 1
            self.low[r] = np.minimum(self.low[r], values[r])
            self.high[r] = np.maximum(self.high[r], values[r])
            self.span = np.where(self.high > self.low, self.high - self.low, 1.0)
            return values
        outside = (values[r] < self.low[r]) | (values[r] > self.high[r])
        if outside.any():
            if self.clipped == 0:
                i = int(r[np.flatnonzero(outside)[0]])
                warnings.warn(
                    f"observation {self.labels[i]} = {values[i]} is outside the running bounds "
                    f"[{self.low[i]:.4g}, {self.high[i]:.4g}] found in the first "
                    f"{self.running_bounds_steps} steps; it is clipped to them. Pass "
                    "observation_bounds=(low, high) to set the bounds instead.",
                    RuntimeWarning,
                    stacklevel=4,
                )
            self.clipped += int(outside.sum())
            values = values.copy()
            values[r] = np.minimum(np.maximum(values[r], self.low[r]), self.high[r])
        return values

    def _raise_bad_values(self, values: np.ndarray) -> None:
        if not np.all(np.isfinite(values)):
            bad = np.flatnonzero(~np.isfinite(values)).tolist()
            raise ValueError(f"observation has NaN or inf at positions {bad}")
        outside = (values < self.low) | (values > self.high)
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(
            f"observation value {values[i]} at position {i} is outside the space's bounds "
            f"[{self.low[i]}, {self.high[i]}]"
        )

    def bounds_state(self) -> dict | None:
        """The running bounds, for a model file; None when the space has none."""
        if not self.running.size:
            return None
        r = self.running
        return {"low": self.low[r].tolist(), "high": self.high[r].tolist(), "seen": self.seen}

    def set_bounds_state(self, state: dict) -> None:
        r = self.running
        low = np.asarray(state["low"], dtype=float)
        high = np.asarray(state["high"], dtype=float)
        seen = state["seen"]
        if low.shape != r.shape or high.shape != r.shape or type(seen) is not int or seen < 0:
            raise ValueError(f"running bounds must hold {r.size} lows and highs and a count")
        self.low[r], self.high[r], self.seen = low, high, seen
        self.span = np.where(self.high > self.low, self.high - self.low, 1.0)

    def intervals(self, state_template: np.ndarray) -> list[tuple[float, float]]:
        """The observation intervals a complement-coded state template stands for.

        A template (u, 1 - v) accepts the scaled values in [u, v]; it is mapped back to the
        observation's own units. One-hot components are reported as [w, w].
        """
        n = self.continuous.size
        result = []
        for i, component in enumerate(self.continuous):
            lower, upper = state_template[i], 1.0 - state_template[n + i]
            scale, offset = self.span[component], self.low[component]
            result.append((float(offset + lower * scale), float(offset + upper * scale)))
        for j in range(self.one_hot.size):
            w = float(state_template[2 * n + j])
            result.append((w, w))
        return result

    def conditions(self, state_template: np.ndarray, labels=None) -> list[tuple[str, float, float]]:
        """A state template as readable conditions ``(name, low, high)``, in the space's units.

        A continuous component whose interval covers its whole range is left out; so is a
        group the template has generalised over (no value kept). A group from a discrete space
        gives ``(name, value, value)`` for each value it keeps; a declared one-hot component of
        a Box gives ``(label, 1, 1)`` when set.
        """
        names = list(labels) if labels is not None else self.labels
        position = {int(c): k for k, c in enumerate(self._order)}
        intervals = self.intervals(state_template)
        in_group = np.zeros(len(self.labels), dtype=bool)
        grouped = []
        for label, first, values in self.groups:
            in_group[first : first + values.size] = True
            kept = [
                v
                for i, v in enumerate(values)
                if intervals[position[first + i]][0] == 1.0  # one-hot bits are copied
            ]
            grouped.append((first, [(label, float(v), float(v)) for v in kept]))
        result = []
        for component in range(len(self.labels)):
            for first, group_conditions in grouped:
                if first == component:
                    result.extend(group_conditions)
            if in_group[component]:
                continue
            low, high = intervals[position[component]]
            if component in self.one_hot:
                if low == 1.0:
                    result.append((names[component], 1.0, 1.0))
            elif low > self.low[component] or high < self.high[component]:
                result.append((names[component], low, high))
        return result
