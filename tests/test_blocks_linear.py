"""linear.* blocks against independent references.

References: polynomial evaluation of num/den (frequency responses, realization
independent), python-control's step/forced responses and scipy.signal.lfilter.  The
blocks are driven alone through their outputs/derivatives/update methods by small RK4
and recurrence loops written here.
"""

import control
import numpy as np
import pytest
from scipy import signal

from simwire.errors import DiagramError
from simwire.testing import make_block


# ----------------------------------------------------------------------------- helpers
def rk4(blk, u_of_t, t_end, h):
    """Outputs of a continuous block at t = k*h (inputs given as a function of t)."""
    x = np.atleast_2d(np.asarray(blk.initial_state(blk.p, 1), dtype=float))
    ys = []
    for k in range(int(round(t_end / h)) + 1):
        t = k * h
        ys.append(np.hstack(blk.outputs(t, x, u_of_t(t), blk.p))[0])
        f = lambda tt, xx: blk.derivatives(tt, xx, u_of_t(tt), blk.p)  # noqa: E731
        k1 = f(t, x)
        k2 = f(t + h / 2, x + h / 2 * k1)
        k3 = f(t + h / 2, x + h / 2 * k2)
        k4 = f(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(ys)


def run_discrete(blk, inputs):
    """Outputs of a discrete block for one input row per sample hit: y_k then x_{k+1}."""
    x = np.atleast_2d(np.asarray(blk.initial_state(blk.p, 1), dtype=float))
    ys = []
    for k, u in enumerate(inputs):
        u = [np.atleast_2d(np.asarray(v, dtype=float)) for v in u]
        ys.append(np.hstack(blk.outputs(k, x, u, blk.p))[0])
        x = blk.update(k, x, u, blk.p)
    return np.array(ys)


def freq_response(A, B, C, D, s):
    """C (sI - A)^-1 B + D of a realization at the complex frequency s."""
    n = A.shape[0]
    return C @ np.linalg.solve(s * np.eye(n) - A, B) + D


def with_batch(blk, values):
    """Make parameters batched as the compiler does (scalar -> (B, 1)) and re-prepare."""
    size = None
    for name, members in values.items():
        kind = next(p.kind for p in blk.params if p.name == name)
        stacked = np.stack([np.asarray(blk.convert(next(p for p in blk.params if p.name == name), v))
                            for v in members])
        size = len(members)
        setattr(blk.p, name, stacked.reshape(size, 1) if kind == "scalar" else stacked)
        blk.p.batched.add(name)
    blk.configure_states()
    blk.prepare(blk.p, size)
    return blk


STEP = lambda t: [np.ones((1, 1))]  # noqa: E731


# ----------------------------------------------------------------------------- linear.tf
@pytest.mark.parametrize("num, den", [([1.0], [1.0, 2.0, 5.0]),
                                      ([2.0, 3.0], [1.0, 5.0]),
                                      ([1.0, 0.5, 3.0], [2.0, 1.0, 4.0, 1.0]),
                                      ([0.0, 4.0], [1.0, 1.0])])
def test_tf_frequency_response_matches_polynomials(num, den):
    blk = make_block("linear.tf", {"num": num, "den": den})
    A, B, C, D = blk.linear_model(blk.p)
    for w in (0.1, 1.0, 7.0, 100.0):
        s = 1j * w
        assert freq_response(A, B, C, D, s)[0, 0] == pytest.approx(np.polyval(num, s) / np.polyval(den, s),
                                                                   rel=1e-10)


def test_tf_step_response_matches_python_control():
    num, den = [1.0, 3.0], [1.0, 2.0, 5.0]
    blk = make_block("linear.tf", {"num": num, "den": den})
    h = 1e-3
    y = rk4(blk, STEP, 3.0, h)[:, 0]
    t = np.arange(len(y)) * h
    ref = control.step_response(control.tf(num, den), T=t).outputs
    assert np.max(np.abs(y - ref)) < 1e-9


def test_tf_poles_are_the_roots_of_den():
    den = [1.0, 6.0, 11.0, 6.0]
    blk = make_block("linear.tf", {"num": [1.0], "den": den})
    assert np.sort(np.linalg.eigvals(blk.p.lti[0]).real) == pytest.approx([-3.0, -2.0, -1.0])
    assert blk.state_widths == {"x": 3} and blk.n_states == 3


def test_tf_feedthrough_only_with_direct_term():
    assert make_block("linear.tf", {"num": [1], "den": [1, 1]}).feeds() == {"out": set()}
    assert make_block("linear.tf", {"num": [2, 1], "den": [1, 1]}).feeds() == {"out": {"in"}}
    # a leading zero is not a direct term
    assert make_block("linear.tf", {"num": [0, 1], "den": [1, 1]}).feeds() == {"out": set()}


def test_tf_static_gain_has_no_state():
    blk = make_block("linear.tf", {"num": [3], "den": [2]})
    assert blk.n_states == 0
    # the master runs a stateless block as a static one and passes x=None
    assert blk.outputs(0.0, None, [np.array([[2.0]])], blk.p)[0].tolist() == [[3.0]]


def test_tf_improper_is_rejected_with_a_clear_message():
    with pytest.raises(DiagramError) as info:
        make_block("linear.tf", {"num": [1, 2, 3], "den": [1, 2]})
    text = str(info.value)
    assert "improper transfer function" in text
    assert "numerator degree 2 exceeds denominator degree 1" in text


def test_tf_zero_denominator_is_rejected():
    with pytest.raises(DiagramError, match="denominator is zero"):
        make_block("linear.tf", {"num": [1], "den": [0, 0]})


def test_tf_batched_equals_three_unbatched_runs():
    nums = [[1.0, 3.0], [2.0, 1.0], [0.5, 0.0]]
    dens = [[1.0, 2.0, 5.0], [1.0, 1.0, 1.0], [2.0, 3.0, 1.0]]
    blk = with_batch(make_block("linear.tf", {"num": [1, 3], "den": [1, 2, 5]}),
                     {"num": nums, "den": dens})
    assert blk.p.lti[0].shape == (3, 2, 2)
    yb = rk4_batched(blk, 2.0, 1e-2)
    for k in range(3):
        single = make_block("linear.tf", {"num": nums[k], "den": dens[k]})
        assert yb[:, k] == pytest.approx(rk4(single, STEP, 2.0, 1e-2)[:, 0], abs=1e-12)


def rk4_batched(blk, t_end, h):
    x = np.zeros((3, blk.n_states))
    ys = []
    u = [np.ones((1, 1))]
    for k in range(int(round(t_end / h)) + 1):
        ys.append(blk.outputs(k * h, x, u, blk.p)[0][:, 0])
        f = lambda xx: blk.derivatives(0.0, xx, u, blk.p)  # noqa: E731
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(ys)


def test_tf_batched_members_must_have_equal_order():
    blk = make_block("linear.tf", {"num": [1], "den": [1, 2, 5]})
    with pytest.raises(DiagramError, match="same order"):
        with_batch(blk, {"den": [[1.0, 2.0, 5.0], [0.0, 1.0, 1.0]]})


# ----------------------------------------------------------------------------- linear.ss
SS = {"A": [[0, 1], [-2, -3]], "B": [[0], [1]], "C": [[1, 0], [0, 1]]}


def test_ss_frequency_response_and_widths():
    blk = make_block("linear.ss", dict(SS, D=[[0], [0.5]]))
    assert blk.out_widths == {"out": 2}
    A, B, C, D = blk.linear_model(blk.p)
    for w in (0.3, 2.0):
        s = 1j * w
        # 1/(s^2 + 3 s + 2) and s/(s^2 + 3 s + 2) + 0.5, worked out by hand
        expect = np.array([1.0, s]) / (s * s + 3 * s + 2) + np.array([0.0, 0.5])
        assert freq_response(A, B, C, D, s)[:, 0] == pytest.approx(expect, rel=1e-12)
    assert blk.feeds() == {"out": {"in"}}


def test_ss_step_response_matches_python_control_with_x0():
    blk = make_block("linear.ss", dict(SS, C=[[1, 0]], x0=[1.0, -1.0]))
    assert blk.feeds() == {"out": set()}
    h = 1e-3
    y = rk4(blk, STEP, 2.0, h)[:, 0]
    t = np.arange(len(y)) * h
    ref = control.forced_response(control.ss(SS["A"], SS["B"], [[1, 0]], 0), T=t,
                                  U=np.ones_like(t), X0=[1.0, -1.0]).outputs
    assert np.max(np.abs(y - ref)) < 1e-9


@pytest.mark.parametrize("params, message", [
    (dict(SS, A=[[0, 1, 2], [1, 2, 3]]), "A must be square, got shape 2x3"),
    (dict(SS, B=[0, 1]), "B must have 2 rows (one per state, like A), got shape 1x2; "
                         "write a column as [[b1], [b2], ...]"),
    (dict(SS, C=[[1, 0, 0]]), "C must have 2 columns (one per state, like A), got shape 1x3"),
    (dict(SS, D=[[1, 2]]), "D must be 2x1 (rows of C x columns of B), got shape 1x2"),
    (dict(SS, x0=[1, 2, 3]), "x0 must have 2 elements (one per state), got 3"),
])
def test_ss_bad_shapes_are_named(params, message):
    with pytest.raises(DiagramError) as info:
        make_block("linear.ss", params)
    assert message in str(info.value)


def test_ss_input_width_must_match_B():
    with pytest.raises(DiagramError, match=r"input 'in' expects width 1 \(columns of B\)"):
        make_block("linear.ss", SS, in_widths={"in": 3})


def test_ss_batched_A_equals_three_unbatched():
    As = [[[0, 1], [-2, -3]], [[0, 1], [-1, -1]], [[-1, 0], [0, -4]]]
    blk = with_batch(make_block("linear.ss", dict(SS, C=[[1, 0]])), {"A": As})
    A, B, C, D = blk.linear_model(blk.p)
    assert A.shape == (3, 2, 2) and B.shape == (3, 2, 1)
    x = np.array([[1.0, 2.0], [3.0, -1.0], [0.5, 0.5]])
    u = [np.array([[2.0]])]
    dx = blk.derivatives(0.0, x, u, blk.p)
    for k in range(3):
        assert dx[k] == pytest.approx(np.array(As[k]) @ x[k] + np.array([0.0, 2.0]))


# ----------------------------------------------------------------------------- discrete LTI
@pytest.mark.parametrize("num, den", [([1.0], [1.0, -0.5]),
                                      ([0.2, 0.1], [1.0, -1.2, 0.5]),
                                      ([1.0, -0.3, 0.2], [1.0, 0.1, -0.2])])
def test_tf_discrete_matches_lfilter_and_python_control(num, den):
    T = 0.1
    blk = make_block("linear.tf_discrete", {"num": num, "den": den, "sample_time": T})
    u = np.sin(0.7 * np.arange(40)) + 0.3
    y = run_discrete(blk, [[v] for v in u])[:, 0]
    b = np.concatenate([np.zeros(len(den) - len(num)), num])  # H(z) in powers of z^-1
    assert y == pytest.approx(signal.lfilter(b, den, u), abs=1e-12)
    ref = control.forced_response(control.tf(num, den, T), U=u).outputs
    assert y == pytest.approx(ref, abs=1e-12)
    assert blk.feeds() == {"out": ({"in"} if len(num) == len(den) else set())}


def test_tf_discrete_noncausal_is_rejected():
    with pytest.raises(DiagramError, match="non-causal transfer function"):
        make_block("linear.tf_discrete", {"num": [1, 0], "den": [1], "sample_time": 0.1})


def test_tf_discrete_needs_a_sample_time():
    with pytest.raises(DiagramError, match="missing required parameter 'sample_time'"):
        make_block("linear.tf_discrete", {"num": [1], "den": [1, -0.5]})


def test_ss_discrete_matches_python_control():
    A, B, C, D = [[0.9, 0.1], [0.0, 0.8]], [[0.0], [1.0]], [[1.0, 1.0]], [[0.5]]
    blk = make_block("linear.ss_discrete", {"A": A, "B": B, "C": C, "D": D, "x0": [1, 0],
                                            "sample_time": 0.05})
    u = np.cos(0.3 * np.arange(30))
    y = run_discrete(blk, [[v] for v in u])[:, 0]
    ref = control.forced_response(control.ss(A, B, C, D, 0.05), U=u, X0=[1, 0]).outputs
    assert y == pytest.approx(ref, abs=1e-12)


# ----------------------------------------------------------------------------- holds, delays
def test_zoh_passes_its_input_and_has_no_state():
    blk = make_block("linear.zoh", {"sample_time": 0.1}, in_widths={"in": 2})
    assert blk.n_states == 0 and blk.feeds() == {"out": {"in"}}
    assert run_discrete(blk, [[[1.0, 2.0]], [[3.0, 4.0]]]).tolist() == [[1.0, 2.0], [3.0, 4.0]]


def test_unit_delay_delays_by_one_sample():
    blk = make_block("linear.unit_delay", {"initial": 7, "sample_time": 0.1})
    assert blk.feeds() == {"out": set()}
    y = run_discrete(blk, [[v] for v in (1.0, 2.0, 3.0)])[:, 0]
    assert y.tolist() == [7.0, 1.0, 2.0]


def test_unit_delay_width_from_input_or_initial():
    blk = make_block("linear.unit_delay", {}, in_widths={"in": 3})
    assert blk.out_widths == {"out": 3} and blk.n_states == 3
    assert blk.p.sample_time is None            # every master step
    loop = make_block("linear.unit_delay", {"initial": [1, 2]}, in_widths={"in": 2})
    # in a loop the input width is unknown: the output width comes from 'initial'
    assert loop.configure({"in": None}) == {"out": 2}
    scalar = make_block("linear.unit_delay", {})
    assert scalar.configure({"in": None}) == {"out": None} and scalar.default_width("out") == 1
    with pytest.raises(DiagramError, match="'initial' has 2 elements but the input has width 3"):
        make_block("linear.unit_delay", {"initial": [1, 2]}, in_widths={"in": 3})


def test_memory_runs_at_the_master_step():
    blk = make_block("linear.memory", {"initial": [0.5]})
    assert blk.kind == "discrete" and blk.p.sample_time is None and blk.feeds() == {"out": set()}
    assert run_discrete(blk, [[1.0], [2.0]])[:, 0].tolist() == [0.5, 1.0]
    with pytest.raises(DiagramError, match="unknown parameter 'sample_time'"):
        make_block("linear.memory", {"sample_time": 0.1})


def test_unit_delay_batched_initial():
    blk = with_batch(make_block("linear.unit_delay", {}), {"initial": [[1.0], [2.0], [3.0]]})
    x = blk.initial_state(blk.p, 3)
    assert x.tolist() == [[1.0], [2.0], [3.0]]
    assert blk.update(0, x, [np.array([[9.0]])], blk.p).tolist() == [[9.0]] * 3


# ----------------------------------------------------------------------------- integrator
def test_integrator_integrates_a_ramp():
    blk = make_block("linear.integrator", {"x0": 1.0})
    assert blk.feeds() == {"out": set()}
    y = rk4(blk, lambda t: [np.array([[t]])], 2.0, 0.01)[:, 0]
    t = np.arange(len(y)) * 0.01
    assert y == pytest.approx(1.0 + t ** 2 / 2, abs=1e-12)


def test_integrator_limits_hold_and_release():
    blk = make_block("linear.integrator", {"lower": -0.25, "upper": 0.5})
    u_of_t = lambda t: [np.array([[1.0 if t < 2.0 else -1.0]])]  # noqa: E731
    h = 1e-3
    y = rk4(blk, u_of_t, 3.0, h)[:, 0]
    t = np.arange(len(y)) * h
    held = (t > 0.6) & (t <= 2.0)
    assert np.all(np.abs(y[held] - 0.5) < 1e-12)
    # no wind-up: the output leaves the limit as soon as the input reverses
    after = (t > 2.0) & (t <= 2.7)
    assert y[after] == pytest.approx(0.5 - (t[after] - 2.0), abs=2e-3)
    assert y[-1] == pytest.approx(-0.25)
    # at the limit the derivative is gated only while the input pushes outward
    x = np.array([[0.5]])
    assert blk.derivatives(0, x, [np.array([[1.0]])], blk.p)[0, 0] == 0.0
    assert blk.derivatives(0, x, [np.array([[-1.0]])], blk.p)[0, 0] == -1.0


def test_integrator_width_and_limit_validation():
    blk = make_block("linear.integrator", {"x0": [1, 2, 3]}, in_widths={"in": 3})
    assert blk.n_states == 3 and blk.initial_state(blk.p, 1).tolist() == [[1, 2, 3]]
    vector = make_block("linear.integrator", {"x0": [1, 2]}, in_widths={"in": 2})
    assert vector.configure({"in": None}) == {"out": 2}
    with pytest.raises(DiagramError, match="x0 has 2, lower has 3"):
        make_block("linear.integrator", {"x0": [0, 0], "lower": [0, 0, 0]})
    with pytest.raises(DiagramError, match="lower limit"):
        make_block("linear.integrator", {"lower": 1, "upper": 0})
    outside = make_block("linear.integrator", {"x0": 5, "upper": 2})
    assert outside.initial_state(outside.p, 1)[0, 0] == 2.0   # starts at the nearest limit


# ----------------------------------------------------------------------------- common
MINIMAL = {"linear.tf": {"num": [1], "den": [1, 1]},
           "linear.tf_discrete": {"num": [1], "den": [1, -0.5], "sample_time": 0.1},
           "linear.ss": SS,
           "linear.ss_discrete": dict(SS, sample_time=0.1),
           "linear.zoh": {"sample_time": 0.1},
           "linear.unit_delay": {},
           "linear.memory": {},
           "linear.integrator": {}}


@pytest.mark.parametrize("type_name", sorted(MINIMAL))
def test_unknown_parameter_is_named(type_name):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, dict(MINIMAL[type_name], gian=2))
    assert f"unknown parameter 'gian' for {type_name}" in str(info.value)


