"""The exoskeleton's control diagrams (seed 001, Sec. 3.4 and Ch. 4) against python-control.

The thesis's structure is linear per joint (Table 3.4 motor, PID or cascade) with the
arm's inverse dynamics along the reference as the motors' load, so a closed loop built
here with python-control's ``interconnect``, fed with loads from the independent
Newton-Euler code of tests/exo_reference.py and simulated by scipy's ``lsim``, is an
independent reference for whole runs.
Fitness: eq. (3.88) / appendix G, the sum over joints of the mean absolute position,
velocity and acceleration tracking errors over the recorded samples.
"""

from __future__ import annotations

import re

import control as ct
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.signal import lsim

import exo_reference as ref
from conftest import DIAGRAMS, run_spec

import simwire
from simwire.cli import main
from simwire.compiler import Batch, compile
from simwire.diagram import load_diagram
from simwire.errors import DiagramError
from simwire.testing import make_block

JM, BM, KM, KB, RA, LA, N = 0.1, 1e-4, 0.633, 0.633, 0.3, 12e-3, 100.0
PID_GAINS = (9.5059, 55.3120, 0.4084)
TABLE_4_1 = (30.5720, 0.4875, 0.0979, 27.4306, 0.3887, 0.0, 4.5126, 1.7286, 0.0)
Q0 = np.array([np.pi / 2, -np.pi / 2, 0.0])          # appendix D's start, DH variables
QF = Q0 + np.radians([-30.0, 0.0, -60.0])            # target theta = (30, 0, 60) deg
DIST = np.array([0.0, 2.0, 1.0])                     # N m on joints 2 (upper arm), 3 (forearm)
GAIN_NAMES = [f"{loop}_pid.{g}" for loop in ("pos", "vel", "acc") for g in ("kp", "ki", "kd")]


def fitness(result):
    """Eq. (3.88): sum over joints of mean |e| of position, velocity and acceleration."""
    return sum(np.abs(result.signal(f"rec.{k}_error")).mean(axis=0).sum(axis=-1) for k in ("pos", "vel", "acc"))


def cubic(t, tf=600.0):
    d = QF - Q0
    a2, a3 = 3 * d / tf**2, -2 * d / tf**3
    t = t[:, None]
    return Q0 + a2 * t**2 + a3 * t**3, 2 * a2 * t + 3 * a3 * t**2, 2 * a2 + 6 * a3 * t


# ----------------------------------------------------------------------------- references
def motor():
    """Table 3.4 motor, n = 1: inputs [V, load], outputs [angle, speed, acceleration]."""
    A = [[-RA / LA, -KB / LA, 0], [KM / JM, -BM / JM, 0], [0, 1, 0]]
    B = [[1 / LA, 0], [0, -1 / JM], [0, 0]]
    C = [[0, 0, 1], [0, 1, 0], [KM / JM, -BM / JM, 0]]
    D = [[0, 0], [0, 0], [0, -1 / JM]]
    return ct.ss(A, B, C, D, inputs=["V", "load"], outputs=["th", "w", "a"], name="motor")


def pid(kp, ki, kd, inp, outp, name):
    s = ct.tf("s")
    return ct.ss(kp + ki / s + kd * s / (1 + s / N), inputs=inp, outputs=outp, name=name)


def pid_loop():
    """Unity-feedback PID position loop: inputs [r, load] -> [th, w, a]."""
    parts = [motor(), pid(*PID_GAINS, "e", "V", "pid"),
             ct.summing_junction(["r", "-th"], "e", name="err")]
    return ct.interconnect(parts, inplist=["r", "load"], outlist=["th", "w", "a"],
                           inputs=["r", "load"], outputs=["th", "w", "a"])


