"""The aggregates of flfalcon.experiments.aggregates on hand-worked arrays, and against rliable."""

from __future__ import annotations

import numpy as np
import pytest

from flfalcon.experiments import aggregates as ag


def test_iqm_cuts_a_quarter_from_each_end():
    # 8 scores: 2 cut from each end, the mean of 3, 4, 5, 6.
    assert ag.iqm([1, 2, 3, 4, 5, 6, 7, 100]) == 4.5
    # Pooled over tasks: 1, 2, 10, 20 -> one cut from each end -> (2 + 10) / 2.
    assert ag.iqm([[1, 10], [2, 20]]) == 6.0
    # 5 scores: int(1.25) = 1 cut from each end.
    assert ag.iqm([0, 1, 2, 3, 50]) == 2.0


def test_mean_and_median_are_of_the_task_means():
    scores = [[1, 10, 4], [3, 20, 6]]  # task means 2, 15, 5
    assert ag.mean(scores) == pytest.approx(22 / 3)
    assert ag.median(scores) == 5.0


def test_optimality_gap_clips_at_gamma():
    # min(., 1) = 0.5, 1, 0.2, 1 -> mean 0.675 -> gap 0.325
    assert ag.optimality_gap([0.5, 1.5, 0.2, 1.0]) == pytest.approx(0.325)
    assert ag.optimality_gap([3.0, 5.0], gamma=4.0) == pytest.approx(0.5)


def test_performance_profile_is_the_share_above_each_tau():
    profile, low, high = ag.performance_profile([1, 2, 3, 4], [0, 2, 4], resamples=50)
    assert profile.tolist() == [1.0, 0.5, 0.0]
    assert low[0] == high[0] == 1.0 and low[2] == high[2] == 0.0  # no resample moves them
    assert low[1] < 0.5 < high[1]


def test_probability_of_improvement_counts_ties_half():
    assert ag.probability_of_improvement([1, 3], [2, 2]) == 0.5
    # pairs (2,2) tie, (2,1) >, (3,2) >, (3,1) > -> (3 + 0.5) / 4
    assert ag.probability_of_improvement([2, 3], [2, 1]) == 0.875
    # averaged over two tasks: 1 and 0
    assert ag.probability_of_improvement([[5, 0], [6, 0]], [[1, 9], [2, 9]]) == 0.5


def test_bootstrap_of_two_runs_spans_both():
    # Resampled means of [0, 1] are 0, 0.5 or 1 (1/4, 1/2, 1/4): the 2.5 and 97.5
    # percentiles are 0 and 1.
    e = ag.interval_estimate([0.0, 1.0], "mean", resamples=4000, seed=3)
    assert (e.value, e.low, e.high) == (0.5, 0.0, 1.0)


def test_bootstrap_is_stratified_by_task():
    # Task 0 runs 0, 1; task 1 always 5. Drawing runs within each task, the mean of task
    # means takes only (m0 + 5) / 2 with m0 in {0, 0.5, 1}; pooled draws would reach 0 or 5.
    x = np.array([[0.0, 5.0], [1.0, 5.0]])
    rng = np.random.default_rng(0)
    stack = ag._resamples(x, rng, 500)
    assert set(np.unique(ag._mean(stack)).tolist()) == {2.5, 2.75, 3.0}
    assert set(np.unique(stack[:, :, 1]).tolist()) == {5.0}


def test_intervals_are_seeded_and_contain_the_estimate():
    rng = np.random.default_rng(1)
    scores = rng.normal(size=(10, 3))
    a = ag.aggregate_estimates(scores, resamples=500, seed=7)
    b = ag.aggregate_estimates(scores, resamples=500, seed=7)
    c = ag.aggregate_estimates(scores, resamples=500, seed=8)
    assert a == b and a != c
    for e in a.values():
        assert e.low <= e.value <= e.high and e.low < e.high
    one = ag.interval_estimate([[2.0, 3.0]], "iqm")
    assert (one.low, one.high) == (one.value, one.value)


