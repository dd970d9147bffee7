"""C FMU export of blocks that have no linear model: the native engine's C as an FMU.

Each case is a diagram whose exported part (``--block`` or ``--subsystem``) is driven
through zero-order holds at the communication step H (a multiple of the diagram step h):
the diagram's native run is then exactly the co-simulation of the FMU with its inputs
held over each communication step.  The FMU runs in a Python that cannot import simwire
(``python -I -S``, site-packages only), under fmpy:

- ``fmpy.simulate_fmu`` with the held inputs from a CSV file (fmpy's cross-check
  format), the communication step as output interval and, for the sub-diagram, a start
  time other than 0: fmpy reads outputs after ``doStep`` and before it applies the next
  inputs, so outputs without direct feedthrough are compared there;
- fmpy's ``FMU2Slave`` at every communication point: set the inputs of ``t_j``, read all
  outputs, ``doStep(t_j, H)``, which is the diagram's order: every output is compared.

Bound: 1e-9 (the runs agree to ~1e-15: the same C, the diagram fusing a few linear blocks
that the FMU keeps apart).
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import yaml

from simwire.cbuild import find_compiler
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.fmus.export import export_fmu, validate

from conftest import DIAGRAMS, write_diagram
from test_fmu_export import _run_isolated

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

TOL = 1e-9
WORST = {}


# ----------------------------------------------------------------------------- helpers
def with_holds(spec, unit_blocks, H):
    """``spec`` with a zero-order hold (sample time H) on every wire into the unit, the
    held signals recorded as ``rec.u_<hold>``; returns the spec and ``{hold: [ends]}``."""
    spec = dict(spec, blocks=dict(spec["blocks"]))
    inside = lambda end: end.split(".")[0].split("/")[0] in unit_blocks  # noqa: E731
    out, holds = [], {}
    for line in spec["connect"]:
        src, dsts = (s.strip() for s in line.split("->"))
        targets = [d.strip() for d in dsts.strip("[]").split(",")]
        if inside(src):
            out.append(line)
            continue
        into = [d for d in targets if inside(d)]
        rest = [d for d in targets if not inside(d)]
        if into:
            hold = "hold_" + src.replace(".", "_").replace("/", "_")
            spec["blocks"][hold] = {"type": "linear.zoh", "sample_time": H}
            holds[hold] = into
            rest.append(f"{hold}.in")
            out.append(f"{hold}.out -> [{', '.join(into + [f'rec.u_{hold}'])}]")
        if rest:
            out.append(f"{src} -> [{', '.join(rest)}]")
    spec["connect"] = out
    return spec, holds


def interface(fmu):
    """``(inputs, outputs, feedthrough outputs, parameters by causality)`` of an FMU."""
    root = ElementTree.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    svs = list(root.find("ModelVariables"))
    ins = [sv.get("name") for sv in svs if sv.get("causality") == "input"]
    outs = [sv.get("name") for sv in svs if sv.get("causality") == "output"]
    through = {svs[int(u.get("index")) - 1].get("name") for u in root.find("ModelStructure/Outputs")
               if u.get("dependencies")}
    params = {}
    for sv in svs:
        if "arameter" in sv.get("causality"):
            params.setdefault(sv.get("causality"), []).append(sv.get("name"))
    return ins, outs, through, params


def columns(result, name, width):
    v = result[name].reshape(len(result.time), -1)
    assert v.shape[1] == width, name
    return v


def write_csv(path, time, table: dict):
    names = list(table)
    with open(path, "w") as f:
        f.write(",".join(['"time"'] + [f'"{n}"' for n in names]) + "\n")
        for k, t in enumerate(time):
            f.write(",".join([repr(float(t))] + [repr(float(table[n][k])) for n in names]) + "\n")


_SCRIPT = """
import json
import numpy as np, fmpy
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.util import read_csv
fmu, H, t0, n, outs = {fmu!r}, {H!r}, {t0!r}, {n!r}, {outs!r}
start = {start!r}
inp = read_csv("inputs.csv")
r = fmpy.simulate_fmu(fmu, start_time=t0, stop_time=t0 + n * H, output_interval=H, input=inp,
                      output=outs, start_values=start)
