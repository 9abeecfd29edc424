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
- An empty success cell in a run CSV (read as NaN) means the environment has no known notion of
  success (:func:`~flfalcon.agents.success.episode_success`): rates are over the known trials,
  first trials over the runs whose success is known throughout; with none known the cell reads
  NA in the CSV and "–" in the table.
- A NaN in a run's column means the column has no meaning for that system (a deep-RL learner's
  code population or exploitation rate); such runs are left out of that cell, which reads NA.
- **Under a step budget** (``[protocol] timesteps``) each run has trials of its own number. A
  checkpoint's success rate is taken over the runs that reach that trial [choice: a run that
  ends earlier has no rate there, and counting it as anything would make one up]; ``n`` says
  how many did, ``runs`` how many there are, and a checkpoint no run of any system reaches is
  left out. The final cells (``at = "last"``) are at each run's own last trial: the windowed
  success rate there, the code population, the exploitation rate, the last greedy evaluation.
  Two more cells give each system's ``trials`` and ``steps`` per run. First trials reaching a
  rate are per run, as with a trial budget (a run that ends before reaching it counts as never).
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
    "held_values",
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


def held_values(ends: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """A run's ``values`` (one per trial ending at step ``ends``) read at step counts ``grid``:
    the value of the last trial that had ended by each (NaN before the first)."""
    index = np.searchsorted(ends, grid, side="right") - 1
    out = np.asarray(values, dtype=float)[np.maximum(index, 0)]
    return np.where(index >= 0, out, np.nan)


def _window_counts(success: np.ndarray, window: int) -> np.ndarray:
    """Successes in the trailing window ending at each trial, in exact integers."""
    s = np.asarray(success, dtype=np.int64)
    csum = np.concatenate(([0], np.cumsum(s)))
    t = np.arange(1, s.size + 1)
    return csum[t] - csum[np.maximum(t - window, 0)]


def windowed_rate_at(values: np.ndarray, trial: int, window: int) -> float:
    """The windowed mean at 1-based ``trial``; NaN beyond the run.

    A success column may hold NaN for trials of unknown success (an env with no known notion
    of it): the mean is over the window's known trials, NaN when none is known.
    """
    if trial < 1 or trial > len(values):
        return math.nan
    lo = max(trial - window, 0)
    x = np.asarray(values[lo:trial], dtype=np.float64)
    if np.asarray(values).dtype == np.bool_:  # every success known: the mean as it always was
        return float(np.mean(x))
    known = x[~np.isnan(x)]
    return float(np.mean(known)) if known.size else math.nan


def success_known(success: np.ndarray) -> bool:
    """Whether every trial of a run's success column is known (no NaN, as an old CSV)."""
    success = np.asarray(success)
    return success.dtype == np.bool_ or not np.isnan(success.astype(float)).any()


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
    #: Runs whose success is known in every trial, for a first-trial cell (None: all of them).
    known_runs: int | None = None
    #: Under a step budget, the runs long enough to reach a checkpoint cell's trial (None: all).
    reached_runs: int | None = None

    @property
    def success_unknown(self) -> bool:
        """Whether the cell is about success and no run's success is known."""
        return self.runs > 0 and self.known_runs == 0


def load_runs(out: Path, experiment: Experiment) -> dict[str, list[dict[str, np.ndarray]]]:
    """The complete run CSVs of every system, in run order (missing runs are skipped).

    A run CSV that does not match its checksum in ``runs.jsonl`` (or, without one, does not
    parse with the trials the experiment's budget makes) raises :class:`DamagedFile`: a summary
    never silently leaves out, or takes in, a damaged run.
    """
    out = Path(out)
    stored = {
        system.label: [(k, p) for k, p in stored_runs(out, system.label) if k <= experiment.runs]
        for system in experiment.systems
    }
    records = read_run_log(out, [(label, k) for label, found in stored.items() for k, _ in found])
    runs: dict[str, list[dict[str, np.ndarray]]] = {}
    for system in experiment.systems:
        runs[system.label] = []
        fingerprint = experiment.fingerprint(system.label)
        for k, path in stored[system.label]:
            record = records.get((system.label, k))
            problem = verify_run(path, experiment.trials, record, fingerprint, experiment.timesteps)
            if problem is not None:
                raise DamagedFile(
                    f"{path.relative_to(out)} in {out} is damaged ({problem}); run the "
                    "experiment again with the same --out to recompute it"
                )
            data = read_run(path)
            if experiment.evaluation is not None:
                data.update(_evaluation_columns(out, experiment, system.label, k, records))
            runs[system.label].append(data)
    return runs


def _evaluation_columns(out: Path, experiment: Experiment, label: str, k: int, records) -> dict:
    """Run ``k``'s greedy evaluations as ``eval_*`` columns (one row per evaluation)."""
    from flfalcon.experiments.greedy import eval_path, read_eval
    from flfalcon.experiments.storage import sha256_of

    path = eval_path(out, label, k)
    record = records.get((label, k)) or {}
    if not path.exists() or (
        record.get("eval_sha256") is not None and sha256_of(path) != record["eval_sha256"]
    ):
        raise DamagedFile(
            f"{path.relative_to(out)} in {out} is missing or damaged; run the experiment again "
            "with the same --out to recompute it"
        )
    data = read_eval(path)
    return {
        "eval_trial": data["trial"],
        "eval_steps": data["steps"],
        "eval_return": data["mean_return"],
        "eval_success_rate": data["success_rate"],
    }


def _finite(values: list[float]) -> list[float]:
    return [float(v) for v in values if math.isfinite(v)]


def checkpoints_of(
    experiment: Experiment, runs: dict[str, list[dict[str, np.ndarray]]] | None = None
) -> list[int | str]:
    """The summary's checkpoints within the run, plus the last trial.

    Under a step budget: the checkpoints that the longest of ``runs`` reaches, plus ``"last"``
    (each run's own last trial).
    """
    if experiment.timesteps is not None:
        longest = max((len(d["success"]) for ds in (runs or {}).values() for d in ds), default=0)
        return [c for c in experiment.summary.checkpoints if c <= longest] + ["last"]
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

        def row(
            metric: str,
            at: str,
            values: list[float],
            system=system,
            n_runs=n_runs,
            known_runs: int | None = None,
            reached_runs: int | None = None,
        ):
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
                    known_runs,
                    reached_runs,
                )
            )

        # Success unknown (an env without a notion of it): the run adds nothing to the rates,
        # and a first trial is taken only over runs whose every trial's success is known.
        ragged = experiment.timesteps is not None
        for t in checkpoints_of(experiment, runs):
            # "last": each run's own last trial (a step budget's runs differ in length).
            ends = [len(d["success"]) if t == "last" else t for d in data]
            rates = [windowed_rate_at(d["success"], e, w) for d, e in zip(data, ends, strict=True)]
            reached = sum(1 for d, e in zip(data, ends, strict=True) if e <= len(d["success"]))
            row("success_rate", str(t), _finite(rates), reached_runs=reached if ragged else None)
        known = [d for d in data if success_known(d["success"])]
        for threshold in experiment.summary.thresholds:
            firsts = [first_trial_reaching(d["success"], threshold, w) for d in known]
            row(
                "first_trial_reaching",
                f"{threshold:g}",
                [f for f in firsts if f is not None],
                known_runs=len(known),
            )
        # NaN marks a column without meaning for the system (a network's code population):
        # such runs contribute nothing, so the cell reads NA rather than a made-up number.
        last = experiment.last_at
        row("final_code_population", last, _finite([d["code_population"][-1] for d in data]))
        row(
            "final_exploitation_rate",
            last,
            # Under a step budget each run at its own last trial.
            _finite(
                [
                    windowed_rate_at(
                        d["exploitation_rate"],
                        len(d["exploitation_rate"]) if ragged else experiment.trials,
                        w,
                    )
                    for d in data
                ]
            ),
        )
        if ragged:  # what the step budget made of each run
            row("trials", last, [float(len(d["success"])) for d in data])
            row("steps", last, [float(d["steps"].sum()) for d in data])
        if experiment.evaluation is not None:
            _evaluation_rows(experiment, data, row)
    return rows


