"""Expression blocks (simwire.blocks.expression): math.expr and continuous.expr.

Expected values are computed here with numpy written out by hand (the formula of each
expression), an analytic solution (the damped oscillator) and scipy's solve_ivp at tight
tolerances (the shipped pendulum example); errors are checked for the block, the
expression and the column they name.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from conftest import REPO, load_text, simwire_cli, write_text_diagram
from simwire.compiler import Batch, compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError
from simwire.expr import parse_signal
from simwire.testing import batched, make_block, out

EXAMPLE = REPO / "diagrams" / "examples" / "expr.yaml"
X = np.array([[0.3, -1.2, 2.0]])
V = np.array([[0.7]])


def fcn(outputs, inputs=("x", "v"), params=None, widths=None, **extra):
    spec = {"inputs": list(inputs), "outputs": outputs, **extra}
    if params is not None:
        spec["params"] = params
    return make_block("math.expr", spec, widths or {"x": 3, "v": 1}, name="f")


def problem(excinfo) -> str:
    return "\n".join(str(p) for p in excinfo.value.problems)


# ----------------------------------------------------------------------------- math.expr values
def test_outputs_follow_the_hand_formulas():
    blk = fcn({"y": "k*sin(x) + v**2", "z": "[x, -v]", "w": "atan2(x[0], v) + sum(x*g)/max(abs(x))",
               "s": "x[1:] - x[:2]", "m": "min(x, 0.5*v) + max(x, v, 1) - tanh(x)*exp(-t)"},
              params={"k": 2.0, "g": [1.0, 10.0, 100.0]})
    y, z, w, s, m = out(blk, 0.4, None, [X, V])
    x, v = X[0], V[0, 0]
    np.testing.assert_allclose(y, [2.0 * np.sin(x) + v * v], rtol=1e-15)
    assert z.tolist() == [[0.3, -1.2, 2.0, -0.7]]
    np.testing.assert_allclose(w, [[math.atan2(0.3, 0.7) + (0.3 - 12.0 + 200.0) / 2.0]], rtol=1e-15)
    np.testing.assert_allclose(s, [[-1.2 - 0.3, 2.0 + 1.2]], rtol=1e-15)
    expected = [min(xi, 0.35) + max(xi, 0.7, 1.0) - math.tanh(xi) * math.exp(-0.4) for xi in x]
    np.testing.assert_allclose(m, [expected], rtol=1e-14)
    assert blk.out_widths == {"y": 3, "z": 4, "w": 1, "s": 2, "m": 3}


def test_functions_of_time_alone_and_a_single_expression():
    blk = make_block("math.expr", {"outputs": "deg(90)*cos(2*t) + pow(2, 3) + hypot(3, 4) + sign(-t)"})
    assert blk.output_names() == ["out"] and blk.input_names() == []
    (y,) = out(blk, 0.25, None, [])
    assert y.shape == (1, 1) and y[0, 0] == pytest.approx(math.pi / 2 * math.cos(0.5) + 8 + 5 - 1, rel=1e-15)


def test_a_width_one_input_array_on_a_wide_port_is_broadcast_first():
    blk = fcn({"y": "x[2] + v"})
    (y,) = out(blk, 0.0, None, [[[1.5]], V])  # the master may hand a width-1 array for a 3-wide port
    assert y.tolist() == [[1.5 + 0.7]]


def test_batched_parameters_give_each_member_its_value():
    blk = fcn({"y": "k*x + g"}, params={"k": 1.0, "g": [0.0, 0.0, 0.0]})
    batched(blk, k=[1.0, 2.0, -3.0], g=[[1, 2, 3], [0, 0, 0], [-1, 5, 0.5]])
    (y,) = out(blk, 0.0, None, [X, V])
    assert y.shape == (3, 3)
    for member, (k, g) in enumerate(zip([1.0, 2.0, -3.0], [[1, 2, 3], [0, 0, 0], [-1, 5, 0.5]])):
        np.testing.assert_allclose(y[member], k * X[0] + np.array(g), rtol=1e-15)


def test_a_sweep_through_the_compiler_and_a_set_override(tmp_path):
    text = """\
name: sweep
time: {stop: 0.01, step: 0.01, solver: euler}
blocks:
  c:   {type: source.constant, value: 2.0}
  f:   {type: math.expr, inputs: [x], params: {k: 3.0}, outputs: {y: "k*x"}}
  rec: {type: sink.recorder}
