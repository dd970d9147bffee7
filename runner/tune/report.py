"""The tuning report: convergence, gains per iteration, final gains, tracking before/after.

Written with :func:`simwire.report.write_report` as ``report.html`` and ``report.md``
(PNG figures beside it).  Figures are made from a :class:`~simwire.tune.run.TuneResult`
by plot functions that compute nothing themselves.
"""

from __future__ import annotations

import numpy as np

from ..report import ReportSection, Table, write_report

MAX_PANELS = 9


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def milestones(n: int) -> list:
    """Iterations (0-based) worth a table row: 1, 2, 5, 10, 20, 50, ... and the last."""
    picks, k = set(), 1
    while k <= n:
        picks.update(i for i in (k, 2 * k, 5 * k) if i <= n)
        k *= 10
    picks.add(n)
    return sorted(i - 1 for i in picks)


# ----------------------------------------------------------------------------- figures
def convergence_figure(opt, title=""):
    """Best cost (and the population's mean) against iteration."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    it = np.arange(1, len(opt.history_cost) + 1)
    ax.plot(it, opt.history_cost, lw=1.8, label="best cost")
    ax.plot(it, opt.history_mean, lw=0.8, alpha=0.6, label="mean cost of the population")
    if np.all(opt.history_cost > 0):
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("cost")
    ax.set_title(title or "Convergence")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def gains_figure(names, opt, low=None, high=None):
    """The best value of each tuned parameter against iteration (one panel each)."""
    plt = _pyplot()
    n = min(len(names), MAX_PANELS)
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.4 * rows), squeeze=False)
    it = np.arange(1, len(opt.history_cost) + 1)
    for j, ax in enumerate(axes.flat):
        if j >= n:
            ax.set_visible(False)
            continue
        ax.plot(it, opt.history_x[:, j], lw=1.4)
        if low is not None:
            ax.axhline(low[j], color="0.6", lw=0.7, ls="--")
            ax.axhline(high[j], color="0.6", lw=0.7, ls="--")
        ax.set_title(names[j], fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("iteration", fontsize=8)
    fig.tight_layout()
    return fig


def tracking_panels(term, result) -> list:
    """``(title, time, before, after)`` of each signal element of a cost term.

    ``before``/``after`` are lists of ``(label, samples)`` for batch members 0 and 1
    (the diagram's own values and the tuned ones).
    """
    panels = []
    for signal in term.signals:
        parts = [(signal.plus, result.signal(signal.plus))]
        if signal.minus is not None:
            parts.append((signal.minus, result.signal(signal.minus)))
        width = max(p[1].shape[2] for p in parts)
        for i in range(width):
            title = signal.text + (f" [{i}]" if width > 1 else "")
            lines = [[(name, data[:, b, min(i, data.shape[2] - 1)]) for name, data in parts] for b in (0, 1)]
            panels.append((title, result.time, lines[0], lines[1]))
    return panels[:MAX_PANELS]


def tracking_figure(term, result):
    """Before/after tuning of each signal of one cost term (dashed: before)."""
    plt = _pyplot()
    panels = tracking_panels(term, result)
    cols = min(3, len(panels))
    rows = int(np.ceil(len(panels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.8 * cols, 2.6 * rows), squeeze=False)
    for ax, (title, t, before, after) in zip(axes.flat, panels):
        for k, ((name, y0), (_n, y1)) in enumerate(zip(before, after)):
            color = f"C{k}"
            ax.plot(t, y0, color=color, ls="--", lw=1.0, alpha=0.7, label=f"{name} before")
            ax.plot(t, y1, color=color, lw=1.3, label=f"{name} tuned")
        if term.window is not None:
            for edge in term.window:
                ax.axvline(edge, color="0.5", lw=0.6, ls=":")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("t [s]", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- sections
def _num(value) -> str:
    return f"{float(value):.6g}"


def summary_section(tr) -> ReportSection:
    spec, opt = tr.spec, tr.opt
    options = ", ".join(f"{k} = {v}" for k, v in spec.options.items())
    backend = (f"Dask scheduler {tr.scheduler}" if tr.scheduler else
               f"{tr.workers} local processes" if tr.workers > 1 else "in this process")
    rows = [["diagram", tr.diagram], ["spec", spec.file or ""], ["optimizer", f"{spec.optimizer} ({options})"],
            ["cost", spec.cost_type], ["status", f"{opt.status} {opt.message}".strip()],
            ["iterations (batched evaluations)", opt.iterations], ["simulations", opt.evaluations],
            ["failed or non-finite simulations (penalty)", tr.failures],
            ["evaluation", backend], ["wall time [s]", _num(tr.wall_time)],
            ["time per simulation [ms]", _num(1e3 * tr.wall_time / max(1, opt.evaluations))],
            ["cost of the diagram's values", _num(tr.initial_cost)], ["best cost", _num(opt.cost)],
            ["best cost, re-simulated", _num(tr.best_check)]]
    text = spec.description or ""
    return ReportSection("Summary", text, tables=[Table(["quantity", "value"], rows)])


def gains_section(tr) -> ReportSection:
    spec = tr.spec
    rows = [[p.key, p.low, p.high, float(v0), float(v)]
            for p, v0, v in zip(spec.parameters, tr.initial, tr.opt.x)]
    table = Table(["parameter", "low", "high", "diagram's value", "tuned"], rows, "Final gains")
    picks = milestones(tr.opt.iterations)
    hist = Table(["iteration", "best cost"] + tr.names,
                 [[i + 1, float(tr.opt.history_cost[i])] + [float(x) for x in tr.opt.history_x[i]] for i in picks],
                 "Best parameters after selected iterations")
    low = [p.low for p in spec.parameters]
    high = [p.high for p in spec.parameters]
    return ReportSection("Gains", "The tuned values, and the best particle's values as the run went on "
                                  "(dashed lines: the bounds).", tables=[table, hist],
                         figures=[(gains_figure(tr.names, tr.opt, low, high), "Best value per iteration")])


def tracking_section(tr) -> ReportSection:
    rows = [[label, float(v[0]), float(v[1])] for label, v in tr.breakdown.items()]
    rows.append(["total", tr.initial_cost, tr.best_check])
    figures = [(tracking_figure(term, tr.tracking), f"{term.label or term.kind}: before (dashed) and after tuning")
               for term in tr.spec.cost]
    return ReportSection("Tracking before and after", "Cost terms with the diagram's own values and with "
                         "the tuned ones.", tables=[Table(["cost term", "before", "tuned"], rows)],
                         figures=figures)


def tune_sections(tr) -> list:
    """The report's sections for a :class:`~simwire.tune.run.TuneResult`."""
    conv = ReportSection("Convergence", f"Best cost after each of the {tr.opt.iterations} iterations "
                                        f"(each one batched simulation of the population).",
                         figures=[(convergence_figure(tr.opt), "Best cost per iteration")])
    return [summary_section(tr), gains_section(tr), conv, tracking_section(tr)]


def write_tune_report(tr, out_dir) -> tuple:
    """Write ``report.html`` and ``report.md`` (with PNGs) into ``out_dir``; return both paths."""
    plt = _pyplot()
    sections = tune_sections(tr)
    try:
        return write_report(f"Tuning {tr.diagram}", sections, out_dir)
    finally:
        for section in sections:
            for item in section.figure_items():
                plt.close(item.figure)
