"""C for the default diagram's blocks and the linear library (issue 11, items 2 and 4).

Expected values: the Python master on the same compiled diagram.  Without fusion each
block's own C runs and the arithmetic is numpy's operation for operation; with fusion the
group's mat-vecs sum in index order where numpy's ``@`` goes through BLAS, and the
collapsed step is the same RK4 rearranged: both agree to rounding.  The bound everywhere
is 1e-12 relative to the signal's size (the runs below reach ~1e-13 at worst).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.cli import main
from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram

from conftest import assert_same_results as assert_same, load_text as write, member_spread
from conftest import run_both_engines as both

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

SOLVERS = ["rk4", "heun", "euler"]


# a loop of every motor_pid block, limited PID included (so not linear: nothing fuses)
PID_LOOP = """
name: pid_loop
time: {{stop: 0.4, step: 1e-3, solver: rk4}}
blocks:
  ref:   {{type: source.step, time: 0.05, initial: 0.2, final: 1}}
  err:   {{type: math.sum, signs: "+-"}}
  pid:   {{type: control.pid, kp: 9.5, ki: 55.3, kd: 0.4, N: 200, u_min: -8, u_max: 8, anti_windup: {aw}}}
  motor: {{type: motor.dc, Jm: 0.1, Bm: 1e-4, Km: 0.633, Kb: 0.633, Ra: 0.3, La: 12e-3, n: 2}}
  load:  {{type: source.constant, value: 0.3}}
  rec:   {{type: sink.recorder}}
connect:
  - ref.out -> [err.in1, rec.reference]
  - err.out -> pid.in
  - pid.out -> [motor.voltage, rec.voltage]
  - load.out -> motor.load
  - motor.angle -> [err.in2, rec.angle]
  - motor.speed -> rec.speed
  - motor.current -> rec.current
  - motor.torque -> rec.torque
"""

PID_SWEEP = Batch(size=3, values={"pid.kp": [2.0, 9.5, 40.0], "pid.ki": [0.0, 55.3, 300.0],
                                  "pid.kd": [0.1, 0.4, 0.8], "pid.N": [100.0, 200.0, 400.0],
                                  "pid.u_max": [3.0, 8.0, 50.0], "pid.kb": [0.5, 1.0, 4.0],
                                  "motor.Ra": [0.2, 0.3, 0.5], "motor.Jm": [0.05, 0.1, 0.2],
                                  "motor.Km": [0.5, 0.633, 0.7], "motor.n": [1.0, 2.0, 3.0],
                                  "ref.time": [0.0, 0.05, 0.1], "ref.final": [0.5, 1.0, 2.0],
                                  "load.value": [0.0, 0.3, -0.3]})


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("aw", ["clamping", "back_calculation", "none"])
@pytest.mark.parametrize("fuse", [False, True])  # fused: the sum and the motor are one group
def test_pid_loop_blocks_equal_python_on_a_sweep(tmp_path, solver, aw, fuse):
    py, nat = both(write(tmp_path, PID_LOOP.format(aw=aw)), batch=PID_SWEEP, solver=solver, fuse=fuse,
                   run={"record_every": 3, "states": True})
    assert_same(py, nat)
    assert member_spread(nat, "rec.angle") > 1e-3
    # the limits were reached: the clip and the anti-windup branch ran
    assert np.any(np.abs(nat["rec.voltage"]) >= 3.0 - 1e-12)


SIGNALS = """
name: signals
time: {stop: 0.3, step: 1e-3, solver: rk4}
blocks:
  c:     {type: source.constant, value: [0.5, -1.0]}
  s:     {type: source.sine, amplitude: [1.0, 0.5], frequency: [6.0, 11.0], phase: [0.1, 0.2], bias: [0.0, 0.3]}
  r:     {type: source.ramp, slope: 2.0, start: 0.05, initial: -0.2}
  st:    {type: source.step, time: 0.1, initial: [0.5, 1.0], final: [1.0, -2.0]}
  mx:    {type: math.mux, n: 3}
  g:     {type: math.gain, k: [[1.0, 0.5, -0.3, 0.2, 0.1], [0.4, -1.0, 0.8, 0.3, -0.2]]}
  gv:    {type: math.gain, k: [2.0, -3.0]}
  sat:   {type: math.saturation, lower: [-0.6, -0.4], upper: [0.5, 0.7]}
  prod:  {type: math.product, ops: "*/"}
  one:   {type: math.sum, signs: "+"}
  sum3:  {type: math.sum, signs: "+-+"}
  dm:    {type: math.demux, n: 2}
  tf:    {type: linear.tf, num: [1.0, 3.0], den: [1.0, 4.0, 20.0]}
  tfd:   {type: linear.tf, num: [2.0, 1.0], den: [1.0, 5.0]}
  ss:    {type: linear.ss, A: [[0, 1], [-30, -2]], B: [[0, 0.5], [1, 0.2]], C: [[1, 0], [0.3, 1]], D: [[0.1, 0], [0, 0.2]]}
  integ: {type: linear.integrator, x0: [0.0, 0.1], lower: -0.05, upper: 0.08}
  pu:    {type: source.pulse, amplitude: [1.0, 2.0], period: 0.07, duty: 0.3, delay: 0.01}
  dz:    {type: math.deadzone, start: -0.2, end: 0.3}
  sel:   {type: math.selector, indices: [1, -2, 0]}
  rec:   {type: sink.recorder}
