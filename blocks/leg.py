"""The Kim & Oh two-link leg of the knee-prosthesis paper (seed 002, eqs. 10-14, 20-25).

Three blocks share one set of equations:

- ``plant.leg_2link``: forward dynamics of thigh and shank+foot with a free hip that
  moves with measured linear accelerations (the paper's "inverse solution", eqs. 15-19);
- ``dynamics.leg_2link_inverse``: joint torques from angles, rates and accelerations
  (the paper's "forward solution", Sec. 3.1), a static block;
- ``plant.knee_swing``: the knee row alone (eqs. 20-25), the leg driven by the knee
  torque while the thigh follows a recording.

Angles
------
Internally every angle is the paper's **absolute** segment angle ``theta_i``, measured
from the downward vertical, counter-clockwise positive in Winter's view (walking toward
+X, seen from the right, Y up).  The unit vector from the proximal to the distal joint of
segment ``i`` is ``e_i = (sin theta_i, -cos theta_i)``.  ``theta_1`` is the thigh
(hip -> knee), ``theta_2`` the shank+foot (knee -> ankle), both absolute: the paper's
variable change (6)-(9) maps Spong's robot-arm joint variables (``q_1`` absolute from
the horizontal, ``q_2`` relative) to ``theta_1 = q_1 + pi/2`` and
``theta_2 = q_1 + q_2 + pi/2``, which is why (12) holds ``cos(theta_1 - theta_2)``.
The paper calls ``theta_1`` the hip angle and ``theta_2`` the knee angle, but in the
equations they are segment angles, not joint angles.

Winter's Appendix A gives two kinds of angle:

- A.3 segment angles ``phi``: counter-clockwise from +X of the line from the distal to
  the proximal marker (a vertical segment is 90 deg).  They relate to the paper's by
  ``theta = phi - pi/2`` for the thigh (knee -> hip line) and the leg (ankle -> knee),
  and ``omega``/``alpha`` are the same in both.  ``convention: winter`` makes a block
  read and write these angles (inputs, outputs and initial values); ``paper`` (default)
  uses ``theta``.
- A.4 joint angles: hip = thigh - HAT and knee = thigh - (fibula line), flexion positive.
  They are *not* the model's angles.  The model's knee flexion is
  ``kappa = theta_1 - theta_2`` (the ``knee_angle`` outputs); Winter's A.4 knee angle
  uses the malleolus -> fibula-head line instead of the A.3 leg line and differs from
  ``phi_thigh - phi_leg`` by -6.9 to +2.2 deg.

Torques act as in Winter's A.5: ``knee_torque`` ``u_k`` acts on the leg
(counter-clockwise positive; ``leg_knee_moment_Nm``, > 0 extends the knee) and ``-u_k``
on the thigh; ``hip_torque`` ``u_h`` acts on the thigh from the pelvis
(``thigh_hip_moment_Nm``).  Hence the input matrix ``[[1, -1], [0, 1]]`` of eq. (11).

Equations (10)-(14)
-------------------
::

    D11 th1'' + D12 th2'' + C1 + K1 = u_h - u_k
    D12 th1'' + D22 th2'' + C2 + K2 = u_k

    D11 = I1 + m1 a1^2 + m2 l1^2        D22 = I2 + m2 a2^2
    D12 = b cos(th1 - th2),             b   = m2 l1 a2
    C1  =  b sin(th1 - th2) th2'^2      C2  = -b sin(th1 - th2) th1'^2
    K1  = (m1 a1 + m2 l1) G(th1)        K2  = m2 a2 G(th2)
    G(th) = cos(th) xh'' + sin(th) yh'' + sin(th) g

with ``xh'', yh''`` the hip's linear accelerations (the moving base enters like a
change of gravity).  ``I_i`` are the moments of inertia about each segment's centre of
mass, ``a_i`` the distances of the centres of mass from the proximal joint, ``l1`` the
thigh length.  The derivation from the Lagrangian of the two segments with a prescribed
hip motion gives exactly these terms; ``tests/test_knee.py`` checks them against a
Newton-Euler solution.

Parameter values
----------------
The paper gives m1 = 5.67 kg, m2 = 3.46 kg (Winter's "foot and leg", 0.061 M),
I1 = 0.0583 kg m^2, I2 = 0.057 kg m^2, a1 = 0.14 m and a2 = 0.26 m, g = 9.8 m/s^2, but no
thigh length.  Its numeric equations fix the rest:

- Eq. (25) prints ``m2 l1 a2 = 0.2797``, ``m2 a2 = 0.8908`` and
  ``I2 + m2 a2^2 = 0.2864``: with m2 = 3.46 and I2 = 0.057 these give
  **a2 = 0.2575 m** and **l1 = 0.3140 m**, and all three agree to 4 digits (the text's
  0.26 is a2 rounded).  l1 is also Winter's hip-to-knee marker distance (0.3136 m mean).
- Eqs. (16)-(17) are the same ODE solved for both accelerations and are internally
  consistent with five lumped constants ``b = 0.3241``, ``D11 = 0.6088``,
  ``D22 = 0.7609``, ``m1 a1 + m2 l1 = 1.8569``, ``m2 a2 = 1.032``.  Their ratio
  ``b / (m2 a2) = 0.3140`` is l1 again, and ``m1 a1 + m2 l1 = 1.8569`` gives
  **a1 = 0.1359 m** (= 0.433 l1, Winter's thigh centre-of-mass fraction, and his data's
  hip-to-thigh-centre-of-mass distance, 0.1358 m); the text's 0.14 is that rounded.
  Their other constants belong to another parameter set: ``m2 a2 = 1.032`` means
  a2 = 0.2983 m, and ``D11``, ``D22`` exceed ``m1 a1^2 + m2 l1^2`` and ``m2 a2^2`` by
  0.163 and 0.453 kg m^2.  These are moments of inertia about the *proximal joints* by
  Winter's anthropometric table: ``m1 (0.540 l1)^2 = 0.163``, and
  ``m2 (0.735 L)^2 = 0.453`` for the foot-and-leg length ``L = a2/0.606 = 0.492 m``
  that this a2 implies.  So (16)-(17) count the parallel-axis term twice.  Eq. (15) also swaps the labels: the printed (16) is ``th2''`` with
  ``x(1) = th2'``, ``x(2) = th1'``; and its ``0.1745`` velocity coefficient is
  ``b^2/D11 = 0.1725`` as in its own denominator.

The defaults are therefore m1 = 5.67, m2 = 3.46, I1 = 0.0583, I2 = 0.057, a1 = 0.1359,
a2 = 0.2575, l1 = 0.314, g = 9.8: the subject's values, with a1, a2 and l1 as the
paper's eqs. (17) and (25) compute them.  I1 = 0.0583 = m1 (0.323 l1)^2 is Winter's
radius of gyration about the centre of mass for this l1, so it agrees too.  (a1 only
enters the hip torque: on Winter's swing frames its RMS difference from his hip moment
is 2.03 N m with a1 = 0.1359 and 2.06 N m with 0.14.)  The shank and foot are one rigid
body; in swing the foot's own rotation is small.

Batches
-------
Signals are ``(batch, 1)``; any numeric parameter may be batched (a scalar then has
shape ``(B, 1)``) and broadcasts against the signals.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, Param, Port, State

from ._lti import concat_states

HALF_PI = 0.5 * np.pi

_CONVENTION = Param("convention", "paper", kind="choice", choices=("paper", "winter"),
                    doc="angles: 'paper' from the downward vertical; 'winter' A.3 segment "
                        "angles, counter-clockwise from +X (= paper + pi/2)")
_G = Param("g", 9.8, unit="m/s^2", doc="gravitational acceleration")
_THIGH = (Param("m1", 5.67, unit="kg", doc="thigh mass"),
          Param("I1", 0.0583, unit="kg*m^2", doc="thigh moment of inertia about its centre of mass"),
          Param("a1", 0.1359, unit="m", doc="hip to thigh centre of mass"))
_LEG = (Param("m2", 3.46, unit="kg", doc="shank+foot mass"),
        Param("I2", 0.057, unit="kg*m^2", doc="shank+foot moment of inertia about its centre of mass"),
        Param("a2", 0.2575, unit="m", doc="knee to shank+foot centre of mass"),
        Param("l1", 0.314, unit="m", doc="thigh length (hip to knee)"))
_HIP_ACC = (Port("hip_ax", 1, unit="m/s^2", optional=True, doc="hip horizontal acceleration (0 if open)"),
            Port("hip_ay", 1, unit="m/s^2", optional=True, doc="hip vertical acceleration (0 if open)"))


# ----------------------------------------------------------------------------- equations
def gravity_term(theta, ax, ay, g):
    """``G(theta) = cos(theta) ax + sin(theta) (ay + g)``: eq. (14) per unit ``m a``."""
    return np.cos(theta) * ax + np.sin(theta) * (ay + g)


def mass_matrix(p, th1, th2):
    """Entries ``D11, D12, D22`` of eq. (12) (paper angles, broadcasting)."""
    d11 = p.I1 + p.m1 * p.a1**2 + p.m2 * p.l1**2
    d22 = p.I2 + p.m2 * p.a2**2
    return d11, p.m2 * p.l1 * p.a2 * np.cos(th1 - th2), d22


def bias_terms(p, th1, th2, w1, w2, ax, ay):
    """``C1 + K1`` and ``C2 + K2`` of eqs. (13)-(14): everything but ``D th''`` and torques."""
    b_sin = p.m2 * p.l1 * p.a2 * np.sin(th1 - th2)
    h1 = b_sin * w2**2 + (p.m1 * p.a1 + p.m2 * p.l1) * gravity_term(th1, ax, ay, p.g)
    h2 = -b_sin * w1**2 + p.m2 * p.a2 * gravity_term(th2, ax, ay, p.g)
    return h1, h2


def leg_torques(p, th1, th2, w1, w2, al1, al2, ax=0.0, ay=0.0):
    """Hip and knee torques ``(u_h, u_k)`` that produce the given motion (eq. 11).

    Parameters
    ----------
    p : object
        Attributes ``m1, m2, I1, I2, a1, a2, l1, g``.
    th1, th2 : array_like
        Thigh and shank+foot angles in the paper's convention (rad).
    w1, w2, al1, al2 : array_like
        Their rates (rad/s) and accelerations (rad/s^2).
    ax, ay : array_like
        Hip linear accelerations (m/s^2).

    Returns
    -------
    tuple of ndarray
        ``u_h`` (on the thigh from the pelvis) and ``u_k`` (on the leg from the thigh), N m.
    """
    d11, d12, d22 = mass_matrix(p, th1, th2)
    h1, h2 = bias_terms(p, th1, th2, w1, w2, ax, ay)
    u_k = d12 * al1 + d22 * al2 + h2
    return d11 * al1 + d12 * al2 + h1 + u_k, u_k


def leg_accelerations(p, th1, th2, w1, w2, u_h, u_k, ax=0.0, ay=0.0):
    """Angular accelerations ``(th1'', th2'')`` from the torques: eq. (11) solved.

    Same arguments as :func:`leg_torques`, with the torques in place of the
    accelerations.  The 2x2 system is solved by Cramer's rule (its determinant
    ``D11 D22 - D12^2`` is positive for positive masses and inertias).
    """
    d11, d12, d22 = mass_matrix(p, th1, th2)
    h1, h2 = bias_terms(p, th1, th2, w1, w2, ax, ay)
    r1, r2 = u_h - u_k - h1, u_k - h2
    det = d11 * d22 - d12**2
    return (d22 * r1 - d12 * r2) / det, (d11 * r2 - d12 * r1) / det


def knee_acceleration(p, th1, w1, al1, th2, u_k, ax=0.0, ay=0.0):
    """Leg acceleration ``th2''`` with the thigh motion given: eqs. (21)-(23), (25).

    ``th2'' = (u_k - d) / (I2 + m2 a2^2)`` with
    ``d = b cos(th1 - th2) th1'' - b sin(th1 - th2) th1'^2 + m2 a2 G(th2)``.
    """
    b = p.m2 * p.l1 * p.a2
    d = (b * (np.cos(th1 - th2) * al1 - np.sin(th1 - th2) * w1**2)
         + p.m2 * p.a2 * gravity_term(th2, ax, ay, p.g))
    return (u_k - d) / (p.I2 + p.m2 * p.a2**2)


# ----------------------------------------------------------------------------- native C
#: the equations above in C for the native engine, operation for operation as numpy
#: evaluates them (``x**2`` is ``x * x``; Python's left-to-right ``*`` and ``+`` kept), so
#: that the engines agree to rounding.  ``L`` is a parameter row ``m1, I1, a1, m2, I2, a2,
#: l1, g``; the knee row reads only its tail ``K = m2, I2, a2, l1, g`` (``L + 3``).
_LEG_C = """
static inline double simwire_leg_gravity(double th, double ax, double ay, double g) {
  return cos(th) * ax + sin(th) * (ay + g);
}
static inline void simwire_leg_terms(const double *L, double th1, double th2, double w1, double w2,
                                     double ax, double ay, double *d11, double *d12, double *d22,
                                     double *h1, double *h2) {
  const double m1 = L[0], I1 = L[1], a1 = L[2], m2 = L[3], I2 = L[4], a2 = L[5], l1 = L[6], g = L[7];
  *d11 = I1 + m1 * (a1 * a1) + m2 * (l1 * l1);
  *d12 = m2 * l1 * a2 * cos(th1 - th2);
  *d22 = I2 + m2 * (a2 * a2);
  const double b_sin = m2 * l1 * a2 * sin(th1 - th2);
  *h1 = b_sin * (w2 * w2) + (m1 * a1 + m2 * l1) * simwire_leg_gravity(th1, ax, ay, g);
  *h2 = -b_sin * (w1 * w1) + m2 * a2 * simwire_leg_gravity(th2, ax, ay, g);
}
static inline double simwire_leg_knee_acc(const double *K, double th1, double w1, double al1, double th2,
                                          double u_k, double ax, double ay) {
  const double m2 = K[0], I2 = K[1], a2 = K[2], l1 = K[3], g = K[4];
  const double b = m2 * l1 * a2;
  const double d = b * (cos(th1 - th2) * al1 - sin(th1 - th2) * (w1 * w1))
                   + m2 * a2 * simwire_leg_gravity(th2, ax, ay, g);
  return (u_k - d) / (I2 + m2 * (a2 * a2));
}
"""


def _terms_c(hip):
    """C declaring and filling ``d11, d12, d22, h1, h2`` (``simwire_leg_terms``) from
    ``th1, th2, w1, w2``, the hip accelerations being inputs ``hip`` and ``hip + 1``."""
    return ("  double d11, d12, d22, h1, h2;\n"
            f"  simwire_leg_terms(P, th1, th2, w1, w2, u[{hip}][0], u[{hip + 1}][0], &d11, &d12, &d22, &h1, &h2);\n")


# ----------------------------------------------------------------------------- blocks
class _LegBlock(Block):
    """Shared parameter checks and angle conversion."""

    def validate(self, p):
        names = [prm.name for prm in self.params if prm.name in ("m1", "m2", "I1", "I2")]
        bad = [n for n in names if not getattr(p, n) > 0]
        bad += [n for n in ("a1", "a2", "l1") if hasattr(p, n) and not getattr(p, n) >= 0]
        if bad:
            raise self.error(f"{self.type_name}: {', '.join(bad)} must be positive "
                             f"(masses and inertias > 0, lengths >= 0)")

    def prepare(self, p, batch):
        # offset from the block's angles to the paper's: theta = angle - offset
        p.offset = HALF_PI if p.convention == "winter" else 0.0

    #: the parameters in ``P`` ahead of the convention's angle offset
    _native_names = ("m1", "I1", "a1", "m2", "I2", "a2", "l1", "g")

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives` (``_native_bodies``) over ``_LEG_C``.

        Parameters
        ----------
        p : Params
            Prepared parameters (``p.offset`` set); any numeric one may be batched.
        batch : int

        Returns
        -------
        NativeCode
            ``P = [*_native_names, offset]``, one row per member when batched.
        """
        from simwire.native import NativeCode

        from ._native import param_rows
        out, der = self._native_bodies()
        P = param_rows(*(getattr(p, n) for n in self._native_names), p.offset)
        return NativeCode(out, der, P, (_LEG_C,))


