"""Finding block types: the built-in modules of ``simwire.blocks`` and entry points.

Third parties add blocks through the ``simwire.blocks`` entry-point group; each entry
point names a module (importing it registers its classes) or a block class.
"""

from __future__ import annotations

import importlib
import pkgutil
import warnings
from importlib.metadata import entry_points

_loaded = False


def load_all() -> None:
    """Import every built-in block module and every ``simwire.blocks`` entry point once."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    import simwire.blocks as package
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            importlib.import_module(f"simwire.blocks.{info.name}")
    importlib.import_module("simwire.fmus.fmu_block")  # type: fmu (imports fmpy only when used)
    importlib.import_module("simwire.fmus.export_runtime")  # fmu.export_input (inside exported FMUs)
    for ep in entry_points(group="simwire.blocks"):
        try:
            ep.load()
        except Exception as exc:  # a broken plug-in must not break the built-ins
            warnings.warn(f"simwire: block plug-in {ep.name!r} failed to load: {exc}")
