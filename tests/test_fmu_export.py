"""FMU export: every exportable block type, both back ends, against the native block.

Each case is a small diagram: sine sources through zero-order holds at the step drive the
block (``dut``), and a recorder keeps the held inputs and the block's outputs.  The block
is exported from that diagram and driven by an independent co-simulation loop written
here over fmpy's low-level API (set the recorded inputs at ``t_k``, read outputs, doStep).
With inputs held over each step, an FMU stepping the same schedule at the same step must
reproduce the native master to rounding: max abs error < 1e-9.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError
from simwire.fmus.export import export_fmu, validate

from conftest import DIAGRAMS, pd_loop_spec, write_diagram

H = 1e-3
STEPS = 400
SINES = [(1.0, 7.0, 0.3, 0.2), (0.8, 3.0, 1.1, -0.1), (0.5, 11.0, 2.0, 0.05)]

#: name -> (block spec, input ports, output ports, back ends)
CASES = {
    "tf": ({"type": "linear.tf", "num": [1, 2, 30], "den": [1, 4, 50]}, ["in"], ["out"], ("c", "python")),
    "tf_strict": ({"type": "linear.tf", "num": [5], "den": [1, 3, 2]}, ["in"], ["out"], ("c", "python")),
    "ss": ({"type": "linear.ss", "A": [[0, 1], [-20, -3]], "B": [[0], [1]], "C": [[1, 0.5]],
            "D": [[0.25]], "x0": [0.1, -0.2]}, ["in"], ["out"], ("c", "python")),
    "pid": ({"type": "control.pid", "kp": 2.0, "ki": 5.0, "kd": 0.1, "N": 80},
            ["in", "reference", "measurement"], ["out"], ("c", "python")),
    "pid_clip": ({"type": "control.pid", "kp": 2.0, "ki": 5.0, "kd": 0.1, "N": 80, "u_min": -1,
                  "u_max": 1.5, "anti_windup": "none"}, ["in"], ["out"], ("c", "python")),
    "pid_clamp": ({"type": "control.pid", "kp": 2.0, "ki": 40.0, "u_min": -1, "u_max": 1.2},
                  ["in"], ["out"], ("c", "python")),
    "pd_discrete": ({"type": "control.pd_discrete", "kp": 3.0, "kd": 0.05, "sample_time": 5 * H,
                     "u_min": -2, "u_max": 2.5}, ["reference", "measurement"], ["out"], ("c", "python")),
    "pid_discrete": ({"type": "control.pid_discrete", "kp": 1.5, "ki": 4.0, "kd": 0.02,
                      "sample_time": 2 * H, "offset": 4 * H}, ["in"], ["out"], ("c", "python")),
    "pid_discrete_clamp": ({"type": "control.pid_discrete", "kp": 1.5, "ki": 40.0, "sample_time": 2 * H,
                            "u_min": -0.5, "u_max": 0.5, "bumpless": True}, ["in"], ["out"], ("c", "python")),
    "gain": ({"type": "math.gain", "k": -2.5}, ["in"], ["out"], ("c", "python")),
    "sum": ({"type": "math.sum", "signs": "+-+"}, ["in1", "in2", "in3"], ["out"], ("c", "python")),
    "saturation": ({"type": "math.saturation", "lower": -0.4, "upper": 0.6}, ["in"], ["out"], ("c", "python")),
    "tf_discrete": ({"type": "linear.tf_discrete", "num": [0.2, 0.1], "den": [1, -0.7],
                     "sample_time": 3 * H}, ["in"], ["out"], ("c", "python")),
    "ss_discrete": ({"type": "linear.ss_discrete", "A": [[0.9, 0.1], [0, 0.5]], "B": [[0], [1]],
                     "C": [[1, 1]], "sample_time": 2 * H}, ["in"], ["out"], ("c", "python")),
    "zoh": ({"type": "linear.zoh", "sample_time": 4 * H}, ["in"], ["out"], ("c", "python")),
    "unit_delay": ({"type": "linear.unit_delay", "sample_time": 2 * H, "initial": 0.3}, ["in"], ["out"],
                   ("c", "python")),
    "motor": ({"type": "motor.dc", "Jm": 0.01, "Bm": 1e-3, "Km": 0.5, "Kb": 0.5, "Ra": 1.0, "La": 0.05,
               "n": 2.0}, ["voltage", "load"], ["angle", "speed", "current", "torque"], ("c", "python")),
    "deadzone": ({"type": "math.deadzone", "start": -0.2, "end": 0.3}, ["in"], ["out"], ("c", "python")),
    "product": ({"type": "math.product", "ops": "*/"}, ["in1", "in2"], ["out"], ("c", "python")),
    "integrator_limited": ({"type": "linear.integrator", "lower": -0.05, "upper": 0.04}, ["in"], ["out"],
                           ("c", "python")),
}
PARAMS = [(name, backend) for name, case in CASES.items() for backend in case[3]]


def case_diagram(name):
    block, ins, outs, _backends = CASES[name]
    blocks, connect = {"dut": block}, []
    for i, port in enumerate(ins):
        amp, freq, phase, bias = SINES[i % len(SINES)]
        if port == "in2" and block["type"] == "math.product":
            bias = 2.0  # a divisor away from zero
        blocks[f"src{i}"] = {"type": "source.sine", "amplitude": amp, "frequency": freq, "phase": phase,
                             "bias": bias}
        blocks[f"hold{i}"] = {"type": "linear.zoh", "sample_time": H}
        connect += [f"src{i}.out -> hold{i}.in", f"hold{i}.out -> [dut.{port}, rec.u_{port}]"]
    blocks["rec"] = {"type": "sink.recorder"}
    connect += [f"dut.{port} -> rec.y_{port}" for port in outs]
    return {"name": f"case_{name}", "time": {"stop": STEPS * H, "step": H}, "blocks": blocks,
            "connect": connect}


@pytest.fixture(scope="session")
def exported(tmp_path_factory):
    """Export on first use, once per (case, back end) in the session; compiled C is cached."""
    folder = tmp_path_factory.mktemp("fmu_export")
    cache = {}

    def get(name, backend):
        key = (name, backend)
        if key not in cache:
            path = write_diagram(folder, case_diagram(name), f"{name}.yaml")
            fmu = export_fmu(path, folder / f"{name}_{backend}.fmu", block="dut", backend=backend)
            cache[key] = (path, fmu)
        return cache[key]
    return get


def cosimulate(fmu, inputs: dict, n_steps: int, step: float, outputs, start=None):
    """An independent master for one FMU: inputs at t_k, outputs at t_k, doStep(t_k, step)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="test")
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        for name, value in (start or {}).items():
            slave.setReal([vr[name]], [value])
        slave.exitInitializationMode()
        in_refs = [vr[n] for n in inputs]
        out_refs = [vr[n] for n in outputs]
        table = np.column_stack([np.asarray(v, float) for v in inputs.values()]) if inputs else None
        y = np.zeros((n_steps + 1, len(outputs)))
        for k in range(n_steps + 1):
            if inputs:
                slave.setReal(in_refs, list(table[k]))
            y[k] = slave.getReal(out_refs)
            if k < n_steps:
                slave.doStep(currentCommunicationPoint=k * step, communicationStepSize=step)
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)
    return y


