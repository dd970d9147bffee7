"""Linear fusion: integrate a connected group of linear blocks as one state-space system.

Blocks that describe themselves as linear (``linear_model(p)`` returning ``(A, B, C, D)``
for their stacked inputs and outputs, or None when they are not linear for these
parameters) and that are wired to each other are replaced, at compile time, by one
:class:`FusedLinear` block.  With the block-diagonal ``Ad, Bd, Cd, Dd``, the internal wiring
``u = M y + E w`` (``w`` the group's external inputs) and ``L = (I - Dd M)^-1``::

    x' = (Ad + Bd M L Cd) x + Bd (M L Dd E + E) w
    y  = L Cd x + L Dd E w

Every output port of every block of the group stays available (recorders and blocks
outside the group read them unchanged), so fusion changes speed, not results.  It is on
by default; ``--no-fuse`` or ``options: {fuse_linear: false}`` turns it off.

A large group is usually sparse (a chain of N first-order blocks has ~2N nonzeros in its
N x N ``A``): an unbatched group of at least :data:`SPARSE_MIN_STATES` states whose ``A``
has at most :data:`SPARSE_MAX_DENSITY` nonzeros is stepped with ``scipy.sparse`` CSR
products (:attr:`FusedLinear.sparse`), and its matrices are built with sparse products
too, so that both the step and the fusion grow about linearly with N instead of as N^2
and N^3.
"""

from __future__ import annotations

import networkx as nx
import numpy as np

from .block import Block, Params, Port
from .errors import Location
from .compiler import Connection

#: Fewest states of an unbatched group built and stepped with sparse products: below,
#: numpy's dense ``x @ A.T`` is as fast or faster (one BLAS call; scipy's dispatch alone
#: costs ~5 us).  For a bidiagonal ``A`` (a chain of first-order blocks) dense and CSR
#: products cost the same near N = 150 for one row of states (~5 us either way at 128) and
#: CSR wins from N ~ 100 for 10 rows or more (a batch); the fusion itself is quicker
#: sparse from ~100 states.  Raise it to ``sys.maxsize`` to force the dense path.
SPARSE_MIN_STATES = 128
#: Largest fraction of nonzeros of a matrix stepped with sparse products (CSR costs a few
#: times more per nonzero than a dense BLAS product per entry).
SPARSE_MAX_DENSITY = 0.1


def member_values(blk, b) -> Params:
    """Raw parameters of batch member ``b`` alone, shaped as in an unbatched run.

    Parameters
    ----------
    blk : Block
        A block whose ``p.batched`` parameters carry a leading batch axis.
    b : int
        The member.
    """
    values = vars(blk.p).copy()
    del values["batched"]
    kinds = {prm.name: prm.kind for prm in blk.params}
    for name in blk.p.batched:
        v = np.asarray(values[name])[b]
        kind = kinds[name]
        if kind == "scalar":
            v = float(v.reshape(-1)[0])
        elif kind == "array" and v.shape == (1,):
            v = np.asarray(v[0])
        values[name] = v
    return Params(**values)


def _member_params(blk, b):
    """Parameters of batch member ``b`` alone, prepared as for a batch of one."""
    if not blk.p.batched:
        return blk.p
    pm = member_values(blk, b)
    blk.prepare(pm, 1)
    return pm


def _linear(blk, p, batch=None):
    """The block's ``(A, B, C, D)`` shaped over its stacked ports, or None (not linear).
    With ``batch``, the matrices of batched parameters carry that leading axis (None if
    the block does not give them so)."""
    if blk.kind not in ("continuous", "static"):
        return None
    try:
        model = blk.state_space(p)
    except Exception:  # noqa: BLE001 - a block that cannot linearize simply is not fused
        return None
    if model is None:
        return None
    n = blk.n_states
    nu = sum(blk.in_widths[port] for port in blk.input_names())
    ny = sum(blk.out_widths[port] for port in blk.output_names())
    shapes = ((n, n), (n, nu), (ny, n), (ny, nu))
    model = [np.asarray(m, dtype=float) for m in model]
    if batch is not None and not any(m.ndim == 3 and m.shape[0] == batch for m in model):
        return None  # no batch axis from batched parameters: the caller asks per member
    try:
        if batch is None:
            A, B, C, D = (m.reshape(shape) for m, shape in zip(model, shapes))
        else:
            A, B, C, D = (m.reshape((batch,) + shape) if m.ndim == 3 else
                          np.broadcast_to(m.reshape(shape), (batch,) + shape)
                          for m, shape in zip(model, shapes))
    except ValueError:  # not stacked over all declared ports: do not fuse this block
        return None
    return A, B, C, D


