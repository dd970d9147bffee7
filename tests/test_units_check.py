"""The compile-time unit check by dimension, math.unit_convert on both engines, and units
in and out of FMUs (issue 14, item 1).

Expected values are analytic: 1 rad/s = 60 / (2 pi) rpm, T_K = T_C + 273.15,
T_K = (T_F + 459.67) * 5/9, and SI base units written out by hand.
"""

from __future__ import annotations

import math
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.compiler import compile as compile_model
from simwire.compiler import compile_graph
from simwire.diagram import load_diagram
from simwire.errors import DiagramError

from conftest import DIAGRAMS, compile_spec, diagram_problems, line_of, one, run_both_engines
from conftest import write_text_diagram as write
from fmu_fixtures import fmus, model_description_2, platform_dir, write_fmu  # noqa: F401 - fmus: a fixture

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

MOTOR = """\
name: units
time: {stop: 0.2, step: 1e-3, solver: rk4}
blocks:
  v:     {type: source.step, time: 0.0, initial: 1.5, final: 1.5}
  motor: {type: motor.dc}
  conv:  CONV
  rec:   {type: sink.recorder}
connect:
  - v.out -> motor.voltage
  - motor.speed -> rec.speed
  - motor.SIGNAL -> conv.in   # the checked wire
  - conv.out -> rec.conv
"""


def motor(tmp_path, conv, signal="speed"):
    return write(tmp_path, MOTOR.replace("CONV", conv).replace("SIGNAL", signal))


def chain(tmp_path, first, second):
    """``u -> a -> b -> rec``: two unit conversions whose units meet at ``a.out -> b.in``."""
    return write(tmp_path, f"""\
        name: chain
        time: {{stop: 0.01, step: 1e-3}}
        blocks:
          u:   {{type: source.constant, value: 2.0}}
          a:   {first}
          b:   {second}
          rec: {{type: sink.recorder}}
        connect:
          - u.out -> a.in
          - a.out -> b.in   # the checked wire
          - b.out -> rec.y
        """)


# ----------------------------------------------------------------------------- the check
def test_aliases_of_one_unit_connect(tmp_path):
    # motor.torque is declared in N*m; Nm and N.m are the same unit (string compare refused it)
    for spelling in ("Nm", "N.m", "N*m"):
        path = motor(tmp_path, f"{{type: math.unit_convert, from: '{spelling}', to: mNm}}", "torque")
        compile_model(load_diagram(path))
    compile_model(load_diagram(chain(tmp_path, "{type: math.unit_convert, from: kg*m2, to: kg*m2}",
                                     "{type: math.unit_convert, from: kg.m^2, to: g*cm^2}")))


def test_same_dimension_other_scale_is_an_error_with_the_fix(tmp_path):
    path = motor(tmp_path, "{type: math.unit_convert, from: rpm, to: rpm}")
    p = one(diagram_problems(path), "unit mismatch")
    assert "motor.speed is in rad/s, but conv.in expects rpm" in p.message
    assert f"both [angle] / [time]: 1 rad/s = {60 / (2 * math.pi):.6g} rpm)" in p.message
    assert "{type: math.unit_convert, from: rad/s, to: rpm}" in p.message
    assert (p.where.file, p.where.line, p.where.block, p.where.port) == \
        (str(path), line_of(path, "the checked wire"), "conv", "in")


def test_degrees_are_not_radians(tmp_path):
    path = chain(tmp_path, "{type: math.unit_convert, from: rev, to: deg}",
                 "{type: math.unit_convert, from: rad, to: rad}")
    p = one(diagram_problems(path), "unit mismatch")
    assert "a.out is in deg, but b.in expects rad" in p.message
    assert f"1 deg = {math.pi / 180:.6g} rad" in p.message


def test_other_dimensions_name_both_units_and_dimensions(tmp_path):
    path = chain(tmp_path, "{type: math.unit_convert, from: mm, to: m}",
                 "{type: math.unit_convert, from: s, to: ms}")
    p = one(diagram_problems(path), "unit mismatch")
    assert p.message == "unit mismatch: cannot connect a.out (m, [length]) to b.in (s, [time])"
    assert p.where.line == line_of(path, "the checked wire")


def test_an_angle_is_not_a_number(tmp_path):
    path = chain(tmp_path, "{type: math.unit_convert, from: deg, to: rad}",
                 "{type: math.unit_convert, from: 1, to: '%'}")
    assert "cannot connect a.out (rad, [angle]) to b.in (1, dimensionless)" in \
        one(diagram_problems(path), "unit mismatch").message


