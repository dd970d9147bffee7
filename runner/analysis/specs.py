"""Dominant-pole specifications from percent overshoot and rise time.

Two sets of formulas:

``formulas="paper"`` — the knee-prosthesis paper, eqs. (29)-(32), exactly as it computed:

- (29) ``zeta = sqrt(ln(OS/100)^2 / (pi^2 + ln(OS/100)^2))``;
- (30) ``w = (1.76 zeta^3 - 0.417 zeta^2 + 1.039 zeta + 1) / t_r``.  The paper calls
  this ``w_d`` but (31) uses it as the *natural* frequency, and so do we;
- (31) ``s = -zeta w +- j w sqrt(1 - zeta^2)``;  (32) ``z = exp(s T)``.

Eq. (30) is Nise's fit of the normalized 10-90 % rise time of a second-order step with
its cubic coefficient 1.768 printed as 1.76.

``formulas="standard"`` — ``zeta = -ln(OS/100) / sqrt(pi^2 + ln^2(OS/100))`` (the same
number as (29) for 0 < OS < 100, written without the square root of a square), and
``w_n`` from the rise time by ``rise``:

- ``"nise"`` (default): ``w_n t_r = 1.768 zeta^3 - 0.417 zeta^2 + 1.039 zeta + 1``
  (Nise, *Control Systems Engineering*, 10-90 % rise time; within about 1 % for
  0.1 < zeta < 0.9);
- ``"franklin"``: ``w_n = 1.8 / t_r`` (Franklin, Powell & Emami-Naeini, 10-90 %; exact
  near zeta = 0.5 only);
- ``"exact"``: the 10-90 % rise time of the exact second-order step, solved numerically;
- ``"0-100"``: the first crossing of the final value, ``t_r = (pi - acos zeta) / w_d``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..errors import DiagramError
from .tf import sample_time

FORMULAS = ("paper", "standard")
RISE_MODELS = ("paper", "nise", "franklin", "exact", "0-100")


@dataclass(frozen=True)
class PoleSpec:
    """A desired dominant pole pair and where it came from.

    Attributes
    ----------
    overshoot : float
        Percent overshoot asked for.
    rise_time : float
        Rise time asked for, s.
    zeta, wn : float
        Damping ratio and natural frequency (rad/s).
    s : complex
        The upper s-plane pole ``-zeta wn + j wn sqrt(1 - zeta^2)``.
    T : float or None
        Sample time; then ``z = exp(s T)`` is set.
    z : complex or None
        The upper z-plane pole.
    formulas, rise : str
        Which formulas gave ``zeta`` and ``wn``.
    """

    overshoot: float
    rise_time: float
    zeta: float
    wn: float
    s: complex
    T: float | None = None
    z: complex | None = None
    formulas: str = "paper"
    rise: str = "paper"

    @property
    def wd(self) -> float:
        """Damped frequency ``wn sqrt(1 - zeta^2)``, rad/s."""
        return self.wn * math.sqrt(max(0.0, 1.0 - self.zeta ** 2))

    @property
    def point(self) -> complex:
        """The design point: ``z`` for a discrete design, ``s`` otherwise."""
        return self.z if self.z is not None else self.s

    def as_dict(self) -> dict:
        out = {"overshoot_percent": self.overshoot, "rise_time_s": self.rise_time,
               "formulas": self.formulas, "rise_model": self.rise, "zeta": self.zeta,
               "wn_rad_s": self.wn, "wd_rad_s": self.wd, "s": [self.s.real, self.s.imag]}
        if self.z is not None:
            out.update(T_s=self.T, z=[self.z.real, self.z.imag])
        return out


def zeta_from_overshoot(overshoot, formulas="standard"):
    """Damping ratio of a second-order system overshooting ``overshoot`` percent."""
    if not 0 < overshoot < 100:
        raise DiagramError(f"overshoot must be between 0 and 100 %, got {overshoot:g}")
    ln = math.log(overshoot / 100.0)
    if formulas == "paper":  # eq. (29) as printed
        return math.sqrt(ln ** 2 / (math.pi ** 2 + ln ** 2))
    return -ln / math.sqrt(math.pi ** 2 + ln ** 2)


def _step(tau, zeta):
    """Unit step of ``1/(s^2 + 2 zeta s + 1)`` at normalized time ``tau`` (0 < zeta < 1)."""
    wd = math.sqrt(1.0 - zeta ** 2)
    return 1.0 - math.exp(-zeta * tau) * (math.cos(wd * tau) + zeta / wd * math.sin(wd * tau))


def normalized_rise_time(zeta, rise="nise"):
    """``wn * t_r`` for a rise-time model of :data:`RISE_MODELS`."""
    if not 0 < zeta < 1:
        raise DiagramError(f"damping ratio must be between 0 and 1 for a rise-time spec, got {zeta:g}")
    if rise == "paper":
        return 1.76 * zeta ** 3 - 0.417 * zeta ** 2 + 1.039 * zeta + 1.0
    if rise == "nise":
        return 1.768 * zeta ** 3 - 0.417 * zeta ** 2 + 1.039 * zeta + 1.0
    if rise == "franklin":
        return 1.8
    first_peak = math.pi / math.sqrt(1.0 - zeta ** 2)  # the step passes 1 before it
    if rise == "0-100":
        return (math.pi - math.acos(zeta)) / math.sqrt(1.0 - zeta ** 2)
    if rise == "exact":
        cross = [brentq(lambda tau: _step(tau, zeta) - level, 0.0, first_peak) for level in (0.1, 0.9)]
        return cross[1] - cross[0]
    raise DiagramError(f"unknown rise-time model {rise!r}; use one of {', '.join(RISE_MODELS)}")


def dominant_pole(overshoot, rise_time, T=None, formulas="paper", rise=None):
    """The dominant pole pair for a percent overshoot and a rise time.

    Parameters
    ----------
    overshoot : float
        Percent overshoot (20 for 20 %).
    rise_time : float
        Rise time in s.
    T : float or str, optional
        Sample time; the pole is then also mapped to ``z = exp(sT)`` (eq. 32).
    formulas : {"paper", "standard"}
        See the module docstring.
    rise : str, optional
        Rise-time model (:data:`RISE_MODELS`); default ``"paper"`` with the paper's
        formulas, ``"nise"`` with the standard ones.

    Returns
    -------
    PoleSpec
    """
    if formulas not in FORMULAS:
        raise DiagramError(f"unknown formulas {formulas!r}; use paper or standard")
    if not (rise_time > 0 and np.isfinite(rise_time)):
        raise DiagramError(f"rise time must be positive, got {rise_time!r}")
    rise = rise or ("paper" if formulas == "paper" else "nise")
    zeta = zeta_from_overshoot(float(overshoot), formulas)
    wn = normalized_rise_time(zeta, rise) / float(rise_time)
    s = complex(-zeta * wn, wn * math.sqrt(1.0 - zeta ** 2))  # eq. (31)
    T = sample_time(T)
    z = None
    if T is not None:
        if s.imag * T >= math.pi:
            raise DiagramError(f"sample time {T:g} s is too long for this pole: w_d T = "
                               f"{s.imag * T:.3g} >= pi (the pole aliases); sample faster")
        z = complex(np.exp(s * T))  # eq. (32)
    return PoleSpec(float(overshoot), float(rise_time), zeta, wn, s, T, z, formulas, rise)
