"""Periodic greedy evaluation in experiments: stored beside each run, never changing training."""

from __future__ import annotations

import json

import pytest

from flfalcon.experiments import ConfigError, parse_experiment, run_experiment
from flfalcon.experiments.greedy import EvaluationSpec, evaluation_seed, read_eval
from flfalcon.experiments.seeds import run_seeds


def _data(evaluation: bool = True, trials: int = 12):
    data = {
        "name": "ev",
        "environment": {"id": "FrozenLake-v1", "kwargs": {"is_slippery": False}},
        "protocol": {"runs": 2, "trials": trials, "window": 5, "seed": 11},
        "systems": {"q-learning": {}},
        "figures": [{"name": "ret", "metric": "episode_return"}],
        "summary": {"checkpoints": [], "thresholds": []},
    }
    if evaluation:
        data["evaluation"] = {"every": 5, "episodes": 3}
        data["figures"].append({"name": "ev", "metric": "eval_return", "profile": True})
    return data


def _run(out, evaluation=True, workers=1, **kwargs):
    experiment = parse_experiment(_data(evaluation, **kwargs))
    return run_experiment(experiment, out, workers=workers, progress=False, log=lambda m: None)


def test_checkpoints_are_every_k_trials_and_the_last():
    assert EvaluationSpec(5).checkpoints(12) == [5, 10, 12]
    assert EvaluationSpec(5).checkpoints(10) == [5, 10]
    assert EvaluationSpec(50).checkpoints(12) == [12]


def test_evaluation_seeds_are_disjoint_from_the_training_seeds():
    seeds = run_seeds(11, 1)
    s = evaluation_seed(11, 1, (seeds.env_seed, seeds.agent_seed), 10)
    assert s == evaluation_seed(11, 1, (seeds.env_seed, seeds.agent_seed), 10)
    assert s != evaluation_seed(11, 2, (), 10)
    assert not any(s <= t < s + 10 for t in (seeds.env_seed, seeds.agent_seed))
    # A training seed inside the first candidate's episodes moves it to the next candidate.
    first = evaluation_seed(11, 1, (), 10)
    assert evaluation_seed(11, 1, (first + 3,), 10) != first


def test_evaluation_is_stored_and_leaves_training_as_it_was(tmp_path):
    _run(tmp_path / "plain", evaluation=False)
    _run(tmp_path / "ev")
    for k in (1, 2):
        plain = (tmp_path / "plain" / "runs" / "q-learning" / f"run-{k}.csv").read_bytes()
        assert (tmp_path / "ev" / "runs" / "q-learning" / f"run-{k}.csv").read_bytes() == plain
        data = read_eval(tmp_path / "ev" / "runs" / "q-learning" / f"eval-{k}.csv")
        assert data["trial"].tolist() == [5, 10, 12] and set(data["episodes"]) == {3}
    records = [json.loads(x) for x in (tmp_path / "ev" / "runs.jsonl").read_text().splitlines()]
    assert all("eval_sha256" in r and "final_eval_return" in r for r in records)
    summary = (tmp_path / "ev" / "summary.csv").read_text()
    assert "q-learning,Q-learning,eval_return,12,2,2," in summary
    assert "## Greedy evaluation" in (tmp_path / "ev" / "summary.md").read_text()
    assert (tmp_path / "ev" / "figures" / "ev_profile.png").exists()
    assert "eval_return" not in (tmp_path / "plain" / "summary.csv").read_text()


def test_a_missing_evaluation_file_is_recomputed_to_the_same_bytes(tmp_path):
    _run(tmp_path)
    path = tmp_path / "runs" / "q-learning" / "eval-2.csv"
    before = path.read_bytes()
    path.unlink()
    report = _run(tmp_path)
    assert (report.skipped, report.completed) == (1, 1)
    assert path.read_bytes() == before


def test_bad_evaluation_tables_are_refused():
    data = _data()
    data["evaluation"] = {"every": 0}
    with pytest.raises(ConfigError, match="evaluation.every must be a positive integer"):
        parse_experiment(data)
    data["evaluation"] = {"every": 5, "episode": 3}
    with pytest.raises(ConfigError, match="unknown key evaluation.episode"):
        parse_experiment(data)
    data = _data(evaluation=False)
    data["figures"].append({"name": "ev", "metric": "eval_return"})
    with pytest.raises(ConfigError, match=r"needs an \[evaluation\] table"):
        parse_experiment(data)


def test_a_results_directory_made_before_evaluation_still_loads(tmp_path):
    import shutil
    from pathlib import Path

    from flfalcon.experiments import experiment_of
    from flfalcon.experiments.summary import write_summary

    stored = Path(__file__).parents[1] / "docs" / "results" / "deep-rl-classic" / "cartpole"
    out = shutil.copytree(stored, tmp_path / "cartpole")
    experiment = experiment_of(out)
    assert experiment.evaluation is None
    csv_path, md_path = write_summary(out, experiment)
    assert csv_path.read_bytes() == (stored / "summary.csv").read_bytes()
    assert "IQM" in md_path.read_text() and "Greedy evaluation" not in md_path.read_text()
