"""Time one Fusion ART resonance search plus learning, flfalcon against artlib 0.1.12.

Run from the repository root::

    python benchmarks/bench_art.py                      # N = 100, 1,000, 10,000
    python benchmarks/bench_art.py --sizes 100,1000 --reps 100
    python benchmarks/bench_art.py --skip-artlib        # flfalcon only

artlib is an optional dependency: ``pip install ".[bench]"`` installs ``artlib==0.1.12``.

What is timed
-------------
One call that searches for a resonating node and then learns: ``FusionART.learn`` here and
``artlib.FusionART.step_fit`` there (``partial_fit`` is only a loop over ``step_fit`` plus an
input check; see "artlib set-up"). Both networks hold the same N committed nodes, get the same
25-value input and use the same parameters: field sizes (18, 5, 2) for state, action and reward,
α = 0.1, β = 1.0 and γ = 1/3 in every field, vigilances ρ = (0.95, 1.0, 0.5) and a
match-tracking step ψ = ε = 0.001.

The workload (seeded, built once per N, outside every timed region)
------------------------------------------------------------------
* Node j: state = complement coding of 9 values drawn from U[0.25, 0.75] (18 values, |x| = 9);
  action = one-hot over the first 4 of the 5 actions (|x| = 1); reward = (q, 1 - q) with q drawn
  from U([0, 0.45) ∪ [0.55, 1)) (|x| = 1). Templates are w_j = x_j.
* Resonating input: an exact copy of node N // 2. That node has the largest choice value (every
  node has |w| = 9, 1, 1, and only this one overlaps the input fully), matches 1.0 in every field
  and resonates at once. With β = 1 the template update w ← x ∧ w leaves it unchanged, so the
  network is the same in every repetition.
* Novel input: state all 0.5 (the centre of the state space), action 4 (which no node has),
  reward (0.5, 0.5). Every node scores at least the uncommitted node's choice (state overlap
  ≥ 9 − 2.25, reward overlap ≥ 0.5), so every node is a candidate, and every node fails the
  action field (m = 0 < 1.0), so all N are tried and fail and a new node is committed. Each
  repetition therefore ends with N + 1 nodes; the network is put back to its N nodes after the
  call, outside the timed region (flfalcon: ``set_state`` of the saved arrays, then one
  read-only ``search`` so the freshly allocated arrays are paged in, as they would be in a
  running agent; artlib: pop the new category from each channel's weight list).

The script checks all of this before it prints a number: for each N and input it compares
artlib's choice T_j and per-field match m_j^k with ours for every node (they agree to 1e-9), that
every node is a candidate (T_j ≥ T_uncommitted) and fails the action field in the novel case,
that both libraries return the expected node, and it counts the nodes artlib's search visits
(an instrumented warm-up call, outside the timing). Where that call is too slow to afford
(artlib, novel input, N = 10,000) it checks instead that artlib cannot stop early: its search
stops before the end only when a channel that passed has m + ε > 1, and no node has
m > 1 − ε in the state or reward field.

artlib set-up and what differs
------------------------------
* ``artlib.FusionART`` with one ``FuzzyART(rho, alpha=0.1, beta=1.0)`` per field,
  ``gamma_values = [1/3] * 3``, ``channel_dims = [18, 5, 2]``. Its choice
  Σ_k γ^k |x^k ∧ w^k| / (α + |w^k|) is ours; its match |x^k ∧ w^k| / ``dim_original`` equals
  ours, |x^k ∧ w^k| / |x^k|, when ``dim_original`` = |x^k|. For the complement-coded state and
  reward fields that is artlib's own value d/2 (9 and 1). The one-hot action field is not
  complement coded (5 values, |x| = 1), which FuzzyART's input check rejects, so the script sets
  that module's ``dim_original`` to 1 and calls ``step_fit`` directly, bypassing the check. The
  inputs are handed over already prepared (``prepare_data`` would normalise and complement-code
  raw data): no data preparation is timed on either side.
* The N categories are preloaded by assigning artlib's ``FusionART.W`` (which sets each channel
  module's weight list), with each module's ``weight_sample_counter_`` and ``dim_``. Building
  them with ``partial_fit`` would cost O(N^3) in total (below).
* Match tracking differs in kind: ours raises the state vigilance only, artlib's MT+ raises the
  vigilance of every channel that passed. In this workload both searches visit the same nodes
  in the same order (descending choice, ties by index) and end the same way, as checked above.
* Our ``learn`` validates its inputs on every call; ``step_fit`` does not. The flfalcon times
  include that check.
* artlib's novel-input step is quadratic in N: ``FusionART.W`` is a property that rebuilds the
  list of all N composite weights, and ``step_fit`` reads ``self.W[c]`` once per node it tries.
  One call at N = 10,000 takes about a minute, so that case is timed once, without a warm-up
  (numba is compiled on a small network first). A case whose single call is predicted (from
  the previous N: quadratic for the novel input, linear for the resonating one) to take more
  than twice ``--artlib-budget`` is skipped.

Timing
------
``time.perf_counter`` around each single call, garbage collection off during the call (as
``timeit`` does), warm-up calls first, the median over the repetitions reported in µs. flfalcon:
``--reps`` repetitions (default 200) after 20 warm-up calls. artlib: up to ``--artlib-reps``
(default 5), after one counted warm-up call; another call is made only while the calls so far
plus one more fit in ``--artlib-budget`` seconds (default 60), so a slow case may get one call.

Targets (from the issue): at least 100× artlib for the novel-input step at N = 1,000, and our
cost grows linearly: N = 10,000 costs at most 15× N = 1,000, for both inputs. The script always
exits 0; it is a report.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from _common import fmt_us, load_average, parse_sizes
from flfalcon.art import MATCH_TRACKING_STEP, FusionART

FIELD_SIZES = (18, 5, 2)
VIGILANCES = (0.95, 1.0, 0.5)
ALPHA = 0.1
BETA = 1.0
GAMMA = 1.0 / 3.0
EPSILON = MATCH_TRACKING_STEP  # ψ here, ε (MT+) in artlib
STATE_VALUES = 9  # raw state values; complement coded to 18
USED_ACTIONS = 4  # nodes use actions 0..3
NOVEL_ACTION = 4  # the novel input uses the action no node has
INPUT_NORMS = (float(STATE_VALUES), 1.0, 1.0)  # |x^k| of every input in this workload
OUR_WARMUP = 20
CASES = ("resonant", "novel")
ARTLIB_VERSION = "0.1.12"


# ---------------------------------------------------------------------------- workload


@dataclass
class Workload:
    states: np.ndarray  # (N, 18)
    actions: np.ndarray  # (N, 5)
    rewards: np.ndarray  # (N, 2)
    resonant_node: int
    inputs: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.states.shape[0]

    def vector(self, case: str) -> np.ndarray:
        return np.concatenate(self.inputs[case])

    def expected_node(self, case: str) -> int:
        return self.resonant_node if case == "resonant" else self.n


def make_workload(n: int, rng: np.random.Generator) -> Workload:
    raw = rng.uniform(0.25, 0.75, (n, STATE_VALUES))
    # Keep every node's state match with the novel input below 1 - ε (artlib's early stop).
    while True:
        close = np.abs(raw - 0.5).sum(axis=1) < 2.0 * STATE_VALUES * EPSILON
        if not close.any():
            break
        raw[close] = rng.uniform(0.25, 0.75, (int(close.sum()), STATE_VALUES))
    states = np.hstack([raw, 1.0 - raw])
    actions = np.eye(FIELD_SIZES[1])[rng.integers(0, USED_ACTIONS, n)]
    q = rng.uniform(0.0, 0.9, n)
    q = np.where(q < 0.45, q, q + 0.1)  # U([0, 0.45) ∪ [0.55, 1))
    rewards = np.column_stack([q, 1.0 - q])
    j = n // 2
    workload = Workload(states, actions, rewards, resonant_node=j)
    workload.inputs["resonant"] = (states[j].copy(), actions[j].copy(), rewards[j].copy())
    workload.inputs["novel"] = (
        np.full(FIELD_SIZES[0], 0.5),
        np.eye(FIELD_SIZES[1])[NOVEL_ACTION],
        np.array([0.5, 0.5]),
    )
    return workload


# ---------------------------------------------------------------------------- flfalcon


def build_ours(workload: Workload) -> FusionART:
    net = FusionART(FIELD_SIZES, choice_parameters=ALPHA, learning_rates=BETA, contributions=GAMMA)
    for s, a, r in zip(workload.states, workload.actions, workload.rewards, strict=True):
        net.commit([s, a, r])
    return net


def check_ours(net: FusionART, workload: Workload) -> list[str]:
    """Check the workload does what the docstring says, on our side (outside any timing)."""
    n = workload.n
    notes = []
    resonant = workload.inputs["resonant"]
    choice = net.choice(resonant)
    top = np.flatnonzero(choice == choice.max())
    if top.tolist() != [workload.resonant_node]:
        raise AssertionError(f"resonating input: top choice nodes {top[:5]}, expected one node")
    novel = workload.inputs["novel"]
    choice = net.choice(novel)
    uncommitted = net.uncommitted_choice(novel)
    match = net.match(novel)
    candidates = int(np.count_nonzero(choice >= uncommitted))
    failing = int(np.count_nonzero(match[:, 1] < VIGILANCES[1]))
    if candidates != n or failing != n:
        raise AssertionError(f"novel input: {candidates} candidates, {failing} fail the action")
    notes.append(
        f"novel: all {n} nodes are candidates (min T_j {choice.min():.4f} >= T_uncommitted "
        f"{uncommitted:.4f}) and all fail the action field: Algorithm 1 tries and resets all {n}"
    )
    return notes


def time_ours(net: FusionART, workload: Workload, case: str, reps: int) -> list[float]:
    inputs = workload.inputs[case]
    expected = workload.expected_node(case)
    saved = net.get_state() if case == "novel" else None
    times = []
    for i in range(OUR_WARMUP + reps):
        gc.disable()
        start = time.perf_counter()
        result = net.learn(inputs, VIGILANCES)
        stop = time.perf_counter()
        gc.enable()
        if saved is not None:
            net.set_state(**saved)
            # set_state allocates fresh arrays; a read-only search touches them, as the
            # previous step would have in a running agent, so no timed call pays page faults.
            net.search(inputs, VIGILANCES)
        if result.node != expected or result.new_node != (case == "novel"):
            raise AssertionError(f"flfalcon {case}: got {result}, expected node {expected}")
        if i >= OUR_WARMUP:
            times.append(stop - start)
    if net.n_nodes != workload.n:
        raise AssertionError("flfalcon network was not restored to N nodes")
    return times


# ---------------------------------------------------------------------------- artlib


def import_artlib():
    try:
        import artlib
        from artlib import FusionART as ArtlibFusionART
        from artlib import FuzzyART
    except ImportError as error:
        return None, f"artlib is not installed ({error}); install it with pip install '.[bench]'"
    return (artlib, ArtlibFusionART, FuzzyART), None


def build_artlib(modules, workload: Workload):
    _, artlib_fusion_art, fuzzy_art = modules
    channels = [fuzzy_art(rho=float(rho), alpha=ALPHA, beta=BETA) for rho in VIGILANCES]
    net = artlib_fusion_art(
        channels, gamma_values=[GAMMA] * len(FIELD_SIZES), channel_dims=list(FIELD_SIZES)
    )
    net.W = [
        [s.copy(), a.copy(), r.copy()]
        for s, a, r in zip(workload.states, workload.actions, workload.rewards, strict=True)
    ]
    for channel, size, input_norm in zip(channels, FIELD_SIZES, INPUT_NORMS, strict=True):
        channel.weight_sample_counter_ = [1] * workload.n
        channel.dim_ = size
        channel.dim_original = input_norm  # match = |x ∧ w| / |x|, as ours
    return net


def restore_artlib(net, n: int) -> None:
    for channel in net.modules:
        del channel.W[n:]
        del channel.weight_sample_counter_[n:]


def check_equivalence(art, net: FusionART, workload: Workload, case: str) -> None:
    """artlib's T_j and m_j^k agree with ours for every node (outside any timing)."""
    x = workload.vector(case)
    weights = art.W
    t_art = np.array([art.category_choice(x, w, art.params)[0] for w in weights])
    bounds = np.concatenate(([0], np.cumsum(FIELD_SIZES)))
    m_art = np.array(
        [
            [
                channel.match_criterion(x[bounds[k] : bounds[k + 1]], w[k], channel.params)[0]
                for k, channel in enumerate(art.modules)
            ]
            for w in weights
        ]
    )
    inputs = workload.inputs[case]
    np.testing.assert_allclose(t_art, net.choice(inputs), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m_art, net.match(inputs), rtol=1e-9, atol=1e-12)


