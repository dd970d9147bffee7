"""simwire.blocks.delays (issue 15 item 5) against independent references.

References: python-control (``c2d`` of ``K/s`` with the euler, backward_diff and tustin
methods and ``forced_response``; ``tf`` of ``s/(tau s + 1)``), closed forms (the
filtered derivative of a sine, ``sin(t - d)``, the method-of-steps solution of
``x' = -x(t - d)``) and fixed-step loops written here (recurrences, the dead-time
example's RK4 loop).
"""

import math

import control
import numpy as np
import pytest

from simwire.analysis.linearize import linearize_block
from simwire.cbuild import find_compiler
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError
from simwire.testing import make_block

from conftest import DIAGRAMS, diagram_problems, load_text, one, rk4_step, run_both_engines, write_text_diagram

native = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
METHODS = {"forward_euler": "euler", "backward_euler": "backward_diff", "trapezoidal": "tustin"}


def drive(blk, rows):
    """Outputs of a discrete block for one list of input rows per sample hit."""
    x = np.atleast_2d(np.asarray(blk.initial_state(blk.p, 1), dtype=float))
    ys = []
    for k, u in enumerate(rows):
        u = [np.atleast_2d(np.asarray(v, dtype=float)) for v in u]
        ys.append(np.asarray(blk.outputs(k, x, u, blk.p)[0], dtype=float)[0].copy())
        x = blk.update(k, x, u, blk.p)
    return np.array(ys)


def run(text, tmp_path, engine="python", **kw):
    return compile_model(load_text(tmp_path, text), engine=engine, **kw).run()


# ----------------------------------------------------------------------------- discrete integrator
@pytest.mark.parametrize("method", list(METHODS))
def test_discrete_integrator_is_c2d_of_k_over_s(method):
    T, K, n = 0.1, 2.5, 40
    u = np.sin(0.7 * np.arange(n)) + 0.3
    blk = make_block("linear.discrete_integrator", {"sample_time": T, "method": method, "gain": K})
    y = drive(blk, [[[v], [0.0]] for v in u])[:, 0]
    G = control.c2d(control.tf([K], [1.0, 0.0]), T, method=METHODS[method])
    expected = control.forced_response(G, T=np.arange(n) * T, U=u).outputs
    np.testing.assert_allclose(y, expected, atol=1e-12)


@pytest.mark.parametrize("method", list(METHODS))
def test_discrete_integrator_recurrence_with_vector_gain_and_x0(method):
    c = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}[method]
    T, K, x0 = 0.05, np.array([1.0, -2.0]), np.array([0.3, -0.1])
    u = np.column_stack([np.cos(np.arange(30)), np.linspace(-1, 1, 30)])
    blk = make_block("linear.discrete_integrator", {"sample_time": T, "method": method,
                                                     "gain": K.tolist(), "x0": x0.tolist()}, in_widths={"in": 2})
    y = drive(blk, [[row, [0.0]] for row in u])
    x, expected = x0.copy(), []
    for row in u:
        expected.append(x + c * K * T * row)
        x = x + K * T * row
    np.testing.assert_allclose(y, expected, atol=1e-12)


def test_discrete_integrator_limits_clamp_state_and_leave_at_once():
    T = 0.1
    u = [1.0] * 10 + [-1.0] * 8
    blk = make_block("linear.discrete_integrator", {"sample_time": T, "lower": -0.15, "upper": 0.35})
    y = drive(blk, [[[v], [0.0]] for v in u])[:, 0]
    # forward Euler: 0, 0.1, 0.2, 0.3, then 0.35 held; the first step down leaves at once
    expected = [0.0, 0.1, 0.2, 0.3] + [0.35] * 7 + [0.25, 0.15, 0.05, -0.05] + [-0.15] * 3
    np.testing.assert_allclose(y, expected, atol=1e-12)


def test_discrete_integrator_trapezoidal_limits_clip_the_output_too():
    blk = make_block("linear.discrete_integrator", {"sample_time": 1.0, "method": "trapezoidal", "upper": 1.0})
    y = drive(blk, [[[1.0], [0.0]]] * 4)[:, 0]
    np.testing.assert_allclose(y, [0.5, 1.0, 1.0, 1.0])   # x: 0, 1 (clipped 1.0), 1, 1


