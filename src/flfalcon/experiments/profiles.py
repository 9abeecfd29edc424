"""Performance profiles: the share of runs whose final score is above each threshold.

A figure with ``profile = true`` in its ``[[figures]]`` table is drawn a second time as
``figures/<name>_profile.png``: for each system, the run score distribution of rliable (the
share of runs scoring above ``tau``, :func:`~flfalcon.experiments.aggregates.performance_profile`)
against ``tau``, with its 95 % stratified bootstrap band. A run's score is the figure's metric
over the last ``window`` trials (the greedy evaluation's mean return at the last checkpoint
when the figure's metric is ``eval_return``).
"""

from __future__ import annotations

import io

import numpy as np

from flfalcon.experiments.aggregates import performance_profile
from flfalcon.experiments.line_styles import line_colors

__all__ = [
    "eval_curve_png",
    "experiment_profile_png",
    "final_scores",
    "plot_performance_profile",
    "profile_png",
]

#: Thresholds drawn between the lowest and the highest score.
PROFILE_POINTS = 101
PROFILE_RESAMPLES = 2000


def final_scores(runs: list[dict[str, np.ndarray]], metric: str, window: int) -> np.ndarray:
    """Each run's final score: the mean of ``metric`` over its last ``window`` trials, or, for
    ``eval_return``, the last greedy evaluation's mean return."""
    rows = 1 if metric == "eval_return" else window
    scores = [float(np.mean(np.asarray(r[metric], dtype=float)[-rows:])) for r in runs]
    return np.asarray([s for s in scores if np.isfinite(s)], dtype=float)


