"""Plots of a :class:`~simwire.results.Result`: what ``simwire run --plot`` writes.

One axis per recorded signal against time, arranged so that an engineer reads the loop
at a glance:

- a **reference** is drawn dashed on the axis of the signal it commands (the rule is
  :func:`reference_pairs`), with the step metrics of the tracked signal in a small box
  when the reference is a step (:func:`simwire.analysis.stepinfo.tracking_metrics`);
- **batch members** (sweeps, Monte Carlo) are told apart by their parameter values: a
  legend (``pid.kp=5``) for up to ten members -- a table of their step metrics when a
  reference steps -- and a colormap with a colorbar labelled with the swept parameter
  for more (:func:`member_style`); a batch's vector signals get one axis per element;
- more than four axes are laid out in two columns.

The rules and the text are computed by plain functions (:func:`reference_pairs`,
:func:`member_labels`, :func:`member_style`, :func:`panel_metrics`,
:func:`member_metrics`, :func:`member_table`, :func:`metrics_text`);
:func:`plot_result` only draws what they give.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

#: names (or ``_``-separated parts of names) that mark a recorded reference
REFERENCE_WORDS = frozenset({"reference", "ref", "setpoint", "target", "desired", "des",
                             "demand", "command", "cmd"})
#: parts of names that mark a tracking error: never the signal a reference commands
ERROR_WORDS = frozenset({"error", "err", "e"})
#: at most this many members get a legend; more get a colormap and a colorbar
MAX_LEGEND = 10
#: at most this many members get their step metrics printed (in the legend)
MAX_METRIC_MEMBERS = MAX_LEGEND
#: members drawn at most (evenly spread over the batch beyond that)
MAX_DRAWN = 200
#: a batch's vector signals up to this width get one axis per element
MAX_SPLIT_WIDTH = 6
#: points per drawn line at most (min/max decimation keeps spikes)
MAX_POINTS = 4000
#: line styles telling apart the values of a second, coarsely swept parameter
LINESTYLES = ("-", "--", ":", "-.")


# ---------------------------------------------------------------- references
def _short(name: str) -> str:
    """The input part of ``recorder.input``."""
    return name.split(".", 1)[1] if "." in name else name


def _parts(short: str) -> list[str]:
    return [p for p in re.split(r"[_\W]+", short.lower()) if p]


def reference_stem(name: str):
    """Whether ``name`` reads as a reference, and the name of what it commands.

    Returns
    -------
    (str, bool) or None
        None for an ordinary signal.  Otherwise ``(stem, strict)``: ``stem`` the short
        name of the commanded signal (``pos`` for ``pos_ref``, ``x`` for ``xd``; ``""``
        for a bare ``reference``); ``strict`` when the name is only a reference if that
        signal exists (a trailing ``d`` / ``_d``, as in ``qd``, ``x_d``).
    """
    short = _short(name)
    parts = _parts(short)
    if not parts:
        return None
    if short.lower() in REFERENCE_WORDS:
        return "", False
    if len(parts) > 1 and parts[-1] in REFERENCE_WORDS:
        return short.rsplit("_", 1)[0] if "_" in short else "", False
    if len(parts) > 1 and parts[0] in REFERENCE_WORDS:
        return short.split("_", 1)[1] if "_" in short else "", False
    if short.endswith("_d") and len(short) > 2:
        return short[:-2], True
    if short.endswith("d") and len(short) > 1:
        return short[:-1], True
    return None


def _is_error(name: str) -> bool:
    return bool(ERROR_WORDS.intersection(_parts(_short(name))))


def reference_pairs(names, units, widths) -> dict:
    """Which recorded signals are references, and on which signals' axes they belong.

    The rule, for a signal ``rec.S``:

    1. ``S`` reads as a reference when it is ``reference``, ``ref``, ``setpoint``,
       ``target``, ``desired``, ``command`` (or ``cmd``, ``demand``, ``des``), or has
       one of these as a ``_``-separated first or last part (``pos_ref``,
       ``knee_ref``, ``desired_angle``).
    2. It belongs on the axis of the signal named by the rest of its name, on the same
       recorder (``rec.pos_ref`` -> ``rec.pos``), when that one has the same width and
       a compatible unit (equal, or one of them unknown).  A trailing ``d`` or ``_d``
       (``rec.xd`` -> ``rec.x``) counts only in this case, where the commanded signal
       exists.
    3. Otherwise (``rec.reference``) it belongs on every other signal of the same width
       and the same unit, except tracking errors (``*error*``, ``*err*``, ``e``) and
       other references: a step reference in rad is drawn over the angle, not over the
       voltage or the current.

    Parameters
    ----------
    names : list of str
        Recorded signal names (``recorder.input``).
    units : dict
        Signal name -> unit or None.
    widths : dict
        Signal name -> width.

    Returns
    -------
    dict
        Reference name -> list of signal names it is drawn over (only references that
        found at least one).
    """
    kinds = {n: reference_stem(n) for n in names}
    refs = {}
    for name, kind in kinds.items():
        if kind is None:
            continue
        stem, strict = kind
        prefix = name.split(".", 1)[0] + "." if "." in name else ""
        partner = prefix + stem if stem else None
        if partner in widths and partner != name and widths[partner] == widths[name] \
                and (units.get(partner) == units.get(name) or None in (units.get(partner), units.get(name))):
            refs[name] = [partner]
        elif not strict:
            refs[name] = [n for n in names if n != name and widths[n] == widths[name]
                          and units.get(n) == units.get(name) and not _is_error(n)
                          and reference_stem(n) is None]
    return {name: targets for name, targets in refs.items() if targets}


def overlay_map(result, names, overlay=None) -> dict:
    """``{signal: [references drawn over it]}`` for the plotted ``names``.

    ``overlay`` None applies :func:`reference_pairs`; False draws no reference over any
    signal; a dict ``{reference: signal or [signals]}`` says it explicitly.
    """
    if overlay is False:
        return {}
    if overlay is None:  # a reference not among ``names`` is still drawn over them
        every = list(result.signals)
        overlay = reference_pairs(every, result.units, {n: result.signal(n).shape[2] for n in every})
    over = {}
    for ref, targets in overlay.items():
        result.signal(ref)  # a clear KeyError for a misspelt reference
        for target in [targets] if isinstance(targets, str) else targets:
            if target in names:
                over.setdefault(target, []).append(ref)
    return over


# ---------------------------------------------------------------- batch members
def _value_text(value) -> str:
    arr = np.asarray(value) if not isinstance(value, str) else None
    if arr is not None and arr.ndim == 1 and arr.dtype.kind in "fiu":
        return "[" + ", ".join(f"{v:.4g}" for v in arr) + "]"  # a vector parameter
    try:
        return f"{float(value):.4g}"
    except (TypeError, ValueError):
        return str(value)


def varying_columns(batch_values: dict, batch: int) -> dict:
    """The numeric parameters that vary over the batch, one 1-D array each: a vector
    parameter (a Monte Carlo of ``plant.p``) gives a column per element, ``plant.p[i]``."""
    columns = {}
    for key, vals in (batch_values or {}).items():
        arr = _numeric(vals) if len(vals) == batch else None
        if arr is None:
            continue
        arr = arr.reshape(batch, -1)
        for i in range(arr.shape[1]):
            name = key if arr.shape[1] == 1 else f"{key}[{i}]"
            if np.ptp(arr[:, i]) > 0:
                columns[name] = arr[:, i]
    return columns


def result_batch_values(result) -> dict:
    """The members' parameter values: :attr:`Result.batch_values`, else (a result read
    back from its folder) the ``members`` that ``meta.json`` records."""
    stored = result.meta.get("members")
    return result.batch_values or (stored if isinstance(stored, dict) else {})


def _usable(batch_values: dict, batch: int) -> dict:
    """The parameters that give a value for every one of the ``batch`` members."""
    return {k: v for k, v in (batch_values or {}).items() if len(v) == batch}


def member_labels(batch_values: dict, batch: int, members=None) -> list[str]:
    """One label per member from its parameter values: ``pid.kp=5, pid.kd=0.1``.

    Members without values (a result read without them) are ``member k``.  ``members``
    (default: all) are the ones labelled, in that order.
    """
    members = range(batch) if members is None else members
    usable = _usable(batch_values, batch)
    if not usable:
        return [f"member {k}" for k in members]
    return [", ".join(f"{key}={_value_text(vals[k])}" for key, vals in usable.items())
            for k in members]


def member_values(batch_values: dict, batch: int, members=None):
    """``(header, values)``: the swept parameters' names (``pid.kp, pid.kd``) and each
    member's values under them (``5, 0.1``), the first column of a metrics table;
    ``members`` (default: all) are the ones given, in that order."""
    members = range(batch) if members is None else members
    usable = _usable(batch_values, batch)
    if not usable:
        return "member", [str(k) for k in members]
    return ", ".join(usable), [", ".join(_value_text(v[k]) for v in usable.values()) for k in members]


def drawn_members(batch: int, members=None) -> list[int]:
    """The members to draw: the ones asked for, else all up to :data:`MAX_DRAWN`
    (evenly spread over the batch beyond that)."""
    if members is not None:
        return [int(k) for k in members]
    if batch <= MAX_DRAWN:
        return list(range(batch))
    return sorted(set(np.linspace(0, batch - 1, MAX_DRAWN).round().astype(int).tolist()))


def _numeric(values):
    try:
        arr = np.asarray(values, float)
    except (TypeError, ValueError):
        return None
    return arr if np.all(np.isfinite(arr)) else None


@dataclass
class MemberStyle:
    """How the drawn batch members look and how the figure says which is which."""

    members: list
    colors: dict
    linestyles: dict
    labels: dict
    legend: bool                      # a legend of members (else a colorbar)
    color_param: str | None = None    # the colorbar's parameter
    norm: object = None
    cmap: str = "viridis"
    colorbar_label: str = ""
    style_entries: list = field(default_factory=list)  # (linestyle, label) of a 2nd parameter
    values: dict = field(default_factory=dict)         # member -> its values alone (``5, 0.1``)
    params: str = ""                                   # the names they are values of


def member_style(batch_values: dict, batch: int, members=None) -> MemberStyle:
    """Colors, line styles and labels of the members drawn from a batch.

    Up to :data:`MAX_LEGEND` members get distinct colors and a legend of their parameter
    values.  More are colored by the value of the swept parameter with the most distinct
    values (viridis, with a colorbar labelled by that parameter); a second parameter
    with at most four values is shown by line style, further ones are named in the
    colorbar label.  Without numeric values the colors follow the member index.

    Parameters
    ----------
    batch_values : dict
        ``{"block.param": per-member values}`` (:attr:`Result.batch_values`).
    batch : int
        Number of members.
    members : sequence of int, optional
        The members to draw (default: :func:`drawn_members`).

    Returns
    -------
    MemberStyle
    """
    from matplotlib import colormaps
    drawn = drawn_members(batch, members)
    # only the drawn members are formatted (at most MAX_DRAWN of a large batch)
    labels = dict(zip(drawn, member_labels(batch_values, batch, drawn)))
    if len(drawn) <= MAX_LEGEND:
        tab = colormaps["tab10"]
        style = MemberStyle(drawn, {k: tab(i % 10) for i, k in enumerate(drawn)},
                            dict.fromkeys(drawn, "-"), labels, True)
    else:
        style = _colormap_style(varying_columns(batch_values, batch), drawn, labels, batch)
    style.params, values = member_values(batch_values, batch, drawn)
    style.values = dict(zip(drawn, values))
    return style


def _colormap_style(columns, drawn, labels, batch) -> MemberStyle:
    """Many members: color by one parameter, line style by a coarse second one."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize
    cmap, solid = colormaps["viridis"], dict.fromkeys(drawn, "-")
    if not columns:
        norm = Normalize(0, batch - 1)
        return MemberStyle(drawn, {k: cmap(norm(k)) for k in drawn}, solid, labels, False,
                           None, norm, colorbar_label="batch member")
    key = max(columns, key=lambda k: len(np.unique(columns[k])))
    norm = Normalize(float(columns[key].min()), float(columns[key].max()))
    colors = {k: cmap(norm(columns[key][k])) for k in drawn}
    others = [k for k in columns if k != key]
    linestyles, entries, label = solid, [], key
    coarse = [k for k in others if len(np.unique(columns[k])) <= len(LINESTYLES)]
    if coarse:
        second = coarse[0]
        style_of = {v: LINESTYLES[i] for i, v in enumerate(np.unique(columns[second]))}
        linestyles = {k: style_of[columns[second][k]] for k in drawn}
        entries = [(ls, f"{second}={_value_text(v)}") for v, ls in style_of.items()]
        others.remove(second)
    if others:
        label += f" (also varying {_names(others)})"
    return MemberStyle(drawn, colors, linestyles, labels, False, key, norm,
                       colorbar_label=label, style_entries=entries)


