"""FMI 3.0 co-simulation export of the C back end (``--backend c --fmi-version 3``).

The FMI 3.0 FMU wraps the same member functions of the native emitter as the FMI 2.0 one
(``templates/fmu3_cs.c`` next to ``templates/fmu2_cs.c``), so the checks are:

- the model description is FMI 3.0 (fmpy's schema and model-structure validation, simwire's
  ``validate-fmu``), the binary is under ``binaries/x86_64-linux`` and links libc and libm
  only, and every FMI 3.0 function is exported (fmpy binds them all);
- driven by fmpy's FMI 3.0 importer (start time != 0, output interval and stop time off
  the grid) it gives the FMI 2.0 FMU's numbers to the bit, simwire's native run at the
  grid points (1e-9) and the exact solution of a first-order lag off the grid (1e-9);
- FMU state: get/set rollback and a serialized round trip repeat a continuation to the
  bit; a corrupted or foreign state is refused;
- simwire imports it as a ``type: fmu`` block with the FMI 2.0 FMU's results.
"""

from __future__ import annotations

import re
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from simwire.cbuild import find_compiler
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError
from simwire.fmus.export import export_fmu, validate
from simwire.fmus.export_c import fmi_headers

import fmu_export_helpers as helpers
from conftest import DIAGRAMS, simwire_cli, write_diagram
from fmu_export_helpers import SINE, H, T0, U, Slave3, arbitrary_steps, exact_constant, exact_sine, on_grid

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

TOL = 1e-9


def lag_diagram(source=None, solver="rk4"):
    """``src -> lag -> g -> rec``: the lag and a unit gain from t0 = 0.2."""
    return helpers.lag_diagram(source, solver, gain=True)


def both(tmp_path, path, name, **where):
    """The FMI 2.0 and FMI 3.0 C FMUs of the same unit, both validated."""
    fmus = [export_fmu(path, tmp_path / f"{name}{v}.fmu", backend="c", fmi_version=v, **where) for v in (2, 3)]
    for fmu in fmus:
        assert validate(fmu) == []
    return fmus


def reference(path, signal="rec.y"):
    """simwire's native run: one value per grid point."""
    t, y = helpers.reference(path, signal)
    return t, y[:, 0]


# ----------------------------------------------------------------------------- the archive
def test_motor_archive_description_and_symbols(tmp_path):
    """motor_pid's motor as FMI 3.0: schema-valid description in FMI 3.0's words, the
    binary under the platform tuple with every FMI 3.0 function, libc/libm only."""
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "motor.fmu", block="motor", backend="c",
                     fmi_version=3)
    assert validate(fmu) == [] and validate_fmu(str(fmu)) == []
    md = read_model_description(fmu, validate=True)
    assert md.fmiVersion == "3.0" and md.guid and md.coSimulation.modelIdentifier == "motor"
    names = zipfile.ZipFile(fmu).namelist()
    assert "binaries/x86_64-linux/motor.so" in names and not any("linux64" in n for n in names)
    assert {"sources/motor.c", "sources/fmi3Functions.h", "sources/buildDescription.xml"} <= set(names)
    from lxml import etree
    schema = etree.XMLSchema(etree.parse(str(Path(validate_fmu.__code__.co_filename).parent / "schema" / "fmi3"
                                             / "fmi3BuildDescription.xsd")))
    assert schema.validate(etree.fromstring(zipfile.ZipFile(fmu).read("sources/buildDescription.xml")))
    root = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    assert root.get("instantiationToken") and root.get("guid") is None
    cs = root.find("CoSimulation")
    for flag in ("canGetAndSetFMUState", "canSerializeFMUState", "canHandleVariableCommunicationStepSize"):
        assert cs.get(flag) == "true", flag
    assert cs.get("hasEventMode") == "false" and float(cs.get("fixedInternalStepSize")) == 1e-4
    kinds = {v.get("name"): (v.get("causality"), v.get("variability")) for v in root.iter("Float64")}
    assert kinds["voltage"] == ("input", "continuous") and kinds["speed"] == ("output", "continuous")
    assert kinds["time"] == ("independent", "continuous") and kinds["Ra"][0] == "parameter"
    outs = {v.valueReference for v in md.modelVariables if v.causality == "output"}
    assert {u.variable.valueReference for u in md.outputs} == outs
    assert all(u.dependencies == [] for u in md.outputs)  # the motor has no feedthrough
    folder = tmp_path / "unzipped"
    zipfile.ZipFile(fmu).extractall(folder)
    so = folder / "binaries" / "x86_64-linux" / "motor.so"
    dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = {line.split("[")[1].split("]")[0] for line in dyn.splitlines() if "(NEEDED)" in line}
    assert needed and needed <= {"libc.so.6", "libm.so.6"}, needed
    syms = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True,
                          check=True).stdout.split()
    declared = re.findall(r"#define (fmi3\w+)\s+fmi3FullName", (fmi_headers() / "fmi3Functions.h").read_text())
    assert len(declared) == 75 and set(declared) <= set(syms), set(declared) - set(syms)
    # the sources build with the FMU's own headers alone
    subprocess.run([str(find_compiler()), "-std=c99", "-shared", "-fPIC", "-I", str(folder / "sources"), "-o",
                    str(tmp_path / "rebuilt.so"), str(folder / "sources" / "motor.c"), "-lm"], check=True)


