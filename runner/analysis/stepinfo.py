"""Step-response metrics from a time series or from a system.

Definitions (``y0`` the initial value, ``yf`` the steady state, ``dy = yf - y0``):

- overshoot: ``100 (peak - yf) / |dy|`` percent, 0 if the response never passes ``yf``;
- rise time 10-90 %: from the first time ``y`` reaches ``y0 + 0.1 dy`` to the first time it
  reaches ``y0 + 0.9 dy``; rise time 0-90 %: from the start to the latter;
- settling time: the time after which ``|y - yf|`` stays within ``settling |dy|`` (2 %);
- peak and peak time: the extreme value in the direction of the step.

Crossing times are interpolated linearly between samples when ``interpolate`` is true
(the default for time series and continuous systems); for a discrete system the output is
a sequence of samples, so they are the first sample at or beyond a level, as
:func:`control.step_info` reports them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import control as ct
import numpy as np

from ..errors import DiagramError
from .tf import as_tf


@dataclass(frozen=True)
class StepMetrics:
    """Step-response metrics (times in s, overshoot in percent)."""

    overshoot: float
    rise_time: float
    rise_time_0_90: float
    settling_time: float
    peak: float
    peak_time: float
    steady_state: float
    initial: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


def _crossing(t, y, level, sign, interpolate):
    """First time ``sign * (y - level) >= 0`` (NaN if never)."""
    hits = np.nonzero(sign * (y - level) >= 0)[0]
    if not hits.size:
        return np.nan
    i = hits[0]
    if not interpolate or i == 0 or y[i] == y[i - 1]:
        return float(t[i])
    return float(t[i - 1] + (level - y[i - 1]) * (t[i] - t[i - 1]) / (y[i] - y[i - 1]))


def _settling(t, y, yf, band, interpolate):
    outside = np.nonzero(np.abs(y - yf) > band)[0]
    if not outside.size:
        return float(t[0])
    i = outside[-1]
    if i + 1 >= len(t):
        return np.nan  # still outside the band at the last sample
    if not interpolate:
        return float(t[i + 1])
    edge = yf + np.sign(y[i] - yf) * band  # where the response enters the band for good
    return float(t[i] + (edge - y[i]) * (t[i + 1] - t[i]) / (y[i + 1] - y[i]))


def step_metrics(t, y, y_final=None, y_initial=None, settling=0.02, rise_limits=(0.1, 0.9),
                 interpolate=True):
    """Metrics of a recorded step response.

    Parameters
    ----------
    t, y : array_like
        Time (s) and response, same length.
    y_final : float, optional
        Steady state (default: the last sample).
    y_initial : float, optional
        Value before the step (default: the first sample).
    settling : float
        Settling band as a fraction of the step size.
    rise_limits : (float, float)
        Fractions of the step for the rise time.
    interpolate : bool
        Interpolate crossing times between samples.

    Returns
    -------
    StepMetrics
    """
    t, y = np.asarray(t, float).ravel(), np.asarray(y, float).ravel()
    if t.size != y.size or t.size < 2:
        raise DiagramError(f"step_metrics: need matching time and response of length >= 2, "
                           f"got {t.size} and {y.size}")
    y0 = float(y[0] if y_initial is None else y_initial)
    yf = float(y[-1] if y_final is None else y_final)
    dy = yf - y0
    if dy == 0 or not np.isfinite(dy):
        raise DiagramError("step_metrics: the response has no step (final value equals the initial one)")
    sign = np.sign(dy)
    lo, hi = (_crossing(t, y, y0 + f * dy, sign, interpolate) for f in rise_limits)
    i_peak = int(np.argmax(sign * y))
    peak = float(y[i_peak])
    return StepMetrics(overshoot=max(0.0, 100.0 * sign * (peak - yf) / abs(dy)),
                       rise_time=hi - lo, rise_time_0_90=hi - float(t[0]),
                       settling_time=_settling(t, y, yf, settling * abs(dy), interpolate) - float(t[0]),
                       peak=peak, peak_time=float(t[i_peak] - t[0]), steady_state=yf, initial=y0)


def step_metrics_sys(sys, t=None, settling=0.02, rise_limits=(0.1, 0.9), interpolate=None):
    """Metrics of the unit-step response of a SISO system (python-control simulates it).

    ``t`` defaults to python-control's choice of time points; the steady state is the DC
    gain.  ``interpolate`` defaults to True for continuous and False for discrete systems.
    """
    sys = as_tf(sys) if not isinstance(sys, ct.StateSpace) else sys
    yf = complex(np.squeeze(sys.dcgain())).real
    if not np.isfinite(yf) or yf == 0:
        raise DiagramError(f"step metrics need a finite, non-zero DC gain (got {yf:g}); "
                           f"is the system unstable or does it have an integrator?")
    if t is not None and sys.dt:
        t = np.arange(0, float(np.max(t)) + 0.5 * sys.dt, sys.dt)
    response = ct.step_response(sys, t) if t is not None else ct.step_response(sys)
    y = np.squeeze(response.outputs)
    if interpolate is None:
        interpolate = not sys.dt
    return step_metrics(response.time, y, y_final=yf, y_initial=0.0, settling=settling,
                        rise_limits=rise_limits, interpolate=interpolate)


@dataclass(frozen=True)
class TrackingMetrics:
    """How a response follows a step of its reference.

    Times are in s from the step; ``overshoot`` in percent of the response's own step
    (``y_final - y_initial``, as :func:`step_metrics`); ``iae`` is ``integral |r - y| dt``
    from the step to the end of the record, ``steady_state_error`` ``r - y`` at the end;
    ``step_size`` is the reference's final value less the response's initial one.
    """

    step_time: float
    step_size: float
    overshoot: float
    rise_time: float
    settling_time: float
    iae: float
    steady_state_error: float

    def as_dict(self) -> dict:
        return asdict(self)


def step_index(r, rtol=1e-9):
    """Where a reference steps: the sample index of its only jump, 0 if it is constant.

    Parameters
    ----------
    r : array_like
        Reference samples.
    rtol : float
        Changes below ``rtol * max(1, max |r|)`` between samples are not jumps.

    Returns
    -------
    int or None
        None when ``r`` is not piecewise constant with at most one jump (a ramp, a
        trajectory, several steps) or not finite.
    """
    r = np.asarray(r, float).ravel()
    if r.size < 2 or not np.all(np.isfinite(r)):
        return None
    jumps = np.nonzero(np.abs(np.diff(r)) > rtol * max(1.0, float(np.max(np.abs(r)))))[0]
    if jumps.size > 1:
        return None
    return int(jumps[0]) + 1 if jumps.size else 0


def tracking_metrics(t, r, y, settling=0.02, rise_limits=(0.1, 0.9), min_step=0.25):
    """Step metrics of a response ``y`` following a step reference ``r``.

    The reference must be piecewise constant with at most one jump (:func:`step_index`).
    A reference constant over the whole record is a step at the first sample only if the
    response starts from zero, as a step source switched at ``t = 0`` drives a system at
    rest; a response starting elsewhere is an initial-condition transient, not a step
    response.  The response's step runs from its value just before the jump to its last
    sample, so overshoot, rise time (``rise_limits``) and settling time (band
    ``settling`` of the step) are those of :func:`step_metrics` and of
    :func:`control.step_info` with ``yfinal`` the last sample.  A response that has not
    settled by the end of the record (it leaves its settling band in the last 10 %) has
    no steady state: its overshoot, rise and settling times are NaN; IAE and the final
    error are still given.

    Parameters
    ----------
    t, r, y : array_like
        Time (s), reference and response, same length.
    settling : float
        Settling band as a fraction of the response's step.
    rise_limits : (float, float)
        Fractions of the step for the rise time.
    min_step : float
        The reference's step (its final value less the response's start) must be at
        least this fraction of the response's peak-to-peak range: a reference the
        response already sits on (a disturbance record) sets no step.

    Returns
    -------
    TrackingMetrics or None
        None when ``r`` is no single step or ``y`` does not respond to it: it never
        reaches 10 % of the step, or moves by more than ``1 / min_step`` times the step
        (a disturbance record, or a diverging loop).
    """
    t, r, y = (np.asarray(a, float).ravel() for a in (t, r, y))
    k = step_index(r)
    if k is None or t.size != r.size or t.size != y.size or t.size - k < 3:
        return None
    y0 = float(y[k - 1] if k else y[0])  # the response before the reference moved
    tw, rw, yw = t[k:], r[k:], y[k:]
    step = float(rw[-1]) - y0
    if not k and abs(y0) > 1e-9 * abs(float(rw[-1])):
        return None
    swing = float(np.ptp(np.append(yw, y0)))
    reached = np.any(np.sign(step) * (yw - y0 - 0.1 * step) >= 0)
    if not np.all(np.isfinite(yw)) or swing == 0 or abs(step) < min_step * swing or not reached:
        return None
    shape = (np.nan,) * 3
    if _settled(tw, yw, y0, settling):
        m = step_metrics(tw, yw, y_initial=y0, settling=settling, rise_limits=rise_limits)
        shape = (float(m.overshoot), float(m.rise_time), float(m.settling_time))
    return TrackingMetrics(step_time=float(tw[0]), step_size=step, overshoot=shape[0],
                           rise_time=shape[1], settling_time=shape[2],
                           iae=float(np.trapezoid(np.abs(rw - yw), tw)),
                           steady_state_error=float(rw[-1] - yw[-1]))


def _settled(t, y, y0, settling, tail=0.1):
    """Whether ``y`` stays in its settling band over the last ``tail`` of the record:
    only then is its last sample a steady state that overshoot and rise time can refer
    to (a growing oscillation's last sample is not)."""
    dy = float(y[-1]) - y0
    last = t >= t[-1] - tail * (t[-1] - t[0])
    return dy != 0 and float(np.max(np.abs(y[last] - y[-1]))) <= settling * abs(dy)
