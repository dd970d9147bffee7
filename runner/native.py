"""The native engine: the whole fixed-step loop of a diagram as generated C.

Simulink users know it as accelerator mode.  When every block of a compiled diagram
supplies C for its outputs and derivatives (:meth:`simwire.block.Block.native`), the
master's schedule -- output pass in feedthrough order, recording, RK4/Heun/Euler stages
re-running only the blocks the stages need -- is printed as one C function, compiled with
the system compiler (cached, :mod:`simwire.cbuild`) and called through :mod:`ctypes` on
chunks of steps.  The arithmetic is the Python master's, operation for operation
(``-ffp-contract=off``), so results agree to rounding; what changes is that a step costs
microseconds instead of a Python call per block and stage.

Batch members are independent simulations: each chunk runs them one after another,
split over the machine's cores in threads (ctypes releases the GIL).  Between chunks
Python streams results to disk, updates the progress bar and sees Ctrl-C.  A non-finite
recorded value or state stops a member where it happened; the run then reports the block
and port as the Python master does, with every earlier step kept.

Blocks without C (discrete blocks, co-simulation units, FMUs, the exoskeleton's arm and
kinematics, table/cubic/noise sources) run on the Python master; ``options: {engine:
auto}`` (the default) chooses the native engine only when everything has C and a compiler
is present.  A fused linear group has C (dense mat-vecs, :func:`matvec_c`); where the
Python engine would collapse the step into matrices the native loop still steps the
stages, which is faster (:meth:`simwire.master.Model._choose_engine`).
"""

from __future__ import annotations

import ctypes
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .cbuild import build_cached
from .errors import DiagramError

ENGINES = ("auto", "python", "native")
_PTR = ctypes.c_void_p


@dataclass
class NativeCode:
    """A block's C for the native engine.

    The bodies are C statements.  ``outputs`` sees ``double t``, ``const double *x`` (the
    block's states, NULL without), ``const double *const *u`` (``u[i]``: input ``i`` in
    declaration order), ``const double *P`` (this block's parameter row) and writes
    ``double *const *y`` (``y[j]``: output ``j``).  ``derivatives`` sees the same and
    writes ``double *dx``.

    Attributes
    ----------
    outputs, derivatives : str
    params : ndarray, shape (1 or batch, n)
        The values behind ``P``: one row for all members or one per member.
    support : tuple of str
        File-scope C the bodies call (helper functions, included libraries); identical
        texts from several blocks are emitted once.
    combined : str
        Optional: outputs and derivatives in one body (sees ``y`` and ``dx``), used where
        the derivatives follow the outputs with the same inputs -- a block whose outputs
        and derivatives share most of their work (the adaptive controller) pays once.
    """

    outputs: str
    derivatives: str = ""
    params: np.ndarray = field(default_factory=lambda: np.zeros((1, 0)))
    support: tuple = ()
    combined: str = ""


