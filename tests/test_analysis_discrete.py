"""c2d against the paper's eq. (27) and textbook closed forms."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from simwire.analysis import c2d, parse_tf, zpk
from simwire.errors import DiagramError

T = 1 / 69.9


def value(sys, z):
    return np.polyval(sys.num[0][0], z) / np.polyval(sys.den[0][0], z)


def test_foh_reproduces_paper_eq27():
    """H(s) = 3.492/s^2, first-order hold, T = 1/69.9: 1.191e-4 (z+3.73)(z+0.27)/(z-1)^2."""
    Hz = c2d("3.492/s^2", "1/69.9", "foh")
    zeros, poles, gain = zpk(Hz)
    assert Hz.dt == pytest.approx(T)
    assert gain == pytest.approx(1.191e-4, abs=0.0005e-4)
    np.testing.assert_allclose(sorted(zeros.real), [-3.73, -0.27], atol=0.005)
    np.testing.assert_allclose(poles, [1, 1], atol=1e-6)
    # the triangle hold of K/s^2 in closed form: K T^2/6 (z^2 + 4 z + 1)/(z - 1)^2
    np.testing.assert_allclose(Hz.num[0][0], 3.492 * T**2 / 6 * np.array([1, 4, 1]), rtol=1e-10)
    np.testing.assert_allclose(sorted(zeros.real), [-2 - np.sqrt(3), -2 + np.sqrt(3)], rtol=1e-10)


def test_paper_text_sample_time_does_not_give_its_gain():
    """The text says T = 1/69 s; that gives 1.222e-4, not the printed 1.191e-4 (T = 1/69.9)."""
    _z, _p, gain = zpk(c2d("3.492/s^2", 1 / 69, "foh"))
    assert gain == pytest.approx(3.492 / 69**2 / 6, rel=1e-10)
    assert abs(gain - 1.191e-4) > 2e-6


@pytest.mark.parametrize("method, closed_form", [
    # 1/s^2: zoh T^2 (z+1) / (2 (z-1)^2); tustin (T/2)^2 (z+1)^2/(z-1)^2
    ("zoh", lambda z, h: h**2 * (z + 1) / (2 * (z - 1)**2)),
    ("tustin", lambda z, h: (h / 2)**2 * (z + 1)**2 / (z - 1)**2),
    # matched: zeros at infinity but one to -1, low-frequency gain matched
    ("matched", lambda z, h: h**2 / 2 * (z + 1) / (z - 1)**2),
])
def test_double_integrator_closed_forms(method, closed_form):
    h = 0.05
    Hz = c2d(parse_tf("1/s^2"), h, method)
    for z in (0.3 + 0.4j, -0.5, 2.0 + 1j):
        assert value(Hz, z) == pytest.approx(closed_form(z, h), rel=1e-10)


def test_matched_first_order_lag():
    """a/(s+a) matched: (1 - e^{-aT})/(z - e^{-aT}), DC gain 1."""
    a, h = 3.0, 0.1
    Hz = c2d(ct.tf([a], [1, a]), h, "matched")
    p = np.exp(-a * h)
    for z in (0.2j, 1.5):
        assert value(Hz, z) == pytest.approx((1 - p) / (z - p), rel=1e-12)


def test_zoh_of_state_space_keeps_the_type():
    sys = ct.ss([[0, 1], [-2, -3]], [[0], [1]], [[1, 0]], 0)
    d = c2d(sys, 0.1, "zoh")
    assert isinstance(d, ct.StateSpace) and d.dt == 0.1
    np.testing.assert_allclose(sorted(np.abs(d.poles())), sorted(np.exp([-0.2, -0.1])), rtol=1e-12)


def test_bad_arguments():
    with pytest.raises(DiagramError, match="unknown method"):
        c2d("1/s", 0.1, "magic")
    with pytest.raises(DiagramError, match="already discrete"):
        c2d(ct.tf([1], [1, -0.5], 0.1), 0.1)
    with pytest.raises(DiagramError, match="sample time"):
        c2d("1/s", 0)
