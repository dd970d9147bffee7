"""Lookup tables (simwire.blocks.lookup): values against scipy.interpolate and numpy
(``np.interp``, ``CubicSpline`` with natural ends, ``RegularGridInterpolator``), the compile
errors (breakpoints that do not increase, shapes, files), both engines on every mode, and
the shipped tank example (diagrams/examples/lookup.yaml) against a hand-written RK4 loop.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline, RegularGridInterpolator

import simwire
from simwire.cbuild import find_compiler
from simwire.errors import DiagramError
from simwire.testing import batched, make_block, out

from conftest import DIAGRAMS, assert_same_results, load_text, rk4_step, run_both_engines, write_csv

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
BP, TB = [0.0, 1.0, 2.5, 4.0, 4.5], [0.0, 2.0, 1.0, 5.0, 4.0]
U = np.array([[-1.0, 0.0, 0.3, 1.0, 1.7, 2.5, 3.9, 4.2, 4.5, 6.0]])
R, C = [0.0, 1.0, 3.0], [-1.0, 0.0, 2.0, 2.5]
T2 = [[0.0, 1.0, 4.0, 2.0], [2.0, -1.0, 0.5, 3.0], [1.0, 1.0, 0.0, -2.0]]


def lookup1d(**params):
    return make_block("math.lookup1d", {"breakpoints": BP, "table": TB, **params}, {"in": U.shape[1]})


def run(blk, *u):
    return out(blk, 0.0, None, list(u))[0]


# ----------------------------------------------------------------------------- contract
@pytest.mark.parametrize("type_name, params", [
    ("math.lookup1d", {"breakpoints": BP, "table": TB}),
    ("math.lookup2d", {"row_breakpoints": R, "col_breakpoints": C, "table": T2}),
    ("math.lookupnd", {"breakpoints": [R, C], "table": T2}),
])
def test_declared_and_unknown_keys_refused(type_name, params):
    blk = make_block(type_name, params)
    assert type(blk).summary() and all(p.doc for p in blk.params) and blk.kind == "static"
    assert blk.feeds()["out"] == set(blk.input_names())
    with pytest.raises(DiagramError, match="unknown parameter 'tabel'"):
        make_block(type_name, {**params, "tabel": 1})


# ----------------------------------------------------------------------------- 1-D values
def test_linear_inside_and_clipped_is_np_interp():
    np.testing.assert_allclose(run(lookup1d(), U), [np.interp(U[0], BP, TB)], rtol=1e-15, atol=1e-15)


def test_linear_extrapolation_continues_the_end_segments():
    y = run(lookup1d(extrapolation="linear"), U)[0]
    below, above = U[0] < BP[0], U[0] > BP[-1]
    inside = ~(below | above)
    np.testing.assert_allclose(y[inside], np.interp(U[0][inside], BP, TB), rtol=1e-15)
    np.testing.assert_allclose(y[below], TB[0] + (U[0][below] - BP[0]) * (TB[1] - TB[0]) / (BP[1] - BP[0]))
    np.testing.assert_allclose(y[above], TB[-1] + (U[0][above] - BP[-1]) * (TB[-1] - TB[-2]) / (BP[-1] - BP[-2]))


def test_nearest_takes_the_closer_breakpoint_and_the_upper_on_a_tie():
    u = np.array([[-3.0, 0.4, 0.5, 0.6, 1.75, 2.0, 4.25, 4.3, 9.0]])
    blk = make_block("math.lookup1d", {"breakpoints": BP, "table": TB, "interpolation": "nearest"}, {"in": 9})
    # by hand: ties (0.5 between 0 and 1, 1.75 between 1 and 2.5, 4.25) go up
    assert run(blk, u).tolist() == [[0.0, 0.0, 2.0, 2.0, 1.0, 1.0, 4.0, 4.0, 4.0]]


@pytest.mark.parametrize("extrapolation", ["clip", "linear"])
def test_cubic_is_the_natural_spline(extrapolation):
    spline = CubicSpline(BP, TB, bc_type="natural")
    y = run(lookup1d(interpolation="cubic", extrapolation=extrapolation), U)[0]
    inside = (U[0] >= BP[0]) & (U[0] <= BP[-1])
    np.testing.assert_allclose(y[inside], spline(U[0][inside]), rtol=1e-13, atol=1e-14)
    v = U[0][~inside]
    if extrapolation == "clip":
        expected = spline(np.clip(v, BP[0], BP[-1]))
    else:   # the tangent at the nearer end
        end = np.where(v < BP[0], BP[0], BP[-1])
        expected = spline(end) + (v - end) * spline(end, 1)
    np.testing.assert_allclose(y[~inside], expected, rtol=1e-13)
    assert spline(BP[0], 2) == pytest.approx(0.0, abs=1e-12)   # natural: the ends are straight


def test_batched_table_and_breakpoints_equal_member_runs():
    tables = [TB, [1.0, 1.0, 0.0, -1.0, 2.0], [5.0, 4.0, 3.0, 2.0, 1.0]]
    points = [BP, [-1.0, 0.0, 1.0, 2.0, 8.0], [0.0, 0.5, 1.0, 1.5, 2.0]]
    for mode in ("linear", "nearest", "cubic"):
        blk = batched(make_block("math.lookup1d", {"breakpoints": BP, "table": TB, "interpolation": mode},
                                 {"in": U.shape[1]}, batch=3), table=tables, breakpoints=points)
        y = run(blk, U)
        assert y.shape == (3, U.shape[1])
        for m in range(3):
            one = make_block("math.lookup1d", {"breakpoints": points[m], "table": tables[m], "interpolation": mode},
                             {"in": U.shape[1]})
            np.testing.assert_array_equal(y[m], run(one, U)[0])
        if mode == "linear":
            np.testing.assert_allclose(y[1], np.interp(U[0], points[1], tables[1]), rtol=1e-15)


# ----------------------------------------------------------------------------- 2-D values
def test_bilinear_against_regular_grid_interpolator():
    rng = np.random.default_rng(4)
    u1, u2 = rng.uniform(-1.0, 4.0, (1, 40)), rng.uniform(-2.0, 3.5, (1, 40))
    for extrapolation in ("clip", "linear"):
        blk = make_block("math.lookup2d", {"row_breakpoints": R, "col_breakpoints": C, "table": T2,
                                           "extrapolation": extrapolation}, {"in1": 40, "in2": 40})
        grid = RegularGridInterpolator((R, C), np.array(T2), bounds_error=False, fill_value=None)
        if extrapolation == "clip":
            points = np.column_stack([np.clip(u1[0], R[0], R[-1]), np.clip(u2[0], C[0], C[-1])])
        else:
            points = np.column_stack([u1[0], u2[0]])
        np.testing.assert_allclose(run(blk, u1, u2)[0], grid(points), rtol=1e-13, atol=1e-13)


def test_2d_nearest_and_batched_table():
    u1, u2 = np.array([[0.2, 0.9, 2.2, 5.0, -3.0]]), np.array([[-0.8, 1.2, 2.4, 9.0, -0.2]])
    blk = make_block("math.lookup2d", {"row_breakpoints": R, "col_breakpoints": C, "table": T2,
                                       "interpolation": "nearest"}, {"in1": 5, "in2": 5})
    grid = RegularGridInterpolator((R, C), np.array(T2), method="nearest")
    points = np.column_stack([np.clip(u1[0], R[0], R[-1]), np.clip(u2[0], C[0], C[-1])])
    assert run(blk, u1, u2)[0].tolist() == grid(points).tolist()
    other = (-np.array(T2)).tolist()
    blk = batched(make_block("math.lookup2d", {"row_breakpoints": R, "col_breakpoints": C, "table": T2},
                             {"in1": 5, "in2": 5}, batch=2), table=[T2, other])
    y = run(blk, u1, u2)
    np.testing.assert_allclose(y[1], -y[0], rtol=0, atol=0)


def two_pass(rows, cols, table, u1, u2):
    """The documented bicubic by hand: a natural spline along in2 through each table row,
    at in2, then a natural spline through those along in1, at in1 (inputs clipped)."""
    u1, u2 = np.clip(u1, rows[0], rows[-1]), np.clip(u2, cols[0], cols[-1])
    along = CubicSpline(cols, np.asarray(table, dtype=float), axis=1, bc_type="natural")
    return np.array([CubicSpline(rows, along(b), bc_type="natural")(a) for a, b in zip(u1, u2)])


@pytest.mark.parametrize("rows, cols", [(R, C), ([0.0, 0.5, 1.5, 2.0, 3.0], [-1.0, 0.0, 0.7, 2.0, 2.2]),
                                        ([0.0, 2.0], [-1.0, 0.0, 2.5]), ([0.0, 1.0, 3.0], [0.0, 1.0])])
def test_2d_cubic_is_two_pass_natural_splines(rows, cols):
    rng = np.random.default_rng(len(rows) * 10 + len(cols))
    table = rng.normal(size=(len(rows), len(cols)))
    u1 = rng.uniform(rows[0] - 1.0, rows[-1] + 1.0, (1, 60))
    u2 = rng.uniform(cols[0] - 1.0, cols[-1] + 1.0, (1, 60))
    u1[0, :len(rows)], u2[0, :len(cols)] = rows, cols         # on the grid too
    blk = make_block("math.lookup2d", {"row_breakpoints": rows, "col_breakpoints": cols, "table": table.tolist(),
                                       "interpolation": "cubic"}, {"in1": 60, "in2": 60})
    y = run(blk, u1, u2)[0]
    np.testing.assert_allclose(y, two_pass(rows, cols, table, u1[0], u2[0]), rtol=0, atol=1e-13)
    on_grid = [(i, j) for i in range(len(rows)) for j in range(len(cols)) if i == j]
    for i, j in on_grid:                                        # through the table's values
        assert abs(y[i] - table[i, j]) < 1e-13


def test_2d_cubic_is_smooth_and_exact_on_cubics_along_a_line():
    """A table linear in in1 and in2 is reproduced (natural splines are exact on lines)."""
    rows, cols = [0.0, 0.4, 1.0, 2.5], [-1.0, 0.0, 0.3, 2.0]
    table = [[2.0 * r - 3.0 * c + 1.0 for c in cols] for r in rows]
    u1, u2 = np.linspace(0.0, 2.5, 31)[None], np.linspace(-1.0, 2.0, 31)[None]
    blk = make_block("math.lookup2d", {"row_breakpoints": rows, "col_breakpoints": cols, "table": table,
                                       "interpolation": "cubic"}, {"in1": 31, "in2": 31})
    np.testing.assert_allclose(run(blk, u1, u2)[0], 2.0 * u1[0] - 3.0 * u2[0] + 1.0, rtol=0, atol=1e-13)


def test_2d_cubic_batched_equals_member_blocks():
    tables = [T2, (-2.0 * np.array(T2) + 1.0).tolist()]
    row_bps = [R, [0.0, 0.5, 3.0]]
    u1, u2 = np.array([[0.2, 0.9, 2.2, 5.0, -3.0]]), np.array([[-0.8, 1.2, 2.4, 9.0, -0.2]])
    blk = batched(make_block("math.lookup2d", {"row_breakpoints": R, "col_breakpoints": C, "table": T2,
                                               "interpolation": "cubic"}, {"in1": 5, "in2": 5}, batch=2),
                  table=tables, row_breakpoints=row_bps)
    y = run(blk, u1, u2)
    for b in range(2):
        single = make_block("math.lookup2d", {"row_breakpoints": row_bps[b], "col_breakpoints": C,
                                              "table": tables[b], "interpolation": "cubic"}, {"in1": 5, "in2": 5})
        assert y[b].tolist() == run(single, u1, u2)[0].tolist()


CUBIC_BATCH = """\
name: bicubic
time: {stop: 0.4, step: 1e-3, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: 2.0, frequency: 5.0, bias: 1.0}
  r:   {type: source.ramp, slope: 10.0, initial: -1.5}
  b:   {type: math.lookup2d, row_breakpoints: [0.0, 1.0, 3.0], col_breakpoints: [-1.0, 0.0, 2.0, 2.5],
        table: [[0.0, 1.0, 4.0, 2.0], [2.0, -1.0, 0.5, 3.0], [1.0, 1.0, 0.0, -2.0]], interpolation: cubic}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in1, rec.s]
  - r.out -> [b.in2, rec.r]
  - b.out -> [i.in, rec.b]
  - i.out -> rec.i