@pytest.mark.parametrize("mode", ["rising", "level"])
def test_discrete_integrator_reset(mode):
    T, x0 = 0.1, 0.5
    r = [0, 0, 0, 1, 1, 1, 0, 0, 1, 0, 0, 0]
    blk = make_block("linear.discrete_integrator", {"sample_time": T, "x0": x0, "external_reset": mode,
                                                     "method": "backward_euler"})
    y = drive(blk, [[[1.0], [v]] for v in r])[:, 0]
    # a reset restarts the integrator at x0: y_k = x0 + T u_k on the hit it fires
    fires = ([k for k in range(len(r)) if r[k] > 0 and (k == 0 or r[k - 1] <= 0)] if mode == "rising"
             else [k for k in range(len(r)) if r[k]])
    x, expected = x0, []
    for k in range(len(r)):
        if k in fires:
            x = x0
        expected.append(x + T)
        x = x + T
    np.testing.assert_allclose(y, expected, atol=1e-12)
    assert fires == {"rising": [3, 8], "level": [3, 4, 5, 8]}[mode]


def test_discrete_integrator_feedthrough_follows_the_method():
    assert make_block("linear.discrete_integrator", {"sample_time": 0.1}).feeds() == {"out": {"reset"}}
    for method in ("backward_euler", "trapezoidal"):
        blk = make_block("linear.discrete_integrator", {"sample_time": 0.1, "method": method})
        assert blk.feeds() == {"out": {"in", "reset"}}


INTEGRATOR_LOOP = """\
name: dint
time: {stop: 0.5, step: 1e-3, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: 2.0, frequency: 5.0, bias: 0.2}
  r:   {type: source.pulse, amplitude: 1.0, period: 0.13, duty: 0.4, delay: 0.0405}
  b:   {type: linear.discrete_integrator, sample_time: 1e-2, method: METHOD, gain: 3.0, x0: 0.1,
        lower: -0.2, upper: 0.25, external_reset: MODE}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - r.out -> [b.reset, rec.r]
  - b.out -> [i.in, rec.y]
  - i.out -> rec.i
"""


@native
@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("mode", ["rising", "level"])
def test_discrete_integrator_in_a_diagram_both_engines(method, mode, tmp_path):
    text = INTEGRATOR_LOOP.replace("METHOD", method).replace("MODE", mode)
    py, nat = run_both_engines(load_text(tmp_path, text))
    for name in ("rec.y", "rec.i"):
        np.testing.assert_allclose(nat[name], py[name], rtol=0, atol=1e-12)
    # the recurrence at the hits (every 10 steps), held in between
    c = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}[method]
    u, r, y = py["rec.u"], py["rec.r"], py["rec.y"]
    x, prev, expected = 0.1, 0.0, []
    for k in range(0, len(u), 10):
        fire = (r[k] > 0 and prev <= 0) if mode == "rising" else r[k] != 0
        x = 0.1 if fire else x
        out = min(max(x + c * 3.0 * 1e-2 * u[k], -0.2), 0.25)
        expected.append(out)
        x = min(max(out + (1 - c) * 3.0 * 1e-2 * u[k], -0.2), 0.25)
        prev = r[k]
    np.testing.assert_allclose(y[::10], expected, atol=1e-12)
    np.testing.assert_array_equal(y[1:10], y[0])
    assert np.ptp(y) > 0.1


# ----------------------------------------------------------------------------- derivative
def filtered_derivative_of_sine(t, w, tau):
    """Output of s/(tau s + 1) for u = sin(w t), filter state 0 at t = 0."""
    q = 1.0 + (w * tau) ** 2
    return (w * np.cos(w * t) + w * w * tau * np.sin(w * t)) / q - w / q * np.exp(-t / tau)


DERIVATIVE = """\
name: der
time: {stop: 1.0, step: STEP, solver: SOLVER}
blocks:
  s:   {type: source.sine, amplitude: 1.0, frequency: FREQ}
  b:   {type: linear.derivative, tau: 0.1}
  rec: {type: sink.recorder}
connect:
  - s.out -> b.in
  - b.out -> rec.y
"""


def _derivative_error(tmp_path, h, solver="rk4"):
    w = 3.0
    text = (DERIVATIVE.replace("STEP", repr(h)).replace("SOLVER", solver)
            .replace("FREQ", repr(w)))
    res = run(text, tmp_path, fuse=False)
    return np.max(np.abs(res["rec.y"] - filtered_derivative_of_sine(res.time, w, 0.1)))


