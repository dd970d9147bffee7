"""The master: solver order, time grid, multi-rate hits, ZOH loops, batches, co-simulation seam."""

from __future__ import annotations

from fractions import Fraction

import control as ct
import numpy as np
import pytest

from simwire.compiler import Batch
from simwire.block import Block, Port

from conftest import HeldUnit, compile_spec, run_spec


def _riccati(stop, step, solver):
    """x' = -cos(t) x^2, x(0) = 1: x(t) = 1 / (1 + sin t)."""
    return {
        "name": "riccati",
        "time": {"stop": stop, "step": step, "solver": solver},
        "blocks": {
            "c": {"type": "source.sine", "amplitude": -1, "frequency": 1, "phase": "pi/2"},
            "sq": {"type": "math.product", "ops": "***"},
            "x": {"type": "linear.integrator", "x0": 1},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["x.out -> [sq.in1, sq.in2, rec.x]", "c.out -> sq.in3", "sq.out -> x.in"],
    }


@pytest.mark.parametrize("solver, order, steps", [
    ("rk4", 4, [0.1, 0.05, 0.025, 0.0125]),
    ("heun", 2, [0.05, 0.025, 0.0125, 0.00625]),
    ("euler", 1, [0.02, 0.01, 0.005, 0.0025]),
])
def test_convergence_order(tmp_path, solver, order, steps):
    stop = 2.0
    errors = []
    for h in steps:
        result = run_spec(tmp_path, _riccati(stop, h, solver))
        assert result.time[-1] == pytest.approx(stop)
        errors.append(np.max(np.abs(result["rec.x"] - 1 / (1 + np.sin(result.time)))))
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert order - 0.2 <= slope <= order + 0.2, (slope, errors)


def test_time_grid_is_integer_indexed(tmp_path):
    spec = _riccati(1.0, "1/3000", "rk4")
    result = run_spec(tmp_path, spec)
    k = np.arange(3001)
    assert len(result.time) == 3001
    np.testing.assert_array_equal(result.time, 0.0 + k * (1 / 3000))


def _counter(step, sample_time, offset=0, stop=None):
    return {
        "name": "counter",
        "time": {"stop": stop, "step": step},
        "parameters": {"T": "1/69.9"},
        "blocks": {
            "one": {"type": "source.constant", "value": 1},
            "add": {"type": "math.sum", "signs": "++"},
            "cnt": {"type": "linear.unit_delay", "sample_time": sample_time, "offset": offset},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["one.out -> add.in1", "cnt.out -> [add.in2, rec.n]", "add.out -> cnt.in"],
    }


def test_multirate_fires_every_tenth_step_without_drift(tmp_path):
    spec = _counter("T/10", "T", stop="2000*T")
    model = compile_spec(tmp_path, spec)
    # the ratio is exact in rational arithmetic, so the period is an integer
    assert model.graph.h == Fraction(1, 699)
    assert model.graph.periods["cnt"] == (10, 0)
    assert model.n_steps == 20000
    n = model.run()["rec.n"]
    k = np.arange(len(n))
    # a discrete output changes only on hits (k = 0, 10, 20, ...): there it shows the
    # number of updates made at the earlier hits
    np.testing.assert_array_equal(n, k // 10)
    # float arithmetic on t would drift: t_k / T for k = 10 m is not an integer for some m < 1e6
    T, h = 1 / 69.9, (1 / 69.9) / 10
    m = np.arange(1, 100001)
    assert np.any((10 * m * h) / T != m), "float comparison should show drift (test premise)"


def test_sample_offset(tmp_path):
    spec = _counter("T/10", "T", offset="3*T/10", stop="5*T")
    n = compile_spec(tmp_path, spec).run()["rec.n"]
    k = np.arange(len(n))
    hits = [j for j in range(len(n)) if j >= 3 and (j - 3) % 10 == 0]
    last_hit = [max([j for j in hits if j <= kk], default=-1) for kk in k]
    expected = [sum(1 for j in hits if j < last) for last in last_hit]
    np.testing.assert_array_equal(n, expected)


def test_zoh_discrete_pid_loop_matches_c2d(tmp_path):
    """A discrete PID around a continuous plant equals c2d(plant) in discrete feedback."""
    T, sub = 0.05, 10
    kp, ki, kd = 2.0, 1.5, 0.1
    spec = {
        "name": "sampled",
        "time": {"stop": 4.0, "step": T / sub},
        "blocks": {
            "r": {"type": "source.step"},
            "pid": {"type": "control.pid_discrete", "kp": kp, "ki": ki, "kd": kd, "sample_time": T},
            "zoh": {"type": "linear.zoh", "sample_time": T},
            "plant": {"type": "linear.tf", "num": [1], "den": [1, 1.2, 0]},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["r.out -> pid.reference", "plant.out -> [pid.measurement, zoh.in]",
                    "pid.out -> plant.in", "zoh.out -> rec.y"],
    }
    y = run_spec(tmp_path, spec)["rec.y"][::sub]
    z = ct.tf([1, 0], [1], T)
    D = kp + ki * T * z / (z - 1) + kd * (1 - 1 / z) / T
    G = ct.c2d(ct.tf([1], [1, 1.2, 0]), T, "zoh")
    closed = ct.feedback(D * G, 1)
    n = len(y)
    ref = ct.step_response(closed, T * np.arange(n)).outputs
    np.testing.assert_allclose(y, ref, atol=1e-6)


def test_sweep_equals_single_runs(tmp_path):
    from simwire.diagram import load_diagram
    from simwire.compiler import compile
    from conftest import DIAGRAMS
    overrides = {"time.stop": 0.3, "time.step": 1e-3}
    kps = list(np.linspace(1, 20, 100))
    batch = Batch(size=100, values={"pid.kp": kps})
    swept = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), batch=batch).run()
    assert swept.signal("rec.angle").shape == (301, 100, 1)
    for i, kp in enumerate(kps):
        single = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides | {"pid.kp": kp})).run()
        np.testing.assert_allclose(swept.signal("rec.angle")[:, i, 0], single["rec.angle"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(swept.signal("rec.voltage")[:, i, 0], single["rec.voltage"], rtol=0,
                                   atol=1e-12)


def test_fusion_does_not_change_results(tmp_path):
    from simwire.diagram import load_diagram
    from simwire.compiler import compile
    from conftest import DIAGRAMS
    overrides = {"time.stop": 1.0, "time.step": 1e-3}
    fused = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), fuse=True)
    plain = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), fuse=False)
    assert fused.fused and not plain.fused
    a, b = fused.run(), plain.run()
    for name in ("rec.angle", "rec.voltage", "rec.current"):
        np.testing.assert_allclose(a[name], b[name], rtol=0, atol=1e-10)


