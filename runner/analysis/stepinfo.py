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