"""


@needs_cc
def test_2d_cubic_batched_in_both_engines(tmp_path):
    from simwire.compiler import Batch
    tables = [T2, [[1, 1, 1, 1], [0, 0, 0, 0], [-1, 2, -3, 4]], [[0, 0, 2, 2], [3, -1, 0, 1], [2, 5, 1, 0]]]
    row_bps = [R, [-2.0, 0.5, 1.0], [-0.5, 0.0, 3.5]]
    py, nat = run_both_engines(load_text(tmp_path, CUBIC_BATCH), fuse=False,
                               batch=Batch(size=3, values={"b.table": tables, "b.row_breakpoints": row_bps}))
    assert_same_results(py, nat, tol=1e-12, finite=True)
    s, r, y = (nat.signal(n) for n in ("rec.s", "rec.r", "rec.b"))
    for b in range(3):
        expected = two_pass(row_bps[b], C, tables[b], s[:, b, 0] if s.ndim == 3 else s[:, 0],
                            r[:, b, 0] if r.ndim == 3 else r[:, 0])
        np.testing.assert_allclose(y[:, b, 0], expected, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- n-D values
G3 = ([0.0, 1.0, 3.0], [-1.0, 0.5, 2.0, 2.5], [0.0, 0.3])
T3 = np.random.default_rng(7).uniform(-2.0, 2.0, (3, 4, 2)).round(3)


def lookupnd(breakpoints, table, width, **params):
    return make_block("math.lookupnd", {"breakpoints": [list(b) for b in breakpoints],
                                        "table": np.asarray(table).tolist(), **params},
                      {f"in{k + 1}": width for k in range(len(breakpoints))})


def scattered(grid, n, rng):
    """``n`` points inside and beyond ``grid`` (each coordinate up to 1.5 outside), ``(dims, 1, n)``."""
    return np.array([rng.uniform(b[0] - 1.5, b[-1] + 1.5, (1, n)) for b in grid])


@pytest.mark.parametrize("grid, table", [((R, C), np.array(T2)), (G3, T3)], ids=["2-D", "3-D"])
@pytest.mark.parametrize("interpolation, extrapolation", [("linear", "clip"), ("linear", "linear"),
                                                          ("nearest", "clip")])
def test_nd_against_regular_grid_interpolator(grid, table, interpolation, extrapolation):
    u = scattered(grid, 60, np.random.default_rng(5))
    y = run(lookupnd(grid, table, 60, interpolation=interpolation, extrapolation=extrapolation), *u)[0]
    reference = RegularGridInterpolator(grid, table, method=interpolation, bounds_error=False, fill_value=None)
    points = np.column_stack([v[0] for v in u])
    if extrapolation == "clip":
        points = np.column_stack([np.clip(v[0], b[0], b[-1]) for v, b in zip(u, grid)])
    assert not np.allclose(points, np.column_stack([v[0] for v in u])) or extrapolation == "linear"
    if interpolation == "nearest":   # no ties among random points: the same grid point exactly
        assert y.tolist() == reference(points).tolist()
    else:
        np.testing.assert_allclose(y, reference(points), rtol=1e-13, atol=1e-13)


def test_nd_at_the_grid_points_gives_the_table():
    mesh = np.meshgrid(*G3, indexing="ij")
    u = [m.reshape(1, -1) for m in mesh]
    for mode in ("linear", "nearest"):
        np.testing.assert_allclose(run(lookupnd(G3, T3, T3.size, interpolation=mode), *u)[0], T3.ravel(),
                                   rtol=0, atol=1e-15)


@pytest.mark.parametrize("interpolation, extrapolation", [("linear", "clip"), ("linear", "linear"),
                                                          ("nearest", "clip")])
def test_nd_equals_lookup2d_and_lookup1d(interpolation, extrapolation):
    mode = {"interpolation": interpolation, "extrapolation": extrapolation}
    u = scattered((R, C), 50, np.random.default_rng(9))
    two = make_block("math.lookup2d", {"row_breakpoints": R, "col_breakpoints": C, "table": T2, **mode},
                     {"in1": 50, "in2": 50})
    # the same operations as lookup2d: equal bit for bit
    np.testing.assert_array_equal(run(lookupnd((R, C), T2, 50, **mode), *u), run(two, *u))
    v = np.linspace(-1.0, 6.0, 71).reshape(1, -1)
    one = make_block("math.lookup1d", {"breakpoints": BP, "table": TB, **mode}, {"in": 71})
    np.testing.assert_allclose(run(lookupnd((BP,), TB, 71, **mode), v), run(one, v), rtol=1e-14, atol=1e-14)


def test_nd_width_one_inputs_broadcast_and_the_table_batches():
    u1, u2, u3 = np.array([[0.4, 2.9, 1.0]]), np.array([[1.2]]), np.array([[0.1, 0.25, -0.4]])
    blk = make_block("math.lookupnd", {"breakpoints": [list(b) for b in G3], "table": T3.tolist()},
                     {"in1": 3, "in2": 1, "in3": 3})
    assert blk.out_widths["out"] == 3
    reference = RegularGridInterpolator(G3, T3)
    points = np.column_stack([u1[0], np.full(3, 1.2), np.clip(u3[0], 0.0, 0.3)])
    np.testing.assert_allclose(run(blk, u1, u2, u3)[0], reference(points), rtol=1e-13)
    blk = batched(make_block("math.lookupnd", {"breakpoints": [list(b) for b in G3], "table": T3.tolist()},
                             {"in1": 3, "in2": 1, "in3": 3}, batch=2), table=[T3.tolist(), (3.0 * T3).tolist()])
    y = run(blk, u1, u2, u3)
    assert y.shape == (2, 3)
    np.testing.assert_allclose(y[1], 3.0 * y[0], rtol=1e-14)
    np.testing.assert_allclose(y[0], reference(points), rtol=1e-13)


@pytest.mark.parametrize("params, words", [
    ({"breakpoints": [[0, 1], [0, 2, 2, 3]], "table": np.zeros((2, 4)).tolist()},
     ["'b'", "breakpoints[1] (dimension 2) must increase strictly", "breakpoints[1][2] = 2",
      "does not exceed breakpoints[1][1] = 2"]),
    ({"breakpoints": [[0, 1], [0, 1], [3]], "table": np.zeros((2, 2, 1)).tolist()},
     ["breakpoints[2] (dimension 3) needs at least two breakpoints, got 1"]),
    ({"breakpoints": [[0, "inf"]], "table": [0, 1]}, ["breakpoints[0] (dimension 1) must hold finite numbers"]),
    ({"breakpoints": [[0, 1, 2], [0, 1]], "table": np.zeros((2, 3)).tolist()},
     ["table must have shape (3, 2)", "got shape (2, 3)"]),
    ({"breakpoints": [0, 1, 2], "table": [0, 1, 2]}, ["breakpoints must be a list of lists"]),
    ({"breakpoints": [[0, 1]], "table": [0, "-inf"]}, ["table must hold finite numbers", "table[1] is -inf"]),
    ({"breakpoints": [[0, 1]], "table": [0, 1], "interpolation": "nearest", "extrapolation": "linear"},
     ["does not extrapolate"]),
    ({"breakpoints": [[0, 1]], "table": [0, 1], "interpolation": "cubic"}, ["linear, nearest"]),
])
def test_nd_compile_errors(params, words):
    with pytest.raises(DiagramError) as info:
        make_block("math.lookupnd", params, name="b")
    assert all(w in str(info.value) for w in words), str(info.value)


def test_nd_inputs_follow_the_dimensions():
    blk = make_block("math.lookupnd", {"breakpoints": [list(b) for b in G3], "table": T3.tolist()})
    assert blk.input_names() == ["in1", "in2", "in3"]
    assert blk.feeds()["out"] == {"in1", "in2", "in3"}


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize("params, words", [
    ({"breakpoints": [0, 1, 1, 2], "table": [0, 1, 2, 3]}, ["'b'", "breakpoints must increase strictly",
                                                               "breakpoints[2] = 1", "breakpoints[1] = 1"]),
    ({"breakpoints": [0, 2, 1], "table": [0, 1, 2]}, ["breakpoints[2] = 1 does not exceed breakpoints[1] = 2"]),
    ({"breakpoints": [0, 1, 2], "table": [0, 1]}, ["table has 2 values but breakpoints has 3"]),
    ({"breakpoints": [1.0], "table": [1.0]}, ["at least two"]),
    ({"breakpoints": [0, 1, "inf"], "table": [0, 1, 2]}, ["breakpoints must hold finite numbers", "breakpoints[2] is inf"]),
    ({"breakpoints": [0, 1, 2], "table": [0, "-inf", 2]}, ["table must hold finite numbers", "table[1] is -inf"]),
    ({"table": [0, 1]}, ["missing breakpoints"]),
    ({"breakpoints": [0, 1], "table": [0, 1], "interpolation": "nearest", "extrapolation": "linear"},
     ["does not extrapolate"]),
    ({"breakpoints": [0, 1], "table": [0, 1], "interpolation": "spline"}, ["linear, nearest, cubic"]),
])
def test_1d_compile_errors(params, words):
    with pytest.raises(DiagramError) as info:
        make_block("math.lookup1d", params, name="b")
    assert all(w in str(info.value) for w in words), str(info.value)


def test_batched_breakpoints_are_checked_per_member():
    blk = make_block("math.lookup1d", {"breakpoints": [0, 1, 2], "table": [0, 1, 2]}, batch=2)
    with pytest.raises(DiagramError, match=r"member 1\), but breakpoints\[2\] = 3 does not exceed breakpoints\[1\] = 3"):
        batched(blk, breakpoints=[[0, 1, 2], [0, 3, 3]])


@pytest.mark.parametrize("params, words", [
    ({"row_breakpoints": [0, 1, 0.5], "col_breakpoints": C, "table": T2},
     ["row_breakpoints must increase strictly", "row_breakpoints[2] = 0.5"]),
    ({"row_breakpoints": R, "col_breakpoints": [-1, 0, 0, 2.5], "table": T2}, ["col_breakpoints[2] = 0"]),
    ({"row_breakpoints": R, "col_breakpoints": C, "table": [[1, 2], [3, 4]]}, ["table must be 3 x 4"]),
    ({"row_breakpoints": [0, 1], "col_breakpoints": [0, 1], "table": [[0, 1], [2, "inf"]]}, ["table[1][1] is inf"]),
    ({"row_breakpoints": R, "col_breakpoints": C, "table": T2, "interpolation": "spline"},
     ["linear, nearest, cubic"]),
    ({"row_breakpoints": R, "col_breakpoints": C, "table": T2, "interpolation": "cubic", "extrapolation": "linear"},
     ["interpolation 'cubic' does not extrapolate"]),
])
def test_2d_compile_errors(params, words):
    with pytest.raises(DiagramError) as info:
        make_block("math.lookup2d", params, name="b")
    assert all(w in str(info.value) for w in words), str(info.value)


# ----------------------------------------------------------------------------- files
def test_1d_from_a_csv_file_equals_inline(tmp_path):
    write_csv(tmp_path / "curve.csv", ["level", "flow", "note"], [[b, t, "x"] for b, t in zip(BP, TB)])
    blk = make_block("math.lookup1d", {"file": "curve.csv", "breakpoint_column": "level", "table_column": "flow",
                                       "interpolation": "cubic"}, {"in": U.shape[1]}, base_dir=tmp_path)
    np.testing.assert_array_equal(run(blk, U), run(lookup1d(interpolation="cubic"), U))


@pytest.mark.parametrize("rows, params, words", [
    ([[0, 0], [2, 1], [1, 2]], {}, ["breakpoints (column 'u' of c.csv) must increase strictly", "breakpoints[2] = 1"]),
    ([[0, 0], [1, 1]], {"table_column": "z"}, ["no column 'z'", "available columns: u, y"]),
    ([[0, 0], [1, 1]], {"breakpoints": [0, 1]}, ["inline", "not both"]),
])
def test_1d_file_errors(tmp_path, rows, params, words):
    write_csv(tmp_path / "c.csv", ["u", "y"], rows)
    with pytest.raises(DiagramError) as info:
        make_block("math.lookup1d", {"file": "c.csv", **params}, base_dir=tmp_path)
    assert all(w in str(info.value) for w in words), str(info.value)


def test_the_file_is_resolved_like_every_data_file(tmp_path, monkeypatch):
    folder, data = tmp_path / "d", tmp_path / "data"
    folder.mkdir(), data.mkdir()
    write_csv(data / "c.csv", ["u", "y"], [[0, 0], [1, 2]])
    with pytest.raises(DiagramError, match="'c.csv' not found.*SIMWIRE_DATA_PATH"):
        make_block("math.lookup1d", {"file": "c.csv"}, base_dir=folder)
    with pytest.raises(DiagramError, match="outside the folders"):
        make_block("math.lookup1d", {"file": "../data/c.csv"}, base_dir=folder)
    monkeypatch.setenv("SIMWIRE_DATA_PATH", str(data))
    assert run(make_block("math.lookup1d", {"file": "c.csv"}, base_dir=folder), [[0.25]]).item() == 0.5


def test_2d_from_a_file_of_grid_points(tmp_path):
    points = [[r, c, T2[i][j]] for i, r in enumerate(R) for j, c in enumerate(C)]
    write_csv(tmp_path / "g.csv", ["u1", "u2", "y"], points[::-1])        # any order
    blk = make_block("math.lookup2d", {"file": "g.csv"}, {"in1": 3, "in2": 3}, base_dir=tmp_path)
    inline = make_block("math.lookup2d", {"row_breakpoints": R, "col_breakpoints": C, "table": T2}, {"in1": 3, "in2": 3})
    u = [[0.5, 2.0, -1.0]], [[1.0, -0.5, 3.0]]
    np.testing.assert_array_equal(run(blk, *u), run(inline, *u))
    write_csv(tmp_path / "g.csv", ["u1", "u2", "y"], points + points[:1])
    with pytest.raises(DiagramError, match=r"grid point \(u1 = 0, u2 = -1\) appears 2 times"):
        make_block("math.lookup2d", {"file": "g.csv"}, base_dir=tmp_path)


def test_nd_from_a_file_of_grid_points(tmp_path):
    names = ["speed", "load", "temp"]
    points = [[G3[0][i], G3[1][j], G3[2][k], T3[i, j, k]]
              for i in range(3) for j in range(4) for k in range(2)]
    write_csv(tmp_path / "g3.csv", names + ["note", "y"], [p[:3] + ["x", p[3]] for p in points[::-1]])
    blk = make_block("math.lookupnd", {"file": "g3.csv", "columns": names}, {"in1": 4, "in2": 4, "in3": 4},
                     base_dir=tmp_path)
    assert blk.input_names() == ["in1", "in2", "in3"]
    inline = lookupnd(G3, T3, 4)
    u = [[0.5, 2.0, -1.0, 3.2]], [[1.0, -0.5, 3.0, 0.7]], [[0.1, 0.0, -2.0, 0.25]]
    np.testing.assert_array_equal(run(blk, *u), run(inline, *u))


@pytest.mark.parametrize("params, rows, words", [
    ({"columns": ["a", "b"]}, [[0, 0, 1], [0, 1, 2], [1, 0, 3], [1, 1, 4], [1, 1, 5]],
     ["g.csv: the grid point (a = 1, b = 1) appears 2 times"]),
    ({"columns": ["a", "b"]}, [[0, 0, 1], [0, 1, 2], [1, 0, 3]], ["the grid point (a = 1, b = 1) appears 0 times"]),
    ({}, [[0, 0, 1]], ["columns: with a file", "got None"]),
    ({"columns": ["a", "z"]}, [[0, 0, 1]], ["no column 'z'"]),
    ({"columns": ["a", "b"], "breakpoints": [[0, 1], [0, 1]]}, [[0, 0, 1]], ["inline", "not both"]),
])
def test_nd_file_errors(tmp_path, params, rows, words):
    write_csv(tmp_path / "g.csv", ["a", "b", "y"], rows)
    with pytest.raises(DiagramError) as info:
        make_block("math.lookupnd", {"file": "g.csv", **params}, base_dir=tmp_path)
    assert all(w in str(info.value) for w in words), str(info.value)


def test_nd_needs_data():
    with pytest.raises(DiagramError, match="missing breakpoints and table"):
        make_block("math.lookupnd", {})


# ----------------------------------------------------------------------------- both engines
EVERY_MODE = """\
name: lookups
time: {stop: 0.5, step: 1e-3, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: [3.0, 1.0], frequency: [9.0, 4.0], bias: [2.0, 0.5]}
  r:   {type: source.ramp, slope: [10.0, -8.0], initial: [-1.5, 3.0]}
  z:   {type: source.sine, amplitude: 1.0, frequency: 3.0, bias: -0.1}
  a:   {type: math.lookup1d, breakpoints: [0.0, 1.0, 2.5, 4.0, 4.5], table: [0.0, 2.0, 1.0, 5.0, 4.0]}
  b:   {type: math.lookup1d, file: curve.csv, extrapolation: linear}
  c:   {type: math.lookup1d, breakpoints: [0.0, 1.0, 2.5, 4.0, 4.5], table: [0.0, 2.0, 1.0, 5.0, 4.0], interpolation: nearest}
  d:   {type: math.lookup1d, file: curve.csv, interpolation: cubic}
  e:   {type: math.lookup1d, file: curve.csv, interpolation: cubic, extrapolation: linear}
  f:   {type: math.lookup2d, row_breakpoints: [0.0, 1.0, 3.0], col_breakpoints: [-1.0, 0.0, 2.0, 2.5],
        table: [[0.0, 1.0, 4.0, 2.0], [2.0, -1.0, 0.5, 3.0], [1.0, 1.0, 0.0, -2.0]]}
  g:   {type: math.lookup2d, file: grid.csv, extrapolation: linear}
  h:   {type: math.lookup2d, file: grid.csv, interpolation: nearest}
  k:   {type: math.lookup2d, file: grid.csv, interpolation: cubic}
  n3:  {type: math.lookupnd, breakpoints: [[0.0, 1.0, 3.0], [-1.0, 0.5, 2.0, 2.5], [-0.5, 0.3]],
        table: [[[0, 1], [2, -1], [0.5, 3], [1, 1]], [[0, -2], [4, 2], [1, 0], [3, 3]], [[2, 2], [-1, 0], [1, 4], [0, 1]]]}
  n3x: {type: math.lookupnd, breakpoints: [[0.0, 1.0, 3.0], [-1.0, 0.5, 2.0, 2.5], [-0.5, 0.3]],
        table: [[[0, 1], [2, -1], [0.5, 3], [1, 1]], [[0, -2], [4, 2], [1, 0], [3, 3]], [[2, 2], [-1, 0], [1, 4], [0, 1]]],
        extrapolation: linear}
  n3n: {type: math.lookupnd, breakpoints: [[0.0, 1.0, 3.0], [-1.0, 0.5, 2.0, 2.5], [-0.5, 0.3]],
        table: [[[0, 1], [2, -1], [0.5, 3], [1, 1]], [[0, -2], [4, 2], [1, 0], [3, 3]], [[2, 2], [-1, 0], [1, 4], [0, 1]]],
        interpolation: nearest}
  n1:  {type: math.lookupnd, breakpoints: [[0.0, 1.0, 2.5, 4.0, 4.5]], table: [0.0, 2.0, 1.0, 5.0, 4.0]}
  nf:  {type: math.lookupnd, file: grid.csv, columns: [u1, u2]}
  rec: {type: sink.recorder}
