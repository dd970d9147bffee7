"""The native engine: the whole fixed-step loop of a diagram as generated C.

Simulink users know it as accelerator mode.  Every block supplies C for its outputs,
derivatives and discrete updates (:meth:`simwire.block.Block.native`, a
:class:`NativeCode`); :class:`Emitter` prints the master's schedule -- output pass in
feedthrough order (discrete blocks and FMUs on their hits), recording, discrete updates
and unit steps, the solver stages of :data:`simwire.solvers.SCHEMES` re-running only the
blocks the stages need, or a collapsed linear step as matrices -- as one C function, compiled
with the system compiler (cached, :mod:`simwire.cbuild`) and called through
:mod:`ctypes` on chunks of steps.  The same emitter prints one member's step for an
exported C FMU (:meth:`Emitter.member_source`).  The arithmetic is the Python master's,
operation for operation (``-ffp-contract=off``), so results agree to rounding (most to
the last bit); what changes is that a step costs nanoseconds to microseconds instead of
a Python call per block and stage.

Batch members are independent simulations: each chunk steps them in tiles, a tile's
members in lockstep, split over the machine's cores in threads (ctypes releases the GIL;
one thread when FMUs are called); blocks whose outputs are the same in every member are
computed once per chunk (``simwire_times``).  A block with a lane form
(:attr:`NativeCode.lanes`: the BLDC controller, the planar arm) computes a whole tile at
once, vectorized across its members, the other blocks' statements running member by
member between those calls; the results are the one-member loop's bit for bit.
Between chunks Python draws the numbers of random sources (``feed``), streams results
to disk, updates the progress bar and sees Ctrl-C.  A non-finite recorded value or
state, or a block's failure code (an FMU's status, a table outside its range), stops a
member where it happened; the run then raises what the Python master raises, with every
earlier step kept.

``options: {engine: auto}`` (the default) chooses this engine when every block has C
and a compiler is present (a plug-in block without C, or an FMU isolated in a worker
process, is named in ``engine_reason``).  A fused linear group's mat-vecs skip the
entries that are zero in every member (:func:`matvec_c`).
"""

from __future__ import annotations

import ctypes
import functools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .cbuild import CLONES_C, build_cached
from .errors import DiagramError
from .solvers import SCHEMES, c_statements, partial_scheme

ENGINES = ("auto", "python", "native")
_PTR = ctypes.c_void_p
#: a member's failure record: code, step, block, block's code, time (the double's bits)
FAIL_WIDTH = 5
#: members stepped in lockstep by the loop (their states fit in the first-level cache);
#: fewer where blocks compute a tile at once (the lanes' buffers must fit there too)
TILE, LANE_TILE = 64, 16
# the exact test behind the sum's: a finite overflow of the sum is no failure (as on the
# Python master, which confirms the sum with np.isfinite)
NONFINITE_C = """static int simwire_nonfinite(const double *v, long n) {
  for (long i = 0; i < n; ++i) if (!isfinite(v[i])) return 1;
  return 0;
}"""
# members stepped side by side in the collapsed linear step (one AVX2 vector of doubles)
COLL_TILE = 4
# the most Phi and G entries a tile copies (COLL_TILE doubles each)
COLL_ENTRIES = 2048
# steps a member takes before the next member's turn, in loops without lane-form blocks
STEP_BLOCK = 256
# dense mat-vecs of at most this many entries are written out (see matvec_c)
UNROLL_ENTRIES = 64
# at most this many states are stepped in a member-local copy (see _Printer.loop)
LOCAL_STATES = 64
#: the next discrete states of a step (``xn``, every discrete block's side by side) are
#: computed in a scratch array: on the C stack up to this many values, beyond it on the
#: heap (allocated once per call of the generated function, freed before it returns), so
#: that a long transport delay's buffer (millions of values) cannot overflow the stack
HEAP_SCRATCH = 4096
#: the allocation of that heap scratch (a failure ends the process with a message: it
#: asks for a few MB at most per call, where the recording itself needs more)
SCRATCH_C = """#ifndef SIMWIRE_SCRATCH_DEFINED
#define SIMWIRE_SCRATCH_DEFINED
#include <stdio.h>
#include <stdlib.h>
static double *simwire_scratch(long n) {
  double *v = (double *)malloc((size_t)n * sizeof(double));
  if (!v) { fputs("simwire: no memory for the scratch of the discrete states\\n", stderr); abort(); }
  return v;
}
#endif"""