def test_derivative_of_a_sine_is_the_filtered_closed_form(tmp_path):
    assert _derivative_error(tmp_path, 1e-3) < 1e-9


def test_derivative_converges_with_rk4_order_4(tmp_path):
    errors = [_derivative_error(tmp_path, h) for h in (0.04, 0.02, 0.01)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.7), (errors, orders)


def test_derivative_small_tau_tends_to_the_derivative(tmp_path):
    # tau -> 0: the gain error at w is 1 - 1/sqrt(1 + (w tau)^2) (here 2e-6 relative)
    text = DERIVATIVE.replace("STEP", "1e-4").replace("SOLVER", "rk4").replace("FREQ", "1.0")
    text = text.replace("tau: 0.1", "tau: 2e-3, x0: 0.0")
    res = run(text, tmp_path)
    late = res.time > 0.05
    assert np.max(np.abs(res["rec.y"][late] - np.cos(res.time[late]))) < 3e-3


def test_derivative_transfer_function_matches_python_control():
    tau = 0.05
    blk = make_block("linear.derivative", {"tau": tau})
    expected = control.tf([1.0, 0.0], [tau, 1.0])
    found = [linearize_block("linear.derivative", {"tau": tau}), control.ss(*blk.linear_model(blk.p))]
    for sys in found:
        for w in (0.1, 3.0, 20.0, 500.0):
            assert abs(control.evalfr(sys, 1j * w) - control.evalfr(expected, 1j * w)) < 1e-6 * max(1, w)


def test_derivative_in_a_linearized_diagram(tmp_path):
    from simwire.analysis.linearize import linearize
    text = DERIVATIVE.replace("STEP", "1e-3").replace("SOLVER", "rk4").replace("FREQ", "2.0")
    text = text.replace("  rec:", "  lag: {type: linear.tf, num: [4.0], den: [1.0, 4.0]}\n  rec:")
    text = text.replace("  - b.out -> rec.y", "  - b.out -> lag.in\n  - lag.out -> rec.y")
    sys = linearize(load_text(tmp_path, text), inputs=["b.in"], outputs=["lag.out"])
    expected = control.tf([1.0, 0.0], [0.1, 1.0]) * control.tf([4.0], [1.0, 4.0])
    for w in (0.1, 2.0, 30.0, 300.0):
        assert abs(control.evalfr(sys, 1j * w) - control.evalfr(expected, 1j * w)) < 1e-5 * max(1, w)


def test_derivative_batched_tau_gives_batched_linear_model():
    from simwire.block import Params  # noqa: F401 - the compiler's batching, done by hand
    blk = make_block("linear.derivative", {"tau": 0.1}, in_widths={"in": 2})
    blk.set_batched("tau", [[0.1, 0.1], [0.2, 0.2], [0.5, 0.25]])
    A, B, C, D = blk.linear_model(blk.p)
    assert A.shape == (3, 2, 2)
    np.testing.assert_allclose(np.diagonal(D, axis1=1, axis2=2), [[10, 10], [5, 5], [2, 4]])
    np.testing.assert_allclose(A, -B)


def test_derivative_fused_equals_unfused(tmp_path):
    text = DERIVATIVE.replace("STEP", "1e-3").replace("SOLVER", "rk4").replace("FREQ", "2.0")
    text = text.replace("  rec:", "  lag: {type: linear.tf, num: [4.0], den: [1.0, 4.0]}\n  rec:")
    text = text.replace("  - b.out -> rec.y", "  - b.out -> lag.in\n  - lag.out -> rec.y")
    fused = compile_model(load_text(tmp_path, text), fuse=True, engine="python")
    assert fused.fused, "the derivative and the lag should fuse into one linear group"
    a, b = fused.run(), run(text, tmp_path, fuse=False)
    np.testing.assert_allclose(a["rec.y"], b["rec.y"], atol=1e-9)


# ----------------------------------------------------------------------------- transport delay
DELAY = """\
name: delay
time: {stop: STOP, step: STEP, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: 1.5, frequency: 2.0, phase: 0.3}
  b:   {type: linear.transport_delay, delay: DELAY, sample_time: TS, initial: -0.7}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> rec.y
"""


def _delay_text(delay, ts="1e-3", step="1e-3", stop="0.5"):
    return DELAY.replace("DELAY", delay).replace("TS", ts).replace("STEP", step).replace("STOP", stop)


