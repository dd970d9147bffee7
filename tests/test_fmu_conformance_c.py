"""C FMUs driven as other importers drive them: any communication step, FMU state.

The exported C FMU (``--backend c``) keeps the diagram's step grid ``t0 + k h``; a
communication point off the grid is reached by a partial solver step, and the next
``doStep`` first completes that step (``templates/fmu_cs_common.c``: with one whole step
from the grid point when the inputs did not change since, else with a partial step of
the rest).  Expected values come from outside the FMU:

- on the grid, simwire's own native run of the same diagram (1e-9; a step split at a
  changed input differs from a whole one by the solver's local error, ~1e-12 here);
- off the grid, the exact solution of a first-order lag ``tau y' = u - y`` driven by a
  constant or a sine (RK4's global error at ``h / tau = 5e-3`` is ~1e-11);
- FMU state: getting and setting it, and serializing it into a new instance, repeat a
  continuation to the bit.

fmpy runs in this process (:mod:`test_fmu_export_c` shows the FMUs need no simwire).
"""

from __future__ import annotations

import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException

from simwire.cbuild import find_compiler
from simwire.fmus.export import export_fmu, validate

from conftest import DIAGRAMS, write_diagram
from fmu_export_helpers import (SINE, H, T0, U, Slave, arbitrary_steps, exact_constant, exact_sine, lag_diagram,
                                motor_diagram, on_grid, reference)

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

GRID_TOL = 1e-9
EXACT_TOL = 1e-9


def export(tmp_path, spec, name, **where):
    path = write_diagram(tmp_path, spec, f"{name}.yaml")
    fmu = export_fmu(path, tmp_path / f"{name}.fmu", backend="c", **where)
    assert validate(fmu) == []
    return path, fmu


def outputs(fmu):
    return [v.name for v in read_model_description(fmu).modelVariables if v.causality == "output"]


# ----------------------------------------------------------------------------- variable steps
@pytest.mark.parametrize("solver", ["rk4", "expm"])
def test_simulate_fmu_off_the_grid(tmp_path, solver):
    """fmpy.simulate_fmu from t0 = 0.2, output interval 2.5 h, stop time off the grid: every
    point is the lag's exact solution, the grid points simwire's run (expm: whole steps
    exact, partial steps RK4's)."""
    # expm steps a fused linear group: the lag and a gain
    spec = lag_diagram(solver=solver, gain=True)
    path, fmu = export(tmp_path, spec, f"lag_{solver}", subsystem="lag,g")
    stop = T0 + 0.3777
    res = simulate_fmu(fmu, start_time=T0, stop_time=stop, output_interval=2.5 * H,
                       start_values={"lag_in": U}, output=["g_out"])
    t, y = np.asarray(res["time"]), np.asarray(res["g_out"])
    assert t[-1] == pytest.approx(stop, abs=1e-15)  # reached, not truncated to the grid
    assert len(t) == 153 and np.sum(on_grid(t) >= 0) == 76
    np.testing.assert_allclose(y, exact_constant(t), rtol=0, atol=EXACT_TOL)
    ref_t, ref_y = reference(path)
    k = on_grid(t)
    np.testing.assert_allclose(y[k >= 0], ref_y[k[k >= 0], 0], rtol=0, atol=GRID_TOL)


def test_hand_loop_with_arbitrary_steps_follows_a_sine(tmp_path):
    """FMU2Slave with steps of 0.1 h .. 3.7 h on the lag driven by a sine inside the FMU
    (the partial steps' stages see the source at their own times)."""
    path, fmu = export(tmp_path, lag_diagram(source=SINE), "sine_lag", subsystem="src,lag")
    (out,) = outputs(fmu)
    steps = arbitrary_steps(0.39)
    slave = Slave(fmu, stop=T0 + 0.39)
    y = slave.walk(steps, out)[:, 0]
    t = T0 + np.cumsum(steps)
    assert slave.fmu.getRealStatus(2) == pytest.approx(t[-1], abs=1e-12)  # fmi2LastSuccessfulTime
    slave.free()
    k = on_grid(t)
    assert 20 < np.sum(k >= 0) < len(t) - 20  # both kinds of point
    np.testing.assert_allclose(y, exact_sine(t), rtol=0, atol=EXACT_TOL)
    _ref_t, ref_y = reference(path)
    np.testing.assert_allclose(y[k >= 0], ref_y[k[k >= 0], 0], rtol=0, atol=GRID_TOL)