#: ``options: {flush_subnormals: true}``: subnormal results and operands as zero inside a
#: call (x86 MXCSR FTZ|DAZ, saved and restored: the setting is the calling thread's);
#: elsewhere IEEE as without the option
FLUSH = """#if defined(__SSE2__)
#include <xmmintrin.h>
#define SIMWIRE_FLUSH_BEGIN const unsigned int simwire_csr = _mm_getcsr(); _mm_setcsr(simwire_csr | 0x8040u)
#define SIMWIRE_FLUSH_END _mm_setcsr(simwire_csr)
#else
#define SIMWIRE_FLUSH_BEGIN ((void)0)
#define SIMWIRE_FLUSH_END ((void)0)
#endif
"""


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
    update : str
        Discrete blocks: the next discrete state, written to ``double *xn`` from ``t``,
        ``x`` (the discrete state), ``u`` and ``P``.  Called on the block's sample hits
        after recording, every block's from the values before any update (as the master
        does); ``outputs`` of a discrete block runs on its hits only (and at the first
        step), the held values staying in place in between.
    feed : callable, optional
        ``feed(n0, n1) -> ndarray (1 or batch, n)``: numbers computed in Python for each
        chunk of steps, in which the block has seen ``n0`` up to ``n1`` (inclusive) of its
        sample hits before a step's output pass (steps, for a block without a sample
        time): random draws, so that both engines see the same sequence.  The bodies
        read them as ``const double *F`` (this member's row; any length per chunk).
    error : callable, optional
        With it every body returns an ``int``: 0 to go on, anything else stops the
        member there and the run raises ``error(member, code, t)`` (an exception; the
        time is the block call's, a solver stage's included), keeping every row before.
    units, unit_width : callable, int
        Co-simulation units (FMUs): ``units()`` -> ``(batch, unit_width)`` uint64, called
        after the units started, whose member row the bodies see as ``const unsigned
        long long *U`` (function addresses, instances); they also see ``double H``, the
        communication step.  Members then run on one thread.  Units report their
        calls' statuses, so they come with an ``error``.
    lanes : str
        Optional, continuous blocks without ``error``: the outputs and/or derivatives of
        ``n`` members at once, which the batch loop calls once per tile of members at
        each pass and stage instead of member by member (a block whose arithmetic the
        compiler vectorizes across members: :data:`simwire.blocks._compiled.TRIG_C`).
        It sees ``int n``, ``double t``, ``const double *const *x`` (``x[l]``: member
        ``l``'s states), ``const double *const *const *u`` (``u[l][i]``), ``const double
        *const *P`` and writes ``double *const *const *y`` (``y[l][j]``) unless ``y`` is
        NULL and ``double *const *dx`` (``dx[l]``) unless ``dx`` is NULL; its results
        must be those of the one-member bodies bit for bit.
    """

    outputs: str
    derivatives: str = ""
    params: np.ndarray = field(default_factory=lambda: np.zeros((1, 0)))
    support: tuple = ()
    combined: str = ""
    update: str = ""
    feed: object = None
    error: object = None
    units: object = None
    unit_width: int = 0
    lanes: str = ""


class NativeLoop:
    """The generated step loop of one model (built by :func:`build`)."""

    def __init__(self, fn, model, layout, feeds=(), units=(), errors=None):
        self._fn = fn
        self.model = model
        self.S_off, self.S_width, self.P, self.p_stride, self.rec_width = layout
        self.feeds = list(feeds)  # (feed, period, offset) of the fed blocks, in the order of foff
        self.units = list(units)  # (units, width) of the co-simulation blocks, in the order of uoff
        self.errors = errors or {}  # block index in the pass -> its code's error(member, code, t)
        self.times, self.time_width = None, 0  # simwire_times and its row width (shared blocks)
        self._tt = None  # the scratch of simwire_times, see _times_table

    def _units(self, B):
        """The units' tables side by side, ``(B, total)`` uint64 (after they started)."""
        if not self.units:
            return np.zeros((B, 1), dtype=np.uint64)
        tables = []
        for units, width in self.units:
            table = units()
            if table is None or table.shape != (B, width):
                raise DiagramError("a co-simulation unit cannot be called from C after all")
            tables.append(table)
        return np.ascontiguousarray(np.concatenate(tables, axis=1), dtype=np.uint64)

    def _feed(self, k0, k1, B):
        """``(FD, f_stride, foff)``: every feed's numbers for steps ``k0 .. k1 - 1``."""
        def hits_before(k, period, offset):
            return 0 if k <= offset else (k - offset + period - 1) // period
        parts = [np.asarray(fn(hits_before(k0, m, o), hits_before(k1 - 1, m, o)), dtype=float)
                 for fn, m, o in self.feeds]
        foff = np.zeros(max(len(parts), 1), dtype=np.int64)
        col = 0
        for i, part in enumerate(parts):
            foff[i] = col
            col += part.shape[1]
        FD = np.zeros((B, max(col, 1)))
        for i, part in enumerate(parts):
            FD[:, foff[i]:foff[i] + part.shape[1]] = part
        return FD, FD.shape[1], foff

    def loop(self, stream, progress, every, check, pos, alone=None, threads=None):
        """Run every step into ``stream``; ``pos = [k, t]`` follows the progress.

        ``alone``: the run's ledger of members that failed alone (``Model.run(failures=
        "alone")``): a failing member is recorded there and the others go on (the C
        skips a failed member from its failure on); None stops the run at the first.
        ``threads``: most threads to split the members over (default: the cores, up to 8)."""
        m = self.model
        B, n = m.batch, m.n_steps
        X = np.ascontiguousarray(m.x0, dtype=float).copy()
        XD = np.ascontiguousarray(np.hstack(m.xd0) if m.xd0 else np.zeros((B, 1)), dtype=float)  # Model.xd_offsets
        S = np.zeros((B, self.S_width))
        for slot, value in enumerate(m.signals0):
            off = self.S_off[slot]
            S[:, off:off + value.shape[1]] = value
        fail = np.zeros((B, FAIL_WIDTH), dtype=np.int64)
        assert stream.width == self.rec_width
        chunk = int(min(65536, max(256, 2**20 // B)))  # ~10-50 ms of work between the Python checks
        UT = self._units(B)
        workers = 1 if self.units else max(1, min(threads or os.cpu_count() or 1, B, 8))
        ranges = [(i * B // workers, (i + 1) * B // workers) for i in range(workers)]
        h, t0 = float(m.h), m.t0
        call = self._fn
        ptrs = [a.ctypes.data for a in (X, XD, S, self.P, UT, stream.buf, fail)]
        seen = np.zeros(B, dtype=bool)  # members whose failure is in the ledger

        pool = ThreadPoolExecutor(workers) if workers > 1 else None
        try:
            k0 = 0
            fed_once = None if self.feeds else self._feed(0, 1, B)  # no feeds: one empty table
            TT = self._times_table(min(chunk, n + 1))
            while k0 <= n:
                k1 = min(n + 1, k0 + chunk)
                FD, f_stride, foff = fed_once or self._feed(k0, k1, B)
                fed = (FD.ctypes.data, f_stride, foff.ctypes.data)
                if self.times is not None:  # the blocks every member shares, once
                    self.times(k0, k1, t0, h, self.P.ctypes.data, TT.ctypes.data)
                # the rows of this chunk: a statistics stream keeps only these in memory
                ptrs[5] = stream.reserve(-(-k0 // every), (k1 - 1) // every + 1)

                def run(b0, b1):
                    call(b0, b1, B, k0, k1, n, t0, h, every, *ptrs[:4], self.p_stride, ptrs[4], UT.shape[1],
                         *fed, TT.ctypes.data, ptrs[5], int(check), ptrs[6])

                if pool is None:
                    run(0, B)
                else:
                    list(pool.map(lambda r: run(*r), ranges))
                if fail[:, 0].any():
                    if alone is None:
                        raise self._failure(fail, S, X, stream, every, pos)
                    self._fail_alone(fail, seen, S, X, every, alone)
                    stop = fail[:, 0] == 5
                    if stop.any():  # a stop block ends every member's run, normally
                        raise self._failure(np.where(stop[:, None], fail, 0), S, X, stream, every, pos)
                    if seen.all():  # nobody is left: the run fails with the first of them
                        raise self._failure(fail, S, X, stream, every, pos)
                stream.advance((k1 - 1) // every + 1)
                pos[0], pos[1] = min(k1, n), t0 + min(k1, n) * h
                progress.update(pos[0])
                k0 = k1
        finally:
            if pool is not None:
                pool.shutdown()

    def _times_table(self, rows):
        """The scratch ``simwire_times`` fills each chunk (every row it reads is written
        first), kept for the next run: a fresh one costs its pages' faults every run."""
        shape = (rows, max(self.time_width, 1))
        if self._tt is None or self._tt.shape != shape:
            self._tt = np.zeros(shape)
        return self._tt

    def _fail_alone(self, fail, seen, S, X, every, ledger):
        """Put every member that failed since the last chunk into ``ledger``."""
        for b in np.flatnonzero((fail[:, 0] != 0) & (fail[:, 0] != 5) & ~seen):
            seen[b] = True
            error, kept = self._member_error(int(b), fail, S, X)
            ledger.record(int(b), error, -(-kept // every))

    def _member_error(self, b, fail, S, X):
        """``(error, steps kept)`` of member ``b``'s failure (code in ``fail[b, 0]``)."""
        m = self.model
        code, k = int(fail[b, 0]), int(fail[b, 1])
        kept = k if code in (1, 3) else k + 1
        when = float(fail[b, 4:5].view(np.float64)[0])
        if code == 5:
            return m.stop_request(int(fail[b, 2]), b, when), kept
        if code >= 3:
            return self.errors[int(fail[b, 2])](b, int(fail[b, 3]), when), kept
        sig = [S[b:b + 1, self.S_off[i]:self.S_off[i] + v.shape[1]] for i, v in enumerate(m.signals0)]
        return m.nonfinite_error(sig, X[b:b + 1], m.t0 + kept * float(m.h)), kept

    def _failure(self, fail, S, X, stream, every, pos):
        """The error of the earliest failure (member rows already stopped there).

        Codes: 1 a recorded value and 2 a state became non-finite, 3 a block failed in the
        output pass, 4 after recording (updates, solver stages), 5 a stop block's input
        became nonzero (a normal end: :meth:`Model.stop_request`); rows are kept up to the
        step before (1, 3) or including it (2, 4, 5)."""
        m = self.model
        code = fail[:, 0]
        stops = np.where((code == 1) | (code == 3), fail[:, 1], fail[:, 1] + 1)
        stops = np.where(code > 0, stops, np.iinfo(np.int64).max)
        b = int(np.argmin(stops))
        error, kf = self._member_error(b, fail, S, X)
        stream.advance(-(-kf // every))  # the rows of every step before the failure
        pos[0], pos[1] = kf, m.t0 + kf * float(m.h)
        if code[b] >= 3:  # where the Python loop ends too: the step that stopped
            pos[0], pos[1] = int(fail[b, 1]), float(fail[b, 4:5].view(np.float64)[0])
        return error


def matvec_c(dst: str, off, rows: int, cols: int, vec, add: bool = False, matrix=None, array: str = "P") -> str:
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
    matrix : array_like, optional
        The matrix's values, ``(rows, cols)`` or batched ``(batch, rows, cols)``: entries
        zero in every member (and at this place in every earlier call: :data:`_PATTERNS`)
        are left out of the sums (a fused group of N chained blocks then costs O(N), not
        O(N^2)), which changes no sum (``s + 0 * v`` is ``s``) while
        the values stay finite; sparse and small matrices are unrolled.
    array : str
        The C name of the parameter row (``P`` in a block body).

    Notes
    -----
    The sum runs over ``j`` in index order, as numpy's einsum and small reductions do;
    ``@`` on 2-D arrays goes through BLAS, which may group the products differently,
    so a block using ``@`` agrees with this to rounding, not bit for bit.
    """
    used = matvec_entries(dst, off, rows, cols, vec, add, matrix, array)
    if used is not None:
        return _sparse_matvec_c(dst, off, used, vec, add, array)
    total = f"{dst}[r] + acc" if add else "acc"
    return (f"  for (int r = 0; r < {rows}; ++r) {{\n"
            f"    double acc = {array}[{off} + r * {cols}] * {vec('0')};\n"
            f"    for (int j = 1; j < {cols}; ++j) acc += {array}[{off} + r * {cols} + j] * {vec('j')};\n"
            f"    {dst}[r] = {total};\n  }}")


def matvec_entries(dst, off, rows, cols, vec, add=False, matrix=None, array="P"):
    """The entries :func:`matvec_c` sums, written out (a ``(rows, cols)`` boolean mask),
    or None when it prints the dense loop (every entry, in index order)."""
    if matrix is not None and rows and cols:
        used = np.any(np.asarray(matrix, dtype=float).reshape(-1, rows, cols) != 0, axis=0)
        used = _stable_pattern((dst, str(off), rows, cols, vec("j"), add, array), used)
        if used.sum() <= 0.5 * rows * cols:
            return used
    if rows * cols <= UNROLL_ENTRIES:
        # small matrices unrolled whole (straight-line code the compiler schedules freely),
        # every entry: the C then does not depend on the values (no new build for new gains)
        return np.ones((rows, cols), dtype=bool)
    return None


# the entries matvec_c has kept at each place (destination, offset, shape, operand) in
# this process: a pattern is printed as its union with those, so that parameters making
# other entries exactly zero (a tuning's gain at its bound 0) print the same C and reuse
# its build instead of compiling anew; the extra entries are zero and change no sum
_PATTERNS: dict = {}


def _stable_pattern(key, used):
    """``used`` joined with the pattern kept earlier at ``key`` (then kept instead)."""
    seen = _PATTERNS.get(key)
    if seen is not None and seen.shape == used.shape:
        used = seen | used
    _PATTERNS[key] = used
    return used


def _sparse_matvec_c(dst, off, used, vec, add, array):
    """The rows of :func:`matvec_c` written out over the entries in ``used`` only."""
    rows, cols = used.shape
    lines = []
    for r in range(rows):
        terms = [f"{array}[{off} + {r * cols + j}] * {vec(str(j))}" for j in np.flatnonzero(used[r])]
        acc = " + ".join(terms) if terms else "0.0"
        lines.append(f"  {dst}[{r}] = {f'{dst}[{r}] + ({acc})' if add else acc};")
    return "\n".join(lines)


# ---------------------------------------------------------------------- generation
_TAILS = {"out": "double *const *y", "der": "double *dx", "both": "double *const *y, double *dx",
          "upd": "double *xn"}


_LANES_ARGS = ("int n, double t, const double *const *x, const double *const *const *u, const double *const *P, "
               "double *const *const *y, double *const *dx")


def _function(kind, index, body, code):
    if kind == "lanes":
        return (f"static void b{index}_lanes({_LANES_ARGS}) {{\n  (void)t; (void)x; (void)u; (void)P;\n"
                f"{body}\n}}\n")
    extra = ", const double *F" if code.feed is not None else ""
    if code.units is not None:
        extra += ", const unsigned long long *U, double H"
    status = code.error is not None
    return (f"static {'int' if status else 'void'} b{index}_{kind}(double t, const double *x, "
            f"const double *const *u, const double *P, {_TAILS[kind]}{extra}) {{\n"
            f"  (void)t; (void)x; (void)u; (void)P;\n{body}\n{'  return 0;' if status else ''}}}\n")


def _signal_layout(model):
    offs, width = [], 0
    for value in model.signals0:
        offs.append(width)
        width += value.shape[1]
    return offs, width


class Emitter:
    """The C of one compiled model: its blocks' functions and the statements of the
    master's schedule, printed once for every consumer.

    :meth:`loop_source` is the native engine's batch loop (:func:`build`);
    :meth:`member_source` is the same step for one member as two functions, the output
    pass and the step after it, which an exported FMU calls (:mod:`simwire.fmus.export_c`).

    Parameters
    ----------
    model : simwire.master.Model
    codes : dict
        Block name -> :class:`NativeCode` (every block of ``model.major``).

    Attributes
    ----------
    S_off : list of int
        Where each signal slot starts in a member's signal row ``s``.
    S_width : int
    P : ndarray, shape (1 or batch, n)
        The parameter rows; ``p_off[name]`` is where a block's own row starts.
    index : dict
        Block name -> its number in the generated names (``b{i}_out``).
    time_rows : int
        After :meth:`loop_source`: the width of one step's row of the times table
        (``simwire_times``), 0 when no block is shared by the members.
    """

    def __init__(self, model, codes: dict):
        self.model = model
        self.S_off, self.S_width = _signal_layout(model)
        names = [e.name for e in model.major]
        self.names = names
        self.index = {name: i for i, name in enumerate(names)}
        self.fed = [name for name in names if codes[name].feed is not None]
        self.units = [name for name in names if codes[name].units is not None]
        self.step, self.step_scratch = collapsed_step(model), None
        if self.step is not None:
            codes = {**codes, _STEP: NativeCode("", params=self.step[0])}
            # after the signals: the collapsed step's last input term (see _Printer.collapsed)
            self.step_scratch = self.S_width
            self.S_width += 1 + self.step[2] + self.step[1]
        self.codes = codes
        self.P, self.p_off = _params(model, codes, names + ([_STEP] if self.step is not None else []))
        self.state_off = {e.name: e.sl.start for e in model.major if e.sl is not None}
        self.time_rows = 0

    def functions(self) -> list[str]:
        """The included headers, the blocks' support texts (each once) and functions."""
        supports, parts = [], []
        for name in self.names:
            code = self.codes[name]
            for text in code.support:
                if text not in supports:
                    supports.append(text)
            parts.append(_function("out", self.index[name], code.outputs, code))
            for kind, body in (("der", code.derivatives), ("both", code.combined), ("upd", code.update),
                               ("lanes", code.lanes)):
                if body:
                    parts.append(_function(kind, self.index[name], body, code))
        return ["#include <math.h>", "#include <string.h>", CLONES_C, NONFINITE_C, *supports, *parts]

    def _printer(self, combinable):
        printer = _Printer(self.model, self.codes, self.index, self.p_off, self.state_off, combinable,
                           self.fed, self.units, self.step)
        printer.step_scratch = self.step_scratch
        return printer

    def shared_blocks(self) -> list[str]:
        """Blocks whose outputs are the same in every member of a batch: no states, no
        batched parameters, inputs only from such blocks (time-only: sources and what
        they feed).  The loop computes them once per chunk, not once per member."""
        m = self.model
        if m.batch < 2:
            return []
        producer = {slot: e.name for e in m.major for slot in e.outs}
        shared = []
        for e in m.major:
            code = self.codes[e.name]
            if (e.mode == 0 and e.sl is None and code.feed is None and code.units is None and code.error is None
                    and np.shape(code.params)[0] <= 1 and all(producer.get(slot) in shared for slot in e.ins
                                                               if slot in producer)):
                shared.append(e.name)
        return shared

    def loop_source(self, state_columns=(), recorded=None) -> str:
        """The C of ``simwire_run``, the batch loop :class:`NativeLoop` calls (and of
        ``simwire_times`` when blocks are shared by the members); ``recorded`` as
        :func:`build`'s."""
        m = self.model
        recorded = m.recorded if recorded is None else recorded
        W = sum(w for _n, _s, w, _u in recorded) + sum(c[1] for c in state_columns)
        printer = self._printer(_combinable(m, self.codes, self.names))
        printer.flush = m.flush_subnormals
        printer.share(self.shared_blocks())
        timed = timing(m)
        printer.lanes = {n for n in self.names if self.codes[n].lanes and n not in timed
                         and self.codes[n].error is None and self.codes[n].feed is None and self.codes[n].units is None}
        flush = [FLUSH] if printer.flush else []
        loop = printer.loop(self.S_off, self.S_width, list(state_columns), W, recorded)
        self.time_rows = len(printer.time_slots) * printer.shared_width
        return "\n".join([*self.functions(), *flush, printer.times(self.S_width), loop])

    def member_source(self) -> str:
        """The C of one member's step (no Python behind it: no feeds, no units)::

            int simwire_outputs(long k, double t0, double h, double *x, double *xd,
                                double *s, const double *p, long *fail);
            int simwire_advance(...same...);
            int simwire_update(...same...);
            int simwire_held(long k, double t, double *x, double *xd, double *s,
                             const double *p, long *fail);
            int simwire_partial(long k, double t, double dt, ...as simwire_held...);

        ``simwire_outputs`` is the output pass at step ``k`` (discrete blocks on their
        hits), ``simwire_advance`` the discrete updates at ``k`` and the solver step to
        ``k + 1``; call the pass again at ``k + 1`` for its outputs.

        Off the step grid (an FMU's communication point between ``t0 + k h`` and
        ``t0 + (k + 1) h``): ``simwire_update`` is the discrete updates at ``k`` alone,
        ``simwire_held`` the output pass at any time ``t`` with the blocks that have a
        sample time held (no hits between grid points), and ``simwire_partial`` that pass
        at ``t`` followed by one solver step of length ``dt`` from ``t``, discrete states
        held.  Splitting step ``k`` into pieces is then ``simwire_outputs``,
        ``simwire_update`` and ``simwire_partial`` for each piece; the pieces' states
        differ from one whole step by the solver's local error only.  An exported FMU
        therefore keeps the state at the grid point before the first piece and, when
        its inputs did not change over the pieces, completes the step with
        ``simwire_outputs`` and ``simwire_advance`` from that state: one whole step, bit
        for bit as on the grid (the pieces give the outputs at the points off the grid
        only); a step whose input changed off the grid ends with a partial piece.  The partial step
        uses the solver's stages (:data:`simwire.solvers.SCHEMES`) through the blocks'
        derivative functions also where the whole step is collapsed into matrices (they
        are for the one step ``h``); the ``expm`` solver has no stages, and its partial
        steps are RK4's (exact to RK4's local error, ``O(dt^5)``, for the linear group).

        All return 0, or 1 with ``fail`` (:data:`FAIL_WIDTH` longs, as the loop's) saying
        which block failed.

        Raises
        ------
        DiagramError
            A block needs Python while running (numbers drawn per chunk, FMU units).
        """
        python = [f"'{n}' ({self.model.blocks[n].type_name})" for n in self.fed + self.units]
        if python:
            raise DiagramError(f"block {', '.join(python)} needs Python while running (it draws "
                               f"its numbers or calls FMUs through simwire), so it cannot be exported as C")
        return "\n".join([*self.functions(), self._printer(set()).member(self.S_off, self.S_width)])


def build(model, codes: dict, state_columns=(), recorded=None) -> NativeLoop:
    """Generate, compile and load the step loop of ``model`` from the blocks' ``codes``.

    ``recorded`` lists the ``(name, slot, width, unit)`` signals a row holds (default:
    the model's :attr:`~simwire.master.Model.recorded`; a run adds the event outputs,
    :mod:`simwire.events`); ``state_columns`` lists ``(name, width, array, offset)`` of
    the states recorded after them (``run(states=True)``), ``array`` ``"x"``
    (continuous) or ``"xd"`` (discrete)."""
    recorded = model.recorded if recorded is None else recorded
    emitter = Emitter(model, codes)
    path = build_cached(emitter.loop_source(state_columns, recorded), prefix="engine")
    if path is None:
        raise DiagramError("the native engine needs a C compiler (cc or gcc; or set CC)")
    lib = ctypes.CDLL(str(path))
    fn = lib.simwire_run
    L, D, I = ctypes.c_long, ctypes.c_double, ctypes.c_int
    fn.argtypes = [I, I, I, L, L, L, D, D, I, _PTR, _PTR, _PTR, _PTR, L, _PTR, L, _PTR, L, _PTR, _PTR, _PTR,
                   I, _PTR]
    fn.restype = None
    times = lib.simwire_times
    times.argtypes, times.restype = [L, L, D, D, _PTR, _PTR], None
    P = emitter.P
    W = sum(w for _n, _s, w, _u in recorded) + sum(c[1] for c in state_columns)
    codes, index = emitter.codes, emitter.index
    loop = NativeLoop(fn, model, (emitter.S_off, emitter.S_width, P, P.shape[1] if P.shape[0] > 1 else 0, W),
                      [(codes[name].feed, *timing(model).get(name, (1, 0))) for name in emitter.fed],
                      [(codes[name].units, codes[name].unit_width) for name in emitter.units],
                      {index[name]: codes[name].error for name in emitter.names if codes[name].error is not None})
    loop.times, loop.time_width = (times, emitter.time_rows) if emitter.time_rows else (None, 0)
    loop.source_path = str(path.with_suffix(".c"))
    return loop


#: the parameter row of the collapsed step's matrices (not a block name: names have no '<')
_STEP = "<step>"


def collapsed_step(model):
    """``(params, nx, nw, [(c, [(slot, width), ...]), ...])`` of the step applied as
    matrices ``x+ = Phi x + G w`` (every state in one linear group driven by time-only
    inputs: :attr:`Model.collapsed_block`; any solver), or None.

    The matrices are the Python master's (:meth:`FusedLinear.transition`); ``w`` holds the
    inputs of every stage time ``t + c h`` side by side, in the order of ``G``'s columns.
    """
    if model.collapsed_block is None:
        return None
    blk = model.blocks[model.collapsed_block]
    phi, terms = blk.transition(float(model.h), model.solver)
    ins = model.derivs[0][2]
    batched = phi.ndim == 3
    plan, mats = [], []
    for c, group in terms:
        used = [(ins[i], G) for i, G in enumerate(group) if np.any(G)]
        plan.append((c, [(slot, G.shape[-1]) for slot, G in used]))
        mats.extend(G for _slot, G in used)
    nx = phi.shape[-1]
    G = np.concatenate(mats, axis=-1) if mats else np.zeros(phi.shape[:-1] + (0,))
    rows = phi.shape[0] if batched else 1
    params = np.concatenate([phi.reshape(rows, -1), G.reshape(rows, -1)], axis=1)
    return params, nx, G.shape[-1], plan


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


def timing(model) -> dict:
    """``{name: (period, offset)}`` in steps of the blocks with sample hits (discrete blocks
    and co-simulation units; the others run every step)."""
    return {e.name: (e.period, e.offset) for e in model.discrete + model.cosim}


def _hit(period, offset):
    """C of "step ``k`` is a sample hit" (the master's integer rule)."""
    if period == 1 and offset == 0:
        return "1"
    return f"(k >= {offset} && (k - {offset}) % {period} == 0)"


@dataclass(frozen=True)
class _Lanes:
    """A call of a block's lane form in the step's statements: ``(name, index, time,
    states, with outputs, derivatives into)``."""

    name: str
    index: int
    t: str
    xv: str
    y: bool
    kv: str | None


#: where the last step's statements end (after its recording)
_LAST_STEP = object()


def _unless_last(lines):
    return ["    if (k != n_steps) {", *lines, "    }"]


class _Printer:
    """The C of the step loop, statement by statement, following the Python master."""

    def __init__(self, model, codes, index, p_off, state_off, combinable, fed=(), units=(), step=None,
                 flush=False):
        self.m, self.index, self.p_off, self.state_off = model, index, p_off, state_off
        self.flush = flush
        self.combinable = combinable
        self.fed = {name: j for j, name in enumerate(fed)}
        self.status = {name for name in index if codes[name].error is not None}
        self.unit_off, col = {}, 0
        for name in units:
            self.unit_off[name] = col
            col += codes[name].unit_width
        self.timing = timing(model)
        self.step = step
        self.shared, self.shared_col, self.time_slots, self.shared_width = [], {}, {}, 0
        self.deriv_off = {name: sl.start for _fn, sl, _ins, _p, name in model.derivs}
        self.minor = [entry[5] for entry in model.minor]
        # name -> (offset in XD, width, period, offset)
        self.discrete = {e.name: (model.xd_offsets[e.name], e.block.n_states, e.period, e.offset)
                         for e in model.discrete}
        self.nxd = sum(e.block.n_states for e in model.discrete)
        self.lanes = set()  # blocks called once per tile (NativeCode.lanes), in the batch loop only

    def loop(self, S_off, S_width, state_columns, W, recorded):
        m = self.m
        self._s_off = S_off
        nx, nxn = max(m.nx, 1), max(self.nxd, 1)
        heap = nxn > HEAP_SCRATCH  # the next discrete states' scratch on the heap, once per call
        xn_decl = "*const xn = xn_heap" if heap else f"xn[{nxn}]"
        lanes = bool(self.lanes) and self.step is None
        tile = self.tile = LANE_TILE if lanes else TILE
        lines = [*([SCRATCH_C] if heap else []),
                 "void simwire_run(int b0, int b1, int B, long k0, long k1, long n_steps, double t0, "
                 "double h, int every, double *X, double *XD, double *S, const double *P, long p_stride, "
                 "const unsigned long long *UT, long u_stride, "
                 "const double *FD, long f_stride, const long *foff, const double *TT, double *rec, "
                 "int check, long *fail) {",
                 f"  const long NX = {m.nx}, NXD = {self.nxd}, NS = {S_width}, NXC = {nx};",
                 "  (void)TT; (void)NXC;",
                 "  const double half = 0.5 * h, sixth = h / 6.0;",
                 *([f"  double *const xn_heap = simwire_scratch({nxn});"] if heap else []),
                 *(["  SIMWIRE_FLUSH_BEGIN;"] if self.flush else []),
                 "  (void)FD; (void)f_stride; (void)foff; (void)UT; (void)u_stride;",
                 f"#define SIMWIRE_FAIL(code, blk, st, when) {{ long *f = fail + {FAIL_WIDTH} * b; "
                 "const double tw = (when); f[0] = (code); f[1] = k; f[2] = (blk); f[3] = (st); "
                 "memcpy(f + 4, &tw, sizeof tw); }",
                 "#define SIMWIRE_STOP continue"]
        first, end = ("k0", "k1") if lanes else ("kb", "ke")
        def step_head(member_fail_check):
            """The step loop's head; one member stepped alone stops at its failure."""
            return [f"  long next_row = ({first} + every - 1) / every, next_rec = next_row * every;",
                    f"  for (long k = {first}; k < {end}; ++k) {{",
                    *([f"    if (fail[{FAIL_WIDTH} * b]) break;"] if member_fail_check else []),
                    "    const double t = t0 + k * h;",
                    *(["    const double th = t + half;", "    (void)th;"] if lanes else []),
                    "    const int rec_now = k == next_rec;",
                    "    const long row = next_row;",
                    "    if (rec_now) { next_row++; next_rec += every; }",
                    "    (void)row;"]
        # the collapsed step of several members side by side (vector loops over members)
        tiled = (not lanes and self.step is not None and m.batch > 1 and 0 < m.nx <= LOCAL_STATES
                 and sum(len(r) for rows in self.collapsed_entries for r in rows) <= COLL_ENTRIES)
        # a member's states in a local copy the compiler can keep in registers (X is
        # written back when the member's chunk ends, as it stops or fails)
        local = not lanes and not tiled and 0 < m.nx <= LOCAL_STATES
        if tiled:
            parts = self.collapsed_tile()
            lines += [f"  for (long kb = k0; kb < k1; kb += {STEP_BLOCK}) {{",
                      f"  const long ke = kb + {STEP_BLOCK} < k1 ? kb + {STEP_BLOCK} : k1;",
                      f"  for (int bt = b0; bt < b1; bt += {COLL_TILE}) {{",
                      f"  const int be = bt + {COLL_TILE} < b1 ? bt + {COLL_TILE} : b1;", *parts[0],
                      *step_head(False)]
        elif lanes:
            # members in tiles, a tile stepped in lockstep (the lane-form blocks compute a
            # tile at once): its states stay in cache, each recorded row written contiguously
            lines += [f"  for (int bt = b0; bt < b1; bt += {tile}) {{",
                      f"  const int be = bt + {tile} < b1 ? bt + {tile} : b1;",
                      f"  double K1[{tile * nx}], K2[{tile * nx}], K3[{tile * nx}], K4[{tile * nx}], XS[{tile * nx}];",
                      "  (void)K2; (void)K3; (void)K4; (void)XS;", *step_head(False)]
        else:
            # members one after another, each through a block of steps: a member's state
            # stays in registers from step to step, as in a hand-written loop, and the
            # rows it records in a block stay in cache for the next member's columns
            lines += [f"  for (long kb = k0; kb < k1; kb += {STEP_BLOCK}) {{",
                      f"  const long ke = kb + {STEP_BLOCK} < k1 ? kb + {STEP_BLOCK} : k1;",
                      "  for (int b = b0; b < b1; ++b) {", f"  if (fail[{FAIL_WIDTH} * b]) continue;",
                      *([f"  double xl[{m.nx}];", "  memcpy(xl, X + b * NX, sizeof xl);"] if local else []),
                      *step_head(True), "    {"]
        if lanes:  # the stage scratch outlives a member's pass: one row per member of the tile
            scratch = ["    double *const k1v = K1 + (b - bt) * NXC, *const k2v = K2 + (b - bt) * NXC;",
                       "    double *const k3v = K3 + (b - bt) * NXC, *const k4v = K4 + (b - bt) * NXC;",
                       f"    double *const xs = XS + (b - bt) * NXC, {xn_decl};"]
        else:
            scratch = [f"    double k1v[{nx}], k2v[{nx}], k3v[{nx}], k4v[{nx}], xs[{nx}], {xn_decl};"]
        prelude = [f"    double *x = {'xl' if local else 'X + b * NX'}, *xd = XD + b * NXD, *s = S + b * NS;",
                   "    const double *p = P + b * p_stride;", *scratch,
                   "    (void)k1v; (void)k2v; (void)k3v; (void)k4v; (void)xs; (void)xn; (void)xd; (void)half; "
                   "(void)sixth;", *self._pointers(S_off)]
        for name, j in self.fed.items():
            prelude.append(f"    const double *const F{self.index[name]} = FD + b * f_stride + foff[{j}];")
        for name, off in self.unit_off.items():
            prelude.append(f"    const unsigned long long *const U{self.index[name]} = UT + b * u_stride + {off};")
        if not lanes:
            self.lanes = set()
        done = self.block_pass(list(self.index), "x", "t", "k1v" if m.nx else None, hits=True)
        check = ["      if (check) {", "        double sum = 0.0;",
                 "        for (long i = 0; i < NX; ++i) sum += x[i];",
                 "        if (!isfinite(sum) && simwire_nonfinite(x, NX)) { SIMWIRE_FAIL(2, -1, 0, t); continue; }",
                 "      }"]
        body = [*done[0], *self.record(S_off, state_columns, W, recorded), _LAST_STEP, *self.updates(),
                *([] if tiled else self.solver(done[1])), *check]
        if tiled:
            _tile, scatter, products, finish = parts
            member = ["    for (int b = bt; b < be; ++b) {", f"    if (fail[{FAIL_WIDTH} * b]) continue;"]
            body_a = [*done[0], *self.record(S_off, state_columns, W, recorded), "      if (k == n_steps) continue;",
                      *self.updates(), *self.collapsed_inputs(), *scatter]
            lines = [*products, *lines, *member, *prelude, *body_a, "    }", "    if (k != n_steps) {",
                     "    simwire_tile_step(XN, PT, XT, WT);",
                     *member, "    double *x = X + b * NX;", *finish, *check, "    }", "    }",
                     "  }", "  }", "  }"]
        elif lanes:
            lines += [*self._segments(prelude, body), "  }", "  }"]
        else:
            lines += [*prelude, *[("      if (k == n_steps) continue;" if item is _LAST_STEP else item) for item in body],
                      "    }", "  }", *(["  memcpy(X + b * NX, xl, sizeof xl);"] if local else []), "  }", "  }"]
        lines += [*(["  SIMWIRE_FLUSH_END;"] if self.flush else []),
                  *(["  free(xn_heap);"] if heap else []),  # the function's one exit (no return above)
                  "#undef SIMWIRE_FAIL", "#undef SIMWIRE_STOP", "}"]
        return "\n".join(lines)

    def _segments(self, prelude, body):
        """The member loops of one step: ``body`` for every member of the tile, cut where
        a block computes a whole tile at once (:class:`_Lanes`, between the member loops).
        After the recording of the last step only that recording runs."""
        out, seg, last = [], [], False

        def close():
            if seg:
                loop = ["    for (int b = bt; b < be; ++b) {", f"    if (fail[{FAIL_WIDTH} * b]) continue;",
                        *prelude, *seg, "    }"]
                out.extend(_unless_last(loop) if last else loop)
                seg.clear()
        for item in body:
            if isinstance(item, _Lanes):
                close()
                call = self._lanes_call(item, prelude)
                out.extend(_unless_last(call) if last else call)
            elif item is _LAST_STEP:
                if self.lanes:
                    close()
                    last = True
                else:
                    seg.append("      if (k == n_steps) continue;")
            else:
                seg.append(item)
        close()
        return out

    def _lanes_call(self, item, prelude):
        """Gather the pointers of the tile's running members, then one ``b{i}_lanes`` call."""
        i, name = item.index, item.name
        e = self.m.major[i]
        x = f"{item.xv} + {self.state_off[name]}" if name in self.state_off else "0"
        tile = self.tile
        lines = ["    {", f"    const double *lx[{tile}], *const *lu[{tile}], *lp[{tile}];",
                 f"    const double *lus[{tile}][{max(len(e.ins), 1)}];",
                 f"    double *const *ly[{tile}], *lys[{tile}][{max(len(e.outs), 1)}], *ldx[{tile}];",
                 "    (void)ly; (void)lys; (void)ldx;", "    int nl = 0;",
                 "    for (int b = bt; b < be; ++b) {", f"    if (fail[{FAIL_WIDTH} * b]) continue;", *prelude,
                 f"      lx[nl] = {x}; lp[nl] = p + {self.p_off[name]};",
                 f"      memcpy(lus[nl], u{i}, sizeof lus[nl]); lu[nl] = lus[nl];"]
        if item.y:
            lines.append(f"      memcpy(lys[nl], y{i}, sizeof lys[nl]); ly[nl] = lys[nl];")
        if item.kv:
            lines.append(f"      ldx[nl] = {item.kv} + {self.deriv_off[name]};")
        lines += ["      ++nl;", "    }",
                  f"    b{i}_lanes(nl, {item.t}, lx, lu, lp, {'ly' if item.y else '0'}, {'ldx' if item.kv else '0'});",
                  "    }"]
        return lines

    def _pointers(self, S_off):
        """The per-member input and output pointer arrays of every block."""
        lines = []
        for name, i in self.index.items():
            e = self.m.major[i]
            lines.append(f"    const double *const u{i}[] = {{{', '.join(f's + {S_off[j]}' for j in e.ins) or '0'}}};")
            lines.append(f"    double *const y{i}[] = {{{', '.join(f's + {S_off[j]}' for j in e.outs) or '0'}}};")
        return lines

    def member(self, S_off, S_width):
        """``simwire_outputs``, ``simwire_advance``, ``simwire_update``, ``simwire_held`` and
        ``simwire_partial`` of :meth:`Emitter.member_source`."""
        m = self.m
        self._s_off = S_off
        nx = max(m.nx, 1)
        args = "double *x, double *xd, double *s, const double *p, long *fail) {"
        head = "(long k, double t0, double h, " + args
        common = ["#define SIMWIRE_FAIL(code, blk, st, when) { const double tw = (when); fail[0] = (code); "
                  "fail[1] = k; fail[2] = (blk); fail[3] = (st); memcpy(fail + 4, &tw, sizeof tw); }",
                  "#define SIMWIRE_STOP return 1"]
        setup = ["  const double t = t0 + k * h;", "  (void)t; (void)x; (void)xd; (void)p; (void)fail;",
                 *self._pointers(S_off)]
        nxn = max(self.nxd, 1)
        # beyond HEAP_SCRATCH the next discrete states' scratch is on the heap: the
        # function that uses it takes it as an argument (``_xn``), and the public one
        # allocates it, calls that and frees it, whichever way the call returns
        heap = nxn > HEAP_SCRATCH
        xn_decl = "*const xn = xn_heap" if heap else f"xn[{nxn}]"
        head_xn = ("_xn(long k, double t0, double h, double *x, double *xd, double *s, const double *p, "
                   "long *fail, double *const xn_heap) {")

        def scratch_owner(name):
            """The public ``simwire_{name}``: heap scratch around ``simwire_{name}_xn``."""
            return [f"int simwire_{name}" + head, f"  double *const xn_heap = simwire_scratch({nxn});",
                    f"  const int status = simwire_{name}_xn(k, t0, h, x, xd, s, p, fail, xn_heap);",
                    "  free(xn_heap);", "  return status;", "}"]

        scratch = [f"  const long NX = {m.nx};", "  const double half = 0.5 * h, sixth = h / 6.0;",
                   f"  double k1v[{nx}], k2v[{nx}], k3v[{nx}], k4v[{nx}], xs[{nx}], {xn_decl};",
                   "  (void)NX; (void)k2v; (void)k3v; (void)k4v; (void)xs; (void)xn; (void)half; (void)sixth;"]
        outputs = ["int simwire_outputs" + head, *setup,
                   *self.block_pass(list(self.index), "x", "t", None, hits=True)[0], "  return 0;", "}"]
        advance = [("static int simwire_advance" + head_xn) if heap else ("int simwire_advance" + head),
                   *setup, *scratch, *self.updates(), *self.solver(set()), "  return 0;", "}",
                   *(scratch_owner("advance") if heap else [])]
        # these use some blocks' pointers only
        unused = "  " + " ".join(f"(void)u{i}; (void)y{i};" for i in self.index.values())
        update = [("static int simwire_update" + head_xn) if heap else ("int simwire_update" + head),
                  *setup, unused, f"  double {xn_decl};", "  (void)xn;",
                  *self.updates(), "  return 0;", "}", *(scratch_owner("update") if heap else [])]
        # between grid points: every block but those with a sample time (held since their
        # last hit), at any time t
        held = self.block_pass([n for n in self.index if n not in self.timing], "x", "t", None)[0]
        between = ["  (void)x; (void)xd; (void)p; (void)fail;", *self._pointers(S_off), unused]
        held_fn = ["int simwire_held(long k, double t, " + args, *between, *held, "  return 0;", "}"]
        partial = ["int simwire_partial(long k, double t, double dt, " + args, *between, *held]
        if m.nx:
            # the stage form even where the full step is collapsed into matrices (those are
            # for the one step h); expm has no stages: RK4's (see member_source)
            # (no discrete updates here: a stack-sized xn, never written, in any case)
            partial += ["  const double h = dt;", *([ln.replace(xn_decl, "xn[1]") for ln in scratch] if heap else scratch),
                        *self.derivs("x", "t", "k1v", set()),
                        *c_statements(partial_scheme(m.solver), self.stage)]
        partial += ["  return 0;", "}"]
        return "\n".join([*([SCRATCH_C] if heap else []), *common, *outputs, *advance, *update, *held_fn, *partial,
                          "#undef SIMWIRE_FAIL", "#undef SIMWIRE_STOP",
                          f"const long simwire_nx = {m.nx}, simwire_nxd = {self.nxd}, simwire_ns = {S_width};"])

    def record(self, S_off, state_columns, W, recorded):
        """Copy the recorded signals (then states) into the row of step ``k``, checked."""
        # rec_now, row: a countdown kept by the step loop, not k % every (a 64-bit division
        # every step was half the loop's own cost)
        lines = ["      if (rec_now) {", f"        double *r = rec + (row * B + b) * {W};", "        double sum = 0.0;"]
        sources = [("s", S_off[slot], width) for _n, slot, width, _u in recorded]
        sources += [(array, off, width) for _n, width, array, off in state_columns]
        col = 0
        for array, off, width in sources:
            lines.append(f"        for (int j = 0; j < {width}; ++j) {{ r[{col} + j] = {array}[{off} + j]; "
                         f"sum += r[{col} + j]; }}")
            col += width
        lines += [f"        if (check && !isfinite(sum) && simwire_nonfinite(r, {W})) "
                  "{ SIMWIRE_FAIL(1, -1, 0, t); continue; }", "      }"]
        # stop blocks, at every step after its recording: a nonzero (or NaN: != is true
        # for it, as numpy's) element ends the member's run, code 5
        for j, (_name, slot, width) in enumerate(self.m.stops):
            lines.append(f"      {{ int stop = 0; for (int j = 0; j < {width}; ++j) stop |= s[{S_off[slot]} + j] != 0.0; "
                         f"if (stop) {{ SIMWIRE_FAIL(5, {j}, 0, t); continue; }} }}")
        return lines

    def _args(self, name, xv, t):
        i = self.index[name]
        if name in self.discrete:
            x = f"xd + {self.discrete[name][0]}" if self.discrete[name][1] else "0"
        else:
            x = f"{xv} + {self.state_off[name]}" if name in self.state_off else "0"
        return f"{t}, {x}, u{i}, p + {self.p_off[name]}"

    def _extra(self, name):
        """The arguments after the fixed ones: the feed, the unit table and step."""
        i, extra = self.index[name], ""
        if name in self.fed:
            extra += f", F{i}"
        if name in self.unit_off:
            extra += f", U{i}, {float(self.timing[name][0])!r} * h"
        return extra

    def _call(self, name, call, t, after_record):
        """``call`` as a statement; a block with a status stops the member on a nonzero one."""
        if name not in self.status:
            return call + ";"
        code = 4 if after_record else 3
        return (f"{{ const int st = {call}; if (st) {{ SIMWIRE_FAIL({code}, {self.index[name]}, st, {t}); "
                f"SIMWIRE_STOP; }} }}")

    def block_pass(self, names, xv, t, kv, hits=False, shared=True):
        """The output calls of ``names`` at ``(t, xv)``; ``(lines, blocks whose
        derivatives went into ``kv`` on the way)``.  With ``hits`` (the output pass of a
        step) discrete blocks run on their sample hits only, and all of them at the first
        step.  Blocks shared by the members are copied from the times table unless not
        ``shared`` (when the table itself is filled)."""
        lines, done = [], set()
        for name in names:
            i = self.index[name]
            if shared and name in self.shared:  # the same in every member: from the times table
                lines += self._shared_copy(name, t)
                continue
            both = kv is not None and name in self.combinable and name in self.deriv_off
            if name in self.lanes:
                lines.append(_Lanes(name, i, t, xv, True, kv if both else None))
                if both:
                    done.add(name)
                continue
            args, extra = self._args(name, xv, t), self._extra(name)
            if both:
                call = f"b{i}_both({args}, y{i}, {kv} + {self.deriv_off[name]}{extra})"
                done.add(name)
            else:
                call = f"b{i}_out({args}, y{i}{extra})"
            call = self._call(name, call, t, not hits)
            hit = _hit(*self.timing[name]) if hits and name in self.timing else "1"
            lines.append(f"      {call}" if hit == "1" else f"      if (k == 0 || {hit}) {call}")
        return lines, done

    def share(self, names):
        """Take the outputs of ``names`` (time-only, the same in every member) from the
        table ``simwire_times`` fills once per chunk, instead of computing them per member."""
        self.shared = list(names)
        col = 0
        for name in self.shared:
            for j, slot in enumerate(self.m.major[self.index[name]].outs):
                width = self.m.signals0[slot].shape[1]
                self.shared_col[(name, j)] = (col, width)
                col += width
        self.shared_width = col

    def _shared_copy(self, name, t):
        row = self.time_slots.setdefault(t, len(self.time_slots))
        e = self.m.major[self.index[name]]
        return [f"      memcpy(s + {self._s_off[slot]}, TT + (k - k0) * SIMWIRE_TW + {row} * {self.shared_width} + "
                f"{self.shared_col[(name, j)][0]}, {self.shared_col[(name, j)][1]} * sizeof(double));"
                for j, slot in enumerate(e.outs)]

    def times(self, S_width):
        """``simwire_times``: the shared blocks at every time the loop asked for, steps
        ``k0 .. k1 - 1``, into ``TT`` (row ``k - k0``; then time, then column); the
        parameter row is member 0's (the shared blocks' rows are the same in all)."""
        lines = [f"#define SIMWIRE_TW ({max(len(self.time_slots), 1)} * {self.shared_width})",
                 "void simwire_times(long k0, long k1, double t0, double h, const double *P, double *TT) {",
                 f"  double s[{max(S_width, 1)}];", "  memset(s, 0, sizeof s);",
                 "  const double *p = P, half = 0.5 * h;", "  (void)p; (void)half;"]
        lines += [ln for ln in self._pointers(self._s_off) if any(f"u{self.index[n]}[]" in ln or f"y{self.index[n]}[]"
                                                                   in ln for n in self.shared)]
        lines += ["  for (long k = k0; k < k1; ++k) {", "    const double t = t0 + k * h, th = t + half;", "    (void)th;"]
        for t, row in self.time_slots.items():
            lines += self.block_pass(self.shared, "x", t, None, shared=False)[0]
            for name in self.shared:
                e = self.m.major[self.index[name]]
                for j, slot in enumerate(e.outs):
                    col, width = self.shared_col[(name, j)]
                    lines.append(f"      memcpy(TT + (k - k0) * SIMWIRE_TW + {row} * {self.shared_width} + {col}, "
                                 f"s + {self._s_off[slot]}, {width} * sizeof(double));")
        return "\n".join(lines + ["  }", "}"])

    def updates(self):
        """The discrete updates at ``k``: every next state from the values before any of
        them (through ``xn``), then copied in."""
        lines, copies = [], []
        for e in self.m.discrete:
            off, width, period, offset = self.discrete[e.name]
            if not width:
                continue
            i = self.index[e.name]
            hit = _hit(period, offset)
            lines.append(f"      const int hit{i} = {hit};")
            call = self._call(e.name, f"b{i}_upd({self._args(e.name, 'x', 't')}, xn + {off}{self._extra(e.name)})",
                              "t", True)
            lines.append(f"      if (hit{i}) {call}")
            copies.append(f"      if (hit{i}) memcpy(xd + {off}, xn + {off}, {width} * sizeof(double));")
        for e in self.m.cosim:  # then the units step, in order (the master's _updates)
            i = self.index[e.name]
            call = self._call(e.name, f"b{i}_upd({self._args(e.name, 'x', 't')}, 0{self._extra(e.name)})", "t", True)
            copies.append(f"      if ({_hit(e.period, e.offset)}) {call}")
        return lines + copies

    def derivs(self, xv, t, kv, done):
        return [_Lanes(name, self.index[name], t, xv, False, kv) if name in self.lanes else
                "      " + self._call(name, f"b{self.index[name]}_der({t}, {xv} + {sl.start}, u{self.index[name]}, "
                                      f"p + {self.p_off[name]}, {kv} + {sl.start}{self._extra(name)})", t, True)
                for _fn, sl, _ins, _p, name in self.m.derivs if name not in done]

    def stage(self, xv, t, kv):
        lines, done = self.block_pass(self.minor, xv, t, kv)
        return lines + self.derivs(xv, t, kv, done)

    def collapsed(self):
        """``x+ = Phi x + G w``: the stage inputs ``w`` gathered after each stage time's
        pass, both products summed in index order, then added (as ``x @ Phi.T + w @ G.T``).

        ``G w`` is kept in the member's signal row after the signals (a valid flag, the
        ``w`` it was computed from, the product) and recomputed only when ``w`` changed
        bit for bit: piecewise-constant inputs (steps, held values) then cost one compare
        a step, and the sum is the same bits either way."""
        _params, nx, nw, plan = self.step
        off = self.p_off[_STEP]
        lines = self.collapsed_inputs()
        # the loop's parameter pointer is p (a block body's is P)
        phi, G = _params[:, :nx * nx], _params[:, nx * nx:]
        lines.append(matvec_c("xs", off, nx, nx, lambda j: f"x[{j}]", matrix=phi.reshape(-1, nx, nx), array="p"))
        if nw:
            sc = self.step_scratch
            lines += [f"      double *const gw_ok = s + {sc}, *const gw_w = s + {sc + 1}, *const gw = s + {sc + 1 + nw};",
                      f"      if (*gw_ok == 0.0 || memcmp(gw_w, w, {nw} * sizeof(double))) {{",
                      matvec_c("gw", off + nx * nx, nx, nw, lambda j: f"w[{j}]", matrix=G.reshape(-1, nx, nw),
                               array="p"),
                      f"        memcpy(gw_w, w, {nw} * sizeof(double)); *gw_ok = 1.0;", "      }",
                      f"      for (int r = 0; r < {nx}; ++r) xs[r] = xs[r] + gw[r];"]
        lines.append("      memcpy(x, xs, NX * sizeof(double));")
        return lines

    def collapsed_inputs(self):
        """The stage inputs ``w`` of the collapsed step, gathered after each stage time's pass."""
        _params, _nx, nw, plan = self.step
        lines, col = [f"      double w[{max(nw, 1)}];", "      (void)w;"], 0
        for c, group in plan:
            if c:
                lines += self.block_pass(self.minor, "x", f"t + {float(c)!r} * h", None)[0]
            for slot, width in group:
                lines.append(f"      memcpy(w + {col}, s + {self._s_off[slot]}, {width} * sizeof(double));")
                col += width
        return lines

    @functools.cached_property
    def collapsed_entries(self):
        """``[(rows of Phi's terms), (rows of G's terms)]``: per row the ``(P offset, j)`` of
        every term :meth:`collapsed`'s mat-vecs sum, in their order."""
        _params, nx, nw, _plan = self.step
        off = self.p_off[_STEP]
        phi, G = _params[:, :nx * nx], _params[:, nx * nx:]
        out = []
        for dst, base, cols, var, M in (("xs", off, nx, "x", phi), ("gw", off + nx * nx, nw, "w", G)):
            if not cols:
                out.append([[] for _ in range(nx)])
                continue
            used = matvec_entries(dst, base, nx, cols, lambda j, v=var: f"{v}[{j}]", matrix=M.reshape(-1, nx, cols),
                                  array="p")
            used = np.ones((nx, cols), dtype=bool) if used is None else used
            out.append([[(base + r * cols + j, j) for j in np.flatnonzero(used[r])] for r in range(nx)])
        return out

    def collapsed_tile(self):
        """The collapsed step of a tile of :data:`COLL_TILE` members, side by side: ``(per
        tile, per member after its pass, the tile's products, per member after them)``.

        The members' ``Phi`` and ``G`` entries are copied once per block of steps into
        ``PT`` (entry-major, member-minor), the states into ``XT``, each member's ``w``
        into ``WT``; each row's sum then runs over the members in a vector loop, every
        member's terms in :meth:`collapsed`'s order (the same bits)."""
        _params, nx, nw, _plan = self.step
        T = COLL_TILE
        phi_rows, g_rows = self.collapsed_entries
        offsets = [o for rows in (phi_rows, g_rows) for row in rows for o, _j in row]
        index = {o: e for e, o in enumerate(offsets)}
        ne = max(len(offsets), 1)
        tile = [f"  static const int simwire_pe[{ne}] = {{{', '.join(map(str, offsets)) or '0'}}};",
                f"  double PT[{ne * T}], XT[{nx * T}], WT[{max(nw, 1) * T}], XN[{nx * T}];",
                "  memset(PT, 0, sizeof PT); memset(XT, 0, sizeof XT); memset(WT, 0, sizeof WT);",
                "  for (int b = bt; b < be; ++b) {",
                "    const double *p = P + b * p_stride;",
                f"    for (int e = 0; e < {len(offsets)}; ++e) PT[e * {T} + b - bt] = p[simwire_pe[e]];",
                f"    for (int j = 0; j < {nx}; ++j) XT[j * {T} + b - bt] = X[b * NX + j];",
                "  }"]
        scatter = [f"      for (int j = 0; j < {nw}; ++j) WT[j * {T} + b - bt] = w[j];"] if nw else []

        def rows(dst, terms, src):
            lines = []
            for r, row in enumerate(terms):
                acc = " + ".join(f"PT[{index[o] * T} + l] * {src}[{j * T} + l]" for o, j in row) or "0.0"
                lines += ["  _Pragma(\"omp simd\")", f"  for (int l = 0; l < {T}; ++l) {dst}[{r * T} + l] = {acc};"]
            return lines
        # the products in a function of their own with an AVX2 copy (4 members a vector)
        products = ["SIMWIRE_CLONES",
                    "static void simwire_tile_step(double *restrict XN, const double *restrict PT, "
                    "const double *restrict XT, const double *restrict WT) {",
                    f"  double GN[{nx * T}];", "  (void)WT; (void)GN;", *rows("XN", phi_rows, "XT")]
        if nw:
            products += [*rows("GN", g_rows, "WT"), "  _Pragma(\"omp simd\")",
                         f"  for (int i = 0; i < {nx * T}; ++i) XN[i] = XN[i] + GN[i];"]
        products.append("}")
        finish = [f"      for (int j = 0; j < {nx}; ++j) {{ XT[j * {T} + b - bt] = XN[j * {T} + b - bt]; "
                  f"x[j] = XN[j * {T} + b - bt]; }}"]
        return tile, scatter, products, finish

    def solver(self, done_k1):
        m = self.m
        if not m.nx:
            return []
        if self.step is not None:
            return self.collapsed()
        return self.derivs("x", "t", "k1v", done_k1) + c_statements(SCHEMES[m.solver], self.stage)
