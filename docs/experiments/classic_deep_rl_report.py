"""The numbers and figures of docs/deep-rl-classic.md: SB3 learners against the classic suite.

For CartPole-v1, MountainCar-v0 and Acrobot-v1 this reads

- the SB3 runs of ``docs/experiments/classic-vs-deep-rl-<env>.toml`` from ``SB3_DIR/<env>/``,
- the suite's runs (FALCON systems, Monte-Carlo) of
  ``src/flfalcon/experiments/presets/classic/<env>.toml`` from ``CLASSIC_DIR/<env>/``,

keeps for every system only the runs k <= ``--runs`` that every SB3 learner has completed (so
each row is over the same environment seeds; the script checks ``env_seed`` in the run logs),
and prints a
markdown table per environment: the final return (mean of each run's last ``window`` trials),
the first trial and the environment steps at which the ``window``-trial mean return first
reaches Gymnasium's ``reward_threshold`` (``first_trial_reaching_return``), and the CPU and wall
seconds per run (``runs.jsonl``). It also writes ``FIG_DIR/<env>.png``: the moving mean return
against trials and against environment steps, ±1 standard deviation over runs.

    python docs/experiments/classic_deep_rl_report.py results/sb3c results/classic \
        docs/figures/deep-rl/classic
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from flfalcon.experiments.classic import (
    curves_by_steps,
    first_trial_reaching_return,
    reward_threshold,
)
from flfalcon.experiments.config import load_experiment
from flfalcon.experiments.storage import read_run, read_run_log, stored_runs, verify_run
from flfalcon.experiments.summary import describe, moving_mean

HERE = Path(__file__).resolve().parent
CLASSIC = HERE.parent.parent / "src" / "flfalcon" / "experiments" / "presets" / "classic"
ENVS = ("cartpole", "mountaincar", "acrobot")


def complete_runs(folder: Path, experiment, label: str) -> dict[int, dict]:
    """Run k -> {"data": columns, "record": run-log record}, complete and verified runs only."""
    records = read_run_log(folder)
    out = {}
    for k, path in stored_runs(folder, label):
        record = records.get((label, k))
        if k > experiment.runs or record is None:
            continue
        if verify_run(path, experiment.trials, record) is None:
            out[k] = {"data": read_run(path), "record": record}
    return out


def stat_text(values: list[float], runs: int, resamples: int, seed: int, digits: int) -> str:
    if not values:
        return f"never (0/{runs})"
    s = describe(values, resamples, seed)
    spread = "" if math.isnan(s.std) else f" ± {s.std:,.{digits}f}"
    text = f"{s.mean:,.{digits}f}{spread} [{s.ci_low:,.{digits}f}, {s.ci_high:,.{digits}f}]"
    return text + (f" ({len(values)}/{runs})" if len(values) != runs else "")


def report(env: str, sb3_dir: Path, classic_dir: Path, fig_dir: Path, max_runs: int) -> None:
    mine = load_experiment(HERE / f"classic-vs-deep-rl-{env}.toml")
    suite = load_experiment(CLASSIC / f"{env}.toml")
    assert (mine.env_id, mine.trials, mine.window, mine.seed) == (
        suite.env_id,
        suite.trials,
        suite.window,
        suite.seed,
    )
    threshold = reward_threshold(mine)
    systems = []  # (label, name, runs by k)
    for s in mine.systems:
        systems.append((s.label, s.name, complete_runs(sb3_dir / env, mine, s.label)))
    common = {k for k in set.intersection(*(set(r) for _, _, r in systems)) if k <= max_runs}
    falcon_complete = True
    for s in suite.systems:
        runs = complete_runs(classic_dir / env, suite, s.label)
        falcon_complete &= common <= set(runs)
        systems.append((s.label, s.name, runs))
    ks = sorted(common)
    # Same seeds: run k of every system has the same environment seed.
    for k in ks:
        seeds = {r[k]["record"]["env_seed"] for _, _, r in systems if k in r}
        assert len(seeds) == 1, (env, k, seeds)
    w, res, seed = mine.window, mine.summary.bootstrap_resamples, mine.seed
    print(f"### {mine.env_id}\n")
    print(
        f"Runs k = {', '.join(map(str, ks))} of every system ({len(ks)} runs, the same "
        f"environment seeds), {mine.trials} trials, window {w}, reward_threshold {threshold:g}."
        + ("" if falcon_complete else " Some suite systems lack some of these runs (see Runs).")
        + "\n"
    )
    print(
        "| system | runs | final return | first trial to threshold | steps to threshold "
        "| steps in all | CPU s per run | wall s per run |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    curves = []
    for _label, name, runs in systems:
        chosen = [runs[k] for k in ks if k in runs]
        if not chosen:
            print(f"| {name} | 0 | no runs yet | | | | | |")
            continue
        n = len(chosen)
        final, first, steps, total, cpu, wall = [], [], [], [], [], []
        for r in chosen:
            d = r["data"]
            final.append(float(d["episode_return"][-w:].mean()))
            t = first_trial_reaching_return(d["episode_return"], threshold, w)
            if t is not None:
                first.append(float(t))
                steps.append(float(d["steps"][:t].sum()))
            total.append(float(d["steps"].sum()))
            cpu.append(float(r["record"]["cpu_seconds"]))
            wall.append(float(r["record"]["seconds"]))
        cells = [
            stat_text(final, n, res, seed, 1),
            stat_text(first, n, res, seed, 0),
            stat_text(steps, n, res, seed, 0),
            stat_text(total, n, res, seed, 0),
            stat_text(cpu, n, res, seed, 1),
            stat_text(wall, n, res, seed, 1),
        ]
        print(f"| {name} | {n} | " + " | ".join(cells) + " |")
        curves.append((name, [r["data"] for r in chosen]))
    print()
    plot(mine, threshold, curves, len(ks), fig_dir / f"{env}.png")


def plot(experiment, threshold, curves, n_runs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (by_trial, by_step) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    w = experiment.window
    for name, data in curves:
        c = np.array([moving_mean(d["episode_return"], w) for d in data])
        mean, std = c.mean(axis=0), c.std(axis=0)
        trials = np.arange(1, c.shape[1] + 1)
        style = "-" if "SB3" in name else "--"
        (line,) = by_trial.plot(trials, mean, style, label=name, lw=1.4)
        by_trial.fill_between(trials, mean - std, mean + std, color=line.get_color(), alpha=0.12)
        grid, m, s = curves_by_steps(data, c)
        by_step.plot(grid, m, style, color=line.get_color(), lw=1.4)
        by_step.fill_between(grid, m - s, m + s, color=line.get_color(), alpha=0.12)
    for ax in (by_trial, by_step):
        ax.axhline(threshold, color="grey", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
    by_trial.set_xlabel("trial")
    by_step.set_xlabel("environment steps (each line up to its shortest run)")
    by_trial.set_ylabel(f"return ({w}-trial moving mean)")
    by_trial.legend(fontsize=8)
    fig.suptitle(
        f"{experiment.env_id}: SB3 (rl-zoo3 values) and the classic suite, "
        f"{n_runs} runs, ±1 std; dotted: reward_threshold"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sb3_dir", type=Path)
    p.add_argument("classic_dir", type=Path)
    p.add_argument("fig_dir", type=Path)
    p.add_argument("--envs", default=",".join(ENVS))
    p.add_argument("--runs", type=int, default=10, help="only runs 1..RUNS (default 10)")
    a = p.parse_args()
    for env in a.envs.split(","):
        report(env, a.sb3_dir, a.classic_dir, a.fig_dir, a.runs)


if __name__ == "__main__":
    main()
