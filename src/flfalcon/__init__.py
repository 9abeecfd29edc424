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

import sys as _sys

if _sys.argv[:1] and (
    _sys.argv[0].rsplit("/", 1)[-1].rsplit("\\", 1)[-1].removesuffix(".exe") == "flfalcon"
    or (_sys.argv[0] == "-m" and "flfalcon.cli" in getattr(_sys, "orig_argv", ()))
):
    # Started as the `flfalcon` command: Ctrl-C during the imports below (numba takes a
    # moment) ends it quietly; cli.main() restores the usual handler once they are done.
    import contextlib as _contextlib
    import os as _os
    import signal as _signal

    def _quiet_exit(signum, frame):
        # Not an exception: raised inside a C extension's import it becomes an ImportError
        # with a traceback. Nothing has been written yet, so leaving at once loses nothing.
        for stream in (_sys.stdout, _sys.stderr):
            with _contextlib.suppress(Exception):
                stream.flush()
        _os.write(2, b"\ninterrupted\n")
        _os._exit(130)

    _quiet_exit.flfalcon_startup = True
    if _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler:
        _signal.signal(_signal.SIGINT, _quiet_exit)

from flfalcon.agents import (  # noqa: E402 - after the handler above
    PRESETS,
    FalconAgent,
    FalconConfig,
    ModelFileError,
    episode_success,
    evaluate_policy,
    load_agent,
    make_agent,
    paper_name,
    preset_switches,
)
from flfalcon.art import FusionART  # noqa: E402
from flfalcon.envs import register_environments  # noqa: E402

__version__ = "0.2.0"

register_environments()

__all__ = [
    "PRESETS",
    "FalconAgent",
    "FalconConfig",
    "FusionART",
    "ModelFileError",
    "__version__",
    "episode_success",
    "evaluate_policy",
    "load_agent",
    "make_agent",
    "paper_name",
    "preset_switches",
    "tune",
]


def __getattr__(name: str):
    # flfalcon.tune (flfalcon.experiments.tuning.tune), imported only when asked for: it
    # belongs to the experiments layer, and its Optuna is an extra (flfalcon[tune]).
    if name == "tune":
        from flfalcon.experiments.tuning import tune

        return tune
    raise AttributeError(f"module 'flfalcon' has no attribute {name!r}")