@pytest.mark.parametrize("type_name", sorted(MINIMAL))
def test_linear_model_shapes_fit_the_block(type_name):
    blk = make_block(type_name, MINIMAL[type_name])
    A, B, C, D = blk.linear_model(blk.p)
    n, m, q = blk.n_states, sum(blk.in_widths.values()), sum(blk.out_widths.values())
    assert (A.shape, B.shape, C.shape, D.shape) == ((n, n), (n, m), (q, n), (q, m))
    assert blk.is_linear(blk.p)


def test_a_realization_is_computed_once_per_coefficients(monkeypatch):
    from simwire.blocks import _lti
    calls = []
    real = _lti._realize
    monkeypatch.setattr(_lti, "_realize", lambda *a: calls.append(a) or real(*a))
    monkeypatch.setattr(_lti, "_REALIZED", {})
    first = _lti.realize_tf([1.0, 3.0], [1.0, 2.0, 5.0])
    first[0][0, 0] = 99.0                       # the caller's copy: the memo is not touched
    second = _lti.realize_tf([1.0, 3.0], [1.0, 2.0, 5.0])
    assert len(calls) == 1 and second[0][0, 0] == -2.0
    _lti.realize_tf([1.0, 3.0], [1.0, 2.0, 5.0], 0.1)   # discrete: another realization
    assert len(calls) == 2
