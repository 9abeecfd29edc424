"""The graded polarization candidates on the classic suite and the minefield (docs/classic.md).

    python docs/experiments/graded_polarization.py write DIR [--runs N] [--trials N]
    flfalcon run DIR/<environment>.toml --out OUT/<environment> --workers 1
    python docs/experiments/graded_polarization.py table OUT/<environment> [--first N]
    python docs/experiments/graded_polarization.py suite OUT [OUT ...]

``write`` copies each shipped experiment file (``presets/classic/*.toml`` and ``minefield.toml``)
into DIR with its systems replaced by :data:`CANDIDATES`: ``fl-falcon-polarizedq`` with one or
more of the parameters of :class:`~flfalcon.agents.FalconConfig` that grade its polarization
(``polarization_strength``, ``reward_commit_tolerance``, ``qpolar_scope``, ``polarity_rule``).
``--runs`` and ``--trials`` change the protocol; run k of every system still sees the suite's
environment seeds for run k. ``table`` prints, for each system of an output directory, the mean
over runs of the return of the last ``window`` trials (the suite's "final return"; ``--first N``:
the success rate of the first N trials instead, the minefield's "success at trial N") with a 95 %
bootstrap interval, and the final node count. ``suite`` prints one table over the classic
suite's environments: a row per system found in the output folders (each holding
``<environment>/`` directories) and, with ``--baselines docs/figures/classic/classic_summary.csv``,
the suite's own FL-FALCON-PolarizedQ, TD-FALCON and random play on the same runs. Each final
return is marked ``+`` where its interval lies above random play's (``monte-carlo``) and ``=``
where it overlaps TD-FALCON's or lies above it.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from importlib import resources
from pathlib import Path

import numpy as np
import tomllib

#: label -> overrides of fl-falcon-polarizedq; labels are TOML bare keys (no dots).
CANDIDATES: dict[str, dict] = {
    "polarizedq": {},
    "kappa-01": {"polarization_strength": 0.1},
    "kappa-001": {"polarization_strength": 0.01},
    "kappa-0": {"polarization_strength": 0.0},
    "kappa-05": {"polarization_strength": 0.5},
    "tol-1": {"reward_commit_tolerance": 1.0},
    "tol-01": {"reward_commit_tolerance": 0.1},
    "scope-sa": {"qpolar_scope": "state_action"},
    "kappa-01-tol-1": {"polarization_strength": 0.1, "reward_commit_tolerance": 1.0},
    "kappa-05-tol-1": {"polarization_strength": 0.5, "reward_commit_tolerance": 1.0},
    "kappa-001-tol-1": {"polarization_strength": 0.01, "reward_commit_tolerance": 1.0},
    "kappa-0-tol-1": {"polarization_strength": 0.0, "reward_commit_tolerance": 1.0},
    "sa-tol-1": {"qpolar_scope": "state_action", "reward_commit_tolerance": 1.0},
    "sa-kappa-05-tol-1": {
        "qpolar_scope": "state_action",
        "polarization_strength": 0.5,
        "reward_commit_tolerance": 1.0,
    },
    "adv-kappa-01-tol-1": {
        "polarity_rule": "advantage",
        "polarization_strength": 0.1,
        "reward_commit_tolerance": 1.0,
    },
    "sa-kappa-001-tol-1": {
        "qpolar_scope": "state_action",
        "polarization_strength": 0.01,
        "reward_commit_tolerance": 1.0,
    },
    "adv-kappa-001-tol-1": {
        "polarity_rule": "advantage",
        "polarization_strength": 0.01,
        "reward_commit_tolerance": 1.0,
    },
}
#: The baselines each file keeps beside the candidates.
BASELINES = ("td-falcon", "monte-carlo")


def _shipped() -> list[Path]:
    presets = resources.files("flfalcon.experiments") / "presets"
    classic = sorted(p for p in (presets / "classic").iterdir() if p.name.endswith(".toml"))
    return [Path(str(p)) for p in (*classic, presets / "minefield.toml")]


def _value(v) -> str:
    return str(v).lower() if isinstance(v, bool) else json.dumps(v)


def _checkpoints(listed: str, trials: int) -> str:
    kept = [c for c in listed.replace(" ", "").split(",") if c and int(c) <= trials]
    return f"checkpoints = [{', '.join(kept)}]"


def candidate_file(text: str, labels, runs: int | None, trials: int | None) -> str:
    """An experiment file's text with its systems replaced by ``labels`` and the baselines."""
    head = text[: text.index("\n[systems.") + 1]
    rest = text[text.index("\n[systems.") + 1 :]
    tail_at = min(i for i in (rest.find("\n[[figures]]"), rest.find("\n[summary]")) if i >= 0)
    tail = rest[tail_at + 1 :]
    if runs is not None:
        head = re.sub(r"(?m)^runs = \d+", f"runs = {runs}", head, count=1)
    if trials is not None:
        head = re.sub(r"(?m)^trials = \d+", f"trials = {trials}", head, count=1)
    if trials is not None:  # checkpoints past the last trial would be refused
        tail = re.sub(
            r"(?m)^checkpoints = \[([^\]]*)\]", lambda m: _checkpoints(m[1], trials), tail
        )
    parts = [head]
    for name in BASELINES:
        parts.append(f'[systems.{name}]\npreset = "{name}"\n\n')
    for label in labels:
        body = ", ".join(f"{k} = {_value(v)}" for k, v in CANDIDATES[label].items())
        parts.append(
            f'[systems.{label}]\npreset = "fl-falcon-polarizedq"\nname = "{label}"\n'
            f"overrides = {{ {body} }}\n\n"
        )
    out = "".join(parts) + tail
    tomllib.loads(out)  # a file flfalcon run can read
    return out