class FusedLinear(Block):
    """Several linear blocks integrated as one state-space system (made by the compiler).

    Parameters
    ----------
    name : str
    inputs : list of (str, int)
        The external inputs ``w_i`` and their widths.
    outputs : list of (str, int, str or None)
        Every output port of every member: name, width, unit.
    matrices : (A, [B_i], C, [D_i])
        Dense; with a leading batch axis (``A.ndim == 3``) when members differ.
    x0 : ndarray
        ``(batch, n)`` initial state.
    feeds : dict
        Structural feedthrough: output name -> names of the inputs it reads directly.
    sparse : bool, optional
        Step with ``scipy.sparse`` CSR products; default (None): when the group is
        unbatched, has at least :data:`SPARSE_MIN_STATES` states and its ``A`` at most
        :data:`SPARSE_MAX_DENSITY` nonzeros.  Ignored (False) for a batched group.

    Attributes
    ----------
    sparse : bool
        Whether :meth:`derivatives` and :meth:`outputs` use sparse products.  Then each
        product matrix (``A``, ``B_i``, ``C``, the stacked ``D``) that is not a single row
        or column and has at most ``SPARSE_MAX_DENSITY`` nonzeros is CSR, the others stay
        dense.  ``A``, ``Bs``, ``C_all`` and ``D_all`` stay dense
        whatever this is (:meth:`transition` and :meth:`native` use them).
    """

    matrix_step = True  # transition(): the step as matrices (collapsed or expm)

    kind = "continuous"
    feedthrough = True

    def __init__(self, name, inputs, outputs, matrices, x0, feeds, sparse=None):
        self.name = name
        self.where = Location(block=name)
        self.p = Params()
        self.inputs = tuple(Port(n, w) for n, w in inputs)
        self.output_ports = tuple(Port(n, w, unit) for n, w, unit in outputs)
        self.in_widths = dict(inputs)
        self.out_widths = {n: w for n, w, _u in outputs}
        self.state_widths = {"x": x0.shape[1]}
        self._x0 = x0
        self._feeds = feeds
        A, Bs, C, Ds = matrices
        self.batched = A.ndim == 3
        self.A, self.C_all, self.D_all = A, C, Ds
        self.Bs = list(Bs)
        if sparse is None:
            n = A.shape[-1]
            sparse = n >= SPARSE_MIN_STATES and np.count_nonzero(A) <= SPARSE_MAX_DENSITY * n * n
        self.sparse = bool(sparse) and not self.batched
        self.AT = A if self.batched else self._operand(A)
        self.BTs = [b if self.batched else self._operand(b) for b in Bs]
        if not self.batched:
            self.derivatives = self._unbatched_derivatives()
        ends = np.cumsum([w for _n, w, _u in outputs])
        self.rows = [slice(int(a), int(b)) for a, b in zip(np.r_[0, ends[:-1]], ends)]
        self.use_outputs([n for n, _w, _u in outputs])

    def use_outputs(self, names):
        """Compute only these outputs (the others read zeros: nothing consumes them)."""
        names = set(names)
        keep = [i for i, port in enumerate(self.output_ports) if port.name in names]
        index = np.concatenate([np.arange(self.rows[i].start, self.rows[i].stop) for i in keep]) \
            if keep else np.zeros(0, int)
        C, Ds = self.C_all, self.D_all
        self.C = C[..., index, :]
        self.Ds = [(i, d[..., index, :]) for i, d in enumerate(Ds) if np.any(d[..., index, :])]
        self.CT = self.C if self.batched else self._operand(self.C)
        self.DTs = [(i, d if self.batched else d.T) for i, d in self.Ds]
        # all direct terms as one product: the inputs side by side, their D stacked
        self._direct = [i for i, _d in self.Ds]
        self._D_cat = (np.concatenate([d for _i, d in self.DTs], axis=-1 if self.batched else 0)
                       if self.Ds else None)
        if self._D_cat is not None and not self.batched:
            self._D_cat = self._operand(self._D_cat.T)
        cuts, start = [], 0
        kept = set(keep)
        for i, port in enumerate(self.output_ports):
            width = self.out_widths[port.name]
            if i in kept:
                cuts.append(slice(start, start + width))
                start += width
            else:
                cuts.append(np.zeros((1, width)))
        self.cuts = cuts
        # outputs() fills only the kept ports into a copy of this list (a large group has
        # ~N ports, most read by nobody: no Python loop over them at every call)
        self._unread = [None if isinstance(cut, slice) else cut for cut in cuts]
        self._read = [(j, cut) for j, cut in enumerate(cuts) if isinstance(cut, slice)]

    def _operand(self, M):
        """What ``v @ M.T`` is computed with (:func:`_times_transpose`): ``M.T`` (dense,
        for numpy's ``@``) or, on the sparse path, ``M`` as CSR when it is sparse enough
        and not a single row or column (a width-1 ``B`` stays a scaled row: cheaper)."""
        if self.sparse and min(M.shape) > 1 and np.count_nonzero(M) <= SPARSE_MAX_DENSITY * M.size:
            from scipy.sparse import csr_array
            return csr_array(M)
        return M.T

    def feeds(self):
        return self._feeds

    def initial_state(self, p, batch):
        return self._x0

    @staticmethod
    def _input_term(M, ui):
        """``M u`` for a batched ``M``; a width-1 input is a scaled column (no matmul)."""
        if M.shape[2] == 1:
            return M[:, :, 0] * ui
        return np.einsum("bij,bj->bi", M, np.broadcast_to(ui, (M.shape[0], ui.shape[1])))

    def _stacked(self, u):
        ws = [u[i] for i in self._direct]
        rows = max(w.shape[0] for w in ws)
        return np.concatenate([w if w.shape[0] == rows else np.broadcast_to(w, (rows, w.shape[1]))
                               for w in ws], axis=1)

    def outputs(self, t, x, u, p):
        if self.batched:
            y = np.einsum("bij,bj->bi", self.C, x)
            if self._direct:
                U = self._stacked(u)
                y = y + (np.einsum("bij,j->bi", self._D_cat, U[0]) if U.shape[0] == 1 else
                         np.einsum("bij,bj->bi", self._D_cat, U))
        else:
            y = _times_transpose(x, self.CT)
            if self._direct:
                y = y + _times_transpose(self._stacked(u), self._D_cat)
        out = self._unread.copy()
        for j, cut in self._read:
            out[j] = y[:, cut]
        return out

    def transition(self, h, solver):
        """One solver step of ``x' = A x + B w(t)`` collapsed into matrices (``expm``: the
        exact step of :func:`_expm_transition`).

        For a linear system the stages of RK4 (Heun, Euler) combine exactly into
        ``x+ = Phi x + sum_c G_c w(t + c h)`` (for RK4 ``Phi = I + hA + (hA)^2/2 + (hA)^3/6
        + (hA)^4/24``, ``G_0 = h/6 (I + hA + (hA)^2/2 + (hA)^3/4) B``, ``G_1/2 = h/6 (4I +
        2hA + (hA)^2/2) B``, ``G_1 = h/6 B``), composed from the scheme's own table
        (:func:`simwire.solvers.linear_step`): the stages rearranged, so results agree
        with stepping them to rounding.

        Returns
        -------
        Phi, [(c, [G for each input]), ...]
            Batched (leading axis) when the system is.
        """
        from .blas import one_thread
        A = self.A
        if solver == "expm":
            key = float(h)
            if getattr(self, "_expm", (None,))[0] != key:  # compile, meta and run all ask
                with one_thread():
                    self._expm = (key, _expm_transition(A, h, self.Bs))
            return self._expm[1]
        from .solvers import SCHEMES, linear_step
        with one_thread():
            return linear_step(SCHEMES[solver], A, self.Bs, float(h))

    def _unbatched_derivatives(self):
        """``x' = A x + B u`` as a closure over the matrices (the solver's innermost call)."""
        AT = self.AT
        dense = lambda m: isinstance(m, np.ndarray)  # noqa: E731 - else CSR (sparse path)
        terms = [(i, bt[0] if dense(bt) and bt.shape[0] == 1 else None, bt)
                 for i, bt in enumerate(self.BTs) if (bt.nnz if not dense(bt) else np.any(bt))]
        if len(terms) == 1 and terms[0][1] is not None:
            (i0, row0, _bt), = terms   # one scalar input: a scaled row, no matmul
            if dense(AT):
                def derivatives(t, x, u, p):
                    return x @ AT + u[i0] * row0
            else:
                def derivatives(t, x, u, p):
                    return _times_transpose(x, AT) + u[i0] * row0
            return derivatives

        def derivatives(t, x, u, p):
            dx = _times_transpose(x, AT)
            for i, _row, bt in terms:
                dx = dx + _times_transpose(u[i], bt)
            return dx
        return derivatives

    def derivatives(self, t, x, u, p):
        if self.batched:
            dx = np.einsum("bij,bj->bi", self.A, x)
            for b, ui in zip(self.Bs, u):
                dx = dx + self._input_term(b, ui)
            return dx
        dx = _times_transpose(x, self.AT)
        for bt, ui in zip(self.BTs, u):
            dx = dx + _times_transpose(ui, bt)
        return dx

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives`: dense mat-vecs over the matrices
        in ``P`` (one row per member when the group is batched).

        The structure is numpy's: ``y = C x + D w`` with the direct inputs side by side in
        one product, and ``x' = A x + B_0 w_0 + B_1 w_1 ...`` adding the input terms one
        by one (the unbatched closure skips all-zero ``B_i``, as here).  Each dot product
        sums in index order; numpy's ``@`` goes through BLAS, whose kernels may group
        (and fuse) the products differently, so the engines agree to rounding (1e-12 in
        the tests) rather than bit for bit.
        """
        from .native import NativeCode, matvec_c

        n = self.A.shape[-1]
        lead = (self.A.shape[0],) if self.batched else (1,)
        flat = lambda M: np.broadcast_to(M, lead + M.shape[-2:]).reshape(lead[0], -1)  # noqa: E731
        blocks, col = [], 0

        def put(M):
            nonlocal col
            blocks.append(flat(M))
            col += blocks[-1].shape[1]
            return col - blocks[-1].shape[1]

        a0 = put(self.A)
        terms = [(i, put(b), b) for i, b in enumerate(self.Bs) if self.batched or np.any(b)]
        m = self.C.shape[-2]
        c0 = put(self.C) if m else 0
        direct = [(i, d.shape[-1]) for i, d in self.Ds]
        D = np.concatenate([d for _i, d in self.Ds], axis=-1) if direct else None
        d0 = put(D) if direct else 0
        nd = sum(w for _i, w in direct)

        out = []
        if m:
            out += [f"  double yv[{m}];", matvec_c("yv", c0, m, n, lambda j: f"x[{j}]", matrix=self.C)]
        if direct:
            # the direct inputs side by side, as _stacked concatenates them
            out.append(f"  double w[{nd}];")
            k = 0
            for i, width in direct:
                out.append(f"  for (int j = 0; j < {width}; ++j) w[{k} + j] = u[{i}][j];")
                k += width
            out.append(matvec_c("yv", d0, m, nd, lambda j: f"w[{j}]", add=True, matrix=D))
        for j, cut in enumerate(self.cuts):
            # a port nothing reads (no cut) keeps the zeros it starts with: not rewritten
            # every pass
            if isinstance(cut, slice):
                width = self.out_widths[self.output_ports[j].name]
                out.append(f"  for (int k = 0; k < {width}; ++k) y[{j}][k] = yv[{cut.start} + k];")
        der = [matvec_c("dx", a0, n, n, lambda j: f"x[{j}]", matrix=self.A)]
        der += [matvec_c("dx", b0, n, b.shape[-1], lambda j, i=i: f"u[{i}][{j}]", add=True, matrix=b)
                for i, b0, b in terms]
        P = np.ascontiguousarray(np.concatenate(blocks, axis=1))
        return NativeCode("\n".join(out), "\n".join(der), P)


def _times_transpose(v, op):
    """``v @ M.T`` for rows ``v`` (batch, k), with ``op`` from :meth:`FusedLinear._operand`:
    the dense ``M.T`` (numpy's ``@``) or ``M`` as CSR.

    scipy multiplies CSR by columns, so the product is ``(M @ v.T).T``; one row is a
    plain mat-vec (``M @ v[0]``, the fastest: no copy of ``v.T`` to C order).  The result
    of a batch is the transpose of a C-ordered array (a view, no copy).
    """
    if isinstance(op, np.ndarray):
        return v @ op
    if v.shape[0] == 1:
        return (op @ v[0])[None]
    return (op @ v.T).T


def _expm_transition(A, h, Bs):
    """``x+ = Phi x + sum_c G_c w(t + c h)`` for ``x' = A x + B w``, exactly for an input
    that is quadratic over the step (through its values at ``c = 0, 1/2, 1``).

    The top block row of ``expm([[hA, hB, 0, 0], [0, 0, I, 0], [0, 0, 0, I], [0, 0, 0, 0]])``
    is ``[Phi, P1, P2, P3]`` with ``Pk = h phi_k(hA) B``, ``phi_k(X) = int_0^1 e^{X(1-s)}
    s^(k-1)/(k-1)! ds``; the quadratic ``w(s h) = c0 + c1 s + c2 s^2`` then gives
    ``G_0 = P1 - 3 P2 + 4 P3``, ``G_1/2 = 4 P2 - 8 P3`` and ``G_1 = 4 P3 - P2``.  Stable
    for any step: stiff loops need no tiny h.  One ``expm`` per batch member and
    independent part of the system.
    """
    from scipy.linalg import expm

    batched = A.ndim == 3
    As = A if batched else A[None]
    members, n = As.shape[0], As.shape[-1]
    widths = [b.shape[-1] for b in Bs]
    m = sum(widths)
    Bcat = np.zeros((members, n, m))
    col = 0
    for b, w in zip(Bs, widths):
        Bcat[:, :, col:col + w] = b if batched else b[None]
        col += w
    phi, P = np.zeros_like(As), np.zeros((3, members, n, m))
    for states, inputs in _independent_parts(As, Bcat):
        # each part of a block-diagonal system is its own exponential (the exo arm's three
        # joints: three small ones instead of one large, 10x less work)
        ns, ms = len(states), len(inputs)
        Z = np.zeros((members, ns + 3 * ms, ns + 3 * ms))
        Z[:, :ns, :ns] = h * As[:, states][:, :, states]
        Z[:, :ns, ns:ns + ms] = h * Bcat[:, states][:, :, inputs]
        Z[:, ns:ns + 2 * ms, ns + ms:] = np.eye(2 * ms)   # the chain I -> I of the input's powers
        F = np.stack([expm(z) for z in Z])  # scipy's stacked expm is slower than a loop here
        phi[np.ix_(range(members), states, states)] = F[:, :ns, :ns]
        for j in range(3):
            P[j][np.ix_(range(members), states, inputs)] = F[:, :ns, ns + j * ms:ns + (j + 1) * ms]
    weights = [(0.0, P[0] - 3 * P[1] + 4 * P[2]), (0.5, 4 * P[1] - 8 * P[2]), (1.0, 4 * P[2] - P[1])]
    edges = np.cumsum([0] + widths)
    terms = [(c, [G[..., :, a:b] if batched else G[0][:, a:b] for a, b in zip(edges[:-1], edges[1:])])
             for c, G in weights]
    return (phi if batched else phi[0]), terms


def _independent_parts(As, Bcat):
    """``[(states, inputs)]``: the groups of states that do not interact (in any member),
    each with the input columns that drive it."""
    from scipy.sparse.csgraph import connected_components
    coupled = np.any(As != 0, axis=0)
    count, label = connected_components(coupled | coupled.T, directed=False)
    driven = np.any(Bcat != 0, axis=0)
    parts = []
    for c in range(count):
        states = np.flatnonzero(label == c)
        parts.append((states, np.flatnonzero(np.any(driven[states], axis=0))))
    return parts


def _block_models(group, blocks, batch):
    """``(A, B, C, D)`` of every block of the group, with a leading batch axis where its
    parameters vary.  A batched block is asked once for all members (blocks give batched
    matrices from batched parameters); only one that cannot is asked member by member."""
    models = {}
    for name in group:
        blk = blocks[name]
        model = _linear(blk, blk.p, batch) if blk.p.batched else None
        if model is None:
            members = [_linear(blk, _member_params(blk, b)) for b in range(batch if blk.p.batched else 1)]
            model = members[0] if not blk.p.batched else \
                tuple(np.stack([m[i] for m in members]) for i in range(4))
        models[name] = model
    return models


def _group_matrices(group, blocks, drivers, ext, batch):
    """Fused ``(A, [B_i], C, [D_i])`` of the group, batched (leading axis) where a block is."""
    models = _block_models(group, blocks, batch)
    lead = (batch,) if any(blocks[n].p.batched for n in group) else ()
    # offsets of each block's states, inputs and outputs in the stacked vectors
    xo, uo, yo = {}, {}, {}
    nx_, nu, ny = 0, 0, 0
    for name in group:
        blk = blocks[name]
        xo[name] = nx_
        nx_ += models[name][0].shape[-1]
        for port in blk.input_names():
            uo[(name, port)] = nu
            nu += blk.in_widths[port]
        for port in blk.output_names():
            yo[(name, port)] = ny
            ny += blk.out_widths[port]
    members = set(group)
    if not lead and nx_ >= SPARSE_MIN_STATES:
        return _sparse_group_matrices(group, blocks, models, drivers, ext, members,
                                      (xo, uo, yo), (nx_, nu, ny))
    Ad, Bd, Cd, Dd = (np.zeros(lead + shape) for shape in ((nx_, nx_), (nx_, nu), (ny, nx_), (ny, nu)))
    for name in group:
        blk = blocks[name]
        A, B, C, D = models[name]
        x0, nxi = xo[name], A.shape[-1]
        u0 = uo[(name, blk.input_names()[0])] if blk.input_names() else 0
        y0 = yo[(name, blk.output_names()[0])]
        nui, nyi = B.shape[-1], C.shape[-2]
        Ad[..., x0:x0 + nxi, x0:x0 + nxi] = A
        Bd[..., x0:x0 + nxi, u0:u0 + nui] = B
        Cd[..., y0:y0 + nyi, x0:x0 + nxi] = C
        Dd[..., y0:y0 + nyi, u0:u0 + nui] = D
    M = np.zeros((nu, ny))
    E = [np.zeros((nu, w)) for _src, w in ext]
    for i, start, width, s, block in _wiring(blocks, drivers, ext, members, uo, yo):
        if i is None:
            M[start:start + width, s:s + width] = block
        else:
            E[i][start:start + width, :] = block
    L = np.linalg.inv(np.eye(ny) - Dd @ M)
    A = Ad + Bd @ M @ L @ Cd
    C = L @ Cd
    LD = L @ Dd          # the products every input shares, once (the same operations)
    MLD = M @ L @ Dd
    Bs = [Bd @ (MLD @ e + e) for e in E]
    Ds = [LD @ e for e in E]
    return A, Bs, C, Ds


def _wiring(blocks, drivers, ext, members, uo, yo):
    """``(i, start, width, s, block)`` of every wired input of the group: rows
    ``start:start + width`` of ``M`` (``i`` None; columns from ``s``) or of ``E[i]`` (all
    its columns) are ``block``: an identity, or 1.0 where the widths differ (assigned as a
    scalar, as the dense construction always did; the compiler gives an input the width
    of its source, so this does not happen in practice)."""
    ext_index = {src: i for i, (src, _w) in enumerate(ext)}
    for (name, port), start in uo.items():
        width = blocks[name].in_widths[port]
        conn = drivers.get((name, port))
        if conn is None:
            continue
        if conn.src[0] in members:
            same = blocks[conn.src[0]].out_widths[conn.src[1]] == width
            yield None, start, width, yo[conn.src], np.eye(width) if same else 1.0
        else:
            i = ext_index[conn.src]
            yield i, start, width, 0, np.eye(width) if ext[i][1] == width else 1.0


def _sparse_group_matrices(group, blocks, models, drivers, ext, members, offsets, sizes):
    """:func:`_group_matrices` of an unbatched group with ``scipy.sparse`` products.

    The dense construction multiplies (and inverts) ``ny x ny`` matrices: O(N^3) for N
    blocks (2.9 s for a chain of 1000 first-order blocks), although a chain's matrices
    hold O(N) nonzeros.  Here the block-diagonal ``Ad, Bd, Cd, Dd`` and the wiring are
    CSR, ``L = (I - Dd M)^-1`` is applied by a sparse LU solve (and skipped when no
    feedthrough path is wired inside the group: ``Dd M = 0``), so the cost follows the
    nonzeros; only the results are made dense (what :class:`FusedLinear` keeps).  The
    same formulas as the dense construction, so the matrices agree to rounding.
    """
    from scipy.sparse import coo_array, csr_array, identity
    from scipy.sparse.linalg import splu

    xo, uo, yo = offsets
    nx_, nu, ny = sizes
    triplets = {key: ([], [], []) for key in ("A", "B", "C", "D", "M", *range(len(ext)))}

    def put(key, block, r0, c0):
        r, c = np.nonzero(block)
        rows, cols, vals = triplets[key]
        rows.append(r + r0)
        cols.append(c + c0)
        vals.append(block[r, c])

    def built(key, shape):
        rows, cols, vals = triplets[key]
        if not rows:
            return csr_array(shape)
        return coo_array((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=shape).tocsr()

    for name in group:
        blk = blocks[name]
        A, B, C, D = models[name]
        u0 = uo[(name, blk.input_names()[0])] if blk.input_names() else 0
        y0 = yo[(name, blk.output_names()[0])]
        put("A", A, xo[name], xo[name])
        put("B", B, xo[name], u0)
        put("C", C, y0, xo[name])
        put("D", D, y0, u0)
    for i, start, width, s, block in _wiring(blocks, drivers, ext, members, uo, yo):
        if np.ndim(block) == 0:
            block = np.full((width, min(width, ny - s) if i is None else ext[i][1]), block)
        put("M" if i is None else i, block, start, s)
    Ad, Bd, Cd, Dd = (built(k, shape) for k, shape in
                      (("A", (nx_, nx_)), ("B", (nx_, nu)), ("C", (ny, nx_)), ("D", (ny, nu))))
    M = built("M", (nu, ny))
    E = [built(i, (nu, w)) for i, (_src, w) in enumerate(ext)]
    DM = Dd @ M
    if DM.nnz:
        lu = splu((identity(ny, format="csc") - DM).tocsc())
        C, LD = (csr_array(lu.solve(m.toarray())) for m in (Cd, Dd))
    else:       # L = I
        C, LD = Cd, Dd
    A = Ad + (Bd @ M) @ C
    MLD = M @ LD
    Bs = [Bd @ (MLD @ e + e) for e in E]
    Ds = [LD @ e for e in E]
    return A.toarray(), [b.toarray() for b in Bs], C.toarray(), [d.toarray() for d in Ds]


def _initial(group, blocks, batch):
    parts = [np.broadcast_to(np.asarray(blocks[n].initial_state(blocks[n].p, batch), float),
                             (batch, blocks[n].n_states)) for n in group if blocks[n].n_states]
    return np.hstack(parts) if parts else np.zeros((batch, 0))


def _fuse_group(group, blocks, drivers, batch):
    ext, members, seen = [], set(group), set()   # sets: no O(N^2) list lookups
    for name in group:
        for port in blocks[name].input_names():
            conn = drivers.get((name, port))
            if conn is not None and conn.src[0] not in members and conn.src not in seen:
                seen.add(conn.src)
                ext.append((conn.src, blocks[conn.src[0]].out_widths[conn.src[1]]))
    outs = [(name, port) for name in group for port in blocks[name].output_names()]
    A, Bs, C, Ds = _group_matrices(group, blocks, drivers, ext, batch)
    in_names = [(f"w{i}", w) for i, (_src, w) in enumerate(ext)]
    out_ports = []
    for name, port in outs:
        declared = blocks[name].port(port, "out")
        out_ports.append((f"{name}.{port}", blocks[name].out_widths[port], declared.unit if declared else None))
    # structural feedthrough: an output depends on an input where some member's D is nonzero
    # (counted per row once: one numpy call per input, not per output and input)
    nonzero = [np.concatenate([[0], np.cumsum(np.any(np.asarray(d).reshape(-1, *d.shape[-2:]) != 0,
                                                     axis=(0, 2)))]) for d in Ds]
    feeds, row = {}, 0
    for (oname, width, _unit) in out_ports:
        feeds[oname] = {in_names[i][0] for i, nz in enumerate(nonzero) if nz[row + width] > nz[row]}
        row += width
    fused = FusedLinear("linear{" + ",".join(group) + "}", in_names, out_ports, (A, Bs, C, Ds),
                        _initial(group, blocks, batch), feeds)
    offset, fused.member_states = 0, []
    for name in group:  # the stacking order of _group_matrices and _initial
        if blocks[name].n_states:
            fused.member_states.append((name, slice(offset, offset + blocks[name].n_states)))
            offset += blocks[name].n_states
    return fused, ext


def fuse_linear(graph, singles=False):
    """Replace groups of wired linear blocks by :class:`FusedLinear` blocks.

    With ``singles`` a linear block with states wired to no other linear block is a
    group too (the ``expm`` solver steps only fused groups; for the others one block
    alone gains nothing from fusing).

    Returns
    -------
    blocks, order, drivers, groups
        The new block table, evaluation order and drivers, and the fused groups (lists
        of block names).  When fusing would make the order cyclic nothing is fused.
    """
    blocks, drivers, batch = graph.blocks, graph.drivers, graph.batch.size
    linear = {n for n, b in blocks.items() if _linear(b, _member_params(b, 0)) is not None}
    links = nx.Graph()
    links.add_nodes_from(linear)
    for (dst, _port), conn in drivers.items():
        if dst in linear and conn.src[0] in linear:
            links.add_edge(dst, conn.src[0])
    order_index = {n: i for i, n in enumerate(graph.order)}
    groups = [sorted(c, key=order_index.get) for c in nx.connected_components(links)]
    groups = [g for g in groups if (len(g) > 1 or singles) and any(blocks[n].n_states for n in g)]
    if not groups:
        return blocks, graph.order, drivers, []
    new_blocks = dict(blocks)
    new_drivers = dict(drivers)
    remap = {}
    first_where = {}    # where each signal is first wired (the fused input's location)
    for c in drivers.values():
        first_where.setdefault(c.src, c.where)
    for group in groups:
        fused, ext = _fuse_group(group, blocks, drivers, batch)
        members = set(group)
        for name in group:
            del new_blocks[name]
        new_blocks[fused.name] = fused
        for name, port in [(n, p) for n in group for p in blocks[n].output_names()]:
            remap[(name, port)] = (fused.name, f"{name}.{port}")
        for key in [k for k in new_drivers if k[0] in members]:
            del new_drivers[key]
        for i, (src, _w) in enumerate(ext):
            new_drivers[(fused.name, f"w{i}")] = Connection(src, (fused.name, f"w{i}"), first_where[src])
    for key, conn in list(new_drivers.items()):
        if conn.src in remap:
            new_drivers[key] = Connection(remap[conn.src], key, conn.where)
    read = {}
    for c in new_drivers.values():
        read.setdefault(c.src[0], set()).add(c.src[1])
    for blk in new_blocks.values():
        if isinstance(blk, FusedLinear):
            blk.use_outputs(read.get(blk.name, set()))
    order = _order(new_blocks, new_drivers, graph.order)
    if order is None:
        return blocks, graph.order, drivers, []
    return new_blocks, order, new_drivers, groups


def _order(blocks, drivers, old_order):
    g = nx.DiGraph()
    g.add_nodes_from(blocks)
    for (dst, port), conn in drivers.items():
        if any(port in ins for ins in blocks[dst].feeds().values()):
            g.add_edge(conn.src[0], dst)
    if not nx.is_directed_acyclic_graph(g):
        return None
    rank = {n: i for i, n in enumerate(old_order)}
    return list(nx.lexicographical_topological_sort(g, key=lambda n: rank.get(n, -1)))
