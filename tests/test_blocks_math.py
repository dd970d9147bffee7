"""Math blocks (simwire.blocks.math): values against independent expectations.

Expected values are written out by hand, with plain Python loops, or with a numpy
formulation different from the block's (np.dot vs einsum, min/max vs clip).
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simwire.errors import DiagramError
from simwire.testing import batched as batch, make_block, out

MATH_TYPES = ["math.gain", "math.sum", "math.product", "math.mux", "math.demux",
              "math.selector", "math.saturation", "math.deadzone"]
#: smallest valid parameters per type
MINIMAL = {"math.selector": {"indices": [0]}}
WIDTHS = {"math.demux": {"in": 2}}


def run(blk, *u, t=0.0):
    return out(blk, t, None, list(u))


    return blk


# ----------------------------------------------------------------------------- generic
@pytest.mark.parametrize("type_name", MATH_TYPES)
def test_unknown_parameter_is_named(type_name):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, {**MINIMAL.get(type_name, {}), "no_such_param": 1})
    assert "no_such_param" in str(info.value)
    assert type_name in str(info.value)


@pytest.mark.parametrize("type_name", MATH_TYPES)
def test_summary_line_and_documented_params(type_name):
    blk = make_block(type_name, MINIMAL.get(type_name, {}), WIDTHS.get(type_name))
    assert type(blk).summary()
    assert all(p.doc for p in blk.params)
    assert set(blk.feeds()["out" if "out" in blk.output_names() else "out1"]) == set(blk.input_names())


@pytest.mark.parametrize("type_name", ["math.gain", "math.selector", "math.saturation",
                                       "math.deadzone", "math.demux"])
def test_single_input_blocks_use_in(type_name):
    assert make_block(type_name, MINIMAL.get(type_name, {}), {"in": 2}).input_names() == ["in"]


# ----------------------------------------------------------------------------- gain
def test_gain_scalar_vector_matrix():
    assert run(make_block("math.gain", {"k": 2.5}, {"in": 3}), [[1, -2, 4]])[0].tolist() == [[2.5, -5, 10]]
    y = run(make_block("math.gain", {"k": [1, 10, 100]}, {"in": 3}), [[1, 2, 3]])[0]
    assert y.tolist() == [[1, 20, 300]]
    K = [[1, 2, 3], [4, 5, 6]]
    blk = make_block("math.gain", {"k": K}, {"in": 3})
    assert blk.out_widths == {"out": 2}
    u = np.array([[0.5, -1.0, 2.0], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(run(blk, u)[0], np.array([np.dot(K, row) for row in u]))


def test_gain_vector_widens_a_scalar_input_and_accepts_expressions():
    blk = make_block("math.gain", {"k": "[2*pi, -1]"}, {"in": 1})
    assert blk.out_widths == {"out": 2}
    np.testing.assert_allclose(run(blk, [[3.0]])[0], [[6 * np.pi, -3.0]])


def test_gain_matrix_on_broadcast_input():
    # a (1, 1) array may stand for a wider port: the matrix gain must see all elements
    blk = make_block("math.gain", {"k": [[1, 1], [2, -1]]}, {"in": 2})
    np.testing.assert_allclose(run(blk, [[3.0]])[0], [[6.0, 3.0]])


@pytest.mark.parametrize("k, width", [([1, 2], 3), ([[1, 2, 3]], 2), ([[1], [2]], 3)])
def test_gain_width_mismatch(k, width):
    with pytest.raises(DiagramError, match="width mismatch"):
        make_block("math.gain", {"k": k}, {"in": width})


def test_gain_rejects_3d_k():
    with pytest.raises(DiagramError, match="scalar, a vector or a matrix"):
        make_block("math.gain", {"k": [[[1]]]})


@pytest.mark.parametrize("members, width", [
    ([2.0, -3.0, 0.5], 2),                                   # batched scalars, stacked (B,)
    ([[1, 2], [3, 4], [5, 6]], 2),                           # batched vectors (B, n)
    ([[[1, 0], [0, 1], [1, 1]], [[2, 1], [0, 3], [-1, 1]]], 2),  # batched 3x2 matrices
])
def test_gain_batched_equals_member_runs(members, width):
    u = np.array([[0.7, -1.3]])
    blk = batch(make_block("math.gain", {"k": members[0]}, {"in": width}, batch=len(members)),
                k=members)
    y = run(blk, u)[0]
    assert y.shape[0] == len(members)
    for i, k in enumerate(members):
        single = run(make_block("math.gain", {"k": k}, {"in": width}), u)[0]
        np.testing.assert_allclose(y[i], single[0])


def test_gain_batched_with_wrong_member_shape():
    blk = make_block("math.gain", {"k": [1, 2]}, {"in": 2}, batch=2)
    with pytest.raises(DiagramError, match="width mismatch"):
        batch(blk, k=[[1, 2, 3], [4, 5, 6]])


# ----------------------------------------------------------------------------- sum, product
def test_sum_signs_and_spacers():
    blk = make_block("math.sum", {"signs": "|+-+"}, {"in1": 2, "in2": 2, "in3": 2})
    assert blk.input_names() == ["in1", "in2", "in3"]
    assert run(blk, [[1, 2]], [[10, 20]], [[100, 200]])[0].tolist() == [[91, 182]]


def test_sum_broadcasts_width_one_and_batches():
    blk = make_block("math.sum", {"signs": "+-"}, {"in1": 3, "in2": 1})
    assert blk.out_widths == {"out": 3}
    y = run(blk, [[1, 2, 3], [4, 5, 6]], [[1]])[0]
    assert y.tolist() == [[0, 1, 2], [3, 4, 5]]


def test_sum_of_elements_with_one_sign():
    blk = make_block("math.sum", {"signs": "-"}, {"in1": 4})
    assert blk.out_widths == {"out": 1}
    assert run(blk, [[1, 2, 3, 4]])[0].tolist() == [[-10]]


def test_sum_width_mismatch_and_bad_signs():
    with pytest.raises(DiagramError, match="width mismatch"):
        make_block("math.sum", {"signs": "++"}, {"in1": 3, "in2": 2})
    with pytest.raises(DiagramError, match="signs"):
        make_block("math.sum", {"signs": "+*"})
    with pytest.raises(DiagramError, match="signs"):
        make_block("math.sum", {"signs": "||"})


def test_product_multiplies_and_divides():
    blk = make_block("math.product", {"ops": "*/*"}, {"in1": 2, "in2": 2, "in3": 1})
    y = run(blk, [[3, 8]], [[2, 4]], [[10]])[0]
    np.testing.assert_allclose(y, [[3 / 2 * 10, 8 / 4 * 10]])
    lead = make_block("math.product", {"ops": "/*"}, {"in1": 1, "in2": 1})
    np.testing.assert_allclose(run(lead, [[4.0]], [[2.0]])[0], [[0.5]])


def test_product_of_elements_with_one_op():
    u = [[2.0, 3.0, 4.0]]
    assert run(make_block("math.product", {"ops": "*"}, {"in1": 3}), u)[0].tolist() == [[24.0]]
    np.testing.assert_allclose(run(make_block("math.product", {"ops": "/"}, {"in1": 3}), u)[0],
                               [[1 / 24]])


def test_product_bad_ops():
    with pytest.raises(DiagramError, match="ops"):
        make_block("math.product", {"ops": "*+"})


# ----------------------------------------------------------------------------- mux, demux, selector
def test_mux_concatenates_and_broadcasts_batch():
    blk = make_block("math.mux", {"n": 3}, {"in1": 2, "in2": 1, "in3": 3})
    assert blk.out_widths == {"out": 6}
    a = np.array([[1, 2], [3, 4]])             # batch of 2
    y = run(blk, a, [[9]], [[7, 8, 9]])[0]     # the others are not batched
    assert y.tolist() == [[1, 2, 9, 7, 8, 9], [3, 4, 9, 7, 8, 9]]


def test_mux_needs_at_least_one_input():
    with pytest.raises(DiagramError, match="at least 1"):
        make_block("math.mux", {"n": 0})


def test_demux_by_widths_and_by_n():
    blk = make_block("math.demux", {"widths": [1, 3, 2]}, {"in": 6})
    assert blk.output_names() == ["out1", "out2", "out3"]
    parts = run(blk, [[0, 1, 2, 3, 4, 5]])
    assert [p.tolist() for p in parts] == [[[0]], [[1, 2, 3]], [[4, 5]]]
    even = make_block("math.demux", {"n": 3}, {"in": 6})
    assert even.out_widths == {"out1": 2, "out2": 2, "out3": 2}
    assert [p.tolist() for p in run(even, [[0, 1, 2, 3, 4, 5]])] == [[[0, 1]], [[2, 3]], [[4, 5]]]
    default = make_block("math.demux", {}, {"in": 2})
    assert default.output_names() == ["out1", "out2"]


@pytest.mark.parametrize("params, width, message", [
    ({"widths": [1, 2]}, 4, "add up to 3"),
    ({"n": 4}, 6, "equal parts"),
    ({"widths": [1, 1], "n": 2}, 2, "not both"),
    ({"widths": [2, 0]}, 2, "positive"),
    ({"widths": [1.5, 1]}, 2, "whole numbers"),
])
def test_demux_errors(params, width, message):
    with pytest.raises(DiagramError, match=message):
        make_block("math.demux", params, {"in": width})


def test_selector_numpy_style_indices():
    blk = make_block("math.selector", {"indices": [3, 0, -1, 3]}, {"in": 5})
    assert blk.out_widths == {"out": 4}
    u = [10, 11, 12, 13, 14]
    assert run(blk, [u])[0].tolist() == [[u[3], u[0], u[4], u[3]]]
    assert run(make_block("math.selector", {"indices": 2}, {"in": 3}), [[5, 6, 7]])[0].tolist() == [[7]]


@pytest.mark.parametrize("indices", [[3], [-4], [0, 5]])
def test_selector_out_of_range(indices):
    with pytest.raises(DiagramError, match="out of range") as info:
        make_block("math.selector", {"indices": indices}, {"in": 3})
    assert "width 3" in str(info.value)


# ----------------------------------------------------------------------------- nonlinearities
def _deadzone(v, start, end):
    if v > end:
        return v - end
    if v < start:
        return v - start
    return 0.0


def test_saturation_values_and_defaults():
    blk = make_block("math.saturation", {"lower": -1, "upper": [2, 0.5]}, {"in": 2})
    u = np.array([[-5.0, 0.7], [1.5, -3.0]])
    expected = [[max(-1, min(up, v)) for v, up in zip(r, [2, 0.5])] for r in u]
    np.testing.assert_allclose(run(blk, u)[0], expected)
    unlimited = make_block("math.saturation", {}, {"in": 3})
    assert run(unlimited, [[-1e300, 0, 1e300]])[0].tolist() == [[-1e300, 0, 1e300]]


def test_saturation_and_deadzone_check_limits():
    with pytest.raises(DiagramError, match="above"):
        make_block("math.saturation", {"lower": 1, "upper": 0})
    with pytest.raises(DiagramError, match="above"):
        make_block("math.deadzone", {"start": 1, "end": 0})
    with pytest.raises(DiagramError, match="width mismatch"):
        make_block("math.saturation", {"upper": [1, 2, 3]}, {"in": 2})
    with pytest.raises(DiagramError, match="lengths disagree"):
        make_block("math.deadzone", {"start": [-1, -2], "end": [1, 2, 3]})


def test_deadzone_values():
    blk = make_block("math.deadzone", {"start": -0.2, "end": 1.0}, {"in": 5})
    u = [-1.0, -0.2, 0.3, 1.0, 2.5]
    np.testing.assert_allclose(run(blk, [u])[0], [[_deadzone(v, -0.2, 1.0) for v in u]])


@settings(max_examples=60, deadline=None)
@given(v=st.floats(-1e6, 1e6), a=st.floats(-100, 100), b=st.floats(0, 100))
def test_deadzone_and_saturation_match_scalar_definitions(v, a, b):
    lo, hi = a, a + b
    dz = make_block("math.deadzone", {"start": lo, "end": hi})
    sat = make_block("math.saturation", {"lower": lo, "upper": hi})
    assert run(dz, [[v]])[0][0, 0] == pytest.approx(_deadzone(v, lo, hi))
    assert run(sat, [[v]])[0][0, 0] == (lo if v < lo else hi if v > hi else v)


def test_batched_limits_equal_member_runs():
    u = np.array([[-2.0, 0.1, 3.0]])
    uppers, lowers = [1.0, 2.5], [-1.0, -0.5]
    sat = batch(make_block("math.saturation", {}, {"in": 3}, batch=2), upper=uppers, lower=lowers)
    dz = batch(make_block("math.deadzone", {}, {"in": 3}, batch=2), end=uppers, start=lowers)
    ys, yd = run(sat, u)[0], run(dz, u)[0]
    for i in range(2):
        one = {"lower": lowers[i], "upper": uppers[i]}
        np.testing.assert_allclose(ys[i], run(make_block("math.saturation", one, {"in": 3}), u)[0][0])
        one = {"start": lowers[i], "end": uppers[i]}
        np.testing.assert_allclose(yd[i], run(make_block("math.deadzone", one, {"in": 3}), u)[0][0])


def test_batched_limits_are_checked():
    blk = make_block("math.saturation", {}, {"in": 1}, batch=2)
    with pytest.raises(DiagramError, match="above"):
        batch(blk, lower=[0.0, 2.0], upper=[1.0, 1.0])
