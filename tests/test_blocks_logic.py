"""Logic, routing and elementwise math blocks (simwire.blocks.logic): values against
independent expectations (hand truth tables, Python's ``math`` module, plain loops), the
compile errors, both engines on every operator, and the shipped thermostat example
(diagrams/examples/logic.yaml) against a hand-written RK4 loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import simwire
from simwire.cbuild import find_compiler
from simwire.compiler import Batch, compile
from simwire.errors import BlockRuntimeError, DiagramError, NonFiniteError
from simwire.testing import batched, make_block, out

from conftest import DIAGRAMS, assert_same_results, load_text, rk4_step, run_both_engines

TYPES = ["logic.switch", "logic.multiport_switch", "logic.relational", "logic.logical", "math.minmax",
         "math.abs", "math.sign", "math.sqrt", "math.function", "math.rounding"]
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def run(blk, *u):
    return out(blk, 0.0, None, list(u))[0]


# ----------------------------------------------------------------------------- generic
@pytest.mark.parametrize("type_name", TYPES)
def test_unknown_parameter_is_refused_and_named(type_name):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, {"no_such_key": 1})
    assert "no_such_key" in str(info.value) and type_name in str(info.value)


@pytest.mark.parametrize("type_name", TYPES)
def test_documented_static_and_direct_feedthrough(type_name):
    blk = make_block(type_name)
    assert type(blk).summary() and blk.kind == "static" and blk.n_states == 0
    assert all(p.doc for p in blk.params)
    assert blk.feeds()["out"] == set(blk.input_names())


@pytest.mark.parametrize("type_name, key, bad, hint", [
    ("logic.logical", "operator", "NADN", "'NAND'"),
    ("logic.relational", "operator", "=<", "did you mean"),
    ("logic.relational", "operator", "lte", "'le'"),
    ("logic.switch", "criterion", "u2 >= treshold", "'u2 >= threshold'"),
    ("math.function", "function", "sinn", "'sin'"),
    ("math.function", "function", "log1O", "'log10'"),
    ("math.rounding", "function", "flor", "'floor'"),
    ("math.minmax", "function", "maxx", "'max'"),
])
def test_a_bad_name_says_did_you_mean(type_name, key, bad, hint):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, {key: bad})
    text = str(info.value)
    assert "did you mean" in text and hint in text and repr(bad) in text and "known:" in text


@pytest.mark.parametrize("type_name, params, message", [
    ("logic.logical", {"operator": "NOT", "n": 2}, "NOT takes one input"),
    ("logic.logical", {"n": 0}, "at least 1"),
    ("math.minmax", {"n": 0}, "at least 1"),
    ("logic.multiport_switch", {"n": 0}, "at least 1"),
    ("logic.multiport_switch", {"indexing": "two-based"}, "one-based"),
    ("logic.multiport_switch", {"out_of_range": "wrap"}, "clip, error"),
])
def test_bad_counts_and_choices(type_name, params, message):
    with pytest.raises(DiagramError, match=message):
        make_block(type_name, params)


def test_switch_threshold_width_must_fit():
    with pytest.raises(DiagramError, match="threshold has 3 elements"):
        make_block("logic.switch", {"threshold": [0, 1, 2]}, {"in1": 2, "in2": 2, "in3": 2})


# ----------------------------------------------------------------------------- switch
@pytest.mark.parametrize("criterion, expected", [
    # control: -1, 0, 0.5, 1, 2, NaN against threshold 0.5 (and != 0); 1 = in1 passes
    ("u2 >= threshold", [0, 0, 1, 1, 1, 0]),
    ("u2 > threshold", [0, 0, 0, 1, 1, 0]),
    ("u2 != 0", [1, 0, 1, 1, 1, 1]),
    ("~= 0", [1, 0, 1, 1, 1, 1]),
    (">=", [0, 0, 1, 1, 1, 0]),
])
def test_switch_criteria(criterion, expected):
    blk = make_block("logic.switch", {"criterion": criterion, "threshold": 0.5}, {"in1": 6, "in2": 6, "in3": 1})
    u1 = np.arange(1.0, 7.0)[None, :]
    y = run(blk, u1, [[-1.0, 0.0, 0.5, 1.0, 2.0, np.nan]], [[-9.0]])
    assert y.tolist() == [[u1[0, k] if e else -9.0 for k, e in enumerate(expected)]]


def test_switch_per_element_and_batched_threshold():
    blk = make_block("logic.switch", {"threshold": [0.0, 1.0]}, {"in1": 2, "in2": 2, "in3": 2})
    assert run(blk, [[1, 2]], [[0.5, 0.5]], [[3, 4]]).tolist() == [[1, 4]]
    blk = batched(make_block("logic.switch", {"threshold": 0.0}, {"in1": 1, "in2": 1, "in3": 1}, batch=3),
                  threshold=[-1.0, 0.25, 2.0])
    assert run(blk, [[1.0]], [[0.25]], [[0.0]]).tolist() == [[1.0], [1.0], [0.0]]


# ----------------------------------------------------------------------------- multiport
@pytest.mark.parametrize("indexing, controls, picks", [
    ("one-based", [-3, 0, 1, 1.99, 2, 2.5, 3, 3.7, 50, np.nan], [1, 1, 1, 1, 2, 2, 3, 3, 3, 1]),
    ("zero-based", [-3, 0, 0.9, 1, 2, 2.999, 3, np.nan], [1, 1, 1, 2, 3, 3, 3, 1]),
])
def test_multiport_switch_truncates_and_clips(indexing, controls, picks):
    blk = make_block("logic.multiport_switch", {"n": 3, "indexing": indexing},
                     {"control": 1, "in1": 2, "in2": 2, "in3": 1})
    assert blk.input_names() == ["control", "in1", "in2", "in3"] and blk.out_widths == {"out": 2}
    data = {1: [10.0, 11.0], 2: [20.0, 21.0], 3: [30.0, 30.0]}
    for c, k in zip(controls, picks):
        assert run(blk, [[c]], [data[1]], [data[2]], [[30.0]]).tolist() == [data[k]], c


def test_multiport_switch_control_per_member():
    blk = make_block("logic.multiport_switch", {"n": 2}, {"control": 1, "in1": 1, "in2": 1})
    assert run(blk, [[1.0], [2.0], [0.0]], [[5.0]], [[7.0]]).tolist() == [[5.0], [7.0], [5.0]]


@pytest.mark.parametrize("indexing, control, shown", [
    ("one-based", 0.0, "truncates to 0"), ("one-based", 4.9, "truncates to 4"),
    ("one-based", -2.5, "truncates to -2"), ("zero-based", 3.0, "truncates to 3"),
    ("zero-based", -0.5, None), ("one-based", np.nan, "is NaN"),
    ("one-based", 1e12, "truncates to 536870912 or more"), ("zero-based", -np.inf, "truncates to -536870912 or less"),
])
def test_multiport_switch_out_of_range_error(indexing, control, shown):
    blk = make_block("logic.multiport_switch", {"n": 3, "indexing": indexing, "out_of_range": "error"},
                     {"control": 1, "in1": 1, "in2": 1, "in3": 1}, name="ms")
    first = 1 if indexing == "one-based" else 0
    for k in range(3):   # in range: as clip does
        assert run(blk, [[first + k + 0.5]], [[10.0]], [[20.0]], [[30.0]]).tolist() == [[10.0 * (k + 1)]]
    if shown is None:    # -0.5 truncates to -0: in1 of zero-based
        assert run(blk, [[control]], [[10.0]], [[20.0]], [[30.0]]).tolist() == [[10.0]]
        return
    with pytest.raises(BlockRuntimeError) as info:
        out(blk, 0.25, None, [[[control]], [[10.0]], [[20.0]], [[30.0]]])
    assert (info.value.block, info.value.time) == ("ms", 0.25)
    assert str(info.value) == (f"block 'ms', t = 0.25 s: the control {shown}, which picks none of the data inputs "
                               f"({indexing}: {first} to {first + 2} for in1 to in3), and out_of_range is 'error'")


def test_multiport_switch_out_of_range_names_the_first_bad_member():
    blk = make_block("logic.multiport_switch", {"n": 2, "out_of_range": "error"},
                     {"control": 1, "in1": 1, "in2": 1}, batch=3)
    blk.prepare(blk.p, 3)
    with pytest.raises(BlockRuntimeError, match=r"the control \(batch member 1\) truncates to 3"):
        run(blk, [[2.0], [3.0], [-1.0]], [[5.0]], [[7.0]])


MULTIPORT_ERROR = """\
name: picks
time: {stop: 0.5, step: 0.01, solver: rk4}
blocks:
  ctl: {type: source.ramp, slope: 10.0, initial: 1.05}
  s:   {type: source.sine, amplitude: 1.0, frequency: 2.0}
  ms:  {type: logic.multiport_switch, n: 3, out_of_range: error}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - ctl.out -> ms.control
  - s.out -> [ms.in1, ms.in3]
  - ctl.out -> ms.in2
  - ms.out -> [i.in, rec.y]
  - i.out -> rec.i
