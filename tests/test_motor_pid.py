"""The default diagram against python-control: the thesis's DC motor with its PID."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from simwire.compiler import compile
from simwire.diagram import load_diagram

from conftest import DIAGRAMS

J, B, KM, KB, R, L = 0.1, 1e-4, 0.633, 0.633, 0.3, 12e-3
KP, KI, KD, N = 9.5059, 55.3120, 0.4084, 1000.0


def closed_loop():
    """Unity feedback of the thesis's eq. (3.85) motor and the filtered PID, built independently."""
    s = ct.tf("s")
    motor = KM / (s * ((J * s + B) * (L * s + R) + KM * KB))
    pid = KP + KI / s + KD * s / (1 + s / N)
    return ct.feedback(pid * motor, 1)


@pytest.fixture(scope="module")
def result():
    return compile(load_diagram(DIAGRAMS / "motor_pid.yaml")).run()


def test_step_response_equals_python_control(result):
    assert result.meta["step"] == 1e-4 and result.meta["solver"] == "rk4"
    ref = ct.step_response(closed_loop(), result.time)
    assert np.max(np.abs(result["rec.angle"] - ref.outputs)) < 1e-6


def test_overshoot_matches_step_info(result):
    y, t = result["rec.angle"], result.time
    overshoot = 100 * (y.max() - y[-1]) / y[-1]
    info = ct.step_info(closed_loop())
    assert overshoot == pytest.approx(info["Overshoot"], abs=0.05)
    assert 53.0 < overshoot < 54.5  # ~53 % (the thesis's ideal PID: 53.2 %)
    assert t[np.argmax(y)] == pytest.approx(info["PeakTime"], abs=2e-3)


def test_controller_output_equals_python_control(result):
    """The PID's output (motor voltage) is the closed loop from r to u."""
    s = ct.tf("s")
    motor = KM / (s * ((J * s + B) * (L * s + R) + KM * KB))
    pid = KP + KI / s + KD * s / (1 + s / N)
    r_to_u = ct.feedback(pid, motor)
    ref = ct.step_response(r_to_u, result.time)
    assert np.max(np.abs(result["rec.voltage"] - ref.outputs)) < 1e-5 * np.max(np.abs(ref.outputs))