connect:
  - c.out -> f.x
  - f.y -> rec.y
"""
    d = load_text(tmp_path, text)
    result = compile_model(d, batch=Batch(size=3, values={"f.k": [1.0, 2.0, 5.0]})).run()
    assert result["rec.y"][0].tolist() == [2.0, 4.0, 10.0]
    d = load_diagram(tmp_path / "d.yaml", overrides={"f.k": 0.25})
    assert compile_model(d).run()["rec.y"][0] == 0.5


# ----------------------------------------------------------------------------- feedthrough
def test_each_output_feeds_through_the_inputs_it_names():
    blk = fcn({"y": "2*x", "z": "v + t", "c": "k"}, params={"k": 1.0})
    assert blk.feeds() == {"y": {"x"}, "z": {"v"}, "c": set()}


LOOP = """\
name: loop
time: {stop: 0.01, step: 0.01, solver: euler}
blocks:
  s:   {type: source.constant, value: 1.0}
  f:   {type: math.expr, inputs: [a, b], outputs: {y: "%s", z: "a"}}
  rec: {type: sink.recorder}
connect:
  - s.out -> f.a
  - f.y -> [f.b, rec.y]
"""


def test_an_algebraic_loop_is_reported_only_where_the_expression_reads_the_input(tmp_path):
    with pytest.raises(DiagramError) as info:
        compile_model(load_text(tmp_path, LOOP % "a + 0.5*b"))
    assert "algebraic loop" in problem(info)
    result = compile_model(load_text(tmp_path, LOOP % "2*a")).run()   # y does not read b: no loop
    assert result["rec.y"][-1] == 2.0


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize("text,column,says", [
    ("k*sin(x", 6, "syntax error ('(' was never closed)"),
    ("x + w", 5, "unknown name 'w'"),
    ("k*sinn(x)", 3, "unknown function 'sinn'; did you mean sin, sinh, sign?"),
    ("sin(x, v)", 1, "sin() takes 1 argument, got 2"),
    ("x[1.5]", 3, "an index must be a whole number"),
    ("2 + (x is v)", 6, "operator 'is' is not allowed (in 'x is v')"),
    ("v + (x in v)", 6, "operator 'in' is not allowed"),
    ("1 + where(x > 0, v)", 5, "where() takes 3 arguments, got 2"),
    ("x + (True if v else 0)", 6, "'True' is not a number"),
    ("x > v if x else w", 17, "unknown name 'w'"),
])
def test_errors_name_the_block_the_output_the_expression_and_the_column(text, column, says):
    with pytest.raises(DiagramError) as info:
        fcn({"y": text}, params={"k": 1.0})
    message = problem(info)
    assert f"block 'f': output y: '{text}' at column {column}: " in message
    assert says in message


def test_an_unknown_name_lists_the_known_ones():
    with pytest.raises(DiagramError) as info:
        fcn({"y": "x + kk"}, params={"k": 1.0})
    assert "did you mean k?" in problem(info)
    assert "(known names: e, inf, k, pi, t, v, x)" in problem(info)


@pytest.mark.parametrize("text,says", [
    ("__import__('os')", "unknown function '__import__'"),
    ("x.__class__", "attribute access ('x.name') not allowed"),
    ("().__class__.__bases__", "attribute access ('x.name') not allowed"),
    ("(lambda: 1)()", "lambda not allowed"),
    ("open('/etc/passwd')", "unknown function 'open'"),
    ("[i for i in x]", "comprehensions not allowed"),
    ("'text'", "strings are not allowed"),
    ("eval('1')", "unknown function 'eval'"),
])
def test_anything_outside_the_grammar_is_refused(text, says):
    with pytest.raises(DiagramError) as info:
        fcn({"y": text})
    assert says in problem(info)


def test_width_mismatch_and_index_out_of_range_are_located():
    with pytest.raises(DiagramError) as info:
        fcn({"y": "1 + x*w"}, inputs=("x", "w"), widths={"x": 3, "w": 2})
    assert "output y: '1 + x*w' at column 5: values of widths 3 and 2 cannot be combined" in problem(info)
    with pytest.raises(DiagramError) as info:
        fcn({"y": "v + x[3]"})
    assert "output y: 'v + x[3]' at column 5: index 3 is out of range for a value of width 3" in problem(info)


def test_unknown_keys_and_bad_names_are_refused():
    with pytest.raises(DiagramError) as info:
        fcn({"y": "x"}, gain=2.0)
    assert "unknown parameter 'gain' for math.expr; known: inputs, outputs, params" in problem(info)
    with pytest.raises(DiagramError) as info:
        fcn({"y": "x"}, inputs=("x", "t"))
    assert "input name 't' is reserved" in problem(info)
    with pytest.raises(DiagramError) as info:
        fcn({"y": "x"}, params={"x": 1.0})
    assert "name 'x' is both input and parameter" in problem(info)
    with pytest.raises(DiagramError) as info:
        fcn({"y": "x"}, params={"k": "2*"})
    assert "parameter 'k'" in problem(info)
    for name, says in (("2k", "must be a letter"), ("pi", "is reserved"), ("outputs", "is not allowed")):
        with pytest.raises(DiagramError) as info:
            fcn({"y": "x"}, params={name: 1.0})
        assert f"parameter name '{name}' {says}" in problem(info)
    with pytest.raises(DiagramError) as info:
        make_block("math.expr", {"inputs": ["x"]})
    assert "missing required parameter 'outputs'" in problem(info)


def test_parse_signal_gives_a_tree_with_columns():
    node = parse_signal("k*sin(x[0])", {"k", "x"})
    assert (node.op, node.args[1].op, node.args[1].value, node.args[1].column) == ("mul", "call", "sin", 3)
    assert node.args[1].args[0].op == "index" and node.args[1].args[0].value == 0
    assert node.names() == {"k", "x"}


# ----------------------------------------------------------------------------- comparisons and logic
# NaN, infinities, signed zeros and equal values, lane by lane against a second vector
A = np.array([[-1.0, 0.0, -0.0, 2.0, np.nan, np.inf, -np.inf, 0.5, np.nan, 3.0]])
B = np.array([[0.0, 0.0, 0.0, np.nan, 1.0, np.inf, 0.0, 0.5, np.nan, -3.0]])


def logic(outputs, params=None):
    return fcn(outputs, inputs=("a", "b"), params=params, widths={"a": 10, "b": 10})


def test_comparisons_give_one_or_zero_elementwise_as_numpy():
    ops = {"lt": ("<", np.less), "le": ("<=", np.less_equal), "gt": (">", np.greater),
           "ge": (">=", np.greater_equal), "eq": ("==", np.equal), "ne": ("!=", np.not_equal)}
    blk = logic({key: f"a {sym} b" for key, (sym, _f) in ops.items()} | {"s": "a > 0.5", "r": "1 <= b"})
    got = dict(zip(blk.output_names(), out(blk, 0.0, None, [A, B])))
    with np.errstate(invalid="ignore"):
        for key, (_sym, f) in ops.items():
            assert got[key].tolist() == f(A, B).astype(float).tolist(), key
        assert got["s"].tolist() == (A > 0.5).astype(float).tolist()
        assert got["r"].tolist() == (1.0 <= B).astype(float).tolist()
    # IEEE, written out: a NaN lane is false for every comparison but !=; -0.0 == 0.0; inf == inf
    assert [got[k][0, 4] for k in ops] == [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert [got[k][0, 8] for k in ops] == [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert got["eq"][0, [1, 2, 5, 7]].tolist() == [1.0, 1.0, 1.0, 1.0]
    assert got["lt"][0, 6] == 1.0 and got["ge"][0, 6] == 0.0
    assert blk.out_widths == {**{k: 10 for k in ops}, "s": 10, "r": 10}


def test_a_chained_comparison_is_the_and_of_its_pairs():
    blk = logic({"y": "-1 < a <= b", "z": "0 == a == b != 1"})
    y, z = out(blk, 0.0, None, [A, B])
    with np.errstate(invalid="ignore"):
        assert y.tolist() == ((-1 < A) & (A <= B)).astype(float).tolist()
        assert z.tolist() == ((A == 0) & (A == B) & (B != 1)).astype(float).tolist()
    assert y.tolist() == [[0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0]]
    node = parse_signal("-1 < a <= b", {"a", "b"})
    assert (node.op, node.args[0].op, node.args[1].op) == ("and", "lt", "le")
    assert (node.args[1].text, node.args[1].column) == ("a <= b", 6)


def test_and_or_not_are_elementwise_on_nonzero_values_giving_one_or_zero():
    blk = logic({"y": "a and b", "z": "a or b", "w": "not a", "v": "a and b or not b", "c": "2 and 3"})
    y, z, w, v, c = out(blk, 0.0, None, [A, B])
    ta, tb = A != 0, B != 0            # NaN is nonzero: true
    assert y.tolist() == (ta & tb).astype(float).tolist()
    assert z.tolist() == (ta | tb).astype(float).tolist()
    assert w.tolist() == (~ta).astype(float).tolist()
    assert v.tolist() == ((ta & tb) | ~tb).astype(float).tolist()
    assert c.tolist() == [[1.0]]       # not Python's 3
    assert y[0, [3, 4, 8]].tolist() == [1.0, 1.0, 1.0] and w[0, [1, 2, 4]].tolist() == [1.0, 1.0, 0.0]


def test_where_and_if_else_select_elementwise_and_the_branch_not_taken_does_not_matter():
    blk = logic({"y": "where(a > b, a, b)", "z": "a if a > b else b", "s": "where(b, 1/b, -1)",
                 "q": "sqrt(a) if a >= 0 else log(a)", "k": "where(a, k, [10, 20, 30, 40, 50, 60, 70, 80, 90, 99])"},
                params={"k": 7.0})
    with np.errstate(all="ignore"):    # as the master runs blocks: NaN is reported, not warned
        y, z, s, q, k = out(blk, 0.0, None, [A, B])
        expected = np.where(A > B, A, B)
        np.testing.assert_array_equal(y, expected)
        np.testing.assert_array_equal(z, expected)
        np.testing.assert_array_equal(s, np.where(B != 0, 1 / B, -1.0))
        np.testing.assert_array_equal(q, np.where(A >= 0, np.sqrt(A), np.log(A)))
    # 1/0 = inf and sqrt(-1) = NaN in the lanes not taken
    assert s[0, :3].tolist() == [-1.0, -1.0, -1.0] and np.isfinite(q[0, 0]) is np.False_
    assert q[0, 1:4].tolist() == [0.0, 0.0, math.sqrt(2.0)]
    assert k.tolist() == [[7.0, 20.0, 30.0, 7.0, 7.0, 7.0, 7.0, 7.0, 7.0, 7.0]]   # NaN selects a
    assert parse_signal("a if a > b else b", {"a", "b"}).value == "where"


def test_a_saturation_written_with_where_equals_np_clip():
    blk = fcn({"y": "where(x > hi, hi, where(x < lo, lo, x))"}, inputs=("x",), widths={"x": 7},
              params={"lo": -0.5, "hi": [1.0, 1.0, 1.0, 2.0, 2.0, 0.0, 0.25]})
    x = np.array([[-3.0, -0.5, 0.2, 1.5, 2.5, np.inf, -np.inf]])
    (y,) = out(blk, 0.0, None, [x])
    np.testing.assert_array_equal(y, np.clip(x, -0.5, [1.0, 1.0, 1.0, 2.0, 2.0, 0.0, 0.25]))
    assert blk.feeds() == {"y": {"x"}} and blk.out_widths == {"y": 7}


def test_widths_broadcast_through_comparisons_and_where():
    blk = fcn({"y": "where(v > 0, x, -1)", "z": "x[0] < v", "w": "not [x, v]"})
    assert blk.out_widths == {"y": 3, "z": 1, "w": 4}
    assert blk.feeds() == {"y": {"x", "v"}, "z": {"x", "v"}, "w": {"x", "v"}}
    with pytest.raises(DiagramError) as info:
        fcn({"y": "where(x > 0, x[:2], v)"})
    assert ("output y: 'where(x > 0, x[:2], v)' at column 1: values of widths 3 and 2 and 1 cannot be "
            "combined") in problem(info)
    with pytest.raises(DiagramError) as info:
        fcn({"y": "v + (x == x[1:])"})
    assert "output y: 'v + (x == x[1:])' at column 6: values of widths 3 and 2 cannot be combined" in problem(info)


def test_parameter_expressions_still_refuse_comparisons_and_conditionals():
    from simwire.errors import ExpressionError
    from simwire.expr import evaluate
    for text, says in (("1 < 2", "comparisons not allowed"), ("1 if 1 else 2", "conditional expressions"),
                       ("not 1", "operator 'not' is not allowed"), ("1 and 2", "'and' / 'or' not allowed"),
                       ("where(1, 2, 3)", "unknown function 'where'")):
        with pytest.raises(ExpressionError) as info:
            evaluate(text)
        assert says in str(info.value), text
    with pytest.raises(DiagramError) as info:     # nor in a block parameter's value
        fcn({"y": "k*x"}, params={"k": "1 if 1 else 2"})
    assert "parameter 'k'" in problem(info) and "conditional expressions" in problem(info)


BANG = """\
name: bang
time: {stop: 3.0, step: 0.01, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: [2.0, 0.3], frequency: [3.0, 5.0], phase: [0.1, 0.2]}
  sat: {type: math.expr, inputs: [u], params: {lo: -0.5, hi: 1.0},
        outputs: {y: "where(u > hi, hi, where(u < lo, lo, u))", inside: "(u > 0) and not (u > hi)",
                  nan: "[sqrt(u) > -1, sqrt(u) != 0, not sqrt(u), where(sqrt(u), 1, 2),
                         sqrt(u) == sqrt(u), sqrt(u) or 0]"}}
  b:   {type: continuous.expr, params: {p0: 1.0, a: 1.0}, states: {p: p0, v: 0.0},
        derivatives: {p: v, v: "where(p + 0.5*v > 0, -a, a)"}, outputs: {p: p, v: v, f: "-a if p + 0.5*v > 0 else a"}}
  rec: {type: sink.recorder}
connect:
  - s.out -> sat.u
  - sat.y -> rec.sat
  - sat.inside -> rec.inside
  - sat.nan -> rec.nan
  - b.p -> rec.p
  - b.v -> rec.v
  - b.f -> rec.f
"""


def bang_bang(p0, a, h=0.01, n=300):
    """p' = v, v' = -a sign-switched on p + v/2, by RK4 written out (simwire.solvers' order)."""
    def f(p, v):
        return v, (-a if p + 0.5 * v > 0 else a)
    half, sixth = 0.5 * h, h / 6.0
    p, v, ps, vs = p0, 0.0, [p0], [0.0]
    for _ in range(n):
        k1 = f(p, v)
        k2 = f(p + half * k1[0], v + half * k1[1])
        k3 = f(p + half * k2[0], v + half * k2[1])
        k4 = f(p + h * k3[0], v + h * k3[1])
        p = p + sixth * ((k1[0] + 2.0 * (k2[0] + k3[0])) + k4[0])
        v = v + sixth * ((k1[1] + 2.0 * (k2[1] + k3[1])) + k4[1])
        ps.append(p)
        vs.append(v)
    return np.array(ps), np.array(vs)


@pytest.mark.parametrize("engine", ["python", "native"])
def test_a_bang_bang_ode_and_a_saturation_on_both_engines(tmp_path, engine):
    from simwire.cbuild import find_compiler
    if engine == "native" and find_compiler() is None:
        pytest.skip("no C compiler")
    from conftest import max_rel, run_both_engines
    d = load_text(tmp_path, BANG)
    batch = Batch(size=2, values={"b.p0": [1.0, -0.7], "b.a": [1.0, 2.5]})
    py, nat = run_both_engines(d, batch=batch)
    assert nat.meta["engine"] == "native"
    assert max_rel(py, nat) <= 1e-12
    r = py if engine == "python" else nat
    for member, (p0, a) in enumerate([(1.0, 1.0), (-0.7, 2.5)]):
        p, v = bang_bang(p0, a)
        np.testing.assert_allclose(r.signal("rec.p")[:, member, 0], p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.signal("rec.v")[:, member, 0], v, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(r.signal("rec.f")[:, member, 0], np.where(p + 0.5 * v > 0, -a, a))
    assert 0.05 < np.mean(r.signal("rec.f")[:, 0, 0] > 0) < 0.95         # it did switch
    # the sine (rad/s), written out here (its phases keep it off the switching points 0 and hi)
    u = np.sin(np.array([3.0, 5.0]) * r.time[:, None] + [0.1, 0.2]) * [2.0, 0.3]
    np.testing.assert_allclose(r.signal("rec.sat")[:, 0, :], np.clip(u, -0.5, 1.0), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(r.signal("rec.inside")[:, 0, :], ((u > 0) & (u <= 1.0)).astype(float))
    # a NaN made inside the expression (sqrt(u), u < 0): false but for !=, nonzero for not/where/or
    with np.errstate(invalid="ignore"):
        root = np.sqrt(u)
        expected = np.c_[root > -1, root != 0, root == 0, np.where(root != 0, 1.0, 2.0), root == root,
                         (root != 0) | False].astype(float)
    nan = r.signal("rec.nan")[:, 0, :]
    np.testing.assert_array_equal(nan, expected)
    negative = u[:, 0] < 0             # lane 0 of each of the six is NaN there: written out
    assert negative.any()
    assert (nan[negative][:, 0::2] == [0.0, 1.0, 0.0, 1.0, 0.0, 1.0]).all()


# ----------------------------------------------------------------------------- continuous.expr
OSC = """\
name: osc
time: {{stop: 2.0, step: {h}, solver: rk4}}
blocks:
  b:   {{type: continuous.expr, params: {{k: 25.0, c: 0.8}}, states: {{x: 1.0, v: 0.0}},
        derivatives: {{x: v, v: "-k*x - c*v"}}, outputs: {{y: x, e: "0.5*k*x**2 + 0.5*v**2"}}}}
  rec: {{type: sink.recorder}}
connect:
  - b.y -> rec.y
  - b.e -> rec.e
"""


def oscillator(t, k=25.0, c=0.8):
    """x(t) of x'' + c x' + k x = 0, x(0) = 1, x'(0) = 0 (underdamped)."""
    wd = math.sqrt(k - c * c / 4)
    return np.exp(-c * t / 2) * (np.cos(wd * t) + c / (2 * wd) * np.sin(wd * t))


def test_a_damped_oscillator_matches_the_analytic_solution_with_rk4_convergence(tmp_path):
    errors = []
    for h in (0.02, 0.01, 0.005):
        r = compile_model(load_text(tmp_path, OSC.format(h=h))).run()
        errors.append(float(np.max(np.abs(r["rec.y"] - oscillator(r.time)))))
    assert errors[-1] < 1e-6
    for coarse, fine in zip(errors, errors[1:]):
        assert 12 < coarse / fine < 20        # fourth order: 16 per halving
    # the energy decays (damping) from 0.5*k
    assert r["rec.e"][0] == 12.5 and r["rec.e"][-1] < 0.3 * 12.5


def test_vector_states_inputs_and_batched_initial_values():
    blk = make_block("continuous.expr", {
        "inputs": ["u"], "params": {"w": 2.0, "q0": [1.0, 0.0]},
        "states": {"q": "q0", "s": 0.0}, "derivatives": {"q": "w*[-q[1], q[0]] + u", "s": "sum(q*q)"},
        "outputs": {"r": "hypot(q[0], q[1])", "n": "u*s"}}, {"u": 1})
    assert blk.state_widths == {"q": 2, "s": 1} and blk.out_widths == {"r": 1, "n": 1}
    assert blk.feeds() == {"r": set(), "n": {"u"}}
    x = np.array([[0.6, 0.8, 3.0]])
    dx = blk.derivatives(0.0, x, [np.array([[0.5]])], blk.p)
    np.testing.assert_allclose(dx, [[2.0 * -0.8 + 0.5, 2.0 * 0.6 + 0.5, 0.36 + 0.64]], rtol=1e-15)
    r, n = blk.outputs(0.0, x, [np.array([[0.5]])], blk.p)
    assert r.tolist() == [[1.0]] and n.tolist() == [[1.5]]
    batched(blk, q0=[[1.0, 0.0], [0.0, 2.0], [3.0, 4.0]])
    assert blk.initial_state(blk.p, 3).tolist() == [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [3.0, 4.0, 0.0]]


def test_the_states_are_the_default_outputs():
    blk = make_block("continuous.expr", {"states": {"x": 1.0, "v": [0.0, 2.0]},
                                         "derivatives": {"x": "-x", "v": 0}})
    assert blk.output_names() == ["x", "v"] and blk.out_widths == {"x": 1, "v": 2}
    assert blk.derivatives(0.0, np.array([[2.0, 1.0, 1.0]]), [], blk.p).tolist() == [[-2.0, 0.0, 0.0]]


@pytest.mark.parametrize("spec,says", [
    ({"states": {"x": 0.0}, "derivatives": {"y": "1"}}, "derivatives must give each state once: missing x; not states: y"),
    ({"states": {"x": 0.0}, "derivatives": {"x": "x +"}}, "derivative of x: 'x +' at column 4: syntax error (the expression ends too early)"),
    ({"states": {"x": [0.0, 1.0]}, "derivatives": {"x": "[x, x]"}}, "derivative of x: '[x, x]' is 4 wide, but state x is 2 wide"),
    ({"states": {"x": "u"}, "inputs": ["u"], "derivatives": {"x": "u"}}, "state x (initial value): 'u' at column 1: unknown name 'u'"),
    ({"states": {"sin": 0.0}, "derivatives": {"sin": "1"}}, "state name 'sin' is reserved"),
])
def test_ode_errors(spec, says):
    with pytest.raises(DiagramError) as info:
        make_block("continuous.expr", spec, name="f")
    assert says in problem(info) and "block 'f'" in problem(info)


# ----------------------------------------------------------------------------- the example
def pendulum_reference(t_eval):
    """The example's closed loop, written out here and integrated by solve_ivp."""
    from scipy.integrate import solve_ivp
    m, l, g, b = 1.0, 0.5, 9.81, 0.05
    kp, kd, ref, tau_max = 12.0, 2.0, math.radians(60), 6.0
    mgl, J = m * g * l, m * l * l

    def torque(theta, omega):
        return mgl * math.sin(theta) + tau_max * math.tanh((kp * (ref - theta) - kd * omega) / tau_max)

    def rhs(t, s):
        theta, omega = s
        return [omega, (torque(theta, omega) - b * omega - mgl * math.sin(theta)) / J]

    sol = solve_ivp(rhs, (0.0, t_eval[-1]), [0.1, 0.0], t_eval=t_eval, rtol=1e-12, atol=1e-12, method="DOP853")
    return sol.y[0], sol.y[1], np.array([torque(a, w) for a, w in zip(sol.y[0], sol.y[1])])


@pytest.mark.parametrize("engine", ["python", "native"])
def test_the_shipped_example_matches_solve_ivp(engine):
    from simwire.cbuild import find_compiler
    if engine == "native" and find_compiler() is None:
        pytest.skip("no C compiler")
    r = compile_model(load_diagram(EXAMPLE), engine=engine).run()
    assert r.meta["engine"] == engine
    theta, omega, torque = pendulum_reference(r.time)
    assert np.max(np.abs(r["rec.theta"] - theta)) < 1e-8
    assert np.max(np.abs(r["rec.omega"] - omega)) < 1e-7
    assert np.max(np.abs(r["rec.torque"] - torque)) < 1e-6
    assert abs(math.degrees(r["rec.theta"][-1]) - 60.0) < 1e-3     # it settles at the reference
    assert np.max(np.abs(r["rec.torque"] - 0.0)) > 5.0              # the limit was reached


def test_the_example_is_a_block_diagram_of_the_two_types():
    blocks = yaml.safe_load(EXAMPLE.read_text())["blocks"]
    assert {b["type"] for b in blocks.values()} == {"math.expr", "continuous.expr", "sink.recorder"}


# ----------------------------------------------------------------------------- docs
def test_simwire_blocks_documents_math_expr():
    proc = simwire_cli("blocks", "math.expr")
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "Fcn block" in text and "kind: static" in text
    for line in ("inputs (any, default ())  names of the inputs",
                 "outputs (any, default required)  output name -> expression",
                 "params (any, default None)  name -> value of the expressions' constants"):
        assert line in text
    assert "atan2" in text and "never ``eval``" in text


def test_a_diagram_file_error_points_at_the_block_line(tmp_path):
    path = write_text_diagram(tmp_path, """\
        name: bad
        time: {stop: 0.01, step: 0.01}
        blocks:
          c: {type: source.constant, value: 1.0}
          f: {type: math.expr, inputs: [x], outputs: {y: "k*sin(x"}}
          rec: {type: sink.recorder}
        connect:
          - c.out -> f.x
          - f.y -> rec.y
        """)
    with pytest.raises(DiagramError) as info:
        compile_model(load_diagram(path))
    assert f"{path}:5: block 'f': output y: 'k*sin(x' at column 6: syntax error" in problem(info)


# ----------------------------------------------------------------------------- every function in C
EVERY = """\
name: every
time: {stop: 0.2, step: 1e-3, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: [0.9, 0.5, 0.7], frequency: [6.0, 11.0, 4.0], phase: [0.1, 0.2, 0.3]}
  f:   {type: math.expr, inputs: [x], params: {k: 1.5},
        outputs: {a: "[sin(x), cos(x), tan(x), asin(x), acos(x), atan(x), sinh(x), cosh(x), tanh(x)]",
                  b: "[exp(x), log(2 + x), log10(2 + x), sqrt(1 + x), abs(x), sign(x), floor(4*x), ceil(4*x)]",
                  c: "[deg(x), rad2deg(x), atan2(x, k), hypot(x, k), pow(2 + x, k), (1 + x)**-k, x/k]",
                  d: "[min(x, 0.1, -x), max(x, 0.2), min(x), max(x), sum(x), x[::-1], x[-2:], -x[1]]"}}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> f.x
  - f.a -> rec.a
  - f.b -> rec.b
  - f.c -> rec.c
  - f.d -> [rec.d, i.in]
  - i.out -> rec.i
"""


def test_every_function_and_indexing_in_c_equals_numpy(tmp_path):
    from simwire.cbuild import find_compiler
    if find_compiler() is None:
        pytest.skip("no C compiler")
    from conftest import max_rel, run_both_engines
    d = load_text(tmp_path, EVERY)
    py, nat = run_both_engines(d, batch=Batch(size=2, values={"f.k": [1.5, 0.5]}))
    assert nat.meta["engine"] == "native"
    assert max_rel(py, nat) <= 1e-12
    # spot checks against numpy written out here
    x = py.signal("rec.d")[:, 0, 9:12][:, ::-1]       # x[::-1] reversed back: the sine itself
    np.testing.assert_allclose(py.signal("rec.a")[:, 0, 0:3], np.sin(x), rtol=1e-15)
    np.testing.assert_allclose(py.signal("rec.b")[:, 0, 15:18], np.sign(x), rtol=0)
    np.testing.assert_allclose(py.signal("rec.c")[:, 1, 18:21], x / 0.5, rtol=1e-15)
    np.testing.assert_allclose(py.signal("rec.d")[:, 0, 8], x.sum(axis=1), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(py.signal("rec.d")[:, 0, 6], x.min(axis=1), rtol=0)
    np.testing.assert_allclose(py.signal("rec.d")[:, 0, 12:15], np.c_[x[:, 1:], -x[:, 1]], rtol=0)


# ----------------------------------------------------------------------------- as an FMU
def test_the_example_ode_exports_as_a_c_fmu_that_fmpy_runs(tmp_path):
    """The pendulum of diagrams/examples/expr.yaml as a C FMU, driven by FMPy with a
    constant torque, against scipy's solution of the same ODE (its diagram parameters
    reach the FMU as numbers)."""
    from scipy.integrate import solve_ivp

    from simwire.cbuild import find_compiler
    if find_compiler() is None:
        pytest.skip("no C compiler (apt-get install gcc)")
    fmpy = pytest.importorskip("fmpy")
    fmu = tmp_path / "pend.fmu"
    proc = simwire_cli("export-fmu", REPO / "diagrams" / "examples" / "expr.yaml", "--block", "pend",
                       "--backend", "c", "-o", fmu)
    assert proc.returncode == 0, proc.stderr
    torque = 0.5
    signal = np.array([(0.0, torque), (1.0, torque)], dtype=[("time", float), ("torque", float)])
    r = fmpy.simulate_fmu(str(fmu), stop_time=1.0, output_interval=1e-3, input=signal)
    m, l, g, b = 1.0, 0.5, 9.81, 0.05
    J, mgl = m * l * l, m * g * l
    ref = solve_ivp(lambda t, s: [s[1], (torque - b * s[1] - mgl * math.sin(s[0])) / J],
                    (0.0, 1.0), [0.1, 0.0], rtol=1e-12, atol=1e-12, t_eval=r["time"])
    np.testing.assert_allclose(r["theta"], ref.y[0], atol=1e-9)
    np.testing.assert_allclose(r["omega"], ref.y[1], atol=1e-8)
