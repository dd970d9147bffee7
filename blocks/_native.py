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
    B = max((r.shape[0] for r in rows), default=1)
    if not rows:
        return np.zeros((1, 0))
    return np.ascontiguousarray(np.concatenate([np.broadcast_to(r, (B, r.shape[1])) for r in rows], axis=1))


def index(width: int, n: int) -> str:
    """The C index of element ``i`` of a signal ``width`` wide in an ``n``-wide operation
    (a width-1 signal is read at 0, as numpy broadcasts it)."""
    return "i" if width == n else "0"
