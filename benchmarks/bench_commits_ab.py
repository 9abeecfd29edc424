"""The training step of this checkout against another commit's, both in one process.

Run from the repository root (a git checkout)::

    python benchmarks/bench_commits_ab.py 2125dab                 # minefield, 1,800 + 400 trials
    python benchmarks/bench_commits_ab.py 2125dab --env pursuit --warmup 400 --trials 200

Two processes on this shared machine can differ in speed by up to half, so a change of a few
tens of percent cannot be told from two runs. This script imports both versions into one
process: the commit's ``src/flfalcon`` is taken with ``git archive`` into a temporary folder as a
package named ``flfalcon_ref`` (its imports and its Gymnasium ids rewritten to that name; it
compiles into its own numba cache there). One ``fl-falcon-polarizedq`` agent of each version
trains ``--warmup`` trials on its own copy of the environment (the env class itself, no
Gymnasium wrappers, for both), with the same seeds. Then they take turns, one trial each (this
checkout first in even trials, the commit first in odd ones), for ``--trials`` trials, every act +
observe timed (``_common.time_steps``) and every whole trial (``run_trial``: the environment, the
trial's end, its pruning); garbage collection is off meanwhile. A bit-identical change
makes both agents take the same trials: the script checks the trial records and the network.
Printed: the median and mean µs per step and per trial of each, and the ratios commit / this
checkout (above 1: this checkout is faster). Turns of one trial leave neither agent's arrays in
cache for the other, so both step times are above those of a lone training loop; the ratio is
what counts.
"""

from __future__ import annotations

import argparse
import gc
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

import flfalcon
from _common import time_steps
from flfalcon.experiments.storage import csv_text

ENVS = {  # name: (module, class, constructor arguments as the shipped experiment has them)
    "minefield": ("envs.minefield", "MinefieldEnv", {}),
    "pursuit": (
        "envs.pursuit_evasion_v1",
        "PursuitEvasionV1Env",
        {"size": 16, "mission_steps": 12, "max_shelter_steps": 3, "min_start_range": 4},
    ),
}
PRESET = "fl-falcon-polarizedq"


def import_commit(commit: str, folder: Path):
    """``src/flfalcon`` of ``commit`` as the package ``flfalcon_ref``, imported from ``folder``."""
    archive = folder / "src.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "archive", commit, "src/flfalcon"], stdout=out, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(folder, filter="data")
    package = folder / "flfalcon_ref"
    (folder / "src" / "flfalcon").rename(package)
    for path in package.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        text = re.sub(r"\bflfalcon(?=\.[a-z_])", "flfalcon_ref", text)  # flfalcon.agents ...
        text = re.sub(r"^(\s*)(from|import) flfalcon\b", r"\1\2 flfalcon_ref", text, flags=re.M)
        text = text.replace('"flfalcon/', '"flfalcon-ref/')  # its Gymnasium ids
        path.write_text(text, encoding="utf-8")
    sys.path.insert(0, str(folder))
    import flfalcon_ref

    return flfalcon_ref


def build(package, env_name: str, warmup: int):
    module, name, kwargs = ENVS[env_name]
    env_class = getattr(__import__(f"{package.__name__}.{module}", fromlist=[name]), name)
    env = env_class(**kwargs)
    agent = package.make_agent(PRESET, env, seed=1)
    agent.learn(env, warmup, seed=1)
    return env, agent, time_steps(agent)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("commit", help="the commit to compare with (any git revision)")
    parser.add_argument("--env", choices=sorted(ENVS), default="minefield")
    parser.add_argument("--warmup", type=int, default=1800, help="training trials first")
    parser.add_argument("--trials", type=int, default=400, help="trials timed, turn by turn")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="flfalcon-ab-") as folder:
        reference = import_commit(args.commit, Path(folder))
        runs = {
            "this checkout": build(flfalcon, args.env, args.warmup),
            args.commit: build(reference, args.env, args.warmup),
        }
        per_step = {label: [] for label in runs}
        per_trial = {label: [] for label in runs}
        records = {label: [] for label in runs}
        gc.disable()
        for t in range(args.trials):
            order = list(runs) if t % 2 == 0 else list(runs)[::-1]
            for label in order:
                env, agent, steps = runs[label]
                before = len(steps)
                start = time.perf_counter()
                records[label].append(agent.run_trial(env, args.warmup + t, seed=10_000 + t))
                per_trial[label].append(time.perf_counter() - start)
                per_step[label].extend(steps[before:])
        gc.enable()
    ours, theirs = (runs[label][1] for label in runs)
    same = csv_text(records["this checkout"]) == csv_text(records[args.commit]) and all(
        np.array_equal(a, b)
        for a, b in zip(
            ours.network.get_state().values(), theirs.network.get_state().values(), strict=True
        )
    )
    print(
        f"{PRESET} on {args.env}: {len(per_step['this checkout'])} steps each over {args.trials} "
        f"trials after {args.warmup}, {ours.network.n_nodes} nodes at the end; µs per step"
    )
    print("| version | step median | step mean | trial median | trial mean |")
    print("|---|---:|---:|---:|---:|")
    for label in runs:
        steps, trials = per_step[label], per_trial[label]
        step_median, step_mean = statistics.median(steps), statistics.fmean(steps)
        trial_median, trial_mean = statistics.median(trials), statistics.fmean(trials)
        print(
            f"| {label} | {step_median * 1e6:.1f} | {step_mean * 1e6:.1f} "
            f"| {trial_median * 1e6:.0f} | {trial_mean * 1e6:.0f} |"
        )
    for kind, values in (("step (act + observe)", per_step), ("trial (run_trial)", per_trial)):
        a, b = values["this checkout"], values[args.commit]
        medians = statistics.median(b) / statistics.median(a)
        means = statistics.fmean(b) / statistics.fmean(a)
        print(f"{kind}, {args.commit} / this checkout: medians {medians:.3f}, means {means:.3f}")
    print(f"the same trials and the same network: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
