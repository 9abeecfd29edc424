"""The experiment's figures (e.g. the paper's Fig. 3 and Fig. 4), drawn from the run CSVs alone.

Each curve is the mean over runs of the ``window``-trial moving average of one CSV column
[paper §V: "a fixed size window of 100 training iterations ... the mean values based on the 20
runs"]. A curve starts at the first full window, trial ``window`` [choice]: before it the
average would be over fewer trials, a noisier quantity of another meaning, and where the two
meet its slope would break. A run shorter than the window is averaged over all its trials, and
the caption says which window was used. The shaded band is ±1 standard deviation over runs
(``band = "std"``, the default [choice]) or a normal-approximation 95 % interval of the mean,
mean ± 1.96·sd/√n (``band = "ci95"``), clipped to the range the runs span (so a rate's band stays
in [0, 1]); the figure says which.

**A step-budget experiment** (``[protocol] timesteps = N``) is drawn against environment steps,
not trials: its runs end at different trials, and a trial axis would compare them at unequal
experience. At each step count ``s`` a run's value is its moving average at the last trial that
had ended by ``s`` (held until its next trial ends: no value is interpolated between trials),
and the curve is the mean over runs, from the step at which the last run's first full window
ends to ``N``. Every run reaches ``N``, so every point of the curve averages all runs. [choice]
The curves are not cut at the shortest run's trial count instead: the runs that end first are
those with the longest trials, and cutting every run there would hide most of the budget and
compare the systems by trials again. The greedy-evaluation curve of an experiment with a step
budget or ``every_steps`` is drawn against steps the same way, from each run's evaluations,
where every run has been evaluated.

Each system has its own colour and its own line style
(:func:`~flfalcon.experiments.line_styles.line_styles`), so nine curves stay apart in print
and for readers who do not tell colours apart; the legend sits outside the axes, where it
covers no curve.

Drawing uses matplotlib's Agg canvas directly (no pyplot), so it needs no display and leaves a
user's own pyplot state alone.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from flfalcon.experiments.config import Experiment, FigureSpec
from flfalcon.experiments.line_styles import LINE_STYLES, line_colors, line_styles
from flfalcon.experiments.storage import atomic_write
from flfalcon.experiments.summary import held_values, load_runs, moving_mean

__all__ = ["LINE_STYLES", "line_colors", "line_styles", "plot_figure", "plot_figures"]

_BAND_TEXT = {"std": "±1 std over runs", "ci95": "95 % CI of the mean (mean ± 1.96·sd/√n)"}


#: Most points of a curve drawn against environment steps.
MAX_STEP_POINTS = 2000


def _steps_grid(ends: list[np.ndarray], start: float, stop: float) -> np.ndarray:
    """The step counts a curve against steps is read at: every run's trial ends in
    ``[start, stop]`` (where the mean over runs can change), at most :data:`MAX_STEP_POINTS`."""
    points = np.unique(np.concatenate([e[(e >= start) & (e <= stop)] for e in ends] + [[start]]))
    points = np.unique(np.concatenate([points, [stop]]))
    if points.size > MAX_STEP_POINTS:
        points = np.linspace(start, stop, MAX_STEP_POINTS)
    return points


def _band(stack: np.ndarray, band: str):
    """Mean, low and high over the runs (rows) of ``stack``, the band clipped to their range."""
    mean = stack.mean(axis=0)
    if stack.shape[0] < 2:
        return mean, mean, mean
    sd = stack.std(axis=0, ddof=1)
    half = sd if band == "std" else 1.96 * sd / np.sqrt(stack.shape[0])
    lo = np.maximum(mean - half, stack.min(axis=0))
    hi = np.minimum(mean + half, stack.max(axis=0))
    return mean, lo, hi


def curves_by_steps(
    runs: list[dict[str, np.ndarray]], metric: str, window: int, band: str, budget: int
):
    """The runs' ``window``-trial moving means of ``metric`` against environment steps (see the
    module docstring): ``(steps, mean, lo, hi)``, from the step at which the last run's first
    full window ends to ``budget`` (or to that step, if it is later)."""
    ends = [np.cumsum(np.asarray(r["steps"], dtype=np.int64)) for r in runs]
    curves = [moving_mean(r[metric], window) for r in runs]
    start = max(float(e[window - 1]) for e in ends)
    grid = _steps_grid(ends, start, max(float(budget), start))
    stack = np.stack([held_values(e, c, grid) for e, c in zip(ends, curves, strict=True)])
    return (grid, *_band(stack, band))


def _curves(runs: list[dict[str, np.ndarray]], metric: str, window: int, band: str):
    stack = np.stack([moving_mean(r[metric], window) for r in runs])
    mean = stack.mean(axis=0)
    if len(runs) < 2:
        return mean, mean, mean
    sd = stack.std(axis=0, ddof=1)
    half = sd if band == "std" else 1.96 * sd / np.sqrt(len(runs))
    # Clipped to the range the runs span, so a rate's band never leaves [0, 1].
    lo = np.maximum(mean - half, stack.min(axis=0))
    hi = np.minimum(mean + half, stack.max(axis=0))
    return mean, lo, hi


def plot_figure(
    experiment: Experiment,
    figure: FigureSpec,
    runs: dict[str, list[dict[str, np.ndarray]]],
) -> bytes:
    """One figure as PNG bytes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 5.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    scale = 100.0 if figure.percent else 1.0
    n_systems = len(experiment.systems)
    styles = zip(line_colors(n_systems), line_styles(n_systems), strict=True)
    counts, windows, starts = [], set(), []
    by_steps = experiment.timesteps is not None
    for system, (color, style) in zip(experiment.systems, styles, strict=True):
        data = runs.get(system.label, [])
        if not data or not any(np.isfinite(r[figure.metric]).any() for r in data):
            continue  # no runs yet, or a column without meaning for it (NaN): nothing to draw
        counts.append(len(data))
        # The shortest run: under a step budget the runs differ in length.
        n_trials = min(len(r[figure.metric]) for r in data)
        # The window actually used: the experiment's, or the whole run where it is shorter.
        window = max(1, min(experiment.window, n_trials))
        windows.add(window)
        if by_steps:
            x, mean, lo, hi = curves_by_steps(
                data, figure.metric, window, figure.band, experiment.timesteps
            )
            starts.append(x[0])
            drawn = {"drawstyle": "steps-post"}
            fill = {"step": "post"}
        else:
            mean, lo, hi = _curves(data, figure.metric, window, figure.band)
            first = window - 1  # the first full window: no curve over fewer trials before it
            x = np.arange(window, n_trials + 1)
            mean, lo, hi = mean[first:], lo[first:], hi[first:]
            drawn, fill = {}, {}
        ax.plot(
            x,
            mean * scale,
            color=color,
            linestyle=style,
            linewidth=1.5,
            label=system.name,
            **drawn,
        )
        ax.fill_between(x, lo * scale, hi * scale, color=color, alpha=0.12, linewidth=0, **fill)
    if figure.yscale == "log":
        ax.set_yscale("log")  # systems at zero (Monte-Carlo's population) drop out of view
    ax.set_xlabel("Environment steps" if by_steps else "Trial")
    ax.set_ylabel(figure.ylabel)
    if by_steps:
        left = min(starts) if starts else 0
        ax.set_xlim(left, max(experiment.timesteps, left + 1))
    else:
        left = min(windows) if windows else 1
        ax.set_xlim(left, max(experiment.trials, left + 1))  # one point: still a range
    if figure.title:
        ax.set_title(figure.title)
    ax.grid(True, alpha=0.3)
    if counts:
        # Outside the axes, on the right: the legend never covers a curve.
        ax.legend(
            fontsize=8,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            frameon=False,
            handlelength=3.0,
        )
    if not counts:
        n = "no complete runs yet"
    elif len(set(counts)) == 1:
        n = f"{counts[0]} run" + ("s" if counts[0] > 1 else "")
    else:
        n = f"{min(counts)}-{max(counts)} runs per system"
    if not windows:  # nothing drawn (no runs yet, or a column no system has): the file's window
        window_text = f"a {experiment.window}-trial moving window"
    elif len(windows) == 1:
        (w,) = windows
        window_text = (
            f"a {w}-trial moving window, from the first full window (trial {w})"
            if w == experiment.window
            else f"a {w}-trial moving window (the whole run: the experiment's window of "
            f"{experiment.window} trials is longer), from trial {w}"
        )
    else:
        window_text = (
            f"a moving window of {min(windows)}-{max(windows)} trials (the experiment's "
            f"{experiment.window}, or the whole run where shorter), from the first full window"
        )
    if by_steps:  # the trial a full window starts at differs from run to run: no trial named
        window_text = (
            f"a {min(windows)}-trial moving window" if windows else window_text
        ) + f", against environment steps (budget {experiment.timesteps})"
    fig.text(
        0.01,
        0.01,
        f"Mean over {n} of {window_text}. Band: {_BAND_TEXT[figure.band]}, clipped to the "
        "runs' range.",
        fontsize=7,
        color="0.3",
    )
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()


def plot_figures(
    out: Path,
    experiment: Experiment,
    runs: dict[str, list[dict[str, np.ndarray]]] | None = None,
) -> list[Path]:
    """Draw every figure of the experiment into ``out/figures/<name>.png``; return the paths."""
    out = Path(out)
    if runs is None:
        runs = load_runs(out, experiment)
    paths = []
    for figure in experiment.figures:
        path = out / "figures" / f"{figure.name}.png"
        if figure.metric == "eval_return":  # one point per evaluation, not per trial
            from flfalcon.experiments.profiles import eval_curve_png

            atomic_write(path, eval_curve_png(experiment, figure, runs), inside=out)
        else:
            atomic_write(path, plot_figure(experiment, figure, runs), inside=out)
        paths.append(path)
        if figure.profile:
            from flfalcon.experiments.profiles import experiment_profile_png

            path = out / "figures" / f"{figure.name}_profile.png"
            atomic_write(
                path,
                experiment_profile_png(
                    experiment, figure, runs, colors=line_colors(len(experiment.systems))
                ),
                inside=out,
            )
            paths.append(path)
    return paths