def test_feedthrough_dependencies_are_value_references(tmp_path):
    """A gain (direct feedthrough): its output depends on its input, named by value reference."""
    path = write_diagram(tmp_path, lag_diagram(), "lag.yaml")
    fmu = export_fmu(path, tmp_path / "g.fmu", block="g", backend="c", fmi_version=3)
    md = read_model_description(fmu, validate=True)
    (out,) = md.outputs
    (inp,) = [v for v in md.modelVariables if v.causality == "input"]
    assert [d.valueReference for d in out.dependencies] == [inp.valueReference]
    assert out.dependenciesKind == ["dependent"]


# ----------------------------------------------------------------------------- running it
def test_simulate_fmu_off_the_grid_matches_fmi2_simwire_and_the_exact_lag(tmp_path):
    """fmpy.simulate_fmu from t0 = 0.2, output interval 2.5 h, stop time off the grid."""
    path = write_diagram(tmp_path, lag_diagram(), "lag.yaml")
    fmu2, fmu3 = both(tmp_path, path, "lag", subsystem="lag,g")
    stop = T0 + 0.3777
    kw = dict(start_time=T0, stop_time=stop, output_interval=2.5 * H, start_values={"lag_in": U},
              output=["g_out"])
    r2, r3 = simulate_fmu(fmu2, **kw), simulate_fmu(fmu3, **kw)
    t, y = np.asarray(r3["time"]), np.asarray(r3["g_out"])
    assert t[-1] == pytest.approx(stop, abs=1e-15) and len(t) == 153
    np.testing.assert_array_equal(t, r2["time"])
    np.testing.assert_array_equal(y, r2["g_out"])  # the same member functions, to the bit
    np.testing.assert_allclose(y, exact_constant(t), rtol=0, atol=TOL)
    _ref_t, ref_y = reference(path)
    k = on_grid(t)
    assert np.sum(k >= 0) == 76
    np.testing.assert_allclose(y[k >= 0], ref_y[k[k >= 0]], rtol=0, atol=TOL)


def test_motor_matches_fmi2_from_a_nonzero_start(tmp_path):
    """motor_pid's motor from t = 0.05 s to 0.06005 s (a short last step), 1.5 V."""
    fmu2, fmu3 = both(tmp_path, DIAGRAMS / "motor_pid.yaml", "motor", block="motor")
    kw = dict(start_time=0.05, stop_time=0.06005, output_interval=1e-3, start_values={"voltage": 1.5},
              output=["angle", "speed", "current"])
    r2, r3 = simulate_fmu(fmu2, **kw), simulate_fmu(fmu3, **kw)
    assert r3["time"][-1] == pytest.approx(0.06005, abs=1e-15)
    for name in ("angle", "speed", "current"):
        np.testing.assert_array_equal(r3[name], r2[name])
    assert r3["current"][-1] > 0.1  # driven
    ref_path = write_diagram(tmp_path, helpers.motor_diagram(start=0.05, stop=0.06), "motor_ref.yaml")
    for name in ("angle", "speed", "current"):  # simwire's native run from 0.05 s, every 10th step
        ref_t, ref = reference(ref_path, f"rec.{name}")
        np.testing.assert_allclose(r3["time"][:-1], ref_t[::10], rtol=0, atol=1e-12)
        np.testing.assert_allclose(r3[name][:-1], ref[::10], rtol=0, atol=1e-9)


