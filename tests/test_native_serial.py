"""C for the serial-arm blocks (kinematics.serial_fk, dynamics.serial_inverse,
plant.serial_arm, plant.serial_arm_motors), generated from the sympy model.

Expected values: the Python master on the same compiled diagram.  The arm's functions are
the same cse'd expressions printed to C instead of numpy/math, so they agree bit for bit
here; the forward dynamics' LU solve groups a few sums differently from OpenBLAS's
(``numpy.linalg.solve``), so the plants agree to rounding.  The bound everywhere is 1e-12
relative to the signal's size (the runs below stay below ~1e-14).
"""

from __future__ import annotations

import ctypes
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml

from simwire.cbuild import build_cached, find_compiler
from simwire.compiler import Batch, compile
from simwire.diagram import load_diagram
from simwire.robotics import arm as arm_module
from simwire.robotics import codegen, derive, load_arm, load_spec

from conftest import DIAGRAMS, REPO, assert_same_results, load_text, member_spread as spread
from conftest import run_both_engines as both

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

MODEL = DIAGRAMS / "models" / "exo_arm.yaml"
SOLVERS = ["rk4", "heun", "euler"]
WORST = {}                                   # largest relative difference seen, per test


def assert_same(py, nat, tol=1e-12, label=""):
    worst = assert_same_results(py, nat, tol, worst=WORST, key=label)
    print(f"{label}: max relative difference {worst:.2e}")


def write(tmp_path, text, **fmt):
    return load_text(tmp_path, text.format(model=MODEL, **fmt))


@pytest.fixture(scope="module")
def other_model(tmp_path_factory):
    """exo_arm with heavier links: another model hash, so another C prefix."""
    spec = yaml.safe_load(MODEL.read_text())
    spec["name"] = "exo_arm_heavy"
    for frame in spec["frames"]:
        if "mass" in frame:
            frame["mass"] *= 1.5
    path = tmp_path_factory.mktemp("models") / "heavy.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


# ---------------------------------------------------------------------- the generated C itself
def test_generated_c_functions_equal_the_generated_python():
    arm = load_arm(MODEL)
    pre, nf = arm.c_prefix, len(arm.spec.frames)
    wrap = "".join(
        f"void t_{name}({', '.join(f'const double *{a}' for a in args)}, double *o) "
        f"{{ {pre}_{name}({', '.join(args)}, o); }}\n"
        for name, args in [("frames", "q"), ("jacobian", "q"), ("mass", "q"), ("coriolis", ("q", "qd")),
                           ("gravity", ("q", "g")), ("inverse", ("q", "qd", "qdd", "g")),
                           ("mass_bias", ("q", "qd", "g"))])
    wrap += (f"void t_forward(const double *q, const double *qd, const double *tau, const double *g, "
             f"const double *d, const double *a, double *o) {{ {pre}_forward(q, qd, tau, g, d, a, o); }}\n")
    lib = ctypes.CDLL(str(build_cached("#include <math.h>\n" + arm.c_support() + wrap, prefix="t")))

    def c(name, width, *args):
        out = np.zeros(width)
        arrays = [None if a is None else np.ascontiguousarray(a, dtype=float) for a in args]   # kept alive
        getattr(lib, f"t_{name}")(*(None if a is None else ctypes.c_void_p(a.ctypes.data) for a in arrays),
                                  ctypes.c_void_p(out.ctypes.data))
        return out

    rng = np.random.default_rng(7)
    n, g, worst = arm.n, arm.gravity, 0.0
    for _ in range(200):
        q, qd, qdd, tau = (rng.uniform(-3, 3, n) for _ in range(4))
        # the public methods of the arm: one member runs the generated scalar Python,
        # two members (the jacobian, mass_bias) the generated batched numpy
        np.testing.assert_array_equal(c("frames", 12 * nf, q), arm.frames(q)[0, :, :3, :].reshape(-1))
        np.testing.assert_array_equal(c("jacobian", 6 * n, q), arm.jacobian(np.stack([q, q]))[0].reshape(-1))
        np.testing.assert_array_equal(c("mass", n * n, q), arm.mass(q)[0].reshape(-1))
        np.testing.assert_array_equal(c("coriolis", n * n, q, qd), arm.coriolis(q, qd)[0].reshape(-1))
        np.testing.assert_array_equal(c("gravity", n, q, g), arm.gravity_torque(q, g)[0])
        np.testing.assert_array_equal(c("inverse", n, q, qd, qdd, g), arm.inverse(q, qd, qdd)[0])
        M, bias = arm.mass_bias(np.stack([q, q]), np.stack([qd, qd]), np.stack([g, g]))
        np.testing.assert_array_equal(c("mass_bias", n * n + n, q, qd, g),
                                      np.concatenate([M[0].reshape(-1), bias[0]]))
        damping, armature = rng.uniform(0, 1, n), rng.uniform(0, 0.2, n)
        for d, a in [(damping, armature), (damping, None), (None, None)]:
            ref = arm.forward(q, qd, tau, g, d, a)[0]
            worst = max(worst, np.max(np.abs(c("forward", n, q, qd, tau, g, d, a) - ref)) / np.max(np.abs(ref)))
    print(f"forward dynamics, C LU against numpy.linalg.solve: max relative difference {worst:.2e}")
    assert worst < 1e-14