def _delayed_sine(t, d):
    return 1.5 * np.sin(2.0 * (t - d) + 0.3)   # frequency in rad/s


def test_transport_delay_multiple_of_the_step_is_exact(tmp_path):
    res = run(_delay_text("0.05"), tmp_path)
    t, y = res.time, res["rec.y"]
    after = t >= 0.05 - 1e-12
    np.testing.assert_allclose(y[after], _delayed_sine(t[after], 0.05), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(y[~after], -0.7)
    assert after.sum() == len(t) - 50


def test_transport_delay_between_samples_interpolates_to_the_stated_accuracy(tmp_path):
    d, T = 0.0503, 1e-3
    res = run(_delay_text(repr(d)), tmp_path)
    t, y = res.time, res["rec.y"]
    after = t >= d
    err = np.max(np.abs(y[after] - _delayed_sine(t[after], d)))
    bound = T * T / 8 * 1.5 * 2.0 ** 2     # T^2/8 max|u''|
    assert 0.1 * bound < err <= bound
    np.testing.assert_array_equal(y[~after], -0.7)


def test_transport_delay_slower_sample_time_holds_between_hits(tmp_path):
    res = run(_delay_text("0.1", ts="1e-2"), tmp_path)
    t, y = res.time, res["rec.y"]
    hits = np.arange(0, len(t), 10)
    late = hits[t[hits] >= 0.1 - 1e-12]
    np.testing.assert_allclose(y[late], _delayed_sine(t[late], 0.1), atol=1e-14)
    for k in hits[:-1]:
        np.testing.assert_array_equal(y[k:k + 10], y[k])


@native
def test_transport_delay_buffer_of_thousands_in_both_engines(tmp_path):
    # 3 s at 1 ms: a 3001-sample discrete state (beyond native.LOCAL_STATES, which concerns
    # continuous states only), batched delays sizing it from the longest
    from simwire.compiler import Batch
    text = _delay_text("3.0", stop="4.0")
    batch = Batch(size=3, values={"b.delay": [3.0, 1.2345, 0.5]})
    py, nat = run_both_engines(load_text(tmp_path, text), batch=batch)
    model = compile_model(load_text(tmp_path, text), batch=batch, engine="python")
    assert model.blocks["b"].n_states == 3002
    np.testing.assert_allclose(nat["rec.y"], py["rec.y"], rtol=0, atol=1e-12)
    t = py.time
    for j, d in enumerate((3.0, 1.2345, 0.5)):
        after = t >= d - 1e-12
        np.testing.assert_allclose(py["rec.y"][after, j], _delayed_sine(t[after], d), atol=2e-5)
        np.testing.assert_array_equal(py["rec.y"][~after, j], -0.7)


WIDE_DELAY = """\
name: wide_delay
time: {stop: 2.3, step: 1e-3, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: 1.5, frequency: FREQS, phase: 0.3}
  b:   {type: linear.transport_delay, delay: 2.1, sample_time: 1e-3, initial: -0.7}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> rec.y
"""


@native
@pytest.mark.parametrize("batch", [1, 3])
def test_transport_delay_beyond_2_17_values_runs_natively(tmp_path, batch):
    """2.1 s at 1 ms of a 64-wide signal: 2101 x 64 = 134464 buffered values, more than
    2^17 (the native engine's next discrete states are then computed in heap scratch,
    not on the C stack): native equals python to 1e-12, and both the closed form."""
    from simwire import native as native_module
    from simwire.compiler import Batch
    freqs = [1.0 + 0.05 * i for i in range(64)]
    text = WIDE_DELAY.replace("FREQS", repr(freqs))
    sweep = Batch(size=batch, values={"b.initial": [-0.7, 0.1, 2.0][:batch]}) if batch > 1 else None
    model = compile_model(load_text(tmp_path, text), batch=sweep, engine="auto")
    assert model.blocks["b"].n_states - 1 == 2101 * 64 > 2 ** 17
    assert model.engine == "native", model.engine_reason
    assert "simwire_scratch" in model.native_emitter().loop_source()     # on the heap
    nat = model.run()
    py = compile_model(load_text(tmp_path, text), batch=sweep, engine="python").run()
    np.testing.assert_allclose(nat["rec.y"], py["rec.y"], rtol=0, atol=1e-12)
    t = py.time
    after = t >= 2.1 - 1e-12
    y = py["rec.y"].reshape(len(t), batch, 64)
    expected = 1.5 * np.sin(np.outer(t - 2.1, freqs) + 0.3)
    for b in range(batch):
        np.testing.assert_allclose(y[after, b], expected[after], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(y[~after, b], [-0.7, 0.1, 2.0][b])


@native
def test_member_functions_of_a_large_buffer_take_heap_scratch(tmp_path):
    """The one-member C (simwire_advance / simwire_update, the C FMU's step) also keeps a
    large next discrete state off the stack, and compiles."""
    from simwire.cbuild import build_cached
    from simwire.native import HEAP_SCRATCH
    text = WIDE_DELAY.replace("FREQS", repr([1.0 + 0.05 * i for i in range(64)]))
    model = compile_model(load_text(tmp_path, text), engine="native")
    source = model.native_emitter().member_source()
    assert model.blocks["b"].n_states > HEAP_SCRATCH
    assert "static int simwire_advance_xn(" in source and "static int simwire_update_xn(" in source
    assert f"xn[{model.blocks['b'].n_states}]" not in source
    small = compile_model(load_text(tmp_path, _delay_text("0.05")), engine="native")
    assert "simwire_scratch" not in small.native_emitter().member_source()
    assert "simwire_scratch" not in small.native_emitter().loop_source()
    lib = build_cached(source)
    assert lib is not None


def delayed_decay(t, d):
    """Method of steps for x' = -x(t - d), x = 1 for t <= 0."""
    t = np.asarray(t, dtype=float)
    total = np.zeros_like(t)
    for n in range(int(np.max(t) / d) + 2):
        shifted = np.maximum(t - (n - 1) * d, 0.0)
        total += np.where(t >= (n - 1) * d, (-shifted) ** n / math.factorial(n), 0.0)
    return total


LOOP = """\
name: delay_loop
time: {stop: 3.0, step: STEP, solver: SOLVER}
blocks:
  x:   {type: linear.integrator, x0: 1.0}
  d:   {type: linear.transport_delay, delay: 0.5, sample_time: STEP, initial: 1.0}
  g:   {type: math.gain, k: -1.0}
  rec: {type: sink.recorder}
connect:
  - x.out -> [d.in, rec.x]
  - d.out -> g.in
  - g.out -> x.in
"""


@pytest.mark.parametrize("solver", ["rk4", "euler"])
def test_transport_delay_loop_against_the_exact_delayed_solution(solver, tmp_path):
    """The stages see the delayed signal held from the step's start (documented): the
    loop converges to the exact solution with order 1 in h, whatever the solver."""
    errors = []
    for h in (1e-2, 5e-3, 2.5e-3):
        res = run(LOOP.replace("STEP", repr(h)).replace("SOLVER", solver), tmp_path)
        errors.append(np.max(np.abs(res["rec.x"] - delayed_decay(res.time, 0.5))))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 0.9) & (orders < 1.1)), (errors, orders)
    assert errors[-1] < 2e-3
    np.testing.assert_allclose(delayed_decay([0.25, 0.75], 0.5), [0.75, 1 - 0.75 + 0.25 ** 2 / 2])