def native(path):
    return compile_model(load_diagram(path)).run()


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("name,backend", PARAMS)
def test_round_trip_matches_native_block(exported, name, backend):
    path, fmu = exported(name, backend)
    _block, ins, outs, _b = CASES[name]
    ref = native(path)
    y = cosimulate(fmu, {p: ref[f"rec.u_{p}"] for p in ins}, STEPS, H, outs)
    for j, port in enumerate(outs):
        expected = ref[f"rec.y_{port}"]
        assert np.max(np.abs(expected)) > 1e-3, "the case must excite the block"
        assert np.max(np.abs(y[:, j] - expected)) < 1e-9, port


@pytest.mark.parametrize("name,backend", PARAMS)
def test_exported_fmu_passes_fmpy_validation(exported, name, backend):
    _path, fmu = exported(name, backend)
    assert validate(fmu) == []


def test_communication_step_of_several_internal_steps(exported):
    """doStep(t, 5h) sub-steps the diagram step.  The discrete PID (T = 2h, first update at
    step 4) on a constant error e holds, from its m-th sample on (m = (k - 4) // 2 + 1 at
    step k >= 4), u = kp e + m ki T e, plus kd e / T at the first sample; before step 4 the
    output of step 0 (from the zero state) is held."""
    _path, fmu = exported("pid_discrete", "c")
    e, T, kp, ki, kd = 0.7, 2 * H, 1.5, 4.0, 0.02
    n = 40
    y = cosimulate(fmu, {"in": np.full(n + 1, e)}, n, 5 * H, ["out"])[:, 0]
    k = np.arange(n + 1) * 5
    m = np.where(k >= 4, (k - 4) // 2 + 1, 1)
    expected = kp * e + m * ki * T * e + np.where(m == 1, kd * e / T, 0.0)
    assert np.max(np.abs(y - expected)) < 1e-12


def test_parameters_set_on_the_fmu_take_effect(exported):
    """A gain's k and a transfer function's coefficients set as FMU start values."""
    _path, gain = exported("gain", "c")
    u = np.linspace(-1, 1, 11)
    for backend in ("c", "python"):
        _path, gain = exported("gain", backend)
        y = cosimulate(gain, {"in": u}, 10, H, ["out"], start={"k": 4.0})[:, 0]
        assert np.max(np.abs(y - 4.0 * u)) < 1e-12
    _path, tf = exported("tf_strict", "c")
    # 2/((s+1)(s+2)) driven by 1: y = 1 - 2 exp(-t) + exp(-2 t); RK4 at h = 1e-3 is within 1e-11
    y = cosimulate(tf, {"in": np.ones(1001)}, 1000, H, ["out"],
                   start={"num[0]": 2.0, "den[0]": 1.0, "den[1]": 3.0, "den[2]": 2.0})[:, 0]
    t = np.arange(1001) * H
    assert np.max(np.abs(y - (1 - 2 * np.exp(-t) + np.exp(-2 * t)))) < 1e-11


def test_tunable_parameter_changed_during_the_run(exported):
    """Python back end: kp changed mid-run takes effect at the next communication point."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    _path, fmu = exported("gain", "python")
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    assert next(v for v in md.modelVariables if v.name == "k").variability == "tunable"
    folder = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="tune")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal([vr["in"]], [2.0])
    before = slave.getReal([vr["out"]])[0]
    slave.doStep(0.0, H)
    slave.setReal([vr["k"]], [0.5])
    after = slave.getReal([vr["out"]])[0]
    slave.terminate()
    slave.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    assert before == pytest.approx(-5.0, abs=1e-12) and after == pytest.approx(1.0, abs=1e-12)


# ----------------------------------------------------------------------------- sub-diagrams
def loop_diagram():
    """The closed loop of exportable blocks (:func:`conftest.pd_loop_spec`), a step reference."""
    return pd_loop_spec(0.6, H, {"type": "source.step", "time": 0.05, "final": 1.0}, record_ref=True)


@pytest.mark.parametrize("backend", ["c", "python"])
def test_subsystem_closed_loop_equals_native(tmp_path, backend):
    """Everything but the reference as one FMU: same outputs as the native loop."""
    path = write_diagram(tmp_path, loop_diagram())
    fmu = export_fmu(path, tmp_path / f"loop_{backend}.fmu", subsystem="ctrl,sat,plant,gain", backend=backend)
    assert validate(fmu) == []
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    names = {v.name: v.causality for v in md.modelVariables}
    # driven from outside: ctrl.reference; unconnected optional: ctrl.in; read by the
    # recorder: sat.out and plant.out (gain.out is read inside only)
    assert {n for n, c in names.items() if c == "input"} == {"ctrl_in", "ctrl_reference"}
    assert {n for n, c in names.items() if c == "output"} == {"sat_out", "plant_out"}
    ref = native(path)
    n = len(ref.time) - 1
    y = cosimulate(fmu, {"ctrl_reference": ref["rec.ref"], "ctrl_in": np.zeros(n + 1)}, n, H,
                   ["sat_out", "plant_out"])
    assert np.max(np.abs(ref["rec.y"])) > 0.5
    assert np.max(np.abs(y[:, 0] - ref["rec.u"])) < 1e-9
    assert np.max(np.abs(y[:, 1] - ref["rec.y"])) < 1e-9


def test_whole_diagram_of_linear_blocks(tmp_path):
    """motor_pid's loop (err, pid, motor) as one native FMU driven by the step: exact."""
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "loop.fmu", subsystem="err,pid,motor",
                     backend="c", overrides={"time.stop": 0.5})
    ref = compile_model(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides={"time.stop": 0.5})).run()
    n = len(ref.time) - 1
    y = cosimulate(fmu, {"err_in1": ref["rec.reference"]}, n, 1e-4, ["motor_angle", "pid_out"])
    assert np.max(np.abs(y[:, 0] - ref["rec.angle"])) < 1e-9
    assert np.max(np.abs(y[:, 1] - ref["rec.voltage"])) < 1e-9


