"""A compiled resonance search, for when numpy's per-call overhead dominates.

At the node counts FALCON reaches (hundreds to a few thousand), one search is some forty small
numpy calls and their fixed cost outweighs the arithmetic (``benchmarks/bench_art.py``). This
module does the same search in one compiled pass with numba. It computes exactly what
:meth:`FusionART.search_batch`'s numpy path computes, operation for operation (the same order of
additions, products and divisions, no fast-math), so the two give identical results; the tests
check that on thousands of random networks.

numba is optional: without it, or with ``FLFALCON_KERNELS=numpy`` in the environment, the engine
uses the numpy path.
"""

from __future__ import annotations

import os

import numpy as np

try:  # pragma: no cover - exercised by whichever environment runs the tests
    if os.environ.get("FLFALCON_KERNELS", "").lower() == "numpy":
        raise ImportError("numpy kernels requested")
    from numba import njit
    from numba.extending import register_jitable
except ImportError:  # pragma: no cover
    njit = register_jitable = None

AVAILABLE = njit is not None

#: The plain-Python functions :func:`jitable` has made callable from compiled code, in order.
JITABLE_FUNCTIONS: list = []


def jitable(function):
    """Let compiled kernels call ``function`` while Python keeps calling it as it is.

    The value rules and template equations are written once, as plain-Python scalar code; this
    registers that same function object with numba (``register_jitable``), so a kernel that calls
    it compiles the very same definition. Without numba it is returned untouched.
    """
    JITABLE_FUNCTIONS.append(function)
    if register_jitable is not None:
        register_jitable(function)
    return function


def jitable_digest() -> str:
    """A digest of every :func:`jitable` function's code.

    numba's cache checks only the file of the kernel it caches, not the functions the kernel
    calls from other modules; a kernel that closes over this digest is recompiled whenever one
    of those functions changes.
    """
    import hashlib

    digest = hashlib.sha256()
    for function in JITABLE_FUNCTIONS:
        code = function.__code__
        digest.update(function.__qualname__.encode())
        digest.update(code.co_code)
        digest.update(repr(code.co_consts).encode())
        digest.update(repr(code.co_names).encode())
    return digest.hexdigest()


def compile_kernel(function):
    """``function`` compiled with numba, cached on disk, without fast-math (bit-exact).

    Every kernel of the package is compiled through here, so where and whether the compiled
    code is cached is decided in this one place.
    """
    # A read-only install used by someone whose home is not writable (a container's usual
    # set-up) gives numba no place to cache, and ``cache=True`` then raises RuntimeError ("no
    # locator available") at import: compile without the cache instead, once per process.
    # error_model="numpy": a float division is not checked for a zero divisor. No kernel
    # divides by zero (every divisor is α + |w| with α > 0, a norm tested > 0, or a constant),
    # so results are unchanged, bit for bit; without the per-element check the search's
    # division loops vectorize (a fifth off a search replayed from a pursuit run; see
    # docs/benchmarks.md).
    options = {"nogil": True, "error_model": "numpy"}
    try:
        return njit(cache=True, **options)(function)
    except RuntimeError:
        return njit(cache=False, **options)(function)


# The kernels allocate through these few functions. numba compiles its own implementation of
# np.empty (and of np.zeros, np.full, np.ones, np.array) afresh for nearly every compiled
# function that calls it, about a tenth of a second each at the first compile; through them it
# compiles one per kind of array, once (docs/benchmarks.md).


@jitable
def floats(size):
    """An uninitialized float64 array of ``size`` elements."""
    return np.empty(size)


@jitable
def integers(size):
    """An uninitialized int64 array of ``size`` elements."""
    return np.empty(size, dtype=np.int64)


@jitable
def flags(size):
    """An uninitialized bool array of ``size`` elements."""
    return np.empty(size, dtype=np.bool_)


@jitable
def _three(out, a, b, c):
    """``out`` (three elements) set to [a, b, c]: one entry per field, without a list."""
    out[0] = a
    out[1] = b
    out[2] = c
    return out


@jitable
def floats3(a, b, c):
    """The float64 array [a, b, c]."""
    return _three(floats(3), a, b, c)


@jitable
def integers3(a, b, c):
    """The int64 array [a, b, c]."""
    return _three(integers(3), a, b, c)


@jitable
def flags3(a, b, c):
    """The bool array [a, b, c]."""
    return _three(flags(3), a, b, c)


@jitable
def field_stack(rows, n):
    """An uninitialized (3, rows, n) float64 array: a search's overlaps, field by row by node."""
    return np.empty((3, rows, n))


# After this many failed jumps a search sorts the rest of its candidates.
_MAX_JUMPS = 8


