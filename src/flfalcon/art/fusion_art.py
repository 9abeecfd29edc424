"""The Fusion ART network of Algorithm 1, vectorized over all committed nodes.

All committed templates live in one contiguous array whose capacity grows by doubling, so every
operation is one numpy pass over the nodes and its cost is linear in their number. The per-node
Python lists of other implementations make a learning step quadratic instead.

The array is feature-major, ``(d_1 + ... + d_K, capacity)``: each template component is one
contiguous row over all nodes. A field's overlap |x ∧ w_j| is then a handful of row additions,
about three times faster than summing short rows of a node-major array, and it adds the
components in the same left-to-right order as :func:`~flfalcon.art.equations.norm`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from flfalcon.art import kernels
from flfalcon.art.equations import (
    MATCH_TRACKING_STEP,
    bidirectional_template_learning,
    choice_function,
    decayed_confidence,
    match_function,
    prunable,
    reinforced_confidence,
    standard_template_learning,
    tracked_state_vigilance,
)

#: The node index a search returns when only the uncommitted node resonates.
UNCOMMITTED = -1

#: Template learning rules by name: eq. (1) and eq. (7).
LEARNING_RULES = {
    "standard": standard_template_learning,
    "bidirectional": bidirectional_template_learning,
}

DEFAULT_FIELD_NAMES = ("state", "action", "reward")

# How many nodes that could resonate the search jumps to before it sorts the rest.
_MAX_JUMPS = 6
# The first chunk of the sorted walk; each further chunk is four times larger.
_FIRST_CHUNK = 16


class Resonance(NamedTuple):
    """The outcome of one resonance search (a named tuple: several are made every step).

    Attributes
    ----------
    node : index of the resonating committed node, or ``UNCOMMITTED`` (-1).
    state_vigilance : ρ^1 when the search stopped, after match tracking.
    perfect_mismatch : the node matched the state perfectly but failed another field, and the
        perfect-mismatch rule stopped the search on it (only when that rule is enabled).
    new_node : set by :meth:`FusionART.learn` when the search committed a new node.
    """

    node: int
    state_vigilance: float
    perfect_mismatch: bool = False
    new_node: bool = False

    @property
    def committed(self) -> bool:
        """Whether a committed node resonated (rather than the uncommitted one)."""
        return self.node != UNCOMMITTED


def _read_only(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


def _per_field(value, n_fields: int, name: str) -> np.ndarray:
    """Broadcast a scalar or check a sequence of one value per field."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(n_fields, float(array))
    if array.shape != (n_fields,):
        raise ValueError(f"{name} needs one value per field ({n_fields}), got {value!r}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return array


class FusionART:
    """A Fusion ART network with K input fields (Algorithm 1 of Teng & Tan 2015).

    Field 0 is the state field: match tracking raises its vigilance alone [paper; simulator]. An
    uncommitted node with all-ones templates always exists; it takes part in code competition
    with its own choice value and always resonates.

    Parameters
    ----------
    field_sizes : the number of values in each field, e.g. ``(18, 5, 2)`` for state, action and
        reward.
    field_names : names used in error messages; ``("state", "action", "reward")`` for 3 fields.
    choice_parameters : α^k, a scalar for all fields or one per field. Table I: 0.1.
    contributions : γ^k. Table I: 1/3 each (1/K for K fields).
    learning_rates : β^k. Table I: 1.0.
    learning_rule : ``"standard"`` for eq. (1), ``"bidirectional"`` for BiLearn, eq. (7).
    match_tracking_step : ψ of Algorithm 1 step 10, 0.001.
    overwrite_on_perfect_mismatch : the 2008 simulator's rule: when node J matches the state
        perfectly (m^1 = 1) but fails another field during learning, J is overwritten with the
        input. Algorithm 1 has no such rule, so it is off by default [simulator].
    initial_confidence : c_j(0) of a new node, Table I: 0.5.
    confidence_reinforcement_rate : η, Table I: 0.5.
    confidence_decay_rate : ζ, Table I: 0.0005.
    pruning_confidence_threshold : c^rec, Table I: 0.65.
    pruning_age_threshold : σ^old, Table I: 50 trials.
    initial_capacity : nodes allocated up front; the arrays double when full.
    kernel : ``"numba"`` runs the search compiled, ``"numpy"`` in numpy; ``"auto"`` takes numba
        when it is installed. Both give identical results.
    """

    def __init__(
        self,
        field_sizes: Sequence[int] = (18, 5, 2),
        *,
        field_names: Sequence[str] | None = None,
        choice_parameters: float | Sequence[float] = 0.1,
        contributions: float | Sequence[float] | None = None,
        learning_rates: float | Sequence[float] = 1.0,
        learning_rule: str = "standard",
        match_tracking_step: float = MATCH_TRACKING_STEP,
        overwrite_on_perfect_mismatch: bool = False,
        initial_confidence: float = 0.5,
        confidence_reinforcement_rate: float = 0.5,
        confidence_decay_rate: float = 0.0005,
        pruning_confidence_threshold: float = 0.65,
        pruning_age_threshold: int = 50,
        initial_capacity: int = 64,
        kernel: str = "auto",
    ) -> None:
        sizes = tuple(int(s) for s in field_sizes)
        if not sizes or any(s < 1 for s in sizes):
            raise ValueError(f"field_sizes must be positive integers, got {tuple(field_sizes)!r}")
        n_fields = len(sizes)
        if field_names is None:
            field_names = (
                DEFAULT_FIELD_NAMES
                if n_fields == 3
                else tuple(f"field {k}" for k in range(n_fields))
            )
        if len(field_names) != n_fields:
            raise ValueError(f"field_names needs {n_fields} names, got {tuple(field_names)!r}")
        if learning_rule not in LEARNING_RULES:
            raise ValueError(
                f"unknown learning_rule {learning_rule!r}; expected one of {sorted(LEARNING_RULES)}"
            )
        if kernel not in ("auto", "numba", "numpy"):
            raise ValueError(f"unknown kernel {kernel!r}; expected 'auto', 'numba' or 'numpy'")
        if kernel == "numba" and not kernels.AVAILABLE:
            raise ValueError("kernel 'numba' needs numba installed (pip install numba)")
        self.kernel = "numba" if kernel == "auto" and kernels.AVAILABLE else kernel
        if self.kernel == "auto":
            self.kernel = "numpy"
        self._kernel = kernels.search_rows if self.kernel == "numba" else None
        if contributions is None:
            contributions = 1.0 / n_fields
        self.field_sizes = sizes
        self.field_names = tuple(field_names)
        self.choice_parameters = _per_field(choice_parameters, n_fields, "choice_parameters")
        self.contributions = _per_field(contributions, n_fields, "contributions")
        self.learning_rates = _per_field(learning_rates, n_fields, "learning_rates")
        for name, values in (
            ("choice_parameters", self.choice_parameters),
            ("contributions", self.contributions),
            ("learning_rates", self.learning_rates),
        ):
            if np.any(values < 0.0) or np.any(values > 1.0):
                raise ValueError(f"{name} must lie in [0, 1], got {values.tolist()}")
        if np.any(self.choice_parameters <= 0.0):
            # α = 0 divides by zero for an all-zero template.
            raise ValueError(
                f"choice_parameters must be > 0, got {self.choice_parameters.tolist()}"
            )
        self.learning_rule = learning_rule
        self.match_tracking_step = float(match_tracking_step)
        # ψ in [0, 1], as FalconConfig requires: the compiled search orders the tracked
        # vigilances min(m + ψ, 1) by their bit patterns, which holds for values >= 0 only.
        if not 0.0 <= self.match_tracking_step <= 1.0:
            raise ValueError(f"match_tracking_step must lie in [0, 1], got {match_tracking_step!r}")
        self.overwrite_on_perfect_mismatch = bool(overwrite_on_perfect_mismatch)
        self.initial_confidence = float(initial_confidence)
        self.confidence_reinforcement_rate = float(confidence_reinforcement_rate)
        self.confidence_decay_rate = float(confidence_decay_rate)
        self.pruning_confidence_threshold = float(pruning_confidence_threshold)
        self.pruning_age_threshold = int(pruning_age_threshold)

        self._bounds = np.concatenate(([0], np.cumsum(sizes)))
        self._size_list = [float(d) for d in sizes]
        self._size_array = np.array(self._size_list)
        self._alpha_list = self.choice_parameters.tolist()
        self._gamma_list = self.contributions.tolist()
        self._choice_masks: dict[tuple, np.ndarray] = {}
        self._uncommitted_memo: dict[tuple, float] = {}
        # Read-only row views handed out per step; valid until the node count or the arrays change.
        self._views: dict[tuple, np.ndarray] = {}
        # One learning rate per template column, so a rule updates all fields in one call.
        self._column_rates = np.repeat(self.learning_rates, sizes)
        self._learn = LEARNING_RULES[learning_rule]
        self._all_fields = np.arange(n_fields)

        capacity = max(int(initial_capacity), 1)
        self._field_ranges = [
            (int(self._bounds[k]), int(self._bounds[k + 1])) for k in range(n_fields)
        ]
        self._n = 0
        # Counts every change to the templates, so a cache of overlaps (or of Q values read from
        # them) knows when it is stale.
        self.revision = 0
        self._allocate(capacity)

    def _allocate(self, capacity: int) -> None:
        self._views.clear()
        self.revision += 1
        self._weights = np.empty((self.input_size, capacity))
        self._weight_norms = np.empty((self.n_fields, capacity))
        self._confidence = np.empty(capacity)
        self._age = np.empty(capacity, dtype=np.int64)
        self._scratch = np.empty((self.input_size, capacity))

    # ------------------------------------------------------------------ structure

    @property
    def n_fields(self) -> int:
        return len(self.field_sizes)

    @property
    def input_size(self) -> int:
        """Length of the concatenated input vector, d_1 + ... + d_K."""
        return int(self._bounds[-1])

    @property
    def n_nodes(self) -> int:
        """The number of committed nodes (the uncommitted node is not counted)."""
        return self._n

    def __len__(self) -> int:
        return self._n

    @property
    def capacity(self) -> int:
        return self._weights.shape[1]

    def field_slice(self, field: int | str) -> slice:
        """The columns of one field in the concatenated template array."""
        k = self.field_index(field)
        return slice(int(self._bounds[k]), int(self._bounds[k + 1]))

    def field_index(self, field: int | str) -> int:
        if isinstance(field, str):
            if field not in self.field_names:
                raise ValueError(f"unknown field {field!r}; expected one of {self.field_names}")
            return self.field_names.index(field)
        k = int(field)
        if not 0 <= k < self.n_fields:
            raise ValueError(f"field index {field!r} out of range; expected 0..{self.n_fields - 1}")
        return k

    def templates(self, field: int | str | None = None) -> np.ndarray:
        """A read-only ``(n_nodes, d)`` view of the committed templates, of one field or all."""
        view = self._weights[:, : self._n].T
        if field is not None:
            view = view[:, self.field_slice(field)]
        view = view.view()
        view.flags.writeable = False
        return view

    @property
    def confidence(self) -> np.ndarray:
        """Read-only confidence c_j of each committed node."""
        view = self._confidence[: self._n].view()
        view.flags.writeable = False
        return view

    @property
    def age(self) -> np.ndarray:
        """Read-only age σ_j (trials since commitment) of each committed node."""
        view = self._age[: self._n].view()
        view.flags.writeable = False
        return view

    # ------------------------------------------------------------------ validation

    def validate_inputs(self, inputs: Sequence[np.ndarray]) -> np.ndarray:
        """Check one vector per field and return them concatenated as float64.

        Raises ``ValueError`` naming the field and what was expected for a wrong number of
        fields, a wrong size or shape, NaN or inf, or a value outside [0, 1].
        """
        if isinstance(inputs, np.ndarray) or len(inputs) != self.n_fields:
            got = "an array" if isinstance(inputs, np.ndarray) else f"{len(inputs)}"
            raise ValueError(
                f"expected {self.n_fields} input fields {self.field_names}, one vector each; "
                f"got {got}"
            )
        parts = []
        for name, size, values in zip(self.field_names, self.field_sizes, inputs, strict=True):
            try:
                array = np.asarray(values, dtype=float)
            except (TypeError, ValueError) as error:
                raise ValueError(f"{name} field must be numeric, got {values!r}") from error
            if array.ndim != 1:
                raise ValueError(
                    f"{name} field must be a 1-D vector of {size} values, got shape {array.shape}"
                )
            if array.size != size:
                raise ValueError(
                    f"{name} field has {array.size} values, the network expects {size}"
                )
            if not np.all(np.isfinite(array)):
                bad = np.flatnonzero(~np.isfinite(array)).tolist()
                raise ValueError(
                    f"{name} field has NaN or inf at positions {bad}; expected values in [0, 1]"
                )
            if array.min() < 0.0 or array.max() > 1.0:
                raise ValueError(
                    f"{name} field has values outside [0, 1] (min {array.min()}, max {array.max()})"
                )
            parts.append(array)
        return np.concatenate(parts)

    def validate_vigilances(self, vigilances: Sequence[float]) -> np.ndarray:
        """Check one vigilance ρ^k in [0, 1] per field."""
        rho = np.asarray(vigilances, dtype=float)
        if rho.shape != (self.n_fields,):
            raise ValueError(
                f"expected {self.n_fields} vigilances {self.field_names}, got {vigilances!r}"
            )
        if not np.all(np.isfinite(rho)) or rho.min() < 0.0 or rho.max() > 1.0:
            raise ValueError(f"vigilances must lie in [0, 1], got {rho.tolist()}")
        return rho

    def validate_choice_fields(self, choice_fields) -> np.ndarray:
        """Turn field names or indices into a sorted index array; ``None`` means all fields."""
        if choice_fields is None:
            return self._all_fields
        indices = sorted({self.field_index(f) for f in choice_fields})
        if not indices:
            raise ValueError("choice_fields must name at least one field")
        return np.asarray(indices)

    # ------------------------------------------------------------------ the passes

    def _field_sums(self, block: np.ndarray) -> np.ndarray:
        """Per-field sums of a feature-major ``(D, m)`` block, as ``(m, K)``.

        Components are added top to bottom, the order of :func:`norm`, so that a template
        committed from x overlaps x by exactly |x| and matches it with m = 1.0.
        """
        sums = np.empty((self.n_fields, block.shape[1]))
        for k, (start, stop) in enumerate(self._field_ranges):
            total = sums[k]
            np.copyto(total, block[start])
            for i in range(start + 1, stop):
                total += block[i]
        return sums.T

    def input_norms(self, x: np.ndarray) -> np.ndarray:
        """|x^k| of each field of a concatenated input vector, summed as :func:`norm` sums."""
        values = x.tolist()  # plain floats: a short sequential sum without numpy call overhead
        norms = []
        for start, stop in self._field_ranges:
            total = values[start]
            for v in values[start + 1 : stop]:
                total += v
            norms.append(total)
        return np.array(norms)

    def overlaps(self, x: np.ndarray) -> np.ndarray:
        """|x^k ∧ w_j^k| for every committed node and field, ``(n_nodes, K)``: one pass."""
        n = self._n
        block = self._scratch[:, :n]
        np.minimum(self._weights[:, :n], x[:, None], out=block)
        return self._field_sums(block)

    def field_overlap(self, field: int, x_field: np.ndarray) -> np.ndarray:
        """|x^k ∧ w_j^k| of one field for every committed node, ``(n_nodes,)``.

        ``x_field`` must already be validated. Summed in the same order as :meth:`overlaps`, so
        agents that assemble overlaps field by field get bit-identical searches.
        """
        start, stop = self._field_ranges[field]
        n = self._n
        if self._kernel is not None:
            return kernels.field_overlap(self._weights, start, stop, n, x_field)
        # The order of kernels.field_overlap_into, which skips the rows where x is 0 (their
        # terms are 0, and adding 0.0 changes no bit of a non-negative sum).
        total = np.zeros(n)
        for i in np.flatnonzero(x_field):
            total += np.minimum(self._weights[start + i, :n], x_field[i])
        return total

    def node_field_overlap(self, node: int, field: int, x_field: np.ndarray) -> float:
        """|x^k ∧ w_J^k| of one node, summed as :meth:`field_overlap` sums it."""
        start, stop = self._field_ranges[field]
        if self._kernel is not None:
            return kernels.node_field_overlap(self._weights, start, stop, node, x_field)
        total = 0.0
        for i in np.flatnonzero(x_field):
            total += min(float(self._weights[start + i, node]), float(x_field[i]))
        return total

    def template_norms(self, field: int) -> np.ndarray:
        """Read-only |w_j^k| of one field for every committed node."""
        key = ("norms", field)
        view = self._views.get(key)
        if view is None:
            view = self._views[key] = _read_only(self._weight_norms[field, : self._n])
        return view

    def field_rows(self, field: int) -> np.ndarray:
        """Read-only ``(d_k, n_nodes)`` templates of one field: row i is component i of all."""
        key = ("field", field)
        view = self._views.get(key)
        if view is None:
            start, stop = self._field_ranges[field]
            view = self._views[key] = _read_only(self._weights[start:stop, : self._n])
        return view

    def component(self, index: int) -> np.ndarray:
        """Read-only row ``index`` of the concatenated templates over all committed nodes."""
        view = self._views.get(index)
        if view is None:
            view = self._views[index] = _read_only(self._weights[index, : self._n])
        return view

    def choice(self, inputs: Sequence[np.ndarray], choice_fields=None) -> np.ndarray:
        """Choice values T_j of all committed nodes over the given fields (Algorithm 1, step 2)."""
        x = self.validate_inputs(inputs)
        fields = self.validate_choice_fields(choice_fields)
        return self._choice(list(self.overlaps(x).T), fields)

    def uncommitted_choice(self, inputs: Sequence[np.ndarray], choice_fields=None) -> float:
        """T of the uncommitted node: its all-ones templates give |x ∧ w| = |x|, |w| = d_k."""
        x = self.validate_inputs(inputs)
        fields = self.validate_choice_fields(choice_fields)
        return self._uncommitted_choice(self.input_norms(x), fields)

    def match(self, inputs: Sequence[np.ndarray]) -> np.ndarray:
        """Match values m_j^k, shape (n_nodes, K) (Algorithm 1, step 6)."""
        x = self.validate_inputs(inputs)
        return match_function(self.overlaps(x), self.input_norms(x))

    def _choice(self, overlaps: Sequence[np.ndarray], fields: np.ndarray) -> np.ndarray:
        n = self._n
        return choice_function(
            [overlaps[k] for k in fields],
            [self._weight_norms[k, :n] for k in fields],
            [self.choice_parameters[k] for k in fields],
            [self.contributions[k] for k in fields],
        )

    def _uncommitted_choice(self, input_norm, fields) -> float:
        # A pure function of a few floats that every search needs: memoized. Plain floats give
        # the same IEEE arithmetic as numpy scalars at a fraction of the cost.
        key = (*(float(v) for v in input_norm), *(int(k) for k in fields))
        value = self._uncommitted_memo.get(key)
        if value is None:
            value = float(
                choice_function(
                    [float(input_norm[k]) for k in fields],
                    [self._size_list[k] for k in fields],
                    [self._alpha_list[k] for k in fields],
                    [self._gamma_list[k] for k in fields],
                )
            )
            if len(self._uncommitted_memo) > 4096:
                self._uncommitted_memo.clear()
            self._uncommitted_memo[key] = value
        return value

    # ------------------------------------------------------------------ search

    def search(
        self,
        inputs: Sequence[np.ndarray],
        vigilances: Sequence[float],
        choice_fields=None,
        *,
        allow_perfect_mismatch: bool = False,
    ) -> Resonance:
        """Resonance search: code competition, template matching and match tracking.

        Nodes are tried in descending choice value (ties: the earlier-committed node first; the
        uncommitted node after every committed node of equal choice). The first node whose match
        passes ρ^k in every field resonates. Each failure raises the state vigilance by match
        tracking, never lowers it, for the rest of this search. The uncommitted node always
        resonates.
        """
        x = self.validate_inputs(inputs)
        rho = self.validate_vigilances(vigilances)
        fields = self.validate_choice_fields(choice_fields)
        return self.search_fields(
            list(self.overlaps(x).T), self.input_norms(x), rho, fields, allow_perfect_mismatch
        )

    def search_fields(
        self,
        overlaps: Sequence[np.ndarray],
        input_norms: Sequence[float],
        vigilances: Sequence[float],
        choice_fields: Sequence[int],
        allow_perfect_mismatch: bool = False,
    ) -> Resonance:
        """The search of :meth:`search` on precomputed overlaps, without input checks.

        ``overlaps[k]`` is |x^k ∧ w_j^k| over all committed nodes, ``input_norms[k]`` is |x^k|.
        Agents assemble these from one pass over the state templates and call this directly;
        everything else should use :meth:`search`.
        """
        if self._n == 0:
            return Resonance(UNCOMMITTED, float(vigilances[0]))
        if self._kernel is not None:  # one row, straight to the kernel
            nodes, state_vigilance, perfect = self._search_compiled(
                overlaps, input_norms, vigilances, choice_fields, allow_perfect_mismatch, 1
            )
        else:
            nodes, state_vigilance, perfect = self.search_batch(
                [np.asarray(o)[None, :] for o in overlaps],
                input_norms,
                vigilances,
                choice_fields,
                allow_perfect_mismatch,
            )
        return Resonance(int(nodes[0]), float(state_vigilance[0]), bool(perfect[0]))

    def search_batch(
        self,
        overlaps: Sequence[np.ndarray],
        input_norms: Sequence[float],
        vigilances: Sequence[float],
        choice_fields: Sequence[int],
        allow_perfect_mismatch: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """B searches at once: ``overlaps[k]`` has shape ``(n_nodes,)`` or ``(B, n_nodes)``.

        Rows share the input norms and vigilances; a field's overlap given as ``(n_nodes,)`` is
        shared by every row. This is how an agent looks up Q(s, a) for every action a in one
        pass: the state overlap is shared and only the action field differs.

        Returns the resonating node of each row (``UNCOMMITTED`` for none), the state vigilance
        each search stopped at, and whether the perfect-mismatch rule stopped it.

        The walk is exact but rarely sorts. Every node in front of the winner failed, so the
        state vigilance in front of node i is the running max of min(m^1 + ψ, 1) over the nodes
        before it. The search therefore jumps straight to the best-scoring node that could
        still resonate, checks it against the vigilance raised by every node in front of it,
        and only walks a sorted list when several such jumps fail in a row.
        """
        n = self._n
        rows = 1
        for overlap in overlaps:
            if overlap.ndim == 2:
                rows = overlap.shape[0]
        if self._kernel is not None and n:
            return self._search_compiled(
                overlaps, input_norms, vigilances, choice_fields, allow_perfect_mismatch, rows
            )
        choice = self._choice(overlaps, choice_fields)
        choice = np.broadcast_to(choice, (rows, n))
        state_vigilance = np.full(rows, float(vigilances[0]))
        nodes = np.full(rows, UNCOMMITTED)
        stopped_on_mismatch = np.zeros(rows, dtype=bool)
        if n == 0:
            return nodes, state_vigilance, stopped_on_mismatch
        # Nodes scoring below the uncommitted node are never reached: it always resonates.
        untried = choice >= self._uncommitted_choice(input_norms, choice_fields)
        state_match = np.broadcast_to(match_function(overlaps[0], input_norms[0]), (rows, n))
        others_pass = np.ones((rows, n), dtype=bool)
        for k in range(1, self.n_fields):
            if vigilances[k] > 0.0:  # m >= 0 always passes a zero vigilance
                others_pass &= match_function(overlaps[k], input_norms[k]) >= vigilances[k]
        perfect = state_match >= 1.0 if allow_perfect_mismatch else None
        # Step 10's raised vigilance for each node, from a floor of 0: min(m + ψ, 1).
        tracked = tracked_state_vigilance(0.0, state_match, self.match_tracking_step)
        positions = np.arange(n)
        row_index = np.arange(rows)
        open_rows = np.ones(rows, dtype=bool)

        for _ in range(_MAX_JUMPS):
            could_stop = untried & others_pass & (state_match >= state_vigilance[:, None])
            if perfect is not None:
                could_stop |= untried & perfect
            exhausted = open_rows & ~could_stop.any(axis=1)
            if exhausted.any():
                # No node left that could resonate: every one fails, then the uncommitted wins.
                rest = np.where(untried[exhausted], tracked[exhausted], -np.inf).max(axis=1)
                state_vigilance[exhausted] = np.maximum(state_vigilance[exhausted], rest)
                open_rows &= ~exhausted
            if not open_rows.any():
                break
            target_scores = np.where(could_stop, choice, -np.inf)
            target = np.argmax(target_scores, axis=1)  # the first index among equal scores
            best = target_scores[row_index, target][:, None]
            in_front = untried & (
                (choice > best) | ((choice == best) & (positions < target[:, None]))
            )
            front = np.where(in_front, tracked, -np.inf).max(axis=1)
            state_vigilance = np.where(
                open_rows, np.maximum(state_vigilance, front), state_vigilance
            )
            resonant = others_pass[row_index, target] & (
                state_match[row_index, target] >= state_vigilance
            )
            stops = resonant if perfect is None else resonant | perfect[row_index, target]
            stops &= open_rows
            nodes[stops] = target[stops]
            stopped_on_mismatch[stops] = ~resonant[stops]
            failed = open_rows & ~stops
            state_vigilance[failed] = np.maximum(
                state_vigilance[failed], tracked[row_index, target][failed]
            )
            untried = untried & ~(in_front & failed[:, None])
            untried[row_index[failed], target[failed]] = False
            open_rows &= ~stops

        for r in np.flatnonzero(open_rows):
            node, state_vigilance[r], stopped_on_mismatch[r] = self._sorted_walk(
                choice[r],
                untried[r],
                state_match[r],
                others_pass[r],
                tracked[r],
                None if perfect is None else perfect[r],
                float(state_vigilance[r]),
            )
            nodes[r] = node
        return nodes, state_vigilance, stopped_on_mismatch

    def _search_compiled(
        self, overlaps, input_norms, vigilances, choice_fields, allow_perfect_mismatch, rows
    ):
        """:meth:`search_batch` in one compiled pass (:mod:`flfalcon.art.kernels`)."""
        n = self._n
        stacked = np.empty((len(overlaps), rows, n))
        # A state overlap shared by every row is copied once; the kernel reads row 0 for all.
        state_shared = rows > 1 and np.ndim(overlaps[0]) == 1
        stacked[0, 0 if state_shared else slice(None)] = overlaps[0]
        for k in range(1, len(overlaps)):
            stacked[k] = overlaps[k]
        if isinstance(choice_fields, np.ndarray):
            choice_fields = choice_fields.tolist()
        key = tuple(choice_fields)
        in_choice = self._choice_masks.get(key)
        if in_choice is None:
            in_choice = np.zeros(self.n_fields, dtype=bool)
            in_choice[[int(k) for k in key]] = True
            self._choice_masks[key] = in_choice
        return self._kernel(  # the search's three outputs, not the kernel's fourth
            stacked,
            self._weight_norms,  # whole, so the kernel compiles for one array layout only
            np.asarray(input_norms, dtype=float),
            np.asarray(vigilances, dtype=float),
            in_choice,
            self.choice_parameters,
            self.contributions,
            self._size_array,
            self.match_tracking_step,
            bool(allow_perfect_mismatch),
            state_shared,
        )[:3]

    @staticmethod
    def _sorted_walk(choice, untried, state_match, others_pass, tracked, perfect, vigilance):
        """The rest of one search after many failed jumps, in descending choice."""
        remaining = np.flatnonzero(untried)
        chunk = _FIRST_CHUNK
        while remaining.size:
            if remaining.size > 2 * chunk:
                part = choice[remaining]
                kth = np.partition(part, part.size - chunk)[part.size - chunk]
                in_head = part >= kth
                head, remaining = remaining[in_head], remaining[~in_head]
            else:
                head, remaining = remaining, remaining[:0]
            head = head[np.argsort(-choice[head], kind="stable")]
            vigilance_before = np.maximum.accumulate(
                np.concatenate(([vigilance], tracked[head[:-1]]))
            )
            resonant = others_pass[head] & (state_match[head] >= vigilance_before)
            stops = resonant | perfect[head] if perfect is not None else resonant
            if stops.any():
                i = int(np.argmax(stops))
                return int(head[i]), float(vigilance_before[i]), not bool(resonant[i])
            vigilance = float(max(vigilance_before[-1], tracked[head[-1]]))
            chunk *= 4
        return UNCOMMITTED, vigilance, False

    # ------------------------------------------------------------------ learning

    def commit(self, inputs: Sequence[np.ndarray]) -> int:
        """Commit a new node with templates w = x, confidence c(0) and age 0; return its index."""
        return self._commit(self.validate_inputs(inputs))

    def _commit(self, x: np.ndarray) -> int:
        if self._n == self.capacity:
            self._grow()
        j = self._n
        self._weights[:, j] = x
        self._weight_norms[:, j] = self.input_norms(x)
        self._confidence[j] = self.initial_confidence
        self._age[j] = 0
        self._n += 1
        self._views.clear()
        self.revision += 1
        return j

    def _grow(self) -> None:
        """Double the capacity: amortized O(1) per commit."""
        n = self._n
        old = (self._weights, self._weight_norms, self._confidence, self._age)
        self._allocate(2 * self.capacity)
        self._weights[:, :n] = old[0][:, :n]
        self._weight_norms[:, :n] = old[1][:, :n]
        self._confidence[:n] = old[2][:n]
        self._age[:n] = old[3][:n]

    def learn_template(self, node: int, inputs: Sequence[np.ndarray]) -> None:
        """Apply the learning rule (eq. (1) or (7)) to node ``node`` with input ``inputs``."""
        self._check_node(node)
        self._learn_template(node, self.validate_inputs(inputs))

    def _learn_template(self, node: int, x: np.ndarray) -> None:
        new = self._learn(x, self._weights[:, node], self._column_rates)
        self._weights[:, node] = new
        self._weight_norms[:, node] = self.input_norms(new)
        self.revision += 1

    def assign_field(self, node: int, field: int, values: np.ndarray) -> None:
        """Set field ``field`` of node ``node`` to ``values`` (in [0, 1]), keeping its norm.

        For rules that write a field outright instead of learning it, e.g. a reward field that
        holds the latest Q estimate.
        """
        self._check_node(node)
        start, stop = self._field_ranges[field]
        values = np.asarray(values, dtype=float)
        if values.shape != (stop - start,) or not np.all((values >= 0.0) & (values <= 1.0)):
            raise ValueError(f"field {field} needs {stop - start} values in [0, 1], got {values}")
        self._weights[start:stop, node] = values
        self._weight_norms[:, node] = self.input_norms(self._weights[:, node])
        self.revision += 1

    def map_field(self, field: int, scale: np.ndarray, shift: np.ndarray) -> None:
        """Move field ``field`` of every node by w <- scale w + shift, componentwise.

        The caller keeps the result in [0, 1] (it is clipped only against rounding).
        """
        start, stop = self._field_ranges[field]
        n = self._n
        rows = self._weights[start:stop, :n]
        moved = np.asarray(scale, dtype=float)[:, None] * rows + np.asarray(shift)[:, None]
        self._weights[start:stop, :n] = np.minimum(np.maximum(moved, 0.0), 1.0)
        for j in range(n):
            self._weight_norms[:, j] = self.input_norms(self._weights[:, j])
        self.revision += 1

    def _overwrite(self, node: int, x: np.ndarray) -> None:
        self._weights[:, node] = x
        self._weight_norms[:, node] = self.input_norms(x)
        self.revision += 1

    def node_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The live node arrays (templates, field norms, confidence, age), for compiled steps.

        A kernel may change them in place for nodes below the capacity; it must then report
        the new node count through :meth:`adopt_compiled_changes`.
        """
        return self._weights, self._weight_norms, self._confidence, self._age

    def kernel_parameters(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """α^k, γ^k, the field sizes d_k (floats) and β per template row, for compiled steps."""
        return self.choice_parameters, self.contributions, self._size_array, self._column_rates

    def ensure_room(self) -> None:
        """Make room for one more node, so a compiled step can commit without reallocating."""
        if self._n == self.capacity:
            self._grow()

    def adopt_compiled_changes(self, n_nodes: int) -> int:
        """Take note that a compiled step changed the node arrays; return the new revision."""
        if n_nodes != self._n:
            self._n = n_nodes
            self._views.clear()
        self.revision += 1
        return self.revision

    def learn(
        self, inputs: Sequence[np.ndarray], vigilances: Sequence[float], choice_fields=None
    ) -> Resonance:
        """LEARN mode: search, then learn on the resonating node or commit a new one.

        The returned :class:`Resonance` names the node that learned (its new index when one was
        committed, with ``new_node`` set).
        """
        x = self.validate_inputs(inputs)
        rho = self.validate_vigilances(vigilances)
        fields = self.validate_choice_fields(choice_fields)
        return self.learn_vector(x, rho, fields)

    def learn_vector(
        self,
        x: np.ndarray,
        vigilances: np.ndarray,
        choice_fields: np.ndarray,
        overlaps: Sequence[np.ndarray] | None = None,
    ) -> Resonance:
        """:meth:`learn` on an already validated concatenated input vector.

        ``overlaps`` may pass the per-field overlaps of ``x`` when the caller has them.
        """
        resonance = self.search_fields(
            list(self.overlaps(x).T) if overlaps is None else overlaps,
            self.input_norms(x),
            vigilances,
            choice_fields,
            allow_perfect_mismatch=self.overwrite_on_perfect_mismatch,
        )
        if not resonance.committed:
            node = self._commit(x)
            return Resonance(node, resonance.state_vigilance, new_node=True)
        if resonance.perfect_mismatch:
            self._overwrite(resonance.node, x)
        else:
            self._learn_template(resonance.node, x)
        return resonance

    # ------------------------------------------------------------------ readout

    def readout(self, node: int, field: int | str) -> np.ndarray:
        """Template w_J^k of one field; the uncommitted node reads out all ones."""
        sl = self.field_slice(field)
        if node == UNCOMMITTED:
            return np.ones(sl.stop - sl.start)
        self._check_node(node)
        return self._weights[sl, node].copy()

    def activity_readout(self, node: int, field: int | str, inputs_field: np.ndarray) -> np.ndarray:
        """Activity readout, Algorithm 1 step 17: x^k(new) = x^k(old) ∧ w_J^k."""
        return np.minimum(np.asarray(inputs_field, dtype=float), self.readout(node, field))

    def _check_node(self, node: int) -> None:
        if not 0 <= node < self._n:
            raise ValueError(f"node {node} is not a committed node (there are {self._n})")

    # ------------------------------------------------------------------ confidence and pruning

    def reinforce(self, node: int) -> None:
        """Reinforce the confidence of node J: c ← c + η (1 − c)."""
        self._check_node(node)
        self._confidence[node] = reinforced_confidence(
            self._confidence[node], self.confidence_reinforcement_rate
        )

    def decay_and_age(self) -> None:
        """After a trial: every node ages by one and its confidence decays, c ← c − ζ c."""
        self.decay_confidence()
        self.grow_older()

    def decay_confidence(self) -> None:
        """Every node's confidence decays, c ← c − ζ c."""
        n = self._n
        self._confidence[:n] = decayed_confidence(self._confidence[:n], self.confidence_decay_rate)

    def grow_older(self) -> None:
        """Every node's age σ grows by one."""
        self._age[: self._n] += 1

    def prunable_nodes(self) -> np.ndarray:
        """Indices of the nodes the pruning rule names: c < c^rec and σ ≥ σ^old."""
        return np.flatnonzero(self._prunable())

    def _prunable(self) -> np.ndarray:
        n = self._n
        return prunable(
            self._confidence[:n],
            self._age[:n],
            self.pruning_confidence_threshold,
            self.pruning_age_threshold,
        )

    def prune(self) -> np.ndarray:
        """Remove the prunable nodes, keeping the others in order; return the removed indices."""
        doomed = self._prunable()
        removed = np.flatnonzero(doomed)
        if removed.size:
            # A mask, not np.setdiff1d (which sorts through np.isin): a tenth of the time.
            self._keep(np.flatnonzero(~doomed), first=int(removed[0]))
        return removed

    def _keep(self, kept: np.ndarray, first: int = 0) -> None:
        """Keep the nodes ``kept`` (ascending), in order; the nodes before ``first`` all stay.

        Those stay where they are, so only the columns from ``first`` on move: a pruning run
        removes a few nodes a trial, and moving all N columns cost more than the trial's steps.
        """
        m = kept.size
        moved = kept[first:]
        if self._kernel is not None:
            kernels.keep_nodes(
                self._weights, self._weight_norms, self._confidence, self._age, moved, first
            )
        else:
            self._weights[:, first:m] = self._weights[:, moved]
            self._weight_norms[:, first:m] = self._weight_norms[:, moved]
            self._confidence[first:m] = self._confidence[moved]
            self._age[first:m] = self._age[moved]
        self._n = m
        self._views.clear()
        self.revision += 1

    # ------------------------------------------------------------------ state

    def get_params(self) -> dict:
        """The constructor parameters, as plain Python values (JSON-serialisable)."""
        return {
            "field_sizes": list(self.field_sizes),
            "field_names": list(self.field_names),
            "choice_parameters": self.choice_parameters.tolist(),
            "contributions": self.contributions.tolist(),
            "learning_rates": self.learning_rates.tolist(),
            "learning_rule": self.learning_rule,
            "match_tracking_step": self.match_tracking_step,
            "overwrite_on_perfect_mismatch": self.overwrite_on_perfect_mismatch,
            "initial_confidence": self.initial_confidence,
            "confidence_reinforcement_rate": self.confidence_reinforcement_rate,
            "confidence_decay_rate": self.confidence_decay_rate,
            "pruning_confidence_threshold": self.pruning_confidence_threshold,
            "pruning_age_threshold": self.pruning_age_threshold,
        }

    def get_state(self) -> dict[str, np.ndarray]:
        """Copies of the node arrays: templates, confidence and age."""
        n = self._n
        return {
            "templates": self._weights[:, :n].T.copy(),
            "confidence": self._confidence[:n].copy(),
            "age": self._age[:n].copy(),
        }

    def set_state(self, templates: np.ndarray, confidence: np.ndarray, age: np.ndarray) -> None:
        """Replace every committed node, checking shapes and ranges first."""
        templates = np.asarray(templates)
        confidence = np.asarray(confidence)
        age = np.asarray(age)
        if templates.ndim != 2 or templates.shape[1] != self.input_size:
            raise ValueError(
                f"templates must have shape (n, {self.input_size}), got {templates.shape}"
            )
        n = templates.shape[0]
        if confidence.shape != (n,) or age.shape != (n,):
            raise ValueError(
                f"confidence and age must have shape ({n},), got {confidence.shape} and {age.shape}"
            )
        if not np.issubdtype(templates.dtype, np.floating) or not np.issubdtype(
            age.dtype, np.integer
        ):
            raise ValueError(
                f"templates must be floats and age integers, got {templates.dtype} and {age.dtype}"
            )
        if n and (
            not np.all(np.isfinite(templates)) or templates.min() < 0.0 or templates.max() > 1.0
        ):
            raise ValueError("templates must be finite values in [0, 1]")
        if n and (not np.all(np.isfinite(confidence)) or confidence.min() < 0 or age.min() < 0):
            raise ValueError("confidence must be finite and non-negative, age non-negative")
        if n and age.max() > np.iinfo(self._age.dtype).max:  # would wrap round to a negative age
            raise ValueError(f"age must fit in {self._age.dtype}, got {age.max()}")
        self._allocate(max(self.capacity, n))
        self._n = n
        self._views.clear()
        self._weights[:, :n] = templates.T
        self._confidence[:n] = confidence
        self._age[:n] = age
        self._weight_norms[:, :n] = self._field_sums(self._weights[:, :n]).T
        self.revision += 1

    def __repr__(self) -> str:
        return (
            f"FusionART(field_sizes={self.field_sizes}, n_nodes={self._n}, "
            f"learning_rule={self.learning_rule!r})"
        )
