"""BLDC-driven planar arm of seed 000: motor, arm, task trajectory, adaptive controller.

Seed 000 (Unver, Selim, Tatlicioglu, Zergeroglu, Alci, Pamukkale Univ. J. Eng. Sci.
31(2) 225-234, 2025): adaptive task-space backstepping tracking control of a planar arm
whose joints are driven by brushless DC motors with two phase voltages each.  The
regressors of the controller are derived symbolically from the arm's model
(:mod:`simwire.blocks._planar_model`) and run as compiled C over the batch.

Step size: the joint-2 motor's a-phase current has the pole ``R/La = 0.5587/0.36e-3 ~
1552 1/s``; RK4 is stable for ``h |lambda| < 2.785`` on the real axis, i.e. ``h < 1.79e-3
s``.  ``h = 1e-3`` reproduces ``h = 1e-4`` to 3 digits; ``h = 2e-3`` (``h lambda ~ 3.1``)
diverges within milliseconds.
"""

from __future__ import annotations

import math

import numpy as np

from simwire.block import Block, Param, Port, State
from simwire.extras import require

from ._batch import common_length, row
from ._bldc_data import PAPER_P
from ._native import index
from ._native import param_rows as _native_params

_SYMBOLIC = "the BLDC blocks' symbolic trajectory derivatives and regressors"

# sympy (and the symbolic model in ._planar_model, which needs it) is imported inside the
# methods that derive or evaluate expressions, never here: listing or compiling a diagram
# without a BLDC block must not pay sympy's ~0.3 s import.


def _lane_bodies(name):
    """The one-member bodies (outputs, derivatives, both) of a block whose C is the lane
    function ``name`` (the arguments of :data:`_ADAPTIVE_C`): it called with ``n = 1``."""
    one = "  const double *const X[1] = {x}, *const *const U[1] = {u}, *const PP[1] = {P};\n"
    y, dx = "  double *const *const Y[1] = {y};\n", "  double *const DX[1] = {dx};\n"
    return (one + y + f"  {name}(1, X, U, PP, Y, 0);", one + dx + f"  {name}(1, X, U, PP, 0, DX);",
            one + y + dx + f"  {name}(1, X, U, PP, Y, DX);")


def _library(fns):
    """The compiled regressor library's source to include, and its function prefix."""
    from pathlib import Path

    from ._compiled import TRIG_C, included_source
    prefix = Path(fns.library).stem
    return (TRIG_C, included_source(fns.library, prefix)), prefix

#: seed 000 Sec. 3 motor parameters of joint 1 and joint 2
JOINT_LA, JOINT_LB, JOINT_R, JOINT_NP = (3.6e-3, 0.36e-3), (27.9e-3, 2.79e-3), (1.5587, 0.5587), (2.0, 2.0)
#: not given in the paper: the documented default (K_T2 = sqrt(1.5 Np KB) = sqrt(1.5))
DEFAULT_KB = 0.5


def _rows(p, names, batch):
    """Parameters ``names`` as ``(batch, n)`` float arrays (batched or broadcast)."""
    return [np.ascontiguousarray(np.broadcast_to(row(getattr(p, k)), (batch, row(getattr(p, k)).shape[1])))
            for k in names]


