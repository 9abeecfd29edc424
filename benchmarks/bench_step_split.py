"""Where a compiled training step's time goes: the compiled calls, and the Python around them.

Run from the repository root::

    python benchmarks/bench_step_split.py               # minefield, 1,800 + 200 trials
    python benchmarks/bench_step_split.py --env flfalcon/PursuitEvasion-v1 --warmup 400 --timed 100

One ``fl-falcon-polarizedq`` agent (seed 1) trains for ``--warmup`` trials; then, for the next
``--timed`` trials, every ``act`` and ``observe`` is timed, and so is every call of the compiled
kernels they make (``falcon_step.observe_step``, ``act_step``, ``q_values_step`` and
``state_overlap_into``, wrapped for the run). Garbage collection is off while timing. Printed,
per step (means over the timed steps): the act + observe time, each kernel's share, the Python
around them (the difference), and the rest of the training loop (the environment, Gymnasium's
wrappers, ``run_trial``, ``end_trial``). The wrappers add about 0.1 µs a call, counted in the
kernels' time.
"""

from __future__ import annotations

import argparse
import gc
import time

import gymnasium as gym

import flfalcon
from _common import time_steps
from flfalcon.agents import falcon_step

KERNELS = ("observe_step", "act_step", "q_values_step", "state_overlap_into")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="flfalcon/Minefield-v0")
    parser.add_argument("--warmup", type=int, default=1800, help="training trials first")
    parser.add_argument("--timed", type=int, default=200, help="trials timed after them")
    args = parser.parse_args(argv)
    env = gym.make(args.env)
    agent = flfalcon.make_agent("fl-falcon-polarizedq", env, seed=1)
    if not agent._compiled:
        raise SystemExit("the compiled step is off (numba missing or FLFALCON_KERNELS=numpy)")
    agent.learn(env, args.warmup, seed=1)

    spent = dict.fromkeys(KERNELS, 0.0)
    calls = dict.fromkeys(KERNELS, 0)
    for name in KERNELS:
        kernel = getattr(falcon_step, name)

        def timed_kernel(*a, kernel=kernel, name=name):
            start = time.perf_counter()
            value = kernel(*a)
            spent[name] += time.perf_counter() - start
            calls[name] += 1
            return value

        setattr(falcon_step, name, timed_kernel)  # the agent looks them up on every call
    timed = time_steps(agent)
    gc.disable()
    start = time.perf_counter()
    agent.learn(env, args.timed)
    wall = time.perf_counter() - start
    gc.enable()
    in_agent = sum(timed)
    steps = len(timed)
    per_step = 1e6 / steps
    print(
        f"{args.env}: {steps} steps over {args.timed} trials after {args.warmup}, "
        f"{agent.network.n_nodes} nodes at the end; µs per step, means"
    )
    print(f"  act + observe: {in_agent * per_step:.1f}")
    for name in KERNELS:
        print(f"    {name}: {spent[name] * per_step:.1f} ({calls[name]} calls)")
    print(f"    the Python around them: {(in_agent - sum(spent.values())) * per_step:.1f}")
    rest = (wall - in_agent) * per_step
    print(f"  the rest of the loop (env, wrappers, run_trial): {rest:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