# ----------------------------------------------------------------------------- description
def _md(fmu):
    return ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))


@pytest.mark.parametrize("backend", ["c", "python"])
def test_model_description_of_the_motor(tmp_path, backend):
    import simwire
    fmu = export_fmu(DIAGRAMS / "motor_pid.yaml", tmp_path / "motor.fmu", block="motor", backend=backend)
    root = _md(fmu)
    assert root.get("fmiVersion") == "2.0" and root.get("guid")
    assert root.get("generationTool") == f"simwire {simwire.__version__}"
    assert root.find("CoSimulation").get("modelIdentifier") == "motor"
    exp = root.find("DefaultExperiment")          # motor_pid.yaml: time {stop: 5, step: 1e-4}
    assert (float(exp.get("startTime")), float(exp.get("stopTime")), float(exp.get("stepSize"))) == (0, 5, 1e-4)
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    variables = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    for name, causality, unit in [("voltage", "input", "V"), ("load", "input", "N*m"),
                                  ("angle", "output", "rad"), ("current", "output", "A")]:
        sv = variables[name]
        assert sv.get("causality") == causality and sv.find("Real").get("unit") == unit and unit in units
        assert sv.get("description")
    # the diagram's values, not the block defaults (motor_pid.yaml: Jm 0.1, La 12e-3)
    for name, value in (("Jm", 0.1), ("La", 12e-3), ("Km", 0.633)):
        sv = variables[name]
        assert sv.get("causality") == "parameter" and float(sv.find("Real").get("start")) == value
    assert variables["Jm"].find("Real").get("unit") == "kg*m^2"
    # the motor has no direct feedthrough: outputs depend on no input
    outs = root.find("ModelStructure/Outputs")
    assert len(outs) == 4 and all(u.get("dependencies") == "" for u in outs)


