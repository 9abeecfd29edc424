"""What the work between two replayed steps does to the compiled step: the caches it leaves.

Run from the repository root::

    python benchmarks/bench_replay_cache.py
    python benchmarks/bench_replay_cache.py --n 1000 --reps 300

The compiled ``fl-falcon-polarizedq`` step at N nodes, replayed as ``bench_agent.py`` replays it
(the same workload, agents, floor pass, untimed DCA check and restore; ``AgentBench``), with
something different run before every step:

* **nothing**: the compiled build replayed alone;
* **0.5 ms of pure Python**: a loop of integer arithmetic that touches no arrays (it evicts the
  code the step runs, the branch history and little data);
* **a 4 MB numpy sweep**: ``big.sum()`` over a 4 MB array (it evicts the step's data from the
  core's caches, and little code);
* **the other builds, every step**: the ``search`` and ``numpy`` builds' steps, taking turns
  with the compiled one every step (``bench_agent.py --block 1``);
* **the other builds, every 16 steps**: the same in blocks of 16 (``bench_agent.py``'s default).

Each case is a fresh set of agents on the same transitions; the median and minimum over
``--reps`` steps (after 20 warm-ups) are printed, and the ratio to the first case. The cases
run in turn ``--rounds`` times (default 2), so each sees the machine at more than one moment.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import bench_agent
from _common import fmt_us, print_end


def busy_python() -> int:
    """About 0.5 ms of integer arithmetic in the interpreter, touching no arrays."""
    total = 0
    for i in range(12_000):
        total += i * i
    return total


def case_steps(workload, n: int, reps: int, before, kernels, block: int) -> list[float]:
    """The compiled build's step times, ``before()`` run before each compiled step."""
    benches = {k: bench_agent.AgentBench(workload, n, k, 0) for k in kernels}
    compiled = benches["compiled"]
    step = compiled.step

    def step_after(t):
        before()
        return step(t)

    compiled.step = step_after
    return bench_agent.time_ours(benches, reps, block)["compiled"].steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=300, help="committed nodes (default 300)")
    parser.add_argument("--reps", type=int, default=200, help="timed steps per case")
    parser.add_argument("--rounds", type=int, default=2, help="times every case is run")
    args = parser.parse_args(argv)
    began = time.perf_counter()
    workload = bench_agent.collect(args.n, 0)
    bench_agent.warm_up_adaptive_state(workload, 300, 0)
    big = np.random.default_rng(0).random(4_000_000 // 8)
    nothing = (lambda: None, ["compiled"], 1)
    cases = {
        "nothing": nothing,
        "0.5 ms of pure Python": (busy_python, ["compiled"], 1),
        "a 4 MB numpy sweep": (big.sum, ["compiled"], 1),
        "the other builds, every step": (lambda: None, list(bench_agent.KERNELS), 1),
        "the other builds, every 16 steps": (lambda: None, list(bench_agent.KERNELS), 16),
    }
    results: dict[str, list[list[float]]] = {name: [] for name in cases}
    for _ in range(args.rounds):
        for name, (before, kernels, block) in cases.items():
            results[name].append(case_steps(workload, args.n, args.reps, before, kernels, block))
    print(
        f"# The compiled fl-falcon-polarizedq step replayed at N = {args.n} "
        f"(bench_agent.py's workload), with each case run before every step; µs, "
        f"{args.reps} steps a round"
    )
    print("| before every step | median, each round | min | median / nothing's |")
    print("|---|---:|---:|---:|")
    baseline = statistics.median(s for steps in results["nothing"] for s in steps)
    for name, rounds in results.items():
        medians = ", ".join(fmt_us(statistics.median(steps)) for steps in rounds)
        everything = [s for steps in rounds for s in steps]
        print(
            f"| {name} | {medians} | {fmt_us(min(everything))} | "
            f"{statistics.median(everything) / baseline:.2f}x |"
        )
    print_end(began)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
