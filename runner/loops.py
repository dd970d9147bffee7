"""Algebraic loops: tearing at compile time and Newton's method at run time.

A loop of direct-feedthrough blocks (``options: {algebraic_loops: solve}``) is a
strongly connected component of the feedthrough graph of ports.  The compiler tears it
(:func:`tear`): it cuts a few wires (the *tear* wires) so that what remains orders; the
signals on the cut wires are the unknowns ``z``.  At every output pass (each solver
stage and communication point) the master evaluates the loop's blocks with the torn
inputs reading ``z`` and gets the outputs ``F(z)`` that drive those wires;
:class:`LoopSolver` finds ``z = F(z)`` by Newton's method with a finite-difference
Jacobian, every batch member at once (one perturbed evaluation per unknown gives that
column of every member's Jacobian), starting from the previous pass's solution.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import islice

import networkx as nx
import numpy as np

from .errors import AlgebraicLoopError

#: default ``options.algebraic_tol``: converged when ``|F(z) - z| <= tol (1 + |F(z)|)``
DEFAULT_TOL = 1e-10
#: default ``options.algebraic_max_iter``: Newton iterations per output pass
DEFAULT_MAX_ITER = 50
#: simple cycles looked at per tear choice (their number can grow exponentially)
_CYCLES_SAMPLED = 200
#: step halvings tried when a Newton step makes a member's residual larger
_BACKTRACKS = 4
#: relative forward-difference step of the Jacobian
_FD_STEP = float(np.sqrt(np.finfo(float).eps))


@dataclass
class AlgebraicLoop:
    """One torn loop (a strongly connected component of the feedthrough graph).

    Attributes
    ----------
    cycle : list of str
        ``block.port`` names of one cycle through it, for messages
        (``sum.out -> gain.in -> gain.out -> sum.in2``).
    blocks : list of str
        Its blocks, in evaluation order once the tear wires are cut.
    tears : list of tuple
        ``((src_block, src_port), [(dst_block, dst_port), ...])``: an output driving
        torn wires, and the inputs those wires reach (they read the unknown instead).
    """

    cycle: list
    blocks: list
    tears: list = field(default_factory=list)

    @property
    def text(self) -> str:
        """The cycle as one string, closed back to its start."""
        return " -> ".join(self.cycle + self.cycle[:1])

    def info(self) -> dict:
        """What ``meta.json`` records about the loop (its statistics are added by the run)."""
        return {"cycle": list(self.cycle), "blocks": list(self.blocks),
                "tears": [f"{s[0]}.{s[1]}" for s, _dsts in self.tears]}


def tear(ports: nx.DiGraph, wires, index: dict) -> list:
    """The wires to cut so that the port graph ``ports`` of one component has no cycle.

    A greedy minimal feedback set of *signals*: repeatedly take the output lying on the
    most of (a sample of) the remaining simple cycles and cut every wire it drives in the
    component, so that each unknown is one output's value however many inputs it feeds.
    Ties go to the output whose wires enter the block written first in the diagram: a
    simple loop is cut at that block's input.

    Parameters
    ----------
    ports : networkx.DiGraph
        The component: nodes ``(block, port, "in"/"out")``, edges wires (output to
        input) and feedthrough (input to output of one block).
    wires : container
        The edges that are wires (only they can be cut).
    index : dict
        Block name to its position in the diagram.

    Returns
    -------
    list of tuple
        The cut edges ``((src, port, "out"), (dst, port, "in"))``.
    """
    g = nx.DiGraph(ports)
    cut = []
    while not nx.is_directed_acyclic_graph(g):
        counts = {}
        for cycle in islice(nx.simple_cycles(g), _CYCLES_SAMPLED):
            for node in cycle:
                if node[2] == "out":
                    counts[node] = counts.get(node, 0) + 1
        if not counts:  # every cycle passes an output (blocks feed only through wires)
            break

        def rank(node):
            first = min((index.get(d[0], len(index)) for d in g.successors(node)), default=len(index))
            return counts[node], -first, str(node)
        node = max(counts, key=rank)
        edges = [(node, d) for d in list(g.successors(node)) if (node, d) in wires]
        g.remove_edges_from(edges)
        cut += edges
    return cut


class LoopSolver:
    """Newton's method on ``z = F(z)`` for one loop, all batch members at once.

    Parameters
    ----------
    loop : AlgebraicLoop
    slots : list of tuple
        ``(z_slot, y_slot, width)`` per tear: the signal slot the torn inputs read
        (the unknown) and the slot of the output driving the torn wires.
    tol : float
        Converged when every element has ``|F(z) - z| <= tol (1 + |F(z)|)``.
    max_iter : int
        Newton iterations allowed per output pass.
    """

    def __init__(self, loop, slots, tol=DEFAULT_TOL, max_iter=DEFAULT_MAX_ITER):
        self.loop, self.slots = loop, slots
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.n = sum(w for _z, _y, w in slots)
        # fixed per loop, so worked out once here, not at every output pass
        self._z_slots = [z for z, _y, _w in slots]
        self._y_slots = [y for _z, y, _w in slots]
        cols = np.cumsum([0] + [w for _z, _y, w in slots])
        self._z_cols = [(z, slice(a, b)) for z, a, b in zip(self._z_slots, cols[:-1], cols[1:])]
        self._eye = np.eye(self.n)
        self.reset_stats()

    def reset_stats(self) -> dict:
        """Start counting afresh; returns the new statistics dict (updated in place as
        the solver runs): ``solves`` (output passes), ``iterations`` (Newton iterations
        in all), ``max_iterations`` (in one pass), ``evaluations`` (of the loop's blocks)."""
        self.stats = {"solves": 0, "iterations": 0, "max_iterations": 0, "evaluations": 0}
        return self.stats

    # ------------------------------------------------------------------ pieces
    @staticmethod
    def _read(sig, slots) -> np.ndarray:
        parts = [sig[s] for s in slots]
        rows = max(p.shape[0] for p in parts)
        return np.hstack([np.broadcast_to(p, (rows, p.shape[1])) for p in parts])

    def _evaluate(self, evaluate, sig, Z) -> np.ndarray:
        """``F(Z)``: the torn inputs set to ``Z``, the loop's blocks evaluated."""
        for z, cols in self._z_cols:
            sig[z] = Z[:, cols]  # Z is never changed in place: views are safe
        evaluate()
        self.stats["evaluations"] += 1
        return self._read(sig, self._y_slots)

    def _jacobian(self, evaluate, sig, Z, Y) -> np.ndarray:
        """``dF/dz`` of every member, ``(rows, n, n)``, by forward differences: column
        ``j`` from one evaluation with unknown ``j`` perturbed in every member."""
        rows = Z.shape[0]
        J = np.empty((rows, self.n, self.n))
        for j in range(self.n):
            step = _FD_STEP * np.maximum(1.0, np.abs(Z[:, j]))
            Zp = Z.copy()
            Zp[:, j] += step
            Yp = self._evaluate(evaluate, sig, Zp)
            J[:, :, j] = (np.broadcast_to(Yp, Y.shape) - Y) / step[:, None]
        return J

    def _unsolved(self, R, Y) -> np.ndarray:
        """Per member: whether some element's residual is above the tolerance (or NaN)."""
        return ~np.all(np.abs(R) <= self.tol * (1.0 + np.abs(Y)), axis=1)

    # ------------------------------------------------------------------ solve
    def solve(self, evaluate, sig, t) -> None:
        """Solve the loop at time ``t``, leaving ``sig`` with the solution's signals.

        Parameters
        ----------
        evaluate : callable
            ``evaluate()`` computes the loop's blocks from ``sig`` into ``sig``.
        sig : list of ndarray
            The signal slots; the torn inputs' slots hold the previous solution, the
            start of the iteration.
        t : float
            Time, for the error.

        Raises
        ------
        AlgebraicLoopError
            Not converged in ``max_iter`` iterations, or a residual became non-finite
            during the iteration.  (A member whose residual is non-finite from the start,
            NaN arriving from outside the loop, is not iterated: the run's non-finite
            check reports it, or with ``nonfinite="keep"`` it runs on.)
        """
        Z = self._read(sig, self._z_slots)
        Y = self._evaluate(evaluate, sig, Z)
        rows = max(Z.shape[0], Y.shape[0])
        Z, Y = np.broadcast_to(Z, (rows, self.n)), np.broadcast_to(Y, (rows, self.n))
        R = Y - Z
        # members non-finite from the start got NaN or inf from outside the loop: left to
        # the run's own check (which names the block), or to run on with nonfinite="keep"
        given_up = ~np.isfinite(R).all(axis=1)
        eye = self._eye
        it, A = 0, None
        while True:
            bad = self._unsolved(R, Y) & ~given_up
            if not bad.any():
                if A is not None and np.any(R):
                    Z, Y, R = self._polish(evaluate, sig, A, Z, Y, R)
                break
            if it >= self.max_iter or not np.isfinite(R[bad]).all():
                self._fail(R, bad, it, t)
            it += 1
            A = self._jacobian(evaluate, sig, Z, Y) - eye
            A[given_up] = -eye  # a harmless system for the members not iterated
            try:
                dZ = -np.linalg.solve(A, R[..., None])[..., 0]
            except np.linalg.LinAlgError:  # a singular member: the least-squares step
                dZ = -(np.linalg.pinv(A) @ R[..., None])[..., 0]
            dZ[~bad] = 0.0
            norm = np.max(np.abs(R), axis=1)
            Zn = Z + dZ
            Yn = np.broadcast_to(self._evaluate(evaluate, sig, Zn), (rows, self.n))
            for _ in range(_BACKTRACKS):  # damp the members whose step made things worse
                worse = bad & ~(np.max(np.abs(Yn - Zn), axis=1) < norm)
                if not worse.any():
                    break
                dZ = np.where(worse[:, None], 0.5 * dZ, dZ)
                Zn = Z + dZ
                Yn = np.broadcast_to(self._evaluate(evaluate, sig, Zn), (rows, self.n))
            Z, Y = Zn, Yn
            R = Y - Z
        # sig holds the blocks' signals at the last Z evaluated, the solution
        s = self.stats
        s["solves"] += 1
        s["iterations"] += it
        s["max_iterations"] = max(s["max_iterations"], it)

    def _polish(self, evaluate, sig, A, Z, Y, R):
        """One more step with the last Jacobian (one evaluation): within the tolerance
        already, it takes a linear loop to rounding (the finite-difference Jacobian is
        good to ~1e-8, so the step before left ~1e-8 of the residual).  Kept where it
        does not make a member's residual larger; otherwise ``Z`` is evaluated again, so
        that the signals stay those of the solution returned."""
        try:
            dZ = -np.linalg.solve(A, R[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return Z, Y, R
        dZ[~np.isfinite(R).all(axis=1)] = 0.0  # members given up on stay as they are
        Zp = Z + dZ
        Yp = np.broadcast_to(self._evaluate(evaluate, sig, Zp), Z.shape)
        Rp = Yp - Zp
        keep = ~(np.max(np.abs(Rp), axis=1) > np.max(np.abs(R), axis=1))
        if keep.all():
            return Zp, Yp, Rp
        Zk = np.where(keep[:, None], Zp, Z)
        Yk = np.broadcast_to(self._evaluate(evaluate, sig, Zk), Z.shape)
        return Zk, Yk, Yk - Zk

    def _fail(self, R, bad, it, t):
        nonfinite = bad & ~np.isfinite(R).all(axis=1)
        member = int(np.argmax(nonfinite if nonfinite.any() else bad))  # the first to blame
        res = np.abs(R[member])
        worst = float(np.max(res)) if np.isfinite(res).all() else float("nan")
        who = f" (batch member {member})" if R.shape[0] > 1 else ""
        if nonfinite.any():
            what = "its residual became non-finite (NaN or inf)"
        else:
            what = (f"no solution within algebraic_tol = {self.tol:g} after {it} Newton "
                    f"iteration{'s' if it != 1 else ''} (algebraic_max_iter = {self.max_iter}); "
                    f"largest residual |F(z) - z| = {worst:.3g}")
        raise AlgebraicLoopError(
            f"algebraic loop {self.loop.text} not solved{who}: {what}; the loop may have no "
            f"solution, or raise options.algebraic_max_iter / algebraic_tol",
            loop=self.loop.text, residual=worst, iterations=it, time=t)
