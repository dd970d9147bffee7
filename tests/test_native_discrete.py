"""The native engine on discrete blocks: every discrete block type in closed loops.

Expected values: the Python master on the same compiled diagram.  Each discrete block's C
(outputs on its sample hits, ``update`` into the next discrete state) mirrors its numpy
operation for operation, so the two engines agree to rounding; the bound is 1e-12
relative to the size of each recorded column (signals and, with ``states=True``, the
continuous ``.x`` and discrete ``.xd`` states).  The loops are multi-rate: every discrete
block has its own sample time, an integer multiple of the master step, and a nonzero
offset, so the hold between hits, the first-step pass and the hit rule all run.
"""

from __future__ import annotations

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.compiler import Batch, compile

from conftest import assert_same_results, load_text as write, member_spread
from conftest import run_both_engines as both

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

SOLVERS = ["rk4", "heun", "euler"]
DISCRETE_TYPES = ["linear.zoh", "linear.unit_delay", "linear.memory", "linear.tf_discrete",
                  "linear.ss_discrete", "control.pid_discrete", "control.pd_discrete"]

#: the largest relative difference seen per test (printed with ``-s``)
WORST: dict = {}


@pytest.fixture(scope="module", autouse=True)
def report_worst_differences():
    """After the module's tests: the worst relative difference per case (run with -s).
    A report, not a test: each case's tolerance is asserted by :func:`assert_same`."""
    yield
    for key, value in sorted(WORST.items(), key=lambda kv: -kv[1]):
        print(f"{value:.3e}  {key}")


def assert_same(py, nat, tol=1e-12, key=None):
    """Every recorded column finite and equal to ``tol`` relative to the column's size."""
    return assert_same_results(py, nat, tol, finite=True, worst=WORST, key=key)


def check(diagram, batch, solver, fuse=None, every=1, key=None):
    """Both engines with states recorded; the results, asserted equal."""
    kw = {"batch": batch, "solver": solver}
    if fuse is not None:
        kw["fuse"] = fuse
    py, nat = both(diagram, **kw, run={"record_every": every, "states": True})
    assert_same(py, nat, key=key)
    return py, nat


def xd_names(result):
    return [n for n in result.names if n.endswith(".xd")]


# ---------------------------------------------------------------------- control.pid_discrete
# scalar: the motor's angle sampled by a hold at another rate feeds the controller's
# measurement; a sine disturbance enters through `in`
PID_MOTOR = """
name: pid_discrete_motor
time: {{stop: 0.3, step: 1e-3, solver: rk4}}
blocks:
  ref:   {{type: source.step, time: 0.02, initial: 0.1, final: 1.0}}
  dist:  {{type: source.sine, amplitude: 0.2, frequency: 40.0, phase: 0.3}}
  pid:   {{type: control.pid_discrete, sample_time: 4e-3, offset: 3e-3, kp: 9.0, ki: 60.0, kd: 0.05,
          anti_windup: {aw}, bumpless: {bumpless}{limits}}}
  zm:    {{type: linear.zoh, sample_time: 2e-3, offset: 1e-3}}
  motor: {{type: motor.dc, Jm: 0.1, Bm: 1e-4, Km: 0.633, Kb: 0.633, Ra: 0.3, La: 12e-3, n: 2}}
  load:  {{type: source.constant, value: 0.3}}
  rec:   {{type: sink.recorder}}
connect:
  - ref.out -> [pid.reference, rec.reference]
  - dist.out -> pid.in
  - motor.angle -> [zm.in, rec.angle]
  - zm.out -> [pid.measurement, rec.sampled]
  - pid.out -> [motor.voltage, rec.voltage]
  - load.out -> motor.load
  - motor.current -> rec.current
"""

LIMITS = ", u_min: -4.0, u_max: 3.0"