def test_hand_loop_with_arbitrary_steps(tmp_path):
    """FMU3Slave with steps of 0.1 h .. 3.7 h on the lag driven by a sine inside the FMU:
    the exact solution off the grid, simwire's run on it; doStep's flags."""
    path = write_diagram(tmp_path, lag_diagram(source=SINE), "sine.yaml")
    fmu = export_fmu(path, tmp_path / "sine.fmu", subsystem="src,lag", backend="c", fmi_version=3)
    steps = arbitrary_steps(0.2)
    slave = Slave3(fmu, stop=T0 + 0.2)
    y, t = [], T0
    for dt in steps:
        event, terminate, early, last = slave.step(dt)
        t += dt
        assert not (event or terminate or early) and last == pytest.approx(t, abs=1e-12)
        y.append(slave.get("lag_out", "time"))
    slave.free()
    y = np.array(y)
    t = T0 + np.cumsum(steps)
    np.testing.assert_allclose(y[:, 1], t, rtol=0, atol=1e-12)  # the independent variable
    np.testing.assert_allclose(y[:, 0], exact_sine(t), rtol=0, atol=TOL)
    _ref_t, ref_y = reference(path)
    k = on_grid(t)
    assert 10 < np.sum(k >= 0) < len(t) - 10
    np.testing.assert_allclose(y[k >= 0, 0], ref_y[k[k >= 0]], rtol=0, atol=TOL)


# ----------------------------------------------------------------------------- FMU state
def test_state_rollback_and_serialized_round_trip(tmp_path):
    """motor_pid's loop (inputs, continuous and discrete states): a state taken off the
    grid repeats the continuation to the bit, set again and deserialized into a new instance."""
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "loop.fmu", subsystem="err,pid,motor",
                     backend="c", fmi_version=3)
    assert validate(fmu) == []
    md = read_model_description(fmu)
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert ins and outs
    slave = Slave3(fmu)
    steps = arbitrary_steps(0.02, seed=11)
    # the state is taken off the grid (a partial step pending)
    cut = next(j for j in range(9, len(steps)) if on_grid([T0 + sum(steps[:j])])[0] < 0)
    for j, dt in enumerate(steps[:cut]):
        slave.set(**{n: 1.0 + 0.1 * j for n in ins})
        slave.step(dt)
    t1 = slave.t
    state = slave.fmu.getFMUState()
    first = slave.walk(steps[cut:], *outs)
    assert np.ptp(first) > 0
    slave.fmu.setFMUState(state)
    slave.t = t1
    np.testing.assert_array_equal(slave.walk(steps[cut:], *outs), first)
    blob = slave.fmu.serializeFMUState(state)
    other = Slave3(fmu, unzipped=slave.unzipped, name="other")
    other.set(**{n: -3.0 for n in ins})  # overwritten by the state
    copy = other.fmu.deserializeFMUState(blob)
    other.fmu.setFMUState(copy)
    other.t = t1
    np.testing.assert_array_equal(other.walk(steps[cut:], *outs), first)
    other.fmu.freeFMUState(copy)
    # a corrupted buffer or another FMU's state is refused, with the reason logged
    messages = []
    logged = Slave3(fmu, unzipped=slave.unzipped, name="logged",
                    log=lambda env, status, cat, msg: messages.append(msg.decode()))
    corrupt = bytearray(blob)
    corrupt[40] ^= 0x01
    for bad in (bytes(blob)[:-1], bytes(corrupt)):
        with pytest.raises(FMICallException):
            logged.fmu.deserializeFMUState(bytes(bad))
    assert any("size" in m for m in messages) and any("checksum" in m for m in messages)
    logged.free()
    other.free()
    slave.fmu.freeFMUState(state)
    slave.free()