def cascade_loop(g=TABLE_4_1):
    """w_c = vr + PID1(r - th); a_c = ar + PID2(w_c - w); V = PID3(a_c - a)."""
    parts = [motor(), pid(*g[0:3], "e1", "u1", "p1"), pid(*g[3:6], "e2", "u2", "p2"),
             pid(*g[6:9], "e3", "V", "p3"),
             ct.summing_junction(["r", "-th"], "e1", name="s1"),
             ct.summing_junction(["vr", "u1", "-w"], "e2", name="s2"),
             ct.summing_junction(["ar", "u2", "-a"], "e3", name="s3")]
    return ct.interconnect(parts, inplist=["r", "vr", "ar", "load"], outlist=["th", "w", "a"],
                           inputs=["r", "vr", "ar", "load"], outputs=["th", "w", "a"])


def arm_torques(t):
    """The arm's load torques along the reference (independent Newton-Euler), cached.

    Evaluated every 10th sample and splined in between: along the 600 s cubic the
    torques are so smooth that the spline's error is far below 1e-9 N m."""
    key = (len(t), float(t[-1]))
    if key not in _TORQUES:
        coarse = t[::10] if (len(t) - 1) % 10 == 0 else t
        torques = np.array([ref.rnea(*s) for s in zip(*cubic(coarse))])
        _TORQUES[key] = CubicSpline(coarse, torques, axis=0)(t)
    return _TORQUES[key]


_TORQUES: dict = {}


def reference_run(system, t, with_refs, disturbed, t_dist=300.0):
    """Errors (pos, vel, acc), each (n, 3), of ``system`` per joint from scipy's ``lsim``
    (linear interpolation of the inputs); the disturbance step is applied exactly at
    ``t_dist`` by restarting the response there."""
    pos, vel, acc = cubic(t)
    arm = arm_torques(t)
    k = int(np.argmin(np.abs(t - t_dist)))
    lti = (system.A, system.B, system.C, system.D)
    errors = np.zeros((3, len(t), 3))
    for j in range(3):
        def inputs(sl, extra):
            rows = [pos[sl, j], vel[sl, j], acc[sl, j]] if with_refs else [pos[sl, j]]
            return np.column_stack(rows + [arm[sl, j] + extra])
        x0 = np.zeros(system.nstates)
        x0[list(system.state_labels).index("motor_x[2]")] = Q0[j]   # at rest at the start
        _, y1, x1 = lsim(lti, inputs(slice(0, k + 1), 0.0), t[:k + 1], X0=x0)
        extra = DIST[j] if disturbed else 0.0
        _, y2, _ = lsim(lti, inputs(slice(k, None), extra), t[k:] - t[k], X0=x1[-1])
        y = np.vstack([y1[:k], y2])
        errors[:, :, j] = [pos[:, j] - y[:, 0], vel[:, j] - y[:, 1], acc[:, j] - y[:, 2]]
    return errors


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def runs():
    names = ("exo_pid", "exo_pid_disturbed", "exo_cascade")
    return {name: simwire.simulate(DIAGRAMS / f"{name}.yaml") for name in names}


