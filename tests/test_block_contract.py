"""The Python side of the block contract, over every registered type (issue 14, item 2).

Each type runs in its case of tests/test_native_contract.py (a diagram and a 3-member
sweep of its parameters) on the Python master, with the block under test watched:

- ``outputs`` gives one array per declared output port, each ``(1 or batch, width)``
  with the port's compiled width; ``derivatives`` gives ``(1 or batch, n_states)``;
- batched parameters broadcast: some call gives rows for the whole batch, and the members
  differ where the sweep moves them (test_native_contract asserts the spread);
- purity: calling ``outputs`` and ``derivatives`` again with copies of the same
  ``(t, x, u, p)`` gives the same values bit for bit, and the call leaves its arguments
  unchanged (no hidden state, no writing into the master's arrays).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from simwire.block import registry
from simwire.compiler import compile_graph
from simwire.master import Model

from fmu_fixtures import fmus  # noqa: F401 - pytest fixture (the fmu case's lag FMUs), got by name
from test_native_contract import CASES, Files, diagram

# co-simulation units (FMUs) exchange values through the FMU at communication points, not
# through outputs(); their contract is FMI's (tests/test_fmu_*.py)
COSIM = sorted(t for t in CASES if registry()[t].kind == "cosim")


def _arrays(values):
    return [np.array(v, dtype=float, copy=True) for v in values]


def _watch(blk, seen, batch):
    """Wrap one block instance's outputs and derivatives with the contract's checks."""
    real_out, real_der = blk.outputs, blk.derivatives
    ports = blk.output_names()

    def outputs(t, x, u, p):
        args = (t, None if x is None else np.array(x, copy=True), _arrays(u))
        y = real_out(t, x, u, p)
        assert len(y) == len(ports), f"{len(y)} outputs for ports {ports}"
        for port, v in zip(ports, y):
            v = np.asarray(v)
            assert v.ndim == 2 and v.shape[0] in (1, batch), (port, v.shape)
            # a width-1 array may stand for a wider port (the master broadcasts it)
            assert v.shape[1] in (1, blk.out_widths[port]), (port, v.shape, blk.out_widths[port])
            seen["rows"] = max(seen.get("rows", 1), v.shape[0])
        again = real_out(t, None if x is None else args[1].copy(), _arrays(args[2]), copy.copy(p))
        for port, a, b in zip(ports, y, again):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f"{port}: not pure")
        if x is not None:
            np.testing.assert_array_equal(x, args[1], err_msg="outputs wrote into x")
        for a, b in zip(u, args[2]):
            np.testing.assert_array_equal(np.asarray(a, dtype=float), b, err_msg="outputs wrote into u")
        seen["outputs"] = seen.get("outputs", 0) + 1
        return y

    def derivatives(t, x, u, p):
        dx = np.asarray(real_der(t, x, u, p))
        assert dx.ndim == 2 and dx.shape[0] in (1, batch) and dx.shape[1] == blk.n_states, dx.shape
        np.testing.assert_array_equal(dx, np.asarray(real_der(t, np.array(x, copy=True), _arrays(u), copy.copy(p))),
                                      err_msg="derivatives: not pure")
        seen["derivatives"] = seen.get("derivatives", 0) + 1
        return dx

    blk.outputs = outputs
    if blk.kind == "continuous" and blk.n_states:
        blk.derivatives = derivatives


def test_the_co_simulation_types_left_to_the_fmi_tests():
    assert COSIM == ["fmu"]


@pytest.mark.parametrize("block_type", sorted(set(CASES) - set(COSIM)))
def test_block_contract(block_type, tmp_path, request):
    c = CASES[block_type]
    d = diagram(c, Files(tmp_path, lambda: request.getfixturevalue("fmus")))
    # compiled in two steps (as simwire.tune does): the block is watched before the
    # master binds its methods
    graph = compile_graph(d, c.batch)
    blk = graph.blocks[c.block]
    assert type(blk) is registry()[block_type]
    seen = {}
    _watch(blk, seen, c.batch.size)
    Model(d, graph, solver=d.time.solver, fuse=False, engine="python").run(record_every=50)
    assert seen.get("outputs", 0) > 0, "outputs never called"
    if blk.kind == "continuous" and blk.n_states:
        assert seen.get("derivatives", 0) > 0
