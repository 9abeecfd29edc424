"""Figures that read: distinct colours and line styles, the legend outside the axes, the window
actually used in the caption, and curves that start at the first full window."""

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.colors import to_hex

from flfalcon.experiments import parse_experiment
from flfalcon.experiments.plotting import line_colors, line_styles, plot_figure


def experiment_of(n_systems: int, trials: int = 30, window: int = 10):
    return parse_experiment(
        {
            "name": "figures",
            "environment": {"id": "flfalcon/Minefield-v0"},
            "protocol": {"runs": 2, "trials": trials, "window": window, "seed": 1},
            "systems": {
                f"s{i}": {"preset": "monte-carlo", "name": f"S{i}"} for i in range(n_systems)
            },
            "figures": [{"name": "success", "metric": "success", "percent": True}],
        }
    )


def runs_of(experiment, trials: int):
    first = np.zeros(trials)
    first[:5] = 1.0  # five early successes, then none: the window's mean falls after them
    second = np.ones(trials)
    return {s.label: [{"success": first}, {"success": second}] for s in experiment.systems}


@pytest.fixture
def drawn(monkeypatch):
    """Every ax.plot and ax.legend call of a plot_figure, and the captions it writes."""
    calls = {"plot": [], "legend": [], "text": []}
    real_plot, real_legend = Axes.plot, Axes.legend

    def plot(self, *args, **kwargs):
        calls["plot"].append((np.asarray(args[0]), np.asarray(args[1]), kwargs))
        return real_plot(self, *args, **kwargs)

    def legend(self, *args, **kwargs):
        calls["legend"].append(kwargs)
        return real_legend(self, *args, **kwargs)

    monkeypatch.setattr(Axes, "plot", plot)
    monkeypatch.setattr(Axes, "legend", legend)
    from matplotlib.figure import Figure

    real_text = Figure.text

    def text(self, x, y, s, *args, **kwargs):
        calls["text"].append(s)
        return real_text(self, x, y, s, *args, **kwargs)

    monkeypatch.setattr(Figure, "text", text)
    return calls


def test_nine_systems_differ_in_colour_and_in_line_style(drawn):
    experiment = experiment_of(9)
    plot_figure(experiment, experiment.figures[0], runs_of(experiment, 30))
    colours = [to_hex(kw["color"]) for _, _, kw in drawn["plot"]]
    styles = [str(kw["linestyle"]) for _, _, kw in drawn["plot"]]
    assert len(set(colours)) == 9
    assert len(set(styles)) >= 5
    assert all(a != b for a, b in zip(styles, styles[1:], strict=False))  # neighbours differ
    assert len(set(zip(colours, styles, strict=True))) == 9


def test_line_styles_cycle_five_dash_patterns():
    assert line_styles(6)[0] == line_styles(6)[5] == "-"
    assert len(set(map(str, line_styles(5)))) == 5
    assert len(set(line_colors(9))) == 9


def test_the_legend_sits_outside_the_axes(drawn):
    experiment = experiment_of(3)
    plot_figure(experiment, experiment.figures[0], runs_of(experiment, 30))
    (legend,) = drawn["legend"]
    assert legend["loc"] == "upper left" and legend["bbox_to_anchor"][0] > 1.0


def test_curves_start_at_the_first_full_window_with_its_mean(drawn):
    """Window 10 over 30 trials: the curve runs from trial 10 to 30. At trial 10 the first run's
    window holds its 5 successes (0.5) and the second's 10 (1.0), a mean of 75 %; at trial 15 the
    first run's successes have left the window (0 and 1: 50 %). Before trial 10 there is no point
    (a mean over the first trial alone would start at 100 % or 0 %)."""
    experiment = experiment_of(1)
    plot_figure(experiment, experiment.figures[0], runs_of(experiment, 30))
    ((x, y, _),) = drawn["plot"]
    assert x[0] == 10 and x[-1] == 30 and len(x) == 21
    assert y[0] == pytest.approx(75.0)
    assert y[5] == pytest.approx(50.0)
    assert "a 10-trial moving window, from the first full window (trial 10)" in drawn["text"][0]


def test_a_run_shorter_than_the_window_says_which_window_it_used(drawn):
    experiment = experiment_of(1, trials=8, window=10)
    plot_figure(experiment, experiment.figures[0], runs_of(experiment, 8))
    ((x, y, _),) = drawn["plot"]
    assert list(x) == [8]
    assert y[0] == pytest.approx(100 * (5 / 8 + 1) / 2)
    assert "a 8-trial moving window (the whole run" in drawn["text"][0]


def test_a_column_no_system_has_draws_an_empty_figure_naming_the_window(drawn):
    # A Stable-Baselines3 learner's code population is NaN throughout: nothing to draw, and the
    # caption still names the experiment's window instead of failing on an empty set of them.
    experiment = experiment_of(2)
    nan_runs = {s.label: [{"success": np.full(30, np.nan)}] for s in experiment.systems}
    png = plot_figure(experiment, experiment.figures[0], nan_runs)
    assert png.startswith(b"\x89PNG") and drawn["plot"] == []
    assert "a 10-trial moving window" in drawn["text"][0]
    assert "no complete runs yet" in drawn["text"][0]
