"""``python -m simwire ...``: the ``simwire`` command (same options, output and exit codes)."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
