"""Whole trajectories of the exoskeleton's shipped diagrams (seed 001) against code written here.

Independent implementations, each from the thesis's equations and numbers (not from simwire):

- the DC motor of eqs. (3.81)-(3.82) with Table 3.4's constants, ``La di/dt = V - Ra i - Kb w``,
  ``Jm dw/dt = Km i - Bm w - T_d``, integrated by a classical RK4 written out below;
- one joint of Fig. 3.31: that motor under the filtered PID ``kp + ki/s + kd s/(1 + s/N)``
  following appendix D's cubic, loaded by the arm's inverse dynamics along the reference
  (tests/exo_reference.py's Newton-Euler code) plus the disturbance steps of Sec. 4.3;
- appendix A's ``fwd_kin`` (its four MATLAB matrices, literally) and appendix E's gravity
  terms (``G1, G2, G3`` as printed, with appendix E's own constants).

A wrong sign of a physical term (the back EMF, the load torque), a wrong DH offset or a
wrong solver weight changes these trajectories far beyond the tolerances, which are set by
floating-point rounding where simwire runs the same scheme on the same grid, and by the
scheme's truncation error where it does not (each justified at its assertion).
"""

from __future__ import annotations

import numpy as np
import pytest

import exo_reference as ref
from conftest import DIAGRAMS

from simwire.compiler import compile
from simwire.diagram import load_diagram
from simwire.robotics import load_arm

# Table 3.4 (every joint, gear ratio 1) and the trial-and-error PID of Sec. 3.4.3.2
JM, BM, KM, KB, RA, LA = 0.1, 1e-4, 0.633, 0.633, 0.3, 12e-3
KP, KI, KD, N = 9.5059, 55.3120, 0.4084, 100.0
Q0 = np.array([np.pi / 2, -np.pi / 2, 0.0])              # appendix D's start (DH variables)
QF = Q0 + np.radians([-30.0, 0.0, -60.0])                # target theta = (30, 0, 60) deg
ENGINES = ["python", "native"]


def run(name, overrides=None, engine=None):
    return compile(load_diagram(DIAGRAMS / f"{name}.yaml", overrides or {}), engine=engine).run()


def rk4(f, x0, t):
    """Classical RK4 (weights 1/6, 1/3, 1/3, 1/6) of ``x' = f(t, x, k)`` on the grid ``t``;
    ``k`` is the step index (for inputs held over a step)."""
    x = np.empty((len(t), len(x0)))
    x[0] = x0
    for k in range(len(t) - 1):
        h, tk, xk = t[k + 1] - t[k], t[k], x[k]
        k1 = f(tk, xk, k)
        k2 = f(tk + h / 2, xk + h / 2 * k1, k)
        k3 = f(tk + h / 2, xk + h / 2 * k2, k)
        k4 = f(tk + h, xk + h * k3, k)
        x[k + 1] = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def motor_rhs(i, w, volts, load):
    """Eqs. (3.81)-(3.82) with n = 1: (di/dt, dw/dt)."""
    return (volts - RA * i - KB * w) / LA, (KM * i - BM * w - load) / JM


# ----------------------------------------------------------------------------- the motor alone
@pytest.fixture(scope="module")
def motor_step_reference():
    """A 1 V step, no load: state [i, w, theta] on exo_motor_step.yaml's grid (1 ms, 1 s)."""
    t = np.arange(1001) * 1e-3

    def f(_t, x, _k):
        di, dw = motor_rhs(x[0], x[1], 1.0, 0.0)
        return np.array([di, dw, x[1]])
    return t, rk4(f, np.zeros(3), t)


@pytest.mark.parametrize("engine", ENGINES)
def test_motor_step_whole_trajectory_equals_hand_rk4(motor_step_reference, engine):
    t, x = motor_step_reference
    res = run("exo_motor_step", engine=engine)
    np.testing.assert_allclose(res.time, t, rtol=0, atol=1e-12)
    # same scheme, same grid, same constants: only the order of floating-point operations
    # differs, so 1e-10 of each signal's range (the response's own scale) is rounding
    for k, name in enumerate(("current", "speed", "angle")):
        scale = np.abs(x[:, k]).max()
        for column in (f"rec.{name}", f"rec.{name}_fig329"):     # motor.dc and Fig. 3.29's blocks
            assert np.abs(res[column] - x[:, k]).max() < 1e-10 * scale, (column, engine)
    # and the physics: the speed settles at Km / (Bm Ra + Km Kb) per volt (eq. 3.85 at s = 0);
    # at t = 1 s the transient (poles at -12.5 +- 13.3j rad/s) is down to e^-12.5 ~ 4e-6
    assert res["rec.speed"][-1] == pytest.approx(KM / (BM * RA + KM * KB), rel=2e-5)


