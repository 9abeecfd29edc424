"""What Gymnasium's wrappers cost a training run: the wrapped env against the unwrapped one.

Run from the repository root::

    python benchmarks/bench_runner_loop.py                 # 5 rounds of 300 minefield trials
    python benchmarks/bench_runner_loop.py --rounds 3 --trials 500

Issue 17 asks whether the experiment runner should drive ``env.unwrapped`` instead of what
``gymnasium.make`` returns (``OrderEnforcing`` and ``PassiveEnvChecker`` around the minefield,
which has no ``TimeLimit``). Each round trains ``fl-falcon-polarizedq`` twice from the same seeds,
once through the wrappers and once on the unwrapped env, alternating which goes first, and
times each with the process's CPU clock. Both runs must give the same CSV (checked). The
first round includes numba's compile or cache load and is left out. Printed: the CPU seconds of
every round and the ratio of the medians, wrapped over unwrapped.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym

import flfalcon
from flfalcon.experiments.storage import csv_text


def one_run(unwrapped: bool, trials: int) -> tuple[float, str]:
    env = gym.make("flfalcon/Minefield-v0")
    target = env.unwrapped if unwrapped else env
    agent = flfalcon.make_agent("fl-falcon-polarizedq", target, seed=1)
    started = time.process_time()
    history = agent.learn(target, trials, seed=2)
    return time.process_time() - started, csv_text(list(history))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--trials", type=int, default=300)
    args = parser.parse_args()
    one_run(False, 2)  # compile or load the kernels outside the timed rounds
    times: dict[bool, list[float]] = {False: [], True: []}
    for r in range(args.rounds):
        order = (False, True) if r % 2 == 0 else (True, False)
        csvs = {}
        for unwrapped in order:
            seconds, csvs[unwrapped] = one_run(unwrapped, args.trials)
            times[unwrapped].append(seconds)
        if csvs[False] != csvs[True]:
            raise SystemExit("the wrapped and unwrapped runs differ")
    print(f"fl-falcon-polarizedq, minefield, {args.trials} trials, CPU seconds per run")
    for unwrapped, label in ((False, "wrapped (gymnasium.make)"), (True, "env.unwrapped")):
        print(f"  {label:26s} " + " ".join(f"{s:.3f}" for s in times[unwrapped]))
    ratio = statistics.median(times[False]) / statistics.median(times[True])
    print(f"wrapped / unwrapped, medians: {ratio:.3f}x (identical CSVs in every round)")


if __name__ == "__main__":
    main()