class _Integrating(HeldUnit):
    """Test co-simulation unit: integrates its (held) input exactly over each step."""

    type_name = "test.cosim_integrator"
    calls: list = []

    def update(self, t, x, u, p):
        self.y = self.y + self.step * np.asarray(u[0])
        self.calls.append(("step", t))


def test_cosim_seam_multirate_and_cleanup(tmp_path):
    _Integrating.calls = []
    spec = {
        "name": "cosim",
        "time": {"stop": 1.0, "step": 0.01},
        "blocks": {
            "u": {"type": "source.ramp", "slope": 1.0},
            "a": {"type": "test.cosim_integrator", "step_multiple": 5},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["u.out -> a.in", "a.out -> rec.y"],
    }
    result = run_spec(tmp_path, spec)
    H = 0.05
    # exchange at t_j = j H: y(t_j) = sum_{i<j} H * u(t_i) = H^2 j (j - 1) / 2, held between points
    j = np.floor(result.time / H + 1e-9)
    np.testing.assert_allclose(result["rec.y"], H * H * j * (j - 1) / 2, atol=1e-12)
    steps = [c for c in _Integrating.calls if c[0] == "step"]
    assert _Integrating.calls[0] == ("start", 0.0, pytest.approx(H))
    assert _Integrating.calls[-1] == ("stop",)
    assert len(steps) == 20  # t = 0, 0.05, ..., 0.95


def test_cosim_units_are_stopped_after_a_failure(tmp_path):
    _Integrating.calls = []
    spec = {
        "name": "cosim_fail",
        "time": {"stop": 1.0, "step": 0.01},
        "blocks": {
            "u": {"type": "source.constant", "value": 1.0},
            "a": {"type": "test.cosim_integrator"},
            "f": {"type": "test.fault", "time": 0.5, "mode": "raise"},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["u.out -> a.in", "a.out -> f.in", "f.out -> rec.y"],
    }
    from simwire.errors import BlockRuntimeError
    with pytest.raises(BlockRuntimeError):
        run_spec(tmp_path, spec)
    assert _Integrating.calls[-1] == ("stop",)


@pytest.mark.parametrize("solver", ["rk4", "heun", "euler"])
def test_collapsed_linear_step_equals_stagewise_solver(solver):
    """The precomputed-matrix step of a fused LTI loop is the same solver arithmetic
    (the Python engine's: ``auto`` runs motor_pid natively, which steps the stages)."""
    from simwire.diagram import load_diagram
    from simwire.compiler import compile
    from conftest import DIAGRAMS
    overrides = {"time.stop": 1.0, "time.step": 2e-4, "time.solver": solver}
    fast = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), engine="python")
    slow = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), collapse=False, engine="python")
    assert fast.meta()["step_form"] == "collapsed linear" and slow.meta()["step_form"] == "stages"
    a, b = fast.run(), slow.run()
    np.testing.assert_allclose(a["rec.angle"], b["rec.angle"], rtol=0, atol=1e-12)
    batch = Batch(size=3, values={"pid.kp": [5.0, 9.5, 14.0]})
    fa = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), batch=batch, engine="python").run()
    fb = compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), batch=batch, collapse=False, engine="python").run()
    np.testing.assert_allclose(fa.signal("rec.angle"), fb.signal("rec.angle"), rtol=0, atol=1e-12)


