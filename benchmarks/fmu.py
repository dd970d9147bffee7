"""Co-simulation overhead: two exported FMUs chained inside simwire vs a hand-written loop.

``python -m benchmarks.fmu``: exports motor_pid's PID and DC motor as native (C) FMUs,
chains them (sine -> pid FMU -> motor FMU -> recorder) for 20,000 communication steps in
a simwire diagram (``type: fmu`` blocks), and, in the same run, drives the same two FMUs
with a loop over fmpy's low-level FMI 2.0 API making the same calls per step (set the
PID's input, read its output -- it feeds through --, read the motor's angle, set the
motor's voltage, doStep both) and storing the same values.  Prints both wall times (best
of ``--repeat``) and their ratio; the target is <= 1.3.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

STEPS = 20_000
H = 1e-4
REPO = Path(__file__).resolve().parents[1]


def export(folder: Path) -> dict:
    from simwire.fmus.export import export_fmu
    diagram = REPO / "diagrams" / "motor_pid.yaml"
    return {b: export_fmu(diagram, folder / f"{b}.fmu", block=b, backend="c") for b in ("pid", "motor")}


def simwire_run(fmus: dict, folder: Path) -> tuple[float, np.ndarray]:
    from simwire.compiler import compile as compile_model
    from simwire.diagram import load_diagram
    spec = {"name": "fmu_chain", "time": {"stop": STEPS * H, "step": H},
            "blocks": {"v": {"type": "source.sine", "amplitude": 1.0, "frequency": 20.0},
                       "zero": {"type": "source.constant", "value": 0.0},
                       "pid": {"type": "fmu", "path": str(fmus["pid"])},
                       "motor": {"type": "fmu", "path": str(fmus["motor"])},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["v.out -> pid.in", "zero.out -> [pid.reference, pid.measurement, motor.load]",
                        "pid.out -> motor.voltage", "motor.angle -> rec.angle"]}
    path = folder / "chain.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    model = compile_model(load_diagram(path))
    started = time.perf_counter()
    result = model.run()
    return time.perf_counter() - started, result["rec.angle"]


def hand_loop(fmus: dict) -> tuple[float, np.ndarray]:
    """The same FMI calls, written directly against fmpy.fmi2.FMU2Slave."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    units, folders = {}, []
    for name, fmu in fmus.items():
        md = read_model_description(str(fmu))
        folder = extract(str(fmu))
        folders.append(folder)
        slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        units[name] = (slave, vr)
    pid, pvr = units["pid"]
    motor, mvr = units["motor"]
    angle = np.zeros(STEPS + 1)
    started = time.perf_counter()
    for slave in (pid, motor):
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
    pid_in = [pvr["in"], pvr["reference"], pvr["measurement"]]
    pid_out, m_in, m_out = [pvr["out"]], [mvr["voltage"], mvr["load"]], [mvr["angle"]]
    for k in range(STEPS + 1):
        t = k * H
        pid.setReal(pid_in, [math.sin(20.0 * t), 0.0, 0.0])
        volt = pid.getReal(pid_out)[0]
        angle[k] = motor.getReal(m_out)[0]
        if k == STEPS:
            break
        motor.setReal(m_in, [volt, 0.0])
        pid.doStep(t, H)
        motor.doStep(t, H)
    for slave in (pid, motor):
        slave.terminate()
        slave.freeInstance()
    elapsed = time.perf_counter() - started
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
    return elapsed, angle


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of each, best taken (default 3)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="simwire_bench_fmu_") as tmp:
        folder = Path(tmp)
        fmus = export(folder)
        sim_times, hand_times = [], []
        for _ in range(args.repeat):
            t_sim, y_sim = simwire_run(fmus, folder)
            t_hand, y_hand = hand_loop(fmus)
            sim_times.append(t_sim)
            hand_times.append(t_hand)
        diff = float(np.max(np.abs(y_sim - y_hand)))
    best_sim, best_hand = min(sim_times), min(hand_times)
    ratio = best_sim / best_hand
    print(f"two native FMUs (pid -> motor), {STEPS} communication steps of {H:g} s")
    print(f"  simwire master (type: fmu):  {best_sim:.3f} s  ({1e6 * best_sim / STEPS:.1f} us/step)")
    print(f"  hand loop over fmpy.fmi2:    {best_hand:.3f} s  ({1e6 * best_hand / STEPS:.1f} us/step)")
    print(f"  ratio {ratio:.2f} (target <= 1.3); max |angle difference| {diff:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
