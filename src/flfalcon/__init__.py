"""flfalcon: FL-FALCON, TD-FALCON and Fusion ART for reinforcement learning.

Implements Teng & Tan, "Fast Reinforcement Learning under Uncertainties with
Self-Organizing Neural Networks", WI-IAT 2015, and the systems it compares against.

Layers, each depending only on those above it in this list:

- :mod:`flfalcon.art`          -- the Fusion ART engine (Algorithm 1)
- :mod:`flfalcon.rules`        -- value rules: eqs. (2)-(6) and BiReward
- :mod:`flfalcon.agents`       -- TD-FALCON, FL-FALCON and the baselines, as presets
- :mod:`flfalcon.envs`         -- the paper's domains as Gymnasium environments
- :mod:`flfalcon.experiments`  -- the experiment runner behind ``flfalcon reproduce``
- :mod:`flfalcon.cli`          -- the ``flfalcon`` command

:mod:`flfalcon.files` (atomic writes) depends on nothing; agents and experiments use it.
"""

from flfalcon.agents import (
    PRESETS,
    FalconAgent,
    FalconConfig,
    ModelFileError,
    load_agent,
    make_agent,
    paper_name,
    preset_switches,
)
from flfalcon.art import FusionART
from flfalcon.envs import register_environments

__version__ = "0.1.0"

register_environments()

__all__ = [
    "PRESETS",
    "FalconAgent",
    "FalconConfig",
    "FusionART",
    "ModelFileError",
    "__version__",
    "load_agent",
    "make_agent",
    "paper_name",
    "preset_switches",
]
