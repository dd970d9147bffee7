"""``simwire export-fmu`` and ``simwire validate-fmu``.

Exit codes as for every command: 0 success, 1 an FMU with problems, 2 bad input.  For
``validate-fmu`` a file that does not exist or is no zip archive at all (also one cut
short, whose table of contents is lost) is bad input (exit 2, from the argument check);
every problem of a zip archive -- unsafe members, a zip bomb, damaged members, no model
description, fmpy's findings -- is a problem of the FMU (exit 1), worded as ``simwire
run`` words it (both use :func:`simwire.fmus._fmi_archive.check_archive`).
"""

from __future__ import annotations

import sys
from pathlib import Path

EPILOG = """\
examples:
  simwire export-fmu diagrams/motor_pid.yaml --block motor -o fmus/build/motor.fmu
  simwire export-fmu diagrams/motor_pid.yaml --block pid --backend c -o fmus/build/pid.fmu
  simwire export-fmu diagrams/motor_pid.yaml --subsystem err,pid,motor --backend c -o loop.fmu
  simwire export-fmu diagrams/motor_pid.yaml --block motor --backend c --fmi-version 3 -o motor3.fmu
  simwire validate-fmu fmus/build/motor.fmu
"""


def cmd_export_fmu(args) -> int:
    from .cli import _parse_set
    from simwire.fmus.export import export_fmu, validate
    path = export_fmu(args.diagram, args.output, block=args.block, subsystem=args.subsystem,
                      backend=args.backend, model_name=args.name, overrides=_parse_set(args.set),
                      fmi_version=args.fmi_version)
    problems = validate(path)
    print(f"{path}: FMI {args.fmi_version}.0 co-simulation FMU ({args.backend} back end)")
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


def _model_name(text) -> str:
    """An FMU model identifier: it names the binary and the C functions' prefix, so a C
    identifier (letters, digits, underscores; not starting with a digit)."""
    import argparse
    import re
    from .cli import _shown
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,199}", text):
        raise argparse.ArgumentTypeError(f"expected a model name of letters, digits and underscores, "
                                         f"not starting with a digit (at most 200), got {_shown(text)}")
    return text


def _fmu_file(text) -> str:
    """An existing FMU: a file that is a zip archive (what FMI requires)."""
    import argparse
    import zipfile
    from .cli import text_value
    path = Path(text_value(text))
    try:
        if not path.is_file():
            raise argparse.ArgumentTypeError(f"FMU file '{text}' not found")
        if not zipfile.is_zipfile(path):
            raise argparse.ArgumentTypeError(f"'{text}' is not an FMU (an FMU is a zip archive)")
    except OSError as exc:  # unreadable, or a name the system rejects (too long)
        raise argparse.ArgumentTypeError(f"cannot read FMU file '{text}': {exc.strerror or exc}") from None
    return text


def add_commands(sub) -> None:
    """Add ``export-fmu`` and ``validate-fmu`` to the ``simwire`` subcommands."""
    import argparse
    from .cli import text_value
    exp = sub.add_parser("export-fmu", help="export a block, sub-diagram or diagram as an FMU",
                         description="Export a block (--block), the blocks under a prefix or a comma "
                                     "list of blocks (--subsystem), or the whole diagram as an FMI 2.0 "
                                     "(or, --fmi-version 3 with --backend c, FMI 3.0) "
                                     "co-simulation FMU.  --backend python (pythonfmu; needs Python on the "
                                     "target) exports anything; --backend c compiles the native engine's "
                                     "C of the same blocks (no Python on the target; links libc and "
                                     "libm only) for every block that runs without Python (not "
                                     "source.noise, not FMU blocks).  Parameters the C keeps as "
                                     "numbers derived at export (a transfer function's realization, "
                                     "sample times) are fixed; the others stay settable.",
                         formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    exp.add_argument("diagram", type=text_value, help="diagram YAML file, or the name of a shipped diagram")
    which = exp.add_mutually_exclusive_group()
    which.add_argument("--block", type=text_value, metavar="NAME", help="export this block")
    which.add_argument("--subsystem", type=text_value, metavar="PREFIX", help="export the blocks under PREFIX/ "
                                                             "(a sub-diagram), or a comma list of blocks")
    exp.add_argument("-o", "--output", required=True, type=text_value, metavar="FILE.fmu", help="FMU file to write")
    exp.add_argument("--backend", choices=("python", "c"), default="python", help="default: python")
    exp.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, metavar="{2,3}",
                     help="FMI version of the FMU: 2 (FMI 2.0, default) or 3 (FMI 3.0 co-simulation: "
                          "binaries/x86_64-linux, Float64 variables, FMU state; --backend c only)")
    exp.add_argument("--name", type=_model_name, help="model name and identifier (default: the output file's name)")
    exp.add_argument("--set", action="append", metavar="NAME=VALUE",
                     help="override a diagram value before exporting (as for simwire run)")
    exp.set_defaults(func=cmd_export_fmu)
    val = sub.add_parser("validate-fmu", help="check an FMU: its archive, then fmpy's validation",
                         description="Check an FMU as simwire run does before using it (a zip archive; "
                                     "no absolute, '..' or link members; at most 2 GiB unpacked; a "
                                     "modelDescription.xml), test every member's checksum, then run "
                                     "fmpy's validation; print every problem (exit 1 if any).")
    val.add_argument("fmu", type=_fmu_file, help="the .fmu file")
    val.set_defaults(func=cmd_validate_fmu)