PID_SWEEP = Batch(size=3, values={"pid.kp": [4.0, 9.0, 20.0], "pid.ki": [0.0, 60.0, 200.0],
                                  "pid.kd": [0.01, 0.05, 0.1], "pid.u_max": [2.0, 3.0, 50.0],
                                  "pid.u_min": [-50.0, -4.0, -1.0], "motor.Ra": [0.2, 0.3, 0.5],
                                  "ref.final": [0.5, 1.0, 2.0], "dist.frequency": [20.0, 40.0, 70.0]})
PID_SWEEP_UNLIMITED = Batch(size=2, values={"pid.kp": [4.0, 20.0], "pid.ki": [10.0, 200.0],
                                            "pid.kd": [0.01, 0.1], "motor.Jm": [0.05, 0.2]})


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("limit", ["off", "clamping", "none"])  # limits off, or on with either anti-windup
@pytest.mark.parametrize("bumpless", [False, True])
def test_pid_discrete_motor_loop(tmp_path, solver, limit, bumpless):
    aw = "clamping" if limit == "off" else limit
    d = write(tmp_path, PID_MOTOR.format(aw=aw, bumpless=str(bumpless).lower(),
                                         limits="" if limit == "off" else LIMITS))
    sweep = PID_SWEEP_UNLIMITED if limit == "off" else PID_SWEEP
    fuse = solver != "heun"  # default (fuse on) for rk4/euler, fuse: False for heun
    for batch in (None, sweep):
        py, nat = check(d, batch, solver, fuse=None if fuse else False, every=2,
                        key=("pid_motor", solver, limit, bumpless))
        assert "pid.xd" in xd_names(nat) and "zm.xd" not in nat.names  # the hold has no state
        width = 3 if bumpless else 2
        assert nat["pid.xd"].shape[-1] == width
        if bumpless:  # started was set at the first hit and stays
            assert np.all(nat["pid.xd"][-1, ..., 2] == 1.0)
    assert member_spread(nat, "rec.angle") > 1e-3
    if limit != "off":  # the clip (and the anti-windup branch) ran
        assert np.any(np.abs(nat["rec.voltage"]) >= 2.0 - 1e-12)


# vector (width 2): a 2x2 continuous plant, a width-1 error through `in` broadcast
PID_VECTOR = """
name: pid_discrete_vector
time: {{stop: 0.25, step: 1e-3, solver: rk4}}
blocks:
  ref:   {{type: source.sine, amplitude: [1.0, 0.5], frequency: [8.0, 13.0], phase: [0.0, 0.4], bias: [0.1, -0.2]}}
  bias:  {{type: source.ramp, slope: 0.8, start: 0.05, initial: -0.1}}
  pid:   {{type: {type}, sample_time: 3e-3, offset: 2e-3, kp: 6.0, kd: 0.02{extra}, bumpless: {bumpless}{limits}}}
  plant: {{type: linear.ss, A: [[-5, 1], [-2, -8]], B: [[4, 0], [0.5, 6]], C: [[1, 0], [0, 1]], D: [[0, 0], [0, 0]]}}
  rec:   {{type: sink.recorder}}
connect:
  - ref.out -> [pid.reference, rec.reference]
  - bias.out -> pid.in
  - plant.out -> [pid.measurement, rec.y]
  - pid.out -> [plant.in, rec.u]
"""

