"""FMI 2.0 conformance of the Python back end (issue 12): start time, variable
communication steps, FMU state, errors.

Expected values come from outside the FMU: the analytic response of a first-order lag
(off the grid too), and simwire's own run of the same blocks at common grid points
(a step split at a point off the grid is completed with one whole step from the grid
point when the inputs did not change, else with a partial step h - r, which differs from
one full RK4 step only by the solver's local error, far below the 1e-9 used here).  The masters are fmpy's
``simulate_fmu`` and hand loops over fmpy's ``FMU2Slave``.
"""

from __future__ import annotations

import shutil
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest

from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError
from simwire.fmus.export import export_fmu, validate

from conftest import DIAGRAMS, compile_spec, pd_loop_spec, write_diagram

H = 1e-3
A, W = 2.0, 3.0  # the lag 2/(s+2) driven by sin(3 t)


def lag_diagram():
    """A sine through the lag a/(s+a): no FMU inputs, so the FMU's own time is all that
    drives it (a grid started at the wrong time shows at once)."""
    return {"name": "lag", "time": {"stop": 1.0, "step": H},
            "blocks": {"src": {"type": "source.sine", "amplitude": 1.0, "frequency": W},
                       "lag": {"type": "linear.tf", "num": [A], "den": [1, A]},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["src.out -> lag.in", "lag.out -> rec.y"]}


def lag_exact(t, t0):
    """y' = -a y + a sin(w t), y(t0) = 0."""
    t = np.asarray(t, float)
    particular = lambda s: A * (A * np.sin(W * s) - W * np.cos(W * s)) / (A * A + W * W)  # noqa: E731
    return particular(t) - particular(t0) * np.exp(-A * (t - t0))


def loop_diagram():
    """A discrete PD (sampled every 4 h) on the plant 4/(s^2+2s), reference constant."""
    return pd_loop_spec(0.3, H, {"type": "source.constant", "value": 1.0})


def ratio_diagram():
    """in1 / in2 integrated: in2 = 0 makes the integrator's state infinite."""
    return {"name": "ratio", "time": {"stop": 0.1, "step": H},
            "blocks": {"a": {"type": "source.constant", "value": 1.0},
                       "b": {"type": "source.constant", "value": 2.0},
                       "div": {"type": "math.product", "ops": "*/"},
                       "integ": {"type": "linear.integrator"},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["a.out -> div.in1", "b.out -> div.in2", "div.out -> integ.in", "integ.out -> rec.y"]}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fmu_conformance")
    paths = {name: write_diagram(folder, spec(), f"{name}.yaml")
             for name, spec in (("lag", lag_diagram), ("loop", loop_diagram), ("ratio", ratio_diagram))}
    made = {"lag": export_fmu(paths["lag"], folder / "lag.fmu", subsystem="src,lag"),
            "loop": export_fmu(paths["loop"], folder / "loop.fmu", subsystem="ctrl,sat,plant,gain"),
            "ratio": export_fmu(paths["ratio"], folder / "ratio.fmu", subsystem="div,integ")}
    return paths, made


class Slave:
    """An fmpy FMU2Slave of ``fmu``, initialized at ``start``; log messages in ``log``."""

    def __init__(self, fmu, start=0.0, name="conformance"):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.folder = extract(str(fmu))
        self.log = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(
            lambda _env, _name, status, _cat, msg: self.log.append((status, msg.decode())))
        cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
        self.callbacks = cb  # kept alive as long as the instance
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.folder,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        self.fmu.setupExperiment(startTime=start)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def set(self, **values):
        self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.folder, ignore_errors=True)


def steps_from(n, seed=1):
    """2 n communication steps: n from a pattern of fractions and multiples of h (some
    sums landing on the grid), then n uniform in (0.05 h, 4 h)."""
    rng = np.random.default_rng(seed)
    pattern = [0.37, 0.63, 2.5, 0.5, 1.0, 3.0, 0.25, 0.125, 0.625, 1.7, 0.3]
    sizes = [pattern[i % len(pattern)] * H for i in range(n)]
    sizes += list(rng.uniform(0.05, 4.0, n) * H)
    return sizes


# ----------------------------------------------------------------------------- start time
def test_simulate_fmu_from_a_start_time_off_zero_matches_the_exact_lag(fmus):
    """fmpy.simulate_fmu(start_time=0.5): the FMU's grid starts there (it was fatal:
    "doStep at t = 0.5 s, but the FMU is at t = 0 s"); output interval and stop time off
    the grid (0.37 h, 0.6123) are reached with partial steps."""
    import fmpy
    _paths, made = fmus
    t0, stop = 0.5, 0.6123
    r = fmpy.simulate_fmu(str(made["lag"]), start_time=t0, stop_time=stop, output_interval=0.37 * H,
                          output=["y"])
    assert r["time"][0] == t0 and r["time"][-1] == pytest.approx(stop, abs=1e-12)
    assert np.max(np.abs(r["y"])) > 0.05
    # RK4 at h = 1e-3 on this lag: ~1e-15 per step, partial steps as accurate
    assert np.max(np.abs(r["y"] - lag_exact(r["time"], t0))) < 1e-10


def test_start_time_grid_matches_the_native_run_started_there(fmus):
    """On the grid t0 + k h the FMU started at 0.5 gives what simwire's run from 0.5
    gives (at every output_interval = 2 h, each a whole number of steps)."""
    import fmpy
    paths, made = fmus
    ref = compile_model(load_diagram(paths["lag"], overrides={"time.start": 0.5, "time.stop": 0.6})).run()
    r = fmpy.simulate_fmu(str(made["lag"]), start_time=0.5, stop_time=0.6, output_interval=2 * H,
                          output=["y"])
    assert len(r) == 51
    assert np.max(np.abs(r["y"] - ref["rec.y"][::2])) < 1e-12


def test_issue_example_motor_from_half_a_second(tmp_path):
    """The issue's own case: motor_pid's motor, simulate_fmu(start_time=0.5, stop_time=0.6)
    with output points off the grid (3.3 h); every tenth one is on it (33 h) and equals
    simwire's run of the motor on a constant voltage from t = 0.5."""
    import fmpy
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "motor_python.fmu", block="motor")
    h = 1e-4
    inp = np.array([(0.0, 1.0, 0.0), (1.0, 1.0, 0.0)],
                   dtype=[("time", float), ("voltage", float), ("load", float)])
    r = fmpy.simulate_fmu(str(fmu), start_time=0.5, stop_time=0.6, output_interval=3.3 * h, input=inp,
                          output=["angle", "current"])
    motor = load_diagram(DIAGRAMS / "motor_pid.yaml").blocks["motor"].values
    spec = {"name": "motor_alone", "time": {"start": 0.5, "stop": 0.6, "step": h},
            "blocks": {"v": {"type": "source.constant", "value": 1.0},
                       "motor": {"type": "motor.dc", **{k: float(v) for k, v in motor.items()}},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["v.out -> motor.voltage", "motor.angle -> rec.angle", "motor.current -> rec.current"]}
    ref = compile_spec(tmp_path, spec).run()
    on_grid = r[::10]
    assert len(on_grid) == 31 and np.allclose(on_grid["time"], ref.time[::33][:31], atol=1e-12)
    for name in ("angle", "current"):
        assert np.max(np.abs(r[name])) > 1e-3
        assert np.max(np.abs(on_grid[name] - ref[f"rec.{name}"][::33][:31])) < 1e-9


# ----------------------------------------------------------------------------- variable steps
def test_arbitrary_steps_agree_with_the_native_run_on_the_grid(fmus):
    """A hand loop with arbitrary steps over a discrete controller in a loop: wherever a
    communication point falls on the grid, the outputs are the native run's (the
    controller samples on the grid t0 + 4kh whatever the steps, partial steps hold it)."""
    paths, made = fmus
    ref = compile_model(load_diagram(paths["loop"])).run()
    s = Slave(made["loop"])
    try:
        s.set(ctrl_reference=1.0, ctrl_in=0.0)
        t, compared = 0.0, 0
        for step in steps_from(60):
            s.fmu.doStep(t, step)
            t += step
            k = round(t / H)
            if k < len(ref.time) and abs(k * H - t) < 1e-9 * H:
                u, y = s.get("sat_out", "plant_out")
                assert u == pytest.approx(ref["rec.u"][k], abs=1e-9), t
                assert y == pytest.approx(ref["rec.y"][k], abs=1e-9), t
                compared += 1
        assert compared >= 20 and t > 0.1
        assert np.max(np.abs(ref["rec.y"][: round(t / H)])) > 0.1
    finally:
        s.close()


def test_arbitrary_steps_off_the_grid_match_the_exact_lag(fmus):
    """Every communication point, on the grid or off it, against the analytic response."""
    _paths, made = fmus
    t0 = 0.25
    s = Slave(made["lag"], start=t0)
    try:
        t, err = t0, 0.0
        for step in steps_from(80, seed=7):
            s.fmu.doStep(t, step)
            t += step
            err = max(err, abs(s.get("y")[0] - float(lag_exact(t, t0))))
        assert t > t0 + 0.1 and err < 1e-10
    finally:
        s.close()


def test_partial_steps_of_the_model_keep_the_grid(tmp_path):
    """Model.advance_partial: r then h - r lands on the grid point k + 1 (the master's own
    t), the discrete controller sampling as in full steps, the continuous states within
    the solver's error of the full step; a step past the grid point is refused."""
    m = compile_spec(tmp_path, loop_diagram())
    full = m.start()
    split = full.copy()
    for k in range(40):
        m.advance(full)
        r = (0.1 + 0.8 * ((k * 0.37) % 1.0)) * H
        m.advance_partial(split, r)
        assert split.k == k and split.t == pytest.approx(k * H + r, abs=1e-15)
        m.advance_partial(split, (k + 1) * H - split.t)
        assert (split.k, split.t) == (full.k, full.t)
        assert np.max(np.abs(split.X - full.X)) < 1e-12
        for a, b in zip(split.XD, full.XD):
            assert np.max(np.abs(a - b)) < 1e-12
        assert abs(split.signal("sat.out")[0, 0] - full.signal("sat.out")[0, 0]) < 1e-11
    assert np.max(np.abs(full.signal("sat.out"))) > 1.0
    with pytest.raises(DiagramError, match="goes past the next grid point"):
        m.advance_partial(split, 1.5 * H)
    with pytest.raises(DiagramError, match="finite time >= 0"):
        m.advance_partial(split, -H)
    assert (split.k, split.t) == (full.k, full.t)


@pytest.mark.parametrize("solver", ["rk4", "expm"])
def test_partial_steps_of_a_collapsed_linear_group_match_the_exact_lag(tmp_path, solver):
    """The fused lag (its full step collapsed into matrices): partial steps in stage form
    (RK4) or as the exact step of length dt (expm) follow the analytic response."""
    spec = lag_diagram()
    spec["time"]["solver"] = solver
    spec["blocks"]["g"] = {"type": "math.gain", "k": 1.0}  # a group of two: fused
    spec["connect"] = ["src.out -> lag.in", "lag.out -> g.in", "g.out -> rec.y"]
    m = compile_spec(tmp_path, spec)
    assert m.collapsed_block is not None
    state = m.start()
    for k in range(200):
        m.advance_partial(state, 0.3 * H)
        y_mid = state.signal("rec.y")[0, 0]
        assert abs(y_mid - float(lag_exact(state.t, 0.0))) < 1e-9
        m.advance_partial(state, (k + 1) * H - state.t)
    assert state.k == 200
    assert abs(state.signal("rec.y")[0, 0] - float(lag_exact(0.2, 0.0))) < 1e-9


def test_both_back_ends_agree_off_the_grid(fmus, tmp_path):
    """The C back end splits steps the same way (grid kept, partial steps, a split step
    completed with a whole step when the inputs did not change):
    the same arbitrary steps give the same outputs at every communication point."""
    from simwire.cbuild import find_compiler
    if find_compiler() is None:
        pytest.skip("no C compiler for the C back end")
    paths, made = fmus
    c_fmu = export_fmu(paths["loop"], tmp_path / "loop_c.fmu", subsystem="ctrl,sat,plant,gain", backend="c")
    outs = []
    for fmu in (made["loop"], c_fmu):
        s = Slave(fmu, start=0.5)
        try:
            outs.append(np.array(_run(s, 0.5, steps_from(40, seed=11), 1.0)[1]))
        finally:
            s.close()
    assert np.max(np.abs(outs[0])) > 1.0
    assert np.max(np.abs(outs[0] - outs[1])) < 1e-12


# ----------------------------------------------------------------------------- FMU state
def test_model_description_declares_the_fmu_state(fmus):
    _paths, made = fmus
    for fmu in made.values():
        assert validate(fmu) == []
        cosim = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml")).find("CoSimulation")
        assert cosim.get("canGetAndSetFMUstate") == "true"
        assert cosim.get("canSerializeFMUstate") == "true"
        assert cosim.get("canHandleVariableCommunicationStepSize") == "true"


def _run(s, t, steps, ref_value):
    out = []
    for i, step in enumerate(steps):
        s.set(ctrl_reference=ref_value + 0.1 * (i % 3), ctrl_in=0.0)
        s.fmu.doStep(t, step)
        t += step
        out.append(s.get("sat_out", "plant_out"))
    return t, out


def test_state_rollback_reproduces_the_outputs_exactly(fmus):
    """get the state off the grid (mid-way between two controller samples), run on, set
    it back and run the same steps again: the very same numbers; also after a detour
    with a tuned parameter (part of the state: set back too)."""
    _paths, made = fmus
    s = Slave(made["loop"])
    try:
        t, _ = _run(s, 0.0, steps_from(15), 1.0)
        assert abs(t / H - round(t / H)) > 1e-3, "the state is taken off the grid"
        saved = s.fmu.getFMUstate()
        here = s.get("sat_out", "plant_out")
        steps = steps_from(25, seed=3)
        _t1, first = _run(s, t, steps, 1.0)
        s.fmu.setFMUstate(saved)
        assert s.get("sat_out", "plant_out") == here
        s.set(**{"ctrl.kp": 3.0})  # somewhere else, with another (tunable) gain
        _run(s, t, steps_from(10, seed=9), -2.0)
        s.fmu.setFMUstate(saved)  # a state can be set more than once
        assert s.get("ctrl.kp") == [8.0]
        _t2, second = _run(s, t, steps, 1.0)
        assert second == first
        s.fmu.freeFMUstate(saved)
    finally:
        s.close()


def test_serialized_state_restores_in_another_instance(fmus):
    """serialize, deserialize into a fresh instance (started elsewhere: t0 = 0.5), and
    both continue identically."""
    _paths, made = fmus
    a = Slave(made["loop"], name="a")
    b = Slave(made["loop"], start=0.5, name="b")
    try:
        t, _ = _run(a, 0.0, steps_from(12), 1.0)
        data = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
        assert data.startswith(b"simwire-fmu-state/1\n")
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(data))
        steps = steps_from(20, seed=5)
        _ta, out_a = _run(a, t, steps, 1.0)
        _tb, out_b = _run(b, t, steps, 1.0)
        assert out_a == out_b
    finally:
        a.close()
        b.close()


