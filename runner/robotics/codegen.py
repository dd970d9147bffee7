"""Python source for the derived expressions, printed by sympy's code printers.

Each :class:`~simwire.robotics.derive.Function` becomes two functions in one module:

- ``NAME(q, ...)``: vectorized numpy over a leading batch axis (arguments ``(B, n)`` or
  ``(n,)``, broadcast against each other), returning ``(B,) + shape``;
- ``NAME_s(q, ...)``: the same arithmetic on plain floats with :mod:`math` (arguments are
  sequences of floats), returning a flat tuple.  For one batch member this is several
  times faster than numpy on 1-element arrays, which is what an unbatched diagram asks.

Common subexpressions are shared within each function (``sympy.cse``); nothing is
simplified.  The source is plain text made from our own expressions only.
"""

from __future__ import annotations

import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter


def _printers():
    return (NumPyPrinter({"fully_qualified_modules": True, "full_prec": True}),
            PythonCodePrinter({"fully_qualified_modules": True, "full_prec": True}))


def _unpack_numpy(args):
    shapes = ", ".join(f"numpy.shape({name})[:-1]" for name, _ in args)
    lines = [f"    _shape = numpy.broadcast_shapes({shapes})"]
    for name, symbols in args:
        # one contiguous row per variable: elementwise ops on strided views are slower
        unpacked = ", ".join(map(str, symbols)) + ("," if len(symbols) == 1 else "")
        lines.append(f"    {unpacked} = numpy.ascontiguousarray(numpy.moveaxis({name}, -1, 0))")
    return lines


def function_source(fn) -> str:
    """Source text of the numpy and the scalar version of one function."""
    numpy_printer, math_printer = _printers()
    replacements, reduced = sp.cse(fn.outputs, symbols=sp.numbered_symbols("_c"))
    names = ", ".join(name for name, _ in fn.args)
    body_np = _unpack_numpy(fn.args)
    body_s = [f"    {', '.join(map(str, symbols))}{',' if len(symbols) == 1 else ''} = {name}"
              for name, symbols in fn.args]
    for sym, expr in replacements:
        body_np.append(f"    {sym} = {numpy_printer.doprint(expr)}")
        body_s.append(f"    {sym} = {math_printer.doprint(expr)}")
    body_np.append(f"    _out = numpy.empty(_shape + {tuple(fn.shape)!r})")
    for flat, expr in enumerate(reduced):
        index = ", ".join(str(i) for i in np.unravel_index(flat, fn.shape))
        body_np.append(f"    _out[..., {index}] = {numpy_printer.doprint(expr)}")
    body_np.append("    return _out")
    outs = ", ".join(math_printer.doprint(expr) for expr in reduced)
    body_s.append(f"    return ({outs}{',' if len(reduced) == 1 else ''})")
    return "\n".join([f"def {fn.name}({names}):", *body_np, "", "",
                      f"def {fn.name}_s({names}):", *body_s, ""])


def module_source(functions, header: str) -> str:
    """A whole module: header comment lines, imports and every function."""
    parts = ["\n".join(f"# {line}" for line in header.splitlines()),
             "import math  # noqa: F401 - used by the scalar functions",
             "import numpy  # noqa: F401 - used by the vectorized functions", ""]
    for fn in functions:
        parts += ["", function_source(fn)]
    return "\n".join(parts) + "\n"