sim = {{o: np.asarray(r[o]).tolist() for o in outs}}
md = read_model_description(fmu)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
names = [c for c in inp.dtype.names if c != "time"]
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="iso")
slave.instantiate()
slave.setupExperiment(startTime=t0)
slave.enterInitializationMode()
for k, v in start.items():
    slave.setReal([vr[k]], [v])
slave.exitInitializationMode()
low = []
for j in range(n + 1):
    slave.setReal([vr[c] for c in names], [float(inp[c][j]) for c in names])
    low.append(slave.getReal([vr[o] for o in outs]))
    if j < n:
        slave.doStep(t0 + j * H, H)
slave.terminate()
slave.freeInstance()
assert "simwire" not in sys.modules
print(json.dumps({{"time": np.asarray(r["time"]).tolist(), "sim": sim, "low": low}}))
"""


def run_isolated_fmu(fmu, folder, inputs: dict, t0, H, n, outs, start=None):
    """The FMU under fmpy in a Python without simwire: ``(times, simulate_fmu, low-level)``."""
    write_csv(Path(folder) / "inputs.csv", t0 + H * np.arange(n + 1), inputs)
    out = json.loads(_run_isolated(_SCRIPT.format(fmu=str(fmu), H=H, t0=t0, n=n, outs=outs,
                                                  start=start or {}), folder, timeout=600))
    return np.array(out["time"]), {o: np.array(v) for o, v in out["sim"].items()}, np.array(out["low"])


def check_links_libc_libm_only(fmu, folder):
    lib_dir = Path(folder) / "unzipped"
    zipfile.ZipFile(fmu).extractall(lib_dir)
    (so,) = (lib_dir / "binaries" / "linux64").glob("*.so")
    dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = {line.split("[")[1].split("]")[0] for line in dyn.splitlines() if "(NEEDED)" in line}
    assert needed and needed <= {"libc.so.6", "libm.so.6"}, needed
    assert (lib_dir / "sources").is_dir() and list((lib_dir / "sources").glob("*.c"))


def compare(fmu, spec_path, inputs_of, tmp_path, H, out_ends, start=None, overrides=None, label=""):
    """Run the FMU isolated and compare with the native run of the held diagram.

    ``inputs_of``: hold -> the FMU inputs (base names) it drives; ``out_ends``: FMU output
    base name -> the diagram's recorded signal of it."""
    diagram = load_diagram(spec_path, overrides=overrides)
    ref = compile_model(diagram, engine="native").run()
    h = float(diagram.time.step)
    m = int(round(H / h))
    n = (len(ref.time) - 1) // m
    rows = np.arange(n + 1) * m
    t0 = float(diagram.time.start)
    ins, outs, through, _params = interface(fmu)
    inputs = {}
    for hold, bases in inputs_of.items():
        value = ref[f"rec.u_{hold}"].reshape(len(ref.time), -1)[rows]
        for name in [i for i in ins if i.split("[")[0] in bases]:
            inputs[name] = value[:, int(name.split("[")[1][:-1]) if "[" in name else 0]
    for name in ins:  # optional inputs left open: zero, as in the diagram
        inputs.setdefault(name, np.zeros(n + 1))
    times, sim, low = run_isolated_fmu(fmu, tmp_path, inputs, t0, H, n, outs, start)
    assert np.allclose(times, t0 + H * np.arange(n + 1), atol=1e-12, rtol=0)
    worst = 0.0
    for j, name in enumerate(outs):
        base, idx = (name.split("[")[0], int(name.split("[")[1][:-1])) if "[" in name else (name, 0)
        expected = ref[out_ends[base]].reshape(len(ref.time), -1)[rows, idx]
        worst = max(worst, float(np.max(np.abs(low[:, j] - expected))))
        if name not in through:
            worst = max(worst, float(np.max(np.abs(sim[name] - expected))))
        else:  # fmpy reads it before applying the next inputs: only the first row is the diagram's
            worst = max(worst, abs(float(sim[name][0] - expected[0])))
    WORST[label] = worst
    print(f"{label}: max abs difference {worst:.3e} over {n + 1} points, {len(outs)} outputs")
    assert worst < TOL, worst
    return ref, low, outs


