"""Closed loop of seed 000 (BLDC-driven planar arm, adaptive task-space control).

Expected values: the paper's initial error (q(0) = (0, pi/2) puts the end point at
(0.127, 0.127) m against x_d(0) = (0.12, 0.12) m: ||e(0)|| = 0.007 sqrt(2) = 9.8995e-3 m),
the issue's bounds (||e(30 s)|| < 3e-3 m, |Va| <= 0.4 V, |Vb| <= 0.1 V, ||e(30 s)|| < 1e-4 m
with large adaptation gains), the Lyapunov property (64), and the RK4 stability limit
(h |lambda| < 2.785 with lambda = -R/La of the joint-2 phase-a current).

These bounds alone do not see every physics error (a flipped Coriolis matrix V_m or a wrong
RK4 weight leaves them green): test_bldc_trajectory.py compares whole trajectories, on both
engines, with an independent integration of the paper's equations.
"""

from __future__ import annotations

import numpy as np
import pytest

from simwire.blocks.bldc import lyapunov_trace
from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram
from simwire.errors import BlockRuntimeError, DiagramError

HIGH = {"ctrl.Gamma_d": [1e4], "ctrl.Gamma_m": [10], "ctrl.Gamma_a": [1e3]}


def run(step, stop, every=1, **extra):
    overrides = {"time.step": step, "time.stop": stop}
    overrides.update({k.replace("__", "."): v for k, v in extra.items()})
    model = compile(load_diagram(find_diagram("bldc_adaptive"), overrides=overrides))
    return model.run(record_every=every, states=True)


def test_initial_error_and_short_run_bounds():
    res = run(1e-4, 0.2)
    e = res["rec.e"]
    assert np.linalg.norm(e[0]) == pytest.approx(0.007 * np.sqrt(2), rel=1e-9)
    assert np.all(np.abs(res["rec.Va"]) <= 0.4) and np.all(np.abs(res["rec.Vb"]) <= 0.1)
    V = lyapunov_trace(res["rec.q"], e, res["rec.r"], res["rec.eta"], res["rec.Ib"], res["ctrl.x"])
    assert np.max(np.diff(V)) <= 1e-9 * V[0]


@pytest.fixture(scope="module")
def paper_run():
    """The paper's study: 30 s at h = 1e-4 with RK4 (native engine: about a second)."""
    res = run(1e-4, 30.0, every=10)
    assert res.meta["engine"] == "native"
    return res


def test_full_run_paper_gains(paper_run):
    res = paper_run
    e = res["rec.e"]
    assert res.completed and res.time[-1] == pytest.approx(30.0)
    assert np.linalg.norm(e[0]) == pytest.approx(9.8995e-3, rel=1e-4)
    assert np.linalg.norm(e[-1]) < 3e-3
    assert np.abs(res["rec.Va"]).max() <= 0.4 and np.abs(res["rec.Vb"]).max() <= 0.1
    V = lyapunov_trace(res["rec.q"], e, res["rec.r"], res["rec.eta"], res["rec.Ib"], res["ctrl.x"])
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < V[0]


def test_step_size_1e3_matches_1e4_to_3_digits(paper_run):
    """Over the whole 30 s: the errors at h = 1e-3 equal those at 1e-4 to 3 digits."""
    coarse = run(1e-3, 30.0)
    ef, ec = paper_run["rec.e"], coarse["rec.e"]
    assert ef.shape == ec.shape
    assert np.max(np.abs(ef - ec)) <= 1e-3 * np.max(np.abs(ef))
    assert np.linalg.norm(ec[-1]) == pytest.approx(np.linalg.norm(ef[-1]), rel=1e-3)


def test_step_2e3_diverges():
    """h lambda = 2e-3 * 0.5587/0.36e-3 = 3.10 > 2.785: RK4 is unstable on that pole."""
    assert 2e-3 * 0.5587 / 0.36e-3 > 2.785 > 1e-3 * 0.5587 / 0.36e-3
    with pytest.raises(BlockRuntimeError):
        run(2e-3, 1.0)


def test_full_run_large_adaptation_gains():
    res = run(1e-4, 30.0, every=100, **{k.replace(".", "__"): v for k, v in HIGH.items()})
    assert res.completed
    assert np.linalg.norm(res["rec.e"][-1]) < 1e-4


def test_a_batched_power_is_refused_by_name():
    with pytest.raises(DiagramError, match="block 'traj': source.task_trajectory_bldc: power cannot vary"):
        compile(load_diagram(find_diagram("bldc_adaptive"), {"time.stop": 0.01}),
                batch=Batch(size=2, values={"traj.power": [3.0, 4.0]}))
