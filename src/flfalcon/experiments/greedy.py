"""Periodic greedy evaluation of a run: every ``every`` trials (or every ``every_steps``
environment steps), ``episodes`` episodes with exploration off, on evaluation seeds of the
run's own.

An experiment file asks for it with an ``[evaluation]`` table::

    [evaluation]
    every = 10          # trials between two evaluations (the last trial is always evaluated)
    episodes = 10       # greedy episodes per evaluation

or, to evaluate by experience rather than by episodes, ``every_steps = 5000`` in place of
``every``: the run is evaluated after the trial in which its training steps first reach each
multiple of 5,000 (a trial is never cut, so the evaluation comes at the end of that trial, and a
trial that passes two multiples gives one evaluation), and after its last trial (under a step
budget, the trial in which the steps reach the budget). Each row records the trial and the
steps at which it was taken.

Each evaluation runs :func:`flfalcon.evaluate_policy` (``deterministic=True``) on a second
environment made like the training one, on a copy of the agent, so the training run is the
same with or without evaluation, bit for bit: the copy's encoder may widen its running bounds
and its generator may move, the trained agent's never do. Episode ``i`` of every evaluation of
run ``k`` resets with seed ``eval_seed(k) + i``: the same episodes at every checkpoint, so the
curve shows the agent changing rather than the episodes. ``eval_seed`` comes from the
experiment seed by a stream of its own (:func:`evaluation_seed`), never the training seeds.

The results are stored beside the run's training CSV as ``runs/<system>/eval-<k>.csv``, one row
per evaluation (:data:`EVAL_FIELDS`), with its checksum and the final mean return in
``runs.jsonl``.

On an environment whose seeded reset draws a new world (the Minefield with
``layout="per_run"``), each evaluation episode plays a world of its own: it measures how the
learned policy does on new layouts, not on the one it learned.
"""

from __future__ import annotations

import copy
import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from flfalcon.agents.evaluation import evaluate_policy
from flfalcon.experiments.config import EvaluationSpec

__all__ = [
    "EVAL_FIELDS",
    "EvaluationSpec",
    "area_under_curve",
    "eval_csv_text",
    "eval_path",
    "evaluate_greedy",
    "evaluation_seed",
    "read_eval",
]

EVAL_FIELDS = (
    "trial",
    "steps",
    "episodes",
    "mean_return",
    "std_return",
    "min_return",
    "max_return",
    "success_rate",
    "mean_length",
)
_EVAL_STREAM = 2


def evaluation_seed(seed: int, run: int, training_seeds: tuple[int, ...] = (), episodes: int = 1):
    """The first evaluation seed of run ``run`` (1-based) of an experiment with seed ``seed``.

    ``SeedSequence(entropy=seed, spawn_key=(run, 2, j))`` for the first ``j = 0, 1, ...`` whose
    ``episodes`` seeds ``s .. s + episodes - 1`` hold none of ``training_seeds``.
    """
    for j in range(1000):
        sequence = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(run), _EVAL_STREAM, j))
        s = int(sequence.generate_state(1, dtype=np.uint32)[0])
        if not any(s <= t < s + episodes for t in training_seeds):
            return s
    raise RuntimeError("no evaluation seed disjoint from the training seeds")  # pragma: no cover


def eval_path(out: Path, label: str, run: int) -> Path:
    return Path(out) / "runs" / label / f"eval-{run}.csv"


def _snapshot(agent):
    """A copy to evaluate: flfalcon's own agents are copied, so evaluating them changes
    nothing of the trained agent; an adapter's learner (SB3) predicts without changing."""
    if type(agent).__module__.startswith("flfalcon.agents.") and not type(
        agent
    ).__module__.endswith("sb3_adapter"):
        return copy.deepcopy(agent)
    return agent


def evaluate_greedy(agent, env, episodes: int, seed: int, trial: int, steps: int) -> dict:
    """One evaluation row: ``episodes`` greedy episodes of a copy of ``agent`` on ``env``."""
    returns, lengths, successes = evaluate_policy(
        _snapshot(agent),
        env,
        n_eval_episodes=episodes,
        deterministic=True,
        seed=seed,
        return_episode_rewards=True,
    )
    known = [bool(s) for s in successes if s is not None]
    r = np.asarray(returns, dtype=float)
    return {
        "trial": int(trial),
        "steps": int(steps),
        "episodes": len(returns),
        "mean_return": float(r.mean()),
        "std_return": float(r.std()),
        "min_return": float(r.min()),
        "max_return": float(r.max()),
        "success_rate": float(np.mean(known)) if known else math.nan,
        "mean_length": float(np.mean(lengths)),
    }


def eval_csv_text(rows: list[dict]) -> str:
    """The evaluation CSV (floats by ``repr``, so the same numbers give the same bytes)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(EVAL_FIELDS)
    for row in rows:
        writer.writerow(
            [
                str(int(row[k])) if k in ("trial", "steps", "episodes") else repr(float(row[k]))
                for k in EVAL_FIELDS
            ]
        )
    return buffer.getvalue()


def read_eval(path: str | Path) -> dict[str, np.ndarray]:
    """An evaluation CSV as columns (``trial``, ``steps``, ``episodes`` as int, the rest float).

    Raises :class:`~flfalcon.experiments.storage.DamagedFile` naming the file if it is not one.
    """
    from flfalcon.experiments.storage import DamagedFile

    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None or tuple(header) != EVAL_FIELDS:
                raise ValueError(f"header is {header}, expected {list(EVAL_FIELDS)}")
            rows = list(reader)
        if any(len(row) != len(EVAL_FIELDS) for row in rows):
            raise ValueError(f"a line does not hold {len(EVAL_FIELDS)} fields")
        columns = list(zip(*rows, strict=True)) if rows else [()] * len(EVAL_FIELDS)
        out: dict[str, Any] = {}
        for name, values in zip(EVAL_FIELDS, columns, strict=True):
            kind = np.int64 if name in ("trial", "steps", "episodes") else np.float64
            out[name] = np.array(values, dtype=kind)
    except (ValueError, csv.Error, UnicodeDecodeError) as e:
        raise DamagedFile(f"{path}: damaged ({e})") from None
    return out


def area_under_curve(mean_returns) -> float:
    """The area under a greedy-evaluation curve, per checkpoint: the mean of the evaluations'
    mean returns (with checkpoints every ``every`` trials this is the area over the trials,
    divided by their number, up to the last checkpoint's share)."""
    r = np.asarray(mean_returns, dtype=float)
    return float(r.mean()) if r.size else math.nan
