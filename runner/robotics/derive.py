"""Symbolic kinematics and dynamics of a serial manipulator (sympy), derived once.

From an :class:`~simwire.robotics.spec.ArmSpec` this builds sympy expressions in the
joint variables ``q``, rates ``qd``, accelerations ``qdd`` and the gravity vector ``g``
(a symbol, so that changing gravity needs no new derivation):

- forward kinematics: every frame's pose ``T(0, i)`` and the end-effector Jacobian;
- Lagrange's equations: the mass matrix ``M(q) = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_i
  R_i^T Jw_i`` (thesis eq. 3.31), the Coriolis/centrifugal matrix from the Christoffel
  symbols ``C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k`` (the choice
  that makes ``Mdot - 2C`` skew-symmetric) and the gravity torques ``G = dV/dq`` with
  ``V = -sum_i m_i g . p_ci`` (eq. 3.33);
- the joint torques ``M qdd + C qd + G`` computed by the recursive Newton-Euler
  equations (Craig, eqs. 6.45-6.53) instead of the expanded product: the same torques
  in about a third of the operations, which matters for the inverse-dynamics block on
  the hot path.  The tests check both against an independent numeric Newton-Euler
  implementation.

Parameters enter as numbers (so that zero offsets vanish from the expressions); angles
that are multiples of pi/12 become exact (``cos(-pi/2) = 0``), other values become
17-digit floats, which print back to the same double.  No ``simplify``: common
subexpression elimination (:mod:`simwire.robotics.codegen`) keeps the generated code
small and the derivation takes a few seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

from simwire.extras import require

from .spec import ArmSpec

#: what sympy is for here, in the one line said when it is missing
SYMBOLIC_FEATURE = "the robot arm models: robot YAML files and the serial_* blocks"
sp = require("sympy", SYMBOLIC_FEATURE)


@dataclass
class Function:
    """A function to generate: argument groups of symbols, flat outputs and their shape."""

    name: str
    args: list          # [(argument name, [symbols]), ...]
    outputs: list       # flat list of sympy expressions
    shape: tuple        # shape of one evaluation's output


def _angle(x: float):
    """An exact multiple of pi where ``x`` is one (denominator up to 24), else a float."""
    ratio = Fraction(x / math.pi).limit_denominator(24)
    if abs(float(ratio) * math.pi - x) <= 1e-12 * max(1.0, abs(x)):
        return sp.pi * sp.Rational(ratio.numerator, ratio.denominator)
    return sp.Float(x, 17)


def _num(x: float):
    return sp.Integer(0) if x == 0 else sp.Float(x, 17)


def _link_transform(frame, var):
    """``Trans_z(k) Rot_x(alpha) Trans_x(a) Rot_z(theta) Trans_z(d)`` as a sympy matrix."""
    alpha = _angle(frame.alpha)
    theta = _angle(frame.theta) + (var if frame.joint == "revolute" else 0)
    d = _num(frame.d) + (var if frame.joint == "prismatic" else 0)
    ca, sa, ct, st = sp.cos(alpha), sp.sin(alpha), sp.cos(theta), sp.sin(theta)
    a, k = _num(frame.a), _num(frame.k)
    return sp.Matrix([[ct, -st, 0, a],
                      [st * ca, ct * ca, -sa, -sa * d],
                      [st * sa, ct * sa, ca, ca * d + k],
                      [0, 0, 0, 1]])


class Derivation:
    """Symbolic model of one :class:`ArmSpec`; :meth:`functions` lists what to generate."""

    def __init__(self, spec: ArmSpec):
        self.spec = spec
        n = spec.n
        self.q = list(sp.symbols(f"q0:{n}"))
        self.qd = list(sp.symbols(f"qd0:{n}"))
        self.qdd = list(sp.symbols(f"qdd0:{n}"))
        self.g = list(sp.symbols("g0:3"))
        self._kinematics()

    # ------------------------------------------------------------------ kinematics
    def _kinematics(self):
        """Link transforms, frame poses ``T(0, i)`` and which joints move each frame."""
        self.links, self.poses, self.moved_by = [], [], []
        T, j = sp.eye(4), 0
        for frame in self.spec.frames:
            var = None
            if frame.joint != "fixed":
                var, j = self.q[j], j + 1
            A = _link_transform(frame, var)
            self.links.append(A)
            T = T * A
            self.poses.append(T)
            self.moved_by.append(j)          # joints 0 .. j-1 move this frame

    def _axes(self):
        """Each joint's axis ``z_i`` in frame 0 and whether it is revolute."""
        return [(self.poses[i][:3, 2], self.spec.frames[i].joint == "revolute") for i in self.spec.joints]

    def _jacobians(self, i, point):
        """Linear and angular velocity Jacobians (3 x n) of ``point`` fixed in frame ``i``."""
        pos = self.poses[i][:3, 3] + self.poses[i][:3, :3] * point
        Jv = pos.jacobian(self.q)
        Jw = sp.zeros(3, self.spec.n)
        for j, (axis, revolute) in enumerate(self._axes()[:self.moved_by[i]]):
            if revolute:
                Jw[:, j] = axis
        return pos, Jv, Jw

    # ------------------------------------------------------------------ Lagrange
    def lagrange(self):
        """``M(q)``, the potential energy ``V(q, g)`` and ``G(q, g) = dV/dq``."""
        n = self.spec.n
        M, V = sp.zeros(n, n), sp.Integer(0)
        g = sp.Matrix(self.g)
        for i, frame in enumerate(self.spec.frames):
            if frame.mass == 0 and not any(any(r) for r in frame.inertia):
                continue
            com = sp.Matrix([_num(c) for c in frame.com])
            pos, Jv, Jw = self._jacobians(i, com)
            R = self.poses[i][:3, :3]
            inertia = sp.Matrix([[_num(v) for v in r] for r in frame.inertia])
            Jw_body = R.T * Jw                      # angular velocity in frame i
            M += _num(frame.mass) * (Jv.T * Jv) + Jw_body.T * inertia * Jw_body
            V += -_num(frame.mass) * (g.T * pos)[0]
        G = sp.Matrix([sp.diff(V, qi) for qi in self.q])
        return M, V, G

    def christoffel(self, M):
        """``C(q, qd)`` from the Christoffel symbols of the first kind of ``M``."""
        n = self.spec.n
        dM = [M.diff(qk) for qk in self.q]
        C = sp.zeros(n, n)
        for i in range(n):
            for j in range(n):
                C[i, j] = sum(sp.Rational(1, 2) * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * self.qd[k]
                              for k in range(n))
        return C

    # ------------------------------------------------------------------ Newton-Euler
    def newton_euler(self, qd, qdd):
        """Joint torques (list) by the recursive Newton-Euler equations, base accelerating
        at ``-g`` so that gravity needs no separate term."""
        z = sp.Matrix([0, 0, 1])
        w, wd, vd = sp.zeros(3, 1), sp.zeros(3, 1), -sp.Matrix(self.g)
        forces, torques, j = [], [], 0
        for A, frame in zip(self.links, self.spec.frames):
            R, p = A[:3, :3], A[:3, 3]
            Rt = R.T
            vd_new = Rt * (wd.cross(p) + w.cross(w.cross(p)) + vd)
            w_in, wd_new = Rt * w, Rt * wd
            if frame.joint == "revolute":
                w_new = w_in + qd[j] * z
                wd_new = wd_new + w_in.cross(qd[j] * z) + qdd[j] * z
            else:
                w_new = w_in
                if frame.joint == "prismatic":
                    vd_new = vd_new + 2 * w_new.cross(qd[j] * z) + qdd[j] * z
            j += frame.joint != "fixed"
            w, wd, vd = w_new, wd_new, vd_new
            com = sp.Matrix([_num(c) for c in frame.com])
            inertia = sp.Matrix([[_num(v) for v in r] for r in frame.inertia])
            forces.append(_num(frame.mass) * (wd.cross(com) + w.cross(w.cross(com)) + vd))
            torques.append(inertia * wd + w.cross(inertia * w))
        tau = []
        f, nvec = sp.zeros(3, 1), sp.zeros(3, 1)
        for i in reversed(range(len(self.links))):
            com = sp.Matrix([_num(c) for c in self.spec.frames[i].com])
            if i + 1 < len(self.links):
                R1, p1 = self.links[i + 1][:3, :3], self.links[i + 1][:3, 3]
                nvec = torques[i] + R1 * nvec + com.cross(forces[i]) + p1.cross(R1 * f)
                f = R1 * f + forces[i]
            else:
                nvec = torques[i] + com.cross(forces[i])
                f = forces[i]
            joint = self.spec.frames[i].joint
            if joint != "fixed":
                tau.append(nvec[2] if joint == "revolute" else f[2])
        return tau[::-1]

    # ------------------------------------------------------------------ outputs
    def end_effector_jacobian(self):
        last = len(self.poses) - 1
        _pos, Jv, Jw = self._jacobians(last, sp.zeros(3, 1))
        return Jv.col_join(Jw)

    def functions(self) -> list:
        """Everything :class:`~simwire.robotics.arm.SerialArm` evaluates, as :class:`Function`."""
        n, nf = self.spec.n, len(self.spec.frames)
        q, qd, qdd, g = ("q", self.q), ("qd", self.qd), ("qdd", self.qdd), ("g", self.g)
        M, V, G = self.lagrange()
        C = self.christoffel(M)
        bias = self.newton_euler(self.qd, [0] * n)
        frames = [e for T in self.poses for e in T[:3, :]]
        return [
            Function("frames", [q], frames, (nf, 3, 4)),
            Function("jacobian", [q], list(self.end_effector_jacobian()), (6, n)),
            Function("mass", [q], list(M), (n, n)),
            Function("coriolis", [q, qd], list(C), (n, n)),
            Function("gravity", [q, g], list(G), (n,)),
            Function("potential", [q, g], [V], (1,)),
            Function("inverse", [q, qd, qdd, g], self.newton_euler(self.qd, self.qdd), (n,)),
            Function("mass_bias", [q, qd, g], list(M) + bias, (n * n + n,)),
        ]
