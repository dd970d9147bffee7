"""Root locus of ``1 + k L = 0``: data (:func:`root_locus_map`) and figure (:func:`root_locus_plot`).

The map is computed here as the roots of ``den(L) + k num(L)`` at each gain (python-control
only picks the default gains), and the roots of successive gains are paired by an optimal
assignment (:func:`scipy.optimize.linear_sum_assignment`), so each column of ``roots`` is
one continuous branch.  The plot draws the branches, the open-loop poles (x) and zeros
(o), an optional design point, and a damping / natural-frequency grid: rays and circles
in the s-plane; in the z-plane the unit circle, constant-zeta spirals ``z = exp(sT)`` and
constant-``wn`` curves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import DiagramError
from .tf import as_tf


@dataclass
class RootLocusData:
    """Root-locus branches of ``1 + k L``.

    Attributes
    ----------
    sys : control.TransferFunction
        The open loop ``L``.
    gains : ndarray, shape (n,)
        Increasing gains.
    roots : ndarray, shape (n, order)
        Closed-loop poles; column ``j`` is one branch, continuous in the gain.
    poles, zeros : ndarray
        Open-loop poles (where the branches start) and finite zeros.
    dt : float or None
        Sample time of a discrete locus.
    """

    sys: object
    gains: np.ndarray
    roots: np.ndarray
    poles: np.ndarray
    zeros: np.ndarray
    dt: float | None = None

    def at(self, gain):
        """Closed-loop poles at one gain (computed, not interpolated)."""
        return _roots(self.sys, float(gain))


def _coefficients(sys):
    num, den = np.trim_zeros(sys.num[0][0], "f"), np.trim_zeros(sys.den[0][0], "f")
    if num.size > den.size:
        raise DiagramError("root locus: the open loop is improper (more zeros than poles)")
    return np.concatenate([np.zeros(den.size - num.size), num]), den


def _roots(sys, k):
    num, den = _coefficients(sys)
    return np.roots(den + k * num)


def _order_branches(rows):
    """Reorder each row's roots to continue the branches of the row before."""
    out = [np.asarray(rows[0])]
    for row in rows[1:]:
        prev = out[-1]
        cost = np.abs(prev[:, None] - row[None, :])
        cost = np.where(np.isfinite(cost), cost, 1e300)
        _, cols = linear_sum_assignment(cost)
        out.append(row[cols])
    return np.vstack(out)


def root_locus_map(sys, gains=None, dt=None, extra_gains=()):
    """Root-locus branches of ``1 + k L(s or z) = 0``.

    Parameters
    ----------
    sys : control.TransferFunction or str
        The open loop ``L`` (SISO, proper), continuous or discrete.
    gains : array_like, optional
        Gains (>= 0) to evaluate; default: python-control's choice, from 0 up to where
        the branches approach the zeros or asymptotes.
    dt : float, optional
        Sample time when ``sys`` is an expression in ``z``.
    extra_gains : sequence of float
        Gains added to the others (e.g. a design gain, so it lies on the data).

    Returns
    -------
    RootLocusData
    """
    L = as_tf(sys, dt=dt)
    _coefficients(L)
    if gains is None:  # python-control's choice; abs() folds its -0.0 into 0
        gains = np.abs(np.asarray(ct.root_locus_map(L).gains, float))
    gains = np.union1d(np.asarray(gains, float).ravel(), np.asarray(extra_gains, float).ravel())
    if gains.size == 0 or not np.all(np.isfinite(gains)) or np.any(gains < 0):
        raise DiagramError("root locus: gains must be finite numbers >= 0")
    roots = _order_branches([_roots(L, k) for k in gains])
    num, den = _coefficients(L)
    zeros = np.roots(np.trim_zeros(num, "f")) if np.any(num) else np.zeros(0)
    return RootLocusData(L, gains, roots, np.roots(den), zeros, L.dt or None)


def gain_at(sys, point):
    """The gain ``k = -1 / L(point)`` putting a closed-loop pole at ``point``.

    Returns ``(k, angle_error_deg)``: ``k`` real only if ``point`` is on the locus, i.e.
    when the angle error (of ``L(point)`` from 180 deg) is zero.
    """
    L = as_tf(sys)
    value = complex(np.polyval(L.num[0][0], point) / np.polyval(L.den[0][0], point))
    error = math.degrees(math.remainder(np.angle(value) - math.pi, 2 * math.pi))
    return 1.0 / abs(value), error


# ----------------------------------------------------------------------------- plotting
def _limits(data, design_point):
    """Square axes around the poles, zeros, design point (and the unit circle)."""
    pts = list(data.poles) + list(data.zeros)
    if design_point is not None:
        pts.append(complex(design_point))
    if data.dt:
        pts += [1, -1, 1j, -1j]
    pts = np.asarray([p for p in pts if np.isfinite(p)] or [0], complex)
    x0, x1 = float(pts.real.min()), float(pts.real.max())
    half = 0.6 * max(x1 - x0, 2 * float(np.abs(pts.imag).max()), 1.0)
    centre = 0.5 * (x0 + x1)
    return (centre - half, centre + half), (-half, half)