# ---------------------------------------------------------------------- kinematics.serial_fk
FK = """
name: fk
time: {{stop: 0.3, step: 1e-3, solver: rk4}}
blocks:
  s:     {{type: source.sine, amplitude: [1.0, 0.7, 0.5], frequency: [3.0, 5.0, 7.0], phase: [0.1, 0.2, 0.3], bias: [0.2, -1.0, 0.6]}}
  integ: {{type: linear.integrator, x0: [0.3, 1.2, 0.9]}}
  fk:    {{type: kinematics.serial_fk, model: {model}, unit: mm}}
  fk_m:  {{type: kinematics.serial_fk, model: {model}}}
  heavy: {{type: kinematics.serial_fk, model: {other}}}
  rec:   {{type: sink.recorder}}
connect:
  - s.out -> integ.in
  - integ.out -> [fk.q, fk_m.q, heavy.q]
  - fk.position -> rec.pos
  - fk.joints -> rec.joints
  - fk.rotation -> rec.rot
  - fk_m.position -> rec.pos_m
  - heavy.joints -> rec.heavy
"""

FK_SWEEP = Batch(size=3, values={"s.amplitude": [[1.0, 0.7, 0.5], [2.0, 0.1, 0.3], [0.2, 1.5, 2.0]],
                                 "integ.x0": [[0.3, 1.2, 0.9], [0.0, 0.0, 0.0], [-1.0, 2.0, 0.4]]})


@pytest.mark.parametrize("solver", SOLVERS)
def test_serial_fk_equals_python(tmp_path, solver, other_model):
    d = write(tmp_path, FK, other=other_model)
    for batch in (None, FK_SWEEP):
        py, nat = both(d, batch=batch, solver=solver, run={"record_every": 2, "states": True})
        assert_same(py, nat, label="serial_fk")
    assert spread(nat, "rec.pos") > 1.0
    # two models in one diagram: two prefixes; the two blocks sharing an arm emit its C once
    model = compile(d, engine="native")
    source = _engine_source(model)
    arms = {b.block.arm.c_prefix for b in model.major if hasattr(b.block, "arm")}
    assert len(arms) == 2
    for prefix in arms:
        assert source.count(f"static void {prefix}_frames(") == 1


def _engine_source(model):
    """The C of the native engine's loop, as the public emitter prints it."""
    return model.native_emitter().loop_source()


# ---------------------------------------------------------------------- dynamics.serial_inverse
INVERSE = """
name: inverse
time: {{stop: 0.3, step: 1e-3, solver: rk4}}
blocks:
  q:     {{type: source.sine, amplitude: [1.0, 0.7, 0.5], frequency: [3.0, 5.0, 7.0], phase: [0.1, 0.2, 0.3], bias: [0.2, -1.0, 0.6]}}
  qd:    {{type: source.sine, amplitude: [3.0, 3.5, 3.5], frequency: [3.0, 5.0, 7.0], phase: [1.67, 1.77, 1.87]}}
  qdd:   {{type: source.step, time: 0.05, initial: [0.0, 1.0, -2.0], final: [3.0, -4.0, 5.0]}}
  inv:   {{type: dynamics.serial_inverse, model: {model}, friction: {friction}{gravity}}}
  integ: {{type: linear.integrator}}
  rec:   {{type: sink.recorder}}
connect:
  - q.out -> inv.q
  - qd.out -> inv.qdot
  - qdd.out -> inv.qddot
  - inv.torque -> [integ.in, rec.tau]
  - integ.out -> rec.impulse
"""

