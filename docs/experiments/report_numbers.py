"""The reproduction report's numbers that the summaries do not print, from stored runs alone.

    python docs/experiments/report_numbers.py results/minefield results/pursuit

For each system it prints the code population (mean over runs of the raw per-trial count) at
a few trials, its peak and where the peak is, and the windowed exploitation rate and ε at a few
trials.
"""

import csv
import json
import sys
from pathlib import Path

import numpy as np


def load(folder: Path, column: str) -> np.ndarray:
    runs = sorted(folder.glob("run-*.csv"), key=lambda p: int(p.stem.split("-")[1]))
    return np.array(
        [[float(row[column]) for row in csv.DictReader(p.open())] for p in runs], dtype=float
    )


def report(out: Path) -> None:
    manifest = json.loads((out / "manifest.json").read_text())
    window = int(manifest["experiment"]["protocol"]["window"])
    print(f"== {out} (window {window})")
    for system in sorted((out / "runs").iterdir()):
        population = load(system, "code_population").mean(axis=0)
        exploitation = load(system, "exploitation_rate")
        epsilon = load(system, "epsilon").mean(axis=0)
        trials = population.size
        marks = [t for t in (100, 500, 1000, 1400, 2000) if t <= trials]
        pop = ", ".join(f"{t}: {population[t - 1]:.0f}" for t in marks)
        peak = int(np.argmax(population))
        expl = ", ".join(
            f"{t}: {exploitation[:, max(0, t - window) : t].mean():.1%}" for t in marks
        )
        eps = ", ".join(f"{t}: {epsilon[t - 1]:.3f}" for t in marks)
        print(
            f"{system.name}: population {pop}; peak {population[peak]:.0f} at trial {peak + 1}"
            f"\n    exploitation (windowed) {expl}\n    epsilon {eps}"
        )


if __name__ == "__main__":
    for path in sys.argv[1:] or ["results/minefield", "results/pursuit"]:
        report(Path(path))
