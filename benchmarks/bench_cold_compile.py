"""What a first run compiles, and for how long: numba's compile events on a cold cache.

Run from the repository root::

    python benchmarks/bench_cold_compile.py

A fresh process with an empty ``NUMBA_CACHE_DIR`` builds the FALCON presets that compile
different code (``fl-falcon-polarizedq``, ``fl-falcon-estq``, ``td-falcon``,
``fl-falcon-certaintyq``) on the minefield and on Pursuit-Evasion v1, and trains each for 2
trials; it listens to numba's ``"numba:compile"`` events and prints each compiled function's
time. The times nest: a kernel's includes the compiling of the functions it calls that were not
compiled yet (a function is compiled once per signature and reused). Then the same process
runs again on the cache the first one left, as the reference: the ratio cold / warm is the
price of a first run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

CHILD = r"""
import collections, time
from numba.core import event
seconds = collections.defaultdict(float)
started = {}


class Compiles(event.Listener):
    def on_start(self, e):
        started[id(e.data["dispatcher"]), str(e.data["args"])] = time.perf_counter()

    def on_end(self, e):
        key = (id(e.data["dispatcher"]), str(e.data["args"]))
        name = e.data["dispatcher"].py_func.__qualname__
        seconds[name] += time.perf_counter() - started.pop(key)


event.register("numba:compile", Compiles())
start = time.perf_counter()
import gymnasium as gym
from flfalcon.agents import make_agent
for env_id in ("flfalcon/Minefield-v0", "flfalcon/PursuitEvasion-v1"):
    env = gym.make(env_id)
    for name in ("fl-falcon-polarizedq", "fl-falcon-estq", "td-falcon", "fl-falcon-certaintyq"):
        make_agent(name, env, seed=0).learn(env, 2, seed=0)
print(f"TOTAL {time.perf_counter() - start:.2f}")
for name, value in sorted(seconds.items(), key=lambda item: -item[1]):
    print(f"{value:.2f} {name}")
"""


def run(cache: str) -> tuple[float, list[tuple[float, str]]]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run(
        [sys.executable, "-c", CHILD], env=env, check=True, capture_output=True, text=True
    ).stdout.splitlines()
    total = float(out[0].split()[1])
    rows = [(float(line.split()[0]), line.split(maxsplit=1)[1]) for line in out[1:]]
    return total, rows


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="flfalcon-numba-cache-") as cache:
        cold, rows = run(cache)
        warm, _ = run(cache)
    print("# A first run's compiling (empty NUMBA_CACHE_DIR), then the same run on its cache")
    print(
        f"cold {cold:.1f} s, warm {warm:.1f} s (imports, env and agent set-up, 16 trials): "
        f"cold / warm {cold / warm:.1f}x"
    )
    print("\nseconds compiling, by function (a caller's includes its callees' first compile)")
    for seconds, name in rows:
        if seconds >= 0.05:
            print(f"  {seconds:5.2f}  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
