"""Small helpers the benchmark scripts share (run them as ``python benchmarks/bench_*.py``)."""

from __future__ import annotations

import argparse


def fmt_us(seconds: float | None) -> str:
    """Seconds as microseconds for a table: one decimal below 1,000 µs, none above."""
    if seconds is None:
        return "-"
    us = seconds * 1e6
    return f"{us:,.1f}" if us < 1000 else f"{us:,.0f}"


def parse_sizes(text: str) -> list[int]:
    """``--sizes 100,1000,10000`` as a sorted list of distinct positive integers."""
    try:
        sizes = [int(s.replace("_", "")) for s in text.split(",") if s.strip()]
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"--sizes takes integers like 100,1000: {error}") from None
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError("--sizes needs positive integers")
    return sorted(set(sizes))
