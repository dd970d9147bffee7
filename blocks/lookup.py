"""Lookup tables: Simulink's 1-D, 2-D and n-D Lookup Table blocks.

All are static, direct-feedthrough blocks applied element by element to their inputs.
Breakpoints must increase strictly (checked when the diagram compiles, per batch member).
The data of every table are given inline or read from a CSV file, found like every
data file (next to the diagram, then along ``SIMWIRE_DATA_PATH``:
:func:`simwire.datafile.resolve_data_file`) and read with
:func:`simwire.datafile.read_columns`.

Everything that depends on the table alone (segment slopes, nearest-neighbour midpoints,
the cubic spline's coefficients) is computed once in Python when the block is prepared
and handed to the C as parameters, so that both engines evaluate the same polynomial
with the same operations.  The table and the breakpoints may vary across a batch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simwire.block import Block, Param, Port
from simwire.datafile import read_columns

from ._batch import member_shape, row

#: how many ``a[k] <= v`` of an increasing ``a`` (numpy's ``sum(a <= v)``: 0 for a NaN ``v``)
COUNT_LE = ("static long simwire_count_le(const double *a, long n, double v) {\n"
            "  long lo = 0, hi = n;\n"
            "  while (lo < hi) {\n    const long mid = lo + (hi - lo) / 2;\n"
            "    if (a[mid] <= v) lo = mid + 1; else hi = mid;\n  }\n  return lo;\n}\n")

EXTRAPOLATION = Param("extrapolation", "clip", kind="choice", choices=("clip", "linear"),
                      doc="outside the breakpoints: hold the end values (clip) or continue linearly")


# ----------------------------------------------------------------------------- helpers
def count_le(a, v) -> np.ndarray:
    """``(rows, width)`` counts of ``a[r, k] <= v[r, e]`` (rows of 1 broadcast): the
    segment search, the same as :data:`COUNT_LE` for increasing rows."""
    a, v = np.asarray(a), np.asarray(v, dtype=float)
    return np.sum(a[:, None, :] <= v[:, :, None], axis=2)


def take(a, k) -> np.ndarray:
    """``a[r, k[r, e]]`` with rows of 1 broadcast (``a``: ``(1 or B, n)``)."""
    rows = max(a.shape[0], k.shape[0])
    return np.take_along_axis(np.broadcast_to(a, (rows, a.shape[1])),
                              np.broadcast_to(k, (rows, k.shape[1])), axis=1)


def segment(breakpoints, v) -> np.ndarray:
    """Index of the segment ``[b[k], b[k+1]]`` holding ``v``, the end segments beyond."""
    return np.clip(count_le(breakpoints, v) - 1, 0, breakpoints.shape[1] - 2)


def check_increasing(block, name: str, values, where: str = "") -> None:
    """A DiagramError naming the block, the parameter and the index where ``values``
    (``(1 or B, n)``) first fails to increase strictly (at least two values needed)."""
    check_finite(block, name, values, where)
    values = row(values)
    if values.shape[1] < 2:
        raise block.error(f"{name}{where} needs at least two breakpoints, got {values.shape[1]}")
    for member, v in enumerate(values):
        bad = np.flatnonzero(~(np.diff(v) > 0))
        if len(bad):
            k = int(bad[0])
            of = f" (batch member {member})" if values.shape[0] > 1 else ""
            raise block.error(f"{name}{where} must increase strictly{of}, but {name}[{k + 1}] = "
                              f"{v[k + 1]:.10g} does not exceed {name}[{k}] = {v[k]:.10g}")


def check_finite(block, name: str, values, where: str = "") -> None:
    """A DiagramError naming the first element of ``values`` that is NaN or infinite (a
    batched value's first index is the batch member)."""
    values = np.asarray(values, dtype=float)
    bad = np.argwhere(~np.isfinite(values))
    if len(bad):
        at = "".join(f"[{int(i)}]" for i in bad[0])
        raise block.error(f"{name}{where} must hold finite numbers, but {name}{at} is {values[tuple(bad[0])]}")


def _columns(block, p, names: dict) -> dict:
    """The file's columns ``{parameter: column name}`` as arrays (a DiagramError naming
    the file, a missing column or a bad cell otherwise)."""
    data, _lines = read_columns(Path(p.file), list(dict.fromkeys(names.values())))
    return {param: data[column] for param, column in names.items()}


def _read_grid(block, p, columns, value_column):
    """The grid of a CSV file of points (one row per grid point: a column of each
    dimension's coordinate in ``columns``, the value in ``value_column``; any order,
    every point once): ``(breakpoints, table)``, each dimension's breakpoints its sorted
    distinct values, ``table`` of their lengths' shape."""
    d = _columns(block, p, {**{k: c for k, c in enumerate(columns)}, "y": value_column})
    axes = [np.unique(d[k]) for k in range(len(columns))]
    at = tuple(np.searchsorted(a, d[k]) for k, a in enumerate(axes))
    count = np.zeros(tuple(len(a) for a in axes), dtype=int)
    np.add.at(count, at, 1)
    if np.any(count != 1):
        first = np.argwhere(count != 1)[0]
        point = ", ".join(f"{c} = {a[i]:.10g}" for c, a, i in zip(columns, axes, first))
        raise block.error(f"{Path(p.file).name}: the grid point ({point}) appears {count[tuple(first)]} "
                          f"times; every point of the grid must appear once")
    table = np.empty(count.shape)
    table[at] = d["y"]
    return axes, table


def _inline_or_file(block, p, inline):
    """Check that the data are given inline (every one of ``inline``) or by ``file``."""
    given = [n for n in inline if getattr(p, n) is not None]
    if p.file is not None and given:
        raise block.error(f"give the data inline ({', '.join(inline)}) or in a file, not both "
                          f"(file and {', '.join(given)} given)")
    if p.file is None and len(given) < len(inline):
        missing = [n for n in inline if n not in given]
        raise block.error(f"missing {' and '.join(missing)} (or a file holding them)")


def _code(body, P):
    from simwire.native import NativeCode

    from ._native import CLIP
    return NativeCode(body, "", P, (CLIP, COUNT_LE))


# ----------------------------------------------------------------------------- 1-D
class Lookup1D(Block):
    """1-D lookup table: out = f(in), f through the points (breakpoints, table).

    Parameters
    ----------
    breakpoints : list of float
        Input values, strictly increasing (at least two).
    table : list of float
        Output at each breakpoint (as many as breakpoints).
    file : str, optional
        A CSV file holding the breakpoints and the table as columns (instead of giving
        them inline), found next to the diagram, then along ``SIMWIRE_DATA_PATH``;
        ``breakpoint_column`` and ``table_column`` name the columns (other columns are
        ignored).
    interpolation : {'linear', 'nearest', 'cubic'}
        Between breakpoints: straight lines; the nearest breakpoint's value (a tie takes
        the upper one); or a natural cubic spline (second derivative 0 at both ends,
        scipy's ``CubicSpline(bc_type="natural")``), its coefficients computed here.
    extrapolation : {'clip', 'linear'}
        Beyond the ends: the end values (clip); or straight lines, the end segments'
        (linear) or the spline's tangents at the ends (cubic).  ``nearest`` only clips.
    """

    type_name = "math.lookup1d"
    inputs = (Port("in", None, doc="input u, looked up element by element"),)
    output_ports = (Port("out", None, doc="f(u)"),)
    params = (Param("breakpoints", None, kind="vector", doc="input values, strictly increasing"),
              Param("table", None, kind="vector", doc="output at each breakpoint"),
              Param("file", None, kind="file", confined=True, doc="CSV file with breakpoint and table columns"),
              Param("breakpoint_column", "u", kind="string", doc="the file's column of breakpoints"),
              Param("table_column", "y", kind="string", doc="the file's column of table values"),
              Param("interpolation", "linear", kind="choice", choices=("linear", "nearest", "cubic"),
                    doc="between breakpoints"),
              EXTRAPOLATION)

    def validate(self, p):
        _inline_or_file(self, p, ("breakpoints", "table"))
        if p.file is not None:
            data = _columns(self, p, {"breakpoints": p.breakpoint_column, "table": p.table_column})
            p.breakpoints, p.table = data["breakpoints"], data["table"]
        self._check(p)
        if p.interpolation == "nearest" and p.extrapolation == "linear":
            raise self.error("interpolation 'nearest' does not extrapolate: use extrapolation 'clip', "
                             "or interpolation 'linear' or 'cubic'")

    def _check(self, p):
        n, m = int(np.prod(member_shape(p, "breakpoints"))), int(np.prod(member_shape(p, "table")))
        if n != m:
            raise self.error(f"table has {m} values but breakpoints has {n}; give one value per breakpoint")
        where = f" (column '{p.breakpoint_column}' of {Path(p.file).name})" if p.file is not None else ""
        check_increasing(self, "breakpoints", p.breakpoints, where)
        check_finite(self, "table", p.table)

    def prepare(self, p, batch):
        self._check(p)                    # batch values arrive after validate
        bp, tb = row(p.breakpoints), row(p.table)
        rows = max(bp.shape[0], tb.shape[0])
        bp, tb = (np.ascontiguousarray(np.broadcast_to(a, (rows, a.shape[1]))) for a in (bp, tb))
        slope = np.diff(tb, axis=1) / np.diff(bp, axis=1)
        coef = np.zeros((4, rows, bp.shape[1] - 1))
        ends = np.stack([slope[:, 0], slope[:, -1]], axis=1)
        if p.interpolation == "cubic":
            from scipy.interpolate import CubicSpline
            for r in range(rows):
                spline = CubicSpline(bp[r], tb[r], bc_type="natural")
                coef[:, r, :] = spline.c
                ends[r] = spline(bp[r, [0, -1]], 1)         # the tangents beyond the ends
        self._rows = {"bp": bp, "tb": tb, "slope": slope, "mid": 0.5 * (bp[:, :-1] + bp[:, 1:]),
                      "coef": coef, "ends": ends}

    def outputs(self, t, x, u, p):
        r = self._rows
        bp, tb = r["bp"], r["tb"]
        lo, hi = bp[:, :1], bp[:, -1:]
        v = np.asarray(u[0], dtype=float)
        if p.extrapolation == "clip":
            v = np.clip(v, lo, hi)
        if p.interpolation == "nearest":
            return (take(tb, count_le(r["mid"], v)),)
        k = segment(bp, v)
        dt = v - take(bp, k)
        if p.interpolation == "linear":     # beyond the ends: the end segments' lines
            return (take(tb, k) + dt * take(r["slope"], k),)
        c0, c1, c2, c3 = (take(c, k) for c in r["coef"])
        y = ((c0 * dt + c1) * dt + c2) * dt + c3
        if p.extrapolation == "linear":     # beyond the ends: the spline's tangents there
            y = np.where(v < lo, tb[:, :1] + (v - lo) * r["ends"][:, :1],
                         np.where(v > hi, tb[:, -1:] + (v - hi) * r["ends"][:, 1:], y))
        return (y,)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same clip, segment search and polynomial; ``P`` holds
        what :meth:`prepare` computed (breakpoints, table, slopes, midpoints, spline
        coefficients, end tangents)."""
        from ._native import index, param_rows
        r, w = self._rows, self.out_widths["out"]
        n = r["bp"].shape[1]
        TB, SL, MID, C, END = n, 2 * n, 3 * n - 1, 4 * n - 2, 8 * n - 6
        P = param_rows(r["bp"], r["tb"], r["slope"], r["mid"], *r["coef"], r["ends"])
        lines = [f"  for (int i = 0; i < {w}; ++i) {{", f"    double v = u[0][{index(self.in_widths['in'], w)}];"]
        if p.extrapolation == "clip":
            lines.append(f"    v = simwire_clip(v, P[0], P[{n - 1}]);")
        if p.interpolation == "nearest":
            lines.append(f"    y[0][i] = P[{TB} + simwire_count_le(P + {MID}, {n - 1}, v)];")
        else:
            lines += [f"    long k = simwire_count_le(P, {n}, v) - 1;",
                      f"    k = k < 0 ? 0 : (k > {n - 2} ? {n - 2} : k);",
                      "    const double dt = v - P[k];"]
            if p.interpolation == "linear":
                lines.append(f"    y[0][i] = P[{TB} + k] + dt * P[{SL} + k];")
            else:
                c = [f"P[{C + j * (n - 1)} + k]" for j in range(4)]
                lines.append(f"    double s = (({c[0]} * dt + {c[1]}) * dt + {c[2]}) * dt + {c[3]};")
                if p.extrapolation == "linear":
                    lines += [f"    if (v < P[0]) s = P[{TB}] + (v - P[0]) * P[{END}];",
                              f"    else if (v > P[{n - 1}]) s = P[{TB + n - 1}] + (v - P[{n - 1}]) * P[{END + 1}];"]
                lines.append("    y[0][i] = s;")
        lines.append("  }")
        return _code("\n".join(lines), P)


# ----------------------------------------------------------------------------- 2-D
class Lookup2D(Block):
    """2-D lookup table: out = f(in1, in2), bilinear or nearest on a grid of values.

    ``table[i][j]`` is the value at ``(row_breakpoints[i], col_breakpoints[j])``: in1 moves
    along the rows, in2 along the columns (Simulink's u1 and u2).

    Parameters
    ----------
    row_breakpoints, col_breakpoints : list of float
        Grid values of in1 and in2, each strictly increasing (at least two).
    table : list of lists
        The values, one row per row breakpoint, one column per column breakpoint.
    file : str, optional
        A CSV file with one row per grid point (columns ``row_column``, ``col_column``,
        ``table_column``; any order, every point once) instead of inline data, found
        next to the diagram, then along ``SIMWIRE_DATA_PATH``.
    interpolation : {'linear', 'nearest', 'cubic'}
        Bilinear between grid points; the nearest grid point's value (a tie takes the
        upper one); or separable natural cubic splines (bicubic): along in2 a natural
        spline through each row of the table (scipy's ``CubicSpline(col_breakpoints,
        table[i], bc_type="natural")``, coefficients computed here), evaluated at in2,
        then the natural spline through those values along in1 at in1.  The second
        spline depends on in2: its second derivatives at the row breakpoints are the
        fixed linear map (computed here) of the first pass's values, ``M = G w``,
        summed in index order, and the segment holding in1 is
        ``w[a] + s ((w[a+1] - w[a]) / h - h (2 M[a] + M[a+1]) / 6 + s (M[a] / 2 + s
        (M[a+1] - M[a]) / (6 h)))``.  This equals the two-pass ``CubicSpline`` to
        rounding (it is not scipy's ``RectBivariateSpline``, whose end conditions are
        not-a-knot).
    extrapolation : {'clip', 'linear'}
        Beyond the grid: the edge values (clip), or the edge cells' bilinear surface
        continued (linear; ``nearest`` and ``cubic`` only clip).
    """

    type_name = "math.lookup2d"
    inputs = (Port("in1", None, doc="row input u1"), Port("in2", None, doc="column input u2"))
    output_ports = (Port("out", None, doc="f(u1, u2)"),)
    params = (Param("row_breakpoints", None, kind="vector", doc="grid values of in1, strictly increasing"),
              Param("col_breakpoints", None, kind="vector", doc="grid values of in2, strictly increasing"),
              Param("table", None, kind="matrix", doc="values, rows along in1, columns along in2"),
              Param("file", None, kind="file", confined=True, doc="CSV file, one row per grid point"),
              Param("row_column", "u1", kind="string", doc="the file's column of in1 values"),
              Param("col_column", "u2", kind="string", doc="the file's column of in2 values"),
              Param("table_column", "y", kind="string", doc="the file's column of table values"),
              Param("interpolation", "linear", kind="choice", choices=("linear", "nearest", "cubic"),
                    doc="bilinear, nearest grid point or separable natural cubic splines"),
              EXTRAPOLATION)

    def validate(self, p):
        _inline_or_file(self, p, ("row_breakpoints", "col_breakpoints", "table"))
        if p.file is not None:
            (p.row_breakpoints, p.col_breakpoints), p.table = _read_grid(
                self, p, (p.row_column, p.col_column), p.table_column)
        self._check(p)
        if p.interpolation in ("nearest", "cubic") and p.extrapolation == "linear":
            raise self.error(f"interpolation '{p.interpolation}' does not extrapolate: use extrapolation "
                             "'clip', or interpolation 'linear'")

    def _check(self, p):
        shape = member_shape(p, "table")
        m, n = (int(np.prod(member_shape(p, k))) for k in ("row_breakpoints", "col_breakpoints"))
        if len(shape) != 2 or shape != (m, n):
            raise self.error(f"table must be {m} x {n} (row_breakpoints x col_breakpoints), got shape {shape}")
        check_increasing(self, "row_breakpoints", p.row_breakpoints)
        check_increasing(self, "col_breakpoints", p.col_breakpoints)
        check_finite(self, "table", p.table)

    def prepare(self, p, batch):
        self._check(p)                    # batch values arrive after validate
        rb, cb = row(p.row_breakpoints), row(p.col_breakpoints)
        tb = np.asarray(p.table, dtype=float)
        tb = tb.reshape(tb.shape[0] if "table" in p.batched else 1, -1)
        self._rows = {"r": rb, "c": cb, "rmid": 0.5 * (rb[:, :-1] + rb[:, 1:]),
                      "cmid": 0.5 * (cb[:, :-1] + cb[:, 1:]), "dr": np.diff(rb, axis=1),
                      "dc": np.diff(cb, axis=1), "t": tb}
        if p.interpolation == "cubic":
            self._rows.update(_bicubic(rb, cb, tb))

    def _cubic(self, v1, v2):
        """:meth:`outputs` of ``interpolation: cubic`` at clipped ``v1``, ``v2``."""
        r = self._rows
        m, n = r["r"].shape[1], r["c"].shape[1]
        b = segment(r["c"], v2)
        dt = v2 - take(r["c"], b)
        w = []                              # the spline along in2 of each row, at v2
        for i in range(m):
            c0, c1, c2, c3 = (take(c[:, i * (n - 1):(i + 1) * (n - 1)], b) for c in r["coef"])
            w.append(((c0 * dt + c1) * dt + c2) * dt + c3)
        a = segment(r["r"], v1)
        ma, mb = take(r["G"], a * m) * w[0], take(r["G"], a * m + m) * w[0]
        for j in range(1, m):
            ma, mb = ma + take(r["G"], a * m + j) * w[j], mb + take(r["G"], a * m + m + j) * w[j]
        *w, a = np.broadcast_arrays(*w, a)
        W, a = np.stack(w, axis=-1), a[..., None]
        wa, wb = np.take_along_axis(W, a, -1)[..., 0], np.take_along_axis(W, a + 1, -1)[..., 0]
        a = a[..., 0]
        s, h = v1 - take(r["r"], a), take(r["dr"], a)
        return wa + s * (((wb - wa) / h - h * (2.0 * ma + mb) / 6.0)
                         + s * (ma * 0.5 + s * ((mb - ma) / (6.0 * h))))

    def outputs(self, t, x, u, p):
        r = self._rows
        n = r["c"].shape[1]
        v1, v2 = np.broadcast_arrays(np.asarray(u[0], dtype=float), np.asarray(u[1], dtype=float))
        if p.extrapolation == "clip":
            v1, v2 = np.clip(v1, r["r"][:, :1], r["r"][:, -1:]), np.clip(v2, r["c"][:, :1], r["c"][:, -1:])
        if p.interpolation == "nearest":
            return (take(r["t"], count_le(r["rmid"], v1) * n + count_le(r["cmid"], v2)),)
        if p.interpolation == "cubic":
            return (self._cubic(v1, v2),)
        a, b = segment(r["r"], v1), segment(r["c"], v2)
        tx = (v1 - take(r["r"], a)) / take(r["dr"], a)
        ty = (v2 - take(r["c"], b)) / take(r["dc"], b)
        q = a * n + b
        t00, t01, t10, t11 = (take(r["t"], q + k) for k in (0, 1, n, n + 1))
        return ((1.0 - tx) * ((1.0 - ty) * t00 + ty * t01) + tx * ((1.0 - ty) * t10 + ty * t11),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same clips, segment searches and bilinear sum; ``P``
        holds the breakpoints, midpoints, spacings and the table (row-major), for
        ``cubic`` then the row splines' coefficients and the map ``G``."""
        from ._native import index, param_rows
        r, w = self._rows, self.out_widths["out"]
        m, n = r["r"].shape[1], r["c"].shape[1]
        C, RM = m, m + n
        CM, DR = RM + m - 1, RM + m - 1 + n - 1
        DC = DR + m - 1
        T = DC + n - 1
        P = param_rows(r["r"], r["c"], r["rmid"], r["cmid"], r["dr"], r["dc"], r["t"],
                       *r.get("coef", ()), *([r["G"]] if "G" in r else []))
        lines = [f"  for (int i = 0; i < {w}; ++i) {{",
                 f"    double v1 = u[0][{index(self.in_widths['in1'], w)}], "
                 f"v2 = u[1][{index(self.in_widths['in2'], w)}];"]
        if p.extrapolation == "clip":
            lines += [f"    v1 = simwire_clip(v1, P[0], P[{m - 1}]);",
                      f"    v2 = simwire_clip(v2, P[{C}], P[{C + n - 1}]);"]
        if p.interpolation == "nearest":
            lines.append(f"    y[0][i] = P[{T} + simwire_count_le(P + {RM}, {m - 1}, v1) * {n} "
                         f"+ simwire_count_le(P + {CM}, {n - 1}, v2)];")
        elif p.interpolation == "cubic":
            CF, K = T + m * n, m * (n - 1)          # coefficient k of row j at CF + k K + j (n - 1)
            G = CF + 4 * K
            lines += [f"    long a = simwire_count_le(P, {m}, v1) - 1, b = simwire_count_le(P + {C}, {n}, v2) - 1;",
                      f"    a = a < 0 ? 0 : (a > {m - 2} ? {m - 2} : a);",
                      f"    b = b < 0 ? 0 : (b > {n - 2} ? {n - 2} : b);",
                      f"    const double dt = v2 - P[{C} + b];",
                      f"    double w[{m}];",
                      f"    for (int j = 0; j < {m}; ++j) {{",
                      f"      const double *c = P + {CF} + j * {n - 1} + b;",
                      f"      w[j] = ((c[0] * dt + c[{K}]) * dt + c[{2 * K}]) * dt + c[{3 * K}];",
                      "    }",
                      f"    const double *g = P + {G} + a * {m};",
                      f"    double ma = g[0] * w[0], mb = g[{m}] * w[0];",
                      f"    for (int j = 1; j < {m}; ++j) {{ ma = ma + g[j] * w[j]; mb = mb + g[{m} + j] * w[j]; }}",
                      f"    const double s = v1 - P[a], h = P[{DR} + a];",
                      "    y[0][i] = w[a] + s * (((w[a + 1] - w[a]) / h - h * (2.0 * ma + mb) / 6.0)"
                      " + s * (ma * 0.5 + s * ((mb - ma) / (6.0 * h))));"]
        else:
            lines += [f"    long a = simwire_count_le(P, {m}, v1) - 1, b = simwire_count_le(P + {C}, {n}, v2) - 1;",
                      f"    a = a < 0 ? 0 : (a > {m - 2} ? {m - 2} : a);",
                      f"    b = b < 0 ? 0 : (b > {n - 2} ? {n - 2} : b);",
                      f"    const double tx = (v1 - P[a]) / P[{DR} + a], ty = (v2 - P[{C} + b]) / P[{DC} + b];",
                      f"    const double *q = P + {T} + a * {n} + b;",
                      f"    y[0][i] = (1.0 - tx) * ((1.0 - ty) * q[0] + ty * q[1]) "
                      f"+ tx * ((1.0 - ty) * q[{n}] + ty * q[{n + 1}]);"]
        lines.append("  }")
        return _code("\n".join(lines), P)


