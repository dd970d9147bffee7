"""The knee-prosthesis paper (seed 002): two-link leg blocks and the three diagrams.

Independent references: the paper's printed numeric equations (16), (17), (25); a
Newton-Euler link-segment solution written here (Winter's method, in Winter's angle
convention); Winter's tabulated moments and angles (A.3-A.5); and a direct loop of the
PD-controlled knee written here from eq. (25)'s printed coefficients.
"""

from __future__ import annotations

import csv
import functools
from types import SimpleNamespace

import numpy as np
import pytest

import simwire
from simwire.testing import batched, make_block

from conftest import DIAGRAMS

RNG = np.random.default_rng(20150303)
T = 1 / 69.9
SUBJECT = dict(m1=5.67, m2=3.46, I1=0.0583, I2=0.057, a1=0.1359, a2=0.2575, l1=0.314, g=9.8)


# ----------------------------------------------------------------------------- helpers
def _derivs(blk, x, u):
    return np.asarray(blk.derivatives(0.0, np.atleast_2d(x), [np.asarray(v, float) for v in u], blk.p))


def _random_params(n):
    """Subject parameters scattered by +-30 % (every term then matters)."""
    return {k: v * RNG.uniform(0.7, 1.3, n) for k, v in SUBJECT.items()}


def _col(n, lo, hi):
    return RNG.uniform(lo, hi, (n, 1))


def newton_euler(p, phi1, w1, al1, phi2, w2, al2, ax, ay):
    """Hip and knee moments by free-body diagrams of thigh and leg (Winter's A.3 angles).

    ``phi`` is counter-clockwise from +X of the distal -> proximal line; ``n_i`` that
    unit vector, so the knee is ``H - l1 n1`` and the centres of mass ``H - a1 n1`` and
    ``K - a2 n2``.  Forces and moments act on the named segment.
    """
    def unit(phi):
        return np.cos(phi), np.sin(phi)

    def cross(rx, ry, fx, fy):
        return rx * fy - ry * fx

    n1, n2 = unit(phi1), unit(phi2)
    # d2/dt2 of n = alpha n_perp - omega^2 n,  n_perp = (-sin, cos)
    dd1 = (-al1 * n1[1] - w1**2 * n1[0], al1 * n1[0] - w1**2 * n1[1])
    dd2 = (-al2 * n2[1] - w2**2 * n2[0], al2 * n2[0] - w2**2 * n2[1])
    acc_c1 = (ax - p.a1 * dd1[0], ay - p.a1 * dd1[1])
    acc_k = (ax - p.l1 * dd1[0], ay - p.l1 * dd1[1])
    acc_c2 = (acc_k[0] - p.a2 * dd2[0], acc_k[1] - p.a2 * dd2[1])
    # leg: F_k + m2 g = m2 a_c2; moment about its centre of mass (knee at +a2 n2)
    fk = (p.m2 * acc_c2[0], p.m2 * (acc_c2[1] + p.g))
    m_k = p.I2 * al2 - cross(p.a2 * n2[0], p.a2 * n2[1], *fk)
    # thigh: F_h - F_k + m1 g = m1 a_c1; hip at +a1 n1, knee at -(l1 - a1) n1
    fh = (p.m1 * acc_c1[0] + fk[0], p.m1 * (acc_c1[1] + p.g) + fk[1])
    lk = p.l1 - p.a1
    m_h = (p.I1 * al1 + m_k - cross(p.a1 * n1[0], p.a1 * n1[1], *fh)
           - cross(lk * n1[0], lk * n1[1], *fk))
    return m_h, m_k


