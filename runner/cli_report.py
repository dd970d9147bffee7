"""``simwire draw`` and ``simwire report``: the diagram drawing and the run report.

Added to the ``simwire`` parser by :func:`add_commands` (see :func:`simwire.cli.build_parser`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXAMPLES = """\
examples:
  simwire draw motor_pid -o motor_pid.svg          the block diagram as SVG (or .png, .pdf)
  simwire draw diagrams/motor_pid.yaml --set pid.kp=12 -o d.png
  simwire report motor_pid                         out/motor_pid/report/report.html and report.md
  simwire report motor_pid --set time.stop=1 -o out/short
  simwire report motor_pid --sweep "pid.kp=linspace(5, 15, 5)"   one report of a 5-member batch
  simwire report motor_pid --sweep "pid.kp=linspace(1, 40, 400)" --statistics 5,25,50,75,95
                                                   envelopes across 400 members, no traces kept
"""


def cmd_draw(args) -> int:
    from .cli import _parse_set
    from .diagram import load_diagram
    from .draw import _format, draw, layout
    fmt = _format(args.output, args.format)      # a bad format fails before any work
    diagram = load_diagram(args.diagram, overrides=_parse_set(args.set))
    out = Path(args.output) if args.output else Path("out") / diagram.name / f"diagram.{fmt}"
    lay = layout(diagram)
    out.parent.mkdir(parents=True, exist_ok=True)
    draw(lay, file=out, fmt=fmt, title=None if args.no_title else diagram.name)
    print(f"{out}: {len(lay.boxes)} blocks, {len(lay.wires)} wires "
          f"({sum(w.feedback for w in lay.wires)} feedback)")
    return 0


def cmd_report(args) -> int:
    from .cli import _batch, _parse_set
    from .report import build_report
    batch = _batch(args)
    statistics = None
    if args.statistics is not None:
        from .stats import StatisticsSpec
        statistics = StatisticsSpec(quantiles=tuple(args.statistics))
    report = build_report(args.diagram, args.output, overrides=_parse_set(args.set), batch=batch,
                          solver=args.solver, fuse=False if args.no_fuse else None, quiet=args.quiet,
                          statistics=statistics, record_every=args.every,
                          failures="alone" if batch.size > 1 and not args.fail_fast else "stop")
    meta = report.result.meta
    print(report.result.summary())
    print(f"  report: {report.html}, {report.markdown}")
    status = meta.get("status")
    if status != "completed":
        print(f"simwire: run {status}: {meta.get('reason')} (the report shows the samples up to then)",
              file=sys.stderr)
        return 130 if status == "interrupted" else 1
    return 0


def add_commands(subparsers) -> None:
    """Add ``draw`` and ``report`` to the ``simwire`` sub-command parsers."""
    from .cli import _add_model_options, add_population_options, positive_int, text_value
    draw = subparsers.add_parser(
        "draw", help="draw the block diagram (SVG, PNG or PDF)",
        description="Draw a diagram: blocks with their ports, wires, feedback loops routed back "
                    "below the blocks, sub-diagrams framed.",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    draw.add_argument("diagram", type=text_value, help="diagram YAML file, or the name of a shipped diagram (motor_pid)")
    draw.add_argument("--set", action="append", metavar="NAME=VALUE",
                      help="override a value before drawing (block.param=V, repeatable)")
    draw.add_argument("-o", "--output", type=text_value, metavar="FILE",
                      help="output file (default out/<diagram name>/diagram.svg)")
    draw.add_argument("--format", choices=("svg", "png", "pdf"), help="default: from the file suffix")
    draw.add_argument("--no-title", action="store_true", help="leave out the diagram's name above it")
    draw.set_defaults(func=cmd_draw)

    report = subparsers.add_parser(
        "report", help="run a diagram and write an HTML and Markdown report",
        description="Run a diagram and write report.html (self-contained) and report.md (with PNG "
                    "figures) to -o DIR (default out/<diagram name>/report): the drawing, a summary, "
                    "one plot per recorder and the final values.",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EXAMPLES)
    _add_model_options(report)
    report.add_argument("-o", "--output", type=text_value, metavar="DIR", help="report folder (default out/<diagram name>/report)")
    report.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    report.add_argument("--every", type=positive_int, default=1, metavar="N", help="record every N-th step only")
    add_population_options(report)  # --statistics: envelope figures instead of traces
    report.set_defaults(func=cmd_report)
