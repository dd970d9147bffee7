"""Co-simulation overhead: two exported FMUs chained in simwire's native engine vs hand masters.

``python -m benchmarks.fmu [--repeat 5]``: exports motor_pid's PID and DC motor as native (C)
FMUs and chains them (sine -> pid FMU -> motor FMU -> recorder of the angle) for 20,000
communication steps of 1e-4 s three ways, in one process, best of ``--repeat`` each:

- ``simwire``: a diagram of ``type: fmu`` blocks, ``model.run()`` on the native engine
  (asserted from the result's meta): generated C calls the FMUs' fmi2 functions through
  the addresses fmpy loaded (:mod:`simwire.fmus._fmi_native`).  Timed whole (what
  ``run()`` does: extract both archives, load them with fmpy, instantiate and initialize,
  the loop, terminate, free, delete the extracted folders; the diagram is compiled before
  the clock starts) and, from the same runs, its native loop alone (``NativeLoop.loop``);
- ``hand C``: ``benchmarks/hand/fmu_chain.c``, a plain C master built with simwire's own
  compiler flags (:data:`simwire.cbuild.CFLAGS`, :func:`simwire.cbuild.build_cached`) and
  called through ctypes with the addresses of ``fmi2SetReal`` / ``fmi2GetReal`` /
  ``fmi2DoStep`` that fmpy loaded and the instances, so both masters call the same code.
  Per step it makes the calls simwire's loop makes, in the same order and with the same
  values: set the PID's inputs (early: its output depends on them, per the
  modelDescription), get its output, get the motor's outputs (all four output ports, as
  the block reads them), record the angle, doStep the PID, set the motor's inputs (late:
  no output depends on them), doStep the motor.  Timed whole (the same work as
  ``run()``: extract, load with fmpy, instantiate, initialize, the C loop, terminate,
  free, delete) and the C call alone;
- ``fmpy loop``: the same calls from a Python loop over fmpy's low-level FMI 2.0 API
  (timed from instantiate to freeInstance, extraction and loading before the clock).

Targets: issue 11 (W2) -- ``simwire / hand C`` (whole runs) <= 1.2; the earlier target of
this script, ``simwire / fmpy loop`` <= 1.3.  One untimed round of simwire and the hand C
master runs first (the first ``run()`` of a process pays ~0.15 s of imports).  Also printed: the loops alone
(``simwire loop / hand C loop``: the per-step cost of the native engine's FMU exchange)
and the largest difference of the recorded angle between simwire and the hand C master,
which must be 0 (the same FMU calls with the same values).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from simwire.cbuild import build_cached

STEPS = 20_000
H = 1e-4
SINE = dict(amplitude=1.0, frequency=20.0, phase=0.0, bias=0.0)
REPO = Path(__file__).resolve().parents[1]
HAND_C = Path(__file__).parent / "hand" / "fmu_chain.c"


def export(folder: Path) -> dict:
    from simwire.fmus.export import export_fmu
    diagram = REPO / "diagrams" / "motor_pid.yaml"
    return {b: export_fmu(diagram, folder / f"{b}.fmu", block=b, backend="c") for b in ("pid", "motor")}


def interface(fmus: dict) -> dict:
    """``{fmu: (early inputs, late inputs, outputs)}`` (variable names) from each
    modelDescription: an input is early when an output depends on it.  Checks that the
    chain is what ``fmu_chain.c`` hard-codes: every PID input early, every motor input late."""
    from fmpy import read_model_description
    found = {}
    for name, fmu in fmus.items():
        md = read_model_description(str(fmu))
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        needed = {d.name for o in md.outputs for d in (o.dependencies or [])}
        found[name] = ([n for n in inputs if n in needed], [n for n in inputs if n not in needed],
                       [o.variable.name for o in md.outputs])
    assert found["pid"][:2] == (["in", "reference", "measurement"], []), found["pid"]
    assert found["motor"][:2] == ([], ["voltage", "load"]) and found["motor"][2][0] == "angle", found["motor"]
    return found


# ---------------------------------------------------------------- simwire
@contextlib.contextmanager
def timed_native_loop(into: list):
    """Appends the wall time of every ``NativeLoop.loop`` call to ``into`` (benchmark
    instrumentation around simwire's native loop; restored on exit)."""
    from simwire.native import NativeLoop
    original = NativeLoop.loop

    def loop(self, *args, **kwargs):
        started = time.perf_counter()
        try:
            return original(self, *args, **kwargs)
        finally:
            into.append(time.perf_counter() - started)
    NativeLoop.loop = loop
    try:
        yield
    finally:
        NativeLoop.loop = original


def simwire_run(fmus: dict, folder: Path) -> tuple[float, float, np.ndarray]:
    """``(run wall, native loop wall, angle)``."""
    from simwire.compiler import compile as compile_model
    from simwire.diagram import load_diagram
    spec = {"name": "fmu_chain", "time": {"stop": STEPS * H, "step": H},
            "blocks": {"v": {"type": "source.sine", **SINE},
                       "zero": {"type": "source.constant", "value": 0.0},
                       "pid": {"type": "fmu", "path": str(fmus["pid"])},
                       "motor": {"type": "fmu", "path": str(fmus["motor"])},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["v.out -> pid.in", "zero.out -> [pid.reference, pid.measurement, motor.load]",
                        "pid.out -> motor.voltage", "motor.angle -> rec.angle"]}
    path = folder / "chain.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    model = compile_model(load_diagram(path))
    loops: list = []
    with timed_native_loop(loops):
        started = time.perf_counter()
        result = model.run()
        elapsed = time.perf_counter() - started
    assert result.meta["engine"] == "native", (result.meta["engine"], result.meta["engine_reason"])
    assert len(loops) == 1, loops
    return elapsed, loops[0], np.asarray(result["rec.angle"]).reshape(-1)


# ---------------------------------------------------------------- fmpy's API from Python
def _load(fmus: dict) -> tuple[dict, list]:
    """``{name: (FMU2Slave, {variable: value reference})}`` and the extracted folders."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    units, folders = {}, []
    for name, fmu in fmus.items():
        md = read_model_description(str(fmu))
        folder = extract(str(fmu))
        folders.append(folder)
        slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        units[name] = (slave, {v.name: v.valueReference for v in md.modelVariables})
    return units, folders


def _start(units) -> None:
    for slave, _vr in units.values():
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()


def _finish(units, folders) -> None:
    for slave, _vr in units.values():
        slave.terminate()
        slave.freeInstance()
        slave.freeLibrary()
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)


def fmpy_loop(fmus: dict) -> tuple[float, np.ndarray]:
    """The same FMI calls from Python, written directly against fmpy.fmi2.FMU2Slave."""
    units, folders = _load(fmus)
    pid, pvr = units["pid"]
    motor, mvr = units["motor"]
    angle = np.zeros(STEPS + 1)
    started = time.perf_counter()
    _start(units)
    pid_in = [pvr["in"], pvr["reference"], pvr["measurement"]]
    pid_out, m_in, m_out = [pvr["out"]], [mvr["voltage"], mvr["load"]], [mvr["angle"]]
    a, w, phase, bias = SINE["amplitude"], SINE["frequency"], SINE["phase"], SINE["bias"]
    for k in range(STEPS + 1):
        t = k * H
        pid.setReal(pid_in, [bias + a * math.sin(w * t + phase), 0.0, 0.0])
        volt = pid.getReal(pid_out)[0]
        angle[k] = motor.getReal(m_out)[0]
        if k == STEPS:
            break
        motor.setReal(m_in, [volt, 0.0])
        pid.doStep(t, H)
        motor.doStep(t, H)
    for slave, _vr in units.values():
        slave.terminate()
        slave.freeInstance()
    elapsed = time.perf_counter() - started
    for slave, _vr in units.values():
        slave.freeLibrary()
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
    return elapsed, angle


# ---------------------------------------------------------------- the hand C master
def hand_c_library():
    so = build_cached(HAND_C.read_text(), prefix="hand_fmu_chain")
    if so is None:
        raise SystemExit("no C compiler: the hand C master cannot be built")
    lib = ctypes.CDLL(str(so))
    fn = lib.fmu_chain
    fn.restype = ctypes.c_long
    fn.argtypes = [ctypes.POINTER(ctypes.c_uint64), ctypes.c_void_p, ctypes.c_void_p,
                   ctypes.POINTER(ctypes.c_uint), ctypes.c_int, ctypes.POINTER(ctypes.c_double),
                   ctypes.c_long, ctypes.c_double, ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
    return fn


def _address(slave, name: str) -> int:
    return ctypes.cast(slave._functions[name], ctypes.c_void_p).value


def hand_c(fmus: dict, fn, names: dict) -> tuple[float, float, np.ndarray]:
    """``(whole wall, C loop wall, angle)``; whole: extract, load, instantiate, initialize,
    the loop, terminate, free, delete -- the work ``model.run()`` does."""
    angle = np.zeros(STEPS + 1)
    started = time.perf_counter()
    units, folders = _load(fmus)
    _start(units)
    (pid, pvr), (motor, mvr) = units["pid"], units["motor"]
    table = (ctypes.c_uint64 * 6)(*[_address(s, f) for s in (pid, motor)
                                    for f in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")])
    m_out = names["motor"][2]
    vrs = [pvr[n] for n in ("in", "reference", "measurement", "out")] + [mvr[n] for n in ("voltage", "load")]
    vrs += [mvr[n] for n in m_out]
    vr = (ctypes.c_uint * len(vrs))(*vrs)
    sine = (ctypes.c_double * 4)(SINE["amplitude"], SINE["frequency"], SINE["phase"], SINE["bias"])
    out = angle.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    loop_started = time.perf_counter()
    code = fn(table, pid.component, motor.component, vr, len(m_out), sine, STEPS, 0.0, H, out)
    loop = time.perf_counter() - loop_started
    _finish(units, folders)
    elapsed = time.perf_counter() - started
    if code:
        k, call = (code - 1) % (STEPS + 1), (code - 1) // (STEPS + 1)
        raise RuntimeError(f"hand C master: call {call // 16} returned status {call % 16} at step {k}")
    return elapsed, loop, angle


# ---------------------------------------------------------------- main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs of each, best taken (default 5)")
    args = parser.parse_args(argv)
    fn = hand_c_library()
    with tempfile.TemporaryDirectory(prefix="simwire_bench_fmu_") as tmp:
        folder = Path(tmp)
        fmus = export(folder)
        names = interface(fmus)
        times = {k: [] for k in ("sim", "sim_loop", "c", "c_loop", "py")}
        diff_c = diff_py = 0.0
        simwire_run(fmus, folder)  # one untimed round: first-call imports and caches
        hand_c(fmus, fn, names)
        for _ in range(args.repeat):
            t_sim, t_sim_loop, y_sim = simwire_run(fmus, folder)
            t_c, t_c_loop, y_c = hand_c(fmus, fn, names)
            t_py, y_py = fmpy_loop(fmus)
            for key, value in zip(times, (t_sim, t_sim_loop, t_c, t_c_loop, t_py)):
                times[key].append(value)
            diff_c = max(diff_c, float(np.max(np.abs(y_sim - y_c))))
            diff_py = max(diff_py, float(np.max(np.abs(y_sim - y_py))))
    best = {k: min(v) for k, v in times.items()}

    def line(label, key):
        t = best[key]
        print(f"  {label:<34}{1e3 * t:8.2f} ms  ({1e6 * t / STEPS:6.3f} us/step)")
    print(f"two native FMUs (sine -> pid -> motor), {STEPS} communication steps of {H:g} s, "
          f"best of {args.repeat}")
    line("simwire model.run() (native)", "sim")
    line("  of which the native loop", "sim_loop")
    line("hand C master, whole", "c")
    line("  of which the C loop", "c_loop")
    line("fmpy loop (instantiate..free)", "py")
    print(f"  simwire / hand C        {best['sim'] / best['c']:6.2f}   (W2 target <= 1.2)")
    print(f"  simwire loop / C loop   {best['sim_loop'] / best['c_loop']:6.2f}")
    print(f"  simwire / fmpy loop     {best['sim'] / best['py']:6.2f}   (target <= 1.3)")
    print(f"  max |angle difference|: simwire - hand C {diff_c:.2e}, simwire - fmpy loop {diff_py:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