def test_every_mismatch_is_reported_together(tmp_path):
    path = write(tmp_path, """\
        name: two
        time: {stop: 0.01, step: 1e-3}
        blocks:
          u:   {type: source.constant, value: 2.0}
          a:   {type: math.unit_convert, from: m, to: m}
          b:   {type: math.unit_convert, from: s, to: s}
          c:   {type: math.unit_convert, from: km, to: km}
          rec: {type: sink.recorder}
        connect:
          - u.out -> a.in
          - a.out -> [b.in, c.in]
          - b.out -> rec.b
          - c.out -> rec.c
        """)
    found = diagram_problems(path)
    one(found, "cannot connect a.out (m, [length]) to b.in (s, [time])")
    one(found, "a.out is in m, but c.in expects km")


def test_an_unknown_unit_has_a_hint(tmp_path):
    path = chain(tmp_path, "{type: math.unit_convert, from: m, to: mm}",
                 "{type: math.unit_convert, from: mm, to: rpn}")
    p = one(diagram_problems(path), "unknown unit 'rpn'")
    assert "did you mean rpm" in p.message
    assert p.where.block == "b"


# ----------------------------------------------------------------------------- unit_convert runs
@needs_cc
def test_unit_convert_rad_s_to_rpm_on_both_engines(tmp_path):
    path = motor(tmp_path, "{type: math.unit_convert, from: rad/s, to: rpm}")
    py, nat = run_both_engines(load_diagram(path))
    for result in (py, nat):
        speed, rpm = np.asarray(result["rec.speed"]), np.asarray(result["rec.conv"])
        assert np.max(np.abs(speed)) > 0.1                      # the motor turns: the test sees a value
        np.testing.assert_allclose(rpm, speed * 60 / (2 * math.pi), rtol=1e-14, atol=0)
    np.testing.assert_allclose(np.asarray(py["rec.conv"]), np.asarray(nat["rec.conv"]), rtol=1e-12, atol=1e-12)


@needs_cc
@pytest.mark.parametrize("fuse", [True, False])
@pytest.mark.parametrize("source, target, x, expected", [
    ("degC", "K", 25.0, 298.15),
    ("degF", "K", 212.0, 373.15),                  # (212 + 459.67) * 5/9
    ("K", "degC", 0.0, -273.15),
    ("deg", "rad", 90.0, math.pi / 2),
])
def test_unit_convert_offsets_on_both_engines(tmp_path, fuse, source, target, x, expected):
    path = chain(tmp_path, f"{{type: math.unit_convert, from: {source}, to: {target}}}",
                 f"{{type: math.unit_convert, from: {target}, to: {target}}}")
    path.write_text(path.read_text().replace("value: 2.0", f"value: {x}"))
    py, nat = run_both_engines(load_diagram(path), fuse=fuse)
    for result in (py, nat):
        np.testing.assert_allclose(np.asarray(result["rec.y"]), expected, rtol=1e-13, atol=1e-12)


def test_unit_convert_is_linear_only_without_an_offset(tmp_path):
    # linear fusion takes the rpm conversion as D = 60 / (2 pi); the affine degC -> K stays a block
    graph = compile_graph(load_diagram(chain(tmp_path, "{type: math.unit_convert, from: rad/s, to: rpm}",
                                             "{type: math.unit_convert, from: rpm, to: rpm}")))
    a = graph.blocks["a"]
    np.testing.assert_allclose(a.state_space(a.p)[3], [[60 / (2 * math.pi)]], rtol=1e-15)
    graph = compile_graph(load_diagram(chain(tmp_path, "{type: math.unit_convert, from: degC, to: K}",
                                             "{type: math.unit_convert, from: K, to: K}")))
    a, b = graph.blocks["a"], graph.blocks["b"]
    assert a.state_space(a.p) is None
    np.testing.assert_array_equal(b.state_space(b.p)[3], [[1.0]])


def test_unit_convert_refuses_units_of_two_dimensions(tmp_path):
    path = chain(tmp_path, "{type: math.unit_convert, from: m, to: m}",
                 "{type: math.unit_convert, from: m, to: s}")
    assert "cannot convert 'm' ([length]) to 's' ([time])" in \
        one(diagram_problems(path), "cannot convert").message