class BLDCMotor(Block):
    """Brushless DC motors, two-phase model (seed 000 eqs. 9-12), one per joint.

    ``La dIa/dt = Va - R Ia - Np Lb Ib w - K_T2 w`` and ``Lb dIb/dt = Vb - R Ib + Np La Ia
    w``; torque ``(K_T1 Ib + K_T2) Ia`` with ``K_T1 = Np (Lb - La)`` and ``K_T2 = sqrt(3/2
    Np KB)``.  Every parameter is a vector with one entry per joint (length 1 or n); the
    defaults are the paper's joint-1 motor (La = 3.6 mH, Lb = 27.9 mH, R = 1.5587 ohm,
    Np = 2).  The paper does not give KB: 0.5 V s/rad is the documented default.
    """

    type_name = "motor.bldc"
    kind = "continuous"
    inputs = (Port("Va", None, unit="V", doc="phase-a voltage"),
              Port("Vb", None, unit="V", doc="phase-b voltage"),
              Port("speed", None, unit="rad/s", doc="shaft speed qdot"))
    output_ports = (Port("Ia", None, unit="A", doc="phase-a current"),
                    Port("Ib", None, unit="A", doc="phase-b current"),
                    Port("torque", None, unit="N*m", doc="(K_T1 Ib + K_T2) Ia"))
    params = (Param("La", JOINT_LA[0], unit="H", kind="vector", doc="phase-a inductance"),
              Param("Lb", JOINT_LB[0], unit="H", kind="vector", doc="phase-b inductance"),
              Param("R", JOINT_R[0], unit="ohm", kind="vector", doc="winding resistance"),
              Param("Np", JOINT_NP[0], kind="vector", doc="number of pole pairs"),
              Param("KB", DEFAULT_KB, unit="V*s/rad", kind="vector",
                    doc="back-EMF constant (not given in the paper; documented default)"),
              Param("Ia0", 0.0, unit="A", kind="vector", doc="initial phase-a current"),
              Param("Ib0", 0.0, unit="A", kind="vector", doc="initial phase-b current"))
    states = (State("Ia", None, unit="A"), State("Ib", None, unit="A"))
    feedthrough = False
    vector_params = ("La", "Lb", "R", "Np", "KB", "Ia0", "Ib0")

    def validate(self, p):
        common_length(self, p, self.vector_params)
        bad = [k for k in ("La", "Lb", "R", "Np", "KB") if not np.all(np.asarray(getattr(p, k)) > 0)]
        if bad:
            raise self.error(f"{self.type_name}: {', '.join(bad)} must be positive")

    def configure(self, in_widths):
        n = common_length(self, self.p, self.vector_params)
        if n == 1:  # scalar parameters: as wide as the inputs
            n = max([w for w in in_widths.values() if w] or [1])
        return {k: n for k in self.output_names()}

    def configure_states(self):
        n = self.out_widths.get("Ia", 1)
        self.state_widths = {"Ia": n, "Ib": n}

    def prepare(self, p, batch):
        self.validate(p)
        n = self.out_widths.get("Ia", 1)
        p.n = n
        p.KT1 = row(p.Np) * (row(p.Lb) - row(p.La))
        p.KT2 = np.sqrt(1.5 * row(p.Np) * row(p.KB))

    def initial_state(self, p, batch):
        n = p.n
        ia, ib = (np.broadcast_to(row(v), (row(v).shape[0], n)) for v in (p.Ia0, p.Ib0))
        return np.concatenate(np.broadcast_arrays(ia, ib), axis=1)

    def outputs(self, t, x, u, p):
        n = p.n
        ia, ib = x[:, :n], x[:, n:]
        return [ia, ib, (p.KT1 * ib + p.KT2) * ia]

    def derivatives(self, t, x, u, p):
        n = p.n
        ia, ib = x[:, :n], x[:, n:]
        va, vb, w = u
        dia = (va - p.R * ia - p.Np * p.Lb * ib * w - p.KT2 * w) / p.La
        dib = (vb - p.R * ib + p.Np * p.La * ia * w) / p.Lb
        return np.concatenate(np.broadcast_arrays(dia, dib), axis=1)

    def native(self, p, batch):
        from simwire.native import NativeCode
        n = p.n
        iv, ib, iw = (index(self.in_widths[k], n) for k in ("Va", "Vb", "speed"))
        P = _native_params(p.La, p.Lb, p.R, p.Np, p.KT1, p.KT2, width=n)
        La, Lb, R, Np, KT1, KT2 = (f"P[{k * n} + i]" for k in range(6))
        out = (f"  for (int i = 0; i < {n}; ++i) {{\n    const double ia = x[i], ib = x[{n} + i];\n"
               f"    y[0][i] = ia; y[1][i] = ib; y[2][i] = ({KT1} * ib + {KT2}) * ia;\n  }}")
        der = (f"  for (int i = 0; i < {n}; ++i) {{\n    const double ia = x[i], ib = x[{n} + i];\n"
               f"    const double va = u[0][{iv}], vb = u[1][{ib}], w = u[2][{iw}];\n"
               f"    dx[i] = (va - {R} * ia - {Np} * {Lb} * ib * w - {KT2} * w) / {La};\n"
               f"    dx[{n} + i] = (vb - {R} * ib + {Np} * {La} * ia * w) / {Lb};\n  }}")
        return NativeCode(out, der, P)


class Planar2Link(Block):
    """Planar 2-DOF arm with torque input (seed 000 eqs. 17, 66-70; horizontal, G = 0).

    ``M(q) qddot + V_m(q, qdot) qdot + F_d qdot = torque`` with ``M = [[p1 + 2 p3 c2,
    p2 + p3 c2], [p2 + p3 c2, p2]]``, ``V_m = [[-p3 s2 qd2, -p3 s2 (qd1 + qd2)], [+p3 s2
    qd1, 0]]``, ``F_d = diag(p4, p5)``; ``x = f(q)`` from (66).  The (2,1) entry of
    ``V_m`` is printed ``-p3 s2 qdot1`` in (69); the plus sign is the one for which
    ``Mdot - 2 V_m`` is skew-symmetric (property 19).  Any actuator can drive ``torque``.
    ``p`` may vary across a batch (Monte Carlo over the dynamic parameters).
    """

    type_name = "plant.planar_2link"
    kind = "continuous"
    inputs = (Port("torque", 2, unit="N*m", doc="joint torques"),)
    output_ports = (Port("q", 2, unit="rad", doc="joint angles"),
                    Port("qdot", 2, unit="rad/s", doc="joint speeds"),
                    Port("x", 2, unit="m", doc="end-point position f(q)"))
    params = (Param("p", list(PAPER_P), kind="vector", doc="dynamic parameters p1..p5 (68)-(70)"),
              Param("l1", 0.127, unit="m", doc="link 1 length"),
              Param("l2", 0.127, unit="m", doc="link 2 length"),
              Param("q0", [0.0, 0.0], unit="rad", kind="vector", doc="initial joint angles"),
              Param("qdot0", [0.0, 0.0], unit="rad/s", kind="vector", doc="initial joint speeds"))
    states = (State("q", 2, unit="rad"), State("qdot", 2, unit="rad/s"))
    feedthrough = False

    def validate(self, p):
        if np.asarray(p.p).shape[-1] != 5:
            raise self.error(f"{self.type_name}: p needs 5 entries (p1..p5), got {np.asarray(p.p).shape[-1]}")
        for k in ("q0", "qdot0"):
            if np.asarray(getattr(p, k)).shape[-1] != 2:
                raise self.error(f"{self.type_name}: {k} needs 2 entries")
        if not (p.l1 > 0 and p.l2 > 0):
            raise self.error(f"{self.type_name}: l1 and l2 must be positive")

    def prepare(self, p, batch):
        for k in ("l1", "l2"):
            if k in p.batched:
                raise self.error(f"{self.type_name}: {k} fixes the symbolic model and cannot vary across a batch")
        from ._planar_model import fast, two_link_model
        fns = fast(two_link_model(p.l1, p.l2))
        p.fn = fns.plant
        p.batch = batch
        # one row per member: [q, qdot, torque, p]; p is written once here
        p.buf = np.zeros((batch, 11))
        p.buf[:, 6:] = np.broadcast_to(row(p.p), (batch, 5))
        p.out = np.zeros((batch, 4))
        p.call = p.fn.bind(p.buf, p.out)
        # the outputs: the end point of q alone
        p.kin_in, p.kin_out = np.zeros((batch, 2)), np.zeros((batch, 2))
        p.kin = fns.kinematics.bind(p.kin_in, p.kin_out)

    def initial_state(self, p, batch):
        return np.concatenate(np.broadcast_arrays(row(p.q0), row(p.qdot0)), axis=1)

    def _eval(self, x, tau, p):
        p.buf[:, :4] = x
        p.buf[:, 4:6] = tau
        p.call()
        return p.out

    def outputs(self, t, x, u, p):
        p.kin_in[...] = x[:, :2]
        p.kin()
        return [x[:, :2], x[:, 2:], p.kin_out.copy()]

    def derivatives(self, t, x, u, p):
        out = self._eval(x, u[0], p)
        return np.concatenate([x[:, 2:], out[:, :2]], axis=1)

    def native(self, p, batch):
        from simwire.native import NativeCode

        from ._planar_model import fast, two_link_model
        fns = fast(two_link_model(p.l1, p.l2))
        if fns.library is None:
            return None
        lib, prefix = _library(fns)
        wide = int(self.in_widths["torque"] == 2)  # a width-1 torque drives both joints
        name = f"{prefix}_planar_{wide}"
        support = _PLANAR_C.format(name=name, L=prefix, WIDE=wide)
        return NativeCode(*_lane_bodies(name)[:2], _native_params(p.p), (*lib, support),
                          lanes=f"  {name}(n, x, u, P, y, dx);")


