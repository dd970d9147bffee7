"""Unit conversions (simwire.units) against hand-written reference values."""

import math

import numpy as np
import pytest

from simwire.block import registry
from simwire.errors import DiagramError
from simwire.units import (Conversion, connection_problem, conversion, dimension, factor, fmi_base_unit,
                           is_known, known_units, parse_spec)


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
    ("degC->K", -273.15, 0.0),
    ("K->degF", 0.0, -459.67),
    ("mNm->N.m", 250.0, 0.25),
    ("kg*m2->g*cm^2", 1.0, 1e7),            # 1 kg = 1e3 g, 1 m^2 = 1e4 cm^2
    ("rev->deg", 1.0, 360.0),
    ("kohm->Ohm", 2.2, 2200.0),
    ("%->1", 50.0, 0.5),
    ("h->s", 1.5, 5400.0),
    ("us->ms", 250.0, 0.25),
    ("lb->kg", 2.0, 0.90718474),            # pint's own units work too: 1 lb = 0.45359237 kg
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
    assert dimension("deg") == dimension("rad") == dimension("rev") == "[angle]"
    assert dimension("N*m") == dimension("Nm") == dimension("N.m") == "[mass] * [length] ** 2 / [time] ** 2"
    assert dimension("1") == dimension("%") == "dimensionless"
    assert parse_spec("deg/s->rad/s") == ("deg/s", "rad/s")


def test_the_radian_is_a_base_dimension():
    # pint's radian is dimensionless; simwire's (and FMI's) is not: an angle is no number
    # and an angular speed no frequency, so rpm never silently becomes Hz
    assert dimension("rad/s") == "[angle] / [time]" != dimension("1/s") == dimension("Hz") == "1 / [time]"
    assert dimension("rad") != dimension("1")
    with pytest.raises(DiagramError, match=r"cannot convert 'rpm' \(\[angle\] / \[time\]\) to 'Hz'"):
        conversion("rpm->Hz")
    with pytest.raises(DiagramError, match="cannot convert"):
        factor("rad", "1")
    assert "cannot connect a.y (rad/s, [angle] / [time]) to b.u (1/s, 1 / [time])" in \
        connection_problem("a.y", "rad/s", "b.u", "1/s")
    # an angle leaves a quantity only through a unit that says so: (V*s/rad) * (rad/s) = V
    assert dimension("V*s/rad") == "[mass] * [length] ** 2 / [time] ** 2 / [current] / [angle]"


def test_every_unit_simwire_names_is_known():
    for unit in known_units():
        assert is_known(unit), unit
        dimension(unit)


def test_every_unit_a_registered_block_declares_is_known():
    declared = {}
    for name, cls in registry().items():
        for item in cls.inputs + cls.output_ports + cls.params + cls.states:
            if getattr(item, "unit", None):
                declared.setdefault(item.unit, f"{name}.{item.name}")
    assert {"N*m", "V*s/rad", "N*m*s/rad", "N*m/A", "kg*m^2", "ohm"} <= set(declared)  # the loop saw them
    unknown = {unit: where for unit, where in declared.items() if not is_known(unit)}
    assert not unknown, f"units the registry does not know: {unknown}"


# SI by hand: N = kg m s^-2; V = W/A = (N m/s)/A; ohm = V/A; 1 rpm = 2 pi rad / 60 s;
# 1 deg = pi/180 rad; degC: T_K = T_C + 273.15; 1 in = 0.0254 m
@pytest.mark.parametrize("unit, exponents, scale, offset", [
    ("N*m", {"kg": 1, "m": 2, "s": -2}, 1.0, 0.0),
    ("Nm", {"kg": 1, "m": 2, "s": -2}, 1.0, 0.0),
    ("V", {"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0, 0.0),
    ("ohm", {"kg": 1, "m": 2, "s": -3, "A": -2}, 1.0, 0.0),
    ("kohm", {"kg": 1, "m": 2, "s": -3, "A": -2}, 1e3, 0.0),
    ("rpm", {"rad": 1, "s": -1}, 2 * math.pi / 60, 0.0),
    ("deg", {"rad": 1}, math.pi / 180, 0.0),
    ("V*s/rad", {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}, 1.0, 0.0),
    ("degC", {"K": 1}, 1.0, 273.15),
    ("mm/s^2", {"m": 1, "s": -2}, 1e-3, 0.0),
    ("1", {}, 1.0, 0.0),
])
def test_fmi_base_units_against_si_by_hand(unit, exponents, scale, offset):
    base = fmi_base_unit(unit)
    assert base.exponents == exponents
    assert base.factor == pytest.approx(scale, rel=1e-15)
    assert base.offset == pytest.approx(offset, rel=1e-15)


def test_fmi_base_unit_of_unknown_text_is_none():
    assert fmi_base_unit("ticks") is None and fmi_base_unit("") is None


def test_units_are_never_evaluated_as_python():
    for text in ("__import__('os').system('true')", "().__class__", "1 if True else 2"):
        assert not is_known(text), text
        with pytest.raises(DiagramError, match="unknown unit"):
            dimension(text)


@pytest.mark.parametrize("spec, words", [
    ("furlongz->m", ["unknown unit 'furlongz'", "furlongz->m"]),
    ("rpn->rad/s", ["unknown unit 'rpn'; did you mean rpm"]),
    ("deg->m", ["cannot convert", "[angle]", "[length]"]),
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


def test_connection_problem_by_dimension_and_scale():
    assert connection_problem("a.y", "N*m", "b.u", "Nm") is None
    assert connection_problem("a.y", "kg.m2", "b.u", "kg*m^2") is None
    assert connection_problem("a.y", "ticks", "b.u", "ticks") is None          # unknown, but the same text
    assert "does not know the unit 'ticks'" in connection_problem("a.y", "ticks", "b.u", "tick")
    assert "x degC = (1 x + 273.15) K" in connection_problem("a.y", "degC", "b.u", "K")
    assert "1 mm = 0.001 m" in connection_problem("a.y", "mm", "b.u", "m")