def test_motor_on_and_off_the_grid(tmp_path):
    """The issue's case: motor_pid's motor to 0.01005 s with output interval 1 ms (a short
    last step); the grid points are those of the whole-step run, to the bit."""
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "motor.fmu", block="motor", backend="c")
    assert validate(fmu) == []
    kw = dict(output_interval=1e-3, start_values={"voltage": 1.5}, output=["angle", "speed", "current"])
    short = simulate_fmu(fmu, stop_time=0.01005, **kw)
    whole = simulate_fmu(fmu, stop_time=0.01, **kw)
    assert short["time"][-1] == pytest.approx(0.01005, abs=1e-15) and len(short) == len(whole) + 1
    for name in ("angle", "speed", "current"):
        np.testing.assert_array_equal(short[name][:-1], whole[name])
        assert np.isfinite(short[name][-1]) and short[name][-1] != whole[name][-1]
    assert whole["current"][-1] > 0.1  # driven
    ref_path = write_diagram(tmp_path, motor_diagram(stop=0.01), "motor_ref.yaml")
    for name in ("angle", "speed", "current"):  # simwire's native run, every 10th step
        ref_t, ref = reference(ref_path, f"rec.{name}")
        np.testing.assert_allclose(whole["time"], ref_t[::10][:len(whole)], rtol=0, atol=1e-12)
        np.testing.assert_allclose(whole[name], ref[::10, 0][:len(whole)], rtol=0, atol=1e-9)


def test_discrete_outputs_are_held_between_grid_points(tmp_path):
    """A zero-order hold (sample time 2 h) after the lag: declared discrete, and off the grid
    it holds its last hit while the lag moves on."""
    spec = lag_diagram(source=SINE)
    spec["blocks"]["zoh"] = {"type": "linear.zoh", "sample_time": 2 * H}
    spec["connect"] = ["src.out -> lag.in", "lag.out -> [zoh.in, rec.y]", "zoh.out -> rec.z"]
    path, fmu = export(tmp_path, spec, "held", subsystem="src,lag,zoh")
    root = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    kinds = {sv.get("name"): sv.get("variability") for sv in root.iter("ScalarVariable")
             if sv.get("causality") == "output"}
    assert sorted(kinds.values()) == ["continuous", "discrete"]
    (cont,), (disc,) = ([n for n, v in kinds.items() if v == kind] for kind in ("continuous", "discrete"))
    steps = arbitrary_steps(0.2, seed=3)
    slave = Slave(fmu)
    got = slave.walk(steps, cont, disc)
    slave.free()
    t = T0 + np.cumsum(steps)
    _ref_t, ref_y = reference(path)
    _ref_t, ref_z = reference(path, "rec.z")
    below = np.floor((t - T0) / H + 1e-9).astype(int)  # the grid point at or before t
    np.testing.assert_allclose(got[:, 1], ref_z[below, 0], rtol=0, atol=GRID_TOL)
    np.testing.assert_allclose(got[:, 0], exact_sine(t), rtol=0, atol=EXACT_TOL)
    k = on_grid(t)
    np.testing.assert_allclose(got[k >= 0, 0], ref_y[k[k >= 0], 0], rtol=0, atol=GRID_TOL)


def test_points_within_1e_9_of_the_grid_are_grid_points(tmp_path):
    """No tiny partial steps: steps of h (1 +- 5e-10) give the whole-step results, to the bit."""
    _path, fmu = export(tmp_path, lag_diagram(source=SINE), "near", subsystem="src,lag")
    (out,) = outputs(fmu)
    runs = []
    for steps in ([H] * 20, [H * (1 + 5e-10), H * (1 - 5e-10)] * 10):
        slave = Slave(fmu)
        runs.append(slave.walk(steps, out))
        slave.free()
    np.testing.assert_array_equal(runs[1], runs[0])


def test_bad_steps_are_refused(tmp_path):
    _path, fmu = export(tmp_path, lag_diagram(), "refused", block="lag")
    slave = Slave(fmu, stop=T0 + 0.01)
    for t, dt in ((T0, 0.0), (T0, -H), (T0 + H, H), (T0, 0.0105)):  # zero, negative, elsewhere, past the stop
        with pytest.raises(FMICallException):
            slave.fmu.doStep(t, dt)
    slave.fmu.doStep(T0, 0.01)  # to the stop time: fine
    slave.free()