def test_output_dependencies_follow_feedthrough(exported):
    """sum feeds through from all three inputs; a unit delay and a strictly proper tf from none."""
    for name, expected in (("sum", {"in1", "in2", "in3"}), ("tf", {"in"}), ("unit_delay", set()),
                           ("tf_strict", set())):
        _path, fmu = exported(name, "c")
        root = _md(fmu)
        svs = list(root.find("ModelVariables"))
        (unknown,) = root.find("ModelStructure/Outputs")
        deps = {svs[int(i) - 1].get("name") for i in unknown.get("dependencies").split()}
        assert deps == expected, name


def test_vector_ports_become_indexed_scalars(tmp_path):
    spec = {"name": "vec", "time": {"stop": 0.01, "step": H},
            "blocks": {"src": {"type": "source.constant", "value": [1.0, -2.0, 3.0]},
                       "g": {"type": "math.gain", "k": [2.0, 3.0, 4.0]}, "rec": {"type": "sink.recorder"}},
            "connect": ["src.out -> g.in", "g.out -> rec.y"]}
    path = write_diagram(tmp_path, spec)
    for backend in ("c", "python"):
        fmu = export_fmu(path, tmp_path / f"g_{backend}.fmu", block="g", backend=backend)
        assert validate(fmu) == []
        names = [sv.get("name") for sv in _md(fmu).find("ModelVariables")]
        assert names[:6] == ["in[0]", "in[1]", "in[2]", "out[0]", "out[1]", "out[2]"]
        assert {"k[0]", "k[1]", "k[2]"} <= set(names)
        y = cosimulate(fmu, {"in[0]": [1.0] * 3, "in[1]": [-2.0] * 3, "in[2]": [3.0] * 3}, 2, H,
                       ["out[0]", "out[1]", "out[2]"])
        assert np.allclose(y, [[2.0, -6.0, 12.0]] * 3, atol=1e-14)