VECTOR_SWEEP = Batch(size=3, values={"pid.kp": [2.0, 6.0, 12.0], "pid.kd": [0.0, 0.02, 0.05],
                                     "pid.u_max": [0.5, 1.5, 40.0],
                                     "ref.amplitude": [[1.0, 0.5], [2.0, 0.1], [0.3, 1.0]],
                                     "bias.slope": [0.8, -1.0, 2.0]})


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("block", ["control.pid_discrete", "control.pd_discrete"])
@pytest.mark.parametrize("limit", ["off", "on"])
@pytest.mark.parametrize("bumpless", [False, True])
def test_discrete_controllers_on_vector_signals(tmp_path, solver, block, limit, bumpless):
    pid = block == "control.pid_discrete"
    extra = ", ki: 40.0, anti_windup: " + ("clamping" if solver != "euler" else "none") if pid else ""
    text = PID_VECTOR.format(type=block, extra=extra, bumpless=str(bumpless).lower(),
                             limits=", u_min: -1.0, u_max: 1.5" if limit == "on" else "")
    d = write(tmp_path, text)
    values = dict(VECTOR_SWEEP.values)
    if limit == "off":
        values.pop("pid.u_max")
    if pid:
        values["pid.ki"] = [10.0, 40.0, 90.0]
    for batch in (None, Batch(size=3, values=values)):
        py, nat = check(d, batch, solver, fuse=False if solver == "rk4" else None,
                        key=("vector", block, solver, limit, bumpless))
        w = 2 * (2 if pid else 1) + (1 if bumpless else 0)
        assert nat["pid.xd"].shape[-1] == w and nat["rec.u"].shape[-1] == 2
    assert member_spread(nat, "rec.y") > 1e-4
    if limit == "on":
        assert np.any(nat["rec.u"] >= 0.5 - 1e-12) and np.any(nat["rec.u"] <= -1.0 + 1e-12)


# open optional inputs: the error wired to `in` alone (reference and measurement read zeros)
ERROR_ONLY = """
name: error_only
time: {{stop: 0.2, step: 5e-4, solver: heun}}
blocks:
  ref:   {{type: source.sine, amplitude: 1.0, frequency: 15.0}}
  err:   {{type: math.sum, signs: "+-"}}
  ctl:   {{type: {type}, sample_time: 2e-3, offset: 1.5e-3, kp: 3.0, kd: 0.01{extra}, u_max: 2.0}}
  plant: {{type: linear.tf, num: [30.0], den: [1.0, 6.0, 30.0]}}
  rec:   {{type: sink.recorder}}
connect:
  - ref.out -> err.in1
  - plant.out -> [err.in2, rec.y]
  - err.out -> ctl.in
  - ctl.out -> [plant.in, rec.u]
"""


@pytest.mark.parametrize("block", ["control.pid_discrete", "control.pd_discrete"])
def test_discrete_controllers_with_open_inputs(tmp_path, block):
    extra = ", ki: 25.0, bumpless: true" if block == "control.pid_discrete" else ""
    d = write(tmp_path, ERROR_ONLY.format(type=block, extra=extra))
    sweep = Batch(size=2, values={"ctl.kp": [3.0, 8.0], "ctl.u_max": [2.0, 0.5], "plant.num": [30.0, 10.0]})
    for batch in (None, sweep):
        py, nat = check(d, batch, "heun", key=("open_inputs", block))
    assert member_spread(nat, "rec.y") > 1e-3


# ---------------------------------------------------------------------- the linear discrete blocks
# scalar loop: a discrete compensator (tf_discrete) behind a hold, a unit delay and a
# memory in the feedback path, a continuous linear.tf plant
TF_LOOP = """
name: tf_discrete_loop
time: {stop: 0.3, step: 1e-3, solver: rk4}
blocks:
  ref:   {type: source.sine, amplitude: 1.0, frequency: 9.0, phase: 0.2, bias: 0.3}
  st:    {type: source.step, time: 0.1, initial: 0.0, final: -0.5}
  err:   {type: math.sum, signs: "++-"}
  zin:   {type: linear.zoh, sample_time: 5e-3, offset: 1e-3}
  ctl:   {type: linear.tf_discrete, num: [2.0, -1.6], den: [1.0, -0.7], sample_time: 5e-3, offset: 1e-3}
  plant: {type: linear.tf, num: [20.0], den: [1.0, 3.0, 25.0]}
  ud:    {type: linear.unit_delay, sample_time: 2e-3, offset: 4e-3, initial: 0.05}
  mem:   {type: linear.memory, initial: -0.1}
  rec:   {type: sink.recorder}
connect:
  - ref.out -> err.in1
  - st.out -> err.in2
  - err.out -> [zin.in, rec.err]
  - zin.out -> [ctl.in, rec.zin]
  - ctl.out -> [plant.in, rec.u]
  - plant.out -> [ud.in, rec.y]
  - ud.out -> [mem.in, rec.ud]
  - mem.out -> [err.in3, rec.mem]
"""

