"""Master overhead: motor_pid through simwire against a hand-written numpy RK4 loop.

Runs ``diagrams/motor_pid.yaml`` for 10 s at h = 1e-4 (100,000 steps) and, in the same
process, a hand-written RK4 loop over the closed loop's state-space model (python-control
``feedback``), recording the motor angle at every step in both.  Then the same with a
batch of 1000 swept Kp values (one vectorized run against one batched loop).  Prints the
best of ``--repeat`` times and the ratio simwire / hand-written.

    python -m benchmarks.master [--stop 10] [--batch 1000] [--repeat 3]

Targets (issue 2): ratio <= 2.0 at batch 1 and <= 1.2 at batch 1000.
"""

from __future__ import annotations

import argparse
import time

import control as ct
import numpy as np

from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram

MOTOR = dict(Jm=0.1, Bm=1e-4, Km=0.633, Kb=0.633, Ra=0.3, La=12e-3)
PID = dict(kd=0.4084, ki=55.3120, N=1000.0)


def closed_loop(kp):
    s = ct.tf("s")
    m = MOTOR
    plant = m["Km"] / (s * ((m["Jm"] * s + m["Bm"]) * (m["La"] * s + m["Ra"]) + m["Km"] * m["Kb"]))
    pid = kp + PID["ki"] / s + PID["kd"] * s / (1 + s / PID["N"])
    return ct.ss(ct.feedback(pid * plant, 1))


def hand_rk4(kps, h, n_steps):
    """RK4 of x' = A x + B r, y = C x, r = 1, for each Kp (batched when several)."""
    systems = [closed_loop(kp) for kp in kps]
    A = np.stack([s.A for s in systems])
    Bv = np.stack([s.B[:, 0] for s in systems])
    Cv = np.stack([s.C[0] for s in systems])
    batch, n = Bv.shape
    x = np.zeros((batch, n))
    y = np.empty((n_steps + 1, batch))
    if batch == 1:
        AT, b, c = A[0].T, Bv, Cv[0]

        def f(x):
            return x @ AT + b
    else:
        c = Cv

        def f(x):  # einsum is numpy's fastest batched small mat-vec here
            return np.einsum("bij,bj->bi", A, x) + Bv
    start = time.perf_counter()
    for k in range(n_steps + 1):
        y[k] = (x * c).sum(axis=1)
        if k == n_steps:
            break
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    return time.perf_counter() - start, y


def simwire_run(kps, stop, h, collapse=True):
    diagram = load_diagram(find_diagram("motor_pid"), {"time.stop": stop, "time.step": h})
    batch = Batch(size=len(kps), values={"pid.kp": list(kps)}) if len(kps) > 1 else None
    if batch is None:
        diagram = load_diagram(find_diagram("motor_pid"), {"time.stop": stop, "time.step": h,
                                                            "pid.kp": kps[0]})
    model = compile(diagram, batch=batch, collapse=collapse)
    start = time.perf_counter()
    result = model.run(quiet=True)
    return time.perf_counter() - start, result.signal("rec.angle")[:, :, 0]


def measure(kps, stop, h, repeat):
    """Best times of simwire (collapsed step, stage-by-stage step) and the hand loop,
    run in turn so that a drifting machine speed affects all three alike."""
    n_steps = int(round(stop / h))
    best = {"collapsed": np.inf, "stages": np.inf, "hand": np.inf}
    for _ in range(repeat):
        tc, yc = simwire_run(kps, stop, h, collapse=True)
        ts, ys = simwire_run(kps, stop, h, collapse=False)
        th, yh = hand_rk4(kps, h, n_steps)
        for key, value in (("collapsed", tc), ("stages", ts), ("hand", th)):
            best[key] = min(best[key], value)
    err = max(np.max(np.abs(yc - yh)), np.max(np.abs(ys - yh)))
    return best, err


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop", type=float, default=10.0)
    parser.add_argument("--step", type=float, default=1e-4)
    parser.add_argument("--batch", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"motor_pid, {args.stop:g} s at h = {args.step:g} (best of {args.repeat})")
    print("simwire = default (fused linear loop, solver step as precomputed matrices);")
    print("stages  = the same model stepped stage by stage (compile(..., collapse=False)).")
    print(f"{'batch':>6} {'simwire [s]':>12} {'stages [s]':>11} {'hand RK4 [s]':>13} "
          f"{'ratio':>7} {'ratio stages':>13} {'target':>7} {'max |dy|':>10}")
    for batch, target in ((1, 2.0), (args.batch, 1.2)):
        kps = [9.5059] if batch == 1 else list(np.linspace(5, 15, batch))
        best, err = measure(kps, args.stop, args.step, args.repeat)
        tc, ts, th = best["collapsed"], best["stages"], best["hand"]
        print(f"{batch:>6} {tc:>12.3f} {ts:>11.3f} {th:>13.3f} {tc / th:>7.2f} {ts / th:>13.2f} "
              f"{target:>7.1f} {err:>10.2e}")


if __name__ == "__main__":
    main()
