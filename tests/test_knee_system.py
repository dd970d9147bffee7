"""System tests of the knee study (seed 002): whole trajectories against implementations
written here from the paper's equations, tight enough that a wrong sign fails.

The references are numpy transcriptions of the paper, not simwire code:

- eqs. (11)-(14) (the Kim & Oh leg) evaluated frame by frame on Winter's data
  (forward solution, Fig. 2);
- the same equations solved for the accelerations and integrated by a hand-written RK4
  with the forward-solution torques (inverse solution, Fig. 3);
- the discrete PD of eq. (28) closing eq. (23)'s knee row, with either torque hold,
  integrated by a hand-written RK4 (Fig. 7).

(The linearized loop of Figs. 5-6 is checked in ``test_knee_step.py``.)

Each reference takes sign multipliers for its physical terms (gravity, inertial coupling,
Coriolis/centripetal, moving hip, PD terms): every test also checks that flipping any one
of them moves the reference by far more than the test's tolerance, so the tolerance can
catch that error in simwire.  Runs cover both engines (the blocks have a numpy and a C
form).
"""

from __future__ import annotations

import csv
import functools

import numpy as np
import pytest

import simwire

from conftest import DIAGRAMS

T = 1 / 69.9
SUBJECT = dict(m1=5.67, m2=3.46, I1=0.0583, I2=0.057, a1=0.1359, a2=0.2575, l1=0.314, g=9.8)
ENGINES = ["python", "native"]
#: sign multipliers of the physical terms; a mutation flips one to -1
TERMS = ("gravity", "coupling", "coriolis", "hip_acc")
SIGNS = dict.fromkeys(TERMS, 1.0)


def _flipped(term):
    return {**SIGNS, term: -1.0}


