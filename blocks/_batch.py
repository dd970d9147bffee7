"""Helpers for the batch conventions of block parameters and signals.

A parameter that varies across a batch carries a leading batch axis (scalar -> ``(B, 1)``,
vector -> ``(B, n)``, matrix -> ``(B, m, n)``); one that does not keeps its plain shape.
Shapes alone cannot tell a batched scalar ``(B, 1)`` from an unbatched 1-column matrix,
so these helpers consult ``p.batched``.
"""

from __future__ import annotations

import numpy as np

#: relative tolerance for "has time ``t`` reached the switching time": grid times
#: ``t0 + k*h`` carry rounding errors of a few ulps, far below this.
TIME_TOL = 1e-12


def member_shape(p, name: str) -> tuple:
    """Shape of parameter ``name`` for one batch member."""
    value = np.asarray(getattr(p, name))
    return value.shape[1:] if name in p.batched else value.shape


def row(value) -> np.ndarray:
    """``value`` as a float array of at least 2 dimensions: ``(n,)`` -> ``(1, n)``."""
    return np.atleast_2d(np.asarray(value, dtype=float))


def full_width(value, width) -> np.ndarray:
    """``value`` as ``(its rows, width)`` floats, read-only: a width-1 value stands for
    any width, a vector ``(n,)`` is one row."""
    r = row(value)
    return np.broadcast_to(r, (r.shape[0], width))


def reach_time(when) -> np.ndarray:
    """``when`` less the tolerance :func:`reached` allows: ``t >= reach_time(when)``."""
    when = np.asarray(when, dtype=float)
    return when - TIME_TOL * np.maximum(1.0, np.abs(when))


def reached(t: float, when) -> np.ndarray | bool:
    """True where ``t >= when`` within :data:`TIME_TOL` (``when`` may be batched)."""
    return t >= reach_time(when)


def common_length(block, p, names) -> int:
    """The signal width implied by vector parameters ``names`` (each of length 1 or n).

    Raises
    ------
    DiagramError
        Naming the parameters whose lengths disagree.
    """
    lengths = {n: int(np.prod(member_shape(p, n))) for n in names}
    wide = {length for length in lengths.values() if length != 1}
    if len(wide) > 1:
        detail = ", ".join(f"{n} has {k}" for n, k in lengths.items())
        raise block.error(f"parameter lengths disagree ({detail}); each must be 1 or the same n")
    return wide.pop() if wide else 1


def batch_size(signals) -> int:
    """Largest leading (batch) dimension among ``signals``."""
    return max((np.shape(s)[0] for s in signals if np.ndim(s) >= 1), default=1)