connect:
  - s.out -> [a.in, b.in, c.in, d.in, e.in, f.in1, g.in1, h.in1, k.in1, rec.s]
  - r.out -> [f.in2, g.in2, h.in2, k.in2, rec.r]
  - a.out -> rec.a
  - b.out -> rec.b
  - c.out -> rec.c
  - d.out -> rec.d
  - e.out -> rec.e
  - f.out -> rec.f
  - g.out -> rec.g
  - h.out -> rec.h
  - k.out -> rec.k
  - s.out -> [n3.in1, n3x.in1, n3n.in1, n1.in1]
  - r.out -> [n3.in2, n3x.in2, n3n.in2]
  - z.out -> [n3.in3, n3x.in3, n3n.in3]
  - n3.out -> rec.n3
  - n3x.out -> rec.n3x
  - n3n.out -> rec.n3n
  - n1.out -> rec.n1
  - s.out -> nf.in1
  - r.out -> nf.in2
  - nf.out -> rec.nf
"""


@needs_cc
def test_native_equals_python_in_every_mode(tmp_path):
    write_csv(tmp_path / "curve.csv", ["u", "y"], list(zip(BP, TB)))
    write_csv(tmp_path / "grid.csv", ["u1", "u2", "y"], [[r, c, T2[i][j]] for i, r in enumerate(R) for j, c in enumerate(C)])
    py, nat = run_both_engines(load_text(tmp_path, EVERY_MODE), fuse=False)
    assert nat.meta["engine"] == "native"
    assert_same_results(py, nat, tol=1e-12, finite=True)
    s = py["rec.s"]
    assert s.min() < BP[0] and s.max() > BP[-1]               # every block extrapolated
    np.testing.assert_allclose(py["rec.a"], np.interp(s, BP, TB), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(py["rec.n1"], py["rec.a"], rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(py["rec.d"], CubicSpline(BP, TB, bc_type="natural")(np.clip(s, BP[0], BP[-1])),
                               rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(nat["rec.nf"], nat["rec.f"])    # the file's grid, bilinear alike
    k = py["rec.k"]
    expected = two_pass(R, C, T2, py["rec.s"].reshape(k.shape).ravel(), py["rec.r"].reshape(k.shape).ravel())
    np.testing.assert_allclose(k.ravel(), expected, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- the example
def tank_by_hand(stop=6.0, h=1e-3, area=0.5):
    """diagrams/examples/lookup.yaml as a plain RK4 loop, the outlet's flow by np.interp."""
    levels, flows = [0.0, 0.25, 0.5, 1.0, 2.0], [0.0, 0.3, 0.45, 0.65, 0.9]

    def f(t, x):
        inflow = 0.6 if t >= 0.5 - 1e-12 else 0.2
        return (inflow - np.interp(x, levels, flows)) / area

    x, xs = 0.1, [0.1]
    for k in range(round(stop / h)):
        x = rk4_step(f, k * h, x, h)
        xs.append(x)
    return np.array(xs), levels, flows


def test_lookup_example_against_a_hand_written_loop():
    result = simwire.simulate(DIAGRAMS / "examples" / "lookup.yaml")
    level, levels, flows = tank_by_hand()
    np.testing.assert_allclose(result["rec.level"], level, rtol=0, atol=1e-10)
    np.testing.assert_allclose(result["rec.outflow"], np.interp(level, levels, flows), rtol=0, atol=1e-10)
    # the level heads for where the outflow equals the inflow: 0.45 + 0.4 (L - 0.5) = 0.6
    assert abs(level[-1] - 0.875) < 0.01 and level.max() < 0.875


@needs_cc
def test_lookup_example_runs_natively_alike():
    from simwire.diagram import load_diagram
    py, nat = run_both_engines(load_diagram(DIAGRAMS / "examples" / "lookup.yaml"))
    assert_same_results(py, nat, tol=1e-12)
