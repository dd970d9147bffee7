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

from simwire.extras import require

from .derive import SYMBOLIC_FEATURE

sp = require("sympy", SYMBOLIC_FEATURE)
from sympy.printing.numpy import NumPyPrinter  # noqa: E402 - after the check for sympy
from sympy.printing.pycode import PythonCodePrinter  # noqa: E402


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


# ---------------------------------------------------------------------- C (native engine)
def c_function_source(fn, prefix: str) -> str:
    """C of one function: ``static void PREFIX_NAME(const double *q, ..., double *out)``.

    The same cse'd expressions as :func:`function_source`, printed by sympy's C99 printer
    with 17 significant digits, so the C does the generated Python's operations in the
    same order (the native engine compiles with ``-ffp-contract=off``).

    Parameters
    ----------
    fn : simwire.robotics.derive.Function
        The function: argument groups, flat outputs, shape.
    prefix : str
        Prefix of the C function's name (unique per model, so that two arms in one
        generated file do not collide).

    Returns
    -------
    str
        A file-scope C function writing the flat outputs to ``out``.
    """
    from sympy.printing.c import C99CodePrinter
    printer = C99CodePrinter({"precision": 17})
    replacements, reduced = sp.cse(fn.outputs, symbols=sp.numbered_symbols("_c"))
    params = ", ".join(f"const double *{name}" for name, _ in fn.args)
    lines = [f"static void {prefix}_{fn.name}({params}, double *out) {{"]
    for name, symbols in fn.args:
        unpacked = ", ".join(f"{sym} = {name}[{i}]" for i, sym in enumerate(symbols))
        lines.append(f"  const double {unpacked};")
        lines.append("  " + " ".join(f"(void){sym};" for sym in symbols))
    for sym, expr in replacements:
        lines.append(f"  const double {sym} = {printer.doprint(expr)};")
    for flat, expr in enumerate(reduced):
        lines.append(f"  out[{flat}] = {printer.doprint(expr)};")
    return "\n".join(lines + ["}", ""])


#: LU with partial pivoting in the order of LAPACK's dgetf2 (row scaling by the reciprocal
#: pivot) and dgetrs/dtrsm (column-oriented substitutions), the factorization behind
#: numpy's ``linalg.solve``; OpenBLAS's kernels group some sums differently, so the two
#: agree to rounding (~1e-15 relative for the arms' mass matrices), not bit for bit
_C_SOLVE = """\
static void {P}_solve(double *A, double *b) {{
  for (int k = 0; k < {N}; ++k) {{
    int p = k;
    double big = fabs(A[k * {N} + k]);
    for (int i = k + 1; i < {N}; ++i)
      if (fabs(A[i * {N} + k]) > big) {{ big = fabs(A[i * {N} + k]); p = i; }}
    if (p != k) {{
      for (int j = 0; j < {N}; ++j) {{
        const double s = A[k * {N} + j]; A[k * {N} + j] = A[p * {N} + j]; A[p * {N} + j] = s;
      }}
      const double s = b[k]; b[k] = b[p]; b[p] = s;
    }}
    const double r = 1.0 / A[k * {N} + k];
    for (int i = k + 1; i < {N}; ++i) {{
      const double l = A[i * {N} + k] * r;
      A[i * {N} + k] = l;
      for (int j = k + 1; j < {N}; ++j) A[i * {N} + j] = A[i * {N} + j] - l * A[k * {N} + j];
    }}
  }}
  for (int j = 0; j < {N}; ++j)
    for (int i = j + 1; i < {N}; ++i) b[i] = b[i] - b[j] * A[i * {N} + j];
  for (int j = {N} - 1; j >= 0; --j) {{
    b[j] = b[j] / A[j * {N} + j];
    for (int i = 0; i < j; ++i) b[i] = b[i] - b[j] * A[i * {N} + j];
  }}
}}

/* (M + diag(armature)) qdd = tau - (C qd + G) - damping * qd, as SerialArm.forward;
   damping and armature may be NULL */
static void {P}_forward(const double *q, const double *qd, const double *tau, const double *g,
                        const double *damping, const double *armature, double *qdd) {{
  double mb[{NN} + {N}];
  {P}_mass_bias(q, qd, g, mb);
  for (int i = 0; i < {N}; ++i) {{
    qdd[i] = tau[i] - mb[{NN} + i];
    if (damping) qdd[i] = qdd[i] - damping[i] * qd[i];
  }}
  if (armature)
    for (int i = 0; i < {N}; ++i) mb[i * {N} + i] = mb[i * {N} + i] + armature[i];
  {P}_solve(mb, qdd);
}}
"""


def c_support_source(functions, prefix: str, n: int, header: str) -> str:
    """File-scope C of every function (:func:`c_function_source`) and the forward
    dynamics ``PREFIX_forward`` (an LU solve of the mass matrix, see ``_C_SOLVE``).

    Parameters
    ----------
    functions : list of simwire.robotics.derive.Function
        Must include ``mass_bias`` (``M`` row-major, then ``C qd + G``).
    prefix : str
        Prefix of every C name.
    n : int
        Number of joints.
    header : str
        Comment lines put first.

    Returns
    -------
    str
    """
    parts = ["\n".join(f"/* {line} */" for line in header.splitlines())]
    parts += [c_function_source(fn, prefix) for fn in functions]
    parts.append(_C_SOLVE.format(P=prefix, N=n, NN=n * n))
    return "\n".join(parts)
