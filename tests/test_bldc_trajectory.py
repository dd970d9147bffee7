"""Whole trajectories of seed 000's closed loop against an independent integration.

The reference below is the paper's closed loop written out again in numpy: the arm (66)-(70)
(``M``, ``V_m`` with ``+p3 s2 qdot1`` in entry (2,1), ``F_d``), the BLDC motors (9)-(12)
with their back-EMF term ``K_T2 qdot``, the torque ``(K_T1 I_B + K_T2) I_a``, the errors
(25), (27), the intermediate current (36), the voltages (46), (50), the update laws (37),
(47), (48), the trajectory (75) differentiated by sympy here, and the classical RK4 stages.
Only the regressor matrices ``Y_r``, ``Y_a`` and ``m`` come from simwire (its compiled
sympy derivation, :func:`simwire.blocks._planar_model.fast`; their own tests are in
test_bldc_regressors.py).  The diagram ``bldc_adaptive`` must follow the reference step by
step, on the native engine and on the Python master.

Tolerance: both sides take the same RK4 steps of the same equations, so they differ by
rounding only (operation order, C versus numpy, simwire's sin/cos within 1 ulp).  The loop
is stable and the horizon short, so rounding stays near 1e-15 of each signal's peak (measured:
at most 2e-15 on either engine); the tests allow ``RTOL = 1e-9`` of the peak, room for a
reordered C build.  A wrong sign in any physical term or a wrong RK4 weight moves the
trajectories by far more (a flipped Coriolis matrix by 8e-4 of qdot's peak; the smallest, the
``N_p L_b I_B qdot`` cross term and the ``K_T1`` torque term, by 2.5e-5): :func:`test_the_tolerance_separates_wrong_physics`
flips, in the reference itself, the Coriolis term, the back-EMF term, the ``N_p L_b I_B
qdot`` and ``N_p L_a I_A qdot`` cross terms, the friction, the ``K_T1`` torque term and one
RK4 weight, and checks that each moves some signal by more than 1000 ``RTOL``.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from simwire.blocks._planar_model import fast, two_link_model
from simwire.compiler import compile
from simwire.diagram import find_diagram, load_diagram

H, STOP = 1e-4, 0.1          # 1000 RK4 steps: a few seconds on the Python master
RTOL = 1e-9                  # of each signal's peak (see the module docstring)

# seed 000 Sec. 3: arm (68)-(70), motors (71)-(74), gains (76)-(78); KB = 0.5 (not in the paper)
P = np.array([3.473, 0.193, 0.242, 5.3, 1.1])
L1 = L2 = 0.127
LA, LB = np.array([3.6e-3, 0.36e-3]), np.array([27.9e-3, 2.79e-3])
R, NP, KB = np.array([1.5587, 0.5587]), np.array([2.0, 2.0]), np.array([0.5, 0.5])
KR, KE, KA = np.array([4.0, 3.0]), np.array([3.0, 2.0]), 1.0


def trajectory():
    """(75) with its parenthesis restored and its three derivatives, by sympy."""
    t = sp.Symbol("t", real=True)
    smooth = 1 - sp.exp(-sp.Rational(1, 100) * t**3)
    xd = sp.Matrix([0.12 + smooth * 0.01 * sp.cos(0.05 * t), 0.12 + smooth * 0.01 * sp.sin(0.1 * t)])
    derivs = [xd, xd.diff(t), xd.diff(t, 2), xd.diff(t, 3)]
    fn = sp.lambdify(t, [list(d) for d in derivs], "math")
    return lambda tt: [np.array(v, dtype=float) for v in fn(tt)]


def reference(stop=STOP, h=H, flip=()):
    """RK4 of the closed loop; ``flip`` names terms whose sign is reversed (or the RK4
    weight changed), to show that the comparison sees them.  Returns arrays over the
    steps: q, qdot, Ia, Ib, Va, Vb, e, theta (the controller's estimates)."""
    f = fast(two_link_model(L1, L2))
    pd, pm, pa = f.pd, f.pm, f.pa
    sign = {k: (-1.0 if k in flip else 1.0) for k in ("coriolis", "emf", "cross_a", "cross_b", "friction", "kt1")}
    KT1 = NP * (LB - LA)
    KT2 = np.sqrt(1.5 * NP * KB)
    xd_of = trajectory()
    p1, p2, p3, p4, p5 = P

    def closed_loop(t, s):
        q, qd, ia, ib = s[0:2], s[2:4], s[4:6], s[6:8]
        thd, thm, tha = s[8:8 + pd], s[8 + pd:8 + pd + pm], s[8 + pd + pm:]
        xd = xd_of(t)
        c1, s1, c2, s2 = np.cos(q[0]), np.sin(q[0]), np.cos(q[1]), np.sin(q[1])
        c12, s12 = np.cos(q[0] + q[1]), np.sin(q[0] + q[1])
        x = np.array([L1 * c1 + L2 * c12, L1 * s1 + L2 * s12])                       # (66)
        J = np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12]])  # (67)
        e = xd[0] - x                                                               # (25)
        r = np.linalg.solve(J, xd[1] + KE * e) - qd                                 # (27)
        # Y_r from simwire's regressor functions (the rest of stage_r's outputs unused)
        o = f.stage_r(np.concatenate([q, qd, ia, *xd[:3], thd, KT2, KR, KE, [KA]])[None])[0]
        Yr = o[4:4 + 2 * pd].reshape(2, pd)
        iac = (KR * r + J.T @ e + KA * (e @ e) * r + Yr @ thd) / KT2                # (36)
        eta = iac - ia                                                              # (35)
        thd_dot = Yr.T @ r                                                          # (37)
        oa = f.stage_a(np.concatenate([q, qd, ia, ib, *xd, thd, thd_dot, eta, LA, LB, R, NP, KT2,
                                       KR, KE, [KA]])[None])[0]
        Ya, m = oa[:2 * pa].reshape(2, pa), oa[2 * pa:]
        h_hat = m @ thm
        assert h_hat > 1e-3          # the projection of (47) stays inactive on this horizon
        va = (Ya @ tha + KT2 * r) / h_hat                                           # (46)
        vb = R * ib - NP * LA * ia * qd + KT1 * ia * r                              # (50)
        thm_dot = -m * (va @ eta)                                                   # (47)
        tha_dot = Ya.T @ eta                                                        # (48)
        tau = (sign["kt1"] * KT1 * ib + KT2) * ia                                   # (17)
        M = np.array([[p1 + 2 * p3 * c2, p2 + p3 * c2], [p2 + p3 * c2, p2]])        # (68)
        Vm = sign["coriolis"] * np.array([[-p3 * s2 * qd[1], -p3 * s2 * (qd[0] + qd[1])],
                                          [p3 * s2 * qd[0], 0.0]])                  # (69)
        qdd = np.linalg.solve(M, tau - Vm @ qd - sign["friction"] * np.array([p4, p5]) * qd)  # (17), (70)
        dia = (va - R * ia - sign["cross_a"] * NP * LB * ib * qd - sign["emf"] * KT2 * qd) / LA  # (9)
        dib = (vb - R * ib + sign["cross_b"] * NP * LA * ia * qd) / LB             # (10)
        ds = np.concatenate([qd, qdd, dia, dib, thd_dot, thm_dot, tha_dot])
        return ds, np.concatenate([va, vb, e])

    s = np.zeros(8 + pd + pm + pa)
    s[1] = np.pi / 2                                   # q(0) = (0, pi/2), Sec. 3
    s[8 + pd:8 + pd + pm] = 1.0                        # theta_m(0) = (1, 1)
    w = (1.0, 2.0, 2.0, 1.0) if "rk4" not in flip else (1.0, 2.0, 2.1, 1.0)
    n = int(round(stop / h))
    states, outs = [], []
    for k in range(n + 1):
        t = k * h
        k1, out = closed_loop(t, s)
        states.append(s.copy())
        outs.append(out)
        if k == n:
            break
        k2, _ = closed_loop(t + h / 2, s + h / 2 * k1)
        k3, _ = closed_loop(t + h / 2, s + h / 2 * k2)
        k4, _ = closed_loop(t + h, s + h * k3)
        s = s + h / 6 * (w[0] * k1 + w[1] * k2 + w[2] * k3 + w[3] * k4)
    S, O = np.array(states), np.array(outs)
    return {"q": S[:, 0:2], "qdot": S[:, 2:4], "Ia": S[:, 4:6], "Ib": S[:, 6:8], "theta": S[:, 8:],
            "Va": O[:, 0:2], "Vb": O[:, 2:4], "e": O[:, 4:6]}


