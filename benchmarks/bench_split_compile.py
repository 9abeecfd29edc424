"""Would two workers compile a first run faster by sharing the work? Both ways, on a cold cache.

Run from the repository root::

    python benchmarks/bench_split_compile.py

A cold reproduction's workers each compile every kernel of the step, at the same time, one per
core. This script times two ways of doing that work with two processes on an empty
``NUMBA_CACHE_DIR`` each time:

* **both compile everything**: each process builds an ``fl-falcon-polarizedq`` agent on
  Pursuit-Evasion v1 and makes one ``act``, one ``q_values`` and one ``observe`` (which compiles
  ``act_step``, ``q_values_step``, ``observe_step`` and what they call);
* **split**: one process makes only the ``act`` and the ``q_values``, the other only the
  ``observe``; each then waits until the other is done (a flag file) and does a first run's work
  (``_common.FIRST_RUN``: every FALCON preset trained for 2 minefield trials), which loads the
  rest from the cache the other wrote. The first way does that work too, from its own cache.

Printed: each process's seconds and the wall time of each way. Sharing helps only as much as the
two parts are equal: ``observe_step`` compiles the searches it calls itself.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from _common import FIRST_RUN

CHILD = r"""
import os, sys, time
start = time.perf_counter()
import gymnasium as gym, flfalcon
part, flag = sys.argv[1], sys.argv[2]
kwargs = {"size": 16, "mission_steps": 12, "max_shelter_steps": 3, "min_start_range": 4}
env = gym.make("flfalcon/PursuitEvasion-v1", **kwargs)
agent = flfalcon.make_agent("fl-falcon-polarizedq", env, seed=1)
obs, info = env.reset(seed=1)
if part in ("act", "all"):
    agent.act(obs, info)
    agent.q_values(obs)
if part in ("observe", "all"):
    next_obs, reward, terminated, truncated, next_info = env.step(0)
    agent.observe(obs, 0, reward, next_obs, terminated, truncated, next_info)
own = time.perf_counter() - start
open(f"{flag}.{part}", "w").close()
if part != "all":
    while not all(os.path.exists(f"{flag}.{p}") for p in ("act", "observe")):
        time.sleep(0.02)
waited = time.perf_counter() - start - own
"""
REPORT = r"""
total = time.perf_counter() - start
print(f"{part}: its own part {own:.1f} s, waited {waited:.1f} s, in all {total:.1f} s")
"""


def run_pair(parts: tuple[str, str]) -> float:
    """Both children at once on one empty cache; returns the wall seconds."""
    with tempfile.TemporaryDirectory(prefix="flfalcon-numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        flag = os.path.join(cache, "done")
        start = time.perf_counter()
        argv = [sys.executable, "-c", CHILD + FIRST_RUN + REPORT]
        children = [
            subprocess.Popen([*argv, part, flag], env=env, stdout=subprocess.PIPE, text=True)
            for part in parts
        ]
        for child in children:
            out, _ = child.communicate()
            print("  " + out.strip())
        return time.perf_counter() - start


def main() -> int:
    print("both compile everything:")
    both = run_pair(("all", "all"))
    print(f"  wall {both:.1f} s")
    print("split (act + q_values | observe):")
    split = run_pair(("act", "observe"))
    print(f"  wall {split:.1f} s")
    print(f"split / both: {split / both:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