class TaskTrajectoryBLDC(Block):
    """Smooth-start periodic task-space trajectory and three derivatives (seed 000 eq. 75).

    ``x_d,i = c_i + (1 - exp(-a t^k)) A_i cos(w_i t + phi_i)``; the defaults are (75) with
    its missing parenthesis restored, ``x_d = [0.12 + (1 - exp(-0.01 t^3)) 0.01
    cos(0.05 t), 0.12 + (1 - exp(-0.01 t^3)) 0.01 sin(0.1 t)]`` m (``sin = cos(. -
    pi/2)``).  The derivatives are derived with sympy (exact, not finite differences).
    """

    type_name = "source.task_trajectory_bldc"
    output_ports = (Port("xd", None, unit="m", doc="desired position"),
                    Port("xd_dot", None, unit="m/s", doc="first derivative"),
                    Port("xd_ddot", None, unit="m/s^2", doc="second derivative"),
                    Port("xd_dddot", None, unit="m/s^3", doc="third derivative"))
    params = (Param("center", [0.12, 0.12], unit="m", kind="vector", doc="c_i"),
              Param("amplitude", [0.01, 0.01], unit="m", kind="vector", doc="A_i"),
              Param("omega", [0.05, 0.1], unit="rad/s", kind="vector", doc="w_i"),
              Param("phase", [0.0, -math.pi / 2], unit="rad", kind="vector", doc="phi_i"),
              Param("rate", 0.01, doc="a of the smooth start 1 - exp(-a t^k)"),
              Param("power", 3.0, doc="k of the smooth start"))
    feedthrough = False
    vector_params = ("center", "amplitude", "omega", "phase")
    _fns: dict = {}

    @staticmethod
    def expressions(power):
        """``(args, exprs)``: the value and three derivatives in ``args = (t, c, A, w, ph, a)`` (sympy).

        ``k`` is substituted as a number: with a symbolic exponent the derivatives hold
        ``t**(k - 3)``, which is 0**negative at t = 0 although the product is finite.
        """
        sp = require("sympy", _SYMBOLIC)
        t, c, A, w, ph, a = sp.symbols("t c A w ph a", real=True)
        k = sp.Integer(int(power)) if float(power).is_integer() else sp.Float(power)
        x = c + (1 - sp.exp(-a * t**k)) * A * sp.cos(w * t + ph)
        return (t, c, A, w, ph, a), [x, x.diff(t), x.diff(t, 2), x.diff(t, 3)]

    @classmethod
    def functions(cls, power):
        """The lambdified value and derivatives for a power k (numpy; once per process)."""
        if power not in cls._fns:
            sp = require("sympy", _SYMBOLIC)
            args, exprs = cls.expressions(power)
            cls._fns[power] = sp.lambdify(args, exprs, "numpy", cse=True)
        return cls._fns[power]

    def native(self, p, batch):
        from simwire.native import NativeCode

        from ._compiled import c_scalar_function
        n = self.out_widths["xd"]
        name = f"task_trajectory_{str(float(p.power)).replace('.', '_').replace('-', 'm')}"
        support = c_scalar_function(name, *self.expressions(float(p.power)))
        P = _native_params(*p.args[:4], p.rate)
        body = (f"  double o[4];\n  for (int i = 0; i < {n}; ++i) {{\n"
                f"    {name}(t, P[i], P[{n} + i], P[{2 * n} + i], P[{3 * n} + i], P[{4 * n}], o);\n"
                f"    y[0][i] = o[0]; y[1][i] = o[1]; y[2][i] = o[2]; y[3][i] = o[3];\n  }}")
        return NativeCode(body, "", P, (support,))

    def validate(self, p):
        common_length(self, p, self.vector_params)
        if "power" in p.batched:  # first: the checks below take one number
            raise self.error(f"{self.type_name}: power cannot vary across a batch")
        if not (p.power >= 3 or float(p.power) in (1.0, 2.0)):
            raise self.error(f"{self.type_name}: power must be 1, 2 or >= 3 so that three "
                             f"derivatives exist at t = 0")

    def configure(self, in_widths):
        n = common_length(self, self.p, self.vector_params)
        return {k: n for k in self.output_names()}

    def prepare(self, p, batch):
        n = self.out_widths.get("xd", 1)
        p.args = [np.broadcast_to(row(getattr(p, k)), (row(getattr(p, k)).shape[0], n)) for k in self.vector_params]
        p.args += [row(p.rate)]
        p.shape = np.broadcast_shapes(*(a.shape for a in p.args))  # (batch or 1, n)
        if "power" in p.batched:  # members are validated one by one, each with one power
            raise self.error(f"{self.type_name}: power cannot vary across a batch")
        p.fn = self.functions(float(p.power))
        p.last = (None, None)

    def outputs(self, t, x, u, p):
        if p.last[0] == t:  # RK4 evaluates the midpoint twice
            return p.last[1]
        vals = p.fn(t, *p.args)
        # the constant term of a derivative is a scalar 0 at t = 0: give every output its shape
        vals = [np.broadcast_to(v, p.shape) + 0.0 for v in vals]
        p.last = (t, vals)
        return vals


