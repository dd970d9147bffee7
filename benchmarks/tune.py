"""The thesis's full PSO tuning: 25 particles x 625 iterations = 15,625 simulations.

Tunes ``diagrams/exo_cascade.yaml`` (9 cascade PID gains, thesis fitness eq. 3.88) with
``benchmarks/tune_specs/exo_cascade.yaml`` when both exist, else ``motor_pid`` with
``benchmarks/tune_specs/motor_pid.yaml``, and reports on this machine:

- the wall time of the whole tuning (each iteration = ONE batched simulation of the swarm),
  the time per simulation, and the share spent compiling batches;
- the time of evaluating the 25 particles one by one (each a batch of one), measured on
  ``--single-iterations`` swarms of the same run in the same process, extrapolated to all
  iterations, and its ratio to the batched run (also per iteration on the same swarms).

    python -m benchmarks.tune [--diagram NAME --spec FILE] [--iterations 625] [--particles 25]
                              [--single-iterations 2] [--workers 1] [-o out/bench/tune]

Targets: issue 4, the full tuning in under 10 minutes and batching >= 10x faster than one
by one; issue 11 (W4), the full tuning in under 60 s.

Measured on the 2-core machine (exo_cascade: 12,000 steps of 0.05 s per simulation, expm):
before issue 11, on the Python engine, 502 s for the 15,625 simulations (32.1 ms each, 0.80 s
per iteration; one by one 534 ms per simulation, 16.6x slower than batched).  On the native
engine (issue 11): 56.2 s (3.6 ms per simulation, 0.090 s per iteration); one by one 17.9 ms
per simulation, 5.0x slower than batched -- single runs got 30x faster, so batching now buys
less than the 10x of issue 4 (what it still shares: the trajectory and inverse dynamics
computed once per chunk, one compile, one Python round trip per iteration).  With the
collapsed step of 4 members side by side in AVX2 vectors (issue 11): 70.1 s in one process
(0.112 s per iteration, of which about 43 ms the simulation on both cores, the rest
compiling the batch, the C's generation and the cost), 49.8 s with ``--workers 2`` (two
processes, each a half swarm: the Python parts run on both cores too).  The same run of
the code before it took 90-93 s that day (the machine's speed drifts: the 56.2 s above
was a faster day).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from simwire.diagram import find_diagram
from simwire.tune import EvaluationSetup, PSO, SwarmEvaluator, load_spec, tune

HERE = Path(__file__).resolve().parent


def default_target():
    for name in ("exo_cascade", "motor_pid"):
        spec = HERE / "tune_specs" / f"{name}.yaml"
        if find_diagram(name).is_file() and spec.is_file():
            return name, spec
    raise SystemExit("no diagram with a tuning spec found")


def swarms(spec, count):
    """The first ``count`` swarms a PSO run of the spec evaluates (same seed, a cheap stand-in cost)."""
    low = np.array([p.low for p in spec.parameters])
    high = np.array([p.high for p in spec.parameters])
    seen = []
    o = spec.options

    def record(X):
        seen.append(X.copy())
        return np.sum(((X - low) / (high - low) - 0.5) ** 2, axis=1)

    PSO(low, high, particles=o["particles"], iterations=count, c1=o["c1"], c2=o["c2"], inertia=o["inertia"],
        velocity_clamp=o["velocity_clamp"], seed=o["seed"]).minimize(record)
    return seen


def one_by_one(evaluator, populations):
    """Seconds per iteration, evaluating the members one at a time; and batched on the same swarms."""
    single, batched = [], []
    for X in populations:
        start = time.perf_counter()
        for row in X:
            evaluator(row[None, :])
        single.append(time.perf_counter() - start)
        start = time.perf_counter()
        evaluator(X)
        batched.append(time.perf_counter() - start)
    return float(np.mean(single)), float(np.mean(batched))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--diagram")
    ap.add_argument("--spec")
    ap.add_argument("--iterations", type=int)
    ap.add_argument("--particles", type=int)
    ap.add_argument("--single-iterations", type=int, default=2)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("-o", "--output", default="out/bench/tune")
    args = ap.parse_args(argv)
    name, spec_path = (args.diagram, Path(args.spec)) if args.diagram else default_target()
    spec = load_spec(spec_path).with_optimizer(None, iterations=args.iterations, particles=args.particles)
    n_it, n_p = spec.options["iterations"], spec.options["particles"]
    print(f"diagram {name}, spec {spec_path}: PSO {n_p} particles x {n_it} iterations = {n_p * n_it} simulations, "
          f"{args.workers} worker(s)")

    started = time.perf_counter()
    result = tune(name, spec, workers=args.workers, quiet=False)
    wall = time.perf_counter() - started
    sims = result.opt.evaluations
    print(f"full tuning: {result.wall_time:.1f} s optimizing ({wall:.1f} s with setup and the before/after run), "
          f"{1e3 * result.wall_time / sims:.3f} ms per simulation, {result.wall_time / result.opt.iterations:.3f} s "
          f"per iteration; best cost {result.opt.cost:.6g} (diagram's values {result.initial_cost:.6g}), "
          f"{result.failures} penalized")
    for key, value in result.best.items():
        print(f"  {key} = {value:.6g}")

    evaluator = SwarmEvaluator(EvaluationSetup.create(name, spec))
    single, same = one_by_one(evaluator, swarms(spec, args.single_iterations))
    compile_share = evaluator.compile_time / max(1e-12, evaluator.compile_time + evaluator.run_time)
    extrapolated = single * n_it
    per_iteration = result.wall_time / result.opt.iterations
    print(f"one by one: {single:.3f} s per iteration of {n_p} single runs ({1e3 * single / n_p:.2f} ms each), "
          f"measured on {args.single_iterations} iterations -> {extrapolated:.1f} s for {n_it} iterations")
    print(f"batched on the same swarms: {same:.3f} s per iteration")
    print(f"ratio one-by-one / batched: {single / per_iteration:.1f}x (against the full run), "
          f"{single / same:.1f}x (same swarms)")
    print(f"compiling batches: {100 * compile_share:.2f} % of evaluation time in the one-by-one/same-swarm runs")
    verdict = (f"targets: full tuning {'<' if result.wall_time < 600 else '>='} 10 min (issue 4), "
               f"{'<' if result.wall_time < 60 else '>='} 60 s (issue 11, W4); "
               f"batching {'>=' if single / per_iteration >= 10 else '<'} 10x (issue 4)")
    print(verdict)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    result.write_json(out / "tune.json")
    summary = {"diagram": name, "spec": str(spec_path), "particles": n_p, "iterations": n_it, "simulations": sims,
               "workers": args.workers, "wall_time_s": result.wall_time,
               "time_per_simulation_ms": 1e3 * result.wall_time / sims, "time_per_iteration_s": per_iteration,
               "one_by_one_per_iteration_s": single, "one_by_one_extrapolated_s": extrapolated,
               "batched_same_swarms_per_iteration_s": same, "ratio_vs_full_run": single / per_iteration,
               "ratio_same_swarms": single / same, "compile_share": compile_share,
               "best": result.best, "best_cost": result.opt.cost, "initial_cost": result.initial_cost}
    (out / "benchmark.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"written: {out / 'benchmark.json'}, {out / 'tune.json'}")


if __name__ == "__main__":
    main()