def test_probability_of_improvement_interval():
    e = ag.probability_of_improvement_estimate([3, 4, 5, 6], [1, 2, 3, 4], resamples=300, seed=1)
    # x = 3: 2 wins and a tie; 4: 3 and a tie; 5 and 6: 4 each -> 14 / 16
    assert e.value == 0.875
    assert e.low <= e.value <= e.high


def test_bad_scores_are_refused():
    with pytest.raises(ValueError, match="NaN"):
        ag.iqm([1.0, float("nan")])
    with pytest.raises(ValueError, match="no runs"):
        ag.mean(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="statistic"):
        ag.interval_estimate([1, 2], "mode")
    with pytest.raises(ValueError, match="tasks"):
        ag.probability_of_improvement([[1, 2]], [[1]])


def test_against_rliable():
    metrics = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(10, 4)), rng.normal(0.3, size=(7, 4))
    assert ag.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    assert ag.mean(x) == pytest.approx(metrics.aggregate_mean(x))
    assert ag.median(x) == pytest.approx(metrics.aggregate_median(x))
    assert ag.optimality_gap(x, 0.5) == pytest.approx(metrics.aggregate_optimality_gap(x, 0.5))
    assert ag.probability_of_improvement(y, x) == pytest.approx(
        metrics.probability_of_improvement(y, x)
    )
    taus = np.linspace(-2, 2, 9)
    profile, _, _ = ag.performance_profile(x, taus, resamples=10)
    assert profile.tolist() == pytest.approx([np.mean(x > t) for t in taus])


def _experiment(profile: bool = True):
    from flfalcon.experiments.config import parse_experiment

    return parse_experiment(
        {
            "name": "agg",
            "environment": {"id": "flfalcon/Minefield-v0"},
            "protocol": {"runs": 4, "trials": 10, "window": 5, "seed": 1},
            "systems": {"q-learning": {}},
            "figures": [{"name": "ret", "metric": "episode_return", "profile": profile}],
            "summary": {"checkpoints": [10], "thresholds": []},
        }
    )


def _runs(finals):
    n = 10
    return [
        {
            "success": np.array([t >= n - 5 and f > 0 for t in range(n)]),
            "episode_return": np.full(n, float(f)),
            "code_population": np.arange(n, dtype=float),
            "exploitation_rate": np.zeros(n),
            "steps": np.ones(n, dtype=np.int64),
        }
        for f in finals
    ]


def test_summary_shows_the_iqm_beside_the_mean():
    from flfalcon.experiments.summary import summarize, summary_markdown

    experiment = _experiment()
    # Final windowed success rates of the 4 runs: 0, 1, 1, 1 -> IQM of the middle two = 100 %.
    rows = summarize(experiment, {"q-learning": _runs([0, 1, 1, 1])})
    row = next(r for r in rows if r.metric == "success_rate")
    assert row.stat.mean == 0.75 and row.iqm.value == 1.0
    assert "75.0 ± 50.0" in summary_markdown(experiment, rows)
    assert "IQM 100.0 [" in summary_markdown(experiment, rows)


def test_a_figure_can_draw_its_performance_profile(tmp_path):
    from flfalcon.experiments.plotting import plot_figures
    from flfalcon.experiments.profiles import final_scores

    runs = {"q-learning": _runs([1, 2, 3, 4])}
    assert final_scores(runs["q-learning"], "episode_return", 5).tolist() == [1, 2, 3, 4]
    paths = plot_figures(tmp_path, _experiment(), runs)
    assert [p.name for p in paths] == ["ret.png", "ret_profile.png"]
    assert paths[1].read_bytes()[:4] == b"\x89PNG"
    assert [p.name for p in plot_figures(tmp_path, _experiment(False), runs)] == ["ret.png"]


def test_a_summary_without_thresholds_has_well_formed_tables():
    # Each markdown table's header, separator and rows have the same number of cells.
    from flfalcon.experiments.summary import summarize, summary_markdown

    experiment = _experiment()
    text = summary_markdown(experiment, summarize(experiment, {"q-learning": _runs([0, 1])}))
    assert "## Final code population and exploitation rate" in text
    assert "First trial reaching" not in text
    for block in text.split("\n\n"):
        rows = [line for line in block.splitlines() if line.startswith("|")]
        if rows:
            assert len({row.count("|") for row in rows}) == 1, block