def test_serialized_state_format_refuses_what_it_did_not_write():
    """The bytes are a magic line and an npz without pickles; anything else is refused
    with a clear error (inside an FMU pythonfmu makes that fmi2Fatal)."""
    from simwire.errors import SimwireError
    from simwire.fmus.export_runtime import STATE_MAGIC, state_from_bytes
    with pytest.raises(SimwireError, match="not a serialized simwire FMU state"):
        state_from_bytes(b"{}")
    with pytest.raises(SimwireError, match="damaged"):
        state_from_bytes(STATE_MAGIC + b"PK\x03\x04 truncated")


# ----------------------------------------------------------------------------- errors
def test_wrong_time_is_discarded_and_logged_and_the_instance_goes_on(fmus):
    """doStep at a time the FMU is not at: fmi2Discard (pythonfmu's binary cannot return
    fmi2Error; it was fmi2Fatal) with the reason in the log; then the right doStep works."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2LastSuccessfulTime
    _paths, made = fmus
    s = Slave(made["lag"], start=0.5)
    try:
        s.fmu.doStep(0.5, 2.5 * H)
        with pytest.raises(FMICallException) as info:
            s.fmu.doStep(0.5, H)
        assert info.value.status == 2  # fmi2Discard
        errors = [m for status, m in s.log if status == 3]
        assert any("but the FMU is at t = 0.5025" in m for m in errors), s.log
        assert s.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.5
        with pytest.raises(FMICallException):
            s.fmu.doStep(0.5 + 2.5 * H, -H)
        assert any("communication step" in m for status, m in s.log if status == 3)
        s.fmu.doStep(0.5 + 2.5 * H, 0.5 * H)
        assert s.get("y")[0] == pytest.approx(float(lag_exact(0.503, 0.5)), abs=1e-12)
    finally:
        s.close()


def test_failing_block_names_itself_and_the_step_is_undone(fmus):
    """in2 = 0: the quotient, then the integrator's state become infinite; the log names
    the block and the time, the FMU is back at the step's start, and goes on once the
    input is fixed."""
    from fmpy.fmi1 import FMICallException
    _paths, made = fmus
    s = Slave(made["ratio"])
    try:
        s.set(div_in1=1.0, div_in2=2.0)
        s.fmu.doStep(0.0, 10 * H)
        before = s.get("integ_out")[0]
        assert before == pytest.approx(0.005, abs=1e-12)
        s.set(div_in2=0.0)
        with pytest.raises(FMICallException) as info:
            s.fmu.doStep(10 * H, 2.5 * H)
        assert info.value.status == 2
        (message,) = [m for status, m in s.log if status == 3]
        assert "block 'div'" in message and "t = 0.011 s" in message and "non-finite" in message
        s.set(div_in2=2.0)
        assert s.get("integ_out")[0] == before
        s.fmu.doStep(10 * H, 2.5 * H)
        assert s.get("integ_out")[0] == pytest.approx(0.00625, abs=1e-12)
    finally:
        s.close()


def test_an_expm_unit_runs_in_the_python_back_end(tmp_path):
    """Under ``expm`` the Python FMU fuses the unit's linear blocks, as the diagram does
    (the exact step): from an off-grid start, output points off the grid, the grid points
    are the native run's."""
    from fmpy import simulate_fmu
    spec = lag_diagram()
    spec["time"]["solver"] = "expm"
    spec["blocks"]["g"] = {"type": "math.gain", "k": 1.0}  # a group of two: fused
    spec["connect"] = ["src.out -> lag.in", "lag.out -> g.in", "g.out -> rec.y"]
    path = write_diagram(tmp_path, spec)
    fmu = export_fmu(path, tmp_path / "lag.fmu", backend="python")
    t0 = 0.2 + 0.3 * H
    res = simulate_fmu(str(fmu), start_time=t0, stop_time=t0 + 0.2, output_interval=2.5 * H)
    t, y = res["time"], res[res.dtype.names[1]]
    grid = np.isclose((t - t0) / H, np.rint((t - t0) / H), atol=1e-6)
    assert 10 < grid.sum() < len(t) - 10
    # the sine is sampled at the step's start (held over it): the exact step of that
    # input; within the response's own scale of the continuous lag
    assert np.max(np.abs(y - lag_exact(t, t0))) < 2e-3
    ref = compile_model(load_diagram(path, overrides={"time.start": t0, "time.stop": t0 + 0.2})).run()
    k = np.rint((t[grid] - t0) / H).astype(int)
    assert np.max(np.abs(y[grid] - ref.signal("rec.y")[k, 0, 0])) < 1e-12
    # a unit expm cannot step (a limited integrator is not linear) is refused at export,
    # as by the C back end, not by a failing fmi2Instantiate on the target
    spec["blocks"]["i"] = {"type": "linear.integrator", "upper": 1.0, "lower": -1.0}
    spec["connect"] = spec["connect"] + ["lag.out -> i.in"]
    with pytest.raises(DiagramError, match="solver 'expm'.*block 'i' is not linear"):
        export_fmu(write_diagram(tmp_path, spec, "d2.yaml"), tmp_path / "i.fmu", block="i", backend="python")