# ----------------------------------------------------------------------------- FMU state
def test_get_and_set_state_repeats_a_continuation_to_the_bit(tmp_path):
    _path, fmu = export(tmp_path, lag_diagram(source=SINE), "state", subsystem="src,lag")
    root = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    (out,) = outputs(fmu)
    slave = Slave(fmu)
    steps = arbitrary_steps(0.1)
    # the state taken off the grid (a partial step pending)
    cut = next(j for j in range(10, len(steps)) if on_grid([T0 + sum(steps[:j])])[0] < 0)
    slave.walk(steps[:cut], out)
    t1 = slave.t
    state = slave.fmu.getFMUstate()
    later = slave.walk(steps[cut:], out)
    slave.fmu.setFMUstate(state)
    slave.t = t1
    np.testing.assert_array_equal(slave.walk(steps[cut:], out), later)
    # serialized, into a new instance of the same FMU: the same continuation
    slave.fmu.setFMUstate(state)
    blob = slave.fmu.serializeFMUstate(state)
    slave.fmu.freeFMUstate(state)
    other = Slave(fmu, unzipped=slave.unzipped, name="other")
    copy = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(copy)
    other.fmu.freeFMUstate(copy)
    other.t = t1
    assert other.fmu.getRealStatus(2) == t1
    np.testing.assert_array_equal(other.walk(steps[cut:], out), later)
    other.free()
    slave.free()


def test_state_with_inputs_and_discrete_states(tmp_path):
    """motor_pid's controller and motor: inputs, a continuous and a filtered state; the
    inputs set before the state was taken are part of it."""
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "loop.fmu", subsystem="err,pid,motor",
                     backend="c")
    assert validate(fmu) == []
    ins = [v.name for v in read_model_description(fmu).modelVariables if v.causality == "input"]
    outs = outputs(fmu)
    assert ins and outs
    slave = Slave(fmu)
    steps = arbitrary_steps(0.02, seed=11)
    for j, dt in enumerate(steps[:9]):
        slave.set(**{n: 1.0 + 0.1 * j for n in ins})
        slave.step(dt)
    t1 = slave.t
    state = slave.fmu.getFMUstate()
    blob = slave.fmu.serializeFMUstate(state)
    first = slave.walk(steps[9:], *outs)
    assert np.ptp(first) > 0
    other = Slave(fmu, unzipped=slave.unzipped, name="other")
    other.set(**{n: -3.0 for n in ins})  # overwritten by the state
    copy = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(copy)
    other.t = t1
    np.testing.assert_array_equal(other.walk(steps[9:], *outs), first)
    other.fmu.freeFMUstate(copy)
    other.free()
    slave.fmu.freeFMUstate(state)
    slave.free()


def test_a_wrong_state_buffer_is_refused(tmp_path, capsys):
    _path, fmu = export(tmp_path, lag_diagram(), "wrong", block="lag")
    slave = Slave(fmu)
    slave.set(**{"in": U})
    slave.step(2.5 * H)
    state = slave.fmu.getFMUstate()
    blob = bytes(slave.fmu.serializeFMUstate(state))
    y = slave.get("out")
    corrupt = bytearray(blob)
    corrupt[40] ^= 0x01
    for bad in (blob[:-1], blob + b"\0", b"x" * len(blob), bytes(corrupt)):
        with pytest.raises(FMICallException):
            slave.fmu.deSerializeFMUstate(bad)
    log = capsys.readouterr().out
    assert "fmi2DeSerializeFMUstate" in log and "checksum" in log and "size" in log
    # another FMU's state (another export of the same diagram: another GUID)
    _path, fmu2 = export(tmp_path, lag_diagram(), "wrong2", block="lag")
    stranger = Slave(fmu2, name="stranger")
    with pytest.raises(FMICallException):
        stranger.fmu.deSerializeFMUstate(blob)
    assert "another FMU" in capsys.readouterr().out
    stranger.free()
    # the good one still works after all that
    copy = slave.fmu.deSerializeFMUstate(blob)
    slave.fmu.setFMUstate(copy)
    np.testing.assert_array_equal(slave.get("out"), y)
    slave.fmu.freeFMUstate(copy)
    slave.fmu.freeFMUstate(state)
    slave.free()
