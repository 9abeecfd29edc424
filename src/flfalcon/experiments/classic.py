"""The classic suite: FALCON on Gymnasium's own environments (``flfalcon reproduce classic``).

The suite is one ordinary experiment file per environment, shipped in ``presets/classic/``, run
by :func:`~flfalcon.experiments.runner.run_experiment` into ``<out>/<experiment>/`` with all its
machinery (per-run CSVs, resume, ``summary.md``). On top, :func:`write_classic_summary` reads the
run CSVs of every environment and writes

- ``classic_summary.csv`` and ``classic_summary.md``: per environment and system, the final
  return (the mean return of each run's last ``window`` trials), the environment steps to the
  environment's ``reward_threshold`` (the first trial whose ``window``-trial mean return
  reaches it; the steps are all the steps of the run up to that trial), the final code
  population and the wall time of one run, each as the mean over runs with a 95 % bootstrap
  interval (as in the paper experiments' summaries);
- ``figures/<experiment>.png``: the moving mean return against trials and against
  environment steps, one line per system, the band ±1 standard deviation over runs.
"""

from __future__ import annotations

import csv
import io
import math
from importlib import resources
from pathlib import Path

import numpy as np

from flfalcon.experiments.config import Experiment, load_experiment
from flfalcon.experiments.storage import atomic_write, read_run_log
from flfalcon.experiments.summary import describe, load_runs, moving_mean, reward_threshold

__all__ = [
    "classic_experiments",
    "classic_files",
    "first_trial_reaching_return",
    "reward_threshold",
    "summarize_classic",
    "write_classic_summary",
]

CLASSIC_FIELDS = (
    "environment",
    "system",
    "name",
    "metric",
    "runs",
    "n",
    "mean",
    "ci_low",
    "ci_high",
)


def classic_files() -> list[Path]:
    """The suite's experiment files, in the order of their names."""
    folder = resources.files("flfalcon.experiments") / "presets" / "classic"
    names = sorted(p.name for p in folder.iterdir() if p.name.endswith(".toml"))
    return [Path(str(folder / name)) for name in names]


def classic_experiments() -> list[tuple[Path, Experiment]]:
    """The suite's experiment files and experiments, in the order of the file names."""
    return [(path, load_experiment(path)) for path in classic_files()]


def first_trial_reaching_return(returns: np.ndarray, threshold: float, window: int) -> int | None:
    """The first trial t >= window whose window of returns has a mean of at least threshold."""
    returns = np.asarray(returns, dtype=float)
    if returns.size < window:
        return None
    means = np.convolve(returns, np.ones(window), mode="valid") / window
    hits = np.flatnonzero(means >= threshold)
    return int(hits[0]) + window if hits.size else None


def _run_times(out: Path, label: str, key: str) -> list[float]:
    """Each complete run's ``key`` (``seconds``, wall; ``cpu_seconds``) from ``runs.jsonl``."""
    values = []
    for (system, _), record in sorted(read_run_log(out).items()):
        value = record.get(key)
        if system == label and isinstance(value, int | float) and math.isfinite(value):
            values.append(float(value))
    return values


def summarize_classic(out: Path, experiments: list[Experiment]) -> list[dict]:
    """One row per environment, system and metric (see the module docstring)."""
    rows = []
    for experiment in experiments:
        folder = out / experiment.name
        runs = load_runs(folder, experiment)
        threshold = reward_threshold(experiment)
        w = experiment.window
        for system in experiment.systems:
            data = runs.get(system.label, [])

            def row(metric, values, data=data, system=system, experiment=experiment):
                stat = describe(values, experiment.summary.bootstrap_resamples, experiment.seed)
                rows.append(
                    {
                        "environment": experiment.name,
                        "system": system.label,
                        "name": system.name,
                        "metric": metric,
                        "runs": len(data),
                        "n": stat.n,
                        "mean": stat.mean,
                        "ci_low": stat.ci_low,
                        "ci_high": stat.ci_high,
                    }
                )

            row("final_return", [float(d["episode_return"][-w:].mean()) for d in data])
            if threshold is not None:
                steps = []
                for d in data:
                    t = first_trial_reaching_return(d["episode_return"], threshold, w)
                    if t is not None:
                        steps.append(float(d["steps"][:t].sum()))
                row("steps_to_threshold", steps)
            row("final_code_population", [float(d["code_population"][-1]) for d in data])
            row("total_steps", [float(d["steps"].sum()) for d in data])
            row("seconds_per_run", _run_times(folder, system.label, "seconds"))
            row("cpu_seconds_per_run", _run_times(folder, system.label, "cpu_seconds"))
    return rows


def _fmt(x: float) -> str:
    return "" if math.isnan(x) else repr(float(x))


def _cell(row: dict | None, digits: int = 1) -> str:
    if row is None:
        return ""
    if row["n"] == 0:
        return f"never (0/{row['runs']})" if row["metric"] == "steps_to_threshold" else "no data"
    text = f"{row['mean']:,.{digits}f} [{row['ci_low']:,.{digits}f}, {row['ci_high']:,.{digits}f}]"
    if row["metric"] == "steps_to_threshold":
        text += f" ({row['n']}/{row['runs']})"
    return text


