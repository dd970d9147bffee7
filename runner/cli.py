"""The ``simwire`` command line.

Exit codes: 0 success, 1 a run that failed (results up to the failure are kept),
2 bad input (diagram, parameters, options), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from . import __version__
from .errors import BlockRuntimeError, DiagramError, SimulationInterrupted, SimwireError

EPILOG = """\
examples:
  simwire run motor_pid                          run a shipped diagram, results in out/motor_pid
  simwire run diagrams/motor_pid.yaml -o out/a --plot
  simwire run motor_pid --set pid.kp=12 --set time.stop=2
  simwire run motor_pid --sweep pid.kp=1:20:100  100 gains in ONE vectorized run
  simwire run motor_pid --sweep pid.kp=[5,10] --sweep pid.kd=0.2:0.6:3   a 2x3 grid
  simwire run motor_pid --sets gains.csv         one batch member per CSV row (header: block.param)
  simwire run diagrams/bldc_adaptive.yaml --monte-carlo "plant.p=normal(1, 0.2)x200" --seed 1
  simwire check diagrams/motor_pid.yaml          validate only
  simwire blocks                                 every block type with ports and parameters
  simwire blocks control.pid                     one block type in full
  simwire draw motor_pid -o motor_pid.svg        the block diagram as a picture
  simwire report motor_pid                       HTML + Markdown report (drawing, plots, tables)
  simwire linearize motor_pid --input motor.voltage --output motor.angle
  simwire design pd --plant "3.492/s^2" --dt 1/69.9 --hold foh --overshoot 20 --rise-time 0.041
  simwire export-fmu diagrams/motor_pid.yaml --block motor --backend c -o motor.fmu
