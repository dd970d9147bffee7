"""Regressors of the adaptive BLDC controller (seed 000) against hand-written equations.

The reference side of every check is written here from the paper's equations (66)-(70),
(9)-(12), (27), (32), (36), (41), (44) in plain numpy, independent of the sympy
derivation under test; dI_ac/dt is a central finite difference along the true dynamics.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from simwire.blocks import _planar_model as pm

L1 = L2 = 0.127
P = np.array(pm.PAPER_P)
LA, LB, R, NP = np.array([3.6e-3, 0.36e-3]), np.array([27.9e-3, 2.79e-3]), np.array([1.5587, 0.5587]), np.array([2.0, 2.0])
KT2 = np.sqrt(1.5 * NP * 0.5)
KT1 = NP * (LB - LA)
KR, KE, KA = np.array([4.0, 3.0]), np.array([3.0, 2.0]), 1.0


# ----------------------------------------------------------------------------- reference
def fk(q):
    return np.array([L1 * np.cos(q[0]) + L2 * np.cos(q[0] + q[1]), L1 * np.sin(q[0]) + L2 * np.sin(q[0] + q[1])])


def jac(q):
    s1, c1, s12, c12 = np.sin(q[0]), np.cos(q[0]), np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12]])


def jac_dot(q, a):
    s1, c1, s12, c12 = np.sin(q[0]), np.cos(q[0]), np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    w1, w12 = a[0], a[0] + a[1]
    return np.array([[-L1 * c1 * w1 - L2 * c12 * w12, -L2 * c12 * w12],
                     [-L1 * s1 * w1 - L2 * s12 * w12, -L2 * s12 * w12]])


def W(q, a):
    """d/dt J^-1 along qdot = a: -J^-1 Jdot J^-1."""
    Ji = np.linalg.inv(jac(q))
    return -Ji @ jac_dot(q, a) @ Ji


def mass(q, p=P):
    c2 = np.cos(q[1])
    return np.array([[p[0] + 2 * p[2] * c2, p[1] + p[2] * c2], [p[1] + p[2] * c2, p[1]]])


def vm(q, qd, p=P):  # (69) with the sign of (2,1) fixed
    s2 = np.sin(q[1])
    return np.array([[-p[2] * s2 * qd[1], -p[2] * s2 * (qd[0] + qd[1])], [p[2] * s2 * qd[0], 0.0]])


def fd(p=P):
    return np.diag(p[3:5])


def yr_rhs(q, x1, x2, p=P):
    """Right side of (32) with xdd_d in the M J^-1 term."""
    Ji = np.linalg.inv(jac(q))
    a = Ji @ x1
    M = mass(q, p)
    return M @ W(q, a) @ x1 + M @ Ji @ x2 + vm(q, a, p) @ a + fd(p) @ a


def i_ac(q, qd, xd, x1, x2, thd_hat):
    """(36) with Y_r thd_hat evaluated as the right side of (32) at p = thd_hat (linear)."""
    J = jac(q)
    e = xd - fk(q)
    r = np.linalg.solve(J, x1 + KE * e) - qd
    return (KR * r + J.T @ e + KA * (e @ e) * r + yr_rhs(q, x1, x2, thd_hat)) / KT2, e, r


def random_state(rng):
    q = np.array([rng.uniform(-1, 1), rng.uniform(0.6, 2.4)])   # away from sin(q2) = 0
    return dict(q=q, qd=rng.normal(0, 0.5, 2), ia=rng.normal(0, 0.3, 2), ib=rng.normal(0, 0.3, 2),
                xd=[fk(q) + rng.normal(0, 0.01, 2)] + [rng.normal(0, 0.05, 2) for _ in range(3)],
                thd=rng.normal(1, 0.5, 5))


@pytest.fixture(scope="module")
def reg():
    return pm.derive_regressors(pm.two_link_model(L1, L2))


_LAMBDAS = {}


def evaluate(expr_list, args, values):
    key = (id(expr_list), tuple(args))
    if key not in _LAMBDAS:
        _LAMBDAS[key] = sp.lambdify(args, list(expr_list), "math", cse=True, docstring_limit=0)
    return np.array(_LAMBDAS[key](*values), dtype=float)


def rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300)


def test_parameter_vectors_are_the_minimal_sets(reg):
    p = sp.symbols("p1:6", real=True)
    assert reg.Yr.theta == p
    assert [sp.expand(t) for t in reg.m.theta] == [sp.expand(p[0] * p[1] - p[1] ** 2), p[2] ** 2]
    assert len(reg.Ya.theta) == 12
    args = reg.args_a
    assert pm.regressor_rank(reg.Ya, args) == 12  # minimal: the columns are independent


def test_yr_theta_is_eq32(reg):
    rng = np.random.default_rng(5)
    S = reg.sym
    args = reg.model.q + S.xd[1] + S.xd[2]
    for _ in range(20):
        s = random_state(rng)
        Yr = evaluate(reg.Yr.matrix, args, [*s["q"], *s["xd"][1], *s["xd"][2]]).reshape(2, 5)
        assert rel(Yr @ P, yr_rhs(s["q"], s["xd"][1], s["xd"][2])) < 1e-8


def test_m_theta_is_det_m(reg):
    rng = np.random.default_rng(6)
    theta_m = [float(t.subs(dict(zip(reg.model.params, P)))) for t in reg.m.theta]
    for _ in range(20):
        q = rng.uniform(-3, 3, 2)
        m = evaluate(reg.m.matrix, reg.model.q, q)
        assert rel(m @ theta_m, np.linalg.det(mass(q))) < 1e-12


def test_ya_theta_is_eq44_with_finite_difference(reg):
    rng = np.random.default_rng(7)
    theta_a = np.array([float(t.subs(dict(zip(reg.model.params, P)))) for t in reg.Ya.theta])
    gd = rng.uniform(0.5, 2.0, 5)   # a non-identity adaptation gain: thd' = Gd Yr^T r
    S = reg.sym
    args_yr = reg.model.q + S.xd[1] + S.xd[2]
    for _ in range(10):
        s = random_state(rng)
        q, qd, ia, ib, xd, thd = s["q"], s["qd"], s["ia"], s["ib"], s["xd"], s["thd"]
        Iac, e, r = i_ac(q, qd, xd[0], xd[1], xd[2], thd)
        eta = Iac - ia
        Yr = evaluate(reg.Yr.matrix, args_yr, [*q, *xd[1], *xd[2]]).reshape(2, 5)
        thd_dot = gd * (Yr.T @ r)
        # true joint acceleration from (17) with the BLDC torque
        tau = (KT1 * ib + KT2) * ia
        qdd = np.linalg.solve(mass(q), tau - vm(q, qd) @ qd - fd() @ qd)
        # dI_ac/dt: central difference along (q, qd, x_d, thd) moving with their derivatives
        def along(d):
            return i_ac(q + d * qd + 0.5 * d * d * qdd, qd + d * qdd,
                        xd[0] + d * xd[1] + 0.5 * d * d * xd[2], xd[1] + d * xd[2] + 0.5 * d * d * xd[3],
                        xd[2] + d * xd[3], thd + d * thd_dot)[0]
        d = 1e-5
        dIac = (along(d) - along(-d)) / (2 * d)
        h = np.linalg.det(mass(q))
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        hdot = 2 * P[2] ** 2 * c2 * s2 * qd[1]
        rhs44 = h * LA * dIac + h * (R * ia + NP * LB * ib * qd + KT2 * qd) + 0.5 * hdot * LA * eta
        values = [*q, *qd, *ia, *ib, *xd[0], *xd[1], *xd[2], *xd[3], *thd, *thd_dot, *eta,
                  *LA, *LB, *R, *NP, *KT2, *KR, *KE, KA]
        Ya = evaluate(reg.Ya.matrix, reg.args_a, values).reshape(2, 12)
        # the difference quotient carries ~1e-10 relative truncation and rounding error
        assert rel(Ya @ theta_a, rhs44) < 1e-8


def test_skew_symmetry_of_corrected_coriolis():
    """Property (19) holds with +p3 s2 qd1 in V_m(2,1) and fails with the printed sign."""
    model = pm.two_link_model()
    q, qd = sp.Matrix(model.q), sp.Matrix(model.qd)
    Mdot = sum((model.inertia.diff(q[i]) * qd[i] for i in range(2)), sp.zeros(2, 2))
    N = Mdot - 2 * model.coriolis
    assert sp.simplify(N + N.T) == sp.zeros(2, 2)
    printed = model.coriolis.copy()
    printed[1, 0] = -printed[1, 0]
    Np = Mdot - 2 * printed
    assert sp.simplify(Np + Np.T) != sp.zeros(2, 2)


def test_compiled_functions_match_the_reference():
    """The C (or numpy) functions the blocks call agree with the hand-written equations."""
    f = pm.fast(pm.two_link_model(L1, L2))
    rng = np.random.default_rng(8)
    s = random_state(rng)
    q, qd, ia, xd, thd = s["q"], s["qd"], s["ia"], s["xd"], s["thd"]
    inp = np.array([[*q, *qd, *ia, *xd[0], *xd[1], *xd[2], *thd, *KT2, *KR, *KE, KA]])
    out = f.stage_r(inp)[0]
    Iac, e, r = i_ac(q, qd, xd[0], xd[1], xd[2], thd)
    assert rel(out[:2], e) < 1e-12 and rel(out[2:4], r) < 1e-10
    assert rel(out[-2:], Iac) < 1e-10
    tau = np.array([0.3, -0.2])
    pl = f.plant(np.array([[*q, *qd, *tau, *P]]))[0]
    qdd = np.linalg.solve(mass(q), tau - vm(q, qd) @ qd - fd() @ qd)
    assert rel(pl[:2], qdd) < 1e-12 and rel(pl[2:], fk(q)) < 1e-12