TF_SWEEP = Batch(size=3, values={"ctl.num": [[2.0, -1.6], [1.0, -0.5], [3.0, -2.9]],
                                 "ctl.den": [[1.0, -0.7], [1.0, -0.2], [1.0, 0.3]],
                                 "ud.initial": [0.05, 0.0, -0.3], "mem.initial": [-0.1, 0.2, 0.0],
                                 "plant.den": [[1.0, 3.0, 25.0], [1.0, 1.0, 40.0], [2.0, 5.0, 10.0]],
                                 "ref.frequency": [9.0, 4.0, 15.0]})


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("fuse", [None, False])
def test_tf_discrete_zoh_delay_memory_loop(tmp_path, solver, fuse):
    d = write(tmp_path, TF_LOOP)
    for batch in (None, TF_SWEEP):
        py, nat = check(d, batch, solver, fuse=fuse, every=3, key=("tf_loop", solver, fuse))
        assert {"ctl.xd", "ud.xd", "mem.xd"} <= set(xd_names(nat))
    for name in ("rec.y", "rec.u", "rec.mem"):
        assert member_spread(nat, name) > 1e-4, name


# vector loop: a 2x2 discrete state-space controller, vector hold, delay and memory
SS_LOOP = """
name: ss_discrete_loop
time: {stop: 0.25, step: 1e-3, solver: rk4}
blocks:
  ref:   {type: source.step, time: 0.01, initial: [0.0, 0.2], final: [1.0, -0.5]}
  dist:  {type: source.sine, amplitude: [0.1, 0.2], frequency: [30.0, 17.0]}
  err:   {type: math.sum, signs: "++-"}
  ctl:   {type: linear.ss_discrete, sample_time: 3e-3, offset: 6e-3,
          A: [[0.9, 0.05], [-0.1, 0.8]], B: [[0.2, 0.0], [0.1, 0.3]],
          C: [[1.5, 0.2], [0.0, 1.1]], D: [[0.8, 0.0], [0.1, 0.6]]}
  zoh:   {type: linear.zoh, sample_time: 2e-3, offset: 1e-3}
  plant: {type: linear.ss, A: [[-4, 1], [-3, -9]], B: [[5, 0], [1, 7]], C: [[1, 0], [0.2, 1]], D: [[0, 0], [0, 0]]}
  ud:    {type: linear.unit_delay, sample_time: 4e-3, offset: 2e-3, initial: [0.1, -0.2]}
  mem:   {type: linear.memory, initial: [0.0, 0.3]}
  rec:   {type: sink.recorder}
connect:
  - ref.out -> err.in1
  - dist.out -> err.in2
  - err.out -> [ctl.in, rec.err]
  - ctl.out -> [zoh.in, rec.u]
  - zoh.out -> [plant.in, rec.held]
  - plant.out -> [ud.in, mem.in, rec.y]
  - ud.out -> [err.in3, rec.ud]
  - mem.out -> rec.mem
"""

