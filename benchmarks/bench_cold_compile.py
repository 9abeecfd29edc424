"""What a first run compiles, and for how long: numba's compile events on a cold cache.

Run from the repository root::

    python benchmarks/bench_cold_compile.py

A fresh process with an empty ``NUMBA_CACHE_DIR`` does a first run's work, the same as
``bench_reproduce.py``'s cold start (every FALCON preset built on the minefield and trained for 2
trials, ``_common.FIRST_RUN``), listening to numba's ``"numba:compile"`` events, and prints each
compiled function's time. The times nest: a kernel's includes the compiling of the functions it
calls that were not compiled yet (a function is compiled once per signature and reused). Then
the same process runs again on the cache the first one left, as the reference: the ratio
cold / warm is the price of a first run.

Then, from the cold run, LLVM's share: for each compiled library (a kernel, or a jitable
compiled as a subroutine), the seconds of its final module optimisation and of emitting its
machine code. A library holds the code of every compiled function it calls, linked in and
optimised again, so the search's code is optimised once per library that calls it. These times
are read by wrapping two methods of numba's ``CPUCodeLibrary`` in the child process (numba
internals, for this measurement only).
"""

from __future__ import annotations

from _common import FIRST_RUN, cold_and_warm

LISTENER = r"""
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
"""
LIBRARIES = r"""
from numba.core import codegen
llvm = collections.defaultdict(float)


def timed(method):
    original = getattr(codegen.CPUCodeLibrary, method)

    def wrapper(self, *args, **kwargs):
        began = time.perf_counter()
        try:
            return original(self, *args, **kwargs)
        finally:
            llvm[self.name.split(chr(91))[0]] += time.perf_counter() - began

    setattr(codegen.CPUCodeLibrary, method, wrapper)


for method in ("_optimize_final_module", "_finalize_final_module"):
    timed(method)
"""
REPORT = r"""
print(f"TOTAL {time.perf_counter() - start:.2f}")
for name, value in sorted(seconds.items(), key=lambda item: -item[1]):
    print(f"{value:.2f} {name}")
print("LLVM")
for name, value in sorted(llvm.items(), key=lambda item: -item[1]):
    print(f"{value:.2f} {name}")
"""


def parse(stdout: str) -> tuple[float, list[tuple[float, str]], list[tuple[float, str]]]:
    """The run's seconds, the compile events' rows and the LLVM rows."""
    lines = stdout.splitlines()
    total = float(lines[0].split()[1])
    split = lines.index("LLVM")
    rows, llvm = (
        [(float(line.split()[0]), line.split(maxsplit=1)[1]) for line in part]
        for part in (lines[1:split], lines[split + 1 :])
    )
    return total, rows, llvm


def main() -> int:
    cold_out, warm_out = cold_and_warm(LISTENER + LIBRARIES + FIRST_RUN + REPORT)
    (cold, rows, llvm), (warm, _, _) = parse(cold_out), parse(warm_out)
    print("# A first run's compiling (empty NUMBA_CACHE_DIR), then the same run on its cache")
    print(
        f"cold {cold:.1f} s, warm {warm:.1f} s (imports, env and agent set-up, the trials): "
        f"cold / warm {cold / warm:.1f}x"
    )
    print("\nseconds compiling, by function (a caller's includes its callees' first compile)")
    for seconds, name in rows:
        if seconds >= 0.05:
            print(f"  {seconds:5.2f}  {name}")
    print(
        f"\nLLVM, {sum(s for s, _ in llvm):.2f} s: each library's final optimisation and "
        "machine code (a library includes the code of what it calls)"
    )
    for seconds, name in llvm:
        if seconds >= 0.05:
            print(f"  {seconds:5.2f}  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