class Leg2Link(_LegBlock):
    """Two-link leg (thigh, shank+foot) with a moving hip: Kim & Oh eqs. (10)-(14).

    Forward dynamics: joint torques and hip accelerations in, segment angles out.
    ``D(th) th'' + C(th, th') + K(th) = [[1, -1], [0, 1]] [u_h, u_k]`` with the terms of
    :mod:`simwire.blocks.leg` (module docstring: equations, angle conventions and the
    choice of default parameters, which are the paper's subject with a1 = 0.1359,
    a2 = 0.2575, l1 = 0.314 m from its eqs. (17) and (25)).

    States ``[theta_1, theta_2, theta_1', theta_2']`` in the paper's convention (from the
    downward vertical).  Inputs, outputs and initial values use ``convention``: with
    ``winter`` the angles are Winter's A.3 segment angles (paper + pi/2).  ``knee_angle``
    is the flexion ``theta_1 - theta_2`` (thigh minus leg line), the same in both.
    """

    type_name = "plant.leg_2link"
    kind = "continuous"
    inputs = (Port("hip_torque", 1, unit="N*m", doc="u_h: hip torque on the thigh"),
              Port("knee_torque", 1, unit="N*m", doc="u_k: knee torque on the leg (-u_k on the thigh)"),
              *_HIP_ACC)
    output_ports = (Port("thigh_angle", 1, unit="rad", doc="theta_1 (convention)"),
                    Port("leg_angle", 1, unit="rad", doc="theta_2 (convention)"),
                    Port("thigh_rate", 1, unit="rad/s", doc="theta_1'"),
                    Port("leg_rate", 1, unit="rad/s", doc="theta_2'"),
                    Port("knee_angle", 1, unit="rad", doc="knee flexion theta_1 - theta_2"),
                    Port("knee_rate", 1, unit="rad/s", doc="knee flexion rate"))
    params = (*_THIGH, *_LEG, _G, _CONVENTION,
              Param("thigh0", 0.0, unit="rad", doc="initial thigh angle (convention)"),
              Param("leg0", 0.0, unit="rad", doc="initial leg angle (convention)"),
              Param("thigh_rate0", 0.0, unit="rad/s", doc="initial thigh rate"),
              Param("leg_rate0", 0.0, unit="rad/s", doc="initial leg rate"))
    states = (State("angle", 2, unit="rad", doc="theta_1, theta_2 (paper convention)"),
              State("rate", 2, unit="rad/s", doc="theta_1', theta_2'"))
    feedthrough = False

    def initial_state(self, p, batch):
        offset = HALF_PI if p.convention == "winter" else 0.0
        parts = [np.reshape(np.asarray(v, dtype=float), (-1, 1))
                 for v in (p.thigh0 - offset, p.leg0 - offset, p.thigh_rate0, p.leg_rate0)]
        return concat_states(parts)

    def outputs(self, t, x, u, p):
        th1, th2, w1, w2 = x[:, 0:1], x[:, 1:2], x[:, 2:3], x[:, 3:4]
        return [th1 + p.offset, th2 + p.offset, w1, w2, th1 - th2, w1 - w2]

    def derivatives(self, t, x, u, p):
        th1, th2, w1, w2 = x[:, 0:1], x[:, 1:2], x[:, 2:3], x[:, 3:4]
        u_h, u_k, ax, ay = u
        al1, al2 = leg_accelerations(p, th1, th2, w1, w2, u_h, u_k, ax, ay)
        return concat_states([w1, w2, al1, al2])

    def _native_bodies(self):
        """C of :meth:`outputs` and :meth:`derivatives` (:func:`leg_accelerations`)."""
        out = ("  const double th1 = x[0], th2 = x[1], w1 = x[2], w2 = x[3];\n"
               "  y[0][0] = th1 + P[8]; y[1][0] = th2 + P[8]; y[2][0] = w1; y[3][0] = w2;\n"
               "  y[4][0] = th1 - th2; y[5][0] = w1 - w2;")
        # Cramer's rule as leg_accelerations; open hip inputs point at zeros
        der = ("  const double th1 = x[0], th2 = x[1], w1 = x[2], w2 = x[3];\n"
               "  const double u_h = u[0][0], u_k = u[1][0];\n"
               f"{_terms_c(2)}"
               "  const double r1 = u_h - u_k - h1, r2 = u_k - h2;\n"
               "  const double det = d11 * d22 - d12 * d12;\n"
               "  dx[0] = w1; dx[1] = w2;\n"
               "  dx[2] = (d22 * r1 - d12 * r2) / det; dx[3] = (d11 * r2 - d12 * r1) / det;")
        return out, der


