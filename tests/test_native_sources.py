"""C of ``source.cubic`` and ``source.table`` (the native engine) against the Python master.

The sources drive integrators, so every solver stage (``t + h/2``, ``t + h``) reads them.
Expected values: the Python master on the same compiled diagram; the bound is 1e-12
relative to each signal's size (the C mirrors the numpy operation for operation, and the
runs below agree bit for bit except where noted).
"""

from __future__ import annotations

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.compiler import Batch, compile
from simwire.diagram import load_diagram
from simwire.errors import BlockRuntimeError, NonFiniteError

from conftest import GAIT_FILE, assert_same_results as assert_same, load_text as write, max_rel
from conftest import run_both_engines as both, write_csv

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

SOLVERS = ["rk4", "heun", "euler"]


# ---------------------------------------------------------------------- source.cubic
# the motion runs from 0.05 s to 0.18 s of a 0.3 s run: before, during and after
CUBIC = """
name: cubic
time: {stop: 0.3, step: 1e-3, solver: rk4}
blocks:
  traj: {type: source.cubic, q0: [0.2, -0.5, 1.0], qf: [1.0, 0.3, -0.4], tf: 0.13, t0: 0.05}
  ip:   {type: linear.integrator}
  iv:   {type: linear.integrator}
  ia:   {type: linear.integrator}
  rec:  {type: sink.recorder}
connect:
  - traj.pos -> [ip.in, rec.pos]
  - traj.vel -> [iv.in, rec.vel]
  - traj.acc -> [ia.in, rec.acc]
  - ip.out -> rec.ip
  - iv.out -> rec.iv
  - ia.out -> rec.ia
"""

Q0 = [[0.2, -0.5, 1.0], [0.0, 0.0, 0.0], [-1.0, 2.0, 0.5]]
QF = [[1.0, 0.3, -0.4], [1.5, -1.5, 0.1], [-1.0, 2.5, 3.0]]
SWEEPS = {
    # tau a float (the general path with numpy scalars)
    "ends": Batch(size=3, values={"traj.q0": Q0, "traj.qf": QF}),
    # tau an array: batched start or duration (motions ending on and off the grid)
    "tf": Batch(size=3, values={"traj.tf": [0.1, 0.13, 0.0371]}),
    "t0": Batch(size=3, values={"traj.t0": [0.0, 0.05, 0.1234]}),
    "all": Batch(size=3, values={"traj.q0": Q0, "traj.qf": QF, "traj.tf": [0.1, 0.13, 0.0371],
                                 "traj.t0": [0.0, 0.05, 0.1234]}),
}


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("sweep", [None, *SWEEPS])
def test_cubic_equals_python(tmp_path, solver, sweep):
    d = write(tmp_path, CUBIC)
    py, nat = both(d, batch=SWEEPS.get(sweep), solver=solver, fuse=False, run={"states": True})
    assert_same(py, nat)
    if sweep in (None, "ends"):
        # tau is a float: libm's pow on both sides, so bit for bit
        assert max_rel(py, nat) == 0.0
    # the motion ran and ended: velocity non-zero inside, held at zero before and after
    vel = nat["rec.vel"]
    assert np.any(np.abs(vel) > 1e-3) and np.all(vel[0] == 0.0) and np.all(vel[-1] == 0.0)


def test_cubic_ends_hold_exactly(tmp_path):
    d = write(tmp_path, CUBIC)
    for batch in (None, SWEEPS["all"]):
        nat = compile(d, batch=batch, engine="native").run()
        pos = nat["rec.pos"].reshape(len(nat.time), -1, 3)     # (time, member, joint)
        assert np.array_equal(pos[0], [Q0[0]] if batch is None else Q0)
        assert np.array_equal(pos[-1], [QF[0]] if batch is None else QF)


# ---------------------------------------------------------------------- source.table


#: irregular steps, one of them far below the run's step (two rows in one step)
TIMES = [0.0, 0.013, 0.05, 0.0505, 0.09, 0.1401, 0.2]
A = [0.5, 1.0, -0.3, 0.2, 2.0, 0.1, 0.5]          # last row repeats the first (periodic)
B_DEG = [10.0, 30.0, 45.0, -10.0, 5.0, 90.0, 10.0]

TABLE = """
name: table
time: {{stop: 0.45, step: 1e-3, solver: {solver}}}
blocks:
  tab:
    type: source.table
    file: {file}
    columns: {{a: a, b: b}}
    interpolation: {interp}
    extrapolation: {extra}
{extra_params}
  ia:  {{type: linear.integrator}}
  ib:  {{type: linear.integrator}}
  rec: {{type: sink.recorder}}
connect:
  - tab.a -> [ia.in, rec.a]
  - tab.b -> [ib.in, rec.b]
  - ia.out -> rec.ia
  - ib.out -> rec.ib
"""

