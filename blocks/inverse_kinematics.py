"""Inverse kinematics of a serial arm: joint angles that put the end effector at a point.

``kinematics.serial_ik`` is the inverse of ``kinematics.serial_fk``'s ``position``: from
a target position in frame 0 it gives the joint variables.  Two methods:

- ``analytic`` (the thesis's Table 3.3, seed 001): for arms shaped like the exoskeleton
  of the thesis -- three revolute joints, rows ``alpha = 0, -pi/2, -pi/2`` with
  ``a_0 = a_1 = 0`` and no ``k`` on row 3, any tool frames after them -- the closed form
  of Table 3.3's equations 13-15 (the position rows of
  ``[T(0,1)]^-1 T(0,4) = T(1,2) T(2,3) T(3,4)``), solved as below.  Up to four
  solutions; ``shoulder`` and ``elbow`` choose one.
- ``numeric``: any arm, position only: damped least squares
  ``dq = J^T (J J^T + damping^2 I)^-1 (x - FK(q))`` (scaled down to at most 0.5 per
  joint) from ``q_guess``, a fixed number of
  ``iterations`` so that the block is a pure function of its input (and its C
  deterministic).

``method: auto`` (the default) takes the analytic form where the model allows it.

The analytic solution (``t_i`` = the row's full angle, joint variable plus offset; ``p``
the tool point in frame 3; ``v`` the tool point relative to frame 2's origin in frame 2)::

    v = (a2 + cos t3 px - sin t3 py,  pz + d3,  -(sin t3 px + cos t3 py))
    |P - (0, 0, zc)|^2 = vx^2 + vy^2 + (d2 + vz)^2       (t3 alone: eqs. 13-15 squared)
        -> A cos t3 + B sin t3 = K -> t3 = atan2(B, A) +/- acos(K / hypot(A, B))   (elbow)
    y1 = d2 + vz  (eq. 14),  x1 = +/- sqrt(Px^2 + Py^2 - y1^2)                    (shoulder)
    t1 = atan2(Py, Px) - atan2(y1, x1)
    t2 = atan2(zc - Pz, x1) - atan2(vy, vx)                     (eqs. 13 and 15)

with ``zc = k1 + d1 + k2`` the height of the shoulder's axis.  Angles are returned in
``[-pi, pi)``.  A target out of reach (the ``acos`` or the square root without a real
value, beyond a relative 1e-9; for ``numeric``, a residual above ``tolerance``) stops the
run with a :class:`~simwire.errors.BlockRuntimeError` naming the block, the time and
the target.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Param, Port
from simwire.errors import BlockRuntimeError

from ._native import param_rows
from .serial import _MODEL, _ArmBlock
from .sources import PYMOD

#: relative slack on the reachability tests (rounding on the workspace's boundary)
REACH_TOL = 1e-9
_TWO_PI = 2.0 * np.pi
#: numeric: largest change of any joint variable in one iteration (rad or m)
MAX_STEP = 0.5


def _row_transform(f, angle=0.0):
    """``T(i-1, i)`` of a model row at ``theta + angle`` (simwire.robotics.spec's order)."""
    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rx(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def tr(x=0.0, z=0.0):
        T = np.eye(4)
        T[0, 3], T[2, 3] = x, z
        return T
    return tr(z=f.k) @ rx(f.alpha) @ tr(x=f.a) @ rz(f.theta + angle) @ tr(z=f.d)


def analytic_geometry(spec):
    """The constants of the closed-form solution for ``spec``, or why there is none.

    Parameters
    ----------
    spec : simwire.robotics.ArmSpec

    Returns
    -------
    dict or str
        ``zc, a2, d2, px, py, vy, K0, R, gamma`` and the joint offsets ``offsets``; a
        string saying which condition fails when the arm is not of the thesis's shape.
    """
    frames = spec.frames
    if spec.n != 3 or spec.joints != [0, 1, 2] or any(frames[i].joint != "revolute" for i in range(3)):
        return "the closed form needs three revolute joints in the first three rows"
    close = lambda a, b: abs(a - b) <= 1e-12  # noqa: E731 - the model's numbers, parsed exactly
    f1, f2, f3 = frames[:3]
    checks = [(close(f1.alpha, 0.0) and close(f1.a, 0.0), "row 1 needs alpha = 0 and a = 0"),
              (close(f2.alpha, -np.pi / 2) and close(f2.a, 0.0), "row 2 needs alpha = -pi/2 and a = 0"),
              (close(f3.alpha, -np.pi / 2) and close(f3.k, 0.0), "row 3 needs alpha = -pi/2 and k = 0")]
    for ok, why in checks:
        if not ok:
            return why
    tool = np.eye(4)
    for f in frames[3:]:
        tool = tool @ _row_transform(f)
    px, py, pz = tool[:3, 3]
    a2, d2, d3 = f3.a, f2.d, f3.d
    A, B = 2.0 * (a2 * px - d2 * py), -2.0 * (a2 * py + d2 * px)
    R = float(np.hypot(A, B))
    if R == 0.0:
        return "the elbow does not move the tool point (a2 = d2 = 0 or a tool point on its axis)"
    vy = pz + d3
    return {"zc": f1.k + f1.d + f2.k, "a2": a2, "d2": d2, "px": px, "py": py, "vy": vy,
            "K0": a2 * a2 + d2 * d2 + vy * vy + px * px + py * py, "R": R,
            "gamma": float(np.arctan2(B, A)), "offsets": (f1.theta, f2.theta, f3.theta)}


def analytic_ik(P, geo, shoulder=-1.0, elbow=1.0):
    """Table 3.3's closed form for targets ``P`` (m, ``(B, 3)``).

    Returns
    -------
    q : ndarray, shape (B, 3)
        Joint variables in ``[-pi, pi)``.
    code : ndarray of int, shape (B,)
        0, or 1 where the elbow cannot reach (``acos`` argument beyond 1), 2 where the
        shoulder cannot (the target closer to the axis than the arm's offset).
    """
    # operation for operation as the C of SerialIK.native (compiled without contraction)
    Px, Py, Pz = P[:, 0], P[:, 1], P[:, 2]
    h = Pz - geo["zc"]
    rho2 = Px * Px + Py * Py
    r2 = rho2 + h * h
    c = (r2 - geo["K0"]) / geo["R"]
    code = np.where(np.abs(c) > 1.0 + REACH_TOL, 1, 0)
    c = np.clip(c, -1.0, 1.0)
    t3 = geo["gamma"] + elbow * np.arccos(c)
    c3, s3 = np.cos(t3), np.sin(t3)
    vx = geo["a2"] + c3 * geo["px"] - s3 * geo["py"]
    vz = -(s3 * geo["px"] + c3 * geo["py"])
    y1 = geo["d2"] + vz
    x2 = rho2 - y1 * y1
    code = np.where((code == 0) & (x2 < -REACH_TOL * r2), 2, code)
    x1 = shoulder * np.sqrt(np.maximum(x2, 0.0))
    t1 = np.arctan2(Py, Px) - np.arctan2(y1, x1)
    t2 = np.arctan2(-h, x1) - np.arctan2(geo["vy"], vx)
    o1, o2, o3 = geo["offsets"]
    q = np.stack([np.remainder(t - o + np.pi, _TWO_PI) - np.pi
                  for t, o in ((t1, o1), (t2, o2), (t3, o3))], axis=1)
    return q, code


class SerialIK(_ArmBlock):
    """Inverse kinematics of a serial arm: joint variables from an end-effector position.

    ``q`` puts the origin of the model's last frame (``kinematics.serial_fk``'s
    ``position``) at ``position``.  ``method``: ``analytic`` (thesis Table 3.3; arms of
    the exoskeleton's shape), ``numeric`` (damped least squares from ``q_guess``, a
    fixed number of iterations) or ``auto``.  ``shoulder`` picks the sign of the target's
    coordinate along x1 (``negative``: the exoskeleton's flexed, forward poses, theta2
    above 2-7 deg), ``elbow`` the sign of ``t3 - atan2(B, A)`` (``positive``: its elbow
    at theta3 from -11.8 to 168.2 deg).  A target out of reach stops the run with an
    error.
    """

    type_name = "kinematics.serial_ik"
    inputs = (Port("position", 3, doc="target end-effector position in frame 0 (unit)"),)
    output_ports = (Port("q", None, doc="joint variables (n)"),)
    params = (_MODEL,
              Param("unit", "m", kind="choice", choices=("m", "mm"), doc="position unit"),
              Param("method", "auto", kind="choice", choices=("auto", "analytic", "numeric"),
                    doc="closed form (thesis Table 3.3), damped least squares, or closed form where possible"),
              Param("shoulder", "negative", kind="choice", choices=("negative", "positive"),
                    doc="analytic branch: sign of the target's x1 coordinate"),
              Param("elbow", "positive", kind="choice", choices=("positive", "negative"),
                    doc="analytic branch: sign of t3 - atan2(B, A)"),
              Param("q_guess", 0.0, kind="vector", doc="numeric: initial joint variables"),
              Param("iterations", 40, kind="int", doc="numeric: damped least-squares iterations"),
              Param("damping", 1e-4, unit="m", doc="numeric: damping of the least squares"),
              Param("tolerance", 1e-9, unit="m", doc="numeric: largest position residual accepted"))
    joint_ports = ("q",)
    per_joint = ("q_guess",)
    feedthrough = True

    def validate(self, p):
        super().validate(p)
        geo = analytic_geometry(self.arm.spec)
        if p.method == "analytic" and isinstance(geo, str):
            raise self.error(f"method 'analytic': {self.arm.spec.name} is not of the thesis's shape: {geo}; "
                             f"use method: numeric")
        self.geo = None if p.method == "numeric" or isinstance(geo, str) else geo
        if p.iterations < 1 or not np.all(np.asarray(p.damping) >= 0) or not np.all(np.asarray(p.tolerance) > 0):
            raise self.error("iterations must be >= 1, damping >= 0 and tolerance > 0")

    def configure(self, in_widths):
        return {"q": self.arm.n}

    def port(self, name, direction):
        port = super().port(name, direction)
        if port is not None and direction == "in" and name == "position":
            # in the chosen unit, so that a serial_fk in the other one is a unit mismatch
            return Port(port.name, port.width, unit=self.p.unit, doc=port.doc)
        return port

    def prepare(self, p, batch):
        super().prepare(p, batch)
        p.scale = 1e-3 if p.unit == "mm" else 1.0
        p.s1 = -1.0 if p.shoulder == "negative" else 1.0
        p.s3 = 1.0 if p.elbow == "positive" else -1.0
        damping = np.asarray(p.damping, dtype=float).reshape(-1)      # (1 or B,)
        p.lam2, p.tol_rows = damping * damping, np.asarray(p.tolerance, dtype=float).reshape(-1)

    # ------------------------------------------------------------------ python
    def _why(self, code):
        return {1: "the elbow cannot bend the arm to that distance",
                2: "the target is closer to the shoulder's axis than the arm's offset",
                3: f"the damped least squares left a residual above {float(np.max(self.p.tol_rows)):g} m "
                   f"(unreachable, or too far from q_guess)"}[code]

    def _unreachable(self, target, code, t):
        shown = ", ".join(f"{v:.6g}" for v in np.asarray(target) / self.p.scale)
        return BlockRuntimeError(f"target ({shown}) {self.p.unit} is out of reach of "
                                 f"{self.arm.spec.name}: {self._why(code)}", block=self.name, time=t)

    def numeric_ik(self, P, p):
        """Damped least squares from ``q_guess``: ``(q, code)`` (code 3: not converged)."""
        q = np.broadcast_to(p.q_guess_rows, (P.shape[0], self.arm.n)).copy()
        for _ in range(p.iterations):
            q = q + _dls_step(self.arm, q, P, p.lam2)
        e = P - self.arm.end_effector(q)
        res = np.sqrt(e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2])
        return q, np.where(res > p.tol_rows, 3, 0)

    def outputs(self, t, x, u, p):
        P = u[0] * p.scale
        if self.geo is not None:
            q, code = analytic_ik(P, self.geo, p.s1, p.s3)
        else:
            q, code = self.numeric_ik(P, p)
        bad = np.flatnonzero(code)
        if len(bad):
            raise self._unreachable(P[bad[0]], int(code[bad[0]]), t)
        return [q]

    # ------------------------------------------------------------------ C
    def native(self, p, batch):
        from simwire.native import NativeCode

        def error(member, code, t):
            return BlockRuntimeError(f"the target of member {member} is out of reach of {self.arm.spec.name}: "
                                     f"{self._why(code)}", block=self.name, time=t)
        if self.geo is not None:
            g = self.geo
            P = [p.scale, g["zc"], g["K0"], g["R"], g["gamma"], g["a2"], g["px"], g["py"], g["d2"],
                 g["vy"], p.s1, p.s3, *g["offsets"]]
            body = _ANALYTIC_C.format(tol=repr(REACH_TOL), two_pi=repr(_TWO_PI), pi=repr(np.pi))
            return NativeCode(body, "", np.array([P], dtype=float), support=(PYMOD,), error=error)
        n, pre, nf = self.arm.n, self.arm.c_prefix, len(self.arm.spec.frames)
        body = _NUMERIC_C.format(n=n, n2=2 * n, n6=6 * n, pre=pre, nf12=12 * nf, last=12 * (nf - 1),
                                 iters=p.iterations, max_step=repr(MAX_STEP))
        P = param_rows(p.scale, p.lam2[:, None], p.tol_rows[:, None], p.q_guess_rows)
        return NativeCode(body, "", P, support=(self.arm.c_support(),), error=error)


def _dls_step(arm, q, P, lam2):
    """One damped least-squares step for every member (as the C of ``_NUMERIC_C``)."""
    e = P - arm.end_effector(q)
    J = arm.jacobian(q)[:, :3, :]
    M = _jjt(J)
    m00, m01, m02 = M[:, 0, 0] + lam2, M[:, 0, 1], M[:, 0, 2]
    m10, m11, m12 = M[:, 1, 0], M[:, 1, 1] + lam2, M[:, 1, 2]
    m20, m21, m22 = M[:, 2, 0], M[:, 2, 1], M[:, 2, 2] + lam2
    c00, c01, c02 = m11 * m22 - m12 * m21, m02 * m21 - m01 * m22, m01 * m12 - m02 * m11
    c10, c11, c12 = m12 * m20 - m10 * m22, m00 * m22 - m02 * m20, m02 * m10 - m00 * m12
    c20, c21, c22 = m10 * m21 - m11 * m20, m01 * m20 - m00 * m21, m00 * m11 - m01 * m10
    det = m00 * c00 + m01 * c10 + m02 * c20
    e0, e1, e2 = e[:, 0], e[:, 1], e[:, 2]
    y0 = (c00 * e0 + c01 * e1 + c02 * e2) / det
    y1 = (c10 * e0 + c11 * e1 + c12 * e2) / det
    y2 = (c20 * e0 + c21 * e1 + c22 * e2) / det
    dq = J[:, 0, :] * y0[:, None] + J[:, 1, :] * y1[:, None] + J[:, 2, :] * y2[:, None]
    # a Newton step far from the solution can throw the joints around by whole turns
    big = np.max(np.abs(dq), axis=1)
    return dq * np.where(big > MAX_STEP, MAX_STEP / np.where(big > MAX_STEP, big, 1.0), 1.0)[:, None]


def _jjt(J):
    """``J J^T`` (3 x 3) summed over the joints in index order, as the C loop does."""
    n = J.shape[2]
    M = np.zeros((J.shape[0], 3, 3))
    for r in range(3):
        for c in range(3):
            acc = J[:, r, 0] * J[:, c, 0]
            for k in range(1, n):
                acc = acc + J[:, r, k] * J[:, c, k]
            M[:, r, c] = acc
    return M


# P: scale, zc, K0, R, gamma, a2, px, py, d2, vy, s1, s3, offsets (3); mirrors analytic_ik
_ANALYTIC_C = """\
  const double Px = u[0][0] * P[0], Py = u[0][1] * P[0], Pz = u[0][2] * P[0];
  const double h = Pz - P[1];
  const double rho2 = Px * Px + Py * Py;
  const double r2 = rho2 + h * h;
  double c = (r2 - P[2]) / P[3];
  if (fabs(c) > 1.0 + {tol}) return 1;
  c = c < -1.0 ? -1.0 : (c > 1.0 ? 1.0 : c);
  const double t3 = P[4] + P[11] * acos(c);
  const double c3 = cos(t3), s3 = sin(t3);
  const double vx = P[5] + c3 * P[6] - s3 * P[7];
  const double vz = -(s3 * P[6] + c3 * P[7]);
  const double w1 = P[8] + vz;
  const double x2 = rho2 - w1 * w1;
  if (x2 < -{tol} * r2) return 2;
  const double x1 = P[10] * sqrt(x2 > 0.0 ? x2 : 0.0);
  const double ang[3] = {{atan2(Py, Px) - atan2(w1, x1), atan2(-h, x1) - atan2(P[9], vx), t3}};
  for (int i = 0; i < 3; ++i) y[0][i] = simwire_pymod(ang[i] - P[12 + i] + {pi}, {two_pi}) - {pi};"""

# P: scale, damping^2, tolerance, q_guess (n); mirrors SerialIK.numeric_ik and _dls_step
_NUMERIC_C = """\
  double q[{n}], T[{nf12}], J[{n6}], e[3];
  const double X[3] = {{u[0][0] * P[0], u[0][1] * P[0], u[0][2] * P[0]}};
  for (int i = 0; i < {n}; ++i) q[i] = P[3 + i];
  for (int it = 0; it < {iters}; ++it) {{
    {pre}_frames(q, T);
    {pre}_jacobian(q, J);
    for (int r = 0; r < 3; ++r) e[r] = X[r] - T[{last} + 4 * r + 3];
    double M[3][3];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {{
        double acc = J[r * {n}] * J[c * {n}];
        for (int k = 1; k < {n}; ++k) acc = acc + J[r * {n} + k] * J[c * {n} + k];
        M[r][c] = acc;
      }}
    const double m00 = M[0][0] + P[1], m01 = M[0][1], m02 = M[0][2];
    const double m10 = M[1][0], m11 = M[1][1] + P[1], m12 = M[1][2];
    const double m20 = M[2][0], m21 = M[2][1], m22 = M[2][2] + P[1];
    const double c00 = m11 * m22 - m12 * m21, c01 = m02 * m21 - m01 * m22, c02 = m01 * m12 - m02 * m11;
    const double c10 = m12 * m20 - m10 * m22, c11 = m00 * m22 - m02 * m20, c12 = m02 * m10 - m00 * m12;
    const double c20 = m10 * m21 - m11 * m20, c21 = m01 * m20 - m00 * m21, c22 = m00 * m11 - m01 * m10;
    const double det = m00 * c00 + m01 * c10 + m02 * c20;
    const double z0 = (c00 * e[0] + c01 * e[1] + c02 * e[2]) / det;
    const double z1 = (c10 * e[0] + c11 * e[1] + c12 * e[2]) / det;
    const double z2 = (c20 * e[0] + c21 * e[1] + c22 * e[2]) / det;
    double dq[{n}], big = 0.0;
    for (int k = 0; k < {n}; ++k) {{
      dq[k] = J[k] * z0 + J[{n} + k] * z1 + J[{n2} + k] * z2;
      big = fabs(dq[k]) > big ? fabs(dq[k]) : big;
    }}
    const double f = big > {max_step} ? {max_step} / big : 1.0;
    for (int k = 0; k < {n}; ++k) q[k] = q[k] + dq[k] * f;
  }}
  {pre}_frames(q, T);
  for (int r = 0; r < 3; ++r) e[r] = X[r] - T[{last} + 4 * r + 3];
  if (sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) > P[2]) return 3;
  for (int i = 0; i < {n}; ++i) y[0][i] = q[i];"""
