"""Helpers shared by the experiment-runner tests (test_experiments, test_robustness*)."""

from __future__ import annotations

import signal
from pathlib import Path


def default_sigint() -> None:
    """``Popen(preexec_fn=...)``: SIGINT at its default action in the child.

    A shell without job control starts a background job with SIGINT ignored (POSIX), and every
    child inherits that; Python then leaves it ignored. A Ctrl-C test of a suite started that way
    (``bash .ci/run &``) would send a signal the child never sees, and time out. With this the
    child's Python installs its KeyboardInterrupt handler, however the suite was started.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: The runner tests' tiny experiment: Minefield 8 x 8, 3 mines, 20 steps; two cheap systems,
#: 2 runs x 20 trials.
BASE_TOML = """\
name = "base"
[environment]
id = "flfalcon/Minefield-v0"
kwargs = { size = 8, n_mines = 3, max_steps = 20 }
[protocol]
runs = 2
trials = 20
window = 10
seed = 1
[systems.q]
preset = "q-learning"
[systems.mc]
preset = "monte-carlo"
"""


def run_cli(capsys, *argv: str) -> tuple[int, list[str]]:
    """``flfalcon ARGV`` in this process: exit status and the stderr lines (no traceback)."""
    from flfalcon.cli import main

    status = main([*argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return status, err.strip().splitlines()


def one_line(lines: list[str]) -> str:
    assert len(lines) == 1, lines
    return lines[0]


def csv_bytes(out: Path) -> dict[str, bytes]:
    """Every run CSV under ``out/runs``, by relative path."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted((out / "runs").rglob("*.csv"))}
