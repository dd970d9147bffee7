"""``simwire export-fmu`` and ``simwire validate-fmu``.

Exit codes as for every command: 0 success, 1 an FMU with problems, 2 bad input.
"""

from __future__ import annotations

import sys
from pathlib import Path

EPILOG = """\
examples:
  simwire export-fmu diagrams/motor_pid.yaml --block motor -o fmus/build/motor.fmu
  simwire export-fmu diagrams/motor_pid.yaml --block pid --backend c -o fmus/build/pid.fmu
  simwire export-fmu diagrams/motor_pid.yaml --subsystem err,pid,motor --backend c -o loop.fmu
  simwire validate-fmu fmus/build/motor.fmu
"""


def cmd_export_fmu(args) -> int:
    from .cli import _parse_set
    from simwire.fmus.export import export_fmu, validate
    path = export_fmu(args.diagram, args.output, block=args.block, subsystem=args.subsystem,
                      backend=args.backend, model_name=args.name, overrides=_parse_set(args.set))
    problems = validate(path)
    print(f"{path}: FMI 2.0 co-simulation FMU ({args.backend} back end)")
    for problem in problems:
        print(f"  problem: {problem}", file=sys.stderr)
    return 1 if problems else 0


def cmd_validate_fmu(args) -> int:
    from simwire.fmus.export import validate
    if not Path(args.fmu).is_file():
        from .errors import DiagramError
        raise DiagramError(f"FMU file '{args.fmu}' not found")
    problems = validate(args.fmu)
    for problem in problems:
        print(f"{args.fmu}: {problem}")
    if not problems:
        print(f"{args.fmu}: no problems found")
    return 1 if problems else 0


def add_commands(sub) -> None:
    """Add ``export-fmu`` and ``validate-fmu`` to the ``simwire`` subcommands."""
    import argparse
    exp = sub.add_parser("export-fmu", help="export a block, sub-diagram or diagram as an FMU",
                         description="Export a block (--block), the blocks under a prefix or a comma "
                                     "list of blocks (--subsystem), or the whole diagram as an FMI 2.0 "
                                     "co-simulation FMU.  --backend python (pythonfmu; needs Python on the "
                                     "target) exports anything; --backend c compiles generated C (no "
                                     "Python on the target) for linear and discrete blocks.",
                         formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    exp.add_argument("diagram", help="diagram YAML file, or the name of a shipped diagram")
    which = exp.add_mutually_exclusive_group()
    which.add_argument("--block", metavar="NAME", help="export this block")
    which.add_argument("--subsystem", metavar="PREFIX", help="export the blocks under PREFIX/ "
                                                             "(a sub-diagram), or a comma list of blocks")
    exp.add_argument("-o", "--output", required=True, metavar="FILE.fmu", help="FMU file to write")
    exp.add_argument("--backend", choices=("python", "c"), default="python", help="default: python")
    exp.add_argument("--name", help="model name and identifier (default: the output file's name)")
    exp.add_argument("--set", action="append", metavar="NAME=VALUE",
                     help="override a diagram value before exporting (as for simwire run)")
    exp.set_defaults(func=cmd_export_fmu)
    val = sub.add_parser("validate-fmu", help="check an FMU with fmpy's validation",
                         description="Run fmpy's validation on an FMU; print every problem (exit 1 if any).")
    val.add_argument("fmu", help="the .fmu file")
    val.set_defaults(func=cmd_validate_fmu)