def port_names(holds):
    """A single block's FMU inputs are its port names."""
    return {hold: [e.split(".")[1] for e in ends] for hold, ends in holds.items()}


# ----------------------------------------------------------------------------- (a) BLDC controller
def test_bldc_adaptive_controller(tmp_path):
    H = 2e-4
    spec = yaml.safe_load((DIAGRAMS / "bldc_adaptive.yaml").read_text())
    spec["time"]["stop"] = 0.04
    spec, holds = with_holds(spec, {"ctrl"}, H)
    path = write_diagram(tmp_path, spec, "bldc_held.yaml")
    fmu = export_fmu(path, tmp_path / "ctrl.fmu", block="ctrl", backend="c")
    assert validate(fmu) == []
    check_links_libc_libm_only(fmu, tmp_path)
    outs = {p: f"rec.{p}" for p in ("Va", "Vb", "e", "r", "eta", "h_hat")}
    ref, low, names = compare(fmu, path, port_names(holds), tmp_path, H, outs, label="bldc ctrl")
    assert np.max(np.abs(ref["rec.Va"])) > 0.1  # the controller acts
    _ins, _outs, _through, params = interface(fmu)
    assert "Kr[0]" in params["parameter"]


# ----------------------------------------------------------------------------- (b) serial arm
ARM = """
name: arm_held
time: {{stop: 0.1, step: 2e-4, solver: rk4}}
blocks:
  ref:   {{type: source.step, time: 0.02, initial: [0.3, -1.2, 0.8], final: [0.6, -0.8, 0.4]}}
  err:   {{type: math.sum, signs: "+-"}}
  pid:   {{type: control.pid, kp: 20.0, ki: 5.0, kd: 0.5, N: 200}}
  load:  {{type: source.sine, amplitude: [0.1, -0.2, 0.05], frequency: 20}}
  arm:   {{type: plant.serial_arm_motors, model: {model}, n: [50, 80, 30], Jm: 2e-5, Bm: 1e-6, Km: 0.05,
           Kb: 0.05, Ra: 1.2, La: 1e-3, friction: 0.01, q0: [0.3, -1.2, 0.8]}}
  rec:   {{type: sink.recorder}}
connect:
  - ref.out -> err.in1
  - arm.q -> [err.in2, rec.q]
  - err.out -> pid.in
  - pid.out -> arm.voltage
  - load.out -> arm.load
  - arm.qdot -> rec.qdot
  - arm.qddot -> rec.qddot
  - arm.current -> rec.current
  - arm.torque -> rec.torque
"""


def test_serial_arm_motors(tmp_path):
    H = 1e-3
    spec = yaml.safe_load(ARM.format(model=DIAGRAMS / "models" / "exo_arm.yaml"))
    spec, holds = with_holds(spec, {"arm"}, H)
    path = write_diagram(tmp_path, spec, "arm_held.yaml")
    fmu = export_fmu(path, tmp_path / "arm.fmu", block="arm", backend="c")
    assert validate(fmu) == []
    check_links_libc_libm_only(fmu, tmp_path)
    outs = {p: f"rec.{p}" for p in ("q", "qdot", "qddot", "current", "torque")}
    ref, _low, _names = compare(fmu, path, port_names(holds), tmp_path, H, outs, label="serial arm")
    assert np.ptp(ref["rec.q"][:, 0]) > 1e-2  # the arm moved