def test_motor_pid_step_under_expm_equals_exact_solution_written_here():
    """Fig. 3.30's loop (motor_pid.yaml: the motor under the PID with N = 1000, unit step)
    under solver expm, against the exact solution of the same equations written here as
    x' = A x + b and solved with scipy's matrix exponential on an augmented matrix.  Both are
    exact on the grid, so they agree to rounding (1e-9 of the response's range, over 5000
    steps); a wrong sign in the motor's matrices changes the response by O(1)."""
    from scipy.linalg import expm
    kp, ki, kd, n = KP, KI, KD, 1000.0
    # state [x_int, x_filter, i, w, theta]; e = 1 - theta
    V = np.array([ki, -kd * n, 0, 0, -(kp + kd * n)])            # V = kp e + ki x_int + kd n (e - x_f)
    A = np.array([[0, 0, 0, 0, -1], [0, -n, 0, 0, -n], V / LA + np.array([0, 0, -RA / LA, -KB / LA, 0]),
                  [0, 0, KM / JM, -BM / JM, 0], [0, 0, 0, 1, 0]], dtype=float)
    b = np.array([1, n, (kp + kd * n) / LA, 0, 0])
    M = np.zeros((6, 6))
    M[:5, :5], M[:5, 5] = A, b
    res = run("motor_pid", {"time.solver": "expm", "time.step": 1e-3}, engine="python")
    step = expm(M * 1e-3)
    x = np.empty((len(res.time), 6))
    x[0] = [0, 0, 0, 0, 0, 1]
    for k in range(len(res.time) - 1):
        x[k + 1] = step @ x[k]
    assert np.abs(res["rec.angle"] - x[:, 4]).max() < 1e-9 * np.abs(x[:, 4]).max()
    assert np.abs(res["rec.current"] - x[:, 2]).max() < 1e-9 * np.abs(x[:, 2]).max()
    assert x[:, 4].max() > 1.5                                 # the 53.7 % overshoot: a real transient


# ----------------------------------------------------------------------------- one PID joint of the arm
# a 1 s move (the forearm turns 60 deg), h = 4 ms: the closed loop's fastest pole is -103 rad/s
# (the derivative filter's), |h lambda| = 0.41, well inside RK4's stability region
STOP, H, T_DIST, DIST = 1.0, 4e-3, 0.5, np.array([0.0, 2.0, 1.0])


def cubic(t):
    d = QF - Q0
    a2, a3 = 3 * d / STOP**2, -2 * d / STOP**3
    return Q0 + a2 * t**2 + a3 * t**3, 2 * a2 * t + 3 * a3 * t**2, 2 * a2 + 6 * a3 * t


@pytest.fixture(scope="module")
def pid_joint_reference():
    """exo_pid.yaml's three joints (each [x_int, x_filter, i, w, theta]) over a 1 s cubic,
    the disturbance steps at 0.5 s held over each step as the diagram's zero-order hold does."""
    t = np.arange(round(STOP / H) + 1) * H
    cache = {}

    def arm_load(tt):                       # Newton-Euler along the reference (stage times repeat)
        if tt not in cache:
            cache[tt] = ref.rnea(*cubic(tt))
        return cache[tt]

    def f(tt, x, k):
        x = x.reshape(3, 5)
        pos = cubic(tt)[0]
        e = pos - x[:, 4]
        volts = KP * e + KI * x[:, 0] + KD * N * (e - x[:, 1])
        held = DIST if t[k] >= T_DIST else np.zeros(3)
        di, dw = motor_rhs(x[:, 2], x[:, 3], volts, arm_load(tt) + held)
        return np.column_stack([e, N * (e - x[:, 1]), di, dw, x[:, 3]]).ravel()

    x0 = np.zeros((3, 5))
    x0[:, 4] = Q0
    x = rk4(f, x0.ravel(), t).reshape(len(t), 3, 5)
    pos, vel, acc = cubic(t[:, None])
    held = np.where(t[:, None] >= T_DIST, DIST, 0.0)
    loads = np.array([arm_load(tt) for tt in t]) + held
    accel = (KM * x[:, :, 2] - BM * x[:, :, 3] - loads) / JM
    return t, {"pos": x[:, :, 4], "vel": x[:, :, 3], "acc": accel, "pos_error": pos - x[:, :, 4],
               "vel_error": vel - x[:, :, 3], "acc_error": acc - accel, "load": loads}


@pytest.mark.parametrize("engine", ENGINES)
def test_pid_joints_whole_trajectory_equal_hand_rk4(pid_joint_reference, engine):
    t, expected = pid_joint_reference
    over = {"tf": STOP, "h": H, "time.solver": "rk4", "t_dist": T_DIST,      # h: the step and the zoh's sample
            "T_upper": float(DIST[1]), "T_fore": float(DIST[2])}
    res = run("exo_pid", over, engine=engine)
    np.testing.assert_allclose(res.time, t, rtol=0, atol=1e-12)
    # same RK4 on the same grid; the arm's torque comes from two implementations (simwire's
    # derived model, the Newton-Euler code) that agree to ~1e-15 N m, so the trajectories
    # agree to rounding: 1e-9 of each signal's range leaves margin for 250 steps of it
    for name, want in expected.items():
        got = res[f"rec.{name}"]
        assert np.abs(got - want).max() < 1e-9 * max(1.0, np.abs(want).max()), (name, engine)
    # the loop does something: the forearm really moves and the disturbance really acts
    assert np.ptp(res["rec.pos"][:, 2]) > 1.0 and np.abs(res["rec.vel_error"][t > T_DIST]).max() > 0.1