# ----------------------------------------------------------------------------- parameters
def test_defaults_give_the_printed_coefficients_of_eq_25():
    p = make_block("plant.knee_swing").p
    assert p.m2 * p.l1 * p.a2 == pytest.approx(0.2797, rel=3e-4)
    assert p.m2 * p.a2 == pytest.approx(0.8908, rel=3e-4)
    assert p.I2 + p.m2 * p.a2**2 == pytest.approx(0.2864, rel=3e-4)
    assert 1 / (p.I2 + p.m2 * p.a2**2) == pytest.approx(3.492, rel=3e-4)   # eq. (27) H(s)
    assert p.g == 9.8 and p.m2 == 3.46 and p.I2 == 0.057                   # the text's values
    leg = make_block("plant.leg_2link").p
    inverse = make_block("dynamics.leg_2link_inverse").p
    for name in ("m2", "I2", "a2", "l1", "g"):
        assert getattr(leg, name) == getattr(p, name) == getattr(inverse, name)


def test_eqs_16_17_printed_constants():
    """(16)-(17) rest on five constants; two of them are the block's, three are not."""
    b, d11, d22, M1, M2 = 0.3241, 0.6088, 0.7609, 1.8569, 1.032
    # the printed numbers are one consistent set ...
    for printed, value in [(0.5324, b / d11), (0.1725, b**2 / d11), (0.9885, b / d11 * M1),
                           (0.4259, b / d22), (0.1380, b**2 / d22), (0.4396, b / d22 * M2)]:
        assert value == pytest.approx(printed, rel=6e-4)
    p = make_block("plant.leg_2link").p
    # ... whose thigh constants are the block's: l1 = b / (m2 a2), m1 a1 + m2 l1
    assert b / M2 == pytest.approx(p.l1, rel=5e-4)
    assert p.m1 * p.a1 + p.m2 * p.l1 == pytest.approx(M1, rel=2e-4)
    assert p.m1 * 0.14 + p.m2 * p.l1 == pytest.approx(M1, rel=2e-2)     # the text's rounded a1
    assert abs(p.m1 * 0.14 + p.m2 * p.l1 - M1) > 1e-2
    # ... but whose leg constants are not: m2 a2 = 1.032 (a2 = 0.298), and D11, D22 add
    # Winter's moments of inertia about the proximal joint (radii of gyration 0.540 l1
    # for the thigh) to the parallel-axis terms once more
    assert M2 / p.m2 == pytest.approx(0.2983, abs=1e-4)
    assert d22 / (p.I2 + p.m2 * p.a2**2) > 2.5
    assert d11 - p.m1 * p.a1**2 - p.m2 * p.l1**2 == pytest.approx(p.m1 * (0.540 * p.l1)**2, rel=5e-3)
    assert p.I1 == pytest.approx(p.m1 * (0.323 * p.l1)**2, rel=5e-3)   # I1 about the centre of mass


def test_block_reproduces_printed_eqs_16_17():
    """With parameters giving (16)-(17)'s constants, the block's accelerations are (16)-(17).

    The printed (15) swaps labels: (16) is th2'' with x1 = th2', x2 = th1', x3 = th1 - th2,
    x4 = th2; its 0.1745 is 0.1725 (b^2/D11, as in its own denominator).
    """
    n, g = 200, 9.8
    m1, m2 = 5.67, 3.46
    a2, l1 = 1.032 / m2, 0.3241 / 1.032
    a1 = (1.8569 - m2 * l1) / m1
    params = dict(m1=m1, m2=m2, a1=a1, a2=a2, l1=l1, I1=0.6088 - m1 * a1**2 - m2 * l1**2,
                  I2=0.7609 - m2 * a2**2, g=g)
    blk = make_block("plant.leg_2link", params)
    th1, th2 = _col(n, -0.6, 0.6), _col(n, -1.2, 0.3)
    x1, x2 = _col(n, -5, 5), _col(n, -5, 5)          # th2', th1'
    uk, ud = _col(n, -40, 40), _col(n, -30, 30)      # hip, knee torque
    xk, yk = _col(n, -8, 8), _col(n, -5, 5)
    d = _derivs(blk, np.hstack([th1, th2, x2, x1]), [uk, ud, xk, yk])
    x3, x4 = th1 - th2, th2
    c, s = np.cos(x3), np.sin(x3)
    dx1 = ((0.5324 * c * (uk - ud) - ud) - s * (x2**2 * 0.3241 + 0.1725 * c * x1**2)
           - 0.9885 * c * (xk * np.cos(x3 + x4) + yk * np.sin(x3 + x4) + g * np.sin(x3 + x4))
           + 1.032 * (np.cos(x4) * xk + np.sin(x4) * yk + np.sin(x4) * g)) / (0.1725 * c**2 - 0.7609)
    dx2 = ((-uk + ud * (1 + 0.4259 * c)) + s * (x1**2 * 0.3241 + 0.1380 * c * x2**2)
           + 1.8569 * (np.cos(x3 + x4) * xk + np.sin(x3 + x4) * yk + np.sin(x3 + x4) * g)
           - 0.4396 * c * (np.cos(x4) * xk + np.sin(x4) * yk + np.sin(x4) * g)) / (0.1380 * c**2 - 0.6088)
    for block_acc, printed in [(d[:, 3:4], dx1), (d[:, 2:3], dx2)]:
        scale = np.sqrt(np.mean(printed**2))
        assert np.max(np.abs(block_acc - printed)) < 1e-3 * scale     # measured 3e-4


