"""Independent reference implementations for the exoskeleton tests (numpy, no simwire).

The thesis's parameters are written here from the thesis itself (Table 3.2, appendices A
and E), not read from diagrams/models/exo_arm.yaml, so the tests also check that file.  Kinematics
is a plain product of elementary homogeneous transforms; dynamics is Craig's recursive
Newton-Euler algorithm written out numerically (outward velocities/accelerations, inward
forces), and energies come from the same velocity recursion.
"""

from __future__ import annotations

import numpy as np

G = 9.81
# Table 3.2 / appendix A (m): alpha_{i-1}, a_{i-1}, d_i, theta offset, extra z shift k
ALPHA = [0.0, -np.pi / 2, -np.pi / 2, 0.0]
A = [0.0, 0.0, 0.3352, 0.2248]
D = [0.0, 0.070, -0.0198, 0.0]
OFFSET = [0.0, np.pi / 2, 0.0, 0.0]
K = [0.0, -0.075, 0.0, 0.0]
# appendix E, centres of mass mapped to the DH frames as eqs. 3.43, 3.52, 3.62 do
MASS = [0.294, 0.284, 0.149, 0.0]
COM = [np.array([0.02360367, 0.05568153, 0.01915990]),
       np.array([0.16009659, -0.01885291, 0.00005020]),
       np.array([0.09429, -0.00036729, 0.0]),
       np.zeros(3)]
INERTIA = [np.diag([0.0003357, 0.000257, 0.000254]), np.diag([0.000031, 0.00308, 0.0031]),
           np.diag([0.0000124, 0.00059, 0.00058]), np.zeros((3, 3))]


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def link(i, qi):
    """``T(i-1, i)`` of row ``i`` (0-based) as a product of elementary transforms."""
    return trans(z=K[i]) @ rot_x(ALPHA[i]) @ trans(x=A[i]) @ rot_z(OFFSET[i] + qi) @ trans(z=D[i])


def frames(q):
    """``T(0, i)`` for i = 1..4 (the 4th is the end-effector frame, theta4 = 0)."""
    T, out = np.eye(4), []
    for i, qi in enumerate(list(q) + [0.0]):
        T = T @ link(i, qi)
        out.append(T)
    return out


def end_effector_mm(q):
    return frames(q)[-1][:3, 3] * 1000.0


def thesis_eq_3_12_mm(q):
    """Px, Py, Pz of the thesis's eq. (3.12), written with its own symbols: d3 = 19.8 mm
    (the sign is in eq. 3.9's matrix), k = 75 mm, a2 = 335.2 mm, a3 = 224.8 mm."""
    a2, a3, d2, d3, k = 335.2, 224.8, 70.0, 19.8, 75.0
    s1, c1, s2, c2, s3, c3 = np.sin(q[0]), np.cos(q[0]), np.sin(q[1]), np.cos(q[1]), np.sin(q[2]), np.cos(q[2])
    px = a3 * (s1 * s3 - c1 * c3 * s2) - d2 * s1 + d3 * c1 * c2 - a2 * c1 * s2
    py = d2 * c1 - a3 * (c1 * s3 + c3 * s1 * s2) + d3 * c2 * s1 - a2 * s1 * s2
    pz = -k - a2 * c2 - d3 * s2 - a3 * c2 * c3
    return np.array([px, py, pz])


def rnea(q, qd, qdd, g=(0.0, 0.0, -G)):
    """Joint torques by the recursive Newton-Euler equations (Craig eqs. 6.45-6.53)."""
    z = np.array([0.0, 0.0, 1.0])
    qs, qds, qdds = list(q) + [0.0], list(qd) + [0.0], list(qdd) + [0.0]
    w, wd, vd = np.zeros(3), np.zeros(3), -np.asarray(g, dtype=float)
    Rs, ps, F, N = [], [], [], []
    for i in range(4):
        T = link(i, qs[i])
        R, p = T[:3, :3], T[:3, 3]
        joint = i < 3
        w_new = R.T @ w + (qds[i] * z if joint else 0)
        wd_new = R.T @ wd + (np.cross(R.T @ w, qds[i] * z) + qdds[i] * z if joint else 0)
        vd = R.T @ (np.cross(wd, p) + np.cross(w, np.cross(w, p)) + vd)
        w, wd = w_new, wd_new
        vc = np.cross(wd, COM[i]) + np.cross(w, np.cross(w, COM[i])) + vd
        F.append(MASS[i] * vc)
        N.append(INERTIA[i] @ wd + np.cross(w, INERTIA[i] @ w))
        Rs.append(R)
        ps.append(p)
    f, n, tau = np.zeros(3), np.zeros(3), np.zeros(3)
    for i in reversed(range(4)):
        if i < 3:
            R1, p1 = Rs[i + 1], ps[i + 1]
            n = N[i] + R1 @ n + np.cross(COM[i], F[i]) + np.cross(p1, R1 @ f)
            f = R1 @ f + F[i]
            tau[i] = n[2]
        else:
            f, n = F[i], N[i] + np.cross(COM[i], F[i])
    return tau


def mass_matrix(q):
    """``M(q)`` column by column: torques for a unit acceleration without gravity."""
    return np.column_stack([rnea(q, np.zeros(3), e, g=(0, 0, 0)) for e in np.eye(3)])


def energy(q, qd):
    """Kinetic + potential energy (J) from the outward velocity recursion."""
    z = np.array([0.0, 0.0, 1.0])
    w, v, T0 = np.zeros(3), np.zeros(3), np.eye(4)
    kinetic = potential = 0.0
    for i, (qi, qdi) in enumerate(zip(list(q) + [0.0], list(qd) + [0.0])):
        T = link(i, qi)
        R, p = T[:3, :3], T[:3, 3]
        v = R.T @ (v + np.cross(w, p))
        w = R.T @ w + qdi * z
        T0 = T0 @ T
        vc = v + np.cross(w, COM[i])
        kinetic += 0.5 * MASS[i] * vc @ vc + 0.5 * w @ INERTIA[i] @ w
        potential += MASS[i] * G * (T0 @ np.append(COM[i], 1.0))[2]
    return kinetic + potential