# ----------------------------------------------------------------------------- (c) clamped PID
PID = {"name": "pid_held", "time": {"stop": 0.4, "step": 1e-3},
       "blocks": {"r": {"type": "source.sine", "amplitude": 1.0, "frequency": 9.0},
                  "y": {"type": "source.sine", "amplitude": 0.4, "frequency": 23.0, "phase": 0.5},
                  "pid": {"type": "control.pid", "kp": 5.0, "ki": 40.0, "kd": 0.05, "N": 100,
                          "u_min": -1.0, "u_max": 1.2, "anti_windup": "clamping"},
                  "rec": {"type": "sink.recorder"}},
       "connect": ["r.out -> pid.reference", "y.out -> pid.measurement", "pid.out -> rec.u"]}


def test_pid_with_limits_and_clamping(tmp_path):
    H = 5e-3
    spec, holds = with_holds(PID, {"pid"}, H)
    path = write_diagram(tmp_path, spec, "pid_held.yaml")
    fmu = export_fmu(path, tmp_path / "pid.fmu", block="pid", backend="c")
    assert validate(fmu) == []
    check_links_libc_libm_only(fmu, tmp_path)
    ref, low, _names = compare(fmu, path, port_names(holds), tmp_path, H, {"out": "rec.u"}, label="pid clamping")
    u = ref["rec.u"]
    assert np.isclose(u.max(), 1.2) and np.isclose(u.min(), -1.0)  # both limits reached
    # settable parameters keep working: kp and the upper limit set as start values
    _ins, _outs, _through, params = interface(fmu)
    assert {"kp", "ki", "u_max"} <= set(params["parameter"])
    compare(fmu, path, port_names(holds), tmp_path, H, {"out": "rec.u"}, start={"kp": 3.5, "u_max": 0.9},
            overrides={"pid.kp": 3.5, "pid.u_max": 0.9}, label="pid clamping, parameters set")


# ----------------------------------------------------------------------------- (d) sub-diagram
SUB = """\
description: a saturated, filtered sum of the input and an inner source
parameters:
  gain: 2.0
blocks:
  wave: {type: source.sine, amplitude: 0.5, frequency: 15}
  add:  {type: math.sum, signs: "++"}
  amp:  {type: math.gain, k: gain}
  filt: {type: linear.tf, num: [30], den: [1, 30]}
  sat:  {type: math.saturation, lower: -0.8, upper: 0.9}
  dly:  {type: linear.unit_delay, sample_time: 0.004, initial: 0.1}
inputs:
  u: add.in1
outputs:
  y: sat.out
  z: dly.out
connect:
  - wave.out -> add.in2
  - add.out -> amp.in
  - amp.out -> filt.in
  - filt.out -> [sat.in, dly.in]
"""

OUTER = {"name": "outer", "time": {"start": 0.05, "stop": 0.45, "step": 1e-3},
         "blocks": {"drive": {"type": "source.step", "time": 0.1, "initial": -0.3, "final": 0.6},
                    "sub": {"type": "diagram", "file": "sub.yaml", "gain": 3.0},
                    "rec": {"type": "sink.recorder"}},
         "connect": ["drive.out -> sub.u", "sub.y -> rec.y", "sub.z -> rec.z"]}


def test_subdiagram_with_a_source_inside(tmp_path):
    H = 2e-3
    (tmp_path / "sub.yaml").write_text(SUB)
    spec, holds = with_holds(OUTER, {"sub"}, H)
    path = write_diagram(tmp_path, spec, "outer_held.yaml")
    fmu = export_fmu(path, tmp_path / "sub.fmu", subsystem="sub", backend="c")
    assert validate(fmu) == []
    check_links_libc_libm_only(fmu, tmp_path)
    ins, outs, _through, _params = interface(fmu)
    (hold,) = holds
    # the sub-diagram's declared interface names the ports
    assert ins == ["u"] and set(outs) == {"y", "z"}
    ref, _low, _names = compare(fmu, path, {hold: ins}, tmp_path, H, {"y": "rec.y", "z": "rec.z"},
                                label="sub-diagram, t0 = 0.05")
    assert np.max(np.abs(ref["rec.y"])) > 0.5