connect:
  - c.out -> mx.in1
  - s.out -> mx.in2
  - r.out -> mx.in3
  - mx.out -> g.in
  - g.out -> [gv.in, sat.in, dz.in]
  - dz.out -> sel.in
  - sel.out -> rec.sel
  - pu.out -> rec.pu
  - gv.out -> [prod.in1, rec.gv]
  - st.out -> [prod.in2, rec.st]
  - sat.out -> [one.in1, dm.in, ss.in, integ.in]
  - prod.out -> rec.prod
  - one.out -> [sum3.in1, tf.in]
  - dm.out1 -> [sum3.in2, tfd.in]
  - dm.out2 -> sum3.in3
  - sum3.out -> rec.sum3
  - tf.out -> rec.tf
  - tfd.out -> rec.tfd
  - ss.out -> rec.ss
  - integ.out -> rec.integ
"""

SIGNAL_SWEEP = Batch(size=3, values={
    "c.value": [[0.5, -1.0], [0.2, 0.1], [-0.4, 0.9]], "s.frequency": [[6.0, 11.0], [3.0, 2.0], [9.0, 1.0]],
    "s.amplitude": [1.0, 0.7, 1.3], "r.slope": [2.0, -1.0, 0.5], "r.start": [0.05, 0.0, 0.2],
    "st.time": [0.1, 0.0, 0.2], "g.k": [[[1.0, 0.5, -0.3, 0.2, 0.1], [0.4, -1.0, 0.8, 0.3, -0.2]],
                                         [[0.5, 0.5, 0.5, 0.5, 0.5], [1.0, 0.0, -1.0, 0.0, 1.0]],
                                         [[2.0, -0.5, 0.3, 0.0, 0.1], [0.0, 1.0, 0.8, -0.3, 0.2]]],
    "gv.k": [[2.0, -3.0], [1.0, 1.0], [-0.5, 4.0]], "sat.upper": [[0.5, 0.7], [0.3, 0.3], [1.0, 0.1]],
    "tf.den": [[1.0, 4.0, 20.0], [1.0, 2.0, 50.0], [2.0, 1.0, 10.0]], "tfd.num": [2.0, 1.0, 0.5],
    "ss.A": [[[0, 1], [-30, -2]], [[0, 1], [-10, -5]], [[-1, 2], [-40, -1]]],
    "integ.upper": [0.08, 0.02, 1.0], "pu.period": [0.07, 0.05, 0.11], "pu.duty": [0.3, 0.5, 0.9],
    "pu.delay": [0.01, 0.0, 0.03], "dz.end": [0.3, 0.1, 0.6]})


@pytest.mark.parametrize("solver", SOLVERS)
def test_signal_and_linear_blocks_equal_python_on_a_sweep(tmp_path, solver):
    d = write(tmp_path, SIGNALS)
    for batch in (None, SIGNAL_SWEEP):
        py, nat = both(d, batch=batch, solver=solver, fuse=False, run={"record_every": 2, "states": True})
        assert_same(py, nat)
    for name in ("rec.tf", "rec.ss", "rec.integ", "rec.prod", "rec.sum3", "rec.sel"):
        assert member_spread(nat, name) > 1e-4, name


@pytest.mark.parametrize("solver", SOLVERS)
def test_fused_linear_groups_equal_python_batched_or_not(tmp_path, solver):
    """Fused: the linear blocks become FusedLinear groups (batched by the sweep)."""
    d = write(tmp_path, SIGNALS)
    for batch in (None, SIGNAL_SWEEP):
        model = compile(d, batch=batch, solver=solver, engine="native")
        fused = [e.block for e in model.major if type(e.block).__name__ == "FusedLinear"]
        assert fused and fused[0].batched == (batch is not None)
        py = compile(d, batch=batch, solver=solver, engine="python").run(record_every=2)
        assert_same(py, model.run(record_every=2))


# ---------------------------------------------------------------------- motor_pid
def motor_pid(**over):
    return load_diagram(find_diagram("motor_pid"), overrides=over)


def test_auto_picks_native_for_motor_pid():
    m = compile(motor_pid())
    assert m.collapsed_block is not None  # python would apply the step as matrices
    assert m.engine == "native" and "runs in C as matrices" in m.engine_reason
    assert compile(motor_pid(), fuse=False).engine == "native"
    assert m.run().meta["step_form"] == "collapsed linear"
    assert compile(motor_pid(), fuse=False).run().meta["step_form"] == "stages"
    # also for a large sweep
    big = compile(motor_pid(**{"time.stop": 0.01}), batch=Batch(1000, {"pid.kp": list(np.linspace(1, 20, 1000))}))
    assert big.engine == "native" and big.collapsed_block is not None
    assert compile(motor_pid(), engine="python").run(record_every=1000).meta["step_form"] == "collapsed linear"


@pytest.mark.parametrize("fuse", [True, False])
def test_motor_pid_native_equals_python(fuse):
    for batch in (None, Batch(size=3, values={"pid.kp": [5.0, 9.5059, 20.0]})):
        py, nat = both(motor_pid(), batch=batch, fuse=fuse)
        assert_same(py, nat)
        # and the stepped stages, not only the collapsed step
        stages = compile(motor_pid(), batch=batch, fuse=fuse, collapse=False, engine="python").run()
        assert_same(stages, nat)
    assert member_spread(nat, "rec.angle") > 1e-4


def test_motor_pid_fused_and_unfused_native_agree():
    a = compile(motor_pid(), engine="native").run()
    b = compile(motor_pid(), engine="native", fuse=False).run()
    assert_same(a, b)


def test_cli_sweep_of_motor_pid_runs_native(tmp_path):
    out = {}
    for engine in ("auto", "python"):
        out[engine] = tmp_path / engine
        assert main(["run", "motor_pid", "--set", "time.stop=1", "--sweep", "pid.kp=linspace(5, 20, 3)",
                     "--engine", engine, "-o", str(out[engine]), "-q"]) == 0
    meta = json.loads((out["auto"] / "meta.json").read_text())
    assert meta["engine"] == "native", meta["engine_reason"]
    # relative to each signal's size, as assert_same (the voltage falls from 400 V to 0.03 V)
    a, b = (np.load(out[e] / "results.npz") for e in ("python", "auto"))
    assert a.files == b.files and "rec.voltage" in " ".join(a.files)
    for key in a.files:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if x.dtype.kind == "f":
            assert x.shape == y.shape and np.max(np.abs(x - y)) <= 1e-12 * max(1.0, np.max(np.abs(x))), key




# ------------------------------------------------- the collapsed step, members side by side
@pytest.mark.parametrize("size", [2, 6, 9])  # one partial tile; a full and a partial; two and one
def test_collapsed_tiles_equal_single_runs_bit_for_bit(size, tmp_path, monkeypatch):
    """A sweep's collapsed step runs COLL_TILE members side by side (vector loops over the
    members): every member equals its own single run to the last bit (the same sums in the
    same order), and the Python master to rounding; a time-varying input (the exo
    trajectory, cubic) makes ``G w`` change every step."""
    monkeypatch.setenv("SIMWIRE_CACHE", str(tmp_path))  # to see the C the batch was built from
    rng = np.random.default_rng(size)
    values = {"pos_pid.kp": list(rng.uniform(5, 50, size)), "acc_pid.kd": list(rng.uniform(0, 1, size))}
    d = load_diagram(find_diagram("exo_cascade"), overrides={"time.stop": 30.0})
    model = compile(d, batch=Batch(size=size, values=values), engine="native")
    batch = model.run()
    assert any("simwire_tile_step(XN" in f.read_text() for f in (tmp_path / "native").glob("engine_*.c"))
    for b in (0, size - 1):
        over = {"time.stop": 30.0, **{k: v[b] for k, v in values.items()}}
        single = compile(load_diagram(find_diagram("exo_cascade"), overrides=over), engine="native").run()
        for name in batch.names:
            assert np.array_equal(batch.signal(name)[:, b], single.signal(name)[:, 0]), (name, b)
    assert_same(compile(d, batch=Batch(size=size, values=values), engine="python").run(), batch)
    pos = batch.signal("rec.pos")  # the members differ (their ends converge on the target)
    assert np.max(np.abs(pos[:, 0] - pos[:, -1])) > 1e-6
