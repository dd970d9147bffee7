"""``python -m simwire.workbench [FOLDER]``: the same as ``simwire workbench``."""

import sys

from ..cli_workbench import main

if __name__ == "__main__":
    sys.exit(main())