# ----------------------------------------------------------------------------- FMUs
def _fmu_with_unit(fmus, unit):
    """The FMI 2.0 lag FMU with its output y declared in ``unit`` (rad in the fixture)."""
    xml = model_description_2()
    assert '<Real unit="rad"/>' in xml
    lib = fmus.library(2)
    name = "lag_" + "".join(c if c.isalnum() else "_" for c in unit) + ".fmu"
    xml = xml.replace('<Real unit="rad"/>', f'<Real unit="{unit}"/>').replace(
        "<UnitDefinitions>", f'<UnitDefinitions><Unit name="{unit}"/>')
    return write_fmu(fmus.folder / name, xml,
                     {f"binaries/{platform_dir(2)}/{lib.name}": lib})


def _lag_into(fmu, conv):
    return {"name": "fmu_units", "time": {"stop": 0.01, "step": 1e-3},
            "blocks": {"u": {"type": "source.constant", "value": 1.0},
                       "lag": {"type": "fmu", "path": str(fmu)}, "conv": conv, "rec": {"type": "sink.recorder"}},
            "connect": ["u.out -> lag.u", "lag.y -> conv.in", "conv.out -> rec.y"]}


def test_fmu_units_take_part_in_the_dimension_check(tmp_path, fmus):
    spec = _lag_into(fmus.lag(2), {"type": "math.unit_convert", "from": "deg", "to": "deg"})
    with pytest.raises(DiagramError, match=r"lag.y is in rad, but conv.in expects deg .*math.unit_convert"):
        compile_spec(tmp_path, spec)
    spec = _lag_into(_fmu_with_unit(fmus, "N.m"), {"type": "math.unit_convert", "from": "N*m", "to": "Nm"})
    compile_spec(tmp_path, spec)                        # Modelica's N.m is simwire's N*m


def test_unknown_fmu_unit_text_matches_only_itself(tmp_path, fmus):
    fmu = _fmu_with_unit(fmus, "ticks")
    spec = _lag_into(fmu, {"type": "math.unit_convert", "from": "rad", "to": "rad"})
    with pytest.raises(DiagramError) as info:
        compile_spec(tmp_path, spec)
    assert "lag.y is in ticks, but conv.in expects rad (simwire does not know the unit 'ticks', " \
           "so only the same unit text matches)" in str(info.value)
    # an input that declares no unit takes it: the compile does not stumble over the text
    spec = _lag_into(fmu, {"type": "math.gain", "k": 2.0})
    compile_spec(tmp_path, spec)


def _unit_definitions(fmu):
    root = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    return {u.get("name"): u.find("BaseUnit") for u in root.find("UnitDefinitions")}


def test_exported_fmu_declares_a_base_unit_for_every_unit(tmp_path):
    from simwire.fmus.export import export_fmu, validate
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "motor.fmu", block="motor", backend="python")
    assert validate(fmu) == []
    units = _unit_definitions(fmu)
    assert {"V", "N*m", "rad", "rad/s", "A", "kg*m^2", "ohm", "H"} <= set(units)
    assert all(base is not None for base in units.values()), units
    # by hand: N*m = kg m^2 s^-2; ohm = V/A = kg m^2 s^-3 A^-2
    assert dict(units["N*m"].attrib) == {"kg": "1", "m": "2", "s": "-2"}
    assert dict(units["ohm"].attrib) == {"kg": "1", "m": "2", "s": "-3", "A": "-2"}
    assert dict(units["rad/s"].attrib) == {"s": "-1", "rad": "1"}


def test_exported_offset_unit_has_its_offset(tmp_path):
    from simwire.fmus.export import export_fmu, validate
    path = chain(tmp_path, "{type: math.unit_convert, from: degC, to: K}",
                 "{type: math.unit_convert, from: K, to: degF}")
    fmu = export_fmu(path, tmp_path / "conv.fmu", block="b", backend="python")
    assert validate(fmu) == []
    units = _unit_definitions(fmu)
    assert dict(units["K"].attrib) == {"K": "1"}
    degf = units["degF"].attrib                           # T_K = 5/9 T_F + 459.67 * 5/9
    assert degf["K"] == "1"
    assert float(degf["factor"]) == pytest.approx(5 / 9, rel=1e-15)
    assert float(degf["offset"]) == pytest.approx(459.67 * 5 / 9, rel=1e-15)
