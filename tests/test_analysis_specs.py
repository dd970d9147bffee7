"""Dominant-pole specs: the paper's eqs. (29)-(32) and the standard formulas."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from simwire.analysis import dominant_pole, normalized_rise_time, zeta_from_overshoot
from simwire.errors import DiagramError

T = 1 / 69.9


def test_paper_spec_numbers():
    """20 % overshoot, 0.041 s rise time, T = 1/69.9: the pole of eq. (33), 0.6918 +- 0.3624j."""
    spec = dominant_pole(20, 0.041, T="1/69.9", formulas="paper")
    ln = math.log(0.2)
    zeta = math.sqrt(ln**2 / (math.pi**2 + ln**2))                      # eq. (29) by hand
    w = (1.76 * zeta**3 - 0.417 * zeta**2 + 1.039 * zeta + 1) / 0.041   # eq. (30) by hand
    assert spec.zeta == pytest.approx(zeta, rel=1e-14) and spec.zeta == pytest.approx(0.4559, abs=1e-4)
    assert spec.wn == pytest.approx(w, rel=1e-14) and spec.wn == pytest.approx(37.90, abs=0.01)
    # eq. (31) uses the w of eq. (30) as the natural frequency
    assert spec.s == pytest.approx(complex(-zeta * w, w * math.sqrt(1 - zeta**2)), rel=1e-14)
    assert spec.z.real == pytest.approx(0.6918, abs=1e-4)   # eq. (33)'s dominant poles
    assert spec.z.imag == pytest.approx(0.3624, abs=1e-4)
    assert abs(spec.z) == pytest.approx(math.exp(-zeta * w * T), rel=1e-12)


def test_zeta_formulas_agree_and_give_the_overshoot():
    for os_ in (1, 5, 20, 50, 90):
        z_paper = zeta_from_overshoot(os_, "paper")
        assert z_paper == pytest.approx(zeta_from_overshoot(os_, "standard"), rel=1e-14)
        # independent: the overshoot of 1/(s^2 + 2 zeta s + 1) simulated by python-control
        info = ct.step_info(ct.tf([1], [1, 2 * z_paper, 1]), np.linspace(0, 10, 10001))
        assert info["Overshoot"] == pytest.approx(os_, rel=1e-3)


@pytest.mark.parametrize("zeta", [0.2, 0.4559, 0.6, 0.8])
def test_rise_time_models_against_the_simulated_second_order_step(zeta):
    t = np.linspace(0, 10, 20001)
    y = np.squeeze(ct.step_response(ct.tf([1], [1, 2 * zeta, 1]), t).outputs)
    t10, t90 = (np.interp(level, y[: np.argmax(y > 0.95)], t[: np.argmax(y > 0.95)]) for level in (0.1, 0.9))
    t100 = t[np.argmax(y >= 1.0)]
    assert normalized_rise_time(zeta, "exact") == pytest.approx(t90 - t10, rel=1e-5)
    assert normalized_rise_time(zeta, "nise") == pytest.approx(t90 - t10, rel=0.02)
    assert normalized_rise_time(zeta, "paper") == pytest.approx(t90 - t10, rel=0.025)
    assert normalized_rise_time(zeta, "0-100") == pytest.approx(t100, abs=t[1])  # first sample at or past 1
    assert normalized_rise_time(zeta, "franklin") == 1.8


def test_standard_formulas_default_to_nise():
    spec = dominant_pole(20, 0.041, formulas="standard")
    zeta = -math.log(0.2) / math.sqrt(math.pi**2 + math.log(0.2)**2)
    assert spec.rise == "nise" and spec.z is None
    assert spec.wn == pytest.approx((1.768 * zeta**3 - 0.417 * zeta**2 + 1.039 * zeta + 1) / 0.041)
    assert dominant_pole(20, 0.041, formulas="standard", rise="franklin").wn == pytest.approx(1.8 / 0.041)


@pytest.mark.parametrize("kwargs, message", [
    ({"overshoot": 0, "rise_time": 0.04}, "overshoot"),
    ({"overshoot": 120, "rise_time": 0.04}, "overshoot"),
    ({"overshoot": 20, "rise_time": -1}, "rise time"),
    ({"overshoot": 20, "rise_time": 0.04, "formulas": "mine"}, "formulas"),
    ({"overshoot": 20, "rise_time": 0.04, "rise": "guess"}, "rise-time model"),
    ({"overshoot": 20, "rise_time": 0.001, "T": 0.1}, "too long"),
])
def test_bad_specs(kwargs, message):
    with pytest.raises(DiagramError, match=message):
        dominant_pole(**kwargs)