class Leg2LinkInverse(_LegBlock):
    """Joint torques of the two-link leg from its motion: the paper's forward solution (eq. 11).

    ``u_k = D12 th1'' + D22 th2'' + C2 + K2`` (on the leg) and
    ``u_h = D11 th1'' + D12 th2'' + C1 + K1 + u_k`` (on the thigh from the pelvis), with
    the terms and parameters of ``plant.leg_2link`` (same defaults and ``convention``).
    Fed with Winter's A.3 segment kinematics and hip-marker accelerations, these are the
    paper's Fig. 2 torques.  The model has no ground reaction: in stance they are not
    the joint moments.
    """

    type_name = "dynamics.leg_2link_inverse"
    inputs = (Port("thigh_angle", 1, unit="rad", doc="theta_1 (convention)"),
              Port("thigh_rate", 1, unit="rad/s", doc="theta_1'"),
              Port("thigh_acc", 1, unit="rad/s^2", doc="theta_1''"),
              Port("leg_angle", 1, unit="rad", doc="theta_2 (convention)"),
              Port("leg_rate", 1, unit="rad/s", doc="theta_2'"),
              Port("leg_acc", 1, unit="rad/s^2", doc="theta_2''"),
              *_HIP_ACC)
    output_ports = (Port("hip_torque", 1, unit="N*m", doc="u_h: hip torque on the thigh"),
                    Port("knee_torque", 1, unit="N*m", doc="u_k: knee torque on the leg"))
    params = (*_THIGH, *_LEG, _G, _CONVENTION)

    def outputs(self, t, x, u, p):
        th1, w1, al1, th2, w2, al2, ax, ay = u
        u_h, u_k = leg_torques(p, th1 - p.offset, th2 - p.offset, w1, w2, al1, al2, ax, ay)
        return [u_h, u_k]

    def _native_bodies(self):
        """C of :meth:`outputs` (:func:`leg_torques`); no derivatives."""
        out = ("  const double th1 = u[0][0] - P[8], w1 = u[1][0], al1 = u[2][0];\n"
               "  const double th2 = u[3][0] - P[8], w2 = u[4][0], al2 = u[5][0];\n"
               f"{_terms_c(6)}"
               "  const double u_k = d12 * al1 + d22 * al2 + h2;\n"
               "  y[0][0] = d11 * al1 + d12 * al2 + h1 + u_k; y[1][0] = u_k;")
        return out, ""


