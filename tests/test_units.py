"""Unit conversions (simwire.units) against hand-written reference values."""

import math

import numpy as np
import pytest

from simwire.errors import DiagramError
from simwire.units import Conversion, conversion, dimension, factor, parse_spec


@pytest.mark.parametrize("spec, x, expected", [
    ("deg->rad", 180.0, math.pi),
    ("rad->deg", math.pi / 2, 90.0),
    ("cm->m", 250.0, 2.5),
    ("mm->m", 12.0, 0.012),
    ("m->mm", 0.25, 250.0),
    ("deg/s->rad/s", 90.0, math.pi / 2),
    ("rpm->rad/s", 30.0, math.pi),          # 30 rev/min = 0.5 rev/s = pi rad/s
    ("rad/s->rpm", 2 * math.pi, 60.0),
    ("km/h->m/s", 36.0, 10.0),
    ("degC->K", 25.0, 298.15),
    ("degF->degC", 212.0, 100.0),
    ("N*mm->Nm", 1500.0, 1.5),
])
def test_conversion_values(spec, x, expected):
    assert conversion(spec)(x) == pytest.approx(expected, rel=1e-12)


def test_conversion_is_a_scale_offset_pair_and_applies_to_arrays():
    scale, offset = conversion("degC->K")
    assert (scale, offset) == pytest.approx((1.0, 273.15))
    conv = conversion(" deg -> rad ")                    # spaces are allowed
    assert isinstance(conv, Conversion)
    np.testing.assert_allclose(conv(np.array([0.0, 90.0, -45.0])), np.radians([0.0, 90.0, -45.0]))


def test_factor_matches_conversion_and_inverts():
    assert factor("cm", "m") == pytest.approx(0.01)
    assert factor("rpm", "rad/s") == pytest.approx(2 * math.pi / 60)
    assert factor("deg", "rad") * factor("rad", "deg") == pytest.approx(1.0)
    assert factor("m", "m") == 1.0


def test_dimension_and_parse_spec():
    assert dimension("deg") == dimension("rad") == "angle"
    assert parse_spec("deg/s->rad/s") == ("deg/s", "rad/s")


@pytest.mark.parametrize("spec, words", [
    ("furlong->m", ["unknown unit 'furlong'", "furlong->m"]),
    ("deg->m", ["cannot convert", "angle", "length"]),
    ("Deg->rad", ["did you mean deg"]),
    ("deg", ["FROM->TO"]),
    ("deg->", ["FROM->TO"]),
])
def test_bad_specs_raise_diagram_error(spec, words):
    with pytest.raises(DiagramError) as info:
        conversion(spec)
    for word in words:
        assert word in str(info.value)


def test_factor_refuses_offset_conversions():
    with pytest.raises(DiagramError, match="offset"):
        factor("degC", "K")
    with pytest.raises(DiagramError, match="cannot convert"):
        factor("N", "Nm")
