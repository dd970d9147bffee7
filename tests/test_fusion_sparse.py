"""Sparse fused groups (issue 11, item 7): a large, sparse linear group is built and
stepped with ``scipy.sparse`` products (:attr:`simwire.fusion.FusedLinear.sparse`).

Expected values: the dense path (the same diagram with the threshold raised out of
reach, i.e. the construction and products used before), plain numpy products of the
dense matrices, and the analytic response of a chain of identical lags (Erlang).
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse
from scipy.special import gammainc

from simwire import fusion
from simwire.compiler import Batch
from simwire.fusion import FusedLinear

from conftest import compile_spec

N = 200   # states of the chain: above SPARSE_MIN_STATES


def chain(n, stop=0.05, h=1e-3):
    """``sine -> sum -> n blocks -> limited integrator -> sum``, with feedthrough inside
    the group (gains and a lead-lag ``linear.tf`` with ``D != 0``: ``Dd M != 0``, so the
    fused matrices go through ``(I - Dd M)^-1``) and a saturation reading the middle."""
    blocks = {"s": {"type": "source.sine", "amplitude": 1.0, "frequency": 3.0},
              "err": {"type": "math.sum", "signs": "+-"},
              "integ": {"type": "linear.integrator", "lower": -0.05, "upper": 0.05},
              "sat": {"type": "math.saturation", "lower": -0.4, "upper": 0.4},
              "rec": {"type": "sink.recorder"}}
    connect, prev = [], "err"
    for k in range(n):
        if k % 9 == 4:    # two gains in a row: a feedthrough path of depth 2
            blocks[f"g{k}"] = {"type": "math.gain", "k": 1.1}
            blocks[f"h{k}"] = {"type": "math.gain", "k": 0.9}
            connect += [f"{prev}.out -> g{k}.in", f"g{k}.out -> h{k}.in"]
            prev = f"h{k}"
        name = f"b{k}"
        if k % 13 == 6:
            blocks[name] = {"type": "linear.tf", "num": [0.5, 30.0], "den": [1.0, 30.0]}
        else:
            a = 100.0 / (1 + k % 5)
            blocks[name] = {"type": "linear.ss", "A": [[-a]], "B": [[a]], "C": [[1.0]], "x0": [1.0 + k / n]}
        connect.append(f"{prev}.out -> {name}.in")
        prev = name
    connect += ["s.out -> err.in1", f"{prev}.out -> [integ.in, rec.y]", "integ.out -> [err.in2, rec.i]",
                f"b{n // 2}.out -> sat.in", "sat.out -> rec.sat", f"b{n // 3}.out -> rec.third",
                "err.out -> rec.err", "b1.out -> rec.b1"]
    return {"name": "chain", "time": {"stop": stop, "step": h, "solver": "rk4"},
            "blocks": blocks, "connect": connect}


def fused_group(model):
    (blk,) = [b for b in model.blocks.values() if isinstance(b, FusedLinear)]
    return blk


def dense_model(monkeypatch, folder, spec, **kw):
    """The diagram fused as before: dense construction and dense products."""
    with monkeypatch.context() as m:
        m.setattr(fusion, "SPARSE_MIN_STATES", sys.maxsize)
        return compile_spec(folder, spec, engine="python", **kw)


def relative_difference(a, b, names):
    return max(float(np.max(np.abs(a[n] - b[n])) / np.max(np.abs(b[n]))) for n in names)


SIGNALS = ("rec.y", "rec.i", "rec.sat", "rec.third", "rec.err", "rec.b1")


@pytest.mark.parametrize("batch", [None, Batch(3, {"s.frequency": [1.0, 3.0, 7.0]})],
                         ids=["one", "batch3"])
def test_sparse_chain_equals_dense_with_a_nonlinear_loop(tmp_path, monkeypatch, batch):
    spec = chain(N)
    sparse = compile_spec(tmp_path, spec, batch=batch, engine="python")
    dense = dense_model(monkeypatch, tmp_path, spec, batch=batch)
    blk_s, blk_d = fused_group(sparse), fused_group(dense)
    assert blk_s.sparse and not blk_d.sparse
    assert not blk_s.batched   # the sweep is outside the group: one set of matrices, (batch, N) states
    assert blk_s.A.shape == blk_d.A.shape == (N, N)   # one state per block
    # the group is stepped through its stages (no collapsed transition): derivatives run
    assert sparse.collapsed_block is None and dense.collapsed_block is None
    # the matrices built sparsely are those of the dense construction
    for got, want in zip([blk_s.A, blk_s.C_all, *blk_s.Bs, *blk_s.D_all],
                         [blk_d.A, blk_d.C_all, *blk_d.Bs, *blk_d.D_all]):
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13 * np.max(np.abs(want)))
    a, b = sparse.run(), dense.run()
    assert a.meta["step_form"] == b.meta["step_form"] == "stages"
    assert relative_difference(a, b, SIGNALS) <= 1e-12
    # the nonlinear blocks acted: the integrator hit its limit, the saturation clipped
    assert np.max(np.abs(b["rec.i"])) == pytest.approx(0.05)
    assert np.max(np.abs(b["rec.sat"])) == pytest.approx(0.4)
    if batch is not None:   # (n_times, members): the members differ
        assert a["rec.y"].shape[1] == 3
        assert np.ptp(a["rec.b1"][-1]) > 1e-3


def test_sparse_is_chosen_for_a_large_sparse_group_only(tmp_path):
    big = fused_group(compile_spec(tmp_path, chain(N), engine="python"))
    assert big.sparse and scipy.sparse.issparse(big.AT)
    # a width-1 input stays a dense (scaled) row: no CSR for a single column
    assert all(isinstance(bt, np.ndarray) for bt in big.BTs)
    small = fused_group(compile_spec(tmp_path, chain(20), engine="python"))
    assert small.A.shape[0] < fusion.SPARSE_MIN_STATES
    assert not small.sparse and isinstance(small.AT, np.ndarray)
    # large but dense: one state-space block with a full 150 x 150 A, and a gain
    rng = np.random.default_rng(1)
    n = 150
    A = -np.eye(n) * n + rng.uniform(-1, 1, (n, n))
    spec = {"name": "dense", "time": {"stop": 0.01, "step": 1e-3},
            "blocks": {"c": {"type": "source.constant", "value": 1.0},
                       "ss": {"type": "linear.ss", "A": A.tolist(), "B": np.ones((n, 1)).tolist(),
                              "C": np.ones((1, n)).tolist()},
                       "g": {"type": "math.gain", "k": 2.0}, "rec": {"type": "sink.recorder"}},
            "connect": ["c.out -> ss.in", "ss.out -> g.in", "g.out -> rec.y"]}
    full = fused_group(compile_spec(tmp_path, spec, engine="python"))
    assert full.A.shape == (n, n) and np.count_nonzero(full.A) > fusion.SPARSE_MAX_DENSITY * n * n
    assert not full.sparse


def test_a_batched_group_keeps_the_dense_per_member_path(tmp_path):
    batch = Batch(2, {"b3.A": [[[-50.0]], [[-80.0]]]})
    blk = fused_group(compile_spec(tmp_path, chain(N), batch=batch, engine="python"))
    assert blk.batched and blk.A.ndim == 3 and not blk.sparse


@pytest.mark.parametrize("rows", [1, 5])
def test_fused_products_equal_numpy_for_several_inputs(rows):
    """derivatives, the unbatched closure and outputs on the sparse path against numpy's
    products of the dense matrices (two inputs, one 3 wide, and direct terms)."""
    rng = np.random.default_rng(7)
    n, m = 300, 4

    def sparse_matrix(shape, density):
        return scipy.sparse.random(*shape, density=density, random_state=rng).toarray()

    A = sparse_matrix((n, n), 0.01) - np.eye(n)
    Bs = [sparse_matrix((n, 1), 0.5), sparse_matrix((n, 3), 0.05)]
    C = sparse_matrix((m, n), 0.05)
    C[1] = sparse_matrix((1, n), 0.9)   # one nearly full row: the density rule still applies
    Ds = [np.zeros((m, 1)), sparse_matrix((m, 3), 0.5)]
    Ds[1][0, 0] = 2.0
    inputs = [("w0", 1), ("w1", 3)]
    outputs = [("a.out", 1, None), ("b.out", 3, None)]
    x0 = np.zeros((rows, n))
    made = {flag: FusedLinear("g", inputs, outputs, (A, Bs, C, Ds), x0, {}, sparse=flag)
            for flag in (True, False)}
    assert made[True].sparse and not made[False].sparse
    x = rng.standard_normal((rows, n))
    u = [rng.standard_normal((rows, 1)), rng.standard_normal((rows, 3))]
    want_dx = np.einsum("ij,bj->bi", A, x) + sum(np.einsum("ij,bj->bi", b, ui) for b, ui in zip(Bs, u))
    want_y = np.einsum("ij,bj->bi", C, x) + np.einsum("ij,bj->bi", Ds[1], u[1])
    for blk in made.values():
        for dx in (blk.derivatives(0.0, x, u, None), FusedLinear.derivatives(blk, 0.0, x, u, None)):
            assert dx.shape == (rows, n)
            assert np.max(np.abs(dx - want_dx)) <= 1e-12 * np.max(np.abs(want_dx))
        y = np.hstack(blk.outputs(0.0, x, u, None))
        assert np.max(np.abs(y - want_y)) <= 1e-12 * np.max(np.abs(want_y))
    # an input shared by all members (one row) against a batch of states
    u1 = [u[0][:1], u[1][:1]]
    got = made[True].derivatives(0.0, x, u1, None)
    np.testing.assert_allclose(got, made[False].derivatives(0.0, x, u1, None), rtol=1e-12, atol=1e-12)


def test_sparse_chain_follows_the_analytic_response(tmp_path):
    """n identical lags ``x_k' = x_{k-1} - x_k`` from rest under a unit input: the last is
    the Erlang distribution function, ``P(n, t)`` (regularized lower incomplete gamma)."""
    n, h, stop = 150, 1e-2, 20.0     # P(150, 10 t) rises around t = 15 (sd 1.2)
    blocks = {"u": {"type": "source.constant", "value": 1.0}, "rec": {"type": "sink.recorder"}}
    connect, prev = [], "u"
    for k in range(n):
        blocks[f"l{k}"] = {"type": "linear.ss", "A": [[-10.0]], "B": [[10.0]], "C": [[1.0]]}
        connect.append(f"{prev}.out -> l{k}.in")
        prev = f"l{k}"
    connect.append(f"{prev}.out -> rec.y")
    spec = {"name": "erlang", "time": {"stop": stop, "step": h, "solver": "rk4"},
            "blocks": blocks, "connect": connect}
    model = compile_spec(tmp_path, spec, engine="python", collapse=False)
    assert fused_group(model).sparse and model.collapsed_block is None
    res = model.run()
    t, y = res.time, res["rec.y"]
    want = gammainc(n, 10.0 * t)     # rate 10: time scaled
    assert want[-1] > 0.99 and want[len(want) // 2] < 0.6   # the rise is inside the run
    assert np.max(np.abs(y - want)) < 1e-6
