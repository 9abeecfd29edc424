"""Pick each SB3 learner's setting from a sweep directory (docs/deep-rl.md).

    python docs/experiments/pick_sb3_settings.py results/sweep-minefield-sb3

Criterion [choice]: the mean success rate over *all* trials of the sweep, averaged over its runs
(the area under the learning curve), so a setting that learns sooner wins over one that only
ends a little higher. Ties are broken by the final windowed success rate. It prints one table
row per setting, the winner of each preset, and checks that the sweep's run seeds are disjoint
from those of the reported experiments (seed 2015, 20 runs).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from flfalcon.experiments.runner import experiment_of
from flfalcon.experiments.seeds import run_seeds
from flfalcon.experiments.storage import read_run_log
from flfalcon.experiments.summary import first_trial_reaching, load_runs, windowed_rate_at

REPORTED_SEED, REPORTED_RUNS = 2015, 20


def seeds_disjoint(seed: int, runs: int) -> bool:
    ours = {v for k in range(1, runs + 1) for v in vars(run_seeds(seed, k)).values()}
    reported = {
        v for k in range(1, REPORTED_RUNS + 1) for v in vars(run_seeds(REPORTED_SEED, k)).values()
    }
    return not (ours & reported)


def main(out: str) -> None:
    out_path = Path(out)
    exp = experiment_of(out_path)
    runs = load_runs(out_path, exp)
    # Each complete run's record (format 2: runs.jsonl; the manifest no longer lists runs).
    run_log = read_run_log(out_path)
    print(f"{exp.name}: {exp.runs} runs x {exp.trials} trials, seed {exp.seed}")
    disjoint = seeds_disjoint(exp.seed, exp.runs)
    print(f"run seeds disjoint from the reported ones (seed {REPORTED_SEED}): {disjoint}")
    if not disjoint:
        raise SystemExit("the sweep shares run seeds with the reported experiments")
    print()
    print("| setting | runs | mean success, all trials (%) | final window (%) | first to 90 % |")
    print("|---|---:|---:|---:|---:|")
    best: dict[str, tuple[float, float, str]] = {}
    for s in exp.systems:
        data = runs[s.label]
        if not data:
            print(f"| {s.label} | 0 | - | - | - |")
            continue
        auc = float(np.mean([d["success"].mean() for d in data]))
        final = float(
            np.mean([windowed_rate_at(d["success"], exp.trials, exp.window) for d in data])
        )
        firsts = [first_trial_reaching(d["success"], 0.9, exp.window) for d in data]
        reached = [f for f in firsts if f is not None]
        first = f"{np.mean(reached):.0f} ({len(reached)}/{len(data)})" if reached else "never"
        cpu = [
            record.get("cpu_seconds")
            for (label, _), record in run_log.items()
            if label == s.label and record.get("cpu_seconds") is not None
        ]
        cpu_text = f", {np.mean(cpu):.0f} s CPU/run" if cpu else ""
        print(
            f"| {s.label} | {len(data)} | {100 * auc:.1f} | {100 * final:.1f} | {first}{cpu_text} |"
        )
        key = (auc, final, s.label)
        if s.preset not in best or key > best[s.preset]:
            best[s.preset] = key
    print()
    for preset, (auc, final, label) in best.items():
        overrides = exp.system(label).overrides
        print(f"best {preset}: {label} (mean {100 * auc:.1f} %, final {100 * final:.1f} %)")
        print(f"    overrides = {json.dumps(overrides)}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python docs/experiments/pick_sb3_settings.py SWEEP_DIR")
    main(sys.argv[1])