def _search_rows(
    overlaps,  # (K, B, n): |x^k ∧ w_j^k| of row b, field k, node j
    template_norms,  # (K, capacity >= n): |w_j^k|, read for j < n only
    input_norms,  # (K,)
    vigilances,  # (K,)
    in_choice,  # (K,) bool: the field takes part in the choice
    choice_parameters,  # (K,)
    contributions,  # (K,)
    field_sizes,  # (K,) floats: |w^k| of the uncommitted node's all-ones templates
    step,  # ψ >= 0 (overlaps, norms and the parameters are >= 0 too: see the jumps)
    allow_perfect_mismatch,
    state_shared,  # every row has row 0's state overlap (the other rows' copies are unread)
):
    """Each row's node (-1: none), its raised state vigilance, whether it stopped on a perfect
    mismatch, and whether no node could resonate even at the row's own vigilance (then the
    row's -1 owes nothing to match tracking)."""
    n_fields, rows, n = overlaps.shape
    # The uncommitted node's choice: |x^k ∧ 1| = |x^k| and |1| = d_k, summed as for any node.
    uncommitted_choice = 0.0
    for k in range(n_fields):
        if in_choice[k]:
            uncommitted_choice = uncommitted_choice + contributions[k] * input_norms[k] / (
                choice_parameters[k] + field_sizes[k]
            )
    # Every row writes its entry of the outputs. (Uninitialized arrays throughout: np.full and
    # np.zeros each cost a tenth of a second of first compile.)
    nodes = integers(rows)
    vigilance_out = floats(rows)
    mismatch_out = flags(rows)
    none_could_out = flags(rows)
    choice = floats(n)
    state_term = floats(n)
    state_match = floats(n)
    passes = flags(n)
    untried = flags(n)
    candidate = flags(n)
    tracked = floats(n)  # min(m_j + ψ, 1): the state vigilance node j raises when it fails
    choice_bits = choice.view(np.int64)
    tracked_bits = tracked.view(np.int64)
    raised_value = integers(1)
    raised_float = raised_value.view(np.float64)
    for b in range(rows):
        # Choice, match and the static vigilance checks, field by field: each loop runs over
        # contiguous rows and vectorizes; every node still adds its fields in field order
        # (0.0 + the state term is the state term). Rows that share the state field reuse
        # its choice term and match.
        if b == 0 or not state_shared:
            if in_choice[0]:
                gamma = contributions[0]
                alpha = choice_parameters[0]
                for j in range(n):
                    state_term[j] = 0.0 + gamma * overlaps[0, b, j] / (alpha + template_norms[0, j])
            else:
                for j in range(n):
                    state_term[j] = 0.0
            norm0 = input_norms[0]
            if norm0 > 0.0:
                for j in range(n):
                    state_match[j] = overlaps[0, b, j] / norm0
            else:
                state_match[:] = 1.0
            for j in range(n):
                tracked[j] = min(state_match[j] + step, 1.0)
        # The other choice fields' terms, added in field order; the first addition reads the
        # state term itself. (Copying it first with choice[:] = state_term cost 1.7 s of
        # compile and was slower.)
        copied = False
        for k in range(1, n_fields):
            if in_choice[k]:
                gamma = contributions[k]
                alpha = choice_parameters[k]
                source = choice if copied else state_term
                for j in range(n):
                    choice[j] = source[j] + gamma * overlaps[k, b, j] / (
                        alpha + template_norms[k, j]
                    )
                copied = True
        if not copied:
            for j in range(n):
                choice[j] = state_term[j]
        for j in range(n):
            untried[j] = choice[j] >= uncommitted_choice
        passes[:] = True
        for k in range(1, n_fields):
            rho = vigilances[k]
            norm = input_norms[k]
            if rho > 0.0 and norm == 1.0:
                # x / 1.0 is x, bit for bit, and a one-hot action's or R = (1, 0)'s norm is 1:
                # no division (the 8-row Q(s', ·) lookup on Pursuit-Evasion, 17.7 -> 14.6 µs in
                # benchmarks/bench_search_rows.py).
                for j in range(n):
                    passes[j] = passes[j] & (overlaps[k, b, j] >= rho)
            elif rho > 0.0 and norm > 0.0:
                for j in range(n):
                    passes[j] = passes[j] & (overlaps[k, b, j] / norm >= rho)
            elif rho > 1.0:
                passes[:] = False
        vigilance = vigilances[0]
        node = -1
        mismatch = False
        done = False
        none_could = False
        # The jumps without branches on the data: a search's nodes pass and fail in no pattern a
        # branch predictor learns, so each loop selects instead of branching (a 5-row Q lookup
        # on real states in turn took half the time; benchmarks/bench_search_rows.py). Choice
        # values and tracked vigilances are >= 0 and never -0.0 (each is 0.0 + non-negative
        # terms), so their IEEE bit patterns, read as int64, order as the values do, equal
        # exactly where the values are equal, and a maximum over them is the maximum value.
        for jump in range(_MAX_JUMPS):
            # The best-scoring untried node that could still resonate (first index on ties).
            best_bits = -1
            for j in range(n):
                could = passes[j] & (state_match[j] >= vigilance)
                could = could | (allow_perfect_mismatch & (state_match[j] >= 1.0))
                candidate[j] = untried[j] & could
                best_bits = max(best_bits, choice_bits[j] if candidate[j] else -1)
            raised = -1
            if best_bits < 0:
                none_could = jump == 0
                for j in range(n):
                    raised = max(raised, tracked_bits[j] if untried[j] else -1)
                if raised >= 0:
                    raised_value[0] = raised
                    vigilance = max(vigilance, raised_float[0])
                done = True
                break
            target = 0
            while not (candidate[target] and choice_bits[target] == best_bits):
                target += 1
            # Every node in front of it fails and raises the state vigilance.
            for j in range(n):
                ahead = (choice_bits[j] > best_bits) | (
                    (choice_bits[j] == best_bits) & (j < target)
                )
                front = untried[j] & ahead
                raised = max(raised, tracked_bits[j] if front else -1)
                untried[j] = untried[j] & (not front)
            if raised >= 0:
                raised_value[0] = raised
                vigilance = max(vigilance, raised_float[0])
            resonant = passes[target] and state_match[target] >= vigilance
            if resonant or (allow_perfect_mismatch and state_match[target] >= 1.0):
                node = target
                mismatch = not resonant
                done = True
                break
            vigilance = max(vigilance, tracked[target])
            untried[target] = False
        if not done:
            # Many failed jumps: walk the rest in descending choice (stable on ties).
            for j in _descending(choice, untried):
                resonant = passes[j] and state_match[j] >= vigilance
                if resonant or (allow_perfect_mismatch and state_match[j] >= 1.0):
                    node = j
                    mismatch = not resonant
                    break
                vigilance = max(vigilance, tracked[j])
        nodes[b] = node
        vigilance_out[b] = vigilance
        mismatch_out[b] = mismatch
        none_could_out[b] = none_could
    return nodes, vigilance_out, mismatch_out, none_could_out


