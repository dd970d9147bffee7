"""``simwire workbench [FOLDER]``: the browser workbench over a folder of diagrams.

The lead wires :func:`add_commands` into :mod:`simwire.cli` (``add_commands(subparsers)``).
"""

from __future__ import annotations

import argparse
import sys

HELP = "open the browser workbench over a folder of diagrams (needs simwire[workbench])"

DESCRIPTION = """\
Start a local web server with a page over the diagrams in FOLDER (and the shipped
diagrams): the diagram drawing, a block inspector (ports, parameters, their units and
defaults), runs with scopes that draw while the run goes, a stop button that keeps the
results, analysis (linearize, Bode, step, root locus with a gain you drag, PD/PID
design) and actions (export an FMU, a report, tuning).

Parameter edits are overrides of the run, as --set; "save" shows the diff first and then
writes the values into the YAML file, keeping its comments and layout.  Results go where
the CLI puts them: FOLDER/out/workbench/DIAGRAM/RUN/ (results.csv, results.npz, meta.json).

Security: the server listens on 127.0.0.1 only (unless --host), on a random free port
(unless --port), and answers only requests carrying the random access token printed in
the URL; it reads and writes files inside FOLDER only.  Ctrl-C stops it.
"""

EPILOG = """\
examples:
  simwire workbench                          the diagrams of the current folder, opens the browser
  simwire workbench diagrams --no-browser    print the URL only (open it yourself)
  simwire workbench . --port 8765            a fixed port
  python -m simwire.workbench diagrams       the same without the simwire command

needs aiohttp and ruamel.yaml: pip install 'simwire[workbench]'
"""


def _port(text) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {value}")
    return value


def add_arguments(p) -> None:
    p.add_argument("folder", nargs="?", default=".", metavar="FOLDER",
                   help="the folder of diagrams the workbench may read and write (default: the current one)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=_port, default=0, help="port to listen on (default 0: a free one)")
    p.add_argument("--no-browser", action="store_true", help="do not open the page in the browser")
    p.add_argument("--token", default=None,
                   help="the access token (default: a new random one; for tests and scripts)")
    p.add_argument("--no-shipped", action="store_true", help="do not list the diagrams shipped with simwire")


def add_commands(subparsers) -> None:
    """Add ``workbench`` to the ``simwire`` subcommands (``func=cmd_workbench``)."""
    p = subparsers.add_parser("workbench", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=cmd_workbench)


def cmd_workbench(args) -> int:
    from pathlib import Path
    from .extras import require
    require("aiohttp", "simwire workbench")  # a missing extra: one line naming it (exit 2)
    require("ruamel.yaml", "simwire workbench")
    from .workbench.server import serve
    folder = Path(args.folder)
    if not folder.is_dir():
        print(f"simwire: {folder}: not a folder", file=sys.stderr)
        return 2
    if args.token is not None and len(args.token) < 8:
        print("simwire: --token must have at least 8 characters", file=sys.stderr)
        return 2
    try:
        serve(folder, host=args.host, port=args.port, open_browser=not args.no_browser, token=args.token,
              shipped=not args.no_shipped)
    except OSError as exc:  # the port is taken, the address is not this machine's
        print(f"simwire: cannot listen on {args.host}:{args.port}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m simwire.workbench", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return cmd_workbench(parser.parse_args(argv))
