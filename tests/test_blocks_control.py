"""control.* blocks against independent references.

The unsaturated PID is checked against python-control's transfer function
kp + ki/s + kd s/(1 + s/N) (frequency response and simulated response); the discrete
controllers against python-control's discrete transfer functions of the same D(z)
(built from its terms, not from the block's realization) and the knee paper's
factored form of eq. (28).
"""

import control
import numpy as np
import pytest
from scipy import signal

from simwire.errors import DiagramError
from simwire.testing import make_block

ONE = np.ones((1, 1))
ZERO = np.zeros((1, 1))


# ----------------------------------------------------------------------------- helpers
def error_only(e):
    """Inputs (in, reference, measurement) for an error signal wired to ``in``."""
    return [np.atleast_2d(np.asarray(e, dtype=float)), ZERO, ZERO]


def rk4(blk, u_of_t, t_end, h, x=None):
    """Outputs (and states) of a continuous block at t = k*h."""
    x = np.atleast_2d(np.asarray(blk.initial_state(blk.p, 1), dtype=float)) if x is None else x
    ys, xs = [], []
    for k in range(int(round(t_end / h)) + 1):
        t = k * h
        ys.append(blk.outputs(t, x, u_of_t(t), blk.p)[0])
        xs.append(x)
        f = lambda tt, xx: blk.derivatives(tt, xx, u_of_t(tt), blk.p)  # noqa: E731
        k1 = f(t, x)
        k2 = f(t + h / 2, x + h / 2 * k1)
        k3 = f(t + h / 2, x + h / 2 * k2)
        k4 = f(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(ys), np.array(xs)


def run_discrete(blk, inputs, batch=1):
    """Outputs of a discrete block, one input list per sample hit: y_k then x_{k+1}."""
    x = np.broadcast_to(np.asarray(blk.initial_state(blk.p, batch), dtype=float),
                        (batch, blk.n_states)).copy()
    ys = []
    for k, u in enumerate(inputs):
        ys.append(blk.outputs(k, x, u, blk.p)[0])
        x = blk.update(k, x, u, blk.p)
    return np.array(ys)


def freq_response(A, B, C, D, s):
    n = A.shape[0]
    return (C @ np.linalg.solve(s * np.eye(n) - A, B) + D)[0, 0]


def with_batch(blk, values):
    """Batch scalar parameters as the compiler does ((B, 1) each) and re-prepare."""
    for name, members in values.items():
        setattr(blk.p, name, np.asarray(members, dtype=float).reshape(-1, 1))
        blk.p.batched.add(name)
    blk.configure_states()
    blk.prepare(blk.p, len(next(iter(values.values()))))
    return blk


def pid_tf(kp, ki, kd, N):
    s = control.tf("s")
    return kp + ki / s + kd * s / (1 + s / N)


# ----------------------------------------------------------------------------- control.pid
GAINS = {"kp": 2.0, "ki": 3.0, "kd": 0.5, "N": 40.0}


def test_pid_linear_model_is_the_textbook_controller():
    blk = make_block("control.pid", GAINS)
    A, B, C, D = blk.linear_model(blk.p)
    ref = pid_tf(**GAINS)
    for w in (0.05, 1.0, 10.0, 300.0):
        s = 1j * w
        analytic = 2.0 + 3.0 / s + 0.5 * s / (1 + s / 40.0)
        assert freq_response(A, B, C, D, s) == pytest.approx(analytic, rel=1e-12)
        assert freq_response(A, B, C, D, s) == pytest.approx(ref(s), rel=1e-12)


def test_pid_simulated_response_matches_python_control():
    blk = make_block("control.pid", GAINS)
    h = 1e-3
    y, _ = rk4(blk, lambda t: error_only(np.sin(2 * t)), 2.0, h)
    t = np.arange(len(y)) * h
    ref = control.forced_response(pid_tf(**GAINS), T=t, U=np.sin(2 * t)).outputs
    # forced_response interpolates the input linearly between samples: O(h^2)
    assert np.max(np.abs(y[:, 0, 0] - ref)) < 1e-5


def test_pid_error_is_in_plus_reference_minus_measurement():
    blk = make_block("control.pid", {"kp": 2.0})
    u = [np.array([[1.0]]), np.array([[5.0]]), np.array([[3.5]])]
    assert blk.outputs(0, np.zeros((1, 2)), u, blk.p)[0][0, 0] == pytest.approx(2.0 * 2.5)
    assert blk.error_signs == {"in": 1.0, "reference": 1.0, "measurement": -1.0}


def test_pid_ports_and_aliases():
    blk = make_block("control.pid", {})
    assert blk.input_names() == ["in", "reference", "measurement"]
    assert all(blk.port(n, "in").optional for n in blk.input_names())
    assert blk.canonical_port("u", "out") == "out" and blk.canonical_port("torque", "out") == "out"
    assert blk.state_widths == {"integral": 1, "filter": 1}


def test_pid_feedthrough_depends_on_the_direct_term():
    assert make_block("control.pid", {}).feeds()["out"] == {"in", "reference", "measurement"}
    assert make_block("control.pid", {"kp": 0, "ki": 2}).feeds() == {"out": set()}


def _saturating_run(anti_windup, **extra):
    """Error +1 for 2 s then -1: kp=0, ki=1 (pure integral), output limited to 0.5."""
    blk = make_block("control.pid", dict(kp=0.0, ki=1.0, u_max=0.5, anti_windup=anti_windup, **extra))
    u_of_t = lambda t: error_only(1.0 if t < 2.0 else -1.0)  # noqa: E731
    y, x = rk4(blk, u_of_t, 3.0, 1e-3)
    return np.arange(len(y)) * 1e-3, y[:, 0, 0], x[:, 0, 0]


def test_pid_clamping_stops_the_integrator_when_saturated():
    t, y, integral = _saturating_run("clamping")
    at_two = np.searchsorted(t, 2.0)
    assert integral[at_two] == pytest.approx(0.5, abs=2e-3)        # not 2.0: no wind-up
    assert np.all(y <= 0.5)
    # leaves saturation as soon as the error reverses
    assert y[np.searchsorted(t, 2.3)] == pytest.approx(0.2, abs=3e-3)


def test_pid_without_anti_windup_winds_up():
    t, y, integral = _saturating_run("none")
    assert integral[np.searchsorted(t, 2.0)] == pytest.approx(2.0, abs=2e-3)
    assert y[np.searchsorted(t, 2.3)] == 0.5                        # still saturated


def test_pid_back_calculation_tracks_the_limit():
    # steady state of x' = ki e + kb (u_sat - x): x = u_max + ki e / kb
    t, y, integral = _saturating_run("back_calculation", kb=4.0)
    assert integral[np.searchsorted(t, 2.0)] == pytest.approx(0.5 + 1.0 / 4.0, abs=1e-3)


def test_pid_limits_saturate_the_output():
    blk = make_block("control.pid", {"kp": 10.0, "u_min": -1.0, "u_max": 2.0})
    x = np.zeros((1, 2))
    assert blk.outputs(0, x, error_only(1.0), blk.p)[0][0, 0] == 2.0
    assert blk.outputs(0, x, error_only(-1.0), blk.p)[0][0, 0] == -1.0
    assert not blk.is_linear(blk.p)
    free = make_block("control.pid", {})
    assert free.is_linear(free.p)


def test_pid_vector_signal_runs_elementwise():
    blk = make_block("control.pid", GAINS, in_widths={"in": 3})
    assert blk.state_widths == {"integral": 3, "filter": 3} and blk.out_widths == {"out": 3}
    A, B, C, D = blk.linear_model(blk.p)
    assert A.shape == (6, 6) and B.shape == (6, 3)
    # one channel of the block's realization is the scalar controller
    assert freq_response(A, B[:, [1]], C[[1], :], D[[1]][:, [1]], 2j) == pytest.approx(pid_tf(**GAINS)(2j))


def test_pid_batched_gains_equal_three_unbatched_runs():
    kps, kis = [1.0, 2.0, 5.0], [0.0, 1.0, 3.0]
    blk = with_batch(make_block("control.pid", {"kd": 0.1}), {"kp": kps, "ki": kis})
    x = np.zeros((3, 2))
    ys = []
    u = error_only(1.0)
    for k in range(200):
        ys.append(blk.outputs(0, x, u, blk.p)[0][:, 0])
        x = x + 1e-3 * blk.derivatives(0, x, u, blk.p)   # Euler is enough to compare
    A = blk.linear_model(blk.p)[0]
    assert A.shape == (3, 2, 2)
    for k in range(3):
        single = make_block("control.pid", {"kd": 0.1, "kp": kps[k], "ki": kis[k]})
        xs = np.zeros((1, 2))
        for step in range(200):
            assert ys[step][k] == pytest.approx(single.outputs(0, xs, u, single.p)[0][0, 0], abs=1e-12)
            xs = xs + 1e-3 * single.derivatives(0, xs, u, single.p)


@pytest.mark.parametrize("params, message", [
    ({"N": 0}, "N must be a positive finite filter pole"),
    ({"N": "inf"}, "an unfiltered derivative is improper"),
    ({"u_min": 1, "u_max": 0}, "u_min (1.0) exceeds u_max (0.0)"),
    ({"anti_windup": "wind"}, "expected one of clamping, back_calculation, none"),
])
def test_pid_bad_parameters(params, message):
    with pytest.raises(DiagramError) as info:
        make_block("control.pid", params)
    assert message in str(info.value)


# ----------------------------------------------------------------------------- pid_discrete
def discrete_pid_tf(kp, ki, kd, T):
    """kp + ki T z/(z-1) + kd (1 - z^-1)/T assembled term by term in python-control."""
    z = control.tf([1, 0], [1], T)
    return kp + ki * T * z / (z - 1) + kd * (1 - 1 / z) / T


def test_pid_discrete_matches_its_transfer_function():
    T = 0.02
    blk = make_block("control.pid_discrete", {"kp": 2.0, "ki": 5.0, "kd": 0.1, "sample_time": T})
    e = np.sin(0.2 * np.arange(60)) + 0.5
    y = run_discrete(blk, [error_only(v) for v in e])[:, 0, 0]
    ref = control.forced_response(discrete_pid_tf(2.0, 5.0, 0.1, T), U=e).outputs
    assert y == pytest.approx(ref, abs=1e-10)
    A, B, C, D = blk.linear_model(blk.p)
    for w in (0.5, 5.0, 50.0):
        z = np.exp(1j * w * T)
        assert freq_response(A, B, C, D, z) == pytest.approx(discrete_pid_tf(2.0, 5.0, 0.1, T)(z))


def test_pid_discrete_is_the_thesis_recurrence():
    # exoskeleton thesis eqs. (3.75)-(3.77): I = I + Ki*e*dt, D = Kd*(e - e_prev)/dt
    kp, ki, kd, T = 1.5, 4.0, 0.2, 0.01
    blk = make_block("control.pid_discrete", {"kp": kp, "ki": ki, "kd": kd, "sample_time": T})
    e = [0.3, -0.1, 0.7, 0.2]
    integral, prev, expected = 0.0, 0.0, []
    for v in e:
        integral += ki * v * T
        expected.append(kp * v + integral + kd * (v - prev) / T)
        prev = v
    assert run_discrete(blk, [error_only(v) for v in e])[:, 0, 0] == pytest.approx(expected)


def test_pid_discrete_clamping():
    blk = make_block("control.pid_discrete", {"kp": 0.0, "ki": 10.0, "sample_time": 0.01,
                                              "u_max": 0.5})
    x = blk.initial_state(blk.p, 1)
    for _ in range(100):
        x = blk.update(0, x, error_only(1.0), blk.p)
    assert x[0, 0] == pytest.approx(0.5, abs=1e-9)        # stops at the first saturated step
    free = make_block("control.pid_discrete", {"kp": 0.0, "ki": 10.0, "sample_time": 0.01,
                                               "u_max": 0.5, "anti_windup": "none"})
    x = free.initial_state(free.p, 1)
    for _ in range(100):
        x = free.update(0, x, error_only(1.0), free.p)
    assert x[0, 0] == pytest.approx(10.0)


def test_pid_discrete_needs_a_sample_time():
    with pytest.raises(DiagramError, match="missing required parameter 'sample_time'"):
        make_block("control.pid_discrete", {"kp": 1})


# ----------------------------------------------------------------------------- pd_discrete
KNEE = {"kp": 314.0, "kd": 8.0, "sample_time": "1/69.9"}


def test_pd_discrete_is_eq28_of_the_knee_paper():
    blk = make_block("control.pd_discrete", KNEE)
    T = 1 / 69.9
    Ko, Kt = 314.0, 8.0
    A, B, C, D = blk.linear_model(blk.p)
    for w in (1.0, 20.0, 200.0):
        z = np.exp(1j * w * T)
        factored = (Ko * T + Kt) / (T * z) * (z - Kt / (Ko * T + Kt))   # eq. (28), right side
        assert freq_response(A, B, C, D, z) == pytest.approx(factored, rel=1e-12)


def test_pd_discrete_recurrence_matches_lfilter():
    blk = make_block("control.pd_discrete", KNEE)
    T = 1 / 69.9
    e = np.cos(0.4 * np.arange(50))
    y = run_discrete(blk, [error_only(v) for v in e])[:, 0, 0]
    # D(z) = (kp + kd/T) - (kd/T) z^-1
    assert y == pytest.approx(signal.lfilter([314.0 + 8.0 / T, -8.0 / T], [1.0], e), rel=1e-12)


def test_pd_discrete_reference_and_measurement():
    blk = make_block("control.pd_discrete", KNEE)
    u = [ZERO, np.array([[0.2]]), np.array([[0.05]])]
    y = blk.outputs(0, blk.initial_state(blk.p, 1), u, blk.p)[0][0, 0]
    assert y == pytest.approx(314.0 * 0.15 + 8.0 * 0.15 * 69.9)
    assert blk.canonical_port("torque", "out") == "out"


def test_pd_discrete_bumpless_has_no_derivative_kick():
    plain = make_block("control.pd_discrete", {"kp": 2.0, "kd": 1.0, "sample_time": 0.1})
    bumpless = make_block("control.pd_discrete", {"kp": 2.0, "kd": 1.0, "sample_time": 0.1,
                                                  "bumpless": True})
    assert bumpless.state_widths == {"previous_error": 1, "started": 1}
    assert not bumpless.is_linear(bumpless.p) and plain.is_linear(plain.p)
    e = [1.0, 1.5, 1.2]
    y0 = run_discrete(plain, [error_only(v) for v in e])[:, 0, 0]
    y1 = run_discrete(bumpless, [error_only(v) for v in e])[:, 0, 0]
    assert y0[0] == pytest.approx(2.0 + 10.0) and y1[0] == pytest.approx(2.0)
    assert y1[1:] == pytest.approx(y0[1:])


def test_pd_discrete_batched_gains_equal_unbatched():
    kps = [100.0, 314.0, 400.0]
    blk = with_batch(make_block("control.pd_discrete", KNEE), {"kp": kps})
    e = [error_only(v) for v in (0.1, 0.3, -0.2)]
    yb = run_discrete(blk, e, batch=3)[:, :, 0]
    for k, kp in enumerate(kps):
        single = make_block("control.pd_discrete", dict(KNEE, kp=kp))
        assert yb[:, k] == pytest.approx(run_discrete(single, e)[:, 0, 0])


# ----------------------------------------------------------------------------- common
MINIMAL = {"control.pid": {}, "control.pid_discrete": {"sample_time": 0.1},
           "control.pd_discrete": {"sample_time": 0.1}}


@pytest.mark.parametrize("type_name", sorted(MINIMAL))
def test_unknown_parameter_is_named(type_name):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, dict(MINIMAL[type_name], Kp=2))
    assert f"unknown parameter 'Kp' for {type_name}" in str(info.value)


@pytest.mark.parametrize("type_name", sorted(MINIMAL))
def test_linear_model_shapes_fit_the_block(type_name):
    blk = make_block(type_name, MINIMAL[type_name], in_widths={"in": 2})
    A, B, C, D = blk.linear_model(blk.p)
    n = blk.n_states
    assert (A.shape, B.shape, C.shape, D.shape) == ((n, n), (n, 2), (2, n), (2, 2))