def test_states_are_recorded_per_block_also_when_fused(tmp_path):
    """motor.dc's states are (current, motor speed, motor angle) with or without fusion."""
    from simwire.diagram import load_diagram
    from simwire.compiler import compile
    from conftest import DIAGRAMS
    overrides = {"time.stop": 0.2, "time.step": 1e-3}
    runs = [compile(load_diagram(DIAGRAMS / "motor_pid.yaml", overrides), fuse=f).run(states=True)
            for f in (True, False)]
    for result in runs:
        x = result.signal("motor.x")[:, 0, :]
        np.testing.assert_allclose(x[:, 2], result["rec.angle"], atol=1e-12)   # n = 1
        np.testing.assert_allclose(x[:, 0], result["rec.current"], atol=1e-12)
        assert result.signal("pid.x").shape[2] == 2
    np.testing.assert_allclose(runs[0].signal("motor.x"), runs[1].signal("motor.x"), atol=1e-10)


def test_open_optional_input_does_not_fix_a_vector_width(tmp_path):
    """A vector PID listed before its driver, with open optional inputs, stays 2 wide."""
    spec = {
        "name": "vector_pid",
        "time": {"stop": 0.1, "step": 0.01},
        "blocks": {
            "pid": {"type": "control.pid", "kp": 2.0},
            "ref": {"type": "source.constant", "value": [1.0, -3.0]},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["ref.out -> pid.reference", "pid.out -> rec.u"],
    }
    result = run_spec(tmp_path, spec)
    np.testing.assert_allclose(result.signal("rec.u")[-1, 0], [2.0, -6.0])


class _CountingConstant(Block):
    """A constant that counts its output calls (the master must call it once)."""

    type_name = "test.counting_constant"
    constant = True
    output_ports = (Port("out", 1),)
    calls = 0

    def outputs(self, t, x, u, p):
        type(self).calls += 1
        return (np.full((1, 1), 2.0),)


def test_constant_blocks_are_computed_once(tmp_path):
    spec = {"name": "c", "time": {"stop": 1.0, "step": 0.01},
            "blocks": {"c": {"type": "test.counting_constant"}, "k": {"type": "linear.integrator"},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["c.out -> k.in", "k.out -> rec.y"]}
    _CountingConstant.calls = 0
    res = run_spec(tmp_path, spec)
    assert _CountingConstant.calls == 1
    # x' = 2, x(0) = 0: x = 2 t, exact for every solver
    assert np.allclose(res["rec.y"], 2.0 * res.time, rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ["python", "native"])
def test_recorded_times_are_the_grid_shared_by_runs(tmp_path, engine):
    # the grid t0 + k*h written out here with Python floats (k an int), as a step sees t
    spec = _riccati(0.5, 0.01, "rk4")
    spec["time"]["start"] = 0.3
    model = compile_spec(tmp_path, spec, engine=engine)
    first, second = model.run(record_every=3), model.run(record_every=3)
    expected = [0.3 + k * 0.01 for k in range(0, model.n_steps + 1, 3)]
    assert first.time.tolist() == expected  # bit for bit, not approx
    # one read-only grid per model: a run writes no fresh memory for its times
    assert np.shares_memory(first.time, second.time) and not first.time.flags.writeable
    assert model.run(record_every=1).time.tolist() == [0.3 + k * 0.01 for k in range(model.n_steps + 1)]