# ---------------------------------------------------------------- metrics
def panel_metrics(time, reference, signal, element=None) -> list:
    """Step metrics of a single run's ``signal`` following ``reference`` on one axis.

    Parameters
    ----------
    time : ndarray, shape (n,)
    reference, signal : ndarray, shape (n, 1, width)
    element : int, optional
        The element this axis shows (default: every element).

    Returns
    -------
    list of (str or None, TrackingMetrics)
        One row per element whose reference is a step, labelled ``[i]`` (None for a
        scalar signal).
    """
    from .analysis.stepinfo import tracking_metrics
    elements = range(signal.shape[2]) if element is None else [element]
    rows = []
    for i in elements:
        m = tracking_metrics(time, reference[:, 0, i % reference.shape[2]], signal[:, 0, i])
        if m is not None:
            rows.append((f"[{i}]" if signal.shape[2] > 1 and element is None else None, m))
    return rows


def member_metrics(time, reference, signal, members, element=0) -> dict:
    """Step metrics of each drawn member of a batch: ``{member: TrackingMetrics or None}``.

    Empty for more than :data:`MAX_METRIC_MEMBERS` members: their table would be longer
    than the plot, and a colorbar cannot point at a row.
    """
    from .analysis.stepinfo import tracking_metrics
    if len(members) > MAX_METRIC_MEMBERS:
        return {}
    j = element % reference.shape[2]
    return {k: tracking_metrics(time, reference[:, k % reference.shape[1], j], signal[:, k, element])
            for k in members}


