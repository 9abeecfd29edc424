"""The numbers of ``summary.csv`` and ``summary.md``, computed from the run CSVs alone.

Definitions (window ``w`` is the experiment's window, 100 for the minefield):

- **Windowed rate at trial t**: the mean of trials ``t - w + 1 .. t``; for ``t < w`` there is no
  full window yet, and the mean over trials ``1 .. t`` is used [choice; the figures do the same].
- **Success rate at a checkpoint** (100, 500, 1,000, 2,000 and the last trial): the windowed
  success rate there. A checkpoint beyond the run length is left out.
- **First trial reaching a rate** (90 %, 95 %, 100 %): the first trial ``t >= w`` whose full
  window reaches it [choice: a partial window would let one lucky first trial count as 100 %].
  A run that never gets there is counted as "never"; the statistics are over the runs that do,
  and the table says how many did. A system with no complete run has "no data" (NA in the CSV).
- **Final code population**: the code population after the last trial (not windowed).
- **Final exploitation rate**: the windowed exploitation rate at the last trial.
- A NaN in a run's column means the column has no meaning for that system (a deep-RL learner's
  code population or exploitation rate); such runs are left out of that cell, which reads NA.
- For each: the mean over runs, the sample standard deviation (``ddof=1``; NA for one run) and a
  95 % percentile bootstrap interval of the mean ([choice] 10,000 resamples, drawn from a
  generator seeded with the experiment seed, fresh for every cell, so the numbers are
  deterministic and one system's numbers do not depend on which other systems are present).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flfalcon.experiments.aggregates import Estimate, interval_estimate
from flfalcon.experiments.config import Experiment
from flfalcon.experiments.storage import (
    DamagedFile,
    atomic_write,
    read_run,
    read_run_log,
    stored_runs,
    verify_run,
)

__all__ = [
    "Statistic",
    "SummaryRow",
    "bootstrap_interval",
    "first_trial_reaching",
    "load_runs",
    "moving_mean",
    "summarize",
    "windowed_rate_at",
    "write_summary",
]

_BOOTSTRAP_STREAM = 0xB0075
SUMMARY_FIELDS = ("system", "name", "metric", "at", "runs", "n", "mean", "std", "ci_low", "ci_high")


def moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` trials; over the trials so far while fewer than ``window``."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return x
    csum = np.concatenate(([0.0], np.cumsum(x)))
    t = np.arange(1, x.size + 1)
    start = np.maximum(t - window, 0)
    return (csum[t] - csum[start]) / (t - start)


def _window_counts(success: np.ndarray, window: int) -> np.ndarray:
    """Successes in the trailing window ending at each trial, in exact integers."""
    s = np.asarray(success, dtype=np.int64)
    csum = np.concatenate(([0], np.cumsum(s)))
    t = np.arange(1, s.size + 1)
    return csum[t] - csum[np.maximum(t - window, 0)]


def windowed_rate_at(values: np.ndarray, trial: int, window: int) -> float:
    """The windowed mean at 1-based ``trial``; NaN beyond the run."""
    if trial < 1 or trial > len(values):
        return math.nan
    lo = max(trial - window, 0)
    return float(np.mean(np.asarray(values[lo:trial], dtype=np.float64)))


def first_trial_reaching(success: np.ndarray, threshold: float, window: int) -> int | None:
    """The first trial ``t >= window`` whose window's success rate is at least ``threshold``."""
    if len(success) < window:
        return None
    counts = _window_counts(success, window)[window - 1 :]
    # Integer comparison: count >= threshold * window, rounded up, so 0.95 * 100 needs 95.
    need = math.ceil(threshold * window - 1e-9)
    hits = np.flatnonzero(counts >= need)
    return int(hits[0]) + window if hits.size else None


