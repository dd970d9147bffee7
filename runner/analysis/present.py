"""Presenting a design: its table rows, root-locus and step figures, and a report section.

Compute lives in :mod:`simwire.analysis.design`; this module only formats and plots, so
that ``simwire design -o DIR``, reports and reproduction scripts show the same things.
"""

from __future__ import annotations

import control as ct
import numpy as np

from .rlocus import root_locus_map, root_locus_plot
from .tf import format_complex, format_zpk


def roots_text(values, digits=6) -> str:
    values = sorted(np.atleast_1d(values), key=lambda r: (r.real, r.imag))
    return ", ".join(format_complex(v, digits) for v in values) if len(values) else "none"


def design_rows(d) -> list[tuple[str, str]]:
    """``(quantity, value)`` rows describing a :class:`~simwire.analysis.design.Design`."""
    s = d.spec
    rows = [("plant", format_zpk(d.plant)),
            ("spec formulas", f"{s.formulas} (rise-time model {s.rise})"),
            ("zeta", f"{s.zeta:.6g}"), ("wn", f"{s.wn:.6g} rad/s"),
            ("desired pole s", f"{s.s.real:.6g} +- {s.s.imag:.6g}j")]
    if s.z is not None:
        rows.append(("desired pole z", f"{s.z.real:.6g} +- {s.z.imag:.6g}j"))
    g = d.gains
    if d.kind == "pd" and d.dt:
        rows += [("Ko (kp)", f"{g['Ko']:.6g}"), ("Kt (kd)", f"{g['Kt']:.6g} s")]
    else:
        rows += [(k, f"{g[k]:.6g}") for k in ("kp", "ki", "kd") if k in g]
    rows += [("controller zero", f"{d.zero:.6g}"), ("loop gain K", f"{d.K:.6g}")]
    if d.integral_zero is not None:
        rows.append(("integral zero", f"{d.integral_zero:.6g}"))
    rows += [("closed-loop poles", roots_text(d.poles, 4)), ("closed-loop zeros", roots_text(d.zeros, 4)),
             ("closed-loop gain", f"{d.gain:.6g}")]
    if d.step is None:
        rows.append(("step response", "unstable closed loop"))
    else:
        m = d.step
        rows += [("step overshoot", f"{m.overshoot:.4g} %"), ("rise time 10-90 %", f"{m.rise_time:.4g} s"),
                 ("rise time 0-90 %", f"{m.rise_time_0_90:.4g} s"),
                 ("settling time 2 %", f"{m.settling_time:.4g} s"),
                 ("peak", f"{m.peak:.4g} at {m.peak_time:.4g} s")]
    return rows


def root_locus_figure(d):
    """Root locus of controller x plant over the loop gain, the design point marked."""
    L = d.open_loop / d.K  # the locus over the loop gain K: the design lies at k = K
    data = root_locus_map(L, extra_gains=[d.K])
    ax = root_locus_plot(data, design_point=d.point, gain=d.K,
                         title=f"root locus of {d.kind.upper()} x plant (design at k = {d.K:.4g})")
    return ax.figure


def step_figure(d):
    """Closed-loop step response with the 90 % line and the peak marked."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    t_end = 3 * d.step.settling_time if d.step is not None and np.isfinite(d.step.settling_time) else None
    if t_end and d.dt:
        t_end = max(t_end, 20 * d.dt)
    response = ct.step_response(d.closed_loop, t_end)
    y = np.squeeze(response.outputs)
    if d.dt:
        ax.step(response.time, y, where="post", label="closed loop")
        ax.plot(response.time, y, ".", color="tab:blue")
    else:
        ax.plot(response.time, y, label="closed loop")
    if d.step is not None:
        ax.axhline(d.step.steady_state * 0.9, ls=":", color="grey", label="90 %")
        ax.plot([d.step.peak_time], [d.step.peak], "v", color="red",
                label=f"peak: {d.step.overshoot:.3g} % overshoot")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("output")
    ax.set_title(f"step response, {d.kind.upper()} design")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return fig


def design_section(d, title="Controller design", text=""):
    """A report section: the design table, the root locus and the step response."""
    from ..report import ReportSection, Table
    table = Table(["quantity", "value"], [list(r) for r in design_rows(d)], caption="design")
    return ReportSection(title, text=text, tables=[table],
                         figures=[(root_locus_figure(d), "root locus, design point marked"),
                                  (step_figure(d), "closed-loop step response")])
