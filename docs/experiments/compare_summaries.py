"""Two summaries of the same experiment side by side: before -> after, per system.

    python docs/experiments/compare_summaries.py BEFORE.csv AFTER
    python docs/experiments/compare_summaries.py BEFORE.csv results/minefield

For every system in both it prints one Markdown row: each success-rate checkpoint, the first
trial reaching each threshold (with the number of runs that got there), and the final code
population, as "before → after". docs/reproduction.md's before/after tables come from it, with
docs/figures/*_summary.csv of release 0.1 (git show a836896:docs/figures/...) as BEFORE.

AFTER is a summary.csv or an experiment's results directory. A summary.csv holds means to 6
significant digits, so a mean on a rounding tie there (0.9495) can print one digit off the
unrounded mean that summary.md rounds (94.9); from a results directory the means are worked out
from the stored runs as summary.md's are, so each number has one rounding.
"""

import csv
import sys
from collections import defaultdict
from pathlib import Path


def load(path):
    rows = defaultdict(dict)
    names = {}
    with open(path) as file:
        for row in csv.DictReader(file):
            rows[row["system"]][(row["metric"], row["at"])] = row
            names[row["system"]] = row["name"]
    return rows, names


def cell(row, percent):
    if row is None or row["mean"] in ("", "nan", "never") or row["mean"] != row["mean"]:
        return "never"
    mean = float(row["mean"])
    text = f"{100 * mean:.1f}" if percent else f"{mean:,.0f}"
    if row["metric"] == "first_trial_reaching" and row["n"] != row["runs"]:
        text += f" ({row['n']}/{row['runs']})"
    return text


def load_results(out):
    """The summary of a results directory, as :func:`load` gives a CSV's, unrounded."""
    from flfalcon.experiments.runner import experiment_of
    from flfalcon.experiments.summary import load_runs, summarize

    experiment = experiment_of(out)
    rows = defaultdict(dict)
    names = {}
    for r in summarize(experiment, load_runs(Path(out), experiment)):
        mean = r.stat.mean if r.stat.n else "never"
        rows[r.system][(r.metric, r.at)] = {
            "metric": r.metric,
            "mean": mean,
            "n": str(r.stat.n),
            "runs": str(r.runs),  # as summary.csv's runs column
        }
        names[r.system] = r.name
    return rows, names


def main(before_path, after_path):
    before, _ = load(before_path)
    after, names = load_results(after_path) if Path(after_path).is_dir() else load(after_path)
    keys = [k for k in next(iter(after.values())) if k[0] != "final_exploitation_rate"]
    header = [f"{'success' if m == 'success_rate' else m.replace('_', ' ')} {a}" for m, a in keys]
    print("| System | " + " | ".join(header) + " |")
    print("|---|" + "---:|" * len(keys))
    for system in after:
        cells = []
        for key in keys:
            percent = key[0] in ("success_rate", "completion_rate", "exploitation_rate")
            old = cell(before.get(system, {}).get(key), percent)
            new = cell(after[system].get(key), percent)
            cells.append(f"{old} → {new}")
        print(f"| {names[system]} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
