"""The experiment runner behind ``flfalcon reproduce`` and ``flfalcon run``.

An experiment is a TOML file (:mod:`~flfalcon.experiments.config`): an environment, systems
(presets with overrides), runs, trials, window, seed and figures. The runner
(:mod:`~flfalcon.experiments.runner`) executes one task per (system, run) on a backend
(:mod:`~flfalcon.experiments.backends`: this process, a local process pool or Ray), with seeds
from :mod:`~flfalcon.experiments.seeds`, and stores the results
(:mod:`~flfalcon.experiments.storage`), the summary (:mod:`~flfalcon.experiments.summary`) and
the figures (:mod:`~flfalcon.experiments.plotting`).

>>> from flfalcon.experiments import experiment_file, load_experiment, run_experiment
>>> exp = load_experiment(experiment_file("minefield")).with_changes(quick=True)
>>> report = run_experiment(exp, "results/minefield-quick")  # doctest: +SKIP
"""

from flfalcon.experiments.config import (
    ConfigError,
    Experiment,
    FigureSpec,
    SummarySpec,
    SystemSpec,
    available_experiments,
    experiment_file,
    load_experiment,
    parse_experiment,
)
from flfalcon.experiments.runner import (
    ConfigChanged,
    ExperimentInterrupted,
    RunReport,
    experiment_of,
    run_experiment,
)
from flfalcon.experiments.seeds import run_seeds

__all__ = [
    "ConfigChanged",
    "ConfigError",
    "Experiment",
    "ExperimentInterrupted",
    "FigureSpec",
    "RunReport",
    "SummarySpec",
    "SystemSpec",
    "available_experiments",
    "experiment_file",
    "experiment_of",
    "load_experiment",
    "parse_experiment",
    "run_experiment",
    "run_seeds",
]