"""


@needs_cc
def test_multiport_switch_out_of_range_stops_both_engines_alike(tmp_path):
    """The control ramps from 1.05 at 10/s (member 1: 4/s): member 0 leaves 1 .. 3 when it
    reaches 4, at t = 0.295 s (rk4's stage t + h/2 of the step from 0.29 s); both engines
    stop there with the same message and keep the same rows before (0 to 0.29 s)."""
    d, sweep = load_text(tmp_path, MULTIPORT_ERROR), Batch(size=2, values={"ctl.slope": [10.0, 4.0]})
    errors = {}
    for engine in ("python", "native"):
        with pytest.raises(BlockRuntimeError) as info:
            compile(d, sweep, engine=engine, fuse=False).run()
        errors[engine] = info.value
    a, b = errors["python"], errors["native"]
    assert not isinstance(b, NonFiniteError)
    assert (str(a), a.block, a.time) == (str(b), b.block, b.time)
    assert b.block == "ms" and b.time == pytest.approx(0.295, abs=1e-12)
    assert "the control (batch member 0) truncates to 4, which picks none of the data inputs" in str(b)
    assert_same_results(a.result, b.result)
    np.testing.assert_allclose(b.result.time, np.arange(30) * 0.01, rtol=0, atol=1e-12)
    # the rows kept: in range until then, as the clipping switch gives them
    clip = compile(load_text(tmp_path, MULTIPORT_ERROR.replace("out_of_range: error", "out_of_range: clip")),
                   sweep, engine="python", fuse=False).run()
    n = len(a.result.time)
    np.testing.assert_array_equal(a.result["rec.y"], clip["rec.y"][:n])


CONSTANT_CONTROL = """\
name: picks_const
time: {stop: 0.05, step: 0.01}
blocks:
  ctl: {type: source.constant, value: CONTROL}
  a:   {type: source.constant, value: 1.0}
  ms:  {type: logic.multiport_switch, n: 3, indexing: INDEXING, out_of_range: error}
  rec: {type: sink.recorder}
connect:
  - ctl.out -> ms.control
  - a.out -> [ms.in1, ms.in2, ms.in3]
  - ms.out -> rec.y
"""


@needs_cc
@pytest.mark.parametrize("indexing, control, shown", [
    ("one-based", "3.99", None),                 # in range: picks in3 (zero-based below: 3 is out)
    ("zero-based", "3.99", "truncates to 3"),
    ("one-based", "-3.7", "truncates to -3"),
    ("one-based", "0.999", "truncates to 0"),
    ("one-based", "1e12", "truncates to 536870912 or more"),
])
def test_multiport_switch_error_names_the_truncated_control_alike_in_both_engines(tmp_path, indexing, control,
                                                                                   shown):
    """Both engines name the control by its truncated whole number (what the C compares;
    never the control's own value, which the C does not report) and the range it misses."""
    text = CONSTANT_CONTROL.replace("CONTROL", control).replace("INDEXING", indexing)
    first = 1 if indexing == "one-based" else 0
    truncated = math.trunc(float(control))
    if first <= truncated <= first + 2:
        for engine in ("python", "native"):
            assert compile(load_text(tmp_path, text), engine=engine).run()["rec.y"][-1] == 1.0
        return
    messages = {}
    for engine in ("python", "native"):
        with pytest.raises(BlockRuntimeError) as info:
            compile(load_text(tmp_path, text), engine=engine).run()
        messages[engine] = str(info.value)
    assert messages["python"] == messages["native"] == (
        f"block 'ms', t = 0 s: the control {shown}, which picks none of the data inputs "
        f"({indexing}: {first} to {first + 2} for in1 to in3), and out_of_range is 'error'")


# ----------------------------------------------------------------------------- relational
A = [1.0, 2.0, 3.0, np.nan, 0.0]
B = [2.0, 2.0, 2.0, 1.0, -0.0]
RELATION_TABLE = {       # a OP b for the pairs above, by hand (NaN: only != holds; 0 == -0)
    "==": [0, 1, 0, 0, 1], "!=": [1, 0, 1, 1, 0], "<": [1, 0, 0, 0, 0],
    "<=": [1, 1, 0, 0, 1], ">": [0, 0, 1, 0, 0], ">=": [0, 1, 1, 0, 1],
    "~=": [1, 0, 1, 1, 0], "ge": [0, 1, 1, 0, 1],
}


@pytest.mark.parametrize("op", RELATION_TABLE)
def test_relational_truth_table(op):
    blk = make_block("logic.relational", {"operator": op}, {"in1": 5, "in2": 5})
    assert run(blk, [A], [B]).tolist() == [RELATION_TABLE[op]]


def test_relational_broadcasts_a_width_one_input():
    blk = make_block("logic.relational", {"operator": ">"}, {"in1": 3, "in2": 1})
    assert run(blk, [[0.0, 1.0, 2.0]], [[1.0]]).tolist() == [[0.0, 0.0, 1.0]]


# ----------------------------------------------------------------------------- logical
P, Q = [0.0, 0.0, 1.0, 1.0], [0.0, -2.0, 0.0, np.nan]       # false/true pairs: FF FT TF TT
LOGIC_TABLE = {"AND": [0, 0, 0, 1], "OR": [0, 1, 1, 1], "NAND": [1, 1, 1, 0],
               "NOR": [1, 0, 0, 0], "XOR": [0, 1, 1, 0], "and": [0, 0, 0, 1]}


@pytest.mark.parametrize("op", LOGIC_TABLE)
def test_logical_truth_table(op):
    blk = make_block("logic.logical", {"operator": op}, {"in1": 4, "in2": 4})
    assert run(blk, [P], [Q]).tolist() == [LOGIC_TABLE[op]]


def test_logical_xor_of_three_is_odd_parity_and_not():
    blk = make_block("logic.logical", {"operator": "XOR", "n": 3}, {"in1": 8, "in2": 8, "in3": 8})
    bits = [[(k >> j) & 1 for k in range(8)] for j in range(3)]
    assert run(blk, *[[b] for b in bits]).tolist() == [[float(sum(c) % 2) for c in zip(*bits)]]
    blk = make_block("logic.logical", {"operator": "NOT", "n": 1}, {"in1": 3})
    assert blk.out_widths == {"out": 3}
    assert run(blk, [[0.0, 3.0, np.nan]]).tolist() == [[1.0, 0.0, 0.0]]


@pytest.mark.parametrize("op, expected", [("AND", [0, 1]), ("OR", [1, 1]), ("NAND", [1, 0]),
                                          ("NOR", [0, 0]), ("XOR", [0, 1])])
def test_logical_of_one_input_works_on_its_elements(op, expected):
    blk = make_block("logic.logical", {"operator": op, "n": 1}, {"in1": 3})
    assert blk.out_widths == {"out": 1}
    # member 1: (1, 0, 1) -> two true; member 2: (1, 1, 1) -> three true
    assert run(blk, [[1.0, 0.0, 5.0], [1.0, 1.0, -1.0]]).ravel().tolist() == expected


# ----------------------------------------------------------------------------- min, max
def test_minmax_over_inputs_and_over_elements():
    u = [[3.0, -1.0, 2.0]], [[0.0, 4.0, 2.0]], [[1.0]]
    blk = make_block("math.minmax", {"function": "max", "n": 3}, {"in1": 3, "in2": 3, "in3": 1})
    assert run(blk, *u).tolist() == [[max(a, b, 1.0) for a, b in zip(u[0][0], u[1][0])]]
    blk = make_block("math.minmax", {"function": "min", "n": 1}, {"in1": 4})
    assert blk.out_widths == {"out": 1}
    assert run(blk, [[3.0, -1.0, 2.0, 0.5], [1.0, 1.5, 0.0, 7.0]]).tolist() == [[-1.0], [0.0]]


def test_minmax_propagates_nan_like_numpy():
    blk = make_block("math.minmax", {"function": "min"}, {"in1": 2, "in2": 2})
    y = run(blk, [[np.nan, 1.0]], [[0.0, np.nan]])
    assert np.isnan(y).all()


# ----------------------------------------------------------------------------- one input
X = [-2.5, -1.0, -0.3, 0.0, 0.2, 0.5, 1.0, 2.0, 3.75]


def test_abs_and_sign():
    assert run(make_block("math.abs", {}, {"in": 9}), [X]).tolist() == [[abs(v) for v in X]]
    assert run(make_block("math.sign", {}, {"in": 9}), [X]).tolist() == [[(v > 0) - (v < 0) for v in X]]
    assert np.isnan(run(make_block("math.sign"), [[np.nan]])).all()


def test_sqrt_and_its_negative_input_is_nan():
    y = run(make_block("math.sqrt", {}, {"in": 4}), [[0.0, 0.25, 2.0, -1.0]])
    assert y[0, :3].tolist() == [0.0, 0.5, math.sqrt(2.0)] and np.isnan(y[0, 3])


EXPECTED = {   # Python's math module, one value at a time
    "exp": math.exp, "log": math.log, "log10": math.log10, "log2": math.log2,
    "pow10": lambda v: 10.0 ** v, "square": lambda v: v * v, "reciprocal": lambda v: 1.0 / v,
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
    "atan": math.atan, "sinh": math.sinh, "cosh": math.cosh, "tanh": math.tanh,
    "asinh": math.asinh, "acosh": math.acosh, "atanh": math.atanh,
}
DOMAIN = {"acosh": [1.0, 1.5, 3.0, 10.0], "log": [0.1, 1.0, 2.5, 40.0], "log10": [0.1, 1.0, 2.5, 40.0],
          "log2": [0.1, 1.0, 2.5, 40.0], "asin": [-0.9, 0.0, 0.3, 1.0], "acos": [-0.9, 0.0, 0.3, 1.0],
          "atanh": [-0.9, 0.0, 0.3, 0.7], "reciprocal": [-4.0, 0.5, 3.0, 7.0]}


@pytest.mark.parametrize("function", sorted(EXPECTED))
def test_math_function(function):
    values = DOMAIN.get(function, [-1.3, 0.0, 0.4, 2.0])
    y = run(make_block("math.function", {"function": function}, {"in": 4}), [values])
    np.testing.assert_allclose(y[0], [EXPECTED[function](v) for v in values], rtol=1e-14, atol=1e-15)


def test_math_function_aliases_and_domain():
    assert run(make_block("math.function", {"function": "arctan"}), [[1.0]]).item() == pytest.approx(math.pi / 4)
    assert np.isnan(run(make_block("math.function", {"function": "log"}), [[-1.0]])).all()
    assert run(make_block("math.function", {"function": "reciprocal"}), [[0.0]]).item() == math.inf


ROUND_CASES = [2.5, -2.5, 0.5, -0.5, 1.5, 0.49999999999999994, -0.3, 2.4, -2.6, 7.0, 4503599627370497.0]
ROUND_TABLE = {   # by hand: round halves away from zero, unlike numpy's (2.5 -> 2)
    "round": [3, -3, 1, -1, 2, 0, 0, 2, -3, 7, 4503599627370497.0],
    "floor": [2, -3, 0, -1, 1, 0, -1, 2, -3, 7, 4503599627370497.0],
    "ceil": [3, -2, 1, 0, 2, 1, 0, 3, -2, 7, 4503599627370497.0],
    "fix": [2, -2, 0, 0, 1, 0, 0, 2, -2, 7, 4503599627370497.0],
}


@pytest.mark.parametrize("function", ROUND_TABLE)
def test_rounding(function):
    y = run(make_block("math.rounding", {"function": function}, {"in": len(ROUND_CASES)}), [ROUND_CASES])
    assert y.tolist() == [ROUND_TABLE[function]]


def test_round_is_not_numpys_half_to_even():
    y = run(make_block("math.rounding", {"function": "round"}, {"in": 2}), [[2.5, 0.5]])
    assert y.tolist() == [[3.0, 1.0]] and np.round([2.5, 0.5]).tolist() == [2.0, 0.0]


# ----------------------------------------------------------------------------- saturate_int
def saturate(dtype, rounding, values):
    blk = make_block("math.saturate_int", {"dtype": dtype, "rounding": rounding}, {"in": len(values)})
    return run(blk, [values])[0]


@pytest.mark.parametrize("dtype", ["int8", "uint8", "int16", "uint16", "int32", "uint32"])
def test_saturate_int_in_range_is_numpys_conversion(dtype):
    info = np.iinfo(dtype)
    rng = np.random.default_rng(3)
    # inside the range after rounding: numpy's cast truncates toward zero
    v = np.concatenate([rng.uniform(info.min + 0.0, info.max + 0.0, 40), [info.min, info.max, 0.0, 0.75]])
    if info.min < 0:
        v = np.concatenate([v, [-0.75, -1.5, info.min + 0.5]])
    y = saturate(dtype, "zero", v.tolist())
    np.testing.assert_array_equal(y, v.astype(dtype).astype(float))
    np.testing.assert_array_equal(saturate(dtype, "floor", v.tolist()),
                                  np.floor(v).clip(info.min).astype(dtype).astype(float))
    np.testing.assert_array_equal(saturate(dtype, "ceil", v.tolist()),
                                  np.ceil(v).clip(None, info.max).astype(dtype).astype(float))


@pytest.mark.parametrize("dtype, rounding, values, expected", [
    # by hand: the type's range from Simulink's tables, rounding then clipping
    ("int8", "zero", [300.7, -300.2, 127.9, -128.9, 126.5], [127, -128, 127, -128, 126]),
    ("int8", "floor", [127.9, -128.1, -127.5], [127, -128, -128]),
    ("int8", "ceil", [126.1, -128.9, 127.0001], [127, -128, 127]),
    ("uint8", "zero", [-4.0, -0.9, 255.99, 256.0, 1e300], [0, 0, 255, 255, 255]),
    ("uint8", "nearest", [254.5, 2.5, 0.4999999999999999, -0.5, -2.5], [255, 3, 0, 0, 0]),
    ("int16", "nearest", [2.5, -2.5, 3.5, -0.5, 32767.4, -32768.6], [3, -3, 4, -1, 32767, -32768]),
    ("uint16", "ceil", [65534.2, 65535.5, -0.5], [65535, 65535, 0]),
    ("int32", "zero", [3e9, -3e9, float("inf"), float("-inf")], [2147483647, -2147483648, 2147483647, -2147483648]),
    ("uint32", "floor", [4294967295.7, 5e9, -1e-9], [4294967295, 4294967295, 0]),
    ("int8", "nearest", [float("nan")], [0]),      # NaN gives 0, as Simulink's conversion
    ("uint32", "floor", [float("nan")], [0]),
])
def test_saturate_int_clips_out_of_range_by_hand(dtype, rounding, values, expected):
    assert saturate(dtype, rounding, values).tolist() == [float(e) for e in expected]


def test_saturate_int_gives_no_negative_zero_and_needs_a_type():
    y = saturate("int8", "zero", [-0.3, -0.0])
    assert y.tolist() == [0.0, 0.0] and not np.signbit(y).any()
    with pytest.raises(DiagramError, match="dtype"):
        make_block("math.saturate_int")
    with pytest.raises(DiagramError, match="int8, uint8, int16, uint16, int32, uint32"):
        make_block("math.saturate_int", {"dtype": "int64"})
    with pytest.raises(DiagramError, match="floor, ceil, nearest, zero"):
        make_block("math.saturate_int", {"dtype": "int8", "rounding": "round"})
    blk = make_block("math.saturate_int", {"dtype": "int8"})
    assert type(blk).summary() and blk.kind == "static" and all(p.doc for p in blk.params)
    assert blk.p.rounding == "zero"


@needs_cc
def test_saturate_int_native_equals_python(tmp_path):
    kinds = [(d, r) for d in ("int8", "uint8", "int32") for r in ("zero", "floor", "ceil", "nearest")]
    text = ("name: sat\ntime: {stop: 0.5, step: 1e-3, solver: rk4}\nblocks:\n"
            "  s: {type: source.sine, amplitude: [300.0, 3.0], frequency: [20.0, 9.0], bias: [10.0, -0.5]}\n"
            + "".join(f"  q{k}: {{type: math.saturate_int, dtype: {d}, rounding: {r}}}\n" for k, (d, r) in enumerate(kinds))
            + "  rec: {type: sink.recorder}\nconnect:\n  - s.out -> rec.s\n"
            + "".join(f"  - s.out -> q{k}.in\n  - q{k}.out -> rec.q{k}\n" for k in range(len(kinds))))
    py, nat = run_both_engines(load_text(tmp_path, text), fuse=False)
    assert nat.meta["engine"] == "native"
    assert_same_results(py, nat, tol=0.0, finite=True)
    s = py["rec.s"]
    assert s.max() > 255 and s.min() < -128            # both ends saturated
    np.testing.assert_array_equal(py["rec.q0"], np.clip(np.trunc(s), -128, 127) + 0.0)


# ----------------------------------------------------------------------------- both engines
def _every_operator_diagram() -> str:
    """Every operator, function and criterion of the module on one pair of signals."""
    blocks = {"s": "{type: source.sine, amplitude: [1.2, 0.7], frequency: [7.0, 3.0], bias: [0.2, -0.4]}",
              "r": "{type: source.ramp, slope: [3.0, -2.0], initial: [-0.5, 0.6]}",
              "pos": "{type: source.sine, amplitude: 0.4, frequency: 5.0, bias: 0.5}",
              "pl": "{type: source.pulse, amplitude: [1.0, -2.0], period: 0.13, duty: 0.4}",
              "big": "{type: source.sine, amplitude: 0.4, frequency: 5.0, bias: 1.5}"}
    connect = []
    for k, fn in enumerate(EXPECTED):
        blocks[f"f{k}"] = f"{{type: math.function, function: {fn}}}"
        connect.append(f"  - {'big' if fn == 'acosh' else 'pos'}.out -> f{k}.in\n  - f{k}.out -> rec.f_{fn}")
    for k, fn in enumerate(ROUND_TABLE):
        blocks[f"q{k}"] = f"{{type: math.rounding, function: {fn}}}"
        connect.append(f"  - s.out -> q{k}.in\n  - q{k}.out -> rec.q_{fn}")
    for k, op in enumerate(["==", "!=", "<", "<=", ">", ">="]):
        blocks[f"c{k}"] = f'{{type: logic.relational, operator: "{op}"}}'
        connect.append(f"  - s.out -> c{k}.in1\n  - r.out -> c{k}.in2\n  - c{k}.out -> rec.c{k}")
    for k, op in enumerate(["AND", "OR", "NAND", "NOR", "XOR"]):
        blocks[f"l{k}"] = f"{{type: logic.logical, operator: {op}}}"
        blocks[f"e{k}"] = f"{{type: logic.logical, operator: {op}, n: 1}}"
        connect.append(f"  - c2.out -> [l{k}.in1, e{k}.in1]\n  - pl.out -> l{k}.in2\n"
                       f"  - l{k}.out -> rec.l{k}\n  - e{k}.out -> rec.e{k}")
    for k, crit in enumerate(["u2 >= threshold", "u2 > threshold", "u2 != 0"]):
        blocks[f"w{k}"] = f'{{type: logic.switch, criterion: "{crit}", threshold: [0.1, -0.2]}}'
        connect.append(f"  - s.out -> w{k}.in1\n  - q3.out -> w{k}.in2\n  - r.out -> w{k}.in3\n  - w{k}.out -> rec.w{k}")
    blocks.update({"ms": "{type: logic.multiport_switch, n: 3, indexing: zero-based}",
                   "ctl": "{type: source.ramp, slope: 10.0, initial: -0.5}",
                   "mn": "{type: math.minmax, function: min, n: 1}", "mx": "{type: math.minmax, function: max}",
                   "ab": "{type: math.abs}", "sg": "{type: math.sign}", "sq": "{type: math.sqrt}",
                   "inv": "{type: logic.logical, operator: NOT, n: 1}"})
    connect += ["  - ctl.out -> ms.control\n  - s.out -> [ms.in1, mn.in1, mx.in1, ab.in, sg.in]\n"
                "  - r.out -> [ms.in2, mx.in2]\n  - pos.out -> [ms.in3, sq.in]\n  - c0.out -> inv.in1",
                *(f"  - {b}.out -> rec.{b}" for b in ("ms", "mn", "mx", "ab", "sg", "sq", "inv", "s", "r", "ctl", "pos"))]
    text = "name: every\ntime: {stop: 0.4, step: 1e-3, solver: rk4}\nblocks:\n"
    text += "".join(f"  {name}: {spec}\n" for name, spec in blocks.items()) + "  rec: {type: sink.recorder}\n"
    return text + "connect:\n" + "\n".join(connect) + "\n"


@needs_cc
def test_native_equals_python_on_every_operator(tmp_path):
    py, nat = run_both_engines(load_text(tmp_path, _every_operator_diagram()), fuse=False)
    assert nat.meta["engine"] == "native"
    assert_same_results(py, nat, tol=1e-12, finite=True)
    # the signals did switch: each logical result takes both values
    for k in range(5):
        assert set(np.unique(py[f"rec.l{k}"])) == {0.0, 1.0}
    # the multiport switch passed s, then r, then pos as its (zero-based) control rose
    c, s, r = py["rec.ctl"][:, None], py["rec.s"], py["rec.r"]
    picked = np.where(c < 1.0, s, np.where(c < 2.0, r, np.nan))
    upto = c[:, 0] < 2.0
    np.testing.assert_array_equal(py["rec.ms"][upto], picked[upto])
    assert upto.any() and (~upto).any() and (c[:, 0] < 1.0).any()
    np.testing.assert_array_equal(py["rec.sq"], np.sqrt(py["rec.pos"]))
    np.testing.assert_array_equal(py["rec.mn"], s.min(axis=1))


@needs_cc
@pytest.mark.parametrize("engine", ["python", "native"])
def test_sqrt_of_a_negative_input_stops_the_run_naming_block_and_time(tmp_path, engine):
    text = ("name: neg\ntime: {stop: 1.0, step: 0.01}\nblocks:\n"
            "  r: {type: source.ramp, slope: -1.0, initial: 0.5}\n  root: {type: math.sqrt}\n"
            "  rec: {type: sink.recorder}\nconnect:\n  - r.out -> root.in\n  - root.out -> rec.y\n")
    with pytest.raises(NonFiniteError) as info:
        simwire.simulate(load_text(tmp_path, text), engine=engine)
    assert info.value.block == "root" and 0.5 < info.value.time <= 0.52
    assert "root" in str(info.value)


# ----------------------------------------------------------------------------- the example
def thermostat_by_hand(stop=3.0, h=1e-3, tau=0.5, power=40.0, every=50):
    """diagrams/examples/logic.yaml as a plain RK4 loop: the thermostat looks every
    ``every`` steps and the heater keeps that decision until the next look."""
    def setpoint(t):
        return 22.0 if t >= 1.0 - 1e-12 * max(1.0, t) else 20.0

    n = round(stop / h)
    T, Ts, heat = 15.0, [], []
    for k in range(n + 1):
        if k % every == 0:
            heater = power if setpoint(k * h) - T > 0.0 else 0.0
        Ts.append(T)
        heat.append(heater)
        if k == n:
            break
        T = rk4_step(lambda _t, T: (5.0 - T) / tau + heater, k * h, T, h)  # the held decision
    return np.array(Ts), np.array(heat)


def test_logic_example_against_a_hand_written_loop():
    result = simwire.simulate(DIAGRAMS / "examples" / "logic.yaml")
    T, heater = thermostat_by_hand()
    np.testing.assert_allclose(result["rec.T"], T, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(result["rec.heater"], heater)
    np.testing.assert_array_equal(result["rec.cold"], (T < 18.0).astype(float))
    # it does cycle about the setpoint: the heater switches off and on after warming up
    late = result.time > 2.0
    assert set(np.unique(heater[late])) == {0.0, 40.0} and 20.0 < T[late].min() < T[late].max() < 22.5


@needs_cc
def test_logic_example_runs_natively_alike():
    from simwire.diagram import load_diagram
    py, nat = run_both_engines(load_diagram(DIAGRAMS / "examples" / "logic.yaml"))
    assert_same_results(py, nat, tol=1e-12)
