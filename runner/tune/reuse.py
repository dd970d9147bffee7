"""What a tuning run can reuse between its thousands of simulations.

Every simulation of a tuning run has the same diagram, time grid and solver; only the
tuned parameters change.  Two things follow, both leaving every cost bit-for-bit as a
plain run gives it:

- **Record only what the cost reads.**  :func:`recording_only` drops the wires into
  recorders that the cost does not use: less copying per step, and fused linear groups
  compute only the outputs still consumed.  (Reports run the full diagram.)
- **Compile once, re-apply the batch.**  :func:`rebatch` gives an already compiled graph
  the next population's values (``Block.set_batched``, the members' own checks and
  ``prepare``), skipping instantiation, wiring, width inference and ordering.
- **Time-only blocks are computed once.**  A static block without states, whose
  parameters are not tuned and whose inputs all come from such blocks (trajectories,
  disturbance steps, the arm's inverse dynamics along the reference trajectory), gives
  the same outputs at the same instant in every run.  :class:`TimeOnlyCache` wraps their
  ``outputs`` with a memo keyed by the exact time the master passes (the grid
  ``t0 + k h`` and the solver's stage times), kept across compiles: the first
  simulation fills it, the others read it.  Blocks are pure functions of
  ``(t, x, u, p)`` (the block model's rule), so the values are the ones they would
  compute.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np


def recording_only(diagram, names):
    """A copy of ``diagram`` whose recorders record only ``names`` (``recorder.input``)."""
    recorders = {n for n, spec in diagram.blocks.items() if spec.type == "sink.recorder"}
    keep = set(names)
    wires = [w for w in diagram.wires
             if not (w.dst[0] in recorders and f"{w.dst[0]}.{w.dst[1]}" not in keep)]
    return replace(diagram, wires=wires)


def rebatch(graph, batch):
    """``graph`` with the values of ``batch`` (the blocks are reused and updated in place).

    The same steps as :func:`simwire.compiler.compile_graph` takes for a batch, on blocks
    it already made: every tuned parameter gets its member values, every block with
    batched values checks each member, every block prepares its derived values.

    Raises
    ------
    DiagramError
        A member value the block rejects.
    """
    from ..compiler import first_bad_member
    from ..errors import DiagramError, Problem
    for key, values in batch.values.items():
        block, _, param = key.rpartition(".")
        graph.blocks[block].set_batched(param, values)
    for blk in graph.blocks.values():
        bad = first_bad_member(blk, batch.size) if blk.p.batched else None
        if bad is not None:
            b, exc = bad
            raise DiagramError([Problem(f"batch member {b}: {p.message}", p.where)
                                for p in exc.problems])
        blk.configure_states()
        blk.prepare(blk.p, batch.size)
    return replace(graph, batch=batch)


def time_only_blocks(graph) -> set:
    """Names of the blocks whose outputs depend on time alone (see the module docstring)."""
    def eligible(blk):
        return (blk.kind == "static" and blk.n_states == 0 and not blk.p.batched
                and bool(blk.output_names()))

    timed: set = set()
    changed = True
    while changed:  # a fixed point: a block joins once all its drivers have
        changed = False
        for name, blk in graph.blocks.items():
            if name in timed or not eligible(blk):
                continue
            drivers = [graph.drivers.get((name, port)) for port in blk.input_names()]
            if all(conn is None or conn.src[0] in timed for conn in drivers):
                timed.add(name)
                changed = True
    return timed


class TimeOnlyCache:
    """Memos of the outputs of time-only blocks, by block name and exact time.

    Parameters
    ----------
    limit : int
        Most instants kept per block (beyond it, outputs are computed as usual).
    """

    def __init__(self, limit: int = 2_000_000):
        self.memos: dict = {}
        self.limit = int(limit)

    def apply(self, graph) -> set:
        """Wrap the time-only blocks of a freshly compiled graph; return their names."""
        names = time_only_blocks(graph)
        for name in names:
            blk = graph.blocks[name]
            blk.outputs = self._memoized(blk.outputs, self.memos.setdefault(name, {}))
        return names

    def _memoized(self, outputs, memo):
        limit = self.limit

        def cached(t, x, u, p):
            y = memo.get(t)
            if y is None:
                # copies: a block may hand out views of buffers it reuses
                y = [np.array(v, copy=True) for v in outputs(t, x, u, p)]
                if len(memo) < limit:
                    memo[t] = y
            return y
        return cached