# ----------------------------------------------------------------------------- variable delay
VARIABLE = """\
name: vdelay
time: {stop: 0.6, step: 1e-3, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: 1.5, frequency: 2.0, phase: 0.3}
  d:   DELAY
  v:   {type: linear.variable_transport_delay, max_delay: MAX, sample_time: 1e-3, initial: -0.7}
  f:   {type: linear.transport_delay, delay: FIXED, sample_time: 1e-3, initial: -0.7}
  rec: {type: sink.recorder}
connect:
  - s.out -> [v.in, f.in, rec.u]
  - d.out -> [v.delay, rec.d]
  - v.out -> rec.v
  - f.out -> rec.f
"""


def _variable(delay_yaml, max_delay="0.1", fixed="0.05"):
    return VARIABLE.replace("DELAY", delay_yaml).replace("MAX", max_delay).replace("FIXED", fixed)


@pytest.mark.parametrize("d", ["0.05", "0.0503", "0.001"])
def test_variable_delay_with_a_constant_input_is_the_transport_delay(d, tmp_path):
    res = run(_variable(f"{{type: source.constant, value: {d}}}", fixed=d), tmp_path)
    np.testing.assert_array_equal(res["rec.v"], res["rec.f"])
    assert np.ptp(res["rec.v"]) > 1


