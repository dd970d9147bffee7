"""Members in lanes (issue 11, item 5): blocks whose arithmetic the compiler vectorizes
across the members of a batch (``NativeCode.lanes``), the vectorizable sin/cos of the
compiled symbolic functions, and results equal to the one-member loop bit for bit."""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy as sp
from conftest import relative_difference

from simwire.blocks import _compiled
from simwire.blocks._planar_model import PAPER_P, _functions, fast, two_link_model
from simwire.cbuild import build_cached, find_compiler
from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram
from simwire.errors import SimwireError

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler (apt install gcc)")
_PTR = ctypes.c_void_p

_TRIG_TEST_C = _compiled.TRIG_C + """
SIMWIRE_CLONES
void lanes(int n, const double *x, double *s, double *c) {
#pragma omp simd
  for (int i = 0; i < n; ++i) { s[i] = simwire_sin(x[i]); c[i] = simwire_cos(x[i]); }
}
void one(double x, double *s, double *c) { *s = simwire_sin(x); *c = simwire_cos(x); }
"""


@pytest.fixture(scope="module")
def trig():
    lib = ctypes.CDLL(str(build_cached(_TRIG_TEST_C, prefix="trig")))
    lib.lanes.argtypes = [ctypes.c_int, _PTR, _PTR, _PTR]
    lib.one.argtypes = [ctypes.c_double, _PTR, _PTR]

    def lanes(x):
        x = np.ascontiguousarray(x, dtype=float)
        s, c = np.empty_like(x), np.empty_like(x)
        lib.lanes(len(x), x.ctypes.data, s.ctypes.data, c.ctypes.data)
        return s, c

    def one(x):
        s, c = ctypes.c_double(), ctypes.c_double()
        lib.one(float(x), ctypes.byref(s), ctypes.byref(c))
        return s.value, c.value
    return lanes, one


def _ulps(value, exact):
    """|value - exact| in units of the last place of the exact value (mpmath, 120 bits)."""
    exact_f = float(exact)
    if exact_f == 0.0:
        return abs(value) / 5e-324
    return float(abs(mpmath.mpf(value) - exact) / np.spacing(abs(exact_f)))


def test_trig_is_within_one_ulp_of_the_exact_value(trig):
    lanes, _one = trig
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-7, 7, 600), rng.uniform(-1.5e6, 1.5e6, 300), rng.normal(0, 1e-4, 100),
                        np.arange(-200, 200) * (np.pi / 4),  # the reduction's hardest: near multiples of pi/4
                        [0.0, 1e-300, 5e-324, np.pi / 2, np.pi, 1e5 * np.pi]])
    s, c = lanes(x)
    mpmath.mp.prec = 120
    worst = 0.0
    for xi, si, ci in zip(x, s, c):
        m = mpmath.mpf(float(xi))
        worst = max(worst, _ulps(si, mpmath.sin(m)), _ulps(ci, mpmath.cos(m)))
    assert worst <= 1.0, worst
    # most arguments give libm's own value (both are nearly correctly rounded)
    assert np.mean(s == np.sin(x)) > 0.9 and np.mean(c == np.cos(x)) > 0.9


def test_trig_signs_and_special_values(trig):
    lanes, _one = trig
    s, c = lanes([0.0, -0.0, np.inf, -np.inf, np.nan, -1.0])
    assert s[0] == 0.0 and c[0] == 1.0 and np.signbit(s[1]) and c[1] == 1.0
    assert np.all(np.isnan(s[2:5])) and np.all(np.isnan(c[2:5]))
    assert s[5] == -np.sin(1.0) or abs(s[5] + np.sin(1.0)) <= np.spacing(np.sin(1.0))


def test_vectorized_trig_equals_the_scalar_one_bit_for_bit(trig):
    lanes, one = trig
    x = np.random.default_rng(3).uniform(-50, 50, 1001)  # odd: a remainder after the vector loop
    s, c = lanes(x)
    pairs = np.array([one(v) for v in x])
    assert np.array_equal(s, pairs[:, 0]) and np.array_equal(c, pairs[:, 1])


def test_printer_writes_the_vectorizable_forms():
    x, y = sp.symbols("x y", real=True)
    printer = _compiled._LanePrinter()
    assert printer.doprint(x**3) == "(x*x*x)"
    assert printer.doprint(x**-2) == "(1.0/(x*x))"
    assert printer.doprint((x + y)**2) == "((x + y)*(x + y))"
    assert "pow" in printer.doprint(x**9) and "pow" in printer.doprint(x**y)
    assert printer.doprint(sp.sin(x) + sp.cos(y)) == "simwire_sin(x) + simwire_cos(y)"


def _lane_library(funcs):
    """The planar functions compiled here, row and lane forms, from ``c_function``."""
    source = "#include <math.h>\n" + _compiled.TRIG_C + "\n".join(
        _compiled.c_function(name, *funcs[name]) for name in funcs)
    lib = ctypes.CDLL(str(build_cached(source, prefix="lanetest")))
    for name in funcs:
        for fn in (getattr(lib, name), getattr(lib, name + "_lanes")):
            fn.argtypes, fn.restype = [ctypes.c_int, _PTR, _PTR], None
    return lib


