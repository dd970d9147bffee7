"""A diagram's ``sink.stop`` in an exported C FMU: the FMU ends its simulation where the
diagram's run ends (FMI 2.0: ``fmi2Discard`` with ``fmi2Terminated``; FMI 3.0:
``terminateSimulation``), driven by fmpy (``simulate_fmu`` and its slave classes, start
times other than the diagram's, communication steps off the grid) and by simwire's own
FMU block.

The unit: a unit step into the lag ``1/(0.2 s + 1)`` and a stop block on ``y > 0.6``.  The
lag crosses 0.6 at ``0.2 ln 2.5 = 0.1833 s`` after the start, so the run (h = 0.01 s)
ends at the first grid point past it, 0.19 s after the start; the diagram's own run is
the reference for the time and the values there.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description, extract, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2Discard, fmi2LastSuccessfulTime, fmi2Terminated
from fmpy.fmi3 import FMU3Slave

from simwire.cbuild import find_compiler
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.fmus.export import build_unit, export_fmu, select, validate

from conftest import write_diagram

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

H = 0.01
TAU, LEVEL = 0.2, 0.6
SPEC = {"name": "stopper", "time": {"stop": 1.0, "step": H},
        "blocks": {"u": {"type": "source.step", "time": 0.0},
                   "lag": {"type": "linear.tf", "num": [1], "den": [TAU, 1]},
                   "cmp": {"type": "math.expr", "inputs": ["y"], "outputs": {"out": f"y > {LEVEL}"}},
                   "stop": {"type": "sink.stop"},
                   "rec": {"type": "sink.recorder"}},
        "connect": ["u.out -> lag.in", "lag.out -> [cmp.y, rec.y]", "cmp.out -> stop.in"]}
#: the stop's grid point after the start: the first t_k past the closed-form crossing
T_STOP = math.ceil(TAU * math.log(1 / (1 - LEVEL)) / H) * H


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stop")
    path = write_diagram(folder, SPEC)
    ref = compile_model(load_diagram(path)).run()
    fmus = {v: export_fmu(path, folder / f"stopper{v}.fmu", backend="c", fmi_version=v) for v in (2, 3)}
    return path, ref, fmus


def test_the_reference_run_ends_at_the_closed_form_grid_point(built):
    _path, ref, _fmus = built
    assert ref.meta["status"] == "terminated" and ref.meta["terminated_by"]["block"] == "stop"
    assert ref.time[-1] == pytest.approx(T_STOP, abs=1e-12) and ref["rec.y"][-1] > LEVEL > ref["rec.y"][-2]


@pytest.mark.parametrize("version", [2, 3])
def test_the_fmus_validate_and_simulate_fmu_stops_there_from_any_start_time(built, version):
    _path, ref, fmus = built
    assert validate(fmus[version]) == []
    start = 0.3  # not the diagram's: the FMU's grid starts at the importer's start time
    result = simulate_fmu(str(fmus[version]), start_time=start, stop_time=1.0, output_interval=H)
    ended = start + T_STOP
    # fmpy samples FMI 2.0 at fmi2LastSuccessfulTime, FMI 3.0 (no early return) at the
    # communication point of the step that asked: no later
    assert result["time"][-1] == pytest.approx(ended if version == 2 else ended + H, abs=1e-9)
    before = result["time"] < ended - 1e-9
    np.testing.assert_allclose(result["y"][before], ref["rec.y"][:before.sum()], rtol=0, atol=1e-12)
    assert result["y"][-1] == pytest.approx(ref["rec.y"][-1], abs=1e-12)


def _slave2(fmu, start=0.0):
    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s")
    slave.instantiate()
    slave.setupExperiment(startTime=start)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return slave, vr


def test_fmi2_discard_terminated_and_last_successful_time_with_steps_off_the_grid(built):
    _path, ref, fmus = built
    slave, vr = _slave2(fmus[2])
    t, dt = 0.0, 0.0137  # every communication point off the grid: partial steps
    try:
        while True:
            try:
                slave.doStep(t, dt)
            except FMICallException as exc:
                assert exc.status == fmi2Discard
                break
            assert not slave.getBooleanStatus(fmi2Terminated)
            t += dt
            assert t < 1.0, "the FMU never asked to end the simulation"
        assert slave.getBooleanStatus(fmi2Terminated)
        last = slave.getRealStatus(fmi2LastSuccessfulTime)
        assert last == pytest.approx(T_STOP, abs=1e-12) and t < last < t + dt
        assert slave.getReal([vr["y"]])[0] == pytest.approx(ref["rec.y"][-1], abs=1e-12)
        with pytest.raises(FMICallException):  # no step after the end
            slave.doStep(last, dt)
    finally:
        slave.terminate()
        slave.freeInstance()


def test_a_state_saved_before_the_stop_steps_again_to_the_same_end(built):
    _path, ref, fmus = built
    slave, vr = _slave2(fmus[2])
    try:
        slave.doStep(0.0, 0.1)
        saved = slave.getFMUstate()
        with pytest.raises(FMICallException):
            slave.doStep(0.1, 0.5)
        first = slave.getReal([vr["y"]])[0]
        slave.setFMUstate(saved)  # before the end: not terminated, steps again
        assert not slave.getBooleanStatus(fmi2Terminated)
        with pytest.raises(FMICallException):
            slave.doStep(0.1, 0.5)
        assert slave.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(T_STOP, abs=1e-12)
        assert slave.getReal([vr["y"]])[0] == first == pytest.approx(ref["rec.y"][-1], abs=1e-12)
        slave.freeFMUstate(saved)
    finally:
        slave.terminate()
        slave.freeInstance()


def test_fmi3_terminate_simulation_at_last_successful_time(built):
    _path, ref, fmus = built
    md = read_model_description(str(fmus[3]))
    slave = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(fmus[3])),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s")
    slave.instantiate()
    slave.enterInitializationMode(startTime=0.0)
    slave.exitInitializationMode()
    try:
        _event, terminate, early, last = slave.doStep(0.0, 0.1)
        assert not terminate and last == pytest.approx(0.1)
        _event, terminate, early, last = slave.doStep(0.1, 0.5)
        assert terminate and not early and last == pytest.approx(T_STOP, abs=1e-12)
        y = next(v.valueReference for v in md.modelVariables if v.name == "y")
        assert slave.getFloat64([y])[0] == pytest.approx(ref["rec.y"][-1], abs=1e-12)
    finally:
        slave.terminate()
        slave.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
def test_simwire_importing_the_fmu_ends_its_run_there(built, tmp_path, version):
    _path, ref, fmus = built
    spec = {"name": "outer", "time": {"stop": 1.0, "step": 0.05},
            "blocks": {"inner": {"type": "fmu", "path": str(fmus[version])}, "rec": {"type": "sink.recorder"}},
            "connect": ["inner.y -> rec.y"]}
    result = compile_model(load_diagram(write_diagram(tmp_path, spec))).run()
    assert result.meta["status"] == "terminated"
    assert result.meta["terminated_by"]["block"] == "inner"
    assert result.meta["terminated_by"]["time"] == pytest.approx(T_STOP, abs=1e-9)
    # the FMU's output at each communication point is the diagram's at that grid point
    np.testing.assert_allclose(result["rec.y"], np.interp(result.time, ref.time, ref["rec.y"]), rtol=0, atol=1e-12)


def test_which_exports_watch_the_stop(built):
    from simwire.compiler import compile_graph
    path, _ref, _fmus = built
    diagram = load_diagram(path)
    graph = compile_graph(diagram)
    assert build_unit(diagram, graph, select(diagram)).stops == ["stop"]        # the whole diagram
    assert build_unit(diagram, graph, select(diagram, block="cmp")).stops == []  # one block: its own ports
    assert build_unit(diagram, graph, ["u", "lag"]).stops == []                  # the stop's input is outside