INVERSE_SWEEP = Batch(size=3, values={"inv.friction": [[0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [1.0, 0.5, 0.05]],
                                      "inv.gravity": [[0, 0, -9.81], [0, 0, -1.62], [0.5, 1.0, -9.0]],
                                      "q.amplitude": [1.0, 0.5, 2.0]})


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("friction,gravity", [("[0.1, 0.2, 0.3]", ", gravity: [0, 0, -1.62]"), ("0", "")])
def test_serial_inverse_equals_python(tmp_path, solver, friction, gravity):
    d = write(tmp_path, INVERSE, friction=friction, gravity=gravity)
    py, nat = both(d, solver=solver, run={"record_every": 2, "states": True})   # inverse_s: the scalar code
    assert_same(py, nat, label="serial_inverse")
    py, nat = both(d, batch=INVERSE_SWEEP, solver=solver, run={"record_every": 2})  # numpy over the batch
    assert_same(py, nat, label="serial_inverse")
    assert spread(nat, "rec.tau") > 1e-2


# ---------------------------------------------------------------------- plant.serial_arm
ARM = """
name: arm
time: {{stop: 0.3, step: 1e-3, solver: rk4}}
blocks:
  hold:  {{type: source.constant, value: [0.0, 0.6, 0.2]}}
  dist:  {{type: source.sine, amplitude: [0.05, 0.1, 0.02], frequency: 4.0}}
  tau:   {{type: math.sum, signs: "++"}}
  arm:   {{type: plant.serial_arm, model: {model}, friction: [0.05, 0.05, 0.02], q0: [0.3, -1.2, 0.8], qdot0: [0.0, 0.5, -0.5]}}
  push:  {{type: source.step, time: 0.1, initial: [0.0, 0.0, 0.0], final: [0.2, -0.5, 0.1]}}
  free:  {{type: plant.serial_arm, model: {model}, q0: [0.3, -1.2, 0.8]}}
  rec:   {{type: sink.recorder}}
connect:
  - hold.out -> tau.in1
  - dist.out -> tau.in2
  - tau.out -> [arm.torque, rec.tau]
  - arm.q -> rec.q
  - arm.qdot -> rec.qd
  - arm.qddot -> rec.qdd
  - push.out -> free.torque
  - free.q -> rec.free_q
  - free.qddot -> rec.free_qdd
"""

ARM_SWEEP = Batch(size=3, values={"arm.friction": [[0.05, 0.05, 0.02], [0.0, 0.0, 0.0], [0.5, 0.2, 0.1]],
                                  "free.friction": [0.0, 0.1, 0.3], "free.qdot0": [[0.0] * 3, [1.0] * 3, [0.5, -2.0, 1.0]],
                                  "arm.q0": [[0.3, -1.2, 0.8], [0.0, 0.0, 0.0], [1.0, -0.5, 1.5]],
                                  "arm.gravity": [[0, 0, -9.81], [0, 0, -1.62], [0.5, 1.0, -9.0]],
                                  "hold.value": [[0.0, 0.6, 0.2], [0.1, 0.0, 0.0], [-0.2, 1.0, 0.5]]})


@pytest.mark.parametrize("solver", SOLVERS)
def test_serial_arm_equals_python(tmp_path, solver):
    d = write(tmp_path, ARM)
    for batch in (None, ARM_SWEEP):
        py, nat = both(d, batch=batch, solver=solver, run={"record_every": 2, "states": True})
        assert_same(py, nat, label="serial_arm")
    assert spread(nat, "rec.q") > 1e-2
    assert np.max(np.abs(nat["rec.qdd"])) > 1.0        # the arm moved: the solve mattered


# ---------------------------------------------------------------------- plant.serial_arm_motors
MOTORS = """
name: motors
time: {{stop: 0.2, step: 2e-4, solver: rk4}}
blocks:
  ref:   {{type: source.step, time: 0.02, initial: [0.3, -1.2, 0.8], final: [0.6, -0.8, 0.4]}}
  err:   {{type: math.sum, signs: "+-"}}
  pid:   {{type: control.pid, kp: 20.0, ki: 5.0, kd: 0.5, N: 200}}
  load:  {{type: source.constant, value: [0.1, -0.2, 0.05]}}
  arm:   {{type: plant.serial_arm_motors, model: {model}, n: [50, 80, 30], Jm: 2e-5, Bm: 1e-6, Km: 0.05,
           Kb: 0.05, Ra: 1.2, La: 1e-3, friction: 0.01, q0: [0.3, -1.2, 0.8]}}
  rec:   {{type: sink.recorder}}
connect:
  - ref.out -> err.in1
  - arm.q -> [err.in2, rec.q]
  - err.out -> pid.in
  - pid.out -> [arm.voltage, rec.volts]
{load}
  - arm.qdot -> rec.qd
  - arm.qddot -> rec.qdd
  - arm.current -> rec.i
  - arm.torque -> rec.tau
"""

MOTORS_SWEEP = Batch(size=3, values={"arm.Km": [[0.05] * 3, [0.03] * 3, [0.08, 0.05, 0.02]],
                                     "arm.n": [[50, 80, 30], [20, 20, 20], [100, 60, 40]],
                                     "arm.La": [1e-3, 2e-3, 5e-4], "arm.Ra": [1.2, 0.8, 2.0],
                                     "arm.friction": [[0.01] * 3, [0.0] * 3, [0.1, 0.05, 0.02]],
                                     "arm.Jm": [2e-5, 1e-5, 4e-5], "arm.Bm": [1e-6, 0.0, 1e-5],
                                     "arm.Kb": [0.05, 0.04, 0.06],
                                     "arm.gravity": [[0, 0, -9.81], [0, 0, -1.62], [0.5, 1.0, -9.0]],
                                     "arm.q0": [[0.3, -1.2, 0.8], [0.0, 0.0, 0.0], [1.0, -0.5, 1.5]]})


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("load", ["  - load.out -> arm.load", "  - load.out -> rec.load"])  # open: zeros, width 1
def test_serial_arm_motors_equals_python(tmp_path, solver, load):
    d = write(tmp_path, MOTORS, load=load)
    for batch in (None, MOTORS_SWEEP):
        py, nat = both(d, batch=batch, solver=solver, run={"record_every": 5, "states": True})
        assert_same(py, nat, label="serial_arm_motors")
    assert spread(nat, "rec.q") > 1e-2 and spread(nat, "rec.i") > 1e-2


# ---------------------------------------------------------------------- caching of the C
@pytest.fixture
def fresh_caches(monkeypatch):
    for name in ("_LOADED", "_C_LOADED", "_DERIVED"):
        monkeypatch.setattr(arm_module, name, {})


def _counting(monkeypatch, calls):
    real = codegen.c_function_source

    def counting(fn, prefix):
        calls.append(fn.name)
        return real(fn, prefix)
    monkeypatch.setattr(codegen, "c_function_source", counting)


def test_generated_c_is_cached(tmp_path, monkeypatch, fresh_caches):
    spec = load_spec(MODEL)
    calls = []
    _counting(monkeypatch, calls)
    first = arm_module.SerialArm.from_spec(spec, folder=tmp_path).c_support()
    assert calls and list(tmp_path.glob("arm_*.c"))
    # a new process: nothing in memory; neither sympy printing nor a derivation may run
    for name in ("_LOADED", "_C_LOADED", "_DERIVED"):
        getattr(arm_module, name).clear()

    def refuse(*args, **kw):
        raise AssertionError("the C was generated again instead of read from the cache")
    monkeypatch.setattr(codegen, "c_function_source", refuse)
    monkeypatch.setattr(codegen, "c_support_source", refuse)
    monkeypatch.setattr(derive.Derivation, "functions", refuse)
    again = arm_module.SerialArm.from_spec(spec, folder=tmp_path).c_support()
    assert again == first
    # a damaged file is not trusted: generated again
    c_file = next(tmp_path.glob("arm_*.c"))
    c_file.write_text(c_file.read_text().replace("sin(", "cos(", 1))
    arm_module._C_LOADED.clear()
    with pytest.raises(AssertionError, match="generated again"):
        arm_module.SerialArm.from_spec(spec, folder=tmp_path).c_support()


def test_c_key_follows_the_generator_source(tmp_path, monkeypatch, fresh_caches):
    spec = load_spec(MODEL)
    fake = tmp_path / "codegen.py"
    fake.write_text("# C printer, first version\n")
    monkeypatch.setattr(arm_module, "_GENERATORS", [fake])
    calls = []
    _counting(monkeypatch, calls)
    arm1 = arm_module.SerialArm.from_spec(spec, folder=tmp_path)
    text1 = arm1.c_support()
    generated = len(calls)
    arm_module._C_LOADED.clear()
    arm_module._LOADED.clear()
    assert arm_module.SerialArm.from_spec(spec, folder=tmp_path).c_support() == text1
    assert len(calls) == generated                       # same generator: from the cache
    fake.write_text("# C printer, second version\n")
    arm_module._LOADED.clear()
    arm2 = arm_module.SerialArm.from_spec(spec, folder=tmp_path)
    text2 = arm2.c_support()
    assert len(calls) == 2 * generated                   # changed: printed again
    assert arm2.c_prefix != arm1.c_prefix and arm2.c_prefix in text2 and arm1.c_prefix not in text2


def test_warm_cache_compiles_native_arm_without_sympy(tmp_path):
    d = tmp_path / "d.yaml"
    d.write_text(MOTORS.format(model=MODEL, load="  - load.out -> arm.load"))
    compile(load_diagram(d), engine="native")             # warms the .py and the .c
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        import json, sys
        from simwire.compiler import compile
        from simwire.diagram import load_diagram
        model = compile(load_diagram({str(d)!r}), engine="native")
        print(json.dumps({{"engine": model.engine, "sympy": "sympy" in sys.modules}}))
    """)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out == {"engine": "native", "sympy": False}


# ---------------------------------------------------------------------- both C bodies of the plants
MOTORS_OPEN = """
name: motors_open
time: {{stop: 0.1, step: 2e-4, solver: {solver}}}
blocks:
  volts: {{type: source.sine, amplitude: [2.0, -3.0, 1.5], frequency: 5.0, bias: [0.5, 0.0, -0.2]}}
  load:  {{type: source.step, time: 0.03, initial: 0.0, final: 0.05}}
  arm:   {{type: plant.serial_arm_motors, model: {model}, n: [50, 80, 30], Jm: 2e-5, Bm: 1e-6, Km: 0.05,
           Kb: 0.05, Ra: 1.2, La: 1e-3, friction: 0.01, q0: [0.3, -1.2, 0.8]}}
  rec:   {{type: sink.recorder}}
connect:
  - volts.out -> arm.voltage
  - load.out -> arm.load
  - arm.q -> rec.q
  - arm.qddot -> rec.qdd
  - arm.current -> rec.i
"""


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("combined", [True, False])
def test_plants_separate_and_combined_bodies(tmp_path, monkeypatch, solver, combined):
    """Outputs and derivatives in one C body (when the engine may) or in two: both as Python.
    Without a feedback loop the plants' inputs are ready first, so the engine combines."""
    from simwire.blocks import serial
    if not combined:
        real = serial._ArmBlock._native
        monkeypatch.setattr(serial._ArmBlock, "_native",
                            lambda self, p, out, der="", P=(), both="": real(self, p, out, der, P, ""))
    cases = [(ARM, {}, ARM_SWEEP), (MOTORS_OPEN, {"solver": solver}, None)]
    for text, fmt, batch in cases:
        d = write(tmp_path, text, **fmt)
        py, nat = both(d, batch=batch, solver=solver, run={"states": True})
        assert_same(py, nat, label="plants, combined" if combined else "plants, separate")