def plot_performance_profile(
    ax,
    scores: dict[str, np.ndarray],
    colors: list | None = None,
    taus: np.ndarray | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Draw each system's profile on matplotlib axes ``ax``; ``scores`` maps a legend name to
    its runs' scores (1-D, or runs x tasks of normalised scores). Returns the thresholds."""
    present = {name: np.asarray(s, dtype=float) for name, s in scores.items() if np.size(s)}
    if taus is None:
        values = np.concatenate([s.ravel() for s in present.values()]) if present else [0.0, 1.0]
        low, high = float(np.min(values)), float(np.max(values))
        if high == low:
            low, high = low - 0.5, high + 0.5
        taus = np.linspace(low, high, PROFILE_POINTS)
    colors = colors or [f"C{i}" for i in range(len(scores))]
    for (name, s), color in zip(scores.items(), colors, strict=False):
        if name not in present:
            continue
        profile, lo, hi = performance_profile(s, taus, PROFILE_RESAMPLES, seed)
        ax.plot(taus, profile, color=color, linewidth=1.4, label=name)
        ax.fill_between(taus, lo, hi, color=color, alpha=0.15, linewidth=0)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("Fraction of runs with score > τ")
    ax.grid(True, alpha=0.3)
    if present:
        ax.legend(fontsize=8, loc="best")
    return taus


def profile_png(
    scores: dict[str, np.ndarray],
    xlabel: str,
    title: str = "",
    note: str = "",
    colors: list | None = None,
    seed: int = 0,
) -> bytes:
    """A performance-profile figure as PNG bytes (matplotlib's Agg canvas, no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 5.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    plot_performance_profile(ax, scores, colors, seed=seed)
    ax.set_xlabel(xlabel)
    if title:
        ax.set_title(title)
    fig.text(
        0.01,
        0.01,
        note or "Band: 95 % stratified bootstrap interval over runs.",
        fontsize=7,
        color="0.3",
    )
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()


def experiment_profile_png(
    experiment, figure, runs: dict[str, list[dict[str, np.ndarray]]], colors: list | None = None
):
    """The performance profile of ``figure``'s metric over an experiment's systems.

    ``colors`` are the systems' line colours, as the caller's learning-curve figure draws them
    (passed in so that this module does not import the plotting module that imports it).
    """
    scale = 100.0 if figure.percent else 1.0
    scores = {
        s.label: final_scores(runs.get(s.label, []), figure.metric, experiment.window) * scale
        for s in experiment.systems
    }
    named = {s.name: scores[s.label] for s in experiment.systems}
    counts = sorted({len(v) for v in named.values() if len(v)})
    n = f"{counts[0]}" if len(counts) == 1 else "-".join(map(str, counts[:: len(counts) - 1]))
    return profile_png(
        named,
        xlabel=f"τ: {figure.ylabel}, mean of each run's last {experiment.window} trials",
        title=(figure.title + ": performance profile") if figure.title else "Performance profile",
        note=f"Over {n or 0} runs per system. Band: 95 % stratified bootstrap interval.",
        colors=colors,
        seed=experiment.seed,
    )


def _eval_by_steps(data: list[dict[str, np.ndarray]]):
    """The runs' evaluation returns against training steps, where every run has been evaluated
    (from the latest first evaluation to the earliest last): ``(steps, runs x points)``, each
    run's value that of its last evaluation by then."""
    from flfalcon.experiments.summary import held_values

    start = max(int(d["eval_steps"][0]) for d in data)
    stop = max(start, min(int(d["eval_steps"][-1]) for d in data))
    grid = np.unique(
        np.concatenate(
            [d["eval_steps"][(d["eval_steps"] >= start) & (d["eval_steps"] <= stop)] for d in data]
            + [[start, stop]]
        )
    ).astype(float)
    return grid, np.stack([held_values(d["eval_steps"], d["eval_return"], grid) for d in data])


def eval_curve_png(experiment, figure, runs: dict[str, list[dict[str, np.ndarray]]]) -> bytes:
    """The greedy evaluation's mean return against training trials: the mean over runs, the
    band +-1 standard deviation (``band = "std"``) or the 95 % interval of the mean.

    Under a step budget, or with ``every_steps``, the runs' evaluations fall at trials (and
    steps) of their own: the curve is drawn against training steps instead, each run holding the
    return of its last evaluation, over the steps where every run has been evaluated.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ev = experiment.evaluation
    by_steps = experiment.timesteps is not None or ev.every_steps is not None

    fig = Figure(figsize=(8, 5.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    counts = []
    for system, color in zip(experiment.systems, line_colors(len(experiment.systems)), strict=True):
        data = runs.get(system.label, [])
        if not data:
            continue
        counts.append(len(data))
        if by_steps:
            x, stack = _eval_by_steps(data)
            drawn, fill = {"drawstyle": "steps-post"}, {"step": "post"}
        else:
            x = data[0]["eval_trial"]
            stack = np.stack([d["eval_return"] for d in data])
            drawn, fill = {"marker": "."}, {}
        mean = stack.mean(axis=0)
        ax.plot(x, mean, color=color, linewidth=1.4, label=system.name, **drawn)
        if len(data) > 1:
            sd = stack.std(axis=0, ddof=1)
            half = sd if figure.band == "std" else 1.96 * sd / np.sqrt(len(data))
            ax.fill_between(
                x, mean - half, mean + half, color=color, alpha=0.15, linewidth=0, **fill
            )
    ax.set_xlabel("Training steps" if by_steps else "Training trial")
    ax.set_ylabel(figure.ylabel)
    if by_steps:
        ax.set_xlim(left=0)
    else:
        ax.set_xlim(0, experiment.trials)
    if figure.title:
        ax.set_title(figure.title)
    ax.grid(True, alpha=0.3)
    if counts:
        ax.legend(fontsize=8, loc="best")
    band = "±1 std over runs" if figure.band == "std" else "95 % CI of the mean"
    every = f"{ev.every} trials" if ev.every is not None else f"{ev.every_steps} steps"
    fig.text(
        0.01,
        0.01,
        f"Greedy evaluation every {every}: mean return of {ev.episodes} episodes "
        f"with exploration off, averaged over {max(counts, default=0)} runs"
        + (", each held until the next" if by_steps else "")
        + f". Band: {band}.",
        fontsize=7,
        color="0.3",
    )
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()