# ----------------------------------------------------------------------------- kinematics / torques
def test_exo_fk_prints_positions_in_mm(tmp_path, capsys):
    assert main(["run", str(DIAGRAMS / "exo_fk.yaml"), "-o", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    print(text)
    for pose in [(0, 0, 0), (20, 70, 55), (80, 65, 55), (37, 93, 27)]:
        line = re.search(rf"rec\.p_{pose[0]}_{pose[1]}_{pose[2]}\(end\) = (.*) mm", text)
        assert line, f"no line for pose {pose}"
        printed = np.array([float(v) for v in line.group(1).split(",")])
        np.testing.assert_allclose(printed, ref.end_effector_mm(np.radians(pose)), rtol=1e-5, atol=1e-3)


def test_exo_torques_along_trajectories():
    res = simwire.simulate(DIAGRAMS / "exo_torques.yaml")
    t = res.time[::50]
    for pose in [(20, 70, 55), (80, 65, 55), (37, 93, 27)]:
        qf = Q0 + np.radians([-pose[0], pose[1], -pose[2]])
        d = qf - Q0
        tt = t[:, None]
        pos, vel, acc = (Q0 + 3 * d / 600**2 * tt**2 - 2 * d / 600**3 * tt**3,
                         6 * d / 600**2 * tt - 6 * d / 600**3 * tt**2, 6 * d / 600**2 - 12 * d / 600**3 * tt)
        expected = np.array([ref.rnea(*s) for s in zip(pos, vel, acc)])
        got = res[f"rec.tau_{pose[0]}_{pose[1]}_{pose[2]}"][::50]
        np.testing.assert_allclose(got, expected, atol=1e-9)
    # start pose (90, -90, 0) deg: joint 2 holds the horizontal upper arm and forearm
    start = res["rec.tau_20_70_55"][0]
    np.testing.assert_allclose(start, [0.0, -1.0738167, 0.0], atol=1e-6)


# ----------------------------------------------------------------------------- PID (Sec. 3.4.3.2)
def test_pid_reaches_target(runs):
    res = runs["exo_pid"]
    final = np.degrees(res["rec.pos"][-1])
    thesis_angles = np.array([90 - final[0], final[1] + 90, -final[2]])   # appendix D's mapping
    print(f"final DH angles {final} deg = thesis theta {thesis_angles} deg")
    np.testing.assert_allclose(thesis_angles, [30.0, 0.0, 60.0], atol=1e-4)


@pytest.mark.parametrize("name, disturbed", [("exo_pid", False), ("exo_pid_disturbed", True)])
def test_pid_runs_equal_python_control(runs, name, disturbed):
    res = runs[name]
    errors = reference_run(pid_loop(), res.time, with_refs=False, disturbed=disturbed)
    for k, kind in enumerate(("pos", "vel", "acc")):
        scale = np.abs(errors[k]).max()
        assert np.abs(res[f"rec.{kind}_error"] - errors[k]).max() < 1e-6 * max(1.0, scale)
    f_ref = sum(np.abs(e).mean(axis=0).sum() for e in errors)
    assert fitness(res)[0] == pytest.approx(f_ref, rel=1e-4)


def test_pid_fitness_and_disturbance_degradation(runs):
    """Position still tracks under 2 N m / 1 N m, velocity and acceleration degrade (Sec. 4.3)."""
    calm, dist = runs["exo_pid"], runs["exo_pid_disturbed"]
    f_calm, f_dist = fitness(calm)[0], fitness(dist)[0]
    print(f"fitness: PID {f_calm:.6e}, PID disturbed {f_dist:.6e}")
    assert f_calm == pytest.approx(4.68789e-3, rel=1e-4)
    assert f_dist == pytest.approx(1.77815e-2, rel=1e-4)
    parts = {k: (np.abs(calm[f"rec.{k}_error"]).mean(axis=0).sum(), np.abs(dist[f"rec.{k}_error"]).mean(axis=0).sum())
             for k in ("pos", "vel", "acc")}
    assert parts["vel"][1] > 3.5 * parts["vel"][0] and parts["acc"][1] > 3.5 * parts["acc"][0]
    t, e = dist.time, np.degrees(np.abs(dist["rec.pos_error"]))
    assert e[t > 360].max() < 0.01 and e[-1].max() < 1e-4          # position recovers and tracks
    assert np.abs(dist["rec.vel_error"][(t >= 300) & (t < 302)]).max() > 0.4   # rad/s, after the step
    np.testing.assert_array_equal(dist["rec.pos_error"][t < 300], calm["rec.pos_error"][t < 300])


# ----------------------------------------------------------------------------- cascade (Sec. 3.4.3.3)
def test_cascade_equals_python_control_and_beats_pid(runs):
    res = runs["exo_cascade"]
    errors = reference_run(cascade_loop(), res.time, with_refs=True, disturbed=True)
    for k, kind in enumerate(("pos", "vel", "acc")):
        assert np.abs(res[f"rec.{kind}_error"] - errors[k]).max() < 1e-6 * max(1.0, np.abs(errors[k]).max())
    f_cascade, f_pid = fitness(res)[0], fitness(runs["exo_pid_disturbed"])[0]
    print(f"fitness under the disturbance: cascade (Table 4.1) {f_cascade:.6e}, PID {f_pid:.6e}")
    assert f_cascade == pytest.approx(3.43321e-3, rel=1e-4)
    assert f_cascade < 0.25 * f_pid
    np.testing.assert_allclose(res["rec.pos"][-1], QF, atol=1e-6)


def test_cascade_batch_of_25_equals_single_runs():
    rng = np.random.default_rng(11)
    gains = np.array(TABLE_4_1) * rng.uniform(0.5, 1.5, (25, 9)) + rng.uniform(0, 0.05, (25, 9))
    short = {"time.stop": 4, "t_dist": 2}
    batch = Batch(25, {name: list(gains[:, i]) for i, name in enumerate(GAIN_NAMES)})
    together = compile(load_diagram(DIAGRAMS / "exo_cascade.yaml", short), batch=batch).run()
    f_together = fitness(together)
    for b in range(25):
        single = compile(load_diagram(DIAGRAMS / "exo_cascade.yaml",
                                      short | {n: float(gains[b, i]) for i, n in enumerate(GAIN_NAMES)})).run()
        assert abs(fitness(single)[0] - f_together[b]) <= 1e-10 * f_together[b]
        for kind in ("pos", "vel", "acc"):
            np.testing.assert_allclose(together.signal(f"rec.{kind}_error")[:, b], single[f"rec.{kind}_error"],
                                       rtol=0, atol=1e-10 * max(1.0, np.abs(single[f"rec.{kind}_error"]).max()))


# ----------------------------------------------------------------------------- the expm solver
def test_expm_solver_equals_python_control_step():
    over = {"time.solver": "expm", "time.step": 0.01, "pid.N": 100}
    res = simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides=over)
    s = ct.tf("s")
    loop = ct.feedback((PID_GAINS[0] + PID_GAINS[1] / s + PID_GAINS[2] * s / (1 + s / N))
                       * KM / (s * ((JM * s + BM) * (LA * s + RA) + KM * KB)), 1)
    assert np.abs(res["rec.angle"] - ct.step_response(loop, res.time).outputs).max() < 1e-9


def test_expm_solver_refuses_nonlinear_diagrams(tmp_path):
    spec = {"time": {"stop": 1, "step": 0.01, "solver": "expm"},
            "blocks": {"zero": {"type": "source.constant", "value": [0, 0, 0]},
                       "arm": {"type": "plant.serial_arm", "model": str(DIAGRAMS / "models" / "exo_arm.yaml")},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["zero.out -> arm.torque", "arm.q -> rec.q"]}
    with pytest.raises(DiagramError, match="block 'arm' is not linear"):
        run_spec(tmp_path, spec)


def test_expm_steps_a_lone_linear_block_exactly(tmp_path):
    """A linear block wired to no other is fused alone under expm (a group of one): the
    step response of 1/(0.1 s + 1) is the exact 1 - exp(-t/0.1) at every step."""
    spec = {"time": {"stop": 0.5, "step": 0.01, "solver": "expm"},
            "blocks": {"u": {"type": "source.step", "time": 0.0, "final": 2.0},
                       "lag": {"type": "linear.tf", "num": [1.0], "den": [0.1, 1.0]},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["u.out -> lag.in", "lag.out -> rec.y"]}
    res = run_spec(tmp_path, spec)
    assert res.meta["step_form"] == "collapsed linear"
    t, y = res.time, res.signal("rec.y")[:, 0, 0]
    assert np.max(np.abs(y - 2.0 * (1.0 - np.exp(-t / 0.1)))) < 1e-13



# ----------------------------------------------------------------------------- coupled plant
def test_pid_on_coupled_arm_motors_reaches_target(tmp_path):
    """The full model (arm dynamics coupled to the motors, n^2 Jm reflected) under the
    thesis's PID follows a 5 s cubic to the target."""
    spec = {"time": {"stop": 8, "step": 2e-3},
            "blocks": {"traj": {"type": "source.cubic", "q0": Q0.tolist(), "qf": QF.tolist(), "tf": 5},
                       "err": {"type": "math.sum", "signs": "+-"},
                       "pid": {"type": "control.pid", "kp": PID_GAINS[0], "ki": PID_GAINS[1],
                               "kd": PID_GAINS[2], "N": N},
                       "arm": {"type": "plant.serial_arm_motors", "model": str(DIAGRAMS / "models" / "exo_arm.yaml"),
                               "q0": Q0.tolist()},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["traj.pos -> [err.in1, rec.ref]", "err.out -> pid.in", "pid.out -> arm.voltage",
                        "arm.q -> [err.in2, rec.q]"]}
    res = run_spec(tmp_path, spec)
    np.testing.assert_allclose(res["rec.q"][-1], QF, atol=2e-4)
    assert np.degrees(np.abs(res["rec.q"] - res["rec.ref"])).max() < 4.0


# ----------------------------------------------------------------------------- noise
def _draws(params, batch=1, n=20000):
    blk = make_block("source.noise", params, batch=batch)
    x, rows = blk.initial_state(blk.p, batch), []
    for _ in range(n):
        rows.append(blk.outputs(0.0, x, [], blk.p)[0])
        x = blk.update(0.0, x, [], blk.p)
    return np.array(rows)


def test_noise_variance_is_power_over_sample_time():
    z = _draws({"power": [0.01, 0.04], "sample_time": 0.01, "seed": 5, "mean": [1.0, 0.0]})
    np.testing.assert_allclose(z[:, 0].var(axis=0), [1.0, 4.0], rtol=0.03)
    np.testing.assert_allclose(z[:, 0].mean(axis=0), [1.0, 0.0], atol=0.05)
    lag1 = np.corrcoef(z[1:, 0, 0], z[:-1, 0, 0])[0, 1]
    assert abs(lag1) < 0.03                                        # white from sample to sample


def test_noise_members_independent_and_reproducible():
    z = _draws({"power": 1.0, "sample_time": 0.5, "seed": 9}, batch=4, n=5000)
    single = _draws({"power": 1.0, "sample_time": 0.5, "seed": 9}, batch=1, n=5000)
    np.testing.assert_array_equal(z[:, 0], single[:, 0])           # member 0 = unbatched run
    corr = np.corrcoef(z[:, :, 0].T)
    assert np.abs(corr[np.triu_indices(4, 1)]).max() < 0.05
    same = _draws({"power": 1.0, "sample_time": 0.5, "seed": 9, "per_member": False}, batch=3, n=100)
    np.testing.assert_array_equal(same[:, 0], same[:, 2])


def test_noise_batched_seed_reproduces_single_runs(tmp_path):
    spec = {"time": {"stop": 1, "step": 0.01},
            "blocks": {"n": {"type": "source.noise", "power": 0.2, "cutoff": 50, "seed": 3},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["n.out -> rec.noise"]}
    batch = run_spec(tmp_path, spec, batch=Batch(2, {"n.seed": [3, 8]}))
    for b, seed in enumerate((3, 8)):
        spec["blocks"]["n"]["seed"] = seed
        np.testing.assert_array_equal(batch.signal("rec.noise")[:, b, 0], run_spec(tmp_path, spec)["rec.noise"])


def test_noise_rejects_bad_parameters():
    with pytest.raises(DiagramError, match="sample_time or cutoff"):
        make_block("source.noise", {"power": 1.0})
    with pytest.raises(DiagramError, match="seed"):
        make_block("source.noise", {"power": 1.0, "sample_time": 0.1, "seed": -1})
    assert make_block("source.noise", {"cutoff": 50}).p.sample_time == pytest.approx(0.01)
