"""Paired run-by-run differences of docs/deep-rl.md, from experiment directories alone.

    python docs/experiments/deep_rl_paired.py REFERENCE DIR [DIR ...]

With common random numbers, run k of every system has the same seeds, so two systems can be
compared run by run. For every system other than REFERENCE (a system label), on the runs both
have, prints: the mean and standard deviation of (its first trial to 90 % minus REFERENCE's),
over the runs where both reached 90 %; in how many of those it got there sooner, the same or
later; the same for the environment steps up to that trial; and the mean difference of the
final windowed success rate, with the number of runs it ended higher, equal and lower. The
directories are merged as by deep_rl_report.py; first trials count full windows only.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from deep_rl_report import merged  # noqa: E402

from flfalcon.experiments.summary import first_trial_reaching, windowed_rate_at  # noqa: E402


def _sd(values: list[float]) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else float("nan")


def _signs(values: list[float]) -> str:
    if not values:
        return "—"
    below = sum(v < 0 for v in values)
    same = sum(v == 0 for v in values)
    return f"{below} lower / {same} equal / {len(values) - below - same} higher"


def paired(exp, runs, reference: str, threshold: float = 0.90) -> str:
    ref = runs[reference]
    names = {s.label: s.name for s in exp.systems}
    lines = [
        f"{exp.name}: each system minus {names[reference]}, run by run "
        f"({exp.trials} trials, window {exp.window}, seed {exp.seed})",
        "",
        f"| System | runs | Δ trials to {threshold:.0%} (mean ± sd) | sooner / same / later | "
        f"Δ steps to {threshold:.0%} (mean ± sd) | fewer / same / more | "
        "Δ final success (points) | lower / equal / higher |",
        "|---|---:|---:|---|---:|---|---:|---|",
    ]
    for s in exp.systems:
        if s.label == reference:
            continue
        n = min(len(runs[s.label]), len(ref))
        d_trials, d_steps, d_final = [], [], []
        for a, b in zip(runs[s.label][:n], ref[:n], strict=True):
            fa = first_trial_reaching(a["success"], threshold, exp.window)
            fb = first_trial_reaching(b["success"], threshold, exp.window)
            if fa is not None and fb is not None:
                d_trials.append(fa - fb)
                d_steps.append(int(a["steps"][:fa].sum()) - int(b["steps"][:fb].sum()))
            final_a = windowed_rate_at(a["success"], exp.trials, exp.window)
            final_b = windowed_rate_at(b["success"], exp.trials, exp.window)
            d_final.append(round(100 * (final_a - final_b), 6))
        both = f" ({len(d_trials)} with both)" if len(d_trials) < n else ""
        lines.append(
            f"| {s.name} | {n} | "
            + (f"{np.mean(d_trials):+.0f} ± {_sd(d_trials):.0f}{both}" if d_trials else "never")
            + f" | {_signs(d_trials).replace('lower', 'sooner').replace('higher', 'later')} | "
            + (f"{np.mean(d_steps):+.0f} ± {_sd(d_steps):.0f}{both}" if d_steps else "never")
            + f" | {_signs(d_steps).replace('lower', 'fewer').replace('higher', 'more')} | "
            + f"{np.mean(d_final):+.1f} ± {_sd(d_final):.1f} | {_signs(d_final)} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit("usage: python docs/experiments/deep_rl_paired.py REFERENCE DIR [DIR ...]")
    exp, runs, _ = merged([Path(d) for d in sys.argv[2:]])
    if sys.argv[1] not in runs:
        raise SystemExit(f"no system {sys.argv[1]!r}; the directories have {', '.join(runs)}")
    print(paired(exp, runs, sys.argv[1]))