def artlib_call(art, x: np.ndarray):
    gc.disable()
    start = time.perf_counter()
    label = art.step_fit(x, match_tracking="MT+", epsilon=EPSILON)
    stop = time.perf_counter()
    gc.enable()
    return label, stop - start


def counted_artlib_call(art, x: np.ndarray):
    """One step_fit that counts the nodes the search tries (for checking, not for timing)."""
    count = 0
    original = art.match_criterion_bin

    def counting(*args, **kwargs):
        nonlocal count
        count += 1
        return original(*args, **kwargs)

    art.match_criterion_bin = counting
    try:
        label, seconds = artlib_call(art, x)
    finally:
        del art.match_criterion_bin
    return label, seconds, count


def artlib_cannot_stop_early(net: FusionART, workload: Workload) -> bool:
    """MT+ ends a search early only if a passing channel has m + ε > 1."""
    match = net.match(workload.inputs["novel"])
    return bool(np.all(match[:, [0, 2]] + EPSILON <= 1.0) and np.all(match[:, 1] < 1.0))


def time_artlib(art, net, workload, case, max_reps, budget, predicted):
    """Return (times, note); times is None when the case is skipped."""
    n = workload.n
    x = workload.vector(case)
    expected = workload.expected_node(case)
    if predicted is not None and predicted > 2 * budget:
        return (
            None,
            f"skipped (predicted ~{predicted:.0f} s per call > 2 x --artlib-budget {budget:g} s)",
        )

    def finish(label):
        if case == "novel":
            restore_artlib(art, n)
        if label != expected:
            raise AssertionError(f"artlib {case}: got node {label}, expected {expected}")

    expected_tried = n if case == "novel" else 1
    times = []
    if predicted is None or predicted < budget / 4:
        label, _, tried = counted_artlib_call(art, x)
        finish(label)
        if tried != expected_tried:
            raise AssertionError(f"artlib {case}: tried {tried} nodes, expected {expected_tried}")
        note = f"{case}: artlib tried {tried} node(s) (counted on the warm-up call)"
    else:
        if case == "novel" and not artlib_cannot_stop_early(net, workload):
            raise AssertionError("artlib novel: a node could stop the search early")
        note = (
            f"{case}: no warm-up (predicted ~{predicted:.0f} s per call); artlib cannot stop "
            f"early (every node has state and reward m <= 1 - eps), so it tries all {n}"
        )
    while len(times) < max(1, max_reps):
        label, seconds = artlib_call(art, x)
        finish(label)
        times.append(seconds)
        if sum(times) + seconds > budget:
            break
    if art.n_clusters != n:
        raise AssertionError("artlib network was not restored to N nodes")
    return times, note