class AdaptiveBLDCTaskSpace(Block):
    """Adaptive task-space backstepping controller for BLDC-driven arms (seed 000).

    Errors (25), (27): ``e = x_d - f(q)``, ``r = J^-1 (xd' + Ke e) - qdot``; intermediate
    current (36) ``I_ac = K_T2^-1 (Kr r + J^T e + ka |e|^2 r + Y_r th_d)``, ``eta = I_ac -
    Ia``; voltages (46) ``Va = (Y_a th_a + K_T2 r) / (m^T th_m)`` and (50) ``Vb = R Ib -
    Np La Ia qdot + K_T1 Ia r``; update laws (37), (47), (48) ``th_d' = Gamma_d Y_r^T r``,
    ``th_m' = Proj(-Gamma_m m Va^T eta)``, ``th_a' = Gamma_a Y_a^T eta`` (``ka`` is ``ka1 +
    ka2``).  The projection keeps ``m^T th_m >= h_min``: when that bound is reached and the
    update would lower ``m^T th_m`` further, the update's component along ``m`` is removed
    (``v - Gamma m m^T v / m^T Gamma m``), which keeps ``-th_m~^T Proj(v) <= -th_m~^T v``
    (what the proof needs) whenever ``h_min`` is below the true ``det M``.
    Only ``q``, ``qdot`` and the phase currents are measured (no acceleration).

    The regressors ``Y_r`` (32), ``m`` (42) and ``Y_a`` (44) are derived with sympy from the
    symbolic arm model returned by :meth:`model` (the two-link arm of eqs. 66-70 here; a
    subclass overriding :meth:`model` controls another planar arm).  Gamma_* are diagonal
    (a scalar or one entry per parameter); 1 is the paper's choice.  Motor parameters are
    the paper's joints 1 and 2 (the controller knows them; KB is not given: 0.5).
    """

    type_name = "control.adaptive_bldc_task_space"
    kind = "continuous"
    inputs = (Port("xd", None, unit="m", doc="desired task position"),
              Port("xd_dot", None, unit="m/s", doc="its first derivative"),
              Port("xd_ddot", None, unit="m/s^2", doc="its second derivative"),
              Port("xd_dddot", None, unit="m/s^3", doc="its third derivative"),
              Port("q", None, unit="rad", doc="measured joint angles"),
              Port("qdot", None, unit="rad/s", doc="measured joint speeds"),
              Port("Ia", None, unit="A", doc="measured phase-a currents"),
              Port("Ib", None, unit="A", doc="measured phase-b currents"))
    output_ports = (Port("Va", None, unit="V", doc="phase-a voltages (46)"),
                    Port("Vb", None, unit="V", doc="phase-b voltages (50)"),
                    Port("e", None, unit="m", doc="task-space error x_d - x (25)"),
                    Port("r", None, unit="rad/s", doc="filtered error (27)"),
                    Port("eta", None, unit="A", doc="current error I_ac - Ia (35)"),
                    Port("h_hat", 1, doc="m^T theta_m, the estimate of det M"))
    params = (Param("l1", 0.127, unit="m", doc="link 1 length (known kinematics)"),
              Param("l2", 0.127, unit="m", doc="link 2 length"),
              Param("La", list(JOINT_LA), unit="H", kind="vector", doc="phase-a inductances"),
              Param("Lb", list(JOINT_LB), unit="H", kind="vector", doc="phase-b inductances"),
              Param("R", list(JOINT_R), unit="ohm", kind="vector", doc="winding resistances"),
              Param("Np", list(JOINT_NP), kind="vector", doc="pole pairs"),
              Param("KB", [DEFAULT_KB, DEFAULT_KB], unit="V*s/rad", kind="vector",
                    doc="back-EMF constants (not in the paper; documented default)"),
              Param("Kr", [4.0, 3.0], kind="vector", doc="diagonal of Kr (76)"),
              Param("Ke", [3.0, 2.0], kind="vector", doc="diagonal of Ke (77)"),
              Param("ka", 1.0, doc="ka1 + ka2 (78)"),
              Param("Gamma_d", [1.0], kind="vector", doc="adaptation gain of theta_d (diagonal)"),
              Param("Gamma_m", [1.0], kind="vector", doc="adaptation gain of theta_m (diagonal)"),
              Param("Gamma_a", [1.0], kind="vector", doc="adaptation gain of theta_a (diagonal)"),
              Param("theta_d0", [0.0], kind="vector", doc="initial theta_d estimate (1 or 5 entries)"),
              Param("theta_m0", [1.0, 1.0], kind="vector", doc="initial theta_m estimate"),
              Param("theta_a0", [0.0], kind="vector", doc="initial theta_a estimate (1 or 12 entries)"),
              Param("h_min", 1e-3, doc="projection bound: m^T theta_m is kept >= h_min"))
    states = (State("theta_d", None), State("theta_m", None), State("theta_a", None))
    feedthrough = {"Va": ("xd", "xd_dot", "xd_ddot", "xd_dddot", "q", "qdot", "Ia", "Ib"),
                   "Vb": ("xd", "xd_dot", "xd_ddot", "q", "qdot", "Ia", "Ib"),
                   "e": ("xd", "q"), "r": ("xd", "xd_dot", "q", "qdot"),
                   "eta": ("xd", "xd_dot", "xd_ddot", "q", "qdot", "Ia"),
                   "h_hat": ("q",)}

    def model(self, p):
        """The symbolic arm model the regressors are derived from."""
        from ._planar_model import two_link_model
        return two_link_model(p.l1, p.l2)

    def _fast(self):
        if getattr(self, "_fns", None) is None:
            from ._planar_model import fast
            self._fns = fast(self.model(self.p))
        return self._fns

    def configure(self, in_widths):
        n = self._fast().n
        return {k: (1 if k == "h_hat" else n) for k in self.output_names()}

    def configure_states(self):
        f = self._fast()
        self.state_widths = {"theta_d": f.pd, "theta_m": f.pm, "theta_a": f.pa}

    def validate(self, p):
        if not p.h_min > 0:
            raise self.error(f"{self.type_name}: h_min must be positive")

    def prepare(self, p, batch):
        f = self._fast()
        n, B = f.n, batch
        for name, k in (("Gamma_d", f.pd), ("Gamma_m", f.pm), ("Gamma_a", f.pa), ("theta_d0", f.pd),
                        ("theta_m0", f.pm), ("theta_a0", f.pa)):
            width = row(getattr(p, name)).shape[1]
            if width not in (1, k):
                raise self.error(f"{self.type_name}: {name} needs 1 or {k} entries, got {width}")
        La, Lb, R, Np, KB, Kr, Ke = _rows(p, ("La", "Lb", "R", "Np", "KB", "Kr", "Ke"), B)
        KT2 = np.sqrt(1.5 * Np * KB)
        ka = np.broadcast_to(row(p.ka), (B, 1))
        p.f, p.n, p.B = f, n, B
        p.KT2, p.KT1, p.R_, p.NpLa = KT2, Np * (Lb - La), R, Np * La
        p.Gd, p.Gm, p.Ga = (row(getattr(p, k)) for k in ("Gamma_d", "Gamma_m", "Gamma_a"))
        # argument rows: args_r = [q, qd, Ia, xd, xd', xd'', thd | KT2, Kr, Ke, ka]
        nr = 6 * n + f.pd
        p.buf_r = np.zeros((B, f.stage_r.n_in))
        p.buf_r[:, nr:] = np.concatenate([KT2, Kr, Ke, ka], axis=1)
        p.out_r = np.zeros((B, f.stage_r.n_out))
        # args_a = [q, qd, Ia, Ib, xd..xd''', thd, thd', eta | La, Lb, R, Np, KT2, Kr, Ke, ka]
        na = 9 * n + 2 * f.pd
        p.buf_a = np.zeros((B, f.stage_a.n_in))
        p.buf_a[:, na:] = np.concatenate([La, Lb, R, Np, KT2, Kr, Ke, ka], axis=1)
        p.out_a = np.zeros((B, f.stage_a.n_out))
        p.call_r, p.call_a = f.stage_r.bind(p.buf_r, p.out_r), f.stage_a.bind(p.buf_a, p.out_a)
        p.cache = (None, None, None)

    def initial_state(self, p, batch):
        f = p.f
        rows = [row(getattr(p, k)) for k in ("theta_d0", "theta_m0", "theta_a0")]
        B = max(r.shape[0] for r in rows)  # a batched estimate gives every part its rows
        parts = [np.broadcast_to(r, (B, w)) for r, w in zip(rows, (f.pd, f.pm, f.pa))]
        return np.concatenate(parts, axis=1)

    def compute(self, t, x, u, p):
        """Every controller quantity at one instant, as a dict (used by outputs, derivatives
        and the Lyapunov trace)."""
        key = (t, x.tobytes(), b"".join(np.ascontiguousarray(v).tobytes() for v in u))
        if p.cache[0] == key[0] and p.cache[1] == key[1:]:
            return p.cache[2]
        f, n, B = p.f, p.n, p.B
        pd, pm = f.pd, f.pm
        xd, xd1, xd2, xd3, q, qd, ia, ib = u
        thd, thm, tha = x[:, :pd], x[:, pd:pd + pm], x[:, pd + pm:]
        br = p.buf_r
        for i, v in enumerate((q, qd, ia, xd, xd1, xd2)):
            br[:, i * n:(i + 1) * n] = v
        br[:, 6 * n:6 * n + pd] = thd
        p.call_r()
        o = p.out_r
        e, r = o[:, :n].copy(), o[:, n:2 * n].copy()
        Yr = o[:, 2 * n:2 * n + n * pd].reshape(B, n, pd)
        eta = o[:, 2 * n + n * pd:] - ia
        thd_dot = p.Gd * np.einsum("bij,bi->bj", Yr, r)
        ba = p.buf_a
        for i, v in enumerate((q, qd, ia, ib, xd, xd1, xd2, xd3)):
            ba[:, i * n:(i + 1) * n] = v
        ba[:, 8 * n:8 * n + pd] = thd
        ba[:, 8 * n + pd:8 * n + 2 * pd] = thd_dot
        ba[:, 8 * n + 2 * pd:9 * n + 2 * pd] = eta
        p.call_a()
        Ya = p.out_a[:, :n * f.pa].reshape(B, n, f.pa)
        m = p.out_a[:, n * f.pa:].copy()
        h_hat = np.sum(m * thm, axis=1, keepdims=True)
        va = (np.einsum("bij,bj->bi", Ya, tha) + p.KT2 * r) / h_hat
        vb = p.R_ * ib - p.NpLa * ia * qd + p.KT1 * ia * r
        tha_dot = p.Ga * np.einsum("bij,bi->bj", Ya, eta)
        v = -p.Gm * m * np.sum(va * eta, axis=1, keepdims=True)
        # projection (47): at the bound, drop the part of the update lowering m^T theta_m
        mv = np.sum(m * v, axis=1, keepdims=True)
        active = (h_hat <= p.h_min) & (mv < 0)
        if active.any():
            v = np.where(active, v - p.Gm * m * mv / np.sum(p.Gm * m * m, axis=1, keepdims=True), v)
        res = {"Va": va, "Vb": vb, "e": e, "r": r, "eta": eta, "h_hat": h_hat,
               "dx": np.concatenate([thd_dot, v, tha_dot], axis=1)}
        p.cache = (key[0], key[1:], res)
        return res

    def outputs(self, t, x, u, p):
        c = self.compute(t, x, u, p)
        return [c["Va"], c["Vb"], c["e"], c["r"], c["eta"], c["h_hat"]]

    def derivatives(self, t, x, u, p):
        return self.compute(t, x, u, p)["dx"]

    def native(self, p, batch):
        from simwire.native import NativeCode
        f = p.f
        if f.library is None or any(self.in_widths[k] != f.n for k in self.input_names()):
            return None
        lib, prefix = _library(f)
        n, pd, pm, pa = f.n, f.pd, f.pm, f.pa
        wide = lambda v, k: (np.broadcast_to(row(v), (row(v).shape[0], k))  # noqa: E731
                             if row(v).shape[1] == 1 else row(v))
        P = _native_params(p.KT2, p.buf_r[:, 6 * n + pd + n:6 * n + pd + 3 * n], p.buf_r[:, -1:],
                           p.buf_a[:, 9 * n + 2 * pd:9 * n + 2 * pd + 4 * n], p.KT1, p.NpLa,
                           wide(p.Gd, pd), wide(p.Gm, pm), wide(p.Ga, pa), p.h_min)
        name = f"{prefix}_adaptive_{n}_{pd}_{pm}_{pa}"
        support = _ADAPTIVE_C.format(name=name, L=prefix, N=n, PD=pd, PM=pm, PA=pa,
                                     NR=f.stage_r.n_in, NRO=f.stage_r.n_out,
                                     NA=f.stage_a.n_in, NAO=f.stage_a.n_out)
        out, der, both = _lane_bodies(name)
        return NativeCode(out, der, P, (*lib, support), both, lanes=f"  {name}(n, x, u, P, y, dx);")