def test_knee_swing_is_eq_25():
    n = 200
    blk = make_block("plant.knee_swing")
    x = np.hstack([_col(n, -1.2, 0.3), _col(n, -6, 6)])
    u = [_col(n, -30, 30), _col(n, -0.6, 0.6), _col(n, -4, 4), _col(n, -30, 30),
         _col(n, -8, 8), _col(n, -5, 5)]
    ud, th1, w1, al1, xk, yk = u
    x2 = x[:, 0:1]
    printed = (ud - 0.2797 * np.cos(th1 - x2) * al1 + 0.2797 * np.sin(th1 - x2) * w1**2
               - 0.8908 * (np.cos(x2) * xk + np.sin(x2) * yk + np.sin(x2) * 9.8)) / 0.2864
    d = _derivs(blk, x, u)
    assert np.max(np.abs(d[:, 1:2] - printed)) < 5e-4 * np.sqrt(np.mean(printed**2))  # 2e-4
    assert np.array_equal(d[:, 0:1], x[:, 1:2])


# ----------------------------------------------------------------------------- dynamics
def test_forward_then_inverse_round_trip_batched():
    n = 64
    params = _random_params(n)
    fwd, inv = make_block("plant.leg_2link", batch=n), make_block("dynamics.leg_2link_inverse", batch=n)
    batched(fwd, **{k: list(v) for k, v in params.items()})
    batched(inv, **{k: list(v) for k, v in params.items()})
    th, w = _col(n, -1.5, 1.5), _col(n, -6, 6)
    th2, w2 = _col(n, -1.5, 1.5), _col(n, -6, 6)
    u_h, u_k, ax, ay = _col(n, -50, 50), _col(n, -40, 40), _col(n, -8, 8), _col(n, -5, 5)
    d = _derivs(fwd, np.hstack([th, th2, w, w2]), [u_h, u_k, ax, ay])
    assert d.shape == (n, 4)
    back = inv.outputs(0.0, None, [th, w, d[:, 2:3], th2, w2, d[:, 3:4], ax, ay], inv.p)
    assert np.max(np.abs(back[0] - u_h)) < 1e-9
    assert np.max(np.abs(back[1] - u_k)) < 1e-9


def test_inverse_equals_newton_euler():
    """Torques of the block (paper's Lagrange form) = free-body diagrams, batched params."""
    n = 64
    params = _random_params(n)
    inv = make_block("dynamics.leg_2link_inverse", {"convention": "winter"}, batch=n)
    batched(inv, **{k: list(v) for k, v in params.items()})
    phi1, phi2 = _col(n, 0.8, 2.4), _col(n, 0.2, 2.4)      # Winter's A.3 angles
    w1, w2, al1, al2 = _col(n, -6, 6), _col(n, -6, 6), _col(n, -60, 60), _col(n, -90, 90)
    ax, ay = _col(n, -8, 8), _col(n, -5, 5)
    ref_h, ref_k = newton_euler(SimpleNamespace(**{k: v.reshape(-1, 1) for k, v in params.items()}),
                                phi1, w1, al1, phi2, w2, al2, ax, ay)
    u_h, u_k = inv.outputs(0.0, None, [phi1, w1, al1, phi2, w2, al2, ax, ay], inv.p)
    assert np.max(np.abs(u_k - ref_k)) < 1e-9
    assert np.max(np.abs(u_h - ref_h)) < 1e-9
    assert np.max(np.abs(ref_k)) > 10          # the comparison is not between zeros