def _s_grid(ax, zetas, xlim, ylim):
    from matplotlib.ticker import MaxNLocator
    radius = math.hypot(max(map(abs, xlim)), max(map(abs, ylim)))
    for zeta in zetas:
        angle = math.acos(zeta)
        for sign in (1, -1):
            ax.plot([0, -radius * math.cos(angle)], [0, sign * radius * math.sin(angle)],
                    ":", color="grey", lw=0.7)
        ax.annotate(f"{zeta:.2g}", (-0.8 * radius * zeta, 0.8 * radius * math.sin(angle)),
                    size=7, color="grey")
    theta = np.linspace(math.pi / 2, 3 * math.pi / 2, 100)
    for wn in MaxNLocator(5).tick_values(0, radius)[1:]:
        ax.plot(wn * np.cos(theta), wn * np.sin(theta), ":", color="grey", lw=0.7)


def _z_grid(ax, zetas, n_wn=10):
    for zeta in zetas:  # constant zeta: z = exp(wn T (-zeta + j sqrt(1 - zeta^2))), up to Nyquist
        beta = math.sqrt(1 - zeta ** 2)
        wT = np.linspace(0, math.pi / beta, 200)
        z = np.exp(wT * (-zeta + 1j * beta))
        for part in (z, z.conj()):
            ax.plot(part.real, part.imag, ":", color="grey", lw=0.7)
        i = len(z) // 3
        ax.annotate(f"{zeta:.2g}", (z[i].real, z[i].imag), size=6, color="grey")
    zeta = np.linspace(0, 1, 100)
    for k in range(1, n_wn + 1):  # constant wn = k pi / (n_wn T)
        z = np.exp(k * math.pi / n_wn * (-zeta + 1j * np.sqrt(1 - zeta ** 2)))
        for part in (z, z.conj()):
            ax.plot(part.real, part.imag, ":", color="grey", lw=0.7)
        if k % 2 == 0:  # every other label: they crowd near z = 1
            ax.annotate(f"{k / n_wn:.1f}π/T", (z[0].real, z[0].imag), size=6, color="grey")


def root_locus_plot(data, ax=None, design_point=None, zeta_wn_grid=True, unit_circle=None,
                    zetas=None, gain=None, title=None):
    """Draw a root locus from :func:`root_locus_map` data.

    Parameters
    ----------
    data : RootLocusData
    ax : matplotlib Axes, optional
        Drawn into a new figure if not given.
    design_point : complex, optional
        Marked (with its conjugate) as a red star.
    zeta_wn_grid : bool
        Constant damping and natural-frequency curves.
    unit_circle : bool, optional
        Default: True for a discrete locus.
    zetas : sequence of float, optional
        Damping ratios of the grid (default 0.1 ... 0.9).
    gain : float, optional
        Also mark the closed-loop poles at this gain (squares).
    title : str, optional

    Returns
    -------
    matplotlib.axes.Axes
    """
    if ax is None:
        import matplotlib.pyplot as plt
        _fig, ax = plt.subplots(figsize=(6, 6))
    discrete = bool(data.dt)
    zetas = np.arange(1, 10) / 10 if zetas is None else zetas
    xlim, ylim = _limits(data, design_point)
    if zeta_wn_grid and discrete:
        _z_grid(ax, zetas)
    elif zeta_wn_grid:
        _s_grid(ax, zetas, xlim, ylim)
    if unit_circle or (unit_circle is None and discrete):
        circle = np.exp(1j * np.linspace(0, 2 * math.pi, 400))
        ax.plot(circle.real, circle.imag, "-", color="k", lw=0.8)
    for j in range(data.roots.shape[1]):
        ax.plot(data.roots[:, j].real, data.roots[:, j].imag, "-", lw=1.5)
    ax.plot(data.poles.real, data.poles.imag, "x", color="k", ms=9, mew=2, label="open-loop poles")
    if len(data.zeros):
        ax.plot(data.zeros.real, data.zeros.imag, "o", mfc="none", color="k", ms=8, mew=1.5,
                label="open-loop zeros")
    if gain is not None:
        r = data.at(gain)
        ax.plot(r.real, r.imag, "s", mfc="none", color="tab:green", ms=8, label=f"k = {gain:.4g}")
    if design_point is not None:
        p = complex(design_point)
        ax.plot([p.real, p.real], [p.imag, -p.imag], "*", color="red", ms=13, label="design point")
    ax.axhline(0, color="k", lw=0.3)
    ax.axvline(0, color="k", lw=0.3)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("Re z" if discrete else "Re s")
    ax.set_ylabel("Im z" if discrete else "Im s")
    default = f"discrete root locus (T = {data.dt:.4g} s)" if discrete else "root locus"
    ax.set_title(title or default)
    ax.legend(loc="best", fontsize=8)
    return ax
