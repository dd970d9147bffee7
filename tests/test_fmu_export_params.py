"""Both FMU back ends export the same parameters and declare discrete outputs alike.

- Parameters: the C back end lists every parameter the Python back end lists (same names,
  order, start values): initial states (the motor's ``theta0``, a delay's ``initial``),
  sample times, limits.  The only difference is documented: a parameter the C holds as a
  number derived at export (a sample time, an infinite limit that removes a clamp from the
  C, a denominator the C normalizes) is ``causality="calculatedParameter"
  variability="fixed"`` with the exported value, named in the description text, and
  setting it to another value is refused with an error (``templates/fmu_cs_common.c``).
- An initial state set as a start value (fmpy's ``start_values``) changes the C FMU's
  trajectory exactly like simwire's own run with that value.
- Outputs of blocks with a sample time are ``variability="discrete"`` in both back ends
  (:func:`simwire.fmus.export.discrete_outputs`).
"""

from __future__ import annotations

import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import simulate_fmu

from simwire.cbuild import find_compiler
from simwire.fmus.export import export_fmu, validate

from conftest import DIAGRAMS, write_diagram
from fmu_export_helpers import motor_diagram, reference

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

DISCRETE = {"name": "disc", "time": {"stop": 0.1, "step": 1e-3, "solver": "rk4"},
            "blocks": {"src": {"type": "source.sine", "amplitude": 1.0, "frequency": 5.0},
                       "dly": {"type": "linear.unit_delay", "sample_time": 0.004, "initial": 0.1},
                       "tfd": {"type": "linear.tf_discrete", "num": [0.5], "den": [1, -0.5],
                               "sample_time": 0.002},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["src.out -> [dly.in, tfd.in]", "dly.out -> rec.a", "tfd.out -> rec.b"]}


def variables(fmu):
    root = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    out = {}
    for sv in root.find("ModelVariables"):
        out[sv.get("name")] = (sv.get("causality"), sv.get("variability"), sv.find("Real").get("start"))
    return root.get("description"), out


def both(tmp_path, path, **select):
    return [export_fmu(path, tmp_path / f"{backend}.fmu", backend=backend, **select)
            for backend in ("python", "c")]


@pytest.mark.parametrize("case", ["motor", "pid", "dly", "tfd"])
def test_parameter_sets_agree(tmp_path, case):
    path = DIAGRAMS / "motor_pid.yaml" if case in ("motor", "pid") else write_diagram(tmp_path, DISCRETE)
    py, c = both(tmp_path, path, block=case)
    assert validate(py) == [] and validate(c) == []
    (_d, py_vars), (c_desc, c_vars) = variables(py), variables(c)
    assert list(py_vars) == list(c_vars)  # same variables, same order (value references)
    for name, (causality, variability, start) in py_vars.items():
        c_causality, c_variability, c_start = c_vars[name]
        if causality != "parameter":
            assert (c_causality, c_variability) == (causality, variability), name
            continue
        assert float(c_start) == float(start), name
        if c_causality == "parameter":
            assert c_variability == variability, name
        else:  # fixed at export: documented in the description and in the model's words
            assert (c_causality, c_variability) == ("calculatedParameter", "fixed"), name
            assert name in c_desc.split("parameters fixed at export")[1], name
    if case == "motor":
        assert c_vars["theta0"][:2] == ("parameter", "tunable")
    if case == "dly":
        assert c_vars["initial[0]"][:2] == ("parameter", "tunable")
        assert c_vars["sample_time"][:2] == ("calculatedParameter", "fixed")
    if case == "pid":
        assert {"u_min", "u_max"} <= set(c_vars)


def test_fixed_parameter_refuses_another_value(tmp_path):
    path = write_diagram(tmp_path, DISCRETE)
    fmu = export_fmu(path, tmp_path / "dly.fmu", block="dly", backend="c")
    with pytest.raises(Exception):
        simulate_fmu(fmu, stop_time=0.01, start_values={"sample_time": 0.008})
    simulate_fmu(fmu, stop_time=0.01, start_values={"sample_time": 0.004})  # its own value: fine


def test_initial_state_start_value_matches_simwire(tmp_path):
    fmu = export_fmu(write_diagram(tmp_path, motor_diagram(), "plain.yaml"), tmp_path / "motor.fmu",
                     block="motor", backend="c")
    kw = dict(stop_time=0.05, output_interval=1e-4, output=["angle", "speed"])
    plain = simulate_fmu(fmu, start_values={"voltage": 1.5}, **kw)
    moved = simulate_fmu(fmu, start_values={"voltage": 1.5, "theta0": 0.3}, **kw)
    ref_path = write_diagram(tmp_path, motor_diagram(theta0=0.3), "moved.yaml")
    for name in ("angle", "speed"):
        ref_t, ref = reference(ref_path, f"rec.{name}")
        n = min(len(ref_t), len(moved))
        np.testing.assert_allclose(moved["time"][:n], ref_t[:n], rtol=0, atol=1e-12)
        np.testing.assert_allclose(moved[name][:n], ref[:n, 0], rtol=0, atol=1e-9)
        assert n > 400
    assert moved["angle"][0] == pytest.approx(0.3, abs=1e-12) and plain["angle"][0] == 0.0
    assert np.max(np.abs(moved["angle"] - plain["angle"] - 0.3)) < 1e-9  # the angle is offset, nothing else
    assert np.max(np.abs(plain["speed"])) > 1e-3


def test_discrete_outputs_in_both_back_ends(tmp_path):
    path = write_diagram(tmp_path, DISCRETE)
    py, c = both(tmp_path, path, subsystem="src,dly,tfd")
    for fmu in (py, c):
        assert validate(fmu) == []
        _d, found = variables(fmu)
        outs = {n: v[1] for n, v in found.items() if v[0] == "output"}
        assert outs == {"a": "discrete", "b": "discrete"}, fmu  # the whole diagram: recorder names
    got = [simulate_fmu(fmu, stop_time=0.02, output=["a", "b"]) for fmu in (py, c)]
    for name in ("a", "b"):
        np.testing.assert_allclose(got[0][name], got[1][name], rtol=0, atol=1e-12)
    # and both against simwire's native run (an independent reference), on the grid
    on = [simulate_fmu(fmu, stop_time=0.02, output_interval=1e-3, output=["a", "b"]) for fmu in (py, c)]
    for name in ("a", "b"):
        ref_t, ref = reference(path, f"rec.{name}")
        for res in on:
            n = min(len(res), len(ref_t))
            assert n > 15
            np.testing.assert_allclose(res["time"][:n], ref_t[:n], rtol=0, atol=1e-12)
            np.testing.assert_allclose(res[name][:n], ref[:n, 0], rtol=0, atol=1e-12)
    py, c = both(tmp_path, path, block="src")
    for fmu in (py, c):
        _d, found = variables(fmu)
        assert found["out"][:2] == ("output", "continuous")


# ----------------------------------------------------------------------------- --subsystem names
INNER = """\
blocks:
  k:   {type: math.gain, k: 2.0}
  lag: {type: linear.tf, num: [1], den: [0.05, 1]}
  add: {type: math.sum, signs: "++"}
inputs:
  u: [k.in, add.in2]
outputs:
  y: lag.out
  s: add.out
connect:
  - k.out -> lag.in
  - lag.out -> add.in1
"""

MID = """\
blocks:
  inner: {type: diagram, file: inner.yaml}
inputs:
  w: inner.u
outputs:
  v: inner.y
"""


def sub_outer(tmp_path, value=0.7):
    (tmp_path / "inner.yaml").write_text(INNER)
    (tmp_path / "mid.yaml").write_text(MID)
    spec = {"name": "outer", "time": {"stop": 0.2, "step": 1e-3, "solver": "rk4"},
            "blocks": {"drive": {"type": "source.step", "time": 0.0, "initial": value, "final": value},
                       "sub": {"type": "diagram", "file": "inner.yaml"},
                       "mid": {"type": "diagram", "file": "mid.yaml"},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["drive.out -> [sub.u, mid.w]", "sub.y -> rec.y", "sub.s -> rec.s", "mid.v -> rec.v"]}
    return write_diagram(tmp_path, spec, "outer.yaml")


@pytest.mark.parametrize("backend", ["c", "python"])
def test_subsystem_ports_named_after_the_interface(tmp_path, backend):
    path = sub_outer(tmp_path)
    fmu = export_fmu(path, tmp_path / f"sub_{backend}.fmu", subsystem="sub", backend=backend)
    assert validate(fmu) == []
    _d, found = variables(fmu)
    assert [n for n, v in found.items() if v[0] == "input"] == ["u"]  # both inner ends: one input
    assert [n for n, v in found.items() if v[0] == "output"] == ["y", "s"]
    assert "k.k" in found  # parameters keep block.param
    got = simulate_fmu(fmu, stop_time=0.2, output_interval=1e-3, start_values={"u": 0.7}, output=["y", "s"])
    for name in ("y", "s"):
        ref_t, ref = reference(path, f"rec.{name}")
        n = min(len(ref_t), len(got))
        assert n > 150
        np.testing.assert_allclose(got[name][:n], ref[:n, 0], rtol=0, atol=1e-9)
    assert got["y"][-1] > 1.0


def test_nested_subsystem_and_plain_selections(tmp_path):
    path = sub_outer(tmp_path)
    fmu = export_fmu(path, tmp_path / "mid.fmu", subsystem="mid", backend="c")
    _d, found = variables(fmu)
    ins = [n for n, v in found.items() if v[0] == "input"]
    outs = [n for n, v in found.items() if v[0] == "output"]
    # mid's own interface (through inner's); inner's add.out, read by nobody in mid, keeps
    # block_port (relative to the blocks' common prefix mid/inner/)
    assert ins == ["w"] and outs == ["v", "add_out"]
    fmu = export_fmu(path, tmp_path / "inner.fmu", subsystem="mid/inner", backend="c")
    _d, found = variables(fmu)
    assert [n for n, v in found.items() if v[0] in ("input", "output")] == ["u", "y", "s"]
    # a list of blocks is not one sub-diagram: block_port names as before
    fmu = export_fmu(path, tmp_path / "two.fmu", subsystem="sub/k,sub/lag", backend="c")
    _d, found = variables(fmu)
    assert [n for n, v in found.items() if v[0] in ("input", "output")] == ["k_in", "lag_out"]
