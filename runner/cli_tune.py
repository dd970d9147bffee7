"""``simwire tune``: optimize a diagram's parameters for a cost (PSO or differential evolution).

Added to the ``simwire`` parser by :func:`add_commands` (see :func:`simwire.cli.build_parser`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXAMPLES = """\
examples:
  simwire tune motor_pid --spec tune.yaml                    PSO with the spec's options -> out/motor_pid/tune
  simwire tune motor_pid --spec tune.yaml --iterations 20 --particles 10 --seed 1 -o out/t
  simwire tune motor_pid --spec tune.yaml --optimizer de     scipy differential evolution instead
  simwire tune motor_pid --spec tune.yaml --workers 2        split each population over 2 processes
  simwire tune motor_pid --spec tune.yaml --scheduler tcp://10.0.0.5:8786   ... over a Dask cluster

spec (YAML):
  parameters: {pid.kp: [0, 50], pid.ki: [0, 100], pid.kd: [0, 2]}
  optimizer: pso                 # defaults of the thesis: particles 25, iterations 625, c1 1, c2 2, inertia 0.5
  options: {seed: 1}
  cost: {type: iae, signals: [rec.reference - rec.angle]}   # or thesis_fitness, ise, itae, mean_abs
"""


def cmd_tune(args) -> int:
    from .tune import load_spec, tune
    from .tune.report import write_tune_report
    spec = load_spec(args.spec)
    result = tune(args.diagram, spec, optimizer=args.optimizer, iterations=args.iterations,
                  particles=args.particles, seed=args.seed, workers=args.workers,
                  scheduler=args.scheduler, quiet=args.quiet)
    out = Path(args.output) if args.output else Path("out") / Path(str(args.diagram)).stem / "tune"
    json_path = result.write_json(out / "tune.json")
    _html, md = write_tune_report(result, out)
    opt = result.opt
    print(f"{args.diagram}: {result.spec.optimizer} {opt.status} after {opt.iterations} iterations, "
          f"{opt.evaluations} simulations in {result.wall_time:.3g} s "
          f"({1e3 * result.wall_time / max(1, opt.evaluations):.3g} ms each)")
    print(f"  cost: {result.initial_cost:.6g} with the diagram's values -> {opt.cost:.6g} tuned")
    for name, value in result.best.items():
        print(f"  {name} = {value:.6g}")
    if result.failures:
        print(f"  {result.failures} simulations failed or went non-finite (cost = penalty {spec.penalty:g})")
    print(f"  written: {json_path}, {md} (+ report.html, PNGs)")
    on_bounds = result.at_bounds()
    if on_bounds:  # a search stopped by its box: the true optimum may be outside
        listed = ", ".join(f"{n} = {x:.6g} (its {side} bound)" for n, x, side, _b in on_bounds)
        one = len(on_bounds) == 1
        print(f"note: {listed} {'sits on a search bound' if one else 'sit on search bounds'}, so the "
              f"optimum may lie beyond; widen {'that bound' if one else 'those bounds'} "
              f"in {args.spec} and tune again")
    if opt.status == "interrupted":
        print("simwire: tuning interrupted; the best so far was written", file=sys.stderr)
        return 130
    return 0


def add_commands(subparsers) -> None:
    """Add ``tune`` to the ``simwire`` sub-command parsers."""
    from .cli import MAX_WORKERS, population, positive_int, seed_int, text_value, worker_count
    p = subparsers.add_parser(
        "tune", help="tune diagram parameters with PSO or differential evolution",
        description="Optimize block parameters of a diagram for a cost over recorded signals. Every "
                    "iteration simulates the whole population as one batch. Writes DIR/tune.json (best "
                    "values, cost history) and DIR/report.md + report.html (default DIR: "
                    "out/<diagram>/tune).",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    p.add_argument("diagram", type=text_value, help="diagram YAML file, or the name of a shipped diagram")
    p.add_argument("--spec", required=True, type=text_value, metavar="TUNE.yaml", help="tuning spec: parameters, bounds, cost")
    p.add_argument("-o", "--output", type=text_value, metavar="DIR", help="output folder (default out/<diagram>/tune)")
    p.add_argument("--optimizer", choices=("pso", "de"), help="override the spec's optimizer")
    p.add_argument("--iterations", type=positive_int, metavar="N", help="batched evaluations (PSO default 625)")
    p.add_argument("--particles", type=population, metavar="N", help="population size (PSO default 25)")
    p.add_argument("--seed", type=seed_int, metavar="S", help="random seed (same seed, same result)")
    p.add_argument("--workers", type=worker_count, default=1, metavar="N",
                   help=f"split each population over N local worker processes (default 1: this process; "
                        f"at most {MAX_WORKERS})")
    p.add_argument("--scheduler", type=text_value, metavar="tcp://HOST:PORT",
                   help="split each population over the workers of a running Dask cluster")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_tune)