#: the same table in time columns and as rows at a rate, converted and scaled
VARIANTS = {
    # t_offset: the run starts before the table, and ends after it
    "times": "    t_offset: 0.03",
    "rate": "    sample_rate: 37.0\n    t_offset: -0.011",
    "units": "    t_offset: 0.021\n    units: {b: deg->rad}\n    scale: {a: -2.5}",
    "scale_all": "    units: deg->rad\n    scale: 1.7",
}


def table_diagram(tmp_path, interp, extra, variant="times", solver="rk4", rows=None):
    times, a, b = rows or (TIMES, A, B_DEG)
    write_csv(tmp_path / "tab.csv", ["time", "a", "b"], zip(times, a, b))
    text = TABLE.format(solver=solver, file="tab.csv", interp=interp, extra=extra,
                        extra_params=VARIANTS[variant])
    return write(tmp_path, text)


@pytest.mark.parametrize("extra", ["hold", "periodic", "linear"])
@pytest.mark.parametrize("interp", ["linear", "zoh", "nearest", "cubic"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_table_equals_python(tmp_path, interp, extra, variant):
    py, nat = both(table_diagram(tmp_path, interp, extra, variant), fuse=False, run={"states": True})
    assert_same(py, nat)
    assert max_rel(py, nat) == 0.0      # the same operations on the same numbers
    assert np.ptp(nat["rec.a"]) > 0.01


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("interp", ["linear", "zoh", "nearest", "cubic"])
def test_table_stages_at_every_solver(tmp_path, solver, interp):
    py, nat = both(table_diagram(tmp_path, interp, "periodic", "units", solver), fuse=False,
                   run={"states": True})
    assert_same(py, nat)
    assert max_rel(py, nat) == 0.0


@pytest.mark.parametrize("interp", ["linear", "zoh", "nearest", "cubic"])
def test_long_table_binary_search(tmp_path, interp):
    """600 irregular rows, several per step and gaps of many steps: the search's every branch."""
    rng = np.random.default_rng(7)
    times = np.cumsum(rng.uniform(1e-4, 3e-3, 600))
    rows = (times, np.sin(40 * times) + rng.normal(0, 0.05, 600), rng.uniform(-90, 90, 600))
    py, nat = both(table_diagram(tmp_path, interp, "linear", "times", rows=rows), fuse=False)
    assert_same(py, nat)
    assert max_rel(py, nat) == 0.0


def test_table_extrapolation_error(tmp_path):
    """Inside the table both engines agree; outside both raise the table's own error at
    the same time (a solver stage's), with the same rows kept."""
    d = table_diagram(tmp_path, "cubic", "error", "scale_all")   # rows from 0 to 0.2 s
    inside = load_diagram(tmp_path / "d.yaml", overrides={"time.stop": 0.2})
    py, nat = both(inside, fuse=False)
    assert_same(py, nat)
    errors = {}
    for engine in ("python", "native"):
        with pytest.raises(BlockRuntimeError, match="outside the table") as info:
            compile(d, engine=engine, fuse=False).run()
        errors[engine] = info.value
    a, b = errors["python"], errors["native"]
    assert not isinstance(b, NonFiniteError)
    assert (str(a), a.block, a.time) == (str(b), b.block, b.time)
    assert b.time > 0.2 and b.block == "tab"
    assert_same(a.result, b.result)


@pytest.mark.winter
@pytest.mark.parametrize("interp", ["linear", "cubic", "zoh", "nearest"])
def test_gait_table_equals_python(tmp_path, interp):
    text = f"""
name: gait
time: {{stop: 1120/699, step: 1/699, solver: rk4}}
blocks:
  gait:
    type: source.table
    file: {GAIT_FILE}
    sample_rate: 69.9
    columns: {{thigh: thigh_theta_deg, knee: knee_theta_deg, force: foot_ground_ry_N}}
    units: {{thigh: deg->rad, knee: deg->rad}}
    interpolation: {interp}
    extrapolation: hold
  i: {{type: linear.integrator}}
  rec: {{type: sink.recorder}}
connect:
  - gait.thigh -> [i.in, rec.thigh]
  - gait.knee -> rec.knee
  - gait.force -> rec.force
  - i.out -> rec.i
"""
    py, nat = both(write(tmp_path, text), fuse=False)
    assert_same(py, nat)
    assert max_rel(py, nat) == 0.0
    assert np.ptp(nat["rec.force"]) > 100
