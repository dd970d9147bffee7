"""The master's per-step non-finite check: candidate expressions on motor_pid's real arrays.

Every step the Python master tests the recorded row (``(batch, width)``) and the new
state (``(batch, nx)``) for NaN/inf with one cheap reduction, and only when that reduction
is not finite confirms with ``np.isfinite(...).all()`` before attributing a block.  The
reduction used to be a BLAS dot product with a vector of ones; at large batches OpenBLAS
splits it over threads that spin under contention.  This script compiles motor_pid at
several batch sizes (with and without linear fusion), runs it briefly to capture the
arrays the loop really checks, and times each candidate in this process: per-call wall
time, per-call CPU time (all threads: what BLAS spinning costs), and both as ratios to
the dot product.

    python -m benchmarks.finite_check [--batches 1 1000 10000] [--number N] [--contend N]

``--contend 1`` keeps one more process busy on purpose (a shared machine, a parallel
test run): that is when threaded BLAS hurts.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from math import isfinite

import numpy as np

from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram
from simwire.results import ResultStream


def candidates(a):
    """``{name: zero-argument check}`` on array ``a``; each is True when ``a`` is finite."""
    flat = a.reshape(-1)
    ones = np.ones(flat.size)
    add_reduce = np.add.reduce
    return {
        "dot (old)": lambda: isfinite(flat @ ones),
        "add.reduce": lambda: isfinite(add_reduce(flat)),
        "add.reduce 2d": lambda: isfinite(add_reduce(a, None)),
        "isfinite.all": lambda: bool(np.isfinite(flat).all()),
        "sum": lambda: isfinite(flat.sum()),
    }


def captured_arrays(batch: int, fuse: bool) -> dict:
    """The recorded row and the state array motor_pid's Python loop checks at ``batch``."""
    overrides = {"time.stop": 0.002}
    values = None if batch == 1 else Batch(size=batch, values={"pid.kp": list(np.linspace(1, 20, batch))})
    # the checks live in the Python loop: without fusion motor_pid would run as generated C
    model = compile(load_diagram(find_diagram("motor_pid"), overrides), batch=values, fuse=fuse,
                    engine="python")
    seen = {}
    build = model._build_stepper

    def build_capturing():  # the state the loop checks is what the step returns
        step = build()

        def capturing(t, X, sig):
            seen["state"] = out = step(t, X, sig)
            return out
        return capturing

    commit = ResultStream.commit

    def commit_capturing(stream):  # the row the loop checks is the one about to be committed
        seen["row"] = stream.buf[stream.fill].copy()
        return commit(stream)

    model._build_stepper = build_capturing
    ResultStream.commit = commit_capturing
    try:
        model.run(quiet=True)
    finally:
        ResultStream.commit = commit
    if set(seen) != {"row", "state"}:
        raise RuntimeError(f"captured only {sorted(seen)}: the master's loop changed, update this script")
    return seen


#: seconds to wait after timing a candidate: idle OpenBLAS threads busy-wait for a while
#: after each call (about 2**28 cycles), and that CPU belongs to the candidate that woke them
SETTLE = 0.5


def timed(fn, number: int) -> tuple[float, float]:
    """Mean per-call (wall, cpu) in s over ``5 * number`` calls.

    The mean, not the best round: a threaded BLAS call that waits for a descheduled
    thread is exactly the cost this script is after, and a best-of would hide it.  The
    CPU time includes the :data:`SETTLE` wait after the calls (the main thread sleeps
    then, so what it counts is BLAS threads spinning).
    """
    time.sleep(SETTLE)  # the previous candidate's spinning threads must not count here
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(5 * number):
        fn()
    wall = time.perf_counter() - w0
    time.sleep(SETTLE)
    return wall / (5 * number), (time.process_time() - c0) / (5 * number)


def burn() -> subprocess.Popen:
    """A process keeping one core busy: the contention of a shared machine, on purpose."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 1000, 10000])
    parser.add_argument("--number", type=int, default=None, help="calls per round (default by size)")
    parser.add_argument("--contend", type=int, default=0, metavar="N",
                        help="keep N other processes busy while timing (default 0)")
    opts = parser.parse_args()
    burners = [burn() for _ in range(opts.contend)]
    try:
        report(opts)
    finally:
        for proc in burners:
            proc.kill()
            proc.wait()


def report(opts) -> None:
    """Time every candidate on every captured array and print the table."""
    print(f"{'batch':>6} {'fuse':>5} {'array':>6} {'shape':>12} {'check':>13} {'wall us':>9} "
          f"{'cpu us':>8} {'wall/old':>9} {'cpu/old':>8}")
    for batch in opts.batches:
        for fuse in (True, False):
            arrays = captured_arrays(batch, fuse)
            for kind, a in arrays.items():
                number = opts.number or max(50, 200_000 // max(a.size, 1))
                results = {name: timed(fn, number) for name, fn in candidates(a).items()}
                # every candidate must also catch a NaN, or its speed means nothing
                bad = a.copy()
                bad.reshape(-1)[-1] = np.nan
                assert not any(fn() for fn in candidates(bad).values())
                old_wall, old_cpu = results["dot (old)"]
                for name, (wall, cpu) in results.items():
                    print(f"{batch:>6} {str(fuse):>5} {kind:>6} {str(a.shape):>12} {name:>13} "
                          f"{wall * 1e6:9.2f} {cpu * 1e6:8.2f} {wall / old_wall:9.2f} {cpu / old_cpu:8.2f}")


if __name__ == "__main__":
    main()