def classic_markdown(experiments: list[Experiment], rows: list[dict]) -> str:
    index = {(r["environment"], r["system"], r["metric"]): r for r in rows}
    lines = [
        "# Classic suite",
        "",
        "Mean over runs with a 95 % bootstrap interval. Final return: mean return of the last "
        "`window` trials of each run. Steps to threshold: environment steps until the first "
        "`window`-trial mean return reaches Gymnasium's `reward_threshold` (runs that reach it "
        "/ runs).",
        "",
    ]
    for experiment in experiments:
        threshold = reward_threshold(experiment)
        lines += [
            f"## {experiment.name}: {experiment.env_id} {experiment.env_kwargs or ''}".rstrip(),
            "",
            f"{experiment.runs} runs x {experiment.trials} trials, window {experiment.window}; "
            + (f"reward_threshold {threshold:g}." if threshold is not None else "no threshold."),
            "",
            "| system | final return | steps to threshold | code population | steps in all "
            "| wall s per run | CPU s per run |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for s in experiment.systems:
            cells = [
                _cell(index.get((experiment.name, s.label, "final_return")), 2),
                _cell(index.get((experiment.name, s.label, "steps_to_threshold")), 0)
                if threshold is not None
                else "–",
                _cell(index.get((experiment.name, s.label, "final_code_population")), 0),
                _cell(index.get((experiment.name, s.label, "total_steps")), 0),
                _cell(index.get((experiment.name, s.label, "seconds_per_run")), 1),
                _cell(index.get((experiment.name, s.label, "cpu_seconds_per_run")), 1),
            ]
            lines.append(f"| {s.name} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def curves_by_steps(data, curves, points: int = 200):
    """Per-trial curves of runs against environment steps: (grid, mean, std) over the runs.

    Each run's curve is placed at its own cumulative steps (``data[i]["steps"]``) and read on a
    common grid of ``points`` steps, up to the shortest run's total.
    """
    ends = [np.cumsum(d["steps"]) for d in data]
    grid = np.linspace(0, min(e[-1] for e in ends), points)
    on_grid = np.array([np.interp(grid, e, c) for e, c in zip(ends, curves, strict=True)])
    return grid, on_grid.mean(axis=0), on_grid.std(axis=0)


def plot_classic(out: Path, experiment: Experiment) -> Path | None:
    """``figures/<experiment>.png``: moving mean return against trials and against steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = load_runs(out / experiment.name, experiment)
    if not any(runs.values()):
        return None
    fig, (by_trial, by_step) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    w = experiment.window
    for system in experiment.systems:
        data = runs.get(system.label, [])
        if not data:
            continue
        curves = np.array([moving_mean(d["episode_return"], w) for d in data])
        mean, std = curves.mean(axis=0), curves.std(axis=0)
        trials = np.arange(1, curves.shape[1] + 1)
        (line,) = by_trial.plot(trials, mean, label=system.name, lw=1.4)
        by_trial.fill_between(trials, mean - std, mean + std, color=line.get_color(), alpha=0.15)
        grid, m, s = curves_by_steps(data, curves)
        by_step.plot(grid, m, color=line.get_color(), lw=1.4)
        by_step.fill_between(grid, m - s, m + s, color=line.get_color(), alpha=0.15)
    threshold = reward_threshold(experiment)
    for ax in (by_trial, by_step):
        if threshold is not None:
            ax.axhline(threshold, color="grey", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    by_trial.set_xlabel("trial")
    by_step.set_xlabel("environment steps")
    by_trial.set_ylabel(f"return ({w}-trial moving mean)")
    by_trial.legend(fontsize=8)
    fig.suptitle(f"{experiment.env_id}: return ({experiment.runs} runs, ±1 std)")
    fig.tight_layout()
    path = out / "figures" / f"{experiment.name}.png"
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    atomic_write(path, buffer.getvalue(), inside=out)
    return path


def write_classic_summary(out: Path, experiments: list[Experiment]) -> tuple[Path, Path, list]:
    """Write ``classic_summary.csv``, ``classic_summary.md`` and one figure per environment."""
    out = Path(out)
    rows = summarize_classic(out, experiments)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(CLASSIC_FIELDS)
    for r in rows:
        writer.writerow(
            [r[f] if f not in ("mean", "ci_low", "ci_high") else _fmt(r[f]) for f in CLASSIC_FIELDS]
        )
    csv_path, md_path = out / "classic_summary.csv", out / "classic_summary.md"
    atomic_write(csv_path, text.getvalue().encode("utf-8"), inside=out)
    atomic_write(md_path, classic_markdown(experiments, rows).encode("utf-8"), inside=out)
    figures = [p for p in (plot_classic(out, e) for e in experiments) if p is not None]
    return csv_path, md_path, figures