def test_c_source_is_readable_and_names_the_diagram(exported):
    path, fmu = exported("pid", "c")
    source = zipfile.ZipFile(fmu).read("sources/pid_c.c").decode()
    assert load_diagram(path).hash in source
    assert "dut" in source and "control.pid" in source and "fmi2DoStep" in source


# ----------------------------------------------------------------------------- refusals
def test_c_backend_refuses_what_it_cannot_run(tmp_path, exported):
    """A block drawing its numbers in Python (source.noise) has no C FMU; bad selections."""
    spec = {"name": "noisy", "time": {"stop": 0.01, "step": H},
            "blocks": {"n": {"type": "source.noise", "sample_time": H}, "rec": {"type": "sink.recorder"}},
            "connect": ["n.out -> rec.n"]}
    with pytest.raises(DiagramError, match="needs Python while running"):
        export_fmu(write_diagram(tmp_path, spec), tmp_path / "x.fmu", block="n", backend="c")
    path, _fmu = exported("deadzone", "python")
    with pytest.raises(DiagramError, match="no block 'nope'"):
        export_fmu(path, tmp_path / "x.fmu", block="nope")
    with pytest.raises(DiagramError, match="recorder"):
        export_fmu(path, tmp_path / "x.fmu", block="rec")


# ----------------------------------------------------------------------------- no Python
def _site_packages():
    return sysconfig.get_paths()["purelib"]


#: first lines of every isolated script: site-packages only, and proof that simwire is not
#: importable from there (exit code 3 otherwise)
_ISOLATED_PRELUDE = """
import sys
sys.path.append({site!r})
try:
    import simwire
except ImportError:
    pass
else:
    print("simwire importable from", simwire.__file__); sys.exit(3)
"""


def _run_isolated(script, folder, timeout=180):
    """Run ``script`` in ``python -I -S`` from ``folder`` with a bare environment: no repo on
    the path, no user site, simwire not importable; returns the last line of its output."""
    script = _ISOLATED_PRELUDE.format(site=_site_packages()) + script
    done = subprocess.run([sys.executable, "-I", "-S", "-c", script], cwd=folder,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(folder)},
                          capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout.strip().splitlines()[-1]