SS_SWEEP = Batch(size=2, values={"ctl.A": [[[0.9, 0.05], [-0.1, 0.8]], [[0.5, 0.0], [0.2, 0.7]]],
                                 "ctl.D": [[[0.8, 0.0], [0.1, 0.6]], [[1.2, 0.3], [0.0, 0.4]]],
                                 "ud.initial": [[0.1, -0.2], [0.0, 0.5]], "mem.initial": [[0.0, 0.3], [1.0, 1.0]],
                                 "plant.A": [[[-4, 1], [-3, -9]], [[-2, 0], [-1, -6]]]})


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("fuse", [None, False])
def test_ss_discrete_vector_loop(tmp_path, solver, fuse):
    d = write(tmp_path, SS_LOOP)
    for batch in (None, SS_SWEEP):
        py, nat = check(d, batch, solver, fuse=fuse, every=2, key=("ss_loop", solver, fuse))
        assert {"ctl.xd", "ud.xd", "mem.xd"} <= set(xd_names(nat))
        assert nat["rec.held"].shape[-1] == 2 and nat["ud.xd"].shape[-1] == 2
    for name in ("rec.y", "rec.u", "rec.ud", "rec.mem"):
        assert member_spread(nat, name) > 1e-4, name


def test_every_discrete_type_is_covered_and_has_c():
    from simwire.block import Block, registry
    from simwire.library import load_all
    load_all()
    reg = registry()
    discrete = sorted(t for t, cls in reg.items() if cls.kind == "discrete")
    # every discrete block of the linear and control modules (source.noise, also
    # discrete, is a source, and the delays of blocks/delays.py have their own tests in
    # test_blocks_delays.py and the contract)
    modules = ("simwire.blocks.linear", "simwire.blocks.control")
    assert set(DISCRETE_TYPES) == {t for t in discrete if reg[t].__module__ in modules}
    for t in DISCRETE_TYPES:
        assert reg[t].native is not Block.native, t
    # PID_VECTOR runs both controllers (its {type} placeholder)
    covered = " ".join([PID_MOTOR, TF_LOOP, SS_LOOP, "type: control.pd_discrete"])
    for t in DISCRETE_TYPES:
        assert f"type: {t}" in covered, t


# ---------------------------------------------------------------------- engine choice, expm
def test_auto_picks_native_for_discrete_blocks(tmp_path):
    d = write(tmp_path, PID_MOTOR.format(aw="clamping", bumpless="true", limits=LIMITS))
    m = compile(d, engine="auto")
    assert m.engine == "native", m.engine_reason
    assert m.discrete and all(e.block.kind == "discrete" for e in m.discrete)
    meta = m.run().meta
    assert meta["engine"] == "native" and meta["engine_reason"] == m.engine_reason
    for text in (TF_LOOP, SS_LOOP):
        assert compile(write(tmp_path, text)).engine == "native"


EXPM = """
name: expm_zoh
time: {stop: 0.2, step: 1e-3, solver: expm}
blocks:
  src:   {type: source.sine, amplitude: 1.0, frequency: 25.0, bias: 0.2}
  zoh:   {type: linear.zoh, sample_time: 4e-3, offset: 2e-3}
  plant: {type: linear.tf, num: [3.0, 40.0], den: [1.0, 4.0, 60.0]}
  lag:   {type: linear.tf, num: [5.0], den: [1.0, 5.0]}
  rec:   {type: sink.recorder}
connect:
  - src.out -> zoh.in
  - zoh.out -> [plant.in, rec.u]
  - plant.out -> [lag.in, rec.y]
  - lag.out -> rec.lag
"""


def test_expm_with_a_zoh_driven_plant_runs_natively(tmp_path):
    d = write(tmp_path, EXPM)
    m = compile(d)  # plant and lag fuse into one linear group, stepped as matrices
    assert m.solver == "expm" and m.collapsed_block is not None
    assert m.engine == "native", m.engine_reason
    for batch in (None, Batch(size=2, values={"plant.den": [[1.0, 4.0, 60.0], [1.0, 1.0, 20.0]],
                                              "src.frequency": [25.0, 60.0]})):
        py, nat = both(d, batch=batch, run={"states": True})
        assert nat.meta["step_form"] == "collapsed linear"
        assert_same(py, nat, key=("expm", batch is not None))
    assert member_spread(nat, "rec.y") > 1e-3