def test_variable_delay_clips_to_zero_and_max_delay(tmp_path):
    # the delay input steps from -1 (clipped to 0: the input itself) to 1 (clipped to 0.05)
    res = run(_variable("{type: source.step, time: 0.3, initial: -1.0, final: 1.0}", max_delay="0.05"), tmp_path)
    t, u, v, f = res.time, res["rec.u"], res["rec.v"], res["rec.f"]
    before = t < 0.3 - 1e-12
    np.testing.assert_array_equal(v[before], u[before])
    np.testing.assert_array_equal(v[~before], f[~before])
    np.testing.assert_allclose(v[~before], _delayed_sine(t[~before], 0.05), atol=1e-14)


def test_variable_delay_follows_a_varying_delay(tmp_path):
    res = run(_variable("{type: source.sine, amplitude: 0.02, frequency: 5.0, bias: 0.03}"), tmp_path)
    t, d, v = res.time, res["rec.d"], res["rec.v"]
    late = t >= 0.05
    bound = 1e-3 ** 2 / 8 * 1.5 * 2.0 ** 2
    assert np.max(np.abs(v[late] - _delayed_sine(t[late], d[late]))) <= bound
    assert np.ptp(d) > 0.015


@native
def test_variable_delay_both_engines(tmp_path):
    text = _variable("{type: source.sine, amplitude: 0.06, frequency: 7.0, bias: 0.04}", max_delay="0.0605")
    py, nat = run_both_engines(load_text(tmp_path, text), run={"states": True})
    for name in py.names:
        np.testing.assert_allclose(nat.signal(name), py.signal(name), rtol=0, atol=1e-12, err_msg=name)
    assert np.min(py["rec.d"]) < 0 and np.max(py["rec.d"]) > 0.0605   # both clips reached


def test_variable_delay_nan_delay_gives_nan():
    blk = make_block("linear.variable_transport_delay", {"max_delay": 0.01, "sample_time": 1e-3})
    x = blk.initial_state(blk.p, 1)
    for k in range(20):
        x = blk.update(k, x, [np.array([[float(k)]]), np.array([[0.0]])], blk.p)
    y = blk.outputs(20, x, [np.array([[20.0]]), np.array([[np.nan, ]])], blk.p)[0]
    assert np.isnan(y).all()
    y = blk.outputs(20, x, [np.array([[20.0]]), np.array([[0.0045]])], blk.p)[0]
    np.testing.assert_allclose(y, 15.5)     # u(t) = t/1e-3 samples: 20 - 4.5
    assert blk.feeds() == {"out": {"in", "delay"}}


STATIC_LOOP = """\
name: echo
time: {stop: 0.2, step: 1e-3, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: 1.0, frequency: 30.0}
  sum: {type: math.sum, signs: "++"}
  g:   {type: math.gain, k: 0.5}
  d:   DELAY
  rec: {type: sink.recorder}
connect:
  - s.out -> [sum.in1, rec.u]
  - sum.out -> [d.in, rec.y]
  - d.out -> g.in
  - g.out -> sum.in2
"""


def test_transport_delay_breaks_an_algebraic_loop(tmp_path):
    # an echo: y_k = u_k + 0.5 y_{k-10}, no state but the delay's
    res = run(STATIC_LOOP.replace("DELAY", "{type: linear.transport_delay, delay: 0.01, sample_time: 1e-3}"),
              tmp_path)
    u, y = res["rec.u"], res["rec.y"]
    expected = []
    for k in range(len(u)):
        expected.append(u[k] + 0.5 * (expected[k - 10] if k >= 10 else 0.0))
    np.testing.assert_allclose(y, expected, atol=1e-14)


def test_variable_delay_has_feedthrough_so_the_echo_is_an_algebraic_loop(tmp_path):
    text = STATIC_LOOP.replace("DELAY", "{type: linear.variable_transport_delay, max_delay: 0.01, sample_time: 1e-3}")
    text = text.replace("  rec:", "  c:   {type: source.constant, value: 0.01}\n  rec:") + "  - c.out -> d.delay\n"
    path = write_text_diagram(tmp_path, text)
    assert "d.in -> d.out" in one(diagram_problems(path), "algebraic loop").message


