"""The tuned-against-default comparison's table and performance-profile figure.

Reads the result directories of ``docs/experiments/tuning/tuned-*.toml`` (each run with
``flfalcon run FILE --out docs/results/tuning/<name>``) and of the equal-step comparisons
``docs/experiments/comparison/*.toml`` (``--out docs/results/comparison/<name>``), and writes

- ``docs/results/tuning/comparison.md``: per environment and system, the final greedy return
  (the last evaluation's mean over 10 episodes) as IQM [95 % stratified bootstrap interval],
  the environment steps of training before the first evaluation reaching Gymnasium's
  ``reward_threshold`` (runs that reach it / runs), the final code population and the CPU
  seconds per run, with the exploitation rate of the last window (the share of steps acted
  from a node rather than explored: where it is high and the return low, the states a node
  covers are too coarse, not too few);
- ``docs/figures/tuning_profile.png``: the performance profile over the trial-budget
  directories' environments, on scores normalised per environment so that the random policy's
  mean final greedy return is 0 and the best system's mean is 1 (a step-budget comparison has
  its own profile in its ``figures/``).

Usage:
    python docs/experiments/tuning/report.py docs/results/tuning/tuned-*
    python docs/experiments/tuning/report.py docs/results/comparison/* --no-studies \
        --out docs/results/comparison/report.md --title "At equal environment steps"
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flfalcon.experiments import experiment_of
from flfalcon.experiments.aggregates import interval_estimate
from flfalcon.experiments.profiles import profile_png
from flfalcon.experiments.storage import atomic_write, read_run_log
from flfalcon.experiments.summary import eval_threshold, load_runs, steps_to_eval_threshold

RESAMPLES = 10_000
#: A second threshold to count steps to: the CartPole floor of a mean greedy return of 195.
FLOORS = {"CartPole-v1": 195.0}
#: The greedy success rate the steps are counted to on the paper's domains, which have no
#: reward_threshold (elsewhere 90 % may be out of any policy's reach: Blackjack's best is
#: below 50 %).
SUCCESS = 0.9
PAPER_DOMAINS = (
    "flfalcon/Minefield-v0",
    "flfalcon/PursuitEvasion-v0",
    "flfalcon/PursuitEvasion-v1",
)


def _fmt(e, digits=1) -> str:
    return f"{e.value:.{digits}f} [{e.low:.{digits}f}, {e.high:.{digits}f}]"


def _steps_to_success(d, rate: float) -> int | None:
    """Steps before the first evaluation whose greedy success rate reaches ``rate``."""
    hits = np.flatnonzero(d["eval_success_rate"] >= rate)
    return int(d["eval_steps"][hits[0]]) if hits.size else None


def _reach(data, threshold: float, success: bool = False) -> str:
    count = _steps_to_success if success else steps_to_eval_threshold
    steps = [count(d, threshold) for d in data]
    hit = [v for v in steps if v is not None]
    return f"{np.mean(hit):,.0f} ({len(hit)}/{len(data)})" if hit else f"never (0/{len(data)})"


def _numbers(text: str, digits: int = 3) -> str:
    """Space-separated numbers of trials.csv, each to ``digits`` significant digits (0: an
    integer)."""
    return " ".join(
        f"{float(v):.0f}" if digits == 0 else f"{float(v):.{digits}g}" for v in text.split()
    )


def studies_table(root: Path = Path("docs/results/tuning")) -> list[str]:
    """One row per committed study: its budget, best objective and most important parameters."""
    import csv

    lines = [
        "## The studies",
        "",
        "Objective: the mean over 3 sweep seeds of the area under the greedy-evaluation curve "
        "(the mean of the evaluations' mean returns; 5 greedy episodes per evaluation, 10 "
        "evaluations per run). Nodes and final greedy returns are the best trial's, per seed.",
        "",
        "| study | trials (complete / pruned / failed) | run length | best objective | "
        "best trial's final greedy returns | its nodes | most important parameters |",
        "|---|---:|---:|---:|---|---|---|",
    ]
    for folder in sorted(p for p in root.iterdir() if (p / "trials.csv").exists()):
        with (folder / "trials.csv").open() as f:
            rows = list(csv.DictReader(f))
        states = [r["state"] for r in rows]
        complete = [r for r in rows if r["state"] == "COMPLETE"]
        if not complete:
            continue
        best = max(complete, key=lambda r: float(r["value"]))
        importances = []
        if (folder / "importances.csv").exists():
            with (folder / "importances.csv").open() as f:
                importances = [
                    f"{r['parameter']} {float(r['importance']):.2f}"
                    for r in list(csv.DictReader(f))[:3]
                ]
        lines.append(
            f"| {folder.name} | {states.count('COMPLETE')} / {states.count('PRUNED')} / "
            f"{states.count('FAIL')} | {best['last_checkpoint']} trials | "
            f"{float(best['value']):.3g} | {_numbers(best['seed_final_returns'])} | "
            f"{_numbers(best['final_code_population'], 0)} | {', '.join(importances) or '–'} |"
        )
    return lines + [""]


def main(folders: list[str], out_file: Path, title: str, studies: bool) -> None:
    lines = [
        f"# {title}",
        "",
        "Final greedy return: the mean return of 10 greedy episodes after the last training "
        "trial, as the IQM over runs [95 % stratified bootstrap interval]. Steps: environment "
        "steps of training before the first greedy evaluation whose mean return reaches "
        "Gymnasium's reward_threshold (mean over the runs that reach it; k/n runs). CPU: "
        "seconds of one run, evaluation included (mean).",
        "",
    ]
    normalised: dict[str, list[np.ndarray]] = {}
    names: dict[str, str] = {}
    for folder in folders:
        out = Path(folder)
        experiment = experiment_of(out)
        runs = load_runs(out, experiment)
        log = read_run_log(out)
        threshold = eval_threshold(experiment)
        floor = FLOORS.get(experiment.env_id)
        # The paper's domains have no reward_threshold; their measure is the success rate, so
        # the steps are counted to a greedy success rate of 90 %, as docs/deep-rl.md counts
        # the training success rate.
        by_success = experiment.env_id in PAPER_DOMAINS and all(
            np.isfinite(d["eval_success_rate"]).all() for s in experiment.systems
            for d in runs[s.label]
        )  # fmt: skip
        kwargs = f" {experiment.env_kwargs}" if experiment.env_kwargs else ""
        lines += [
            f"## {experiment.env_id}{kwargs}",
            "",
            f"{experiment.runs} runs x {experiment.budget_text}, seed {experiment.seed}; "
            + (
                f"reward_threshold {threshold:g}."
                if threshold is not None
                else f"no reward_threshold: steps to a greedy success rate of {SUCCESS:.0%}."
                if by_success
                else "no threshold."
            ),
            "",
            "| system | final greedy return, IQM | "
            + ("final greedy success (%), IQM | steps to 90 % success | " if by_success else "")
            + ("steps to threshold | " if not by_success else "")
            + (f"steps to {floor:g} | " if floor is not None else "")
            + "code population | exploitation (%) | steps in all | CPU s per run |",
            "|---|---:|---:|---:|---:|---:|---:|"
            + ("---:|" if floor is not None else "")
            + ("---:|" if by_success else ""),
        ]
        finals = {}
        for s in experiment.systems:
            data = runs[s.label]
            if not data:
                continue
            final = np.array([d["eval_return"][-1] for d in data])
            finals[s.label] = final
            names[s.label] = s.name
            e = interval_estimate(final, "iqm", RESAMPLES, experiment.seed)
            reach = "–" if threshold is None else _reach(data, threshold)
            if by_success:
                rates = np.array([100 * d["eval_success_rate"][-1] for d in data])
                rate = interval_estimate(rates, "iqm", RESAMPLES, experiment.seed)
                reach = f"{_fmt(rate, 1)} | {_reach(data, SUCCESS, success=True)}"
            if floor is not None:
                reach += f" | {_reach(data, floor)}"
            population = [d["code_population"][-1] for d in data]
            population = [p for p in population if math.isfinite(p)]
            cpu = [
                r["cpu_seconds"] for (label, _), r in log.items() if label == s.label
                if isinstance(r.get("cpu_seconds"), float | int)
            ]  # fmt: skip
            total = np.mean([d["steps"].sum() for d in data])
            exploit = [d["exploitation_rate"][-experiment.window :].mean() for d in data]
            exploit = [x for x in exploit if math.isfinite(x)]
            lines.append(
                f"| {s.name} | {_fmt(e, 2)} | {reach} | "
                + (f"{np.mean(population):,.0f}" if population else "–")
                + (f" | {100 * np.mean(exploit):.1f}" if exploit else " | –")
                + f" | {total:,.0f} | {np.mean(cpu):.1f} |"
            )
        lines.append("")
        random = finals.get("monte-carlo")
        if random is not None and experiment.timesteps is None:
            low = float(np.mean(random))
            high = max(float(np.mean(v)) for v in finals.values())
            if high > low:
                for label, v in finals.items():
                    normalised.setdefault(label, []).append((v - low) / (high - low))
    if studies:
        lines += studies_table()
    atomic_write(out_file, "\n".join(lines) + "\n")
    if normalised:
        # Every system over the environments it ran on: one pooled set of normalised runs.
        scores = {names[k]: np.concatenate(v) for k, v in normalised.items()}
        png = profile_png(
            scores,
            xlabel="τ: final greedy return, normalised per environment (random 0, best mean 1)",
            title="Tuned against default FALCON: performance profile",
            note="Pooled over the environments each system ran on. Band: 95 % stratified "
            "bootstrap interval.",
        )
        atomic_write(Path("docs/figures/tuning_profile.png"), png)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="+")
    parser.add_argument("--out", type=Path, default=Path("docs/results/tuning/comparison.md"))
    parser.add_argument(
        "--title", default="Tuned against default: final greedy return, steps to threshold, CPU"
    )
    parser.add_argument("--no-studies", action="store_true", help="leave out the studies' table")
    args = parser.parse_args()
    main(args.folders, args.out, args.title, not args.no_studies)