#: the planar arm's outputs (the end point: the kinematics alone) and derivatives (the
#: dynamics) for ``n`` members (the arguments as :data:`_ADAPTIVE_C`'s), the model's
#: functions in their lane form over up to 16
_PLANAR_C = """
static void {name}(int n, const double *const *X, const double *const *const *U, const double *const *PP,
                   double *const *const *Y, double *const *DX) {{
  enum {{ W = 16 }};
  for (int l0 = 0; l0 < n; l0 += W) {{
    const int m = n - l0 < W ? n - l0 : W;
    double a[11 * W], o[4 * W];
    if (Y) {{  /* the end point from q */
      for (int l = 0; l < m; ++l) {{ a[l] = X[l0 + l][0]; a[m + l] = X[l0 + l][1]; }}
      {L}_kinematics_lanes(m, a, o);
      for (int l = 0; l < m; ++l) {{
        const double *x = X[l0 + l];
        double *const *y = Y[l0 + l];
        y[0][0] = x[0]; y[0][1] = x[1]; y[1][0] = x[2]; y[1][1] = x[3];
        y[2][0] = o[l]; y[2][1] = o[m + l];
      }}
    }}
    if (DX) {{  /* the accelerations from [q, qdot, torque, p] */
      for (int l = 0; l < m; ++l) {{
        const double *x = X[l0 + l], *P = PP[l0 + l];
        for (int j = 0; j < 4; ++j) a[j * m + l] = x[j];
        for (int j = 0; j < 2; ++j) a[(4 + j) * m + l] = U[l0 + l][0][{WIDE} ? j : 0];
        for (int j = 0; j < 5; ++j) a[(6 + j) * m + l] = P[j];
      }}
      {L}_plant_lanes(m, a, o);
      for (int l = 0; l < m; ++l) {{
        const double *x = X[l0 + l];
        double *d = DX[l0 + l];
        d[0] = x[2]; d[1] = x[3]; d[2] = o[l]; d[3] = o[m + l];
      }}
    }}
  }}
}}
"""