def member_table(style, metrics, signal) -> tuple:
    """``(title, labels)`` of a members legend that is also their metrics table.

    The title names the tracked ``signal`` over the column heads; each label is the
    member's parameter values followed by its overshoot, rise time, settling time and
    IAE (or ``no step response``: the member diverges, or sits on its reference).
    """
    width = max([len(style.params)] + [len(v) for v in style.values.values()])
    labels = []
    for k in style.members:
        m = metrics.get(k)
        # None: diverging, or sitting on its reference already
        labels.append(_table_line(style.values[k], _cells(m), width) if m is not None
                      else f"{style.values[k]:<{width}}  no step response")
    return f"step metrics of {signal}\n{_table_line(style.params, TABLE_HEADS, width)}", labels


#: column heads of a metrics table
TABLE_HEADS = ("OS %", "rise", "settle", "IAE")


def _cells(m) -> tuple:
    return _number(m.overshoot), _seconds(m.rise_time), _seconds(m.settling_time), f"{m.iae:.3g}"


def _table_line(first, cells, width) -> str:
    return f"{first:<{width}}  {cells[0]:>5}  {cells[1]:>8}  {cells[2]:>8}  {cells[3]:>7}"


def _seconds(value: float) -> str:
    if not math.isfinite(value):
        return "n/a"
    return f"{value * 1e3:.3g} ms" if abs(value) < 1 else f"{value:.3g} s"