each command has its own --help with more examples.
"""


def _parse_set(items) -> dict:
    from .yamlio import load_text
    overrides = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise DiagramError(f"--set {item!r}: expected NAME=VALUE (e.g. pid.kp=300 or time.stop=2)")
        parsed = load_text(value) if value.strip() else None
        if parsed is None:
            raise DiagramError(f"--set {item!r}: no value after '='")
        overrides[key.strip()] = parsed
    return overrides


def _batch(args):
    from .sweep import combine, parse_sweeps, read_parameter_sets
    batch = parse_sweeps(args.sweep or [])
    if args.sets:
        batch = combine(batch, read_parameter_sets(args.sets))
    return batch


def _compile(args, batch=None):
    from .compiler import compile as compile_model
    from .diagram import load_diagram
    diagram = load_diagram(args.diagram, overrides=_parse_set(args.set))
    return compile_model(diagram, batch=batch, solver=getattr(args, "solver", None),
                         fuse=False if getattr(args, "no_fuse", False) else None,
                         engine=getattr(args, "engine", None))


def cmd_run(args) -> int:
    batch = _batch(args)
    if getattr(args, "monte_carlo", None):
        from .diagram import load_diagram
        from .montecarlo import monte_carlo_batch
        from .sweep import combine
        diagram = load_diagram(args.diagram, overrides=_parse_set(args.set))
        batch = combine(batch, monte_carlo_batch(args.monte_carlo, diagram, seed=args.seed))
    model = _compile(args, batch)
    out_dir = Path(args.output) if args.output else Path("out") / model.diagram.name
    try:
        result = model.run(out_dir=out_dir, quiet=args.quiet, record_every=args.every, states=args.states)
    except (BlockRuntimeError, SimulationInterrupted) as exc:
        result = getattr(exc, "result", None)
        kept = f" ({len(result.time)} samples up to t = {result.time[-1]:g} s kept in {out_dir})" \
            if result is not None and len(result.time) else ""
        print(f"simwire: run failed: {exc}{kept}", file=sys.stderr)
        return 130 if isinstance(exc, SimulationInterrupted) else 1
    print(result.summary())
    if getattr(args, "monte_carlo", None):
        from .montecarlo import envelope_table, format_table
        print(format_table(envelope_table(result, result.names), "max |signal| over the run, across members"))
    print(f"  written: {out_dir / 'results.csv'}, results.npz, meta.json")
    if args.plot and result.names:
        png = out_dir / "plot.png"
        result.plot(file=png)
        print(f"  plot: {png}")
    return 0


def cmd_check(args) -> int:
    model = _compile(args, _batch(args))
    n_blocks = len(model.graph.blocks)
    print(f"{args.diagram}: ok - {n_blocks} blocks, {len(model.graph.drivers)} connections, "
          f"{model.nx} continuous states, {model.n_steps} steps of {float(model.h):g} s, "
          f"batch {model.batch}")
    print("  order: " + " -> ".join(model.graph.order))
    return 0


def _block_lines(cls, full=False):
    lines = [f"{cls.type_name:<28} {cls.summary()}"]
    if not full:
        return lines
    import inspect
    doc = inspect.getdoc(cls) or ""
    body = "\n".join(doc.splitlines()[1:]).strip()
    if body:
        lines += ["", textwrap.indent(body, "  "), ""]
    lines.append(f"  kind: {cls.kind}")
    for title, ports in (("inputs", cls.inputs), ("outputs", cls.output_ports)):
        if ports:
            lines.append(f"  {title}:")
            for port in ports:
                width = "inherited" if port.width is None else port.width
                extra = ", optional" if port.optional else ""
                alias = f" (also: {', '.join(port.aliases)})" if port.aliases else ""
                unit = f" [{port.unit}]" if port.unit else ""
                lines.append(f"    {port.name}{alias}{unit}  width {width}{extra}  {port.doc}".rstrip())
        elif title == "inputs" and cls.variadic_inputs:
            lines.append("  inputs: any name you wire to it")
        else:
            names = _default_ports(cls, title)
            if names:
                lines.append(f"  {title} (set by the parameters; with the defaults): {', '.join(names)}")
    if cls.params:
        lines.append("  parameters:")
        for prm in cls.params:
            default = "required" if prm.required else repr(prm.default)
            unit = f" [{prm.unit}]" if prm.unit else ""
            choices = f" one of {', '.join(map(str, prm.choices))};" if prm.choices else ""
            lines.append(f"    {prm.name}{unit} ({prm.kind}, default {default}){choices}  {prm.doc}".rstrip())
    return lines


def _default_ports(cls, title):
    """Port names of an instance with default parameters (for blocks whose ports vary)."""
    try:
        blk = cls("example", {})
    except (DiagramError, TypeError, ValueError):
        return []
    return blk.input_names() if title == "inputs" else blk.output_names()


def cmd_blocks(args) -> int:
    from .block import registry
    types = registry()
    if args.type:
        cls = types.get(args.type)
        if cls is None:
            import difflib
            close = difflib.get_close_matches(args.type, list(types), n=3)
            raise DiagramError(f"unknown block type '{args.type}'" +
                               (f"; did you mean {', '.join(close)}?" if close else ""))
        print("\n".join(_block_lines(cls, full=True)))
        return 0
    for name in sorted(types):
        print("\n".join(_block_lines(types[name], full=args.long)))
        if args.long:
            print()
    return 0


def _add_model_options(p):
    p.add_argument("diagram", help="diagram YAML file, or the name of a shipped diagram (motor_pid)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a value: block.param=V, time.stop=V, time.step=V or a diagram "
                        "parameter NAME=V (repeatable; V may be an expression like 1/69.9)")
    p.add_argument("--sweep", action="append", metavar="block.param=VALUES",
                   help="run a batch in one vectorized simulation: start:stop:count or [v1, v2, ...];"
                        " several --sweep form a grid")
    p.add_argument("--sets", metavar="CSV", help="parameter sets, one batch member per row; "
                                                 "header names block.param columns")
    p.add_argument("--solver", choices=("rk4", "heun", "euler", "expm"), help="override time.solver")
    p.add_argument("--engine", choices=("auto", "python", "native"),
                   help="override options.engine: 'native' runs the step loop as generated C "
                        "(accelerator mode; every block needs C), 'python' the Python master, "
                        "'auto' (default) native when possible")
    p.add_argument("--no-fuse", action="store_true",
                   help="integrate linear blocks one by one instead of as one state-space system")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="simwire", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Block diagrams and FMU co-simulation for control engineers: "
                    "YAML diagrams on a fixed-step master.", epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"simwire {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    run = sub.add_parser("run", help="simulate a diagram and write results",
                         description="Simulate a diagram; write results.csv, results.npz and meta.json "
                                     "to -o DIR (default out/<diagram name>).",
                         formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    _add_model_options(run)
    run.add_argument("-o", "--output", metavar="DIR", help="result folder (default out/<diagram name>)")
    run.add_argument("--plot", action="store_true", help="also write DIR/plot.png of every recorded signal")
    run.add_argument("--every", type=int, default=1, metavar="N", help="record every N-th step only")
    run.add_argument("--states", action="store_true", help="also record every block's states (block.x)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.add_argument("--monte-carlo", action="append", metavar="block.param=DIST(a,b)xN",
                     help="N randomly perturbed members in one batched run: normal(mean, std) or "
                          "uniform(low, high) multiplying each element (normal+/uniform+ add); "
                          "prints min/percentile/max envelopes")
    run.add_argument("--seed", type=int, default=None, help="random seed of --monte-carlo")
    run.set_defaults(func=cmd_run)

    check = sub.add_parser("check", help="load and compile a diagram without running it",
                           description="Validate a diagram: every problem is listed with file:line.")
    _add_model_options(check)
    check.set_defaults(func=cmd_check)

    blocks = sub.add_parser("blocks", help="list block types with their ports and parameters")
    blocks.add_argument("type", nargs="?", help="show one block type in full")
    blocks.add_argument("-l", "--long", action="store_true", help="ports and parameters of every type")
    blocks.set_defaults(func=cmd_blocks)
    from .cli_analysis import add_commands; add_commands(sub)  # noqa: E702 - linearize, rlocus, design
    from .cli_report import add_commands as _add_report; _add_report(sub)  # noqa: E702 - draw, report
    from .cli_tune import add_commands as _add_tune; _add_tune(sub)  # noqa: E702 - tune
    from .cli_fmu import add_commands as _add_fmu; _add_fmu(sub)  # noqa: E702 - export-fmu, validate-fmu
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except DiagramError as exc:
        print(f"simwire: error: {exc}", file=sys.stderr)
        return 2
    except SimwireError as exc:
        print(f"simwire: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("simwire: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
