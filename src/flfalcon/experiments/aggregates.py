"""Aggregate scores over runs and tasks as rliable defines them, on numpy alone.

Scores are a matrix ``scores[n, m]``: run ``n`` of task (environment) ``m``; a 1-D array is one
task. The estimators are those of Agarwal et al., "Deep reinforcement learning at the edge of
the statistical precipice" (NeurIPS 2021), as the ``rliable`` package computes them:

- **IQM** (interquartile mean): the mean of the middle 50 % of all ``runs x tasks`` scores,
  pooled; ``int(0.25 * N)`` scores are cut from each end, as ``scipy.stats.trim_mean`` does.
- **mean** and **median**: of the per-task mean scores.
- **optimality gap**: ``gamma - mean(min(scores, gamma))``, how far the scores fall short of
  ``gamma`` (1 for normalised scores), pooled over runs and tasks.
- **performance profile**: at each threshold ``tau``, the share of all runs whose score is
  above ``tau`` (rliable's score distribution).
- **probability of improvement** ``P(X > Y)``: per task, the chance that a run of ``X`` scores
  above a run of ``Y`` (ties count one half; the Mann-Whitney U statistic over the pairs),
  averaged over tasks.

Every interval is a percentile interval of a **stratified bootstrap**: each resample draws, for
every task on its own, as many runs as the task has, with replacement (rliable's default,
without ``task_bootstrap``). The generator is seeded (``seed`` and a stream of this module), so
the same scores and seed give the same interval bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Estimate",
    "aggregate_estimates",
    "interval_estimate",
    "iqm",
    "mean",
    "median",
    "normalized",
    "optimality_gap",
    "performance_profile",
    "probability_of_improvement",
    "probability_of_improvement_estimate",
]

#: Resamples per chunk of the bootstrap: bounds memory at CHUNK x runs x tasks floats.
_CHUNK = 2000
_STREAM = 0xA66


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its ``level`` (95 %) stratified bootstrap interval."""

    value: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.value:.4g} [{self.low:.4g}, {self.high:.4g}]"


def _matrix(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"scores must be runs x tasks (2-D) or runs (1-D), got shape {x.shape}")
    if x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"scores hold no runs or no tasks (shape {x.shape})")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores hold NaN or infinite values")
    return x


# -- the statistics, on a stack of matrices: shape (..., runs, tasks) -> (...)


def _iqm(x: np.ndarray) -> np.ndarray:
    flat = np.sort(x.reshape(*x.shape[:-2], -1), axis=-1)
    n = flat.shape[-1]
    cut = int(0.25 * n)
    return flat[..., cut : n - cut].mean(axis=-1)


def _mean(x: np.ndarray) -> np.ndarray:
    return x.mean(axis=-2).mean(axis=-1)


def _median(x: np.ndarray) -> np.ndarray:
    return np.median(x.mean(axis=-2), axis=-1)


def _optimality_gap(x: np.ndarray, gamma: float = 1.0) -> np.ndarray:
    return gamma - np.minimum(x, gamma).reshape(*x.shape[:-2], -1).mean(axis=-1)


def iqm(scores) -> float:
    """Interquartile mean of all runs' scores over all tasks (25 % cut from each end)."""
    return float(_iqm(_matrix(scores)))


def mean(scores) -> float:
    """Mean over tasks of each task's mean score."""
    return float(_mean(_matrix(scores)))


def median(scores) -> float:
    """Median over tasks of each task's mean score."""
    return float(_median(_matrix(scores)))


def optimality_gap(scores, gamma: float = 1.0) -> float:
    """``gamma`` less the mean of the scores clipped at ``gamma``."""
    return float(_optimality_gap(_matrix(scores), gamma))


def normalized(scores, low, high) -> np.ndarray:
    """Scores mapped so that ``low`` (e.g. random's) is 0 and ``high`` (e.g. a target) is 1.

    ``low`` and ``high`` are one number or one per task (the last axis).
    """
    x = np.asarray(scores, dtype=np.float64)
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    if np.any(high == low):
        raise ValueError("normalized needs high != low for every task")
    return (x - low) / (high - low)


# -- stratified bootstrap