#: the controller's arithmetic of :meth:`AdaptiveBLDCTaskSpace.compute` in C, in the same
#: order (the native engine's results agree with the Python master's to rounding), for
#: ``n`` members at once: ``X[l]``, ``U[l][j]``, ``PP[l]`` are member ``l``'s states, inputs
#: and parameter row; outputs go to ``Y[l][j]`` and derivatives to ``DX[l]`` unless those
#: are NULL.  Up to 16 members at a time (their buffers stay in the first-level cache)
#: are gathered column by column; the regressors run in their lane form and the glue
#: between them in loops over the members innermost, all of which vectorize.  One member
#: is ``n = 1``.
_ADAPTIVE_C = """
#define SIMWIRE_ADAPTIVE_ENUM enum {{ N = {N}, PD = {PD}, PM = {PM}, PA = {PA}, W = 16, ND = PD + PM + PA, \\
    GD = 0, GM = GD + PD, GA = GM + PM, HMIN = GA + PA, GR = HMIN + 1, GKT1 = GR + N, GNPLA = GKT1 + N, \\
    GKT2 = GNPLA + N, GTHM = GKT2 + N, GTHA = GTHM + PM, NG = GTHA + PA }}
/* members l0 .. l0 + m - 1; inlined with m = W, m = 1 and any m, so that the loops over
   the members have known lengths in the first two (vector loops without a remainder, and
   straight scalar code for one member) */
static inline __attribute__((always_inline)) void {name}_tile(const int m, const int l0, const double *const *X,
    const double *const *const *U, const double *const *PP, double *const *const *Y, double *const *DX) {{
  SIMWIRE_ADAPTIVE_ENUM;
  {{
    /* member l in column l of every buffer: ar/orr and aa/oa the regressors' arguments and
       results, g the rest of the glue's operands */
    double ar[{NR} * W], orr[{NRO} * W], aa[{NA} * W], oa[{NAO} * W], g[NG * W];
    double dxs[ND * W], va[N * W], vb[N * W], acc[W], hs[W], ss[W], mvs[W], dens[W];
#define AR(j) ar[(j) * m + l]
#define ORR(j) orr[(j) * m + l]
#define AA(j) aa[(j) * m + l]
#define OA(j) oa[(j) * m + l]
#define G(j) g[(j) * m + l]
#define DXS(j) dxs[(j) * m + l]
#define LANES _Pragma("omp simd") for (int l = 0; l < m; ++l)
    for (int l = 0; l < m; ++l) {{
      const double *const x = X[l0 + l], *const *const u = U[l0 + l], *const P = PP[l0 + l];
      const double *KT2 = P, *KrKe = P + N, *ka = P + 3 * N, *LaLbRNp = P + 3 * N + 1;
      const double *R = LaLbRNp + 2 * N, *KT1 = LaLbRNp + 4 * N, *NpLa = KT1 + N;
      const double *Gd = NpLa + N, *Gm = Gd + PD, *Ga = Gm + PM, *hmin = Ga + PA;
      const double *thd = x, *thm = x + PD, *tha = x + PD + PM;
      const double *xd = u[0], *xd1 = u[1], *xd2 = u[2], *xd3 = u[3];
      const double *q = u[4], *qd = u[5], *ia = u[6], *ib = u[7];
      for (int i = 0; i < N; ++i) {{
        AR(i) = q[i]; AR(N + i) = qd[i]; AR(2 * N + i) = ia[i];
        AR(3 * N + i) = xd[i]; AR(4 * N + i) = xd1[i]; AR(5 * N + i) = xd2[i];
        AR(6 * N + PD + i) = KT2[i]; AR(7 * N + PD + i) = KrKe[i]; AR(8 * N + PD + i) = KrKe[N + i];
        AA(i) = q[i]; AA(N + i) = qd[i]; AA(2 * N + i) = ia[i]; AA(3 * N + i) = ib[i];
        AA(4 * N + i) = xd[i]; AA(5 * N + i) = xd1[i]; AA(6 * N + i) = xd2[i]; AA(7 * N + i) = xd3[i];
        AA(13 * N + 2 * PD + i) = KT2[i]; AA(14 * N + 2 * PD + i) = KrKe[i]; AA(15 * N + 2 * PD + i) = KrKe[N + i];
        G(GR + i) = R[i]; G(GKT1 + i) = KT1[i]; G(GNPLA + i) = NpLa[i]; G(GKT2 + i) = KT2[i];
      }}
      for (int j = 0; j < PD; ++j) {{ AR(6 * N + j) = thd[j]; AA(8 * N + j) = thd[j]; G(GD + j) = Gd[j]; }}
      AR(9 * N + PD) = ka[0];
      for (int i = 0; i < 4 * N; ++i) AA(9 * N + 2 * PD + i) = LaLbRNp[i];
      AA(16 * N + 2 * PD) = ka[0];
      for (int j = 0; j < PM; ++j) {{ G(GM + j) = Gm[j]; G(GTHM + j) = thm[j]; }}
      for (int j = 0; j < PA; ++j) {{ G(GA + j) = Ga[j]; G(GTHA + j) = tha[j]; }}
      G(HMIN) = hmin[0];
    }}
    {L}_stage_r_lanes(m, ar, orr);
    /* orr: e, r, Yr (row-major), Iac; thd_dot = Gd Yr^T r and eta = Iac - ia into aa */
    for (int j = 0; j < PD; ++j) {{
      LANES acc[l] = 0.0;
      for (int i = 0; i < N; ++i) LANES acc[l] += ORR(2 * N + i * PD + j) * ORR(N + i);
      LANES AA(8 * N + PD + j) = G(GD + j) * acc[l];
    }}
    for (int i = 0; i < N; ++i) LANES AA(8 * N + 2 * PD + i) = ORR(2 * N + N * PD + i) - AA(2 * N + i);
    {L}_stage_a_lanes(m, aa, oa);
    /* oa: Ya (row-major), m */
    LANES hs[l] = 0.0;
    for (int j = 0; j < PM; ++j) LANES hs[l] += OA(N * PA + j) * G(GTHM + j);
    LANES ss[l] = 0.0;
    for (int i = 0; i < N; ++i) {{
      LANES acc[l] = 0.0;
      for (int j = 0; j < PA; ++j) LANES acc[l] += OA(i * PA + j) * G(GTHA + j);
      LANES {{
        va[i * m + l] = (acc[l] + G(GKT2 + i) * ORR(N + i)) / hs[l];
        vb[i * m + l] = G(GR + i) * AA(3 * N + i) - G(GNPLA + i) * AA(2 * N + i) * AA(N + i)
                        + G(GKT1 + i) * AA(2 * N + i) * ORR(N + i);
        ss[l] += va[i * m + l] * AA(8 * N + 2 * PD + i);
      }}
    }}
    for (int j = 0; j < PD; ++j) LANES DXS(j) = AA(8 * N + PD + j);
    LANES {{ mvs[l] = 0.0; dens[l] = 0.0; }}
    for (int j = 0; j < PM; ++j) LANES {{
      const double mj = OA(N * PA + j);
      DXS(PD + j) = -G(GM + j) * mj * ss[l];
      mvs[l] += mj * DXS(PD + j);
      dens[l] += G(GM + j) * mj * mj;
    }}
    /* the projection keeping h_hat >= h_min, as a select (a branch would stop the lanes) */
    for (int j = 0; j < PM; ++j) LANES {{
      const double v = DXS(PD + j) - G(GM + j) * OA(N * PA + j) * mvs[l] / dens[l];
      DXS(PD + j) = (hs[l] <= G(HMIN)) & (mvs[l] < 0) ? v : DXS(PD + j);
    }}
    for (int j = 0; j < PA; ++j) {{
      LANES acc[l] = 0.0;
      for (int i = 0; i < N; ++i) LANES acc[l] += OA(i * PA + j) * AA(8 * N + 2 * PD + i);
      LANES DXS(PD + PM + j) = G(GA + j) * acc[l];
    }}
    for (int l = 0; l < m; ++l) {{
      if (Y) {{
        double *const *y = Y[l0 + l];
        for (int i = 0; i < N; ++i) {{
          y[0][i] = va[i * m + l]; y[1][i] = vb[i * m + l]; y[2][i] = ORR(i); y[3][i] = ORR(N + i);
          y[4][i] = AA(8 * N + 2 * PD + i);
        }}
        y[5][0] = hs[l];
      }}
      if (DX)
        for (int j = 0; j < ND; ++j) DX[l0 + l][j] = DXS(j);
    }}
#undef AR
#undef ORR
#undef AA
#undef OA
#undef G
#undef DXS
#undef LANES
  }}
}}

SIMWIRE_CLONES
static void {name}(int n, const double *const *X, const double *const *const *U, const double *const *PP,
                   double *const *const *Y, double *const *DX) {{
  SIMWIRE_ADAPTIVE_ENUM;
  for (int l0 = 0; l0 < n; l0 += W) {{
    const int m = n - l0 < W ? n - l0 : W;
    if (m == W) {name}_tile(W, l0, X, U, PP, Y, DX);
    else if (m == 1) {name}_tile(1, l0, X, U, PP, Y, DX);
    else {name}_tile(m, l0, X, U, PP, Y, DX);
  }}
}}
#undef SIMWIRE_ADAPTIVE_ENUM
"""