def test_knee_swing_equals_newton_euler_and_eq_20_is_a_misprint():
    """The knee row with the thigh motion given: cos(theta_2), not eq. (20)'s cos(theta_1)."""
    n = 64
    blk = make_block("plant.knee_swing", {"convention": "winter"})
    p = SimpleNamespace(**SUBJECT)
    phi1, phi2 = _col(n, 0.8, 2.4), _col(n, 0.2, 2.4)
    w1, w2, al1, al2 = _col(n, -6, 6), _col(n, -6, 6), _col(n, -60, 60), _col(n, -90, 90)
    ax, ay = _col(n, -8, 8), _col(n, -5, 5)
    _, u_k = newton_euler(p, phi1, w1, al1, phi2, w2, al2, ax, ay)
    d = _derivs(blk, np.hstack([phi2 - np.pi / 2, w2]), [u_k, phi1, w1, al1, ax, ay])
    assert np.max(np.abs(d[:, 1:2] - al2)) < 1e-9
    # eq. (20) as printed: m2 a2 cos(theta_1) xh'' in place of cos(theta_2)
    th1, th2 = phi1 - np.pi / 2, phi2 - np.pi / 2
    wrong = al2 - p.m2 * p.a2 * (np.cos(th1) - np.cos(th2)) * ax / (p.I2 + p.m2 * p.a2**2)
    assert np.max(np.abs(wrong - al2)) > 1.0


def test_conventions_agree_and_outputs():
    leg = make_block("plant.leg_2link", {"convention": "winter", "thigh0": 1.9, "leg0": 1.2,
                                         "thigh_rate0": 0.5, "leg_rate0": -1.0})
    x0 = np.asarray(leg.initial_state(leg.p, 1))
    assert np.allclose(x0, [[1.9 - np.pi / 2, 1.2 - np.pi / 2, 0.5, -1.0]])
    y = leg.outputs(0.0, x0, [np.zeros((1, 1))] * 4, leg.p)
    assert np.allclose(np.hstack(y), [[1.9, 1.2, 0.5, -1.0, 0.7, 1.5]])
    a = make_block("dynamics.leg_2link_inverse")
    b = make_block("dynamics.leg_2link_inverse", {"convention": "winter"})
    u = [np.array([[v]]) for v in (0.3, 1.0, 5.0, -0.4, -2.0, 30.0, 2.0, -3.0)]
    ub = list(u)
    ub[0], ub[3] = u[0] + np.pi / 2, u[3] + np.pi / 2
    assert np.allclose(a.outputs(0, None, u, a.p), b.outputs(0, None, ub, b.p), atol=1e-12)


def test_bad_parameters_are_reported():
    from simwire.errors import DiagramError
    with pytest.raises(DiagramError, match="m2"):
        make_block("plant.knee_swing", {"m2": 0})
    with pytest.raises(DiagramError, match="convention"):
        make_block("plant.leg_2link", {"convention": "spong"})


