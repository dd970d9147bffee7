"""Step metrics against control.step_info (continuous and discrete) and closed forms."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from simwire.analysis import step_metrics, step_metrics_sys


SYSTEMS = [ct.tf([4], [1, 1.2, 4]), ct.tf([2, 3], [1, 2, 3]), ct.tf([1], [1, 3, 3, 1])]


@pytest.mark.parametrize("sys", SYSTEMS)
def test_continuous_against_step_info(sys):
    t = np.linspace(0, 20, 8001)
    m = step_metrics_sys(sys, t)
    info = ct.step_info(sys, t)
    dt = t[1]
    assert m.overshoot == pytest.approx(info["Overshoot"], abs=1e-3)
    assert m.rise_time == pytest.approx(info["RiseTime"], abs=dt)
    assert m.settling_time == pytest.approx(info["SettlingTime"], abs=dt)
    assert m.peak == pytest.approx(info["Peak"], rel=1e-9)
    assert m.peak_time == pytest.approx(info["PeakTime"], abs=1e-12)
    assert m.steady_state == pytest.approx(info["SteadyStateValue"], rel=1e-12)
    info90 = ct.step_info(sys, t, RiseTimeLimits=(0.0, 0.9))
    assert m.rise_time_0_90 == pytest.approx(info90["RiseTime"], abs=dt)


def test_discrete_against_step_info():
    T = 0.05
    sys = ct.sample_system(ct.tf([4], [1, 1.2, 4]), T, "zoh")
    m = step_metrics_sys(sys)
    info = ct.step_info(sys)
    for ours, theirs in ((m.overshoot, "Overshoot"), (m.rise_time, "RiseTime"),
                         (m.settling_time, "SettlingTime"), (m.peak, "Peak"), (m.peak_time, "PeakTime")):
        assert ours == pytest.approx(info[theirs], rel=1e-9)
    assert m.rise_time_0_90 == pytest.approx(ct.step_info(sys, RiseTimeLimits=(0, 0.9))["RiseTime"], rel=1e-9)


def test_second_order_closed_forms():
    zeta, wn = 0.3, 2.0
    t = np.linspace(0, 15, 150001)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = step_metrics(t, 2.0 * y + 1.0, y_final=3.0)   # a step from 1 to 3
    assert m.overshoot == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-6)
    assert m.peak_time == pytest.approx(math.pi / wd, abs=1e-4)
    assert m.peak == pytest.approx(1 + 2 * (1 + math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))), rel=1e-8)
    assert m.initial == 1.0 and m.steady_state == 3.0


def test_falling_step_and_errors():
    t = np.linspace(0, 10, 10001)
    m = step_metrics(t, -(1 - np.exp(-t)))
    assert m.overshoot == 0
    assert m.rise_time == pytest.approx(math.log(9), abs=1e-3)   # e^-t from 0.9 to 0.1
    from simwire.errors import DiagramError
    with pytest.raises(DiagramError):
        step_metrics(t, np.zeros_like(t))
    with pytest.raises(DiagramError):
        step_metrics_sys(ct.tf([1], [1, 0]))