def _bicubic(rb, cb, tb) -> dict:
    """What :class:`Lookup2D`'s cubic needs of the table alone: ``coef`` (4 arrays
    ``(rows, m (n - 1))``, row ``i``'s natural spline along the columns at ``i (n - 1)``)
    and ``G`` (``(rows of rb, m m)``, row-major): the natural spline's second derivatives
    at the row breakpoints are ``G @ w`` for values ``w`` there."""
    from scipy.interpolate import CubicSpline
    m, n = rb.shape[1], cb.shape[1]
    rows = max(cb.shape[0], tb.shape[0])
    cb_, tb_ = np.broadcast_to(cb, (rows, n)), np.broadcast_to(tb, (rows, m * n))
    coef = np.empty((4, rows, m, n - 1))
    for r in range(rows):                           # c[k, segment, row] -> (k, row, segment)
        coef[:, r] = CubicSpline(cb_[r], tb_[r].reshape(m, n), axis=1, bc_type="natural").c.transpose(0, 2, 1)
    G = np.zeros((rb.shape[0], m, m))
    for r, x in enumerate(rb):                      # M[0] = M[m-1] = 0; inner rows solved
        h = np.diff(x)
        if m > 2:
            A = np.diag(2.0 * (h[:-1] + h[1:])) + np.diag(h[1:-1], 1) + np.diag(h[1:-1], -1)
            R = np.zeros((m - 2, m))
            k = np.arange(m - 2)
            R[k, k], R[k, k + 1], R[k, k + 2] = 6.0 / h[:-1], -6.0 / h[:-1] - 6.0 / h[1:], 6.0 / h[1:]
            G[r, 1:-1] = np.linalg.solve(A, R)
    return {"coef": [np.ascontiguousarray(c.reshape(rows, m * (n - 1))) for c in coef],
            "G": G.reshape(rb.shape[0], m * m)}