# ----------------------------------------------------------------------------- Winter's data
def _winter(folder):
    with open(folder / "winter_knee_prosthesis_inputs.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    data = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "event"}
    data["event"] = [r["event"] for r in rows]
    return data


def _swing(data):
    """Frames from each toe-off (TOR) up to, not including, the next heel contact (HCR)."""
    swing, state = np.zeros(len(data["event"]), bool), False
    for i, event in enumerate(data["event"]):
        state = {"TOR": True, "HCR": False}.get(event, state)
        swing[i] = state
    return swing


@functools.lru_cache(maxsize=None)
def _run(name, **overrides):
    return simwire.simulate(DIAGRAMS / f"{name}.yaml", overrides=overrides or None)


def _frames(result, name):
    """A recorded signal at Winter's frames (every 10th step at h = T/10)."""
    every = int(round(T / float(result.meta["step"])))
    return result[name][::every]


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def test_event_frames(winter_dir):
    data = _winter(winter_dir)
    events = {i + 1: e for i, e in enumerate(data["event"]) if e}
    assert events == {1: "TOR", 28: "HCR", 70: "TOR", 97: "HCR"}
    assert np.allclose(data["time_s"], np.arange(106) / 69.9, atol=1.5e-3)
    swing, t = _swing(data), data["time_s"]
    assert swing.sum() == 27 + 27
    assert np.array_equal(swing, (t < 0.386) | ((t >= 0.987) & (t < 1.373)))


def test_forward_solution_follows_winter_in_swing_not_in_stance(winter_dir):
    data, r = _winter(winter_dir), _run("knee_torques")
    swing = _swing(data)
    knee, hip = _frames(r, "rec.knee_torque"), _frames(r, "rec.hip_torque")
    assert len(knee) == 106
    assert np.allclose(_frames(r, "rec.winter_knee"), data["leg_knee_moment_Nm"], atol=1e-9)
    d_knee, d_hip = knee - data["leg_knee_moment_Nm"], hip - data["thigh_hip_moment_Nm"]
    # swing: 1.43 N m (knee) and 2.03 N m (hip) RMS, against moments of 8.0 and 11.2 N m RMS
    assert _rms(d_knee[swing]) < 1.5
    assert _rms(d_hip[swing]) < 2.1
    assert _rms(d_knee[swing]) < 0.2 * _rms(data["leg_knee_moment_Nm"][swing])
    assert _rms(d_hip[swing]) < 0.2 * _rms(data["thigh_hip_moment_Nm"][swing])
    # stance: no ground reaction in the model, 15.4 and 15.0 N m RMS apart
    assert _rms(d_knee[~swing]) > 12
    assert _rms(d_hip[~swing]) > 12
    # the peak at heel contact (Winter -33.8 N m at HCR, frame 28) is absent from the model
    assert abs(d_knee[27]) > 25


def test_inverse_solution_reproduces_winters_angles(winter_dir):
    data, r = _winter(winter_dir), _run("knee_inverse")
    err = {seg: np.degrees(_frames(r, f"rec.{seg}")) - data[f"{seg}_theta_deg"] for seg in ("thigh", "leg")}
    err["knee"] = err["thigh"] - err["leg"]
    # max 1.27 deg (thigh), 1.35 deg (leg), 2.21 deg (knee) over the 1.5 s; mean 0.52, 0.72
    assert np.max(np.abs(err["thigh"])) < 1.35
    assert np.max(np.abs(err["leg"])) < 1.45
    assert np.max(np.abs(err["knee"])) < 2.3
    assert np.mean(np.abs(err["thigh"])) < 0.6 and np.mean(np.abs(err["leg"])) < 0.8
    # Winter's alpha integrated twice drifts from his theta by more than this (5.7 deg leg)
    h = T
    al, w, th = data["leg_alpha_radps2"], data["leg_omega_radps"], np.radians(data["leg_theta_deg"])
    drift = [th[0]]
    w_int = w[0]
    for k in range(105):
        drift.append(drift[-1] + h * w_int + h * h / 6 * (2 * al[k] + al[k + 1]))
        w_int += h * (al[k] + al[k + 1]) / 2
    assert np.max(np.abs(np.degrees(np.array(drift) - th))) > 4 * np.max(np.abs(err["leg"]))


def _direct_pd_loop(data, delayed_linear=True, n=10):
    """The PD knee loop written out: eq. (25) printed numbers, RK4 with n steps per frame."""
    th1 = np.radians(data["thigh_theta_deg"] - 90)
    tab = [th1, data["thigh_omega_radps"], data["thigh_alpha_radps2"], data["hip_ax_mps2"],
           data["hip_ay_mps2"]]
    t_tab = np.arange(106) * T
    ref = th1 - np.radians(data["knee_theta_deg"])

    def f(t, x, u):
        a1, b1, c1, xk, yk = (np.interp(t, t_tab, c) for c in tab)
        acc = (u - 0.2797 * np.cos(a1 - x[0]) * c1 + 0.2797 * np.sin(a1 - x[0]) * b1**2
               - 0.8908 * (np.cos(x[0]) * xk + np.sin(x[0]) * yk + np.sin(x[0]) * 9.8)) / 0.2864
        return np.array([x[1], acc])

    x = np.array([ref[0], data["thigh_omega_radps"][0] - data["knee_omega_radps"][0]])
    e_prev = u_prev = 0.0
    angles, h = [x[0]], T / n
    for k in range(105):
        e = ref[k] - x[0]
        u_k = 314 * e + 8 * (e - e_prev) / T
        for j in range(n):
            t = k * T + j * h
            torque = ((lambda s: u_prev + (s - k * T) / T * (u_k - u_prev)) if delayed_linear
                      else (lambda s: u_k))
            k1 = f(t, x, torque(t))
            k2 = f(t + h / 2, x + h / 2 * k1, torque(t + h / 2))
            k3 = f(t + h / 2, x + h / 2 * k2, torque(t + h / 2))
            k4 = f(t + h, x + h * k3, torque(t + h))
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        e_prev, u_prev = e, u_k
        angles.append(x[0])
    return np.abs(np.array(angles) - ref).mean()


@pytest.mark.parametrize("F, measured", [(1, 0.019143), (0, 0.016625)])
def test_pd_tracking_mae_and_the_readings_of_the_papers_0_0192(winter_dir, F, measured):
    """Mean absolute knee error over the 106 frames, in rad, against a direct loop.

    What is known: simwire's loop equals the loop written out here from eq. (25)'s printed
    coefficients, MAE 0.01914 rad = 1.097 deg with the torque run linearly from u[k-1] to
    u[k] (F = 1) and 0.01663 rad = 0.953 deg with a zero-order hold (F = 0).  The paper
    prints "0.0192 deg".  Reading it as rad is an inference (simwire's, see the knee
    report): it agrees within 1 % under F = 1 only, so it depends on the hold model; as
    printed (deg) it is 50-57 times smaller than either loop's error.
    """
    data, r = _winter(winter_dir), _run("knee_pd", F=F)
    err = _frames(r, "rec.knee") - _frames(r, "rec.knee_ref")
    assert np.allclose(np.degrees(_frames(r, "rec.knee_ref")), data["knee_theta_deg"], atol=1e-9)
    mae = np.abs(err).mean()
    # the printed coefficients are 4-digit roundings (rel 3e-4), hence rel 5e-4
    assert mae == pytest.approx(_direct_pd_loop(data, delayed_linear=bool(F)), rel=5e-4)
    assert mae == pytest.approx(measured, rel=1e-3)
    # the readings of the paper's 0.0192: as rad, close under F = 1 and 13 % off under
    # F = 0; as deg (as printed) far from both
    assert (abs(mae / 0.0192 - 1) < 0.01) == bool(F)
    assert np.degrees(mae) > 45 * 0.0192             # 57 x (F = 1), 50 x (F = 0)


def test_batch_of_leg_parameters_matches_single_runs(winter_dir):
    batch = simwire.simulate(DIAGRAMS / "knee_inverse.yaml", sweep=["leg.a2=[0.2575, 0.27]"])
    single = _run("knee_inverse", **{"leg.a2": 0.27})
    assert batch.signal("rec.leg").shape[1] == 2
    assert np.max(np.abs(batch.signal("rec.leg")[:, 0, 0] - _run("knee_inverse")["rec.leg"])) < 1e-12
    assert np.max(np.abs(batch.signal("rec.leg")[:, 1, 0] - single["rec.leg"])) < 1e-12
    assert np.max(np.abs(single["rec.leg"] - _run("knee_inverse")["rec.leg"])) > 1e-3