@pytest.fixture(scope="module")
def ref():
    return reference()


def simwire_run(engine):
    d = load_diagram(find_diagram("bldc_adaptive"), overrides={"time.step": H, "time.stop": STOP})
    model = compile(d, engine=engine)
    res = model.run(record_every=1, states=True)
    assert res.meta["engine"] == engine and res.completed
    return {"q": res["rec.q"], "qdot": res["rec.qdot"], "Ia": res["rec.Ia"], "Ib": res["rec.Ib"],
            "theta": res["ctrl.x"], "Va": res["rec.Va"], "Vb": res["rec.Vb"], "e": res["rec.e"]}


def worst(a, b) -> dict:
    """Per signal: the largest difference over the whole run, relative to the signal's peak."""
    return {k: float(np.max(np.abs(a[k] - b[k])) / np.max(np.abs(b[k]))) for k in b}


@pytest.mark.parametrize("engine", ["native", "python"])
def test_closed_loop_follows_the_independent_integration(engine, ref):
    sim = simwire_run(engine)
    for k in ref:
        assert sim[k].shape == ref[k].shape, k
    # every signal moves: the comparison is not of constants (the currents and voltages
    # start at 0, the estimates adapt, the arm moves by milliradians at least)
    assert all(np.ptp(ref[k]) > 1e-6 for k in ("q", "qdot", "Ia", "Ib", "Va", "Vb", "e"))
    bad = {k: v for k, v in worst(sim, ref).items() if not v <= RTOL}
    assert not bad, f"{engine}: signals off the reference (relative to their peaks): {bad}"


def test_the_tolerance_separates_wrong_physics(ref):
    """Each wrong sign (or RK4 weight) moves some signal by > 1000 RTOL within the horizon,
    so the comparison above cannot pass with any of them."""
    for term in ("coriolis", "emf", "cross_a", "cross_b", "friction", "kt1", "rk4"):
        moved = max(worst(reference(flip=(term,)), ref).values())
        assert moved > 1e3 * RTOL, (term, moved)
