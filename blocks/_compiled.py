"""Batched native code for large symbolic expressions (C via sympy's printer, gcc, ctypes).

The regressors of the adaptive BLDC controller have thousands of operations after common
subexpression elimination; evaluated as numpy expressions over a batch they cost about
one numpy call per operation (~0.5-1 us each), which makes a 300k-step run take minutes.
Here each function is printed as C (``sympy.cse`` + ``C99CodePrinter``), compiled once
with the system C compiler and called through :mod:`ctypes` on a ``(batch, n_args)``
buffer, one row per batch member.

Shared objects are cached in ``$SIMWIRE_CACHE/native`` (default
``~/.cache/simwire/native``) under the sha256 of their C source, so a second process
loads them in milliseconds; writes are atomic.  Without a working compiler
:func:`compile_functions` returns None and callers use their numpy lambdas.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter

_PTR = ctypes.c_void_p


def cache_dir() -> Path:
    root = os.environ.get("SIMWIRE_CACHE") or Path.home() / ".cache" / "simwire"
    return Path(root) / "native"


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


def _build(source: str, target: Path) -> bool:
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        return False
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        c_file, so_file = Path(tmp) / "f.c", Path(tmp) / "f.so"
        c_file.write_text(source)
        done = subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(so_file), str(c_file), "-lm"],
                              capture_output=True, text=True)
        if done.returncode != 0:
            return False
        os.replace(so_file, target)  # atomic: parallel builders of one source are safe
    return True


def compile_functions(functions: dict) -> dict | None:
    """Compile ``{name: (args, exprs)}`` into ``{name: Native}``; None without a compiler."""
    header = "#include <math.h>\n"
    source = header + "\n\n".join(c_function(n, a, e) for n, (a, e) in functions.items()) + "\n"
    key = hashlib.sha256(source.encode()).hexdigest()[:32]
    target = cache_dir() / f"fn_{key}.so"
    try:
        if not target.is_file() and not _build(source, target):
            return None
    except OSError:
        return None
    return load(str(target), {name: (len(a), len(e)) for name, (a, e) in functions.items()})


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
