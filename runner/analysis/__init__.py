"""Linear analysis and controller design on python-control.

Compute functions return data; plot functions draw it (``root_locus_map`` /
``root_locus_plot``, as in python-control).  Bad input raises
:class:`simwire.errors.DiagramError`.

Transfer functions (:mod:`.tf`)
    ``parse_tf("3.492/s^2")``, ``parse_tf("1.191e-4*(z+3.73)*(z+0.27)/(z-1)^2", dt="1/69.9")``
    — a safe parser (no eval) giving a ``control.TransferFunction``; ``as_tf``, ``zpk``,
    ``format_zpk``.
Linearization (:mod:`.linearize`)
    ``linearize(diagram, inputs=["motor.voltage"], outputs=["motor.angle"], t=None,
    x0=None, u0=None)`` -> ``control.StateSpace`` between named ports at an operating
    point (inputs open the loop); ``linearize_block("math.product", {...}, u0={...})``.
Discretization (:mod:`.discrete`)
    ``c2d(sys, T, method)`` with ``zoh``, ``foh``, ``tustin``, ``matched``, ...;
    ``as_plant(expr, dt, hold)`` parses and samples a plant in one go.
Root locus (:mod:`.rlocus`)
    ``root_locus_map(L, gains=None)`` -> :class:`RootLocusData` (continuous branches);
    ``root_locus_plot(data, ax=None, design_point=None, zeta_wn_grid=True)``;
    ``gain_at(L, point)``.
Specifications (:mod:`.specs`)
    ``dominant_pole(overshoot, rise_time, T=None, formulas="paper"|"standard")`` ->
    :class:`PoleSpec` (zeta, wn, s, z = exp(sT)); the paper's eqs. (29)-(32) or the
    standard formulas.
Design (:mod:`.design`)
    ``design(plant, "pd"|"pid", overshoot=, rise_time=, dt=, hold=)``,
    ``design_pd(plant, point)``, ``design_pid(plant, point, integral_zero=None)`` ->
    :class:`Design` (gains, closed loop, poles, zeros, gain, step metrics), by the angle
    and magnitude conditions.
Step metrics (:mod:`.stepinfo`)
    ``step_metrics(t, y)``, ``step_metrics_sys(sys)`` -> :class:`StepMetrics`
    (overshoot, rise time 10-90 % and 0-90 %, settling 2 %, peak, peak time, steady state).

Example — the knee-prosthesis paper's PD (Ko = 314.6, Kt = 8.27)::

    from simwire.analysis import design
    d = design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh")
    d.gains["Ko"], d.gains["Kt"], d.poles, d.step.overshoot
"""

from .design import Design, angle_zero, design, design_pd, design_pid
from .discrete import as_plant, c2d
from .linearize import linearize, linearize_block
from .rlocus import RootLocusData, gain_at, root_locus_map, root_locus_plot
from .specs import PoleSpec, dominant_pole, normalized_rise_time, zeta_from_overshoot
from .stepinfo import StepMetrics, step_metrics, step_metrics_sys
from .tf import as_tf, format_zpk, parse_tf, zpk

__all__ = ["Design", "PoleSpec", "RootLocusData", "StepMetrics", "angle_zero", "as_plant", "as_tf", "c2d",
           "design", "design_pd", "design_pid", "dominant_pole", "format_zpk", "gain_at",
           "linearize", "linearize_block", "normalized_rise_time", "parse_tf", "root_locus_map",
           "root_locus_plot", "step_metrics", "step_metrics_sys", "zeta_from_overshoot", "zpk"]
