"""Batch scaling: the cost per member of a motor_pid sweep at batch 100, 1000 and 10,000.

Runs ``diagrams/motor_pid.yaml`` (the motor angle recorded at every step) as a ``--sweep``
of ``pid.kp`` over ``linspace(5, 15, batch)`` for ``--stop`` simulated seconds at
h = 1e-4, on the native engine (and, with ``--python``, on the Python master), and
prints the loop time per member and step (the one-off compile excluded: ``meta
["loop_time_s"]``) and its ratio to the smallest batch.  The batches run in turn, round
after round (``--rounds``), so that a drifting machine speed affects them alike; the
median of the rounds is reported.

    python -m benchmarks.batch_scaling [--batches 100 1000 10000] [--stop 0.2] [--rounds 5] [--python]

Target (issue 11): per-member cost at batch 10,000 within 1.2x of batch 100 (no
super-linear growth).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram
from simwire.tune.reuse import recording_only


def model(batch: int, stop: float, engine: str):
    """motor_pid swept over ``batch`` values of kp, recording the angle only."""
    diagram = recording_only(load_diagram(find_diagram("motor_pid"), {"time.stop": stop, "time.step": 1e-4}),
                             {"rec.angle"})
    diagram.options["engine"] = engine
    return compile(diagram, batch=Batch(size=batch, values={"pid.kp": list(np.linspace(5, 15, batch))}))


def per_member_step(m) -> float:
    """Seconds of the run's loop per member and step."""
    result = m.run(quiet=True)
    return result.meta["loop_time_s"] / (m.batch * m.n_steps)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, nargs="+", default=[100, 1000, 10000])
    parser.add_argument("--stop", type=float, default=0.2, help="simulated seconds (0.2: 2000 steps)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--python", action="store_true", help="the Python master too (slower)")
    args = parser.parse_args(argv)
    engines = ["native"] + (["python"] if args.python else [])
    print(f"motor_pid sweep of pid.kp, {args.stop:g} s at h = 1e-4, angle recorded every step, "
          f"{os.cpu_count()} cores, median of {args.rounds} rounds")
    for engine in engines:
        models = {b: model(b, args.stop, engine) for b in args.batches}
        for m in models.values():  # compiled and loaded before the clock
            m.run(quiet=True)
        times = {b: [] for b in args.batches}
        for _ in range(args.rounds):
            for b, m in models.items():
                times[b].append(per_member_step(m))
        base = float(np.median(times[args.batches[0]]))
        print(f"\n{engine}: {'batch':>7} {'ns / member-step':>17} {'ratio':>7} {'target':>7}")
        for b in args.batches:
            med = float(np.median(times[b]))
            target = "" if b == args.batches[0] else "<= 1.2"
            print(f"{'':>{len(engine) + 1}} {b:>7} {med * 1e9:>17.2f} {med / base:>7.2f} {target:>7}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
