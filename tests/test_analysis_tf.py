"""Transfer functions from expressions: values against python-control, and safe rejection."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from simwire.analysis import format_zpk, parse_tf, zpk
from simwire.errors import DiagramError

T = 1 / 69.9


def same(a, b, points=(0.3j, 1 + 2j, 5.0, -0.7 + 0.1j)):
    """Equal as functions (realization independent) at a few complex points."""
    for p in points:
        va = np.polyval(a.num[0][0], p) / np.polyval(a.den[0][0], p)
        vb = np.polyval(b.num[0][0], p) / np.polyval(b.den[0][0], p)
        assert va == pytest.approx(vb, rel=1e-12)
    assert a.dt == pytest.approx(b.dt, rel=1e-15)  # "1/69.9" is exact: 10/699


@pytest.mark.parametrize("text, expected", [
    ("3.492/s^2", lambda s: 3.492 / s**2),
    ("(s+1)/(s^2+2*s+5)", lambda s: (s + 1) / (s**2 + 2 * s + 5)),
    ("0.633/(s*((0.1*s+1e-4)*(12e-3*s+0.3)+0.633**2))",
     lambda s: 0.633 / (s * ((0.1 * s + 1e-4) * (12e-3 * s + 0.3) + 0.633**2))),
    ("-2*(s-3)/(s+4)^3", lambda s: -2 * (s - 3) / (s + 4)**3),
    ("1/s + 1/(s+1)", lambda s: 1 / s + 1 / (s + 1)),
    ("2*pi/(s+e)", lambda s: 2 * np.pi / (s + np.e)),
])
def test_continuous_expressions_equal_python_control(text, expected):
    same(parse_tf(text), expected(ct.tf("s")))


def test_paper_discrete_plant_with_sample_time_expression():
    H = parse_tf("1.191e-4*(z+3.73)*(z+0.27)/(z-1)^2", dt="1/69.9")
    z = ct.tf([1, 0], [1], T)
    same(H, 1.191e-4 * (z + 3.73) * (z + 0.27) / (z - 1)**2)
    zeros, poles, gain = zpk(H)
    assert gain == pytest.approx(1.191e-4)
    np.testing.assert_allclose(sorted(zeros.real), [-3.73, -0.27])
    np.testing.assert_allclose(poles, [1, 1])
    assert format_zpk(H) == "0.0001191 (z+3.73) (z+0.27) / (z-1)^2"


def test_negative_powers_and_names_give_the_paper_pd():
    """Eq. (28): Ko + Kt (1 - z^-1)/T = ((Ko T + Kt) z - Kt) / (T z)."""
    D = parse_tf("Ko + Kt*(1 - z^-1)/T", dt=T, names={"Ko": 314, "Kt": 8, "T": T})
    same(D, ct.tf([314 * T + 8, -8], [T, 0], T))


@pytest.mark.parametrize("text", [
    "__import__('os').system('true')", "open('x')", "s.real", "lambda: 1", "s if 1 else 2",
    "[1, 2]", "'s'", "1j*s", "True", "s(s+1)", "s @ s", "s // 2", "s % 2", "s**s", "2^0.5",
    "s^100000", "1/(s-s)", "s + z", "x + 1", "", "   ", "(s+1", "1/0", "s and 1", "-s < 1",
    "s" * 3000, "(((s+1)^64)^64)^64", "(s+1)^60*(s+1)^60*(s+1)^60*(s+1)^60",
])
def test_rejects_unsafe_or_invalid_input(text):
    with pytest.raises(DiagramError, match="transfer function|expression"):
        parse_tf(text)


def test_variable_and_sample_time_must_agree():
    with pytest.raises(DiagramError, match="give its sample time"):
        parse_tf("z/(z-1)")
    with pytest.raises(DiagramError, match="continuous"):
        parse_tf("1/s", dt=0.1)
    with pytest.raises(DiagramError, match="sample time"):
        parse_tf("z", dt=-1)
    with pytest.raises(DiagramError):
        parse_tf(3.0)
