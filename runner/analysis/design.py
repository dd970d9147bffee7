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
    misses : list of SpecMiss
        The step metrics that miss the spec by more than the tolerance (see
        :func:`spec_misses`); empty when the design meets it or has no spec.
    note : str or None
        Why the design misses its spec (the closed loop's zeros and extra poles near the
        dominant pair, which the dominant-pole formulas ignore), or None.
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
    misses: list = field(default_factory=list)
    note: str | None = None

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
                "step": self.step.as_dict() if self.step else None,
                "spec_misses": [m.as_dict() for m in self.misses], "note": self.note}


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
    d = Design(kind, plant, controller, open_loop, closed, complex(point), gains, c, K, zi,
               poles, zeros, gain, step, spec)
    if spec is not None:
        d.misses = spec_misses(d)
        d.note = miss_note(d)
    return d


# ----------------------------------------------------------------------------- spec check
TOLERANCE = 0.10     # relative miss of a step metric that earns a note
NEAR = 5.0           # a zero or pole within NEAR x the dominant real part is not negligible


@dataclass(frozen=True)
class SpecMiss:
    """A closed-loop step metric that misses its specification.

    Attributes
    ----------
    quantity : str
        ``"overshoot"`` (percent) or ``"rise time"`` (s, the spec's rise-time model).
    asked, achieved : float
        The spec and the simulated closed loop's value.
    unit : str
        ``"%"`` or ``"s"``.
    """

    quantity: str
    asked: float
    achieved: float
    unit: str

    @property
    def ratio(self) -> float:
        """``achieved / asked``."""
        return self.achieved / self.asked

    def as_dict(self) -> dict:
        return {"quantity": self.quantity, "asked": self.asked, "achieved": self.achieved,
                "unit": self.unit, "ratio": self.ratio}

    def __str__(self) -> str:
        return (f"{self.quantity} {self.achieved:.4g} {self.unit} for {self.asked:.4g} {self.unit} asked "
                f"({self.ratio:.2f}x)")


def spec_misses(d, tolerance=TOLERANCE) -> list:
    """The step metrics of design ``d`` that miss its spec by more than ``tolerance``.

    Overshoot misses when it is off by more than ``tolerance`` relative and 1 percentage
    point; rise time when it is off by more than ``tolerance`` relative and, for a
    discrete loop, one sample period (sampled step responses cross levels only at
    samples).  An unstable loop has no step to compare: no misses, its note says so.

    Parameters
    ----------
    d : Design
        A design with its ``spec`` and closed-loop ``step`` metrics.
    tolerance : float
        Relative miss allowed.

    Returns
    -------
    list of SpecMiss
    """
    s = d.spec
    if s is None or d.step is None:
        return []
    rise = _rise_time(d)
    misses = []
    if abs(d.step.overshoot - s.overshoot) > max(tolerance * s.overshoot, 1.0):
        misses.append(SpecMiss("overshoot", float(s.overshoot), float(d.step.overshoot), "%"))
    if np.isfinite(rise) and abs(rise - s.rise_time) > max(tolerance * s.rise_time, d.dt or 0.0):
        label = "rise time 0-100 %" if s.rise == "0-100" else "rise time 10-90 %"
        misses.append(SpecMiss(label, float(s.rise_time), float(rise), "s"))
    return misses


def _rise_time(d) -> float:
    """The rise time the spec's model speaks of: 10-90 %, or to the first crossing of 100 %."""
    if d.spec.rise == "0-100":
        return step_metrics_sys(d.closed_loop, rise_limits=(0.0, 1.0)).rise_time
    return d.step.rise_time


def miss_note(d) -> str | None:
    """Why design ``d`` misses its spec, or None when it meets it.

    Names the controller's zeros and the extra closed-loop real poles whose real part
    (in the s-plane) is within ``NEAR`` times the dominant pair's, leaving out pole-zero
    pairs that nearly cancel.

    Parameters
    ----------
    d : Design
        A design whose ``misses`` are set.

    Returns
    -------
    str or None
    """
    if d.spec is not None and d.step is None:
        return "the closed loop is not stable: the design point is not a dominant pole; choose other specs"
    if not d.misses:
        return None
    to_s = (lambda r: np.log(complex(r)) / d.dt) if d.dt else complex  # noqa: E731
    sd = to_s(d.point)
    plane = "z" if d.dt else "s"
    extra = [p for p in d.poles if min(abs(p - d.point), abs(p - np.conj(d.point))) > 1e-6 * max(1, abs(p))]

    def matters(r, partners):
        # near the pair, and not cancelled by a partner (a pole-zero dipole hardly shows)
        close = abs(to_s(r).real) < NEAR * abs(sd.real)
        return close and all(abs(to_s(r) - to_s(q)) > 0.05 * abs(sd) for q in partners)

    def where(v):
        s_text = f"s = {to_s(v).real:.4g} rad/s, " if d.dt else ""
        return f"at {plane} = {v:.4g} ({s_text}{abs(to_s(v).real / sd.real):.2g}x the pair's real part)"
    own = [(f"the zero the {d.kind.upper()} adds", d.zero)]
    if d.integral_zero is not None:
        own.append(("its integral zero", d.integral_zero))
    causes = [f"{what} {where(v)}" for what, v in own if matters(v, extra)]
    causes += [f"a closed-loop pole {where(p.real)}" for p in extra if not p.imag and matters(p, d.zeros)]
    why = (" and ".join(causes) + (" lies" if len(causes) == 1 else " lie") + " close to it") if causes else \
        "the loop is not the second-order system the formulas assume"
    return (f"the design misses its spec: {'; '.join(map(str, d.misses))}. The specs place only the dominant "
            f"pole pair ({plane} = {d.point.real:.4g} +- {abs(d.point.imag):.4g}j), assuming a second-order "
            f"loop without zeros; but {why}. Check the step response, ask for less overshoot (or a slower "
            f"rise), or filter the reference to cancel the zero.")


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