def _number(value: float) -> str:
    return f"{value:.3g}" if math.isfinite(value) else "n/a"


def _percent(value: float) -> str:
    return f"{value:.3g} %" if math.isfinite(value) else "n/a"


def _small(value: float, scale: float) -> str:
    """A value at the scale of the step: rounding noise shows as 0."""
    return "0" if abs(value) <= 1e-9 * max(abs(scale), 1e-300) else f"{value:.3g}"


def metrics_text(rows, unit=None, header="") -> str:
    """The text of a metrics box: a column of values for one row, a table for several
    (``header`` over the first column, the rows' labels).

    Overshoot (%), rise time 10-90 %, settling time (2 % band), IAE ``integral |r - y| dt``
    (in ``unit`` s) and the steady-state error ``r - y`` at the end of the record.
    """
    if not rows:
        return ""
    u = f" {unit}" if unit else ""
    if len(rows) == 1 and rows[0][0] is None:
        m = rows[0][1]
        settle = _seconds(m.settling_time) if math.isfinite(m.settling_time) else "not settled"
        return "\n".join([f"overshoot   {_percent(m.overshoot)}",
                          f"rise 10-90  {_seconds(m.rise_time)}",
                          f"settle 2 %  {settle}",
                          f"IAE         {m.iae:.3g}{u}·s",
                          f"e_ss        {_small(m.steady_state_error, m.step_size)}{u}"])
    width = max([len(header)] + [len(label or "") for label, _ in rows])
    lines = [_table_line(header, TABLE_HEADS, width)]
    lines += [_table_line(label or "", _cells(m), width) for label, m in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------- layout
@dataclass
class Panel:
    """One axis: a signal (or one element of it) and the references drawn over it."""

    name: str
    element: int | None   # None: every element on this axis
    refs: list


def panels(result, names, over) -> list:
    """The axes to draw, in recording order.

    A reference drawn over the signal it commands gets no axis of its own.  In a batch,
    a vector signal up to :data:`MAX_SPLIT_WIDTH` wide gets one axis per element, since
    member colors can tell members apart but not also elements.
    """
    overlaid = {ref for refs in over.values() for ref in refs}
    out = []
    for name in names:
        if name in overlaid and name not in over:
            continue
        width = result.signal(name).shape[2]
        split = result.batch > 1 and 1 < width <= MAX_SPLIT_WIDTH
        for element in (range(width) if split else [None]):
            out.append(Panel(name, element, over.get(name, [])))
    return out


def decimate(t, y, max_points=MAX_POINTS):
    """At most about ``max_points`` samples of a line for drawing, keeping each bin's
    minimum and maximum so that a one-sample spike (a derivative kick) stays visible."""
    n = len(t)
    if n <= max_points:
        return t, y
    bins = max_points // 2
    per = -(-n // bins)
    padded = np.concatenate([y, np.full(bins * per - n, y[-1])]).reshape(bins, per)
    base = np.arange(bins) * per
    idx = np.concatenate([base + padded.argmin(axis=1), base + padded.argmax(axis=1), [0, n - 1]])
    idx = np.unique(np.clip(idx, 0, n - 1))
    return t[idx], y[idx]


def _figure(plt, n):
    """A figure with ``n`` axes sharing time: one column up to four, else two."""
    ncols = 1 if n <= 4 else 2
    nrows = max(1, -(-n // ncols))
    fig, grid = plt.subplots(nrows, ncols, sharex=True, squeeze=False, layout="constrained",
                             figsize=(8.5 if ncols == 1 else 14, 1.9 * nrows + 1.0))
    axes = list(grid.ravel())
    for ax in axes[max(n, 1):]:
        fig.delaxes(ax)
    return fig, axes[:max(n, 1)], ncols


# ---------------------------------------------------------------- drawing
def _draw_signal(ax, time, data, panel, style, single):
    elements = range(data.shape[2]) if panel.element is None else [panel.element]
    lw = 0.7 if len(style.members) > MAX_LEGEND else 1.2
    for k in style.members:
        for i in elements:
            if single:
                color = f"C{i % 10}"
                label = panel.name if data.shape[2] == 1 else f"[{i}]"
            else:
                color, label = style.colors[k], None
            ax.plot(*decimate(time, data[:, k, i]), color=color, ls=style.linestyles[k], lw=lw,
                    label=label)


def _draw_reference(ax, time, ref, panel, style, single, width):
    """The reference dashed over the signal: black for one line, in the element's color
    for a vector, in member colors only when the members' references differ."""
    from matplotlib.lines import Line2D
    elements = range(width) if panel.element is None else [panel.element]
    same = ref.shape[1] == 1 or np.array_equal(ref, np.broadcast_to(ref[:, :1], ref.shape))
    for i in elements:
        j = i if ref.shape[2] > 1 else 0
        if same:
            color = f"C{i % 10}" if single and len(elements) > 1 else "k"
            ax.plot(*decimate(time, ref[:, 0, j]), color=color, ls="--", lw=1.1, alpha=0.85, zorder=3)
        else:
            for k in style.members:
                ax.plot(*decimate(time, ref[:, k, j]), color=style.colors[k], ls="--", lw=0.7,
                        alpha=0.7, zorder=3)
    return Line2D([], [], color="k" if same and len(elements) == 1 or not single else "0.4",
                  ls="--", lw=1.1)


def _axis_points(ax):
    """Every line of the axis as points in axes coordinates, densified along x so that a
    coarse line still counts where it passes."""
    to_axes = ax.transData + ax.transAxes.inverted()
    grid = np.linspace(0, 1, 300)
    parts = []
    for line in ax.get_lines():
        xy = np.asarray(line.get_xydata(), float)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if len(xy) < 1:
            continue
        pts = to_axes.transform(xy)
        parts.append(pts[:: max(1, len(pts) // 2000)])
        inside = (grid >= pts[:, 0].min()) & (grid <= pts[:, 0].max())
        if len(pts) > 1 and np.all(np.diff(pts[:, 0]) >= 0):
            parts.append(np.column_stack([grid[inside], np.interp(grid[inside], pts[:, 0], pts[:, 1])]))
    return np.vstack(parts) if parts else np.empty((0, 2))


def quiet_corner(ax, text, fontsize):
    """``(x, y, ha, va)`` in axes coordinates of the corner where a box of ``text`` covers
    the fewest points of the drawn lines (upper right first on ties)."""
    lines = text.splitlines() or [""]
    fig_w, fig_h = ax.figure.get_size_inches()
    box = ax.get_position()
    # monospace: a character is about 0.6 em wide, a line 1.25 em high; 15 % for the layout
    w = 1.15 * (max(map(len, lines)) * 0.6 * fontsize + 8) / (72 * fig_w * box.width)
    h = 1.15 * (len(lines) * 1.25 * fontsize + 8) / (72 * fig_h * box.height)
    pts = _axis_points(ax)
    corners = [((0.99, 0.97, "right", "top"), (1 - w, 1 - h)), ((0.99, 0.03, "right", "bottom"), (1 - w, 0)),
               ((0.01, 0.97, "left", "top"), (0, 1 - h)), ((0.01, 0.03, "left", "bottom"), (0, 0)),
               ((0.99, 0.5 + h / 2, "right", "top"), (1 - w, 0.5 - h / 2))]

    def covered(corner):
        x0, y0 = corner[1]
        return int(np.count_nonzero((pts[:, 0] >= x0) & (pts[:, 0] <= x0 + w)
                                    & (pts[:, 1] >= y0) & (pts[:, 1] <= y0 + h)))
    return min(corners, key=covered)[0]


def _metrics_box(ax, text):
    ax.relim()
    ax.autoscale_view()
    size = 7.5
    x, y, ha, va = quiet_corner(ax, text, size)
    ax.text(x, y, text, transform=ax.transAxes, ha=ha, va=va, multialignment="left",
            fontsize=size, family="monospace",
            zorder=5, bbox=dict(boxstyle="round,pad=0.35", fc="white", ec="0.7", alpha=0.9))


def _draw_panel(ax, result, panel, style, single, metrics):
    """Draw one axis: the signal, its references, a single run's step metrics."""
    time, data = result.time, result.signal(panel.name)
    _draw_signal(ax, time, data, panel, style, single)
    # elements and members are keyed once for the figure; an axis names only its lines
    handles, labels = ax.get_legend_handles_labels() if data.shape[2] == 1 else ([], [])
    if panel.refs:
        refs = [result.signal(name) for name in panel.refs]
        for name, ref in zip(panel.refs, refs):
            handles.append(_draw_reference(ax, time, ref, panel, style, single, data.shape[2]))
            labels.append(name)
        rows = panel_metrics(time, refs[0], data, panel.element) if metrics and single else []
        if rows:
            _metrics_box(ax, metrics_text(rows, result.units.get(panel.name)))
        ax.legend(handles, labels, loc="best", fontsize="small", framealpha=0.85,
                  ncol=min(len(handles), 4))
    unit = result.units.get(panel.name)
    label = panel.name + (f"[{panel.element}]" if panel.element is not None else "")
    ax.set_ylabel(label + (f" [{unit}]" if unit else ""), fontsize="small")
    ax.grid(True, alpha=0.3)
    _flat_limits(ax)
    try:
        ax.ticklabel_format(axis="y", useOffset=False)  # "1e-5+1.2e-1" reads as nothing
    except AttributeError:
        pass


def _flat_limits(ax, rtol=1e-6):
    """Show a signal constant to rounding (spread below ``rtol`` of its size) as a flat
    line with +-5 % limits, not as ticks of its rounding noise (-1.07381673, ...)."""
    lo, hi = ax.dataLim.intervaly
    mid = 0.5 * (lo + hi)
    if np.isfinite(mid) and mid != 0 and hi - lo <= rtol * abs(mid):
        ax.set_ylim(mid - 0.05 * abs(mid), mid + 0.05 * abs(mid))


def _time_labels(fig, axes, ncols):
    """Time labels under the lowest axis of each column (one may end a row early)."""
    for col in range(ncols):
        column = axes[col::ncols]
        if column:
            column[-1].xaxis.set_tick_params(labelbottom=True)
            column[-1].set_xlabel("time [s]")


def _elements_key(fig, widths):
    """One legend of the element colors of a single run's vector signals."""
    from matplotlib.lines import Line2D
    width = min(max(widths), 10)
    handles = [Line2D([], [], color=f"C{i}", lw=1.5) for i in range(width)]
    fig.legend(handles, [f"[{i}]" for i in range(width)], loc="outside right upper",
               fontsize="small", title="element")


def _batch_table(result, plan, style):
    """The members' metrics on the first axis with a reference, as :func:`member_table`
    gives them; None without a reference, a step or a legend."""
    tracked = next((p for p in plan if p.refs), None)
    if tracked is None or not style.legend:
        return None
    element = tracked.element or 0
    metrics = member_metrics(result.time, result.signal(tracked.refs[0]), result.signal(tracked.name),
                             style.members, element)
    if not any(m is not None for m in metrics.values()):
        return None
    name = tracked.name + (f"[{tracked.element}]" if tracked.element is not None else "")
    return member_table(style, metrics, name)


def _members_key(fig, axes, style, batch, table=None):
    """Which member is which: a legend of parameter values (with their step metrics when
    ``table`` is given), or a colorbar."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.lines import Line2D
    if style.legend:
        handles = [Line2D([], [], color=style.colors[k], ls=style.linestyles[k], lw=1.5)
                   for k in style.members]
        labels = [style.labels[k] for k in style.members]
        title = f"{len(style.members)} of {batch} members" if len(style.members) < batch else None
        extra = {}
        if table is not None:
            # monospace columns; the title's heads start where the labels do (past the handles)
            title, labels = table
            head, columns = title.split("\n")
            title = f"{head}\n{' ' * 4}{columns}"
            extra = dict(prop={"family": "monospace", "size": 7.5}, handlelength=1.6, handletextpad=0.8,
                         alignment="left", title_fontproperties={"family": "monospace", "size": 7.5})
            # widen the figure by the table rather than squeeze the plots beside it
            width, height = fig.get_size_inches()
            fig.set_size_inches(width + (len(columns) + 6) * 0.6 * 7.5 / 72, height)
        fig.legend(handles, labels, loc="outside right upper", fontsize="small", title=title, **extra)
        return
    fig.colorbar(ScalarMappable(norm=style.norm, cmap=style.cmap), ax=axes, label=style.colorbar_label,
                 fraction=0.03, pad=0.01, aspect=40)
    if style.style_entries:
        handles = [Line2D([], [], color="0.3", ls=ls) for ls, _ in style.style_entries]
        fig.legend(handles, [label for _, label in style.style_entries], loc="outside lower center",
                   ncol=len(handles), fontsize="small")


def _names(items, shown=3) -> str:
    """``a, b, c`` or ``a, b, c and 4 more``: a title stays one line for many parameters."""
    items = list(items)
    extra = len(items) - shown
    return ", ".join(items[:shown]) + (f" and {extra} more" if extra > 0 else "")


def _title(result, style, title, batch_values):
    text = title or result.meta.get("diagram", "")
    if result.batch > 1:
        columns = varying_columns(batch_values, result.batch)
        ranges = [f"{k} {_value_text(v.min())} .. {_value_text(v.max())}" for k, v in columns.items()]
        swept = _names(ranges)
        drawn = len(style.members)
        text += f"\nbatch of {result.batch}" + (f" ({drawn} drawn)" if drawn < result.batch else "") \
            + (f": {swept}" if swept else "")
    return text


def plot_result(result, names=None, file=None, members=None, title=None, overlay=None, metrics=True):
    """Plot recorded signals against time; see :meth:`simwire.results.Result.plot`."""
    import matplotlib
    if file is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    names = list(names or result.signals)
    over = overlay_map(result, names, overlay)
    single = result.batch == 1
    batch_values = result_batch_values(result)
    style = member_style(batch_values, result.batch, members)
    plan = panels(result, names, over)
    fig, axes, ncols = _figure(plt, len(plan))
    for ax, panel in zip(axes, plan):
        _draw_panel(ax, result, panel, style, single, metrics)
    _time_labels(fig, axes, ncols)
    if not single:
        _members_key(fig, axes, style, result.batch, _batch_table(result, plan, style) if metrics else None)
    elif any(result.signal(p.name).shape[2] > 1 for p in plan):
        _elements_key(fig, [result.signal(p.name).shape[2] for p in plan])
    # left-aligned: a centred title runs into a key at the upper right
    fig.suptitle(_title(result, style, title, batch_values), x=0.01, ha="left")
    if file is not None:
        fig.savefig(file, dpi=110)
        plt.close(fig)
    return fig


# ---------------------------------------------------------------- population statistics
def statistics_bands(table, quantiles) -> list:
    """``[(low, high, alpha), ...]`` of the envelopes drawn for one statistics table:
    min..max light, then each symmetric pair of quantiles darker (p5..p95, p25..p75)."""
    bands = [("min", "max", 0.15)]
    qs = sorted(quantiles)
    pairs = [(lo, hi) for lo, hi in zip(qs, reversed(qs)) if lo < hi]
    for i, (lo, hi) in enumerate(pairs):
        bands.append((f"p{lo:g}", f"p{hi:g}", min(0.3 + 0.15 * i, 0.6)))
    return [(lo, hi, a) for lo, hi, a in bands if lo in table and hi in table]


#: values drawn at most this far from zero: a member about to diverge reaches 1e308, whose
#: span overflows matplotlib's limits
PLOT_CLIP = 1e300


#: min..max over the typical range past which a statistics axis shows the typical range
#: only (and says how far min..max goes)
OFF_AXIS_RATIO = 1e3
#: how far from the median's range (in its widths) min..max still sets such an axis
NEAR = 10.0


def _statistics_limits(ax, table, width):
    """Limits of a statistics axis: min..max, unless it dwarfs the typical values (a member
    that diverges just before it fails reaches 1e300 while the others stay near 1): then
    the typical range (2..98 % over time of the median, widened to the min..max values
    within :data:`NEAR` of its widths), and a note
    of how far min..max goes off the axis."""
    with np.errstate(all="ignore"):
        # the median: with few members every other quantile interpolates towards the diverging one
        inner = np.clip(table["p50" if "p50" in table else "mean"][:, :width].ravel(), -PLOT_CLIP, PLOT_CLIP)
        outer = np.clip(np.concatenate([table["min"][:, :width].ravel(), table["max"][:, :width].ravel()]),
                        -PLOT_CLIP, PLOT_CLIP)
        inner, outer = inner[np.isfinite(inner)], outer[np.isfinite(outer)]
        if not len(inner) or not len(outer):
            return
        lo, hi = np.percentile(inner, [2, 98])  # over time too: a short divergence is left out
        typical = max(hi - lo, 1e-9 * max(abs(lo), abs(hi)), 1e-300)
        if outer.max() - outer.min() <= OFF_AXIS_RATIO * typical:
            return
        # min..max where it stays near the median: the spread of the members that behave
        near = outer[(outer >= lo - NEAR * typical) & (outer <= hi + NEAR * typical)]
        low, high = min(lo, near.min(initial=lo)), max(hi, near.max(initial=hi))
        pad = 0.05 * max(high - low, typical)
        ax.set_ylim(low - pad, high + pad)
        ax.text(0.01, 0.03, f"min..max off the axis: {outer.min():.3g} .. {outer.max():.3g}",
                transform=ax.transAxes, fontsize="x-small", color="0.3", ha="left", va="bottom")


def _draw_statistics(ax, time, table, bands, element, color, label):
    for lo, hi, alpha in bands:
        ax.fill_between(time, np.clip(table[lo][:, element], -PLOT_CLIP, PLOT_CLIP),
                        np.clip(table[hi][:, element], -PLOT_CLIP, PLOT_CLIP), color=color, alpha=alpha, lw=0)
    centre = "p50" if "p50" in table else "mean"
    ax.plot(time, np.clip(table[centre][:, element], -PLOT_CLIP, PLOT_CLIP), color=color, lw=1.1,
            label=f"{label} {centre}")
    if centre != "mean":
        ax.plot(time, np.clip(table["mean"][:, element], -PLOT_CLIP, PLOT_CLIP), color=color, lw=0.8, ls="--")


def plot_statistics(result, names=None, file=None, title=None):
    """Envelopes of a run recorded as statistics (``Model.run(statistics=...)``): per
    signal an axis, per element a color; min..max shaded light, the quantile bands
    darker, the median solid and the mean dashed.

    Parameters
    ----------
    result : simwire.results.Result
        With :attr:`~simwire.results.Result.statistics`.
    names : list of str, optional
        Signals to plot (default: all).
    file : str or Path, optional
        Save the figure there and close it.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib
    if file is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    stats = result.statistics
    names = list(names or [n for n, _w, _u in stats.specs])
    units = {n: u for n, _w, u in stats.specs}
    quantiles = stats.spec.quantiles
    fig, axes, ncols = _figure(plt, len(names))
    for ax, name in zip(axes, names):
        table = stats.signal(name)
        width = table["mean"].shape[1]
        bands = statistics_bands(table, quantiles)
        for i in range(min(width, 10)):
            _draw_statistics(ax, result.time, table, bands, i, f"C{i}", f"[{i}]" if width > 1 else "")
        _statistics_limits(ax, table, min(width, 10))
        ax.set_ylabel(f"{_short(name)}" + (f" [{units[name]}]" if units.get(name) else ""))
        ax.grid(alpha=0.3)
    _time_labels(fig, axes, ncols)
    members = stats.members
    failed = result.meta.get("members_failed") or 0
    band_text = ", ".join(f"{lo}..{hi}" for lo, hi, _a in statistics_bands(stats.signal(names[0]), quantiles)) \
        if names else ""
    text = (title or result.meta.get("diagram", "")) + f"\n{members} members" \
        + (f" ({failed} failed, left out from their failure on)" if failed else "") \
        + (f"\n{band_text} shaded; median solid, mean dashed" if band_text else "")
    fig.suptitle(text, x=0.01, ha="left")
    if file is not None:
        fig.savefig(file, dpi=110)
        plt.close(fig)
    return fig
