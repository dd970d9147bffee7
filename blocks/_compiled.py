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

Each function also comes in a lane form, ``name_lanes(n, in, out)`` over ``n`` members
laid out as structure of arrays (argument ``j`` of member ``l`` at ``in[j * n + l]``),
for the native engine's batches: one loop over the members whose whole body is
arithmetic, which the compiler vectorizes (AVX2 where the processor has it, chosen at
load time).  For that the printer writes small integer powers as products and ``sin`` /
``cos`` as :data:`TRIG_C` (libm's are calls, which no loop vectorizes); both forms use the
same printer, so the row form, the lane form and therefore both engines agree to the
last bit.
"""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np

from simwire.cbuild import CLONES_C, BuildError, build_cached, cache_dir  # noqa: F401 - cache_dir re-exported
from simwire.extras import require

sp = require("sympy", "the compiled symbolic models of the arm and trajectory blocks")
from sympy.printing.c import C99CodePrinter  # noqa: E402 - after the check for sympy

_PTR = ctypes.c_void_p


#: ``SIMWIRE_CLONES`` (an AVX2 copy of a function on x86-64), and ``sin`` and ``cos``
#: as arithmetic and bit operations, so that a loop over them
#: vectorizes: Cody-Waite reduction by pi/2 in three parts keeping the tail, fdlibm's
#: kernels (their coefficients) with that tail, the quadrant applied by masks.  Within
#: 1 ulp of the exact value (0.77 ulp measured; equal to glibc's in 97 % of arguments)
#: for |x| < 1.6e6 rad, where ``n * pi/2``'s first part is exact; beyond, the error grows
#: with |x| (angles that large mean a run has already diverged); NaN for inf and NaN.
TRIG_C = "#include <string.h>\n" + CLONES_C + """
static inline __attribute__((always_inline)) void simwire_sincos(double x, double *s, double *c) {
  const double big = x * 6.36619772367581382433e-01 + 0x1.8p52, fn = big - 0x1.8p52;
  unsigned long long q, sb, cb;
  memcpy(&q, &big, sizeof q);
  const double r1 = x - fn * 1.57079632673412561417e+00, w1 = fn * 6.07710050630396597660e-11;
  const double r2 = r1 - w1, w2 = fn * 2.02226624879595063154e-21 - ((r1 - r2) - w1);
  const double r = r2 - w2, y = (r2 - r) - w2, z = r * r, v = z * r;
  const double sr = 8.33333333332248946124e-03 + z * (-1.98412698298579493134e-04 + z *
      (2.75573137070700676789e-06 + z * (-2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)));
  const double sv = r - ((z * (0.5 * y - v * sr) - y) - v * -1.66666666666666324348e-01);
  const double cr = z * (4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 + z *
      (2.48015872894767294178e-05 + z * (-2.75573143513906633035e-07 + z * (2.08757232129817482790e-09 +
      z * -1.13596475577881948265e-11)))));
  const double hz = 0.5 * z, w = 1.0 - hz, cv = w + (((1.0 - w) - hz) + (z * cr - r * y));
  memcpy(&sb, &sv, sizeof sb);
  memcpy(&cb, &cv, sizeof cb);
  const unsigned long long odd = 0ULL - (q & 1ULL);
  unsigned long long a = (sb & ~odd) | (cb & odd), b = (cb & ~odd) | (sb & odd);
  a ^= (q & 2ULL) << 62;
  b ^= ((q + 1ULL) & 2ULL) << 62;
  memcpy(s, &a, sizeof a);
  memcpy(c, &b, sizeof b);
}
static inline __attribute__((always_inline)) double simwire_sin(double x) {
  double s, c;
  simwire_sincos(x, &s, &c);
  return s;
}
static inline __attribute__((always_inline)) double simwire_cos(double x) {
  double s, c;
  simwire_sincos(x, &s, &c);
  return c;
}
"""

#: largest |n| of an integer power written as a product (``x**n`` beyond stays ``pow``)
_MAX_PRODUCT = 8


class _LanePrinter(C99CodePrinter):
    """C99 with the vectorizable forms: ``simwire_sin``/``simwire_cos`` and small
    integer powers as products (``1.0/(x*x)`` for ``x**-2``)."""

    def _print_sin(self, expr):
        return f"simwire_sin({self._print(expr.args[0])})"

    def _print_cos(self, expr):
        return f"simwire_cos({self._print(expr.args[0])})"

    def _print_Pow(self, expr):
        base, n = expr.args
        if n.is_Integer and 1 <= abs(int(n)) <= _MAX_PRODUCT:
            b = self.parenthesize(base, 100)
            product = "*".join([b] * abs(int(n)))
            return f"({product})" if n > 0 else f"(1.0/({product}))"
        return super()._print_Pow(expr)


def _statements(args, exprs, arg, out):
    """The body of one member: ``arg(i)`` / ``out(i)`` are the C of argument ``i`` and
    result ``i``; one cse and one printer for every form of a function."""
    printer = _LanePrinter()
    repl, reduced = sp.cse(list(exprs), symbols=sp.numbered_symbols("c_"))
    lines = [f"const double {printer.doprint(s)} = {arg(i)};" for i, s in enumerate(args)]
    lines += [f"const double {printer.doprint(s)} = {printer.doprint(e)};" for s, e in repl]
    return lines + [f"{out(i)} = {printer.doprint(e)};" for i, e in enumerate(reduced)]


def c_function(name: str, args, exprs) -> str:
    """C source of ``void name(int B, const double *in, double *out)`` over B rows, and
    of its lane form ``void name_lanes(int n, const double *in, double *out)`` (see the
    module's docstring)."""
    rows = _statements(args, exprs, lambda i: f"a[{i}]", lambda i: f"o[{i}]")
    lanes = _statements(args, exprs, lambda i: f"in[{i} * n + l]", lambda i: f"out[{i} * n + l]")
    return "\n".join([f"void {name}(int B, const double *in, double *out) {{",
                      "  for (int b = 0; b < B; ++b) {",
                      f"    const double *a = in + (long)b * {len(args)};",
                      f"    double *o = out + (long)b * {len(exprs)};",
                      *("    " + ln for ln in rows), "  }", "}",
                      "SIMWIRE_CLONES",
                      f"void {name}_lanes(int n, const double *in, double *out) {{",
                      "#pragma omp simd",
                      "  for (int l = 0; l < n; ++l) {", *("    " + ln for ln in lanes), "  }", "}"])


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
    header = "#include <math.h>\n" + TRIG_C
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
    made static, for inclusion in other generated code (the native engine), which
    includes :data:`TRIG_C` before it."""
    text = Path(library).with_suffix(".c").read_text().replace(TRIG_C, "")  # included once by its user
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