def reward_threshold(experiment: Experiment) -> float | None:
    """Gymnasium's ``reward_threshold`` for the experiment's environment, if it defines one."""
    import gymnasium as gym

    from flfalcon.envs import register_environments

    register_environments()  # the flfalcon/... ids, in a process that has not imported them

    try:
        threshold = gym.spec(experiment.env_id).reward_threshold
    except gym.error.Error:
        return None
    return None if threshold is None else float(threshold)


def eval_threshold(experiment: Experiment) -> float | None:
    """The return the evaluation's steps-to-threshold counts to: Gymnasium's
    ``reward_threshold`` of the environment, if it defines one."""
    return reward_threshold(experiment)


def steps_to_eval_threshold(d: dict[str, np.ndarray], threshold: float) -> int | None:
    """Environment steps of training before the first evaluation whose mean return reaches
    ``threshold``; None if none does."""
    hits = np.flatnonzero(d["eval_return"] >= threshold)
    return int(d["eval_steps"][hits[0]]) if hits.size else None


def _evaluation_rows(experiment: Experiment, data, row) -> None:
    """The greedy evaluation's cells: final mean return, area under the curve (the mean over
    evaluations), final success rate, and the steps to the env's reward threshold."""
    from flfalcon.experiments.greedy import area_under_curve

    at = experiment.last_at
    row("eval_return", at, [float(d["eval_return"][-1]) for d in data])
    row("eval_auc", at, [area_under_curve(d["eval_return"]) for d in data])
    row("eval_success_rate", at, _finite([float(d["eval_success_rate"][-1]) for d in data]))
    threshold = eval_threshold(experiment)
    if threshold is not None:
        steps = [steps_to_eval_threshold(d, threshold) for d in data]
        row("eval_steps_to_threshold", f"{threshold:g}", [float(v) for v in steps if v is not None])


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
        if r.metric in ("first_trial_reaching", "eval_steps_to_threshold") and s.n == 0:
            stats = ["never" if r.runs and not r.success_unknown else "NA"] * 4
        else:
            stats = [_fmt(s.mean), _fmt(s.std), _fmt(s.ci_low), _fmt(s.ci_high)]
        writer.writerow([r.system, r.name, r.metric, r.at, r.runs, s.n, *stats])
    return buffer.getvalue()