def bootstrap_interval(
    values: Sequence[float], resamples: int, seed: int, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean; one value gives a zero-width interval."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return (math.nan, math.nan)
    if x.size == 1:
        return (float(x[0]), float(x[0]))
    rng = np.random.default_rng([int(seed), _BOOTSTRAP_STREAM])
    means = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    tail = (1.0 - level) / 2 * 100
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return (float(lo), float(hi))


@dataclass(frozen=True)
class Statistic:
    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float


def describe(values: Sequence[float], resamples: int, seed: int) -> Statistic:
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return Statistic(0, math.nan, math.nan, math.nan, math.nan)
    std = float(np.std(x, ddof=1)) if x.size > 1 else math.nan
    lo, hi = bootstrap_interval(x, resamples, seed)
    return Statistic(int(x.size), float(np.mean(x)), std, lo, hi)


@dataclass(frozen=True)
class SummaryRow:
    """One cell of the summary: ``metric`` (at trial / threshold ``at``) of one system."""

    system: str
    name: str
    metric: str
    at: str
    runs: int
    stat: Statistic
    #: The interquartile mean over the same runs with its stratified bootstrap interval
    #: (:mod:`flfalcon.experiments.aggregates`); None without values. Shown in summary.md
    #: beside the mean, not written to summary.csv, whose columns stay as they were.
    iqm: Estimate | None = None


def load_runs(out: Path, experiment: Experiment) -> dict[str, list[dict[str, np.ndarray]]]:
    """The complete run CSVs of every system, in run order (missing runs are skipped).

    A run CSV that does not match its checksum in ``runs.jsonl`` (or, without one, does not
    parse with the experiment's trials) raises :class:`DamagedFile`: a summary never silently
    leaves out, or takes in, a damaged run.
    """
    out = Path(out)
    records = read_run_log(out)
    runs: dict[str, list[dict[str, np.ndarray]]] = {}
    for system in experiment.systems:
        runs[system.label] = []
        for k, path in stored_runs(out, system.label):
            if k > experiment.runs:
                continue
            problem = verify_run(path, experiment.trials, records.get((system.label, k)))
            if problem is not None:
                raise DamagedFile(
                    f"{path.relative_to(out)} in {out} is damaged ({problem}); run the "
                    "experiment again with the same --out to recompute it"
                )
            runs[system.label].append(read_run(path))
    return runs


def _finite(values: list[float]) -> list[float]:
    return [float(v) for v in values if math.isfinite(v)]


def checkpoints_of(experiment: Experiment) -> list[int]:
    """The summary's checkpoints within the run, plus the last trial."""
    points = [c for c in experiment.summary.checkpoints if c <= experiment.trials]
    if experiment.trials not in points:
        points.append(experiment.trials)
    return points


def summarize(
    experiment: Experiment, runs: dict[str, list[dict[str, np.ndarray]]]
) -> list[SummaryRow]:
    """Every summary cell, system by system in the experiment's order."""
    w, seed = experiment.window, experiment.seed
    resamples = experiment.summary.bootstrap_resamples
    rows: list[SummaryRow] = []
    for system in experiment.systems:
        data = runs.get(system.label, [])
        n_runs = len(data)

        def row(metric: str, at: str, values: list[float], system=system, n_runs=n_runs):
            iqm = interval_estimate(values, "iqm", resamples, seed) if values else None
            rows.append(
                SummaryRow(
                    system.label,
                    system.name,
                    metric,
                    at,
                    n_runs,
                    describe(values, resamples, seed),
                    iqm,
                )
            )

        for t in checkpoints_of(experiment):
            row("success_rate", str(t), [windowed_rate_at(d["success"], t, w) for d in data])
        for threshold in experiment.summary.thresholds:
            firsts = [first_trial_reaching(d["success"], threshold, w) for d in data]
            row("first_trial_reaching", f"{threshold:g}", [f for f in firsts if f is not None])
        # NaN marks a column without meaning for the system (a network's code population):
        # such runs contribute nothing, so the cell reads NA rather than a made-up number.
        row(
            "final_code_population",
            str(experiment.trials),
            _finite([d["code_population"][-1] for d in data]),
        )
        row(
            "final_exploitation_rate",
            str(experiment.trials),
            _finite([windowed_rate_at(d["exploitation_rate"], experiment.trials, w) for d in data]),
        )
    return rows


def _fmt(x: float) -> str:
    return "NA" if math.isnan(x) else f"{x:.6g}"


def summary_csv(rows: list[SummaryRow]) -> str:
    """Long format: one row per (system, metric, at). ``n`` runs contribute; n = 0 reads never
    (or NA when the system has no complete run at all)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(SUMMARY_FIELDS)
    for r in rows:
        s = r.stat
        if r.metric == "first_trial_reaching" and s.n == 0:
            stats = ["never" if r.runs else "NA"] * 4
        else:
            stats = [_fmt(s.mean), _fmt(s.std), _fmt(s.ci_low), _fmt(s.ci_high)]
        writer.writerow([r.system, r.name, r.metric, r.at, r.runs, s.n, *stats])
    return buffer.getvalue()


def _cell(s: Statistic, scale: float = 1.0, digits: int = 1, iqm: Estimate | None = None) -> str:
    if s.n == 0:
        return "NA"
    text = f"{s.mean * scale:.{digits}f}"
    if not math.isnan(s.std):
        text += f" ± {s.std * scale:.{digits}f}"
    text += f" [{s.ci_low * scale:.{digits}f}, {s.ci_high * scale:.{digits}f}]"
    if iqm is not None and s.n > 1:
        text += (
            f"; IQM {iqm.value * scale:.{digits}f} "
            f"[{iqm.low * scale:.{digits}f}, {iqm.high * scale:.{digits}f}]"
        )
    return text


def _row_cell(r: SummaryRow, scale: float = 1.0, digits: int = 1) -> str:
    return _cell(r.stat, scale, digits, r.iqm)


def _table_text(text: str) -> str:
    """``text`` for a markdown table cell: a ``|`` would end the cell."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def summary_markdown(experiment: Experiment, rows: list[SummaryRow]) -> str:
    e = experiment
    by = {(r.system, r.metric, r.at): r for r in rows}
    points = checkpoints_of(e)
    lines = [f"# {e.name}: summary", ""]
    if e.description:
        lines += [e.description, ""]
    kwargs = ", ".join(f"{k}={v!r}" for k, v in e.env_kwargs.items())
    lines += [
        f"Environment `{e.env_id}`"
        + (f" ({kwargs})" if kwargs else "")
        + f"; {e.runs} runs × {e.trials} trials; window {e.window}; seed {e.seed}.",
        "",
        "Cells: mean ± standard deviation over runs [95 % bootstrap interval of the mean]; "
        "IQM, the interquartile mean over runs [95 % stratified bootstrap interval]. "
        f"Rates are over the trailing {e.window}-trial window (mean over the trials so far "
        f"before trial {e.window}).",
        "",
        "## Windowed success rate (%)",
        "",
        "| System | Runs | " + " | ".join(f"trial {t}" for t in points) + " |",
        "|---|---:|" + "---:|" * len(points),
    ]
    for s in e.systems:
        runs = by[(s.label, "success_rate", str(points[0]))].runs
        cells = [_row_cell(by[(s.label, "success_rate", str(t))], 100) for t in points]
        lines.append(f"| {_table_text(s.name)} | {runs} | " + " | ".join(cells) + " |")
    thresholds = e.summary.thresholds
    lines += [
        "",
        "## First trial reaching a windowed success rate; final code population",
        "",
        f"A first trial counts only full {e.window}-trial windows; (k/n) = runs that got there, "
        "over which the statistics are taken.",
        "",
        "| System | "
        + " | ".join(f"first to {t * 100:g} %" for t in thresholds)
        + " | final code population | final exploitation rate (%) |",
        "|---|" + "---:|" * (len(thresholds) + 2),
    ]
    for s in e.systems:
        cells = []
        for t in thresholds:
            r = by[(s.label, "first_trial_reaching", f"{t:g}")]
            if r.runs == 0:
                cells.append("no data")
            elif r.stat.n == 0:
                cells.append("never")
            else:
                cell = _row_cell(r, digits=0)
                cells.append(cell if r.stat.n == r.runs else f"{cell} ({r.stat.n}/{r.runs})")
        pop = by[(s.label, "final_code_population", str(e.trials))]
        expl = by[(s.label, "final_exploitation_rate", str(e.trials))]
        cells += [_row_cell(pop, digits=0), _row_cell(expl, 100)]
        lines.append(f"| {_table_text(s.name)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_summary(
    out: Path, experiment: Experiment, runs: dict[str, list[dict[str, np.ndarray]]] | None = None
) -> tuple[Path, Path]:
    """Write ``summary.csv`` and ``summary.md`` (atomically) from the stored runs."""
    out = Path(out)
    if runs is None:
        runs = load_runs(out, experiment)
    rows = summarize(experiment, runs)
    atomic_write(out / "summary.csv", summary_csv(rows))
    atomic_write(out / "summary.md", summary_markdown(experiment, rows))
    return out / "summary.csv", out / "summary.md"