# ----------------------------------------------------------------------------- kinematics: appendix A
def fwd_kin_appendix_a(q_deg):
    """Appendix A's ``fwd_kin(q1, q2, q3)`` (mm) exactly as its MATLAB code writes it."""
    q1, q2, q3 = np.radians(q_deg)
    q2 = np.pi / 2 + q2
    a = [0.0, 0.0, 335.2, 224.8]
    alpha = [0.0, -np.pi / 2, -np.pi / 2, 0.0]
    d = [0.0, 70.0, -19.8, 0.0]
    k = [0.0, -75.0, 0.0, 0.0]
    T = np.eye(4)
    for qi, ai, al, di, ki in zip([q1, q2, q3, 0.0], a, alpha, d, k):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(al), np.sin(al)
        T = T @ np.array([[c, -s, 0, ai],
                          [s * ca, c * ca, -sa, -sa * di],
                          [s * sa, c * sa, ca, ca * di + ki],
                          [0, 0, 0, 1]])
    return T[:3, 3]


def test_fk_diagrams_equal_appendix_a_at_poses_and_along_paths():
    # products of four 4x4 matrices of entries < 700 mm: rounding is ~1e-13 mm; 1e-9 mm
    # leaves margin, while a DH offset or length off by any physical amount moves the
    # end point by millimetres
    fk = run("exo_fk", engine="python")
    for pose in [(0, 0, 0), (20, 70, 55), (80, 65, 55), (37, 93, 27)]:
        got = fk[f"rec.p_{pose[0]}_{pose[1]}_{pose[2]}"][-1]
        np.testing.assert_allclose(got, fwd_kin_appendix_a(pose), rtol=0, atol=1e-9)
    motion = run("exo_fk_motion", engine="python")
    for pose in [(20, 70, 55), (80, 65, 55), (37, 93, 27)]:
        label = "_".join(map(str, pose))
        theta = np.degrees(motion[f"rec.theta_{label}"])
        expected = np.array([fwd_kin_appendix_a(th) for th in theta])
        np.testing.assert_allclose(motion[f"rec.p_{label}"], expected, rtol=0, atol=1e-9)
        tau = motion.time / motion.time[-1]                      # appendix D's cubic from 0 to the pose
        np.testing.assert_allclose(theta, np.outer(3 * tau**2 - 2 * tau**3, pose), atol=1e-9)


# ----------------------------------------------------------------------------- dynamics: appendix E
def gravity_appendix_e(q):
    """Appendix E's ``G1, G2, G3`` as printed, with its own constants (d3 = +19.8e-3, y2, y3 > 0)."""
    g, a2, d3, m2, m3 = 9.81, 335.2e-3, 19.8e-3, 0.284, 0.149
    x2, y2, x3, y3 = 0.16009659, 0.01885291, 0.09429, 0.00036729
    c2, s2, c3, s3 = np.cos(q[1]), np.sin(q[1]), np.cos(q[2]), np.sin(q[2])
    return np.array([0.0,
                     -g * (m2 * (y2 * c2 - x2 * s2) - m3 * (a2 * s2 - d3 * c2 + x3 * c3 * s2 + y3 * s2 * s3)),
                     -g * m3 * (y3 * c2 * c3 - x3 * c2 * s3)])


def test_gravity_equals_appendix_e_one_geometry_two_sign_conventions():
    """Appendix E's d3 = +19.8 mm in its formulas and appendix A's d3 = -19.8 mm in the DH
    matrix (exo_arm.yaml) are the same arm: the gravity torques agree at any pose."""
    arm = load_arm(DIAGRAMS / "models" / "exo_arm.yaml")
    q = np.random.default_rng(7).uniform(-np.pi, np.pi, (25, 3))
    expected = np.array([gravity_appendix_e(qi) for qi in q])
    # closed forms of sines and cosines times ~1 N m: rounding ~1e-16 N m; d3's term alone is
    # g m3 d3 cos(q2) ~ 0.03 N m, so a sign slip in it fails by far
    np.testing.assert_allclose(arm.gravity_torque(q), expected, rtol=0, atol=1e-12)
    # and through the diagram: exo_torques.yaml's torque at its start (90, -90, 0) deg, where
    # the trajectory's velocity is zero and its acceleration 6 d / tf^2 adds M qdd (the Newton-
    # Euler code's inertial part, subtracted here)
    torques = run("exo_torques", {"time.stop": 1}, engine="python")
    for label, qf in [("20_70_55", (20, 70, 55)), ("37_93_27", (37, 93, 27))]:
        d = np.radians([-qf[0], qf[1], -qf[2]])
        inertial = ref.rnea(Q0, np.zeros(3), 6 * d / 600**2, g=(0, 0, 0))
        np.testing.assert_allclose(torques[f"rec.tau_{label}"][0] - inertial, gravity_appendix_e(Q0),
                                   rtol=0, atol=1e-12)