# ----------------------------------------------------------------------------- the example
def test_dead_time_example_against_a_hand_written_loop():
    path = DIAGRAMS / "examples" / "delays.yaml"
    res = compile_model(load_diagram(path), engine="python").run()
    t, y, u = res.time, res["rec.y"], res["rec.u"]
    K, T, L, kp, ki, h = 2.0, 1.0, 0.5, 0.5, 0.5, 1e-2
    m = round(L / h)

    def r(tt):
        return 1.0 if tt >= 1.0 - 1e-12 else 0.0

    def f(tt, s, v):  # s = (integral, y); v the delayed PI output, held over the step
        return np.array([ki * (r(tt) - s[1]), (K * v - s[1]) / T])

    s, past, ys, us = np.zeros(2), [], [], []
    for k in range(len(t)):
        tk = k * h
        uk = kp * (r(tk) - s[1]) + s[0]
        ys.append(s[1])
        us.append(uk)
        v = past[k - m] if k >= m else 0.0
        past.append(uk)
        s = rk4_step(lambda t_, s_: f(t_, s_, v), tk, s, h)
    np.testing.assert_allclose(y, ys, atol=1e-10)
    np.testing.assert_allclose(u, us, atol=1e-10)
    # analytic facts of the loop: nothing arrives before t = 1 + L, integral action
    assert np.all(y[t <= 1.0 + L + 1e-12] == 0.0) and y[t > 1.0 + L + 0.05].min() > 0
    assert abs(y[-1] - 1.0) < 1e-6
    np.testing.assert_allclose(res["rec.u_delayed"][m:], u[:-m], atol=0)


@native
def test_dead_time_example_both_engines():
    py, nat = run_both_engines(load_diagram(DIAGRAMS / "examples" / "delays.yaml"))
    for name in py.names:
        np.testing.assert_allclose(nat[name], py[name], rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- errors
BAD = """\
name: bad
time: {stop: 0.1, step: 1e-3}
blocks:
  s:  {type: source.sine}
  b:  BLOCK
  end: {type: sink.terminator}
connect:
  - s.out -> b.in
  - b.out -> end.in
"""


@pytest.mark.parametrize("block, words", [
    ("{type: linear.transport_delay, delay: -0.1, sample_time: 1e-3}", ("delay", "non-negative")),
    ("{type: linear.transport_delay, delay: 5e-4, sample_time: 1e-3}", ("delay", "at least one")),
    ("{type: linear.derivative, tau: 0.0}", ("tau", "positive")),
    ("{type: linear.variable_transport_delay, max_delay: -1.0, sample_time: 1e-3}", ("max_delay", "non-negative")),
    ("{type: linear.derivative, tau: [0.1, -1.0]}", ("tau", "positive")),
    ("{type: linear.discrete_integrator, sample_time: 1e-3, lower: 1.0, upper: 0.5}", ("lower", "upper")),
    ("{type: linear.discrete_integrator, sample_time: 0}", ("sample_time", "positive")),
    ("{type: linear.discrete_integrator, sample_time: 1e-3, limit: 2}", ("unknown parameter 'limit'",)),
    ("{type: linear.transport_delay, delay: 0.1, sample_time: 1e-3, max_delay: 2}", ("unknown parameter 'max_delay'",)),
    ("{type: linear.derivative, tau: 0.1, N: 2}", ("unknown parameter 'N'",)),
    ("{type: linear.discrete_integrator, sample_time: 1e-3, method: euler}", ("method", "forward_euler")),
])
def test_compile_errors_name_block_and_parameter(block, words, tmp_path):
    path = write_text_diagram(tmp_path, BAD.replace("BLOCK", block))
    problem = one(diagram_problems(path), *words)
    assert problem.where.block == "b"


def test_batch_member_with_a_too_short_delay_is_refused(tmp_path):
    from simwire.compiler import Batch
    with pytest.raises(DiagramError, match="batch member 1.*delay"):
        compile_model(load_text(tmp_path, _delay_text("0.05")), batch=Batch(size=2, values={"b.delay": [0.05, 1e-4]}))


def test_declared_contract():
    from simwire.block import registry
    for name in ("linear.discrete_integrator", "linear.derivative", "linear.transport_delay",
                 "linear.variable_transport_delay"):
        cls = registry()[name]
        assert cls.__module__ == "simwire.blocks.delays"
        for prm in cls.params:
            assert prm.doc, (name, prm.name)
    delay = {p.name: p for p in registry()["linear.transport_delay"].params}
    assert delay["delay"].unit == "s" and delay["delay"].required and delay["delay"].batchable
    assert {p.name: p.unit for p in registry()["linear.derivative"].params}["tau"] == "s"
