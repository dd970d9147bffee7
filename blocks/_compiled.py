"""Batched native code for large symbolic expressions (C via sympy's printer, gcc, ctypes).

The regressors of the adaptive BLDC controller have thousands of operations after common
subexpression elimination; evaluated as numpy expressions over a batch they cost about
one numpy call per operation (~0.5-1 us each), which makes a 300k-step run take minutes.
Here each function is printed as C (``sympy.cse`` + ``C99CodePrinter``), compiled once
with the system C compiler and called through :mod:`ctypes` on a ``(batch, n_args)``
buffer, one row per batch member.

Shared objects are cached by :mod:`simwire.cbuild` (with their sources, which the
native engine includes).  Without a working compiler
:func:`compile_functions` returns None and callers use their numpy lambdas.
"""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter

from simwire.cbuild import BuildError, build_cached, cache_dir  # noqa: F401 - cache_dir re-exported

_PTR = ctypes.c_void_p


def c_function(name: str, args, exprs) -> str:
    """C source of ``void name(int B, const double *in, double *out)`` over B rows."""
    printer = C99CodePrinter()
    repl, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("c_"))
    lines = [f"void {name}(int B, const double *in, double *out) {{",
             "  for (int b = 0; b < B; ++b) {",
             f"    const double *a = in + (long)b * {len(args)};",
             f"    double *o = out + (long)b * {len(exprs)};"]
    lines += [f"    const double {printer.doprint(s)} = a[{i}];" for i, s in enumerate(args)]
    lines += [f"    const double {printer.doprint(s)} = {printer.doprint(e)};" for s, e in repl]
    lines += [f"    o[{i}] = {printer.doprint(e)};" for i, e in enumerate(reduced)]
    lines += ["  }", "}"]
    return "\n".join(lines)


def c_scalar_function(name: str, args, exprs) -> str:
    """C source of ``static void name(double arg0, ..., double *out)`` (one member)."""
    printer = C99CodePrinter()
    repl, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("c_"))
    params = ", ".join(f"double {printer.doprint(a)}" for a in args)
    lines = [f"static void {name}({params}, double *o) {{"]
    lines += [f"  const double {printer.doprint(s)} = {printer.doprint(e)};" for s, e in repl]
    lines += [f"  o[{i}] = {printer.doprint(e)};" for i, e in enumerate(reduced)]
    return "\n".join(lines + ["}"])


class Native:
    """One compiled function: ``fn(inp, out)`` with C-contiguous float64 arrays."""

    def __init__(self, cfunc, n_in, n_out):
        self._f, self.n_in, self.n_out = cfunc, n_in, n_out

    def __call__(self, inp: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        if out is None:
            out = np.empty((inp.shape[0], self.n_out))
        self._f(inp.shape[0], inp.ctypes.data, out.ctypes.data)
        return out

    def bind(self, inp: np.ndarray, out: np.ndarray):
        """A call without arguments on fixed buffers (the pointers are looked up once:
        ``ndarray.ctypes`` costs microseconds, as much as the arithmetic of one member)."""
        f, b, pin, pout = self._f, inp.shape[0], inp.ctypes.data, out.ctypes.data
        assert inp.flags.c_contiguous and out.flags.c_contiguous
        return lambda: f(b, pin, pout)


def compile_functions(functions: dict) -> dict | None:
    """Compile ``{name: (args, exprs)}`` into ``{name: Native}``; None without a compiler."""
    header = "#include <math.h>\n"
    source = header + "\n\n".join(c_function(n, a, e) for n, (a, e) in functions.items()) + "\n"
    try:
        target = build_cached(source)
    except (OSError, BuildError):
        return None
    if target is None:
        return None
    return load(str(target), {name: (len(a), len(e)) for name, (a, e) in functions.items()})


def included_source(library: str, prefix: str) -> str:
    """The C source of a library built here, its functions renamed ``prefix_name`` and
    made static, for inclusion in other generated code (the native engine)."""
    text = Path(library).with_suffix(".c").read_text()
    return re.sub(r"^void (\w+)\(", lambda m: f"static void {prefix}_{m.group(1)}(", text, flags=re.M)


def load(path: str, sizes: dict) -> dict | None:
    """``{name: Native}`` from a built library; ``sizes`` maps name to (n_in, n_out)."""
    try:
        lib = ctypes.CDLL(path)
    except OSError:
        return None
    out = {"_path": path}
    for name, (n_in, n_out) in sizes.items():
        cfunc = getattr(lib, name)
        cfunc.argtypes = [ctypes.c_int, _PTR, _PTR]
        cfunc.restype = None
        out[name] = Native(cfunc, n_in, n_out)
    return out