def lyapunov_trace(q, e, r, eta, Ib, theta_hat, p=PAPER_P, La=JOINT_LA, Lb=JOINT_LB,
                   gammas=(1.0, 1.0, 1.0), l1=0.127, l2=0.127):
    """The Lyapunov function (54) along a run (arrays over time, one member).

    ``V = 1/2 r^T M r + 1/2 e^T e + 1/2 h eta^T La eta + 1/2 Ib^T Lb Ib + sum 1/2
    th~^T Gamma^-1 th~`` with the true ``theta_d, theta_m, theta_a`` of ``p`` (the gains
    weight the estimation errors so that (58) keeps its form for Gamma != I).

    Parameters
    ----------
    q, e, r, eta, Ib : ndarray (n_times, 2)
    theta_hat : ndarray (n_times, 19)
        The controller's states ``[theta_d, theta_m, theta_a]``.
    """
    sp = require("sympy", _SYMBOLIC)

    from ._planar_model import fast, two_link_model
    model = two_link_model(l1, l2)
    f = fast(model)
    theta = f.theta(np.asarray([p], dtype=float))[0]
    Mfn = sp.lambdify(tuple(model.q) + tuple(model.params), list(model.inertia), "numpy")
    entries = [np.broadcast_to(v, (len(q),)) for v in Mfn(q[:, 0], q[:, 1], *p)]
    M = np.stack(entries, axis=1).reshape(len(q), 2, 2)
    h = np.linalg.det(M)
    La, Lb = np.asarray(La), np.asarray(Lb)
    V = 0.5 * np.einsum("ti,tij,tj->t", r, M, r) + 0.5 * np.sum(e * e, 1)
    V += 0.5 * h * np.sum(La * eta * eta, 1) + 0.5 * np.sum(Lb * Ib * Ib, 1)
    cuts = np.cumsum([0, f.pd, f.pm, f.pa])
    for k, g in enumerate(gammas):
        err = theta[cuts[k]:cuts[k + 1]] - theta_hat[:, cuts[k]:cuts[k + 1]]
        V += 0.5 * np.sum(err * err / np.asarray(g, dtype=float), 1)
    return V
