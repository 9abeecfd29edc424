"""Where every run's random numbers come from.

A run's seeds depend only on the experiment seed and the run's index -- never on the worker, the
backend or the order in which runs finish -- so the same seed gives byte-identical CSVs with one
worker, with many, or on Ray. They do not depend on the system either: run ``k`` of every system
sees the same minefield layout and starts its agent from the same seed (common random numbers),
so systems are compared on equal terms and a difference between them is not luck of the draw.

Derivation (numpy ``SeedSequence``, stable across numpy versions)::

    env_seed(k)   = SeedSequence(entropy=seed, spawn_key=(k, 0)).generate_state(1, uint32)[0]
    agent_seed(k) = SeedSequence(entropy=seed, spawn_key=(k, 1)).generate_state(1, uint32)[0]

with ``k`` the run's 1-based index, as in ``runs/<system>/run-<k>.csv``. ``env_seed`` seeds the
environment's first reset (with ``layout="per_run"`` that fixes the minefield for the run);
``agent_seed`` seeds the agent's generator (exploration, tie-breaks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DERIVATION", "RunSeeds", "run_seeds"]

DERIVATION = (
    "env_seed = SeedSequence(entropy=seed, spawn_key=(run, 0)).generate_state(1, uint32)[0]; "
    "agent_seed = SeedSequence(entropy=seed, spawn_key=(run, 1)).generate_state(1, uint32)[0]; "
    "run is 1-based; the same for every system (common random numbers)"
)

_ENV_STREAM, _AGENT_STREAM = 0, 1


@dataclass(frozen=True)
class RunSeeds:
    env_seed: int
    agent_seed: int


def _derive(seed: int, run: int, stream: int) -> int:
    sequence = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(run), stream))
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


def run_seeds(seed: int, run: int) -> RunSeeds:
    """The seeds of run ``run`` (1-based) of an experiment with seed ``seed``."""
    if run < 1:
        raise ValueError(f"run indices start at 1, got {run}")
    return RunSeeds(_derive(seed, run, _ENV_STREAM), _derive(seed, run, _AGENT_STREAM))
