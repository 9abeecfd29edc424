"""Small helpers the benchmark scripts share (run them as ``python benchmarks/bench_*.py``)."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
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


def time_steps(agent, nodes: list[int] | None = None) -> list[float]:
    """Time every step of ``agent`` from now on: act + observe seconds, one entry a step.

    The agent's ``act`` and ``observe`` are wrapped on the instance only (its class is left
    alone), so ``run_trial`` and ``learn`` call the timed ones. A step's entry is appended when
    its ``observe`` returns, with the time of the ``act`` calls since the previous one. With
    ``nodes``, the network's size as each ``observe`` begins is appended to it, one a step.
    """
    steps: list[float] = []
    spent = [0.0]
    act, observe = type(agent).act, type(agent).observe

    def timed_act(obs, info=None):
        start = time.perf_counter()
        action = act(agent, obs, info)
        spent[0] += time.perf_counter() - start
        return action

    def timed_observe(*args):
        if nodes is not None:
            nodes.append(agent.network.n_nodes)
        start = time.perf_counter()
        observe(agent, *args)
        steps.append(spent[0] + time.perf_counter() - start)
        spent[0] = 0.0

    agent.act, agent.observe = timed_act, timed_observe
    return steps


#: A first run's work, as a child script: every FALCON preset built on the minefield and trained
#: for 2 trials, which compiles every kernel of the step.
FIRST_RUN = (
    "import gymnasium as gym, flfalcon\n"
    "from flfalcon.agents import PRESET_TABLE\n"
    "env = gym.make('flfalcon/Minefield-v0')\n"
    "for name, preset in PRESET_TABLE.items():\n"
    "    if preset.kind == 'falcon':\n"
    "        flfalcon.make_agent(name, env, seed=1).learn(env, 2, seed=1)\n"
)


def cold_and_warm(code: str) -> tuple[str, str]:
    """The output of the child script ``code`` run on an empty ``NUMBA_CACHE_DIR``, then again
    on the cache the first run left: a first run after installation, and any later one."""
    with tempfile.TemporaryDirectory(prefix="flfalcon-numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold, warm = (
            subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            ).stdout
            for _ in range(2)
        )
    return cold, warm