def warm_up_artlib(modules) -> None:
    """Compile artlib's numba kernels on a tiny network so no timed call pays for it."""
    workload = make_workload(8, np.random.default_rng(12345))
    art = build_artlib(modules, workload)
    for case in CASES:
        artlib_call(art, workload.vector(case))
        if case == "novel":
            restore_artlib(art, workload.n)


# ---------------------------------------------------------------------------- report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sizes",
        type=parse_sizes,
        default=[100, 1000, 10000],
        help="committed-node counts N, comma separated (default 100,1000,10000)",
    )
    parser.add_argument(
        "--reps",
        type=int,
        default=200,
        help="timed flfalcon calls per case (default 200, after 20 warm-ups)",
    )
    parser.add_argument(
        "--artlib-reps", type=int, default=5, help="timed artlib calls per case at most (default 5)"
    )
    parser.add_argument(
        "--artlib-budget",
        type=float,
        default=60.0,
        help="seconds of timed artlib calls per case; at least one call is made, and a case "
        "predicted to need more than twice this for one call is skipped (default 60)",
    )
    parser.add_argument("--skip-artlib", action="store_true", help="time flfalcon only")
    parser.add_argument("--seed", type=int, default=0, help="workload seed (default 0)")
    args = parser.parse_args(argv)
    began = time.perf_counter()

    modules, artlib_missing = (None, "--skip-artlib") if args.skip_artlib else import_artlib()
    print("# Fusion ART: one resonance search + learning, flfalcon vs artlib")
    print(
        f"python {platform.python_version()} ({platform.python_implementation()}), "
        f"numpy {np.__version__}",
        end="",
    )
    if modules is not None:
        artlib_version = getattr(modules[0], "__version__", "unknown")
        try:
            import numba

            print(f", artlib {artlib_version}, numba {numba.__version__}")
        except ImportError:
            print(f", artlib {artlib_version}")
        if artlib_version != ARTLIB_VERSION:
            print(f"warning: the targets refer to artlib {ARTLIB_VERSION}, not {artlib_version}")
    else:
        print()
        print(f"artlib: not timed: {artlib_missing}")
    load = load_average()
    print(
        f"machine: {platform.platform()}, {platform.machine()}, {os.cpu_count()} CPUs"
        + (f", load average {load}" if load else "")
    )
    print(
        f"fields {FIELD_SIZES}, rho {VIGILANCES}, alpha {ALPHA}, beta {BETA}, "
        f"gamma 1/3, psi = eps {EPSILON}; flfalcon {args.reps} reps after {OUR_WARMUP} "
        f"warm-ups; artlib up to {args.artlib_reps} reps, budget {args.artlib_budget:g} s per "
        f"case; median per call"
    )
    print()

    if modules is not None:
        warm_up_artlib(modules)

    rng = np.random.default_rng(args.seed)
    ours: dict[tuple[int, str], float] = {}
    ours_min: dict[tuple[int, str], float] = {}
    theirs: dict[tuple[int, str], float | None] = {}
    reps_used: dict[tuple[int, str], str] = {}
    notes: list[str] = []
    skipped: dict[tuple[int, str], str] = {}
    last_artlib: dict[str, tuple[int, float]] = {}
    for n in args.sizes:
        workload = make_workload(n, rng)
        net = build_ours(workload)
        notes += [f"N={n} {note}" for note in check_ours(net, workload)]
        art = build_artlib(modules, workload) if modules is not None else None
        if art is not None:
            for case in CASES:
                check_equivalence(art, net, workload, case)
            notes.append(f"N={n} artlib T_j and m_j^k equal ours for every node, both inputs")
        for case in CASES:
            our_times = time_ours(net, workload, case, args.reps)
            ours[n, case], ours_min[n, case] = statistics.median(our_times), min(our_times)
            artlib_reps = "-"
            if art is None:
                theirs[n, case] = None
            else:
                predicted = None
                if case in last_artlib:
                    n0, t0 = last_artlib[case]
                    predicted = t0 * (n / n0) ** (2 if case == "novel" else 1)
                times, note = time_artlib(
                    art, net, workload, case, args.artlib_reps, args.artlib_budget, predicted
                )
                if times is None:
                    theirs[n, case] = None
                    skipped[n, case] = note
                else:
                    theirs[n, case] = statistics.median(times)
                    last_artlib[case] = (n, theirs[n, case])
                    artlib_reps = str(len(times))
                    notes.append(f"N={n} {note}")
            reps_used[n, case] = f"{args.reps}/{artlib_reps}"

    print(
        "| N | case | flfalcon µs | artlib µs | ratio (artlib/flfalcon) | flfalcon min µs "
        "| reps (ours/artlib) |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        for case in CASES:
            t_ours, t_art = ours[n, case], theirs[n, case]
            if t_art is not None:
                art_text, ratio = fmt_us(t_art), f"{t_art / t_ours:,.0f}×"
            else:
                art_text, ratio = skipped.get((n, case), "not timed"), "-"
            print(
                f"| {n:,} | {case} | {fmt_us(t_ours)} | {art_text} | {ratio} | "
                f"{fmt_us(ours_min[n, case])} | "
                f"{reps_used[n, case]} |"
            )
    print()

    print("Targets:")
    novel_1k = theirs.get((1000, "novel"))
    if (1000, "novel") not in ours:
        print("  >= 100x artlib, novel input, N = 1,000: n/a (N = 1000 not in --sizes)")
    elif novel_1k is None:
        print("  >= 100x artlib, novel input, N = 1,000: n/a (artlib not timed)")
    else:
        ratio = novel_1k / ours[1000, "novel"]
        print(
            f"  >= 100x artlib, novel input, N = 1,000: {ratio:,.0f}x "
            f"{'PASS' if ratio >= 100 else 'FAIL'}"
        )
    for case in CASES:
        if (1000, case) in ours and (10000, case) in ours:
            growth = ours[10000, case] / ours[1000, case]
            print(
                f"  flfalcon N = 10,000 / N = 1,000 <= 15x, {case}: {growth:.1f}x "
                f"{'PASS' if growth <= 15 else 'FAIL'}"
            )
        else:
            print(f"  flfalcon N = 10,000 / N = 1,000 <= 15x, {case}: n/a (needs both sizes)")
    print()
    print("Checks (outside the timed regions):")
    for note in notes:
        print(f"  {note}")
    print(f"\ntotal run time {time.perf_counter() - began:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
