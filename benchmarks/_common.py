"""Small helpers the benchmark scripts share (run them as ``python benchmarks/bench_*.py``)."""

from __future__ import annotations

import argparse
import os
import time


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


def load_average() -> str:
    """The 1, 5 and 15 minute load averages as ``"a b c"``, or ``""`` where there are none."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}" if load else ""


def print_end(began: float) -> None:
    """The closing lines every benchmark prints: the load at the end and the total run time."""
    load = load_average()
    if load:
        print(f"\nload average at end {load}")
    print(f"total run time {time.perf_counter() - began:.0f} s")