class KneeSwing(_LegBlock):
    """Knee-only leg dynamics driven by a given thigh motion: eqs. (20)-(25).

    ``(I2 + m2 a2^2) th2'' = u_k - d`` with
    ``d = m2 l1 a2 (cos(th1 - th2) th1'' - sin(th1 - th2) th1'^2)
    + m2 a2 (cos(th2) xh'' + sin(th2) yh'' + sin(th2) g)``, the second row of eq. (11)
    of ``plant.leg_2link`` with the thigh angle, rate and acceleration as inputs.  With
    the defaults ``m2 l1 a2 = 0.2797``, ``m2 a2 = 0.8908`` and
    ``I2 + m2 a2^2 = 0.2864`` are eq. (25)'s numbers; the linear part is the paper's
    ``H(s) = 1/(0.2864 s^2) = 3.492/s^2`` from knee torque to leg angle.

    Eq. (20) as printed has ``cos(theta_1) xh''``: the second row of (14) (and the
    paper's own (21), (22) and (25)) has ``cos(theta_2)``, which is what the Lagrangian
    gives, since the horizontal hip acceleration acts on the leg's centre of mass along
    the leg's direction; this block uses ``cos(theta_2)``.

    States ``[theta_2, theta_2']`` (paper convention).  ``knee_angle`` is the flexion
    ``theta_1 - theta_2`` and depends on the thigh input at the same instant.
    """

    type_name = "plant.knee_swing"
    kind = "continuous"
    inputs = (Port("torque", 1, unit="N*m", doc="u_k: knee torque on the leg"),
              Port("thigh_angle", 1, unit="rad", doc="theta_1 (convention)"),
              Port("thigh_rate", 1, unit="rad/s", doc="theta_1'"),
              Port("thigh_acc", 1, unit="rad/s^2", doc="theta_1''"),
              *_HIP_ACC)
    output_ports = (Port("leg_angle", 1, unit="rad", doc="theta_2 (convention)"),
                    Port("leg_rate", 1, unit="rad/s", doc="theta_2'"),
                    Port("knee_angle", 1, unit="rad", doc="knee flexion theta_1 - theta_2"),
                    Port("knee_rate", 1, unit="rad/s", doc="knee flexion rate"))
    params = (*_LEG, _G, _CONVENTION,
              Param("leg0", 0.0, unit="rad", doc="initial leg angle (convention)"),
              Param("leg_rate0", 0.0, unit="rad/s", doc="initial leg rate"))
    states = (State("angle", 1, unit="rad", doc="theta_2 (paper convention)"),
              State("rate", 1, unit="rad/s", doc="theta_2'"))
    feedthrough = {"knee_angle": ("thigh_angle",), "knee_rate": ("thigh_rate",)}

    def initial_state(self, p, batch):
        offset = HALF_PI if p.convention == "winter" else 0.0
        return concat_states([np.reshape(np.asarray(v, dtype=float), (-1, 1))
                              for v in (p.leg0 - offset, p.leg_rate0)])

    def outputs(self, t, x, u, p):
        th2, w2 = x[:, 0:1], x[:, 1:2]
        th1, w1 = u[1] - p.offset, u[2]
        return [th2 + p.offset, w2, th1 - th2, w1 - w2]

    def derivatives(self, t, x, u, p):
        th2, w2 = x[:, 0:1], x[:, 1:2]
        u_k, th1, w1, al1, ax, ay = u
        return concat_states([w2, knee_acceleration(p, th1 - p.offset, w1, al1, th2, u_k, ax, ay)])

    _native_names = ("m2", "I2", "a2", "l1", "g")

    def _native_bodies(self):
        """C of :meth:`outputs` and :meth:`derivatives` (:func:`knee_acceleration`)."""
        out = ("  const double th2 = x[0], w2 = x[1], th1 = u[1][0] - P[5], w1 = u[2][0];\n"
               "  y[0][0] = th2 + P[5]; y[1][0] = w2; y[2][0] = th1 - th2; y[3][0] = w1 - w2;")
        der = ("  dx[0] = x[1];\n"
               "  dx[1] = simwire_leg_knee_acc(P, u[1][0] - P[5], u[2][0], u[3][0], x[0], u[0][0],\n"
               "                               u[4][0], u[5][0]);")
        return out, der
