"""PD/PID design by the angle and magnitude conditions: the knee paper's numbers and python-control."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from simwire.analysis import design, design_pd, design_pid, step_metrics_sys
from simwire.errors import DiagramError

T = 1 / 69.9


@pytest.fixture(scope="module")
def paper():
    return design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh",
                  formulas="paper")


def test_paper_gains(paper):
    """Paper: Ko = 314, Kt = 8 (rounded)."""
    assert paper.gains["Ko"] == pytest.approx(314.6, abs=0.5)
    assert paper.gains["Kt"] == pytest.approx(8.27, abs=0.05)
    assert paper.gains["kp"] == paper.gains["Ko"] and paper.gains["kd"] == paper.gains["Kt"]


def test_paper_closed_loop_eq33(paper):
    """G(z) = 0.096101 (z+3.732)(z-0.6475)(z+0.2679) / ((z-0.102)(z-0.6918 -+ 0.3624j))."""
    poles = sorted(paper.poles, key=lambda p: (p.real, p.imag))
    np.testing.assert_allclose([p.real for p in poles], [0.102, 0.6918, 0.6918], atol=5e-4)
    np.testing.assert_allclose(sorted(p.imag for p in poles), [-0.3624, 0, 0.3624], atol=5e-4)
    np.testing.assert_allclose(sorted(paper.zeros.real), [-3.732, -0.2679, 0.6475], atol=5e-4)
    assert paper.gain == pytest.approx(0.096101, abs=5e-5)


def test_paper_step_overshoot(paper):
    """Paper: 41.8 % overshoot (larger than the 20 % asked: the double pole at z = 1)."""
    assert paper.step.overshoot == pytest.approx(41.8, abs=0.3)
    info = ct.step_info(paper.closed_loop)
    assert paper.step.overshoot == pytest.approx(info["Overshoot"], abs=1e-9)


def test_paper_gains_close_an_independent_loop(paper):
    """D(z) = Ko + Kt (1 - z^-1)/T with the plant sampled by python-control: poles at the spec."""
    Ko, Kt = paper.gains["Ko"], paper.gains["Kt"]
    z = ct.tf([1, 0], [1], T)
    D = Ko + Kt * (1 - 1 / z) / T
    H = ct.sample_system(ct.tf([3.492], [1, 0, 0]), T, "foh")
    poles = ct.feedback(D * H, 1).poles()
    assert np.min(np.abs(poles - paper.spec.z)) < 1e-8
    # the paper's rounded gains put the poles near, not at, the design point
    rounded = ct.feedback((314 + 8 * (1 - 1 / z) / T) * H, 1).poles()
    assert 1e-3 < np.min(np.abs(rounded - paper.spec.z)) < 0.02


def test_standard_formulas_give_nearly_the_same_design():
    d = design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt=T, hold="foh", formulas="standard")
    assert d.gains["Ko"] == pytest.approx(314.86, abs=0.05)   # Nise's 1.768 instead of 1.76
    assert d.gains["Kt"] == pytest.approx(8.272, abs=0.005)


@pytest.mark.parametrize("plant", ["1/(s*(s+2))", "10/(s*(s+1)*(s+5))", "3.492/s^2"])
def test_continuous_pd_puts_a_pole_at_the_design_point(plant):
    d = design(plant, "pd", overshoot=10, rise_time=0.5, formulas="standard")
    P = ct.tf(d.plant.num, d.plant.den)
    C = ct.tf([d.gains["kd"], d.gains["kp"]], [1])   # kp + kd s, built here
    poles = ct.feedback(C * P, 1).poles()
    assert np.min(np.abs(poles - d.spec.s)) < 1e-8 * abs(d.spec.s)


def test_continuous_pid_puts_a_pole_at_the_design_point():
    d = design("1/(s*(s+2))", "pid", overshoot=10, rise_time=0.5, formulas="standard")
    kp, ki, kd = d.gains["kp"], d.gains["ki"], d.gains["kd"]
    s = ct.tf("s")
    poles = ct.feedback((kp + ki / s + kd * s) * ct.tf([1], [1, 2, 0]), 1).poles()
    assert np.min(np.abs(poles - d.spec.s)) < 1e-8 * abs(d.spec.s)
    assert d.integral_zero == pytest.approx(0.1 * d.spec.s.real)
    assert ki > 0 and kp > 0 and kd > 0


def test_discrete_pid_in_the_pid_discrete_form():
    """kp + ki T z/(z-1) + kd (1 - z^-1)/T (the control.pid_discrete block) closes at the pole."""
    d = design("3.492/s^2", "pid", overshoot=20, rise_time=0.041, dt=T, hold="foh")
    kp, ki, kd = d.gains["kp"], d.gains["ki"], d.gains["kd"]
    z = ct.tf([1, 0], [1], T)
    C = kp + ki * T * z / (z - 1) + kd * (1 - 1 / z) / T
    H = ct.sample_system(ct.tf([3.492], [1, 0, 0]), T, "foh")
    poles = ct.feedback(C * H, 1).poles()
    assert np.min(np.abs(poles - d.spec.z)) < 1e-8
    assert np.all(np.abs(poles) < 1)
    assert step_metrics_sys(ct.feedback(C * H, 1)).overshoot == pytest.approx(d.step.overshoot, rel=1e-9)


def test_design_point_given_directly():
    point = complex(-2, 2)
    d = design_pd("1/(s*(s+1))", point)
    poles = ct.feedback(ct.tf([d.gains["kd"], d.gains["kp"]], [1]) * ct.tf([1], [1, 1, 0]), 1).poles()
    assert np.min(np.abs(poles - point)) < 1e-10


def test_unreachable_angle_is_reported():
    # four lags of 107 deg each need -113 deg more, and this plant has phase to spare
    # (it needs a lag): a real zero adds between 0 and 180 deg
    with pytest.raises(DiagramError, match="cannot add"):
        design_pd("1/(s+0.1)^4", complex(-1, 3))
    with pytest.raises(DiagramError, match="cannot add"):
        design_pd("10/((s+1)*(s+5))", complex(-2.17, 2.96))
    with pytest.raises(DiagramError, match="real axis"):
        design_pd("1/s^2", -2.0)
    with pytest.raises(DiagramError, match="integral zero"):
        design_pid("1/s^2", complex(-1, 1), integral_zero=0.5)
    with pytest.raises(DiagramError, match="overshoot and rise time"):
        design("1/s^2", "pd")


def test_designing_on_the_printed_h_z_gives_ko_314():
    """Eq. (27) as printed (rounded to 4 digits) moves Ko from 314.6 to 314.0: the paper's 314."""
    d = design("1.191e-4*(z+3.73)*(z+0.27)/(z-1)^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9")
    assert d.gains["Ko"] == pytest.approx(314.0, abs=0.1)
    assert d.gains["Kt"] == pytest.approx(8.26, abs=0.01)
    with pytest.raises(DiagramError, match="differs"):
        design(ct.tf([1], [1, -1], 0.1), "pd", overshoot=20, rise_time=0.5, dt=0.2)
