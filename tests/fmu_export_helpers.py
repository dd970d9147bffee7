"""Shared helpers of the C FMU tests (FMI 2.0 :mod:`test_fmu_conformance_c`, FMI 3.0
:mod:`test_fmu_export_c3`): the first-order lag diagram, its exact solutions, simwire's
native run on the step grid, arbitrary communication steps, and fmpy slaves with named
variables for both FMI versions."""

from __future__ import annotations

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram

T0, STOP, H, TAU, U = 0.2, 0.6, 1e-3, 0.2, 2.0
W, A = 2 * np.pi, 1.5  # the sine's angular frequency (rad/s) and amplitude
SINE = {"type": "source.sine", "amplitude": A, "frequency": W, "phase": 0.3}


def lag_diagram(source=None, solver="rk4", gain=False):
    """``src -> lag -> rec``: a first-order lag 1 / (tau s + 1) from t0 = 0.2; with
    ``gain``, ``src -> lag -> g -> rec`` (a unit gain ``g``: expm steps a fused group)."""
    src = source or {"type": "source.step", "time": 0.0, "initial": U, "final": U}
    blocks = {"src": src, "lag": {"type": "linear.tf", "num": [1.0], "den": [TAU, 1.0]}}
    connect = ["src.out -> lag.in", "lag.out -> rec.y"]
    if gain:
        blocks["g"] = {"type": "math.gain", "k": 1.0}
        connect = ["src.out -> lag.in", "lag.out -> g.in", "g.out -> rec.y"]
    blocks["rec"] = {"type": "sink.recorder"}
    return {"name": "lag", "time": {"start": T0, "stop": STOP, "step": H, "solver": solver},
            "blocks": blocks, "connect": connect}


def motor_diagram(theta0=None, start=0.0, stop=0.05):
    """motor_pid's DC motor alone at a constant 1.5 V (step 1e-4, RK4), angle, speed and
    current recorded: simwire's native run of an exported ``motor`` driven with 1.5 V."""
    motor = {"type": "motor.dc", "Jm": 0.1, "Bm": 1e-4, "Km": 0.633, "Kb": 0.633, "Ra": 0.3, "La": 12e-3}
    if theta0 is not None:
        motor["theta0"] = theta0
    return {"name": "motor_only", "time": {"start": start, "stop": stop, "step": 1e-4, "solver": "rk4"},
            "blocks": {"v": {"type": "source.step", "time": 0.0, "initial": 1.5, "final": 1.5},
                       "motor": motor, "rec": {"type": "sink.recorder"}},
            "connect": ["v.out -> motor.voltage", "motor.angle -> rec.angle", "motor.speed -> rec.speed",
                        "motor.current -> rec.current"]}


def exact_constant(t):
    return U * (1.0 - np.exp(-(np.asarray(t) - T0) / TAU))


def exact_sine(t):
    """The lag's exact response to ``A sin(W t + 0.3)`` from y(t0) = 0."""
    t = np.asarray(t, dtype=float)
    gain, lag = A / np.hypot(1.0, W * TAU), np.arctan(W * TAU)
    steady = lambda s: gain * np.sin(W * s + 0.3 - lag)  # noqa: E731
    return steady(t) - steady(T0) * np.exp(-(t - T0) / TAU)


def reference(path, signal="rec.y"):
    """simwire's native run: its times and ``signal``, one row per grid point."""
    ref = compile_model(load_diagram(path), engine="native").run()
    return np.asarray(ref.time), np.asarray(ref[signal]).reshape(len(ref.time), -1)


def on_grid(t):
    """Grid indices of the times that are grid points (else -1)."""
    k = np.rint((np.asarray(t) - T0) / H).astype(int)
    return np.where(np.abs(np.asarray(t) - (T0 + k * H)) < 1e-12, k, -1)


def arbitrary_steps(total, seed=7):
    """Communication steps summing to ``total`` (a whole number of steps h): runs of 1 to 4
    steps h, each cut into 1 to 3 random pieces (0.1 h and up), so that points off the
    grid and on it alternate."""
    rng = np.random.default_rng(seed)
    steps, left = [], int(round(total / H))
    while left:
        m = min(left, int(rng.integers(1, 5)))
        cuts = np.sort(rng.uniform(0.1, m - 0.1, int(rng.integers(0, 3))))
        edges = np.concatenate([[0.0], cuts, [m]]) * H
        steps += [float(d) for d in np.diff(edges) if d > 0.05 * H]
        left -= m
    return steps


class NamedSlave:
    """An instance of an FMU under one of fmpy's slave classes, named variables, at T0 after
    initialization.  Subclasses: :meth:`_start` (instantiate and initialize), ``_set`` and
    ``_get`` (the real-variable calls)."""

    slave_class = None

    def __init__(self, fmu, unzipped=None, name="inst", stop=None, **start):
        md = read_model_description(fmu)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.unzipped = unzipped or extract(fmu)
        self.fmu = self.slave_class(guid=md.guid, unzipDirectory=self.unzipped,
                                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._start(stop, **start)
        self.t = T0

    def set(self, **values):
        self._set([self.vr[k] for k in values], list(values.values()))

    def get(self, *names):
        return np.array(self._get([self.vr[n] for n in names]))

    def step(self, dt):
        flags = self.fmu.doStep(self.t, dt)
        self.t += dt
        return flags

    def walk(self, steps, *names):
        """``doStep`` over ``steps``; the outputs after each."""
        out = []
        for dt in steps:
            self.step(dt)
            out.append(self.get(*names))
        return np.array(out)

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


class Slave(NamedSlave):
    """An FMI 2.0 FMU under fmpy's FMU2Slave."""

    slave_class = FMU2Slave

    def _start(self, stop):
        self.fmu.instantiate(callbacks=None)
        self.fmu.setupExperiment(startTime=T0, stopTime=stop)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def _set(self, vrs, values):
        self.fmu.setReal(vrs, values)

    def _get(self, vrs):
        return self.fmu.getReal(vrs)


class Slave3(NamedSlave):
    """An FMI 3.0 FMU under fmpy's FMU3Slave (``log``: its logMessage callback)."""

    slave_class = FMU3Slave

    def _start(self, stop, log=None):
        self.fmu.instantiate(logMessage=log)
        self.fmu.enterInitializationMode(startTime=T0, stopTime=stop)
        self.fmu.exitInitializationMode()

    def _set(self, vrs, values):
        self.fmu.setFloat64(vrs, values)

    def _get(self, vrs):
        return self.fmu.getFloat64(vrs)