def write(folder: Path, labels, runs, trials) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for path in _shipped():
        text = candidate_file(path.read_text(encoding="utf-8"), labels, runs, trials)
        (folder / path.name).write_text(text, encoding="utf-8")
        print(folder / path.name)


def _bootstrap(values, resamples: int = 10000, seed: int = 0) -> tuple[float, float, float]:
    v = np.asarray(values, dtype=float)
    means = v[np.random.default_rng(seed).integers(0, v.size, (resamples, v.size))].mean(axis=1)
    return float(v.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def final_returns(out: Path) -> dict[str, list[float]]:
    """Each system's final return per run (the mean of the last ``window`` trials)."""
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    window = int(manifest["experiment"]["protocol"]["window"])
    found = {}
    for folder in sorted(p for p in (out / "runs").iterdir() if p.is_dir()):
        values = []
        for run in sorted(folder.glob("run-*.csv")):
            with run.open(encoding="utf-8") as f:
                rows = list(csv.DictReader(f))
            values.append(float(np.mean([float(r["episode_return"]) for r in rows[-window:]])))
        if values:
            found[folder.name] = values
    return found


#: The classic suite's environments, in the order of docs/classic.md.
SUITE = (
    "acrobot", "blackjack", "cartpole", "cliffwalking", "frozenlake4x4", "frozenlake8x8",
    "minigrid", "mountaincar", "taxi",
)  # fmt: skip


#: The suite's systems a ``--baselines`` summary CSV adds to the table.
BASELINE_ROWS = ("fl-falcon-polarizedq", "td-falcon", "monte-carlo")


def suite(outs: list[Path], baselines: Path | None = None) -> None:
    """One markdown table: systems by rows, the suite's environments by columns; with
    ``baselines`` (the suite's ``classic_summary.csv``), its final returns of
    :data:`BASELINE_ROWS`, computed from the same runs."""
    cells: dict[str, dict[str, tuple[float, float, float]]] = {}
    runs: dict[str, set[int]] = {}
    if baselines is not None:
        with baselines.open(encoding="utf-8") as f:
            for r in csv.DictReader(f):
                if r["metric"] == "final_return" and r["system"] in BASELINE_ROWS:
                    cell = (float(r["mean"]), float(r["ci_low"]), float(r["ci_high"]))
                    cells.setdefault(r["system"], {})[r["environment"]] = cell
                    runs.setdefault(r["system"], set()).add(int(r["runs"]))
    for env in SUITE:
        for out in outs:
            if not (out / env / "manifest.json").is_file():
                continue
            for label, values in final_returns(out / env).items():
                cells.setdefault(label, {})[env] = _bootstrap(values)
                runs.setdefault(label, set()).add(len(values))
    baseline, reference = cells.get("monte-carlo", {}), cells.get("td-falcon", {})
    print(f"| system | {' | '.join(SUITE)} | above random | as TD-FALCON |")
    print("|---|" + "---:|" * (len(SUITE) + 2))
    for label in sorted(cells, key=lambda x: (x in BASELINE_ROWS, x)):
        row, above, level = [], 0, 0
        for env in SUITE:
            if env not in cells[label]:
                row.append("–")
                continue
            mean, low, high = cells[label][env]
            mark = ""
            if env in baseline and label != "monte-carlo" and low > baseline[env][2]:
                mark += "+"
                above += 1
            if env in reference and label != "td-falcon" and high >= reference[env][1]:
                mark += "="
                level += 1
            row.append(f"{mean:,.2f} [{low:,.2f}, {high:,.2f}]{mark}")
        print(f"| {label} | {' | '.join(row)} | {above} | {level} |")
    print(f"\nRuns per cell: {sorted(set().union(*runs.values())) if runs else []}")


def table(out: Path, first: int | None) -> None:
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    window = int(manifest["experiment"]["protocol"]["window"]) if first is None else first
    what = f"final return (last {window} trials)" if first is None else f"success, trials 1-{first}"
    print(f"| system | runs | {what} | nodes |\n|---|---:|---:|---:|")
    for folder in sorted(p for p in (out / "runs").iterdir() if p.is_dir()):
        values, nodes = [], []
        for run in sorted(folder.glob("run-*.csv")):
            with run.open(encoding="utf-8") as f:
                rows = list(csv.DictReader(f))
            if first is None:
                values.append(np.mean([float(r["episode_return"]) for r in rows[-window:]]))
            else:
                values.append(np.mean([float(r["success"]) for r in rows[:first]]))
            nodes.append(float(rows[-1]["code_population"]))
        if values:
            mean, low, high = _bootstrap(values)
            print(
                f"| {folder.name} | {len(values)} | {mean:.2f} [{low:.2f}, {high:.2f}] | "
                f"{np.mean(nodes):,.0f} |"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("write")
    w.add_argument("folder", type=Path)
    w.add_argument("--runs", type=int)
    w.add_argument("--trials", type=int)
    w.add_argument("--candidates", default=",".join(CANDIDATES))
    t = sub.add_parser("table")
    t.add_argument("out", type=Path)
    t.add_argument("--first", type=int)
    u = sub.add_parser("suite")
    u.add_argument("outs", type=Path, nargs="+")
    u.add_argument("--baselines", type=Path, help="the suite's classic_summary.csv")
    args = parser.parse_args()
    if args.command == "write":
        labels = [c for c in args.candidates.split(",") if c]
        unknown = sorted(set(labels) - set(CANDIDATES))
        if unknown:
            parser.error(f"unknown candidates {unknown}; expected any of {', '.join(CANDIDATES)}")
        write(args.folder, labels, args.runs, args.trials)
    elif args.command == "suite":
        suite(args.outs, args.baselines)
    else:
        table(args.out, args.first)


if __name__ == "__main__":
    main()
