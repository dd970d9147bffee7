"""Optional dependencies: each serves one feature and comes with one pip extra.

The core install (``pip install simwire``) runs, analyses and exports diagrams of the
block library's numeric blocks.  A feature that needs more names its extra when the
module is missing, in one line, instead of an ``ImportError`` traceback from deep inside::

    simwire: error: this needs sympy (for the robot arm models), which is not installed:
    pip install 'simwire[symbolic]'

``simwire[all]`` installs every extra (the Makefile's ``make run`` and ``make test`` do).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import SimwireError

#: top-level module -> the pip extra that installs it (pyproject.toml's optional-dependencies)
EXTRAS = {
    "sympy": "symbolic",
    "dask": "distributed",
    "distributed": "distributed",
    "zarr": "distributed",
    "pythonfmu": "fmu-python",
    "markdown": "report",
    "aiohttp": "workbench",
    "ruamel": "workbench",
}


class MissingExtraError(SimwireError, ImportError):
    """A feature's optional dependency is not installed; the message names the extra."""


def require(module: str, feature: str) -> ModuleType:
    """Import ``module`` for ``feature``, or raise :class:`MissingExtraError` naming its extra.

    Parameters
    ----------
    module : str
        A module name whose top-level package is a key of :data:`EXTRAS` (``"sympy"``,
        ``"distributed"``, ``"sympy.printing.c"``).
    feature : str
        What needs it, as the user knows it (``"--backend python"``).

    Returns
    -------
    module
        The imported module.
    """
    top = module.partition(".")[0]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name is not None and exc.name.partition(".")[0] != top:
            raise  # the package is there but itself misses something: not ours to rename
        raise MissingExtraError(f"this needs {top} (for {feature}), which is not installed: "
                                f"pip install 'simwire[{EXTRAS[top]}]'") from None