@pytest.mark.parametrize("backend", ["python", "c"])
def test_an_expm_block_alone_with_an_fmu_input_is_the_exact_held_input_step(tmp_path, backend):
    """The lag alone (fused by itself under expm) driven through its FMU input: the input
    is held over each communication step, for which the expm step is exact, so a constant
    input gives u (1 - exp(-a (t - t0))) at every point, off the grid too (RK4 partial
    steps of at most 2.5 h: within 1e-12 for this pole)."""
    from fmpy import read_model_description, simulate_fmu

    from simwire.cbuild import find_compiler
    if backend == "c" and find_compiler() is None:
        pytest.skip("no C compiler for the C back end (apt install gcc)")
    spec = lag_diagram()
    spec["time"]["solver"] = "expm"
    fmu = export_fmu(write_diagram(tmp_path, spec), tmp_path / "lag.fmu", block="lag", backend=backend)
    md = read_model_description(str(fmu))
    (name,) = [v.name for v in md.modelVariables if v.causality == "input"]
    (out,) = [v.name for v in md.modelVariables if v.causality == "output"]
    t0, u = 0.1 + 0.3 * H, 1.5
    signal = np.array([(t0, u), (t0 + 1.0, u)], dtype=[("time", float), (name, float)])
    res = simulate_fmu(str(fmu), start_time=t0, stop_time=t0 + 0.1, output_interval=2.5 * H, input=signal,
                       output=[out])
    t, y = res["time"], res[out]
    assert len(t) > 30 and y[-1] > 0.2
    assert np.max(np.abs(y - u * (1.0 - np.exp(-A * (t - t0))))) < 1e-12