# ----------------------------------------------------------------------------- n-D
class LookupND(Block):
    """n-D lookup table: out = f(in1, ..., inN) on a rectilinear grid of any dimension n.

    ``table[i1][i2]...[iN]`` is the value at ``(breakpoints[0][i1], ..., breakpoints[N-1][iN])``:
    input ``ink`` moves along dimension k.  The inputs are each 1 wide or of one common
    width w (a 1-wide input broadcasts); the output is that wide, looked up element by
    element.

    ``linear`` is multilinear interpolation in the cell holding the point, reduced one
    dimension at a time from the last: ``(1 - t) * a + t * b`` along dimension N of the
    2^N corner values (corner j takes the upper neighbour in dimension d where bit
    N-1-d of j is set), then along N-1, ... down to 1.  For n = 2 these are
    math.lookup2d's operations (the same values bit for bit); for n = 1 the value of
    math.lookup1d's segment to rounding.

    Parameters
    ----------
    breakpoints : list of lists of float
        One strictly increasing list (at least two values) per dimension; N, the number
        of inputs, is their count.  The same for every batch member.
    table : nested lists
        The values, of shape ``(len(breakpoints[0]), ..., len(breakpoints[N-1]))``
        (a plain list for n = 1); may vary across a batch.
    file : str, optional
        A CSV file with one row per grid point instead of inline data (as
        math.lookup2d's): a column per dimension, named in order by ``columns``, and the
        value column ``table_column``; any order, every point once.  Each dimension's
        breakpoints are its column's sorted distinct values.
    columns : list of str
        With ``file``: the file's column of each dimension's input, in1 first (N is
        their count).
    interpolation : {'linear', 'nearest'}
        Multilinear in the cell, or the nearest grid point's value (per dimension; a tie
        takes the upper one), as scipy's ``RegularGridInterpolator``.
    extrapolation : {'clip', 'linear'}
        Beyond the grid: the values at the nearest point of the grid (each input clipped
        to its breakpoints), or the edge cells' multilinear function continued (linear;
        ``nearest`` only clips).
    """

    type_name = "math.lookupnd"
    output_ports = (Port("out", None, doc="f(u1, ..., uN)"),)
    params = (Param("breakpoints", None, kind="any", doc="one strictly increasing list per dimension"),
              Param("table", None, kind="array",
                    doc="values, of shape (len(breakpoints[0]), ..., len(breakpoints[N-1]))"),
              Param("file", None, kind="file", confined=True, doc="CSV file, one row per grid point"),
              Param("columns", None, kind="any", doc="the file's column of each dimension, in1 first"),
              Param("table_column", "y", kind="string", doc="the file's column of table values"),
              Param("interpolation", "linear", kind="choice", choices=("linear", "nearest"),
                    doc="multilinear or nearest grid point"),
              EXTRAPOLATION)

    def _breakpoints(self, p) -> list:
        """The breakpoints, one float vector per dimension (a DiagramError otherwise)."""
        raw = p.breakpoints
        if not isinstance(raw, (list, tuple)) or not raw or not all(isinstance(b, (list, tuple)) for b in raw):
            raise self.error(f"breakpoints must be a list of lists, one list of grid values per dimension "
                             f"(e.g. [[0, 1, 2], [0, 10]]), got {raw!r}")
        prm = Param("breakpoints", kind="vector")
        points = []
        for d, values in enumerate(raw):
            try:
                points.append(self.convert(prm, list(values)))
            except Exception as exc:
                raise self.error(f"breakpoints[{d}] (dimension {d + 1}): {exc}") from None
        return points

    def _file_columns(self, p) -> list:
        """``columns`` as a list of names (a DiagramError otherwise)."""
        names = p.columns
        if not (isinstance(names, (list, tuple)) and names and all(isinstance(c, str) for c in names)):
            raise self.error(f"columns: with a file, give the file's column of each dimension, in1 first "
                             f"(e.g. [u1, u2, u3]), got {names!r}")
        return list(names)

    def input_names(self):
        raw = self.p.columns if self.p.file is not None and self.p.breakpoints is None else self.p.breakpoints
        n = len(raw) if isinstance(raw, (list, tuple)) else 1
        return [f"in{k + 1}" for k in range(n)]

    def port(self, name, direction):
        if direction == "in" and name in self.input_names():
            return Port(name, None, doc=f"input along dimension {name[2:]}")
        return super().port(name, direction)

    def validate(self, p):
        _inline_or_file(self, p, ("breakpoints", "table"))
        if p.file is not None:
            axes, p.table = _read_grid(self, p, self._file_columns(p), p.table_column)
            p.breakpoints = [a.tolist() for a in axes]
        self._check(p)
        if p.interpolation == "nearest" and p.extrapolation == "linear":
            raise self.error("interpolation 'nearest' does not extrapolate: use extrapolation 'clip', "
                             "or interpolation 'linear'")

    def _check(self, p):
        points = self._breakpoints(p)
        for d, b in enumerate(points):
            check_increasing(self, f"breakpoints[{d}]", b, f" (dimension {d + 1})")
        shape, want = member_shape(p, "table"), tuple(len(b) for b in points)
        if shape != want:
            raise self.error(f"table must have shape {want} (the lengths of the {len(points)} lists of "
                             f"breakpoints), got shape {shape}")
        check_finite(self, "table", p.table)
        self._points = points

    def prepare(self, p, batch):
        self._check(p)                    # batch values arrive after validate
        tb = np.asarray(p.table, dtype=float)
        tb = tb.reshape(tb.shape[0] if "table" in p.batched else 1, -1)
        bp = [row(b) for b in self._points]
        sizes = [b.shape[1] for b in bp]
        n = len(bp)
        strides = [int(np.prod(sizes[d + 1:])) for d in range(n)]
        # corner j: the upper neighbour in dimension d where bit n-1-d of j is set
        offsets = [sum(strides[d] for d in range(n) if (j >> (n - 1 - d)) & 1) for j in range(2 ** n)]
        self._rows = {"bp": bp, "mid": [0.5 * (b[:, :-1] + b[:, 1:]) for b in bp],
                      "diff": [np.diff(b, axis=1) for b in bp], "t": tb, "strides": strides, "offsets": offsets}

    def outputs(self, t, x, u, p):
        r = self._rows
        v = np.broadcast_arrays(*(np.asarray(ui, dtype=float) for ui in u))
        if p.extrapolation == "clip":
            v = [np.clip(vd, b[:, :1], b[:, -1:]) for vd, b in zip(v, r["bp"])]
        if p.interpolation == "nearest":
            q = sum(count_le(m, vd) * s for m, vd, s in zip(r["mid"], v, r["strides"]))
            return (take(r["t"], q),)
        ks = [segment(b, vd) for b, vd in zip(r["bp"], v)]
        ts = [(vd - take(b, k)) / take(dd, k) for vd, b, dd, k in zip(v, r["bp"], r["diff"], ks)]
        q = sum(k * s for k, s in zip(ks, r["strides"]))
        c = [take(r["t"], q + o) for o in r["offsets"]]
        for d in reversed(range(len(ts))):   # pairs differing in dimension d, last dimension first
            c = [(1.0 - ts[d]) * c[2 * j] + ts[d] * c[2 * j + 1] for j in range(len(c) // 2)]
        return (c[0],)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same clips, segment searches and reduction of the 2^n
        corners; ``P`` holds the breakpoints, midpoints and spacings of each dimension,
        then the table (row-major)."""
        from ._native import index, param_rows
        r, w = self._rows, self.out_widths["out"]
        n, sizes = len(r["bp"]), [b.shape[1] for b in r["bp"]]
        BP, at = [], 0
        for m in sizes:
            BP.append(at)
            at += m
        MID = []
        for m in sizes:
            MID.append(at)
            at += m - 1
        DIF = []
        for m in sizes:
            DIF.append(at)
            at += m - 1
        T = at
        P = param_rows(*r["bp"], *r["mid"], *r["diff"], r["t"])
        names = self.input_names()
        lines = [f"  for (int i = 0; i < {w}; ++i) {{"]
        for d in range(n):
            lines.append(f"    double v{d} = u[{d}][{index(self.in_widths[names[d]], w)}];")
            if p.extrapolation == "clip":
                lines.append(f"    v{d} = simwire_clip(v{d}, P[{BP[d]}], P[{BP[d] + sizes[d] - 1}]);")
        if p.interpolation == "nearest":
            q = " + ".join(f"simwire_count_le(P + {MID[d]}, {sizes[d] - 1}, v{d}) * {r['strides'][d]}"
                           for d in range(n))
            lines += [f"    y[0][i] = P[{T} + {q}];", "  }"]
            return _code("\n".join(lines), P)
        for d in range(n):
            lines += [f"    long k{d} = simwire_count_le(P + {BP[d]}, {sizes[d]}, v{d}) - 1;",
                      f"    k{d} = k{d} < 0 ? 0 : (k{d} > {sizes[d] - 2} ? {sizes[d] - 2} : k{d});",
                      f"    const double t{d} = (v{d} - P[{BP[d]} + k{d}]) / P[{DIF[d]} + k{d}];"]
        q = " + ".join(f"k{d} * {r['strides'][d]}" for d in range(n))
        offsets = ", ".join(str(o) for o in r["offsets"])
        lines += [f"    static const long corner[{2 ** n}] = {{{offsets}}};",
                  f"    const double *q = P + {T} + {q};",
                  f"    double c[{2 ** n}];",
                  f"    for (int j = 0; j < {2 ** n}; ++j) c[j] = q[corner[j]];"]
        for d in reversed(range(n)):
            lines.append(f"    for (int j = 0; j < {2 ** d}; ++j) c[j] = (1.0 - t{d}) * c[2 * j] + t{d} * c[2 * j + 1];")
        lines += ["    y[0][i] = c[0];", "  }"]
        return _code("\n".join(lines), P)
