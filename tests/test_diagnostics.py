"""The diagnostics of docs/experiments count on the path that runs: the compiled step too.

They watch an agent from outside its step (beside each ``act`` or ``observe`` call), so what they
count does not depend on which kernel runs the step: each runs here on a tiny budget, on the
default (compiled) path, and counts the same on the numpy path.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from flfalcon.art import kernels

EXPERIMENTS = Path(__file__).resolve().parents[1] / "docs" / "experiments"

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")


def diagnostic(name):
    spec = importlib.util.spec_from_file_location(f"diagnostic_{name}", EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_lookup_audit_counts_lookups_of_other_actions(capsys):
    audit = diagnostic("lookup_audit").audit
    counts = audit("td-falcon", "hybrid", 10)
    assert counts["single"] > 0 and counts["batched"] > 0
    assert counts["single_other"] > 0 and counts["batched_other"] > 0
    assert "read another action's node" in capsys.readouterr().out
    assert audit("td-falcon", "hybrid", 10, kernel="numpy") == counts


def test_diagnose_rva_counts_direct_code_access_steps():
    diagnose = diagnostic("diagnose_rva").diagnose
    blocks = diagnose(1, trials=20, block=20)
    assert len(blocks) == 1 and blocks[0]["dca"] > 0
    assert diagnose(1, trials=20, block=20, kernel="numpy") == blocks


def test_diagnose_rva_counts_bireward_steps():
    bireward_raises = diagnostic("diagnose_rva").bireward_raises
    counts = bireward_raises(1, trials=20)
    assert counts["bad"] > 0 and counts["good"] > 0
    assert bireward_raises(1, trials=20, kernel="numpy") == counts