def test_native_fmu_runs_where_simwire_and_python_are_absent(exported, tmp_path):
    """fmpy.simulate_fmu in a subprocess that cannot import simwire (python -I -S with only
    site-packages on the path, so the editable install's finder is not loaded), cwd outside
    the repo, no PYTHONPATH; and the library links neither libpython nor any Py* symbol."""
    _path, fmu = exported("pd_discrete", "c")
    lib_dir = tmp_path / "unzipped"
    zipfile.ZipFile(fmu).extractall(lib_dir)
    so = next((lib_dir / "binaries" / "linux64").glob("*.so"))
    ldd = subprocess.run(["ldd", str(so)], capture_output=True, text=True).stdout
    assert "libpython" not in ldd
    nm = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True, text=True).stdout
    undefined = [line.split()[-1] for line in nm.splitlines() if line.strip()]
    assert undefined and not [s for s in undefined if s.startswith(("Py", "_Py"))]
    script = f"""
import json
import numpy as np, fmpy
inp = np.array([(0.0, 1.0, 0.0), (1.0, 1.0, 0.0)],
               dtype=[("time", float), ("reference", float), ("measurement", float)])
r = fmpy.simulate_fmu({str(fmu)!r}, start_time=0.0, stop_time=0.02, step_size={H}, output_interval={H},
                      input=inp, output=["out"])
assert "simwire" not in sys.modules
print(json.dumps({{"t": r["time"].tolist(), "y": r["out"].tolist()}}))
"""
    y = np.array(json.loads(_run_isolated(script, tmp_path))["y"])
    # PD on e = 1 from t = 0 (kp 3, kd 0.05, T 5 ms, limits [-2, 2.5]): the first sample
    # 3 + 0.05/0.005 = 13 clips to 2.5, then kp e = 3 clips to 2.5 too
    assert len(y) == 21 and np.max(np.abs(y - 2.5)) < 1e-12
    # and with the limits lifted the derivative kick shows: 13 at the first sample only
    script2 = script.replace("output=[\"out\"])", "output=[\"out\"], start_values={\"u_max\": 100.0})")
    y = np.array(json.loads(_run_isolated(script2, tmp_path))["y"])
    assert y[0] == pytest.approx(13.0, abs=1e-12) and np.max(np.abs(y[5:] - 3.0)) < 1e-12


def test_python_fmu_runs_from_its_bundled_simwire(exported, tmp_path):
    """The Python-backed FMU in a process that cannot import simwire from the repo: it runs
    on the copy in its resources (numpy, scipy, networkx, yaml, control from site-packages)."""
    _path, fmu = exported("gain", "python")
    names = zipfile.ZipFile(fmu).namelist()
    assert "resources/simwire/blocks/math.py" in names and "resources/unit.yaml" in names
    script = f"""
import numpy as np, fmpy
inp = np.array([(0.0, 2.0), (1.0, 2.0)], dtype=[("time", float), ("in", float)])
r = fmpy.simulate_fmu({str(fmu)!r}, stop_time=0.005, step_size={H}, input=inp, output=["out"])
print(repr(float(r["out"][-1])), sys.modules["simwire"].__file__)
"""
    value, origin = _run_isolated(script, tmp_path).split()[-2:]
    assert float(value) == pytest.approx(-5.0, abs=1e-12)
    assert "/resources/simwire/" in origin and not origin.startswith(str(Path(__file__).parents[1]))


# ----------------------------------------------------------------------------- CLI
def test_cli_export_and_validate(tmp_path, exported, capsys):
    from simwire.cli import main
    path, _fmu = exported("tf", "c")
    out = tmp_path / "cli.fmu"
    assert main(["export-fmu", str(path), "--block", "dut", "--backend", "c", "-o", str(out)]) == 0
    assert out.is_file()
    assert main(["validate-fmu", str(out)]) == 0
    assert "no problems" in capsys.readouterr().out
    assert main(["export-fmu", str(path), "--block", "nope", "-o", str(out)]) == 2
    assert "no block 'nope'" in capsys.readouterr().err
    broken = tmp_path / "broken.fmu"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("binaries/linux64/x.so", b"")
    assert main(["validate-fmu", str(broken)]) == 1
    assert capsys.readouterr().out.strip()
