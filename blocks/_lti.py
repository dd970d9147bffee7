"""Small numeric helpers shared by the linear, control and motor blocks.

Not a block module (the leading underscore keeps the library loader from importing it
as one); the blocks import it.  Everything here follows the batch conventions of
:mod:`simwire.block`: signals are ``(batch, width)``, a batched matrix parameter is
``(batch, m, n)``, and a batch axis of 1 broadcasts.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Params


def matvec(M, x):
    """Batched ``M @ x`` for signals.

    Parameters
    ----------
    M : ndarray
        ``(n, m)`` shared by the whole batch, or ``(B, n, m)`` one per member.
    x : ndarray
        ``(B, m)`` or ``(1, m)``.

    Returns
    -------
    ndarray
        ``(B, n)``.
    """
    x = np.asarray(x, dtype=float)
    if M.ndim == 2:
        return x @ M.T
    # matmul broadcasts a batch axis of 1 on either side (einsum would not)
    return np.matmul(M, x[..., None])[..., 0]




def batched(p: Params) -> set:
    """Names of the parameters of ``p`` that carry a batch axis."""
    return set(getattr(p, "batched", ()) or ())


def batch_of(p: Params, names=None) -> int:
    """Batch size of the batched parameters among ``names`` (all if None); 1 if none is."""
    sizes = {int(np.shape(getattr(p, n))[0]) for n in batched(p) if names is None or n in names}
    return max(sizes) if sizes else 1


def member(block, p: Params, k: int) -> Params:
    """The unbatched parameter set of batch member ``k`` (declared parameters only)."""
    kinds = {prm.name: prm.kind for prm in block.params}
    values = {}
    for name, kind in kinds.items():
        value = getattr(p, name, None)
        if name in batched(p):
            value = np.asarray(value, dtype=float)[k]
            # a batched scalar is stored as (B, 1); give the member back its plain float
            value = float(value.reshape(-1)[0]) if kind == "scalar" else value
        values[name] = value
    return Params(**values)


def per_member(block, p: Params, fn, names=None):
    """Apply ``fn(params)`` -> tuple of arrays, once if unbatched, else per member, stacked.

    Members must give arrays of equal shape (e.g. transfer functions of equal order);
    otherwise ``block.error`` is raised.
    """
    if not (batched(p) & set(names if names is not None else batched(p))):
        return fn(p)
    results = [fn(member(block, p, k)) for k in range(batch_of(p, names))]
    stacked = []
    for i, first in enumerate(results[0]):
        shapes = {np.shape(r[i]) for r in results}
        if len(shapes) > 1:
            raise block.error("batch members differ in model order (state-space shapes "
                              f"{sorted(shapes)}); all members of a batch must have the same order")
        stacked.append(np.stack([np.asarray(r[i], dtype=float) for r in results]))
    return tuple(stacked)


def trim_poly(c) -> np.ndarray:
    """Polynomial coefficients (highest power first) without leading zeros."""
    c = np.atleast_1d(np.asarray(c, dtype=float))
    nz = np.flatnonzero(c)
    return c[nz[0]:] if nz.size else c[:0]


def tf_problem(num, den, var="s"):
    """Why ``num/den`` cannot be realized (message), or None if it can."""
    num, den = trim_poly(num), trim_poly(den)
    if den.size == 0:
        return "denominator is zero"
    if num.size == 0:
        return "numerator is empty or zero (a zero transfer function has nothing to simulate)"
    if num.size > den.size:
        what = "non-causal" if var == "z" else "improper"
        return (f"{what} transfer function: numerator degree {num.size - 1} exceeds denominator "
                f"degree {den.size - 1}; only proper transfer functions can be simulated "
                f"(add poles, e.g. a derivative filter s/(1+s/N))")
    return None


def tf_order(den) -> int:
    """Number of states of the realization of a proper transfer function."""
    return max(trim_poly(den).size - 1, 0)


def realize_tf(num, den, dt=None):
    """State-space matrices of a proper SISO transfer function (python-control realizes).

    The scipy method is forced so that the order is always ``deg(den)`` (slycot would
    return a minimal realization whose order can differ between batch members).

    Returns
    -------
    tuple of ndarray
        ``A (n, n), B (n, 1), C (1, n), D (1, 1)``.
    """
    num, den = trim_poly(num), trim_poly(den)
    if num.size == 0:
        num = np.zeros(1)
    # compiling asks for each block's realization several times (feedthrough, model,
    # fusion; ~1 ms each in python-control): realize once per coefficients
    key = (num.tobytes(), den.tobytes(), dt)
    if key not in _REALIZED:
        if len(_REALIZED) > 4096:
            _REALIZED.clear()
        _REALIZED[key] = _realize(num, den, dt)
    return tuple(M.copy() for M in _REALIZED[key])


_REALIZED: dict = {}


def _realize(num, den, dt):
    import control  # lazily: python-control is slow to import and only needed here
    tf = control.tf(num, den, dt) if dt is not None else control.tf(num, den)
    sys = control.tf2ss(tf, method="scipy")
    n = tf_order(den)
    shapes = ((n, n), (n, 1), (1, n), (1, 1))
    return tuple(np.asarray(M, dtype=float).reshape(shape)
                 for M, shape in zip((sys.A, sys.B, sys.C, sys.D), shapes))


def kron_channels(A, B, C, D, width: int):
    """Realization of ``width`` independent copies of a SISO system.

    The state is grouped by state kind, then channel (``[x1 of every channel, x2 of
    every channel, ...]``), which is ``kron(M, I_width)`` for every matrix.
    """
    if width == 1:
        return A, B, C, D
    eye = np.eye(width)

    def kron(M):  # np.kron(M, eye) of every member at once: the same products
        M = np.asarray(M, dtype=float)
        r, c = M.shape[-2:]
        return np.einsum("...ij,ab->...iajb", M, eye).reshape(M.shape[:-2] + (r * width, c * width))
    return kron(A), kron(B), kron(C), kron(D)




def concat_states(parts):
    """Concatenate state parts ``(B_i, n_i)`` along the state axis, broadcasting the batch."""
    nb = max(np.shape(a)[0] for a in parts)
    if all(np.shape(a)[0] == nb for a in parts):    # the usual case, on the hot path
        return np.concatenate(parts, axis=1)
    return np.concatenate([np.broadcast_to(a, (nb, np.shape(a)[1])) for a in parts], axis=1)


def any_nonzero(value) -> bool:
    return bool(np.any(np.asarray(value, dtype=float) != 0))
