"""Continuous-to-discrete conversion: ``c2d(sys, T, method)``.

``zoh``, ``foh``, ``tustin`` (``bilinear``), ``impulse``, ``euler`` and
``backward_diff`` go through :func:`control.sample_system` (scipy's ``cont2discrete``).
Its ``foh`` is the triangle (non-causal first-order) hold, MATLAB's ``c2d(..., 'foh')``,
which is what the knee-prosthesis paper used for eq. (27).  ``matched`` is done here,
because python-control's version divides by the DC gain and so fails on the integrators
that plants such as ``3.492/s^2`` have.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..errors import DiagramError
from .tf import as_tf, sample_time

METHODS = ("zoh", "foh", "tustin", "bilinear", "matched", "impulse", "euler", "backward_diff")


def c2d(sys, T, method="zoh"):
    """Discretize a continuous system with sample time ``T``.

    Parameters
    ----------
    sys : control.TransferFunction, control.StateSpace or str
        The continuous system (an expression in ``s`` is parsed with :func:`parse_tf`).
    T : float or str
        Sample time in s (``"1/69.9"`` allowed).
    method : str
        One of :data:`METHODS`.  ``matched`` maps poles and zeros by ``z = exp(sT)``,
        puts all zeros at infinity but one at ``z = -1`` (the result is strictly proper,
        with the one-sample delay a zero-order hold also has), and matches the gain at
        low frequency: at DC, or for ``m`` net integrators the gain of ``s^m H(s)``
        against ``((z-1)/T)^m H(z)`` at ``z = 1``.

    Returns
    -------
    control.TransferFunction or control.StateSpace
        Same type as the input (a transfer function for an expression).
    """
    if isinstance(sys, str):
        sys = as_tf(sys)
    T = sample_time(T)
    if T is None:
        raise DiagramError("c2d needs a positive sample time")
    if not isinstance(sys, (ct.TransferFunction, ct.StateSpace)):
        raise DiagramError(f"c2d: expected a transfer function or state space, got {type(sys).__name__}")
    if sys.dt:
        raise DiagramError(f"c2d: the system is already discrete (dt = {sys.dt:g})")
    method = {"bilinear": "tustin"}.get(method, method)
    if method not in METHODS:
        raise DiagramError(f"c2d: unknown method {method!r}; use one of {', '.join(METHODS)}")
    if method == "matched":
        return _matched(as_tf(sys), T)
    return ct.sample_system(sys, T, method="bilinear" if method == "tustin" else method,
                            copy_names=False)


def as_plant(plant, dt=None, hold="zoh"):
    """A SISO plant, sampled with ``hold`` when ``dt`` is given and the plant is continuous.

    ``plant`` may be an expression in ``s`` or (with ``dt``) in ``z``, or an LTI system.
    """
    T = sample_time(dt)
    if isinstance(plant, str) and T is not None and "z" in plant:
        P = as_tf(plant, dt=T)
    else:
        P = as_tf(plant)
    if P.dt and T is not None and abs(P.dt - T) > 1e-12 * T:
        raise DiagramError(f"the plant's sample time {P.dt:g} s differs from dt = {T:g} s")
    return c2d(P, T, hold) if T is not None and not P.dt else P


def _low_frequency_gain(roots_num, roots_den, gain, at):
    """``gain * prod(at - z) / prod(at - p)`` over the roots not at ``at`` (and their count)."""
    near = lambda r: abs(r - at) < 1e-9 * max(1.0, abs(at))  # noqa: E731 - tiny predicate
    zn = [r for r in roots_num if not near(r)]
    pn = [r for r in roots_den if not near(r)]
    m = (len(roots_den) - len(pn)) - (len(roots_num) - len(zn))
    value = gain * np.prod([at - r for r in zn]) / np.prod([at - r for r in pn])
    return value, m


def _matched(sys, T):
    num, den = np.trim_zeros(sys.num[0][0], "f"), np.trim_zeros(sys.den[0][0], "f")
    zs, ps = np.roots(num), np.roots(den)
    if len(zs) > len(ps):
        raise DiagramError("c2d matched: the system is improper (more zeros than poles)")
    zz = list(np.exp(zs * T)) + [-1.0] * max(0, len(ps) - len(zs) - 1)
    pz = list(np.exp(ps * T))
    kc, m = _low_frequency_gain(zs, ps, num[0] / den[0], 0.0)
    kd_unit, _ = _low_frequency_gain(zz, pz, 1.0, 1.0)  # same m: s = 0 maps to z = 1
    # near DC: H(s) ~ kc / s^m and H(z) ~ K kd_unit / (z - 1)^m with z - 1 ~ s T
    K = (kc * T ** m / kd_unit).real
    numd = np.real_if_close(K * np.poly(zz)) if zz else np.array([K])
    dend = np.real_if_close(np.poly(pz))
    return ct.tf(np.real(numd), np.real(dend), T)