def test_wrong_calls_are_refused_with_a_message(tmp_path):
    path = write_diagram(tmp_path, lag_diagram(), "lag.yaml")
    fmu = export_fmu(path, tmp_path / "lag.fmu", block="lag", backend="c", fmi_version=3)
    messages = []
    slave = Slave3(fmu, stop=T0 + 0.01, log=lambda env, status, cat, msg: messages.append(msg.decode()))
    slave.set(**{"in": U})
    for t, dt in ((T0, 0.0), (T0 + H, H), (T0, 0.0105)):  # zero, elsewhere, past the stop
        with pytest.raises(FMICallException):
            slave.fmu.doStep(t, dt)
    with pytest.raises(FMICallException):
        slave.fmu.getInt32([0])
    with pytest.raises(FMICallException):
        slave.fmu.setFloat64([slave.vr["out"]], [1.0])  # an output
    with pytest.raises(FMICallException):
        slave.fmu.enterEventMode()
    assert slave.fmu.getInt32([]) == []  # no values asked: fine
    text = "\n".join(messages)
    assert "positive" in text and "past the stop time" in text and "Float64 variables only" in text
    assert "not an input" in text and "fmi3EnterEventMode is not supported" in text
    slave.fmu.doStep(T0, 0.01)  # to the stop time: fine
    slave.free()
    # another FMU's token: no instance
    md = read_model_description(fmu)
    wrong = FMU3Slave(guid="{not-this-one}", unzipDirectory=slave.unzipped,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="wrong")
    with pytest.raises(Exception):
        wrong.instantiate()


# ----------------------------------------------------------------------------- import into simwire
@pytest.mark.parametrize("engine", ["python", "native"])
def test_simwire_imports_the_fmi3_fmu(tmp_path, engine):
    """The lag (sine inside) as a ``type: fmu`` block, FMI 3.0 and FMI 2.0: the same results,
    and simwire's own run of the blocks at the grid points."""
    path = write_diagram(tmp_path, lag_diagram(source=SINE), "sine.yaml")
    fmus = both(tmp_path, path, "sine", subsystem="src,lag")
    runs = []
    for fmu in fmus:
        spec = {"name": "imported", "time": {"start": T0, "stop": T0 + 0.1, "step": H},
                "blocks": {"u": {"type": "fmu", "path": str(fmu)}, "g": {"type": "math.gain", "k": 2.0},
                           "rec": {"type": "sink.recorder"}},
                "connect": ["u.lag_out -> g.in", "g.out -> rec.y"]}
        p = write_diagram(tmp_path, spec, f"import_{Path(fmu).stem}.yaml")
        res = compile_model(load_diagram(p), engine=engine).run()
        runs.append((np.asarray(res.time), np.asarray(res["rec.y"]).reshape(-1)))
    (t2, y2), (t3, y3) = runs
    np.testing.assert_array_equal(t3, t2)
    np.testing.assert_array_equal(y3, y2)
    _ref_t, ref_y = reference(path)
    np.testing.assert_allclose(y3, 2.0 * ref_y[:len(y3)], rtol=0, atol=TOL)
    np.testing.assert_allclose(y3, 2.0 * exact_sine(t3), rtol=0, atol=TOL)


# ----------------------------------------------------------------------------- command line
def test_cli_export_validate_and_refusals(tmp_path):
    out = tmp_path / "motor3.fmu"
    done = simwire_cli("export-fmu", DIAGRAMS / "motor_pid.yaml", "--block", "motor", "--backend", "c",
                       "--fmi-version", "3", "-o", out)
    assert done.returncode == 0, done.stderr
    assert "FMI 3.0 co-simulation FMU (c back end)" in done.stdout
    assert read_model_description(out).fmiVersion == "3.0"
    done = simwire_cli("validate-fmu", out)
    assert done.returncode == 0 and "no problems found" in done.stdout
    done = simwire_cli("export-fmu", "--help")
    assert "--fmi-version" in done.stdout and "x86_64-linux" in done.stdout
    done = simwire_cli("export-fmu", DIAGRAMS / "motor_pid.yaml", "--block", "motor", "--fmi-version", "3",
                       "-o", tmp_path / "py3.fmu")
    assert done.returncode == 2 and "--backend c" in done.stderr and "Traceback" not in done.stderr
    done = simwire_cli("export-fmu", DIAGRAMS / "motor_pid.yaml", "--block", "motor", "--backend", "c",
                       "--fmi-version", "4", "-o", tmp_path / "c4.fmu")
    assert done.returncode == 2 and "fmi-version" in done.stderr
    with pytest.raises(DiagramError, match="unknown FMI version"):
        export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "x.fmu", block="motor", backend="c", fmi_version=1)