@jitable
def _descending(values, selected):
    """The indices where ``selected`` holds, by descending value, ties in index order.

    What ``np.argsort(-values[i], kind="mergesort")`` orders, by a bottom-up merge sort written
    out: numba's own argsort and flatnonzero added 1.5 s to the search's first compile.
    """
    m = 0
    for j in range(selected.size):
        m += selected[j]
    order = integers(m)
    k = 0
    for j in range(selected.size):
        if selected[j]:
            order[k] = j
            k += 1
    spare = integers(m)
    width = 1
    while width < m:
        for low in range(0, m, 2 * width):
            middle = min(low + width, m)
            high = min(low + 2 * width, m)
            i, j, k = low, middle, low
            while i < middle and j < high:
                if values[order[j]] > values[order[i]]:  # only a strictly larger one overtakes
                    spare[k] = order[j]
                    j += 1
                else:
                    spare[k] = order[i]
                    i += 1
                k += 1
            while i < middle:
                spare[k] = order[i]
                i += 1
                k += 1
            while j < high:
                spare[k] = order[j]
                j += 1
                k += 1
        order, spare = spare, order
        width *= 2
    return order


def _field_overlap(weights, start, stop, n, x):
    """|x ∧ w_j| of one field for nodes 0..n-1 of a feature-major array, summed in order."""
    out = floats(n)
    field_overlap_into(weights, start, stop, n, x, out)
    return out


@jitable
def field_overlap_into(weights, start, stop, n, x, out):
    """:func:`_field_overlap` written into ``out[:n]``: the one definition of that sum.

    Σ_i min(w_ij, x_i) in the order of i. The terms with x_i = 0 are 0 (templates lie in
    [0, 1]), and adding 0.0 to a non-negative sum leaves it unchanged, bit for bit, so they are
    skipped: a one-hot state of n values costs one row instead of n (Taxi: 1 of 500). The
    rows are walked outermost, so each is read contiguously.
    """
    for j in range(n):
        out[j] = 0.0
    for i in range(stop - start):
        value = x[i]
        if value != 0.0:
            row = start + i
            for j in range(n):
                out[j] += min(weights[row, j], value)


def _node_field_overlap(weights, start, stop, node, x):
    """|x ∧ w_J| of one field of one node, summed as :func:`field_overlap_into` sums it."""
    total = 0.0
    for i in range(stop - start):
        if x[i] != 0.0:
            total += min(weights[start + i, node], x[i])
    return total


def _keep_nodes(weights, weight_norms, confidence, age, moved, first):
    """Move node ``moved[i]`` to column ``first + i`` of every node array, in place.

    ``moved`` ascends and ``moved[i] >= first + i``, so each column is read before it is
    overwritten. What ``FusionART._keep`` does with numpy's fancy indexing, which copies every
    moved column twice (a gather, then the store), in one pass.
    """
    for row in range(weights.shape[0]):
        for i in range(moved.size):
            weights[row, first + i] = weights[row, moved[i]]
    for row in range(weight_norms.shape[0]):
        for i in range(moved.size):
            weight_norms[row, first + i] = weight_norms[row, moved[i]]
    for i in range(moved.size):
        confidence[first + i] = confidence[moved[i]]
        age[first + i] = age[moved[i]]


search_rows = compile_kernel(_search_rows) if AVAILABLE else None
keep_nodes = compile_kernel(_keep_nodes) if AVAILABLE else None
node_field_overlap = compile_kernel(_node_field_overlap) if AVAILABLE else None
field_overlap = compile_kernel(_field_overlap) if AVAILABLE else None