# ----------------------------------------------------------------------------- refusal
def test_block_needing_python_is_refused_by_the_cli(tmp_path, capsys):
    from simwire.cli import main
    spec = {"name": "noisy", "time": {"stop": 0.01, "step": 1e-3},
            "blocks": {"n": {"type": "source.noise", "sample_time": 1e-3}, "g": {"type": "math.gain", "k": 2},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["n.out -> g.in", "g.out -> rec.y"]}
    path = write_diagram(tmp_path, spec)
    out = tmp_path / "n.fmu"
    assert main(["export-fmu", str(path), "--subsystem", "n,g", "--backend", "c", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "source.noise" in err and "needs Python while running" in err and "Traceback" not in err
    assert not out.exists()
    # the gain alone exports
    assert main(["export-fmu", str(path), "--block", "g", "--backend", "c", "-o", str(out)]) == 0


# ----------------------------------------------------------------------------- failure in the FMU
_FAILING = """
import json
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, H, n, out = {fmu!r}, {H!r}, {n!r}, {out!r}
md = read_model_description(fmu)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="iso")
slave.instantiate()
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
slave.exitInitializationMode()
ys, failed = [], None
for j in range(n):
    ys.append(slave.getReal([vr[out]])[0])
    try:
        slave.doStep(j * H, H)
    except Exception as exc:
        failed = [j, type(exc).__name__]
        break
slave.freeInstance()
print(json.dumps({{"ys": ys, "failed": failed}}))
"""


def test_a_block_failing_inside_the_fmu_fails_dostep_naming_it(tmp_path):
    """A table past its end with ``extrapolation: error``: the exported C's doStep returns
    fmi2Error at the step where the diagram raises, and logs the block and the time."""
    (tmp_path / "tab.csv").write_text("time,a\n0,0\n0.1,1\n0.2,4\n")
    spec = {"name": "failing", "time": {"stop": 0.3, "step": 1e-3},
            "blocks": {"tab": {"type": "source.table", "file": "tab.csv", "columns": ["a"],
                               "extrapolation": "error"},
                       "g": {"type": "math.gain", "k": 2.0}, "rec": {"type": "sink.recorder"}},
            "connect": ["tab.a -> g.in", "g.out -> rec.y"]}
    path = write_diagram(tmp_path, spec)
    with pytest.raises(Exception, match="outside the table") as info:
        compile_model(load_diagram(path)).run()
    fail_time = info.value.time
    fmu = export_fmu(path, tmp_path / "failing.fmu", subsystem="tab,g", backend="c")
    H, n = 5e-3, 60
    _ins, (out,), _through, _params = interface(fmu)
    script = _FAILING.format(fmu=str(fmu), H=H, n=n, out=out)
    from test_fmu_export import _ISOLATED_PRELUDE, _site_packages
    done = subprocess.run([sys.executable, "-I", "-S", "-c", _ISOLATED_PRELUDE.format(site=_site_packages()) + script],
                          cwd=tmp_path, env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    step, _kind = out["failed"]
    # the doStep covering the diagram's failure time fails; the outputs before it are 2 a(t)
    assert step * H < fail_time <= (step + 1) * H + 1e-12
    t = np.arange(len(out["ys"])) * H
    np.testing.assert_allclose(out["ys"], 2 * np.interp(t, [0, 0.1, 0.2], [0, 1, 4]), rtol=0, atol=1e-12)
    log = done.stdout + done.stderr
    assert "block 'tab'" in log and "source.table" in log
