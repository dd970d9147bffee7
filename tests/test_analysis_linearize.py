"""Numerical linearization of diagrams and blocks against transfer functions and Jacobians
worked out by hand."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from simwire.analysis import linearize, linearize_block
from simwire.errors import DiagramError

from conftest import DIAGRAMS, run_spec, write_diagram

J, B, KM, KB, R, L = 0.1, 1e-4, 0.633, 0.633, 0.3, 12e-3     # thesis Table 3.4
KP, KI, KD, N = 9.5059, 55.3120, 0.4084, 1000.0
W = [0.1, 1.0, 7.0, 30.0, 300.0, 3000.0]


def thesis_motor():
    s = ct.tf("s")
    return KM / (s * ((J * s + B) * (L * s + R) + KM * KB))


def response(sys, w):
    return np.array([complex(np.squeeze(sys(1j * x))) for x in w])


def test_motor_pid_open_loop_is_the_thesis_motor():
    lin = linearize(DIAGRAMS / "motor_pid.yaml", ["motor.voltage"], ["motor.angle"])
    np.testing.assert_allclose(response(lin, W), response(thesis_motor(), W), rtol=1e-6)
    # every pole of the thesis motor is a pole of the model (the PID's are uncontrollable)
    for p in thesis_motor().poles():
        assert np.min(np.abs(lin.poles() - p)) < 1e-6 * max(1, abs(p))
    # velocity constant lim s->0 s G(s) = Km / (Bm Ra + Km Kb)
    w0 = 1e-4
    assert complex(np.squeeze(lin(1j * w0))) * 1j * w0 == pytest.approx(KM / (B * R + KM * KB), rel=1e-5)
    assert lin.input_labels == ["motor:voltage"] and lin.output_labels == ["motor:angle"]


def test_motor_pid_closed_input_keeps_the_loop():
    """Perturbation added to the PID's voltage: angle/d = P / (1 + C P)."""
    lin = linearize("motor_pid", ["motor.voltage"], ["motor.angle"], open_inputs=False)
    s = ct.tf("s")
    pid = KP + KI / s + KD * s / (1 + s / N)
    np.testing.assert_allclose(response(lin, W), response(ct.feedback(thesis_motor(), pid), W), rtol=1e-6)


def test_cutting_at_the_controller_output_gives_the_loop_gain():
    """Input at pid.out (an output port) and output err.out: -C P seen from the error."""
    lin = linearize("motor_pid", ["pid.out"], ["pid.in"])
    s = ct.tf("s")
    pid = KP + KI / s + KD * s / (1 + s / N)
    # pid.in is driven by err = ref - angle, so pid.in / pid.out = -P
    np.testing.assert_allclose(response(lin, W), -response(thesis_motor(), W), rtol=1e-6)
    lin = linearize("motor_pid", ["pid.in"], ["pid.out"])
    np.testing.assert_allclose(response(lin, W), response(pid, W), rtol=1e-6)