def _resamples(x: np.ndarray, rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` stratified resamples of ``x`` (runs x tasks): runs drawn per task."""
    runs, tasks = x.shape
    index = rng.integers(0, runs, size=(count, runs, tasks))
    return np.take_along_axis(x[None, :, :], index, axis=1)


def _generator(seed: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), _STREAM])


def _percentiles(values: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    tail = (1.0 - level) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail], axis=0)
    return low, high


def _check(resamples: int, level: float) -> None:
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise ValueError(f"resamples must be a positive integer, got {resamples!r}")
    if not 0 < level < 1:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")


def _bootstrap(
    x: np.ndarray, statistic: Callable[[np.ndarray], np.ndarray], resamples: int, seed: int
) -> np.ndarray:
    """The statistic of each resample, shape (resamples, ...) (chunked to bound memory)."""
    rng = _generator(seed)
    parts, left = [], resamples
    while left:
        count = min(left, _CHUNK)
        parts.append(np.asarray(statistic(_resamples(x, rng, count))))
        left -= count
    return np.concatenate(parts, axis=0)


_STATISTICS = {"iqm": _iqm, "mean": _mean, "median": _median, "optimality_gap": _optimality_gap}


def interval_estimate(
    scores,
    statistic: str = "iqm",
    resamples: int = 10_000,
    seed: int = 0,
    level: float = 0.95,
) -> Estimate:
    """One aggregate (``"iqm"``, ``"mean"``, ``"median"`` or ``"optimality_gap"``) with its
    stratified bootstrap interval. A single run gives a zero-width interval."""
    if statistic not in _STATISTICS:
        raise ValueError(f"statistic must be one of {', '.join(_STATISTICS)}, got {statistic!r}")
    _check(resamples, level)
    x = _matrix(scores)
    f = _STATISTICS[statistic]
    value = float(f(x))
    if x.shape[0] == 1:
        return Estimate(value, value, value)
    low, high = _percentiles(_bootstrap(x, f, resamples, seed), level)
    return Estimate(value, float(low), float(high))


def aggregate_estimates(
    scores, resamples: int = 10_000, seed: int = 0, level: float = 0.95
) -> dict[str, Estimate]:
    """IQM, mean, median and optimality gap, each with its interval, keyed by those names."""
    return {name: interval_estimate(scores, name, resamples, seed, level) for name in _STATISTICS}


def performance_profile(
    scores,
    taus,
    resamples: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The share of runs scoring above each ``tau``: ``(profile, low, high)`` over ``taus``."""
    _check(resamples, level)
    x = _matrix(scores)
    t = np.asarray(taus, dtype=np.float64).ravel()

    def shares(stack: np.ndarray) -> np.ndarray:
        flat = stack.reshape(*stack.shape[:-2], -1)
        return (flat[..., None, :] > t[:, None]).mean(axis=-1)

    profile = shares(x)
    if x.shape[0] == 1:
        return profile, profile.copy(), profile.copy()
    low, high = _percentiles(_bootstrap(x, shares, resamples, seed), level)
    return profile, low, high


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) per stack entry: x (..., runs_x, tasks), y (..., runs_y, tasks)."""
    greater = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    ties = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (greater + 0.5 * ties).mean(axis=-1)


def probability_of_improvement(scores_x, scores_y) -> float:
    """P(X > Y): per task the share of run pairs where X's run scores higher (ties count
    half), averaged over tasks. Both must have the same tasks; their run counts may differ."""
    x, y = _matrix(scores_x), _matrix(scores_y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X has {x.shape[1]} tasks and Y has {y.shape[1]}; they must match")
    return float(_improvement(x, y))


def probability_of_improvement_estimate(
    scores_x, scores_y, resamples: int = 2000, seed: int = 0, level: float = 0.95
) -> Estimate:
    """:func:`probability_of_improvement` with its interval: X and Y resampled independently,
    each stratified by task."""
    _check(resamples, level)
    x, y = _matrix(scores_x), _matrix(scores_y)
    value = probability_of_improvement(x, y)
    rng = _generator(seed)
    values, left = [], resamples
    # Fewer per chunk: the pairs take runs_x x runs_y x tasks per resample.
    chunk = max(1, min(_CHUNK, 2_000_000 // max(1, x.shape[0] * y.shape[0] * x.shape[1])))
    while left:
        count = min(left, chunk)
        values.append(_improvement(_resamples(x, rng, count), _resamples(y, rng, count)))
        left -= count
    low, high = _percentiles(np.concatenate(values), level)
    if math.isnan(value):  # pragma: no cover - finite inputs give a finite value
        return Estimate(value, math.nan, math.nan)
    return Estimate(value, float(low), float(high))