@pytest.mark.parametrize("name", ["stage_r", "stage_a", "plant", "kinematics"])
def test_lane_form_equals_the_row_form_and_sympy(name):
    funcs = _functions(two_link_model())
    args, exprs = funcs[name]
    lib = _lane_library({name: funcs[name]})
    rng = np.random.default_rng(1)
    n = 37  # not a multiple of any vector width
    rows = rng.uniform(0.3, 1.7, (n, len(args)))
    rows[:, :2] = rng.uniform(-4, 4, (n, 2))  # joint angles: every quadrant
    out = np.empty((n, len(exprs)))
    getattr(lib, name)(n, rows.ctypes.data, out.ctypes.data)
    soa_in = np.ascontiguousarray(rows.T)
    soa_out = np.empty((len(exprs), n))
    getattr(lib, name + "_lanes")(n, soa_in.ctypes.data, soa_out.ctypes.data)
    assert np.array_equal(out, soa_out.T)
    # an independent evaluation: sympy's numpy lambdas (libm sin/cos, pow)
    ref = sp.lambdify(args, exprs, "numpy")(*rows.T)
    ref = np.stack([np.broadcast_to(np.asarray(v, float), (n,)) for v in ref], axis=1)
    scale = np.maximum(np.abs(ref), 1.0)
    assert np.max(np.abs(out - ref) / scale) < 1e-11


def test_planar_cache_keys_on_the_c_generator_too(tmp_path, monkeypatch):
    """The compiled library's sizes file changes with the C printer's source (a change to
    the printer must not load functions printed before it)."""
    from simwire.blocks import _planar_model
    model = two_link_model()
    before = _planar_model._sizes_file(model).name
    edited = tmp_path / "_compiled.py"
    edited.write_text(Path(_compiled.__file__).read_text() + "\n# a changed printer\n")
    monkeypatch.setattr(_compiled, "__file__", str(edited))
    assert _planar_model._sizes_file(model).name != before


def _bldc(stop=0.05, h=1e-4):
    return load_diagram(find_diagram("bldc_adaptive"), overrides={"time.stop": stop, "time.step": h})


def _plants(n, seed=0):
    rng = np.random.default_rng(seed)
    return [list(np.array(PAPER_P) * rng.normal(1, 0.2, 5)) for _ in range(n)]


def test_members_in_lanes_equal_each_member_alone_and_the_python_master():
    d = _bldc()
    plants = _plants(21)  # a tile of 16 and a partial one
    model = compile(d, batch=Batch(size=21, values={"plant.p": plants}), engine="native")
    res = model.run(record_every=5)
    assert res.meta["engine"] == "native"
    for b in (0, 15, 16, 20):
        alone = compile(d, batch=Batch(size=1, values={"plant.p": [plants[b]]}), engine="native").run(record_every=5)
        for name in ("rec.e", "rec.Va", "rec.q", "rec.x", "rec.h_hat"):
            assert np.array_equal(res.signal(name)[:, b], alone.signal(name)[:, 0]), (b, name)
    # the Python master: the same compiled regressors, its own glue (numpy's sums)
    py = compile(d, batch=Batch(size=3, values={"plant.p": plants[:3]}), engine="python").run(record_every=5)
    for name in ("rec.e", "rec.Va", "rec.q", "rec.x", "rec.h_hat"):
        assert relative_difference(res.signal(name)[:, :3], py.signal(name)) < 1e-12, name
    # the end point (the arm's kinematics alone) is the forward kinematics of q
    q, x = res.signal("rec.q")[:, 0], res.signal("rec.x")[:, 0]
    ref = 0.127 * np.stack([np.cos(q[:, 0]) + np.cos(q.sum(1)), np.sin(q[:, 0]) + np.sin(q.sum(1))], axis=1)
    assert np.max(np.abs(x - ref)) < 1e-15


def test_the_batch_loop_calls_the_lane_forms():
    model = compile(_bldc(stop=0.001), batch=Batch(size=4, values={"plant.p": _plants(4)}), engine="native")
    text = model.native_emitter().loop_source()
    # once per tile of members: the arm's outputs and derivatives and the controller's
    # outputs with its derivatives, at each of RK4's four stages
    calls = re.findall(r"b(\d+)_lanes\(nl, ", text)
    assert len(set(calls)) == 2 and len(calls) == 3 * 4
    assert "_lanes(m, ar, orr)" in text and "_plant_lanes(m, a, o)" in text and "_kinematics_lanes(m, a, " in text
    # an exported member's step (one member) has no tile: the bodies call the lane forms with n = 1
    member = model.native_emitter().member_source()
    assert "_lanes(nl, " not in member and re.search(r"_adaptive_\w+\(1, X, U, PP, Y, DX\)", member)


def test_a_member_that_fails_stops_the_run_as_on_the_python_master():
    d = _bldc(stop=0.01)
    plants = _plants(18)
    plants[17] = [0.0] * 5  # a singular inertia: the arm's acceleration is not finite
    errors = {}
    for engine in ("python", "native"):
        model = compile(d, batch=Batch(size=18, values={"plant.p": plants}), engine=engine)
        with pytest.raises(SimwireError) as info:
            model.run()
        errors[engine] = info.value
    assert type(errors["native"]) is type(errors["python"])
    assert str(errors["native"]) == str(errors["python"])
