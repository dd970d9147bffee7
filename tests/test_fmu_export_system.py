"""Exported FMUs wired back into diagrams (``type: fmu``): the shipped *_fmu.yaml diagrams
against their native originals, and the documented co-simulation error.

Co-simulation error (documented in the FMU export docs and the diagrams): an FMU block is
exchanged at communication points ``t_j = j H``; its inputs are held over ``[t_j, t_j+1)``
(a delay of H/2 on average) and, read at every master step, its outputs are held between
points (up to H more).  For an output y with no direct feedthrough this gives, to first
order in H, ``|y_cosim - y_native| <= 0.5 H max|y'|`` at the communication points and
``<= 1.5 H max|y'|`` at every master step.  With holds on both exchanged signals written
into the native diagram, the two are the same computation: equal to rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from simwire.block import block_class
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.fmus.export import export_fmu

from conftest import DIAGRAMS, write_diagram

pytestmark = pytest.mark.skipif(block_class("fmu") is None, reason="FMU import block (type: fmu) missing")


def run(path, overrides=None):
    return compile_model(load_diagram(path, overrides=overrides)).run()


@pytest.fixture(scope="module")
def motor_fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("motor_fmus")
    return {b: export_fmu(DIAGRAMS / "motor_pid.yaml", folder / f"motor_{b}.fmu", block="motor", backend=b)
            for b in ("c", "python")}


def held_native(tmp_path, stop):
    """motor_pid.yaml with zero-order holds on the voltage and the angle, written out."""
    spec = yaml.safe_load((DIAGRAMS / "motor_pid.yaml").read_text())
    spec["time"]["stop"] = stop
    spec["blocks"]["hold_v"] = {"type": "linear.zoh", "sample_time": 1e-4}
    spec["blocks"]["hold_a"] = {"type": "linear.zoh", "sample_time": 1e-4}
    spec["connect"] = ["ref.out -> [err.in1, rec.reference]", "err.out -> pid.in",
                       "pid.out -> [hold_v.in, rec.voltage]", "hold_v.out -> motor.voltage",
                       "motor.angle -> [hold_a.in, rec.angle]", "hold_a.out -> err.in2",
                       "motor.current -> rec.current"]
    return run(write_diagram(tmp_path, spec, "held.yaml"))


def test_motor_pid_with_the_motor_as_native_fmu(motor_fmus, tmp_path):
    stop = 2.0
    mixed = run(DIAGRAMS / "motor_pid_fmu.yaml", {"motor.path": str(motor_fmus["c"]), "time.stop": stop})
    held = held_native(tmp_path, stop)
    for name in ("rec.angle", "rec.voltage", "rec.current"):
        assert np.max(np.abs(mixed[name] - held[name])) < 1e-9, name
    native = run(DIAGRAMS / "motor_pid.yaml", {"time.stop": stop})
    error = np.abs(mixed["rec.angle"] - native["rec.angle"])
    # the stated tolerance of motor_pid_fmu.yaml: the derivative kick (418 V decaying at
    # N = 1000 rad/s, i.e. over 10 steps) exchanged at 1e-4 s
    assert 0.01 < error.max() < 0.03
    assert error[mixed.time >= 1.0].max() < 1e-3


def test_python_and_native_motor_fmus_agree(motor_fmus):
    runs = [run(DIAGRAMS / "motor_pid_fmu.yaml", {"motor.path": str(motor_fmus[b]), "time.stop": 0.2})
            for b in ("c", "python")]
    assert np.max(np.abs(runs[0]["rec.angle"] - runs[1]["rec.angle"])) < 1e-9
    assert np.max(np.abs(runs[0]["rec.angle"])) > 0.5


@pytest.mark.parametrize("multiple", [1, 10])
def test_documented_cosimulation_error_of_a_continuous_block(motor_fmus, tmp_path, multiple):
    """Python-backed motor driven by 10 sin(4 pi t) V, exchanged every `multiple` steps."""
    h, H = 1e-4, 1e-4 * multiple
    spec = {"name": "cosim_error", "time": {"stop": 1.0, "step": h},
            "blocks": {"v": {"type": "source.sine", "amplitude": 10, "frequency": "4*pi"},
                       "zero": {"type": "source.constant", "value": 0},
                       "native": {"type": "motor.dc", "Jm": 0.1, "Bm": 1e-4, "Km": 0.633, "Kb": 0.633,
                                  "Ra": 0.3, "La": 12e-3},
                       "fmu": {"type": "fmu", "path": str(motor_fmus["python"]), "step_multiple": multiple},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["v.out -> [native.voltage, fmu.voltage]", "zero.out -> fmu.load",
                        "native.angle -> rec.native", "fmu.angle -> rec.fmu", "native.speed -> rec.speed"]}
    r = run(write_diagram(tmp_path, spec))
    error = np.abs(r["rec.fmu"] - r["rec.native"])
    slope = np.max(np.abs(r["rec.speed"]))          # max |d angle / dt|, rad/s
    points = error[::multiple]
    assert points.max() <= 0.5 * H * slope * 1.02
    assert error.max() <= 1.5 * H * slope * 1.02
    assert error.max() >= 0.4 * H * slope           # the estimate is the actual size


def test_knee_pd_with_the_pd_as_native_fmu(winter_dir, tmp_path):
    """The discrete PD exchanged at every master step: knee_pd.yaml to rounding."""
    fmu = export_fmu(DIAGRAMS / "knee_pd.yaml", tmp_path / "knee_pd.fmu", block="pd", backend="c")
    mixed = run(DIAGRAMS / "knee_pd_fmu.yaml", {"pd.path": str(fmu)})
    native = run(DIAGRAMS / "knee_pd.yaml")
    assert np.max(np.abs(native["rec.knee"])) > 0.5
    for name in ("rec.knee", "rec.pd", "rec.torque"):
        assert np.max(np.abs(mixed[name] - native[name])) < 1e-9, name


def _exo_error(tmp_path, step):
    same = {"time.solver": "rk4", "time.step": step}
    paths = {f"m{j}.path": str(export_fmu(DIAGRAMS / "exo_pid.yaml", tmp_path / f"exo_m{j}_{step}.fmu",
                                          block=f"m{j}", backend="c", overrides=same))
             for j in (1, 2, 3)}
    mixed = run(DIAGRAMS / "exo_pid_fmu.yaml", {**paths, **same, "time.stop": 4})
    native = run(DIAGRAMS / "exo_pid.yaml", {**same, "time.stop": 4})
    assert np.ptp(native["rec.pos"][:, 1]) > 1e-2  # joint 2 sags under the arm's weight
    return np.max(np.abs(mixed["rec.pos"] - native["rec.pos"]))


def test_exo_joints_as_native_fmus(tmp_path):
    """exo_pid_fmu.yaml's motor FMUs against exo_pid.yaml at the same step and solver.  In
    the closed loop the co-simulation error is first order in H: halving H halves it."""
    coarse, fine = _exo_error(tmp_path, 0.005), _exo_error(tmp_path, 0.0025)
    assert coarse < 1e-2
    assert 1.7 < coarse / fine < 2.3
