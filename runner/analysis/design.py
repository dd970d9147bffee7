"""PD and PID design by the angle and magnitude conditions at a desired dominant pole.

A controller with one free real zero ``c`` and gain ``K`` puts a closed-loop pole at the
design point ``p`` when ``L(p) = K (p - c) F(p) = -1``, ``F`` being the plant times the
controller's fixed factors:

- angle condition ``angle(p - c) = 180 deg - angle F(p)`` gives ``c`` (a real zero can
  supply between 0 and 180 deg: otherwise the spec is out of reach for this controller);
- magnitude condition ``K = 1 / (|p - c| |F(p)|)``.

Controllers and their fixed factors ``F`` (``P`` the plant):

======================  ===========================================  ==================
discrete PD (eq. 28)    ``Ko + Kt (1 - z^-1)/T = K (z - c)/z``       ``P(z)/z``
continuous PD           ``kp + kd s = K (s - c)``                    ``P(s)``
discrete PID            ``kp + ki T z/(z-1) + kd (1 - z^-1)/T``      ``P (z - zi)/(z (z-1))``
continuous PID          ``kp + ki/s + kd s``                         ``P (s - zi)/s``
======================  ===========================================  ==================

so that ``Ko = K (1 - c)`` and ``Kt = K c T`` (the paper's eq. 28), and the PID's
integral zero ``zi`` is chosen first (default: a tenth of the design pole's real part,
close to the origin so that it hardly moves the dominant poles), the discrete forms
being those of ``control.pd_discrete`` and ``control.pid_discrete``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from ..errors import DiagramError
from .discrete import as_plant
from .specs import PoleSpec, dominant_pole
from .stepinfo import StepMetrics, step_metrics_sys
from .tf import as_tf, zpk


@dataclass
class Design:
    """A controller designed at a dominant pole, with its closed loop.

    Attributes
    ----------
    kind : str
        ``"pd"`` or ``"pid"``.
    plant, controller, open_loop, closed_loop : control.TransferFunction
        ``P``, ``C``, ``C P`` and ``C P / (1 + C P)`` (discrete with the plant's ``dt``).
    point : complex
        The design point (upper half plane), in the plant's plane.
    gains : dict
        ``kp``, ``kd`` (and ``ki``); a discrete PD also under the paper's names ``Ko``, ``Kt``.
    zero, K : float
        The compensator zero from the angle condition and the gain from the magnitude one.
    integral_zero : float or None
        The PID's integral zero (same plane as ``point``).
    poles, zeros : ndarray
        Closed-loop poles and zeros; ``gain`` the ratio of leading coefficients (eq. 33).
    step : StepMetrics or None
        Closed-loop unit-step metrics (None if the loop is not stable).
    spec : PoleSpec or None
        The specification the point came from.
    """

    kind: str
    plant: object
    controller: object
    open_loop: object
    closed_loop: object
    point: complex
    gains: dict
    zero: float
    K: float
    integral_zero: float | None = None
    poles: np.ndarray = field(default_factory=lambda: np.zeros(0))
    zeros: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gain: float = 0.0
    step: StepMetrics | None = None
    spec: PoleSpec | None = None

    @property
    def dt(self):
        return self.plant.dt or None

    def as_dict(self) -> dict:
        pair = lambda v: [float(np.real(v)), float(np.imag(v))]  # noqa: E731
        num, den = self.closed_loop.num[0][0], self.closed_loop.den[0][0]
        return {"kind": self.kind, "dt": self.dt, "spec": self.spec.as_dict() if self.spec else None,
                "design_point": pair(self.point), "gains": self.gains, "zero": self.zero,
                "loop_gain_K": self.K, "integral_zero": self.integral_zero,
                "plant": _tf_dict(self.plant), "controller": _tf_dict(self.controller),
                "closed_loop": {"num": list(map(float, num)), "den": list(map(float, den)),
                                "poles": [pair(p) for p in self.poles],
                                "zeros": [pair(z) for z in self.zeros], "gain": self.gain},
                "step": self.step.as_dict() if self.step else None}


def _tf_dict(sys):
    return {"num": [float(c) for c in sys.num[0][0]], "den": [float(c) for c in sys.den[0][0]],
            "dt": sys.dt or None}


def _value(sys, point):
    """``sys(point)`` from the coefficients (no warnings on poles at the origin)."""
    return complex(np.polyval(sys.num[0][0], point) / np.polyval(sys.den[0][0], point))


def angle_zero(fixed, point):
    """The real zero ``c`` and gain ``K`` with ``K (point - c) fixed(point) = -1``.

    Raises
    ------
    DiagramError
        If ``point`` is on the real axis, or no real zero supplies the missing angle.
    """
    point = complex(point)
    if point.imag < 0:
        point = point.conjugate()
    if point.imag <= 1e-12 * max(1.0, abs(point)):
        raise DiagramError("the design point is on the real axis: the angle condition needs a "
                           "complex pole (overshoot > 0)")
    F = _value(fixed, point)
    if not np.isfinite(F) or F == 0:
        raise DiagramError(f"the plant is singular at the design point {point:.4g}")
    phi = math.remainder(math.pi - np.angle(F), 2 * math.pi)  # angle (point - c) must have
    if not 0 < phi < math.pi:
        raise DiagramError(f"one real zero cannot add the {math.degrees(phi):.1f} deg the design "
                           f"point needs (it adds between 0 and 180 deg); choose other specs "
                           f"or a lead compensator")
    c = point.real - point.imag / math.tan(phi)
    K = 1.0 / (abs(point - c) * abs(F))
    return float(c), float(K)


def _close(kind, plant, controller, point, gains, c, K, zi=None, spec=None):
    open_loop = controller * plant
    closed = ct.feedback(open_loop, 1)
    zeros, poles, gain = zpk(closed)
    stable = np.all(np.abs(poles) < 1) if plant.dt else np.all(poles.real < 0)
    step = step_metrics_sys(closed) if stable else None
    return Design(kind, plant, controller, open_loop, closed, complex(point), gains, c, K, zi,
                  poles, zeros, gain, step, spec)


def design_pd(plant, point, spec=None):
    """PD at a design point: the paper's discrete ``D(z)`` or a continuous ``kp + kd s``.

    Parameters
    ----------
    plant : control.TransferFunction or str
        Discrete (then ``D(z) = Ko + Kt (1 - z^-1)/T``, eq. 28) or continuous.
    point : complex
        Desired closed-loop pole in the plant's plane.

    Returns
    -------
    Design
    """
    P = as_tf(plant)
    if P.dt:
        T = float(P.dt)
        z = ct.tf([1.0, 0.0], [1.0], T)
        c, K = angle_zero(P / z, point)
        Ko, Kt = K * (1.0 - c), K * c * T
        C = ct.tf([Ko * T + Kt, -Kt], [T, 0.0], T)   # eq. (28)
        gains = {"Ko": Ko, "Kt": Kt, "kp": Ko, "kd": Kt}
    else:
        c, K = angle_zero(P, point)
        gains = {"kp": -K * c, "kd": K}
        C = ct.tf([K, -K * c], [1.0])
    return _close("pd", P, C, point, gains, c, K, spec=spec)


def design_pid(plant, point, integral_zero=None, spec=None):
    """PID at a design point, the integral zero chosen first (see the module docstring).

    Parameters
    ----------
    integral_zero : float, optional
        Integral zero in the s-plane (rad/s, negative); mapped by ``exp(sT)`` for a
        discrete plant.  Default: ``0.1 * Re(s_d)``, ``s_d`` the design pole in the
        s-plane (``log(z)/T`` for a discrete one).
    """
    P = as_tf(plant)
    point = complex(point)
    T = float(P.dt) if P.dt else None
    s_point = np.log(point) / T if T else point
    si = 0.1 * s_point.real if integral_zero is None else float(integral_zero)
    if not si < 0:
        raise DiagramError(f"the integral zero must be negative (stable), got {si:g}")
    if T:
        zi = float(np.exp(si * T))
        fixed = P * ct.tf([1.0, -zi], [1.0, -1.0, 0.0], T)
        c, K = angle_zero(fixed, point)
        kd = K * zi * c * T
        kp = K * (zi + c) - 2.0 * kd / T
        ki = (K - kp - kd / T) / T
        C = ct.tf(K * np.poly([zi, c]), [1.0, -1.0, 0.0], T)
    else:
        zi = si
        c, K = angle_zero(P * ct.tf([1.0, -zi], [1.0, 0.0]), point)
        kp, ki, kd = -K * (zi + c), K * zi * c, K
        C = ct.tf([kd, kp, ki], [1.0, 0.0])
    return _close("pid", P, C, point, {"kp": kp, "ki": ki, "kd": kd}, c, K, zi, spec)


def design(plant, kind="pd", overshoot=None, rise_time=None, dt=None, hold="zoh",
           formulas="paper", rise=None, integral_zero=None, point=None):
    """PD/PID design from time-domain specs (or a given design point).

    Parameters
    ----------
    plant : str or control.TransferFunction
        Continuous or discrete plant (``"3.492/s^2"``).
    kind : {"pd", "pid"}
    overshoot, rise_time : float
        Percent overshoot and rise time (s) of the dominant pole pair.
    dt : float or str, optional
        Sample time: a continuous plant is discretized with ``hold`` and the controller
        is discrete.  A discrete plant brings its own.
    hold : str
        Discretization method (``zoh``, ``foh``, ``tustin``, ``matched``).
    formulas, rise : str
        Spec formulas (see :mod:`simwire.analysis.specs`).
    point : complex, optional
        Use this design point instead of the specs.

    Returns
    -------
    Design

    Examples
    --------
    The paper's design (Ko = 314.6, Kt = 8.27)::

        design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh")
    """
    if kind not in ("pd", "pid"):
        raise DiagramError(f"unknown controller kind {kind!r}; use pd or pid")
    P = as_plant(plant, dt, hold)
    T = P.dt or None
    spec = None
    if point is None:
        if overshoot is None or rise_time is None:
            raise DiagramError("give overshoot and rise time (or a design point)")
        spec = dominant_pole(overshoot, rise_time, T=T, formulas=formulas, rise=rise)
        point = spec.point
    if kind == "pd":
        return design_pd(P, point, spec=spec)
    return design_pid(P, point, integral_zero=integral_zero, spec=spec)