# ----------------------------------------------------------------------------- data, runs
def _winter(folder):
    with open(folder / "winter_knee_prosthesis_inputs.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "event"}


@functools.lru_cache(maxsize=None)
def _run(name, engine, **overrides):
    return simwire.simulate(DIAGRAMS / f"{name}.yaml", overrides=overrides or None, engine=engine)


# ----------------------------------------------------------------------------- eqs. (11)-(14)
def _eq_11_terms(th1, th2, w1, w2, ax, ay, s, p=SUBJECT):
    """D (eq. 12), C (eq. 13) and K (eq. 14) of the Kim & Oh leg, paper angles (from the
    downward vertical), each physical term scaled by its sign multiplier in ``s``."""
    b = p["m2"] * p["l1"] * p["a2"]
    d11 = p["I1"] + p["m1"] * p["a1"] ** 2 + p["m2"] * p["l1"] ** 2
    d12 = s["coupling"] * b * np.cos(th1 - th2)
    d22 = p["I2"] + p["m2"] * p["a2"] ** 2
    c1 = s["coriolis"] * b * np.sin(th1 - th2) * w2**2
    c2 = -s["coriolis"] * b * np.sin(th1 - th2) * w1**2

    def k(th):
        return (s["hip_acc"] * (np.cos(th) * ax + np.sin(th) * ay)
                + s["gravity"] * np.sin(th) * p["g"])

    k1 = (p["m1"] * p["a1"] + p["m2"] * p["l1"]) * k(th1)
    k2 = p["m2"] * p["a2"] * k(th2)
    return d11, d12, d22, c1 + k1, c2 + k2


def _torques(th1, th2, w1, w2, al1, al2, ax, ay, s=SIGNS):
    """Eq. (11) solved for the torques: ``u_k`` from the second row, ``u_h = row 1 + u_k``."""
    d11, d12, d22, h1, h2 = _eq_11_terms(th1, th2, w1, w2, ax, ay, s)
    u_k = d12 * al1 + d22 * al2 + h2
    return d11 * al1 + d12 * al2 + h1 + u_k, u_k


def _kinematics(data):
    """Winter's A.3 angles as the paper's (minus 90 deg), rates, accelerations, A.2 hip."""
    return (np.radians(data["thigh_theta_deg"]) - np.pi / 2, np.radians(data["leg_theta_deg"]) - np.pi / 2,
            data["thigh_omega_radps"], data["leg_omega_radps"], data["thigh_alpha_radps2"],
            data["leg_alpha_radps2"], data["hip_ax_mps2"], data["hip_ay_mps2"])


def _rk4(f, x0, t0, h, n):
    """Classical RK4, ``n`` steps of ``h``; every state, the initial one first."""
    xs, x = [np.asarray(x0, float)], np.asarray(x0, float)
    for k in range(n):
        t = t0 + k * h
        k1 = f(t, x)
        k2 = f(t + h / 2, x + h / 2 * k1)
        k3 = f(t + h / 2, x + h / 2 * k2)
        k4 = f(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x)
    return np.array(xs)


def _table(data, columns):
    """Winter's columns interpolated linearly at ``t`` (rows at i/69.9), as source.table."""
    rows = np.array(columns)
    last = rows.shape[1] - 2

    def at(t):
        i = min(int(t / T), last)
        w = t / T - i
        return rows[:, i] * (1 - w) + rows[:, i + 1] * w
    return at


def _inverse_solution(data, s_torque=SIGNS, s_plant=SIGNS, per_frame=10):
    """Fig. 3's run: eq. (11) for the accelerations, driven by eq. (11)'s torques on the
    interpolated kinematics at every RK4 stage; states ``[th1, th2, w1, w2]`` (paper)."""
    kin = _table(data, _kinematics(data))

    def f(t, x):
        th1, th2, w1, w2, al1, al2, ax, ay = kin(t)
        u_h, u_k = _torques(th1, th2, w1, w2, al1, al2, ax, ay, s_torque)
        d11, d12, d22, h1, h2 = _eq_11_terms(x[0], x[1], x[2], x[3], ax, ay, s_plant)
        r1, r2 = u_h - u_k - h1, u_k - h2            # D [th1'', th2''] = [r1, r2]
        det = d11 * d22 - d12 * d12
        return np.array([x[2], x[3], (d22 * r1 - d12 * r2) / det, (d11 * r2 - d12 * r1) / det])

    k0 = _kinematics(data)
    x0 = [k0[0][0], k0[1][0], k0[2][0], k0[3][0]]
    return _rk4(f, x0, 0.0, T / per_frame, 105 * per_frame)


def _pd_loop(data, F=1, s=SIGNS, kp=314.0, kd=8.0, per_frame=10):
    """Fig. 7's loop: eq. (28)'s PD every frame on the leg angle, its torque held (F = 0)
    or run linearly from u[k-1] to u[k] over the frame (F = 1), into eq. (23):
    ``th2'' = (u_d - d)/(I2 + m2 a2^2)``, ``d`` of eq. (22) with the thigh from the table.
    Returns the knee flexion ``th1 - th2`` and the torque at every step."""
    p = SUBJECT
    th1_col = np.radians(data["thigh_theta_deg"]) - np.pi / 2
    cols = [th1_col, data["thigh_omega_radps"], data["thigh_alpha_radps2"], data["hip_ax_mps2"],
            data["hip_ay_mps2"], np.radians(data["knee_theta_deg"])]
    tab = _table(data, cols)
    b, m2a2, d22 = p["m2"] * p["l1"] * p["a2"], p["m2"] * p["a2"], p["I2"] + p["m2"] * p["a2"] ** 2
    h = T / per_frame
    x = np.array([th1_col[0] - cols[5][0], data["thigh_omega_radps"][0] - data["knee_omega_radps"][0]])
    e_prev = u_prev = 0.0
    knee, torque = [], []
    for k in range(106):
        th1, *_, ref_knee = tab(k * T)
        e = (th1 - ref_knee) - x[0]                 # leg-angle target = thigh - knee flexion
        u_k = kp * e + kd * (e - e_prev) / T
        hold = ((lambda t, u0=u_prev, u1=u_k, tk=k * T: u0 + (t - tk) / T * (u1 - u0)) if F
                else (lambda t, u1=u_k: u1))

        def f(t, x, hold=hold):
            a1, w1, al1, ax, ay, _ = tab(t)
            d = (s["coupling"] * b * np.cos(a1 - x[0]) * al1 - s["coriolis"] * b * np.sin(a1 - x[0]) * w1**2
                 + m2a2 * (s["hip_acc"] * (np.cos(x[0]) * ax + np.sin(x[0]) * ay)
                           + s["gravity"] * np.sin(x[0]) * p["g"]))
            return np.array([x[1], (hold(t) - d) / d22])

        steps = _rk4(f, x, k * T, h, per_frame if k < 105 else 0)
        for j, xj in enumerate(steps[:-1] if k < 105 else steps):
            knee.append(tab(k * T + j * h)[0] - xj[0])
            torque.append(hold(k * T + j * h))
        x, e_prev, u_prev = steps[-1], e, u_k
    return np.array(knee), np.array(torque)


# ----------------------------------------------------------------------------- tolerances
#: simwire and the references integrate the same equations with the same RK4 step, stage
#: times and linear interpolation of the table, so they differ by rounding only (measured:
#: 2e-15 rad, 1.3e-12 N m; the C engine keeps numpy's operation order).  1e-9 leaves room
#: for another compiler and is over 1e7 times below the smallest effect of a sign error on
#: the references (0.0175 rad: the hip-acceleration term in the inverse solution), which
#: the *_sign_errors_* tests require to exceed FLIP_EFFECT.
ANGLE_TOL = 1e-9        # rad
TORQUE_TOL = 1e-9       # N m (relative to the largest torque for the PD loop's)
FLIP_EFFECT = 1e-3      # rad or N m


@functools.lru_cache(maxsize=None)
def _data(folder):
    return _winter(folder)


@functools.lru_cache(maxsize=None)
def _inverse_ref(folder, torque_flip=None, plant_flip=None):
    data = _data(folder)
    return _inverse_solution(data, _flipped(torque_flip) if torque_flip else SIGNS,
                             _flipped(plant_flip) if plant_flip else SIGNS)


@functools.lru_cache(maxsize=None)
def _pd_ref(folder, F, flip=None, kp=314.0, kd=8.0):
    return _pd_loop(_data(folder), F=F, s=_flipped(flip) if flip else SIGNS, kp=kp, kd=kd)


def _moved(wrong, correct) -> bool:
    """More than FLIP_EFFECT apart somewhere (a diverged, NaN run counts as moved)."""
    with np.errstate(invalid="ignore"):
        return not np.max(np.abs(wrong - correct)) <= FLIP_EFFECT


@pytest.mark.parametrize("engine", ENGINES)
def test_forward_solution_is_eqs_11_14_frame_by_frame(winter_dir, engine):
    """Fig. 2: simwire's hip and knee torques at all 106 frames are eq. (11) written out."""
    u_h, u_k = _torques(*_kinematics(_data(winter_dir)))
    r = _run("knee_torques", engine)
    assert r["rec.hip_torque"].shape == (106,)
    assert np.max(np.abs(r["rec.hip_torque"] - u_h)) < TORQUE_TOL
    assert np.max(np.abs(r["rec.knee_torque"] - u_k)) < TORQUE_TOL


def test_forward_solution_sign_errors_move_the_torques(winter_dir):
    kin = _kinematics(_data(winter_dir))
    correct = np.hstack(_torques(*kin))
    for term in TERMS:
        assert _moved(np.hstack(_torques(*kin, s=_flipped(term))), correct), term


@pytest.mark.parametrize("engine", ENGINES)
def test_inverse_solution_trajectory_is_a_hand_written_rk4(winter_dir, engine):
    """Fig. 3: thigh, leg and knee angles at every step equal eq. (11) integrated here."""
    ref = _inverse_ref(winter_dir)
    r = _run("knee_inverse", engine)
    assert r["rec.thigh"].shape == (1051,)
    for rec, col in (("rec.thigh", 0), ("rec.leg", 1)):       # A.3 angles = paper + 90 deg
        assert np.max(np.abs(r[rec] - np.pi / 2 - ref[:, col])) < ANGLE_TOL
    assert np.max(np.abs(r["rec.knee"] - (ref[:, 0] - ref[:, 1]))) < ANGLE_TOL


def test_inverse_solution_sign_errors_move_the_angles(winter_dir):
    """The torques and the plant share the equations, so a sign error made in both would
    still return Winter's angles roughly (the round trip); the reference keeps each side
    right, and a term flipped in the plant alone, or in both, moves the angles."""
    correct = _inverse_ref(winter_dir)[:, :2]
    for term in TERMS:
        assert _moved(_inverse_ref(winter_dir, plant_flip=term)[:, :2], correct), term
        assert _moved(_inverse_ref(winter_dir, term, term)[:, :2], correct), term


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("F", [1, 0])
def test_pd_tracking_trajectory_is_a_hand_written_loop(winter_dir, engine, F):
    """Fig. 7: knee angle and torque at every step equal eq. (28)'s PD closing eq. (23),
    for both torque holds."""
    knee, torque = _pd_ref(winter_dir, F)
    r = _run("knee_pd", engine, F=F)
    assert r["rec.knee"].shape == (1051,)
    assert np.max(np.abs(r["rec.knee"] - knee)) < ANGLE_TOL
    assert np.max(np.abs(r["rec.torque"] - torque)) < TORQUE_TOL * np.max(np.abs(torque))


@pytest.mark.parametrize("F", [1, 0])
def test_pd_tracking_sign_errors_move_the_knee(winter_dir, F):
    """A flipped term of d (eq. 22) or PD gain (eq. 28) moves the tracked knee angle."""
    correct = _pd_ref(winter_dir, F)[0]
    for term in TERMS:
        assert _moved(_pd_ref(winter_dir, F, term)[0], correct), term
    with np.errstate(all="ignore"):       # a negative Ko diverges
        assert _moved(_pd_ref(winter_dir, F, kd=-8.0)[0], correct)
        assert _moved(_pd_ref(winter_dir, F, kp=-314.0)[0], correct)