class NativeLoop:
    """The generated step loop of one model (built by :func:`build`)."""

    def __init__(self, fn, model, layout):
        self._fn = fn
        self.model = model
        self.S_off, self.S_width, self.P, self.p_stride, self.rec_width = layout

    def loop(self, stream, progress, every, check, pos):
        """Run every step into ``stream``; ``pos = [k, t]`` follows the progress."""
        m = self.model
        B, n = m.batch, m.n_steps
        X = np.ascontiguousarray(m.x0, dtype=float).copy()
        S = np.zeros((B, self.S_width))
        for slot, value in enumerate(m.signals0):
            off = self.S_off[slot]
            S[:, off:off + value.shape[1]] = value
        fail = np.zeros((B, 2), dtype=np.int64)
        assert stream.width == self.rec_width and stream.buf.flags.c_contiguous
        chunk = int(min(65536, max(16, 131072 // B)))
        workers = max(1, min(os.cpu_count() or 1, B, 8))
        ranges = [(i * B // workers, (i + 1) * B // workers) for i in range(workers)]
        h, t0 = float(m.h), m.t0
        call = self._fn
        ptrs = [a.ctypes.data for a in (X, S, self.P, stream.buf, stream.tbuf, fail)]

        def run(k0, k1, b0, b1):
            call(b0, b1, B, k0, k1, n, t0, h, every, *ptrs[:3], self.p_stride, *ptrs[3:5], int(check), ptrs[5])

        pool = ThreadPoolExecutor(workers) if workers > 1 else None
        try:
            k0 = 0
            while k0 <= n:
                k1 = min(n + 1, k0 + chunk)
                if pool is None:
                    run(k0, k1, 0, B)
                else:
                    list(pool.map(lambda r: run(k0, k1, *r), ranges))
                if fail[:, 0].any():
                    raise self._failure(fail, S, X, stream, every, pos)
                stream.advance((k1 - 1) // every + 1)
                pos[0], pos[1] = min(k1, n), t0 + min(k1, n) * h
                progress.update(pos[0])
                k0 = k1
        finally:
            if pool is not None:
                pool.shutdown()

    def _failure(self, fail, S, X, stream, every, pos):
        """The error of the earliest non-finite value (member rows already stopped there)."""
        m = self.model
        stops = np.where(fail[:, 0] == 1, fail[:, 1], fail[:, 1] + 1)
        stops = np.where(fail[:, 0] > 0, stops, np.iinfo(np.int64).max)
        b = int(np.argmin(stops))
        kf = int(stops[b])
        stream.advance(-(-kf // every))  # the rows of every step before the failure
        t = m.t0 + kf * float(m.h)
        pos[0], pos[1] = kf, t
        sig = [S[b:b + 1, self.S_off[i]:self.S_off[i] + v.shape[1]] for i, v in enumerate(m.signals0)]
        return m.nonfinite_error(sig, X[b:b + 1], t)


def matvec_c(dst: str, off, rows: int, cols: int, vec, add: bool = False) -> str:
    """C of a dense mat-vec over a block's parameter row: ``dst[r] = sum_j M[r, j] v_j``.

    Parameters
    ----------
    dst : str
        The C array written, ``dst[r]`` for ``r < rows``.
    off : int or str
        Where the row-major ``rows x cols`` matrix starts in ``P``.
    vec : callable
        ``vec(j)`` -> the C expression of ``v_j`` (``j`` a C expression).
    add : bool
        ``dst[r] = dst[r] + (sum)``: a term added to what ``dst`` holds, as numpy's
        ``y + M @ v`` adds a whole product.

    Notes
    -----
    The sum runs over ``j`` in index order, as numpy's einsum and small reductions do;
    ``@`` on 2-D arrays goes through BLAS, which may group the products differently,
    so a block using ``@`` agrees with this to rounding, not bit for bit.
    """
    total = f"{dst}[r] + acc" if add else "acc"
    return (f"  for (int r = 0; r < {rows}; ++r) {{\n"
            f"    double acc = P[{off} + r * {cols}] * {vec('0')};\n"
            f"    for (int j = 1; j < {cols}; ++j) acc += P[{off} + r * {cols} + j] * {vec('j')};\n"
            f"    {dst}[r] = {total};\n  }}")


# ---------------------------------------------------------------------- generation
def _function(kind, index, body):
    tail = {"out": "double *const *y", "der": "double *dx", "both": "double *const *y, double *dx"}[kind]
    return (f"static void b{index}_{kind}(double t, const double *x, const double *const *u, "
            f"const double *P, {tail}) {{\n  (void)t; (void)x; (void)u; (void)P;\n{body}\n}}\n")


def _signal_layout(model):
    offs, width = [], 0
    for value in model.signals0:
        offs.append(width)
        width += value.shape[1]
    return offs, width


def build(model, codes: dict, state_columns=()) -> NativeLoop:
    """Generate, compile and load the step loop of ``model`` from the blocks' ``codes``.

    ``state_columns`` lists ``(name, width, offset)`` of the states recorded after the
    signals (``run(states=True)``)."""
    S_off, S_width = _signal_layout(model)
    names = [e.name for e in model.major]
    index = {name: i for i, name in enumerate(names)}
    supports, parts = [], []
    for name in names:
        code = codes[name]
        for text in code.support:
            if text not in supports:
                supports.append(text)
        parts.append(_function("out", index[name], code.outputs))
        if code.derivatives:
            parts.append(_function("der", index[name], code.derivatives))
        if code.combined:
            parts.append(_function("both", index[name], code.combined))
    P, p_off = _params(model, codes, names)
    state_off = {e.name: e.sl.start for e in model.major if e.sl is not None}
    state_columns = list(state_columns)
    W = sum(w for _n, _s, w, _u in model.recorded) + sum(w for _n, w, _o in state_columns)
    combinable = _combinable(model, codes, names)
    body = _Printer(model, index, p_off, state_off, combinable).loop(S_off, S_width, state_columns, W)
    source = "\n".join(["#include <math.h>", "#include <string.h>", *supports, *parts, body])
    path = build_cached(source, prefix="engine")
    if path is None:
        raise DiagramError("the native engine needs a C compiler (cc or gcc; or set CC)")
    lib = ctypes.CDLL(str(path))
    fn = lib.simwire_run
    L = ctypes.c_long
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, L, L, L, ctypes.c_double, ctypes.c_double,
                   ctypes.c_int, _PTR, _PTR, _PTR, L, _PTR, _PTR, ctypes.c_int, _PTR]
    fn.restype = None
    loop = NativeLoop(fn, model, (S_off, S_width, P, P.shape[1] if P.shape[0] > 1 else 0, W))
    loop.source_path = str(path.with_suffix(".c"))
    return loop


def _params(model, codes, names):
    # a block without parameters (math.sum) gives an empty row: reshape(-1, 0) cannot
    rows = [np.asarray(codes[n].params, dtype=float).reshape(-1, np.shape(codes[n].params)[-1])
            if np.size(codes[n].params) else np.zeros((1, 0)) for n in names]
    batched = max((r.shape[0] for r in rows), default=1)
    offs, col = {}, 0
    for n, r in zip(names, rows):
        offs[n] = col
        col += r.shape[1]
    P = np.zeros((batched, max(col, 1)))
    for n, r in zip(names, rows):
        P[:, offs[n]:offs[n] + r.shape[1]] = r
    return np.ascontiguousarray(P), offs


def _combinable(model, codes, names):
    """Blocks whose derivatives may be computed with their outputs: they have a combined
    body and every input they read is written before them in the pass (or never)."""
    producer = {}
    for i, name in enumerate(names):
        for slot in model.major[i].outs:
            producer[slot] = i
    out = set()
    for i, name in enumerate(names):
        if codes[name].combined and all(producer.get(s, -1) < i for s in model.major[i].ins):
            out.add(name)
    return out


class _Printer:
    """The C of the step loop, statement by statement, following the Python master."""

    def __init__(self, model, index, p_off, state_off, combinable):
        self.m, self.index, self.p_off, self.state_off = model, index, p_off, state_off
        self.combinable = combinable
        self.deriv_off = {name: sl.start for _fn, sl, _ins, _p, name in model.derivs}
        self.minor = [entry[5] for entry in model.minor]

    def loop(self, S_off, S_width, state_columns, W):
        m = self.m
        nx = max(m.nx, 1)
        lines = ["void simwire_run(int b0, int b1, int B, long k0, long k1, long n_steps, double t0, "
                 "double h, int every, double *X, double *S, const double *P, long p_stride, double *rec, "
                 "double *tbuf, int check, long *fail) {",
                 f"  const long NX = {m.nx}, NS = {S_width};",
                 "  const double half = 0.5 * h, sixth = h / 6.0;",
                 "  for (int b = b0; b < b1; ++b) {",
                 "    double *x = X + b * NX, *s = S + b * NS;",
                 "    const double *p = P + b * p_stride;",
                 f"    double k1v[{nx}], k2v[{nx}], k3v[{nx}], k4v[{nx}], xs[{nx}];",
                 "    (void)k2v; (void)k3v; (void)k4v; (void)xs; (void)half; (void)sixth;"]
        for name, i in self.index.items():
            e = m.major[i]
            lines.append(f"    const double *const u{i}[] = {{{', '.join(f's + {S_off[j]}' for j in e.ins) or '0'}}};")
            lines.append(f"    double *const y{i}[] = {{{', '.join(f's + {S_off[j]}' for j in e.outs) or '0'}}};")
        lines += ["    if (fail[2 * b]) continue;", "    for (long k = k0; k < k1; ++k) {",
                  "      const double t = t0 + k * h;"]
        done = self.block_pass(list(self.index), "x", "t", "k1v" if m.nx else None)
        lines += done[0]
        lines += self.record(S_off, state_columns, W)
        lines.append("      if (k == n_steps) break;")
        lines += self.solver(done[1])
        lines += ["      if (check) {", "        double sum = 0.0;",
                  "        for (long i = 0; i < NX; ++i) sum += x[i];",
                  "        if (!isfinite(sum)) { fail[2 * b] = 2; fail[2 * b + 1] = k; break; }", "      }",
                  "    }", "  }", "}"]
        return "\n".join(lines)

    def record(self, S_off, state_columns, W):
        """Copy the recorded signals (then states) into the row of step ``k``, checked."""
        lines = ["      if (k % every == 0) {", "        const long row = k / every;",
                 f"        double *r = rec + (row * B + b) * {W};", "        double sum = 0.0;"]
        sources = [("s", S_off[slot], width) for _n, slot, width, _u in self.m.recorded]
        sources += [("x", off, width) for _n, width, off in state_columns]
        col = 0
        for array, off, width in sources:
            lines.append(f"        for (int j = 0; j < {width}; ++j) {{ r[{col} + j] = {array}[{off} + j]; "
                         f"sum += r[{col} + j]; }}")
            col += width
        return lines + ["        if (check && !isfinite(sum)) { fail[2 * b] = 1; fail[2 * b + 1] = k; break; }",
                        "        if (b == 0) tbuf[row] = t;", "      }"]

    def block_pass(self, names, xv, t, kv):
        """The output calls of ``names`` at ``(t, xv)``; ``(lines, blocks whose
        derivatives went into ``kv`` on the way)``."""
        lines, done = [], set()
        for name in names:
            i = self.index[name]
            x = f"{xv} + {self.state_off[name]}" if name in self.state_off else "0"
            args = f"{t}, {x}, u{i}, p + {self.p_off[name]}, y{i}"
            if kv is not None and name in self.combinable and name in self.deriv_off:
                lines.append(f"      b{i}_both({args}, {kv} + {self.deriv_off[name]});")
                done.add(name)
            else:
                lines.append(f"      b{i}_out({args});")
        return lines, done

    def derivs(self, xv, t, kv, done):
        return [f"      b{self.index[name]}_der({t}, {xv} + {sl.start}, u{self.index[name]}, "
                f"p + {self.p_off[name]}, {kv} + {sl.start});"
                for _fn, sl, _ins, _p, name in self.m.derivs if name not in done]

    def stage(self, xv, t, kv):
        lines, done = self.block_pass(self.minor, xv, t, kv)
        return lines + self.derivs(xv, t, kv, done)

    def solver(self, done_k1):
        m = self.m
        if not m.nx:
            return []
        loop = "      for (long i = 0; i < NX; ++i) "
        lines = self.derivs("x", "t", "k1v", done_k1)
        if m.solver == "euler":
            return lines + [loop + "x[i] = x[i] + h * k1v[i];"]
        if m.solver == "heun":
            return lines + [loop + "xs[i] = x[i] + h * k1v[i];", *self.stage("xs", "t + h", "k2v"),
                            loop + "x[i] = x[i] + (0.5 * h) * (k1v[i] + k2v[i]);"]
        return lines + [
            "      const double th = t + half;",
            loop + "xs[i] = x[i] + half * k1v[i];", *self.stage("xs", "th", "k2v"),
            loop + "xs[i] = x[i] + half * k2v[i];", *self.stage("xs", "th", "k3v"),
            loop + "xs[i] = x[i] + h * k3v[i];", *self.stage("xs", "t + h", "k4v"),
            loop + "x[i] = x[i] + sixth * (k1v[i] + 2.0 * (k2v[i] + k3v[i]) + k4v[i]);"]
