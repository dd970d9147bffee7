"""Helpers for the blocks' C of the native engine (:meth:`simwire.block.Block.native`).

Each block's C mirrors its numpy equations operation for operation (the native engine is
compiled with ``-ffp-contract=off``), so that the two engines agree to rounding; these
helpers hold the conventions the blocks share: parameter rows and broadcasting indices.
"""

from __future__ import annotations

import numpy as np

from ._batch import row

#: ``np.clip`` for one value: NaN passes through as numpy's does (``fmin``/``fmax`` would
#: drop it), and for ordered bounds the result is numpy's bit for bit
CLIP = ("static inline double simwire_clip(double v, double lo, double hi) {\n"
        "  return v < lo ? lo : (v > hi ? hi : v);\n}\n")


#: half away from zero, as Simulink's and C's round (numpy's rounds halves to even);
#: ``v - trunc(v)`` is exact, so the half test is too (``floor(v + 0.5)`` is not:
#: 0.49999999999999994)
ROUND_C = ("static inline double simwire_round_away(double v) {\n"
           "  const double t = trunc(v);\n"
           "  return fabs(v - t) >= 0.5 ? t + copysign(1.0, v) : t;\n}\n")


def round_away(v):
    """numpy of :data:`ROUND_C`: ``v`` rounded to the nearest integer, halves away from 0."""
    t = np.trunc(v)
    return np.where(np.abs(v - t) >= 0.5, t + np.copysign(1.0, v), t)


def param_rows(*values, width=None) -> np.ndarray:
    """Parameter rows ``P`` of a block: each value ``(1 or B, k)`` side by side.

    Parameters
    ----------
    *values : float or array_like
        Scalars, vectors ``(k,)`` or batched rows ``(B, k)``.
    width : int, optional
        Broadcast width-1 values to this many columns.

    Returns
    -------
    ndarray, shape (1 or B, total)
    """
    rows = [row(v) for v in values]
    if width is not None:
        rows = [np.broadcast_to(r, (r.shape[0], width)) if r.shape[1] == 1 else r for r in rows]
    if not rows:
        return np.zeros((1, 0))
    B = max(r.shape[0] for r in rows)
    return np.ascontiguousarray(np.concatenate([np.broadcast_to(r, (B, r.shape[1])) for r in rows], axis=1))


def index(width: int, n: int) -> str:
    """The C index of element ``i`` of a signal ``width`` wide in an ``n``-wide operation
    (a width-1 signal is read at 0, as numpy broadcasts it)."""
    return "i" if width == n else "0"


def fold_c(op: str, width: int) -> str:
    """C folding the ``width`` elements of input 0 into ``double acc`` in index order
    (``op`` is ``"+"`` or ``"*"``), as numpy's small reductions do."""
    return f"  double acc = u[0][0];\n  for (int j = 1; j < {width}; ++j) acc {op}= u[0][j];\n"


def parts_c(widths, copy) -> str:
    """C of one copy loop per consecutive part: ``copy(k, col)`` is the statement for
    element ``i`` of part ``k``, which starts at column ``col`` of the whole."""
    lines, col = [], 0
    for k, w in enumerate(widths):
        lines.append(f"  for (int i = 0; i < {w}; ++i) {copy(k, col)};")
        col += w
    return "\n".join(lines)