def _oscillator(x1=1.5, x2=0.5, u=0.7):
    """x1' = x2, x2' = u - x1 x2 - x1 from integrators, a product and a sum."""
    return {
        "name": "nonlinear",
        "time": {"stop": 2.0, "step": 0.01},
        "blocks": {
            "src": {"type": "source.constant", "value": u},
            "acc": {"type": "math.sum", "signs": "+--"},
            "v": {"type": "linear.integrator", "x0": x2},
            "p": {"type": "linear.integrator", "x0": x1},
            "prod": {"type": "math.product", "ops": "**"},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["src.out -> acc.in1", "prod.out -> acc.in2", "p.out -> [acc.in3, prod.in1, rec.x1]",
                    "v.out -> [p.in, prod.in2, rec.x2]", "acc.out -> v.in"],
    }


def _in_order(lin, names):
    """A, B, C with states reordered as ``names``."""
    idx = [lin.state_labels.index(n) for n in names]
    return lin.A[np.ix_(idx, idx)], lin.B[idx, :], lin.C[:, idx]


def test_nonlinear_diagram_against_the_analytic_jacobian(tmp_path):
    path = write_diagram(tmp_path, _oscillator())
    lin = linearize(path, ["acc.in1"], ["p.out", "rec.x2"])
    A, Bm, C = _in_order(lin, ["p:x", "v:x"])
    x1, x2 = 1.5, 0.5
    np.testing.assert_allclose(A, [[0, 1], [-x2 - 1, -x1]], atol=1e-8)
    np.testing.assert_allclose(Bm, [[0], [1]], atol=1e-8)
    np.testing.assert_allclose(C, np.eye(2), atol=1e-8)
    np.testing.assert_allclose(lin.D, 0, atol=1e-8)


def test_opening_a_nonlinear_loop(tmp_path):
    """Input prod.in2 opens the x2 -> product path: x2' = -x1 (u0 + d) - x1 + u."""
    path = write_diagram(tmp_path, _oscillator())
    lin = linearize(path, ["prod.in2"], ["v.out"])
    A, Bm, _ = _in_order(lin, ["p:x", "v:x"])
    u0, x1 = 0.5, 1.5          # the operating value of prod.in2 is x2(0)
    np.testing.assert_allclose(A, [[0, 1], [-u0 - 1, 0]], atol=1e-8)
    np.testing.assert_allclose(Bm, [[0], [-x1]], atol=1e-8)
    lin = linearize(path, ["prod.in2"], ["v.out"], u0={"prod.in2": 2.0})
    A, _, _ = _in_order(lin, ["p:x", "v:x"])
    np.testing.assert_allclose(A[1, 0], -2.0 - 1, atol=1e-8)


def test_snapshot_at_a_later_time(tmp_path):
    """--at t: the Jacobian at the simulated state x(t) (read from a run of the same diagram)."""
    spec = _oscillator()
    result = run_spec(tmp_path, spec)
    k = int(np.argmin(np.abs(result.time - 1.0)))
    x1, x2 = result["rec.x1"][k], result["rec.x2"][k]
    lin = linearize(write_diagram(tmp_path, spec, "again.yaml"), ["acc.in1"], ["p.out"], t=1.0)
    A, _, _ = _in_order(lin, ["p:x", "v:x"])
    np.testing.assert_allclose(A, [[0, 1], [-x2 - 1, -x1]], atol=1e-8)
    lin0 = linearize(write_diagram(tmp_path, spec, "x0.yaml"), ["acc.in1"], ["p.out"],
                     x0={"p": 0.25, "v": -1.0})
    A, _, _ = _in_order(lin0, ["p:x", "v:x"])
    np.testing.assert_allclose(A, [[0, 1], [1.0 - 1, -0.25]], atol=1e-8)


def test_product_block_jacobians():
    lin = linearize_block("math.product", {"ops": "*/"}, u0={"in1": 2.0, "in2": 4.0})
    assert lin.nstates == 0
    np.testing.assert_allclose(lin.D, [[1 / 4, -2 / 16]], rtol=1e-8)
    lin = linearize_block("math.product", {"ops": "***"}, u0={"in1": 2.0, "in2": 3.0, "in3": -1.0},
                          inputs=["in1", "in3"])
    np.testing.assert_allclose(lin.D, [[3 * -1, 2 * 3]], rtol=1e-8)


def test_motor_block_alone_is_the_thesis_tf():
    lin = linearize_block("motor.dc", {}, inputs=["voltage"], outputs=["angle"])
    np.testing.assert_allclose(response(lin, W), response(thesis_motor(), W), rtol=1e-6)


def test_discrete_pd_block_update_map():
    """x[k+1] = e, u = kp e + kd (e - x)/T: A = 0, B = 1, C = -kd/T, D = kp + kd/T."""
    kp, kd, T = 3.0, 0.2, 0.1
    lin = linearize_block("control.pd_discrete", {"kp": kp, "kd": kd, "sample_time": T}, inputs=["in"])
    assert lin.dt == pytest.approx(T)
    np.testing.assert_allclose([lin.A[0, 0], lin.B[0, 0], lin.C[0, 0], lin.D[0, 0]],
                               [0, 1, -kd / T, kp + kd / T], atol=1e-8)


@pytest.mark.parametrize("inputs, outputs, kwargs, message", [
    (["nomotor.voltage"], ["motor.angle"], {}, "no block 'nomotor'"),
    (["motor.volts"], ["motor.angle"], {}, "no port 'volts'"),
    (["motor"], ["motor.angle"], {}, "block.port"),
    (["motor.voltage"], ["motor.angle"], {"x0": [1, 2]}, "x0 needs"),
    (["motor.voltage"], ["motor.angle"], {"x0": {"ref": 1}}, "no continuous state"),
    (["rec.angle"], ["motor.angle"], {}, "recorder"),
    ([], ["motor.angle"], {}, "at least one"),
])
def test_bad_requests(inputs, outputs, kwargs, message):
    with pytest.raises(DiagramError, match=message):
        linearize("motor_pid", inputs, outputs, **kwargs)


def test_knee_plant_linearized_by_the_paper_coefficients():
    """Eq. (25) at the hanging leg: 0.2864 th2'' = u - 0.8908 g sin(th2) -> 1/(0.2864 s^2 + 0.8908 g).

    The paper's H(s) = 3.492/s^2 = 1/(0.2864 s^2) keeps only the inertia: eqs. (21)-(23)
    move the gravity and thigh terms into the disturbance d.  With the leg horizontal the
    gravity term has no slope, and the linearization is H(s) itself.
    """
    g = 9.8
    lin = linearize_block("plant.knee_swing", {}, inputs=["torque"], outputs=["leg_angle"], x0=[0.0, 0.0])
    s = ct.tf("s")
    np.testing.assert_allclose(response(lin, W), response(1 / (0.2864 * s**2 + 0.8908 * g), W), rtol=2e-3)
    flat = linearize_block("plant.knee_swing", {}, inputs=["torque"], outputs=["leg_angle"],
                           x0=[np.pi / 2, 0.0])
    np.testing.assert_allclose(response(flat, W), response(3.492 / s**2, W), rtol=2e-3)