def _cell(
    s: Statistic,
    scale: float = 1.0,
    digits: int = 1,
    iqm: Estimate | None = None,
    unknown: str = "NA",
) -> str:
    if s.n == 0:
        return unknown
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


def _row_cell(r: SummaryRow, scale: float = 1.0, digits: int = 1, unknown: str = "NA") -> str:
    return _cell(r.stat, scale, digits, r.iqm, unknown)


def _table_text(text: str) -> str:
    """``text`` for a markdown table cell: a ``|`` would end the cell."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def summary_markdown(experiment: Experiment, rows: list[SummaryRow]) -> str:
    e = experiment
    by = {(r.system, r.metric, r.at): r for r in rows}
    # The checkpoints summarize() computed, in its order (the first system has them all).
    points = list(dict.fromkeys(r.at for r in rows if r.metric == "success_rate"))
    lines = [f"# {e.name}: summary", ""]
    if e.description:
        lines += [e.description, ""]
    kwargs = ", ".join(f"{k}={v!r}" for k, v in e.env_kwargs.items())
    lines += [
        f"Environment `{e.env_id}`"
        + (f" ({kwargs})" if kwargs else "")
        + f"; {e.runs} runs × {e.budget_text}"
        + (
            " (each run ends with the trial in which its steps reach the budget)"
            if e.timesteps is not None
            else ""
        )
        + f"; window {e.window}; seed {e.seed}.",
        "",
        "Cells: mean ± standard deviation over runs [95 % bootstrap interval of the mean]; "
        "IQM, the interquartile mean over runs [95 % stratified bootstrap interval]. "
        f"Rates are over the trailing {e.window}-trial window (mean over the trials so far "
        f"before trial {e.window})."
        + (
            " A checkpoint's rate is over the runs that reach that trial, (k/n) when not all "
            "do; the last trial is each run's own."
            if e.timesteps is not None
            else ""
        ),
        "",
        "## Windowed success rate (%)",
        "",
        "| System | Runs | "
        + " | ".join("last trial" if t == "last" else f"trial {t}" for t in points)
        + " |",
        "|---|---:|" + "---:|" * len(points),
    ]
    for s in e.systems:
        runs = by[(s.label, "success_rate", str(points[0]))].runs
        # A rate of no run (runs > 0): success is unknown for the env, "–".
        unknown = "–" if runs else "NA"
        cells = [_rate_cell(by[(s.label, "success_rate", str(t))], unknown) for t in points]
        lines.append(f"| {_table_text(s.name)} | {runs} | " + " | ".join(cells) + " |")
    thresholds = e.summary.thresholds
    lines += [
        "",
        "## First trial reaching a windowed success rate; final code population"
        if thresholds
        else "## Final code population and exploitation rate",
        "",
    ]
    if thresholds:
        lines += [
            f"A first trial counts only full {e.window}-trial windows; (k/n) = runs that got "
            "there, over which the statistics are taken.",
            "",
        ]
    columns = [f"first to {t * 100:g} %" for t in thresholds]
    columns += ["final code population", "final exploitation rate (%)"]
    lines += [
        "| System | " + " | ".join(columns) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    for s in e.systems:
        cells = []
        for t in thresholds:
            r = by[(s.label, "first_trial_reaching", f"{t:g}")]
            if r.runs == 0:
                cells.append("no data")
            elif r.success_unknown:
                cells.append("–")
            elif r.stat.n == 0:
                cells.append("never")
            else:
                cell = _row_cell(r, digits=0)
                cells.append(cell if r.stat.n == r.runs else f"{cell} ({r.stat.n}/{r.runs})")
        pop = by[(s.label, "final_code_population", e.last_at)]
        expl = by[(s.label, "final_exploitation_rate", e.last_at)]
        cells += [_row_cell(pop, digits=0), _row_cell(expl, 100)]
        lines.append(f"| {_table_text(s.name)} | " + " | ".join(cells) + " |")
    if e.timesteps is not None:
        lines += [
            "",
            f"## Trials and steps per run (budget {e.timesteps} steps)",
            "",
            "| System | trials | steps |",
            "|---|---:|---:|",
        ]
        for s in e.systems:
            cells = [_row_cell(by[(s.label, m, "last")], digits=0) for m in ("trials", "steps")]
            lines.append(f"| {_table_text(s.name)} | " + " | ".join(cells) + " |")
    if e.evaluation is not None:
        lines += _evaluation_markdown(e, by)
    return "\n".join(lines) + "\n"


def _rate_cell(r: SummaryRow, unknown: str) -> str:
    """A success-rate cell; under a step budget, (k/n) when only k of the n runs reach it."""
    if r.reached_runs is None:
        return _row_cell(r, 100, unknown=unknown)
    if r.reached_runs == 0 and r.runs:
        return "not reached"
    cell = _row_cell(r, 100, unknown=unknown)
    return cell if r.stat.n in (0, r.runs) else f"{cell} ({r.stat.n}/{r.runs})"


def _evaluation_markdown(e: Experiment, by: dict) -> list[str]:
    threshold = next((at for (_, metric, at) in by if metric == "eval_steps_to_threshold"), None)
    ev = e.evaluation
    when = (
        f"Every {ev.every} trials"
        if ev.every is not None
        else f"After the trial in which the training steps first reach each multiple of "
        f"{ev.every_steps}"
    )
    lines = [
        "",
        "## Greedy evaluation",
        "",
        f"{when} and after the last, {e.evaluation.episodes} "
        "episodes with exploration off, on evaluation seeds of each run's own. Area: the mean "
        "return over all evaluations (the area under the evaluation curve per evaluation)."
        + (
            f" Steps: environment steps of training before the first evaluation whose mean "
            f"return reaches {threshold}; (k/n) = runs that got there."
            if threshold is not None
            else ""
        ),
        "",
        "| System | final mean return | area under the curve | final success rate (%) |"
        + (" steps to threshold |" if threshold is not None else ""),
        "|---|---:|---:|---:|" + ("---:|" if threshold is not None else ""),
    ]
    at = e.last_at
    for s in e.systems:
        cells = [
            _row_cell(by[(s.label, "eval_return", at)], digits=2),
            _row_cell(by[(s.label, "eval_auc", at)], digits=2),
            _row_cell(by[(s.label, "eval_success_rate", at)], 100),
        ]
        if threshold is not None:
            r = by[(s.label, "eval_steps_to_threshold", threshold)]
            if r.runs == 0:
                cells.append("no data")
            elif r.success_unknown:
                cells.append("–")
            elif r.stat.n == 0:
                cells.append("never")
            else:
                cell = _row_cell(r, digits=0)
                cells.append(cell if r.stat.n == r.runs else f"{cell} ({r.stat.n}/{r.runs})")
        lines.append(f"| {_table_text(s.name)} | " + " | ".join(cells) + " |")
    return lines


def write_summary(
    out: Path, experiment: Experiment, runs: dict[str, list[dict[str, np.ndarray]]] | None = None
) -> tuple[Path, Path]:
    """Write ``summary.csv`` and ``summary.md`` (atomically) from the stored runs."""
    out = Path(out)
    if runs is None:
        runs = load_runs(out, experiment)
    rows = summarize(experiment, runs)
    atomic_write(out / "summary.csv", summary_csv(rows), inside=out)
    atomic_write(out / "summary.md", summary_markdown(experiment, rows), inside=out)
    return out / "summary.csv", out / "summary.md"
