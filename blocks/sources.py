"""Sources: signals of time alone (constant, step, ramp, sine, pulse, table, trajectory).

All are static blocks without inputs.  Value parameters are vectors so that one block can
drive a vector signal; the output width is the common length of those vectors (each of
length 1 or n).  Any numeric parameter may vary across a batch.
"""

from __future__ import annotations

from pathlib import Path

import math

import numpy as np

from simwire.block import Block, Param, Port
from simwire.errors import BlockRuntimeError, DiagramError
from simwire.expr import evaluate, to_float
from simwire.units import conversion, parse_spec

from simwire.datafile import read_columns

from ._batch import TIME_TOL, common_length, member_shape, reach_time, reached, row


class VectorSource(Block):
    """Base of sources whose output width is the common length of vector_params."""

    vector_params: tuple = ()

    def validate(self, p):
        common_length(self, p, self.vector_params)

    def configure(self, in_widths):
        n = common_length(self, self.p, self.vector_params)
        return {name: n for name in self.output_names()}

    def prepare(self, p, batch):
        # batch values arrive after widths were fixed: check them against those widths
        self.validate(p)
        n = common_length(self, p, self.vector_params)
        wide = {w for w in self.out_widths.values() if w != 1}
        if n != 1 and wide and n not in wide:
            raise self.error(f"batched parameters give width {n}, but the outputs are "
                             f"{sorted(self.out_widths.values())} wide")


class Constant(VectorSource):
    """Constant signal: out = value.

    Parameters
    ----------
    value : float or list of float
        The output; a list gives a vector signal as wide as the list.
    """

    type_name = "source.constant"
    constant = True  # computed once (Simulink's constant sample time)
    output_ports = (Port("out", None, doc="the constant value"),)
    params = (Param("value", kind="vector", doc="output value (number or list)"),)
    vector_params = ("value",)

    def prepare(self, p, batch):
        super().prepare(p, batch)
        p.row = row(p.value)  # one array for every call: blocks never mutate signals

    def outputs(self, t, x, u, p):
        return (p.row,)

    def native(self, p, batch):
        """C of :meth:`outputs`: the value row copied out."""
        from simwire.native import NativeCode

        from ._native import param_rows
        w = self.out_widths["out"]
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = P[i];", "", param_rows(p.value, width=w))


class Step(VectorSource):
    """Step from initial to final at the step time.

    Parameters
    ----------
    time : float
        Switching time in s.  The step is taken at ``t >= time`` within a relative
        tolerance of 1e-12, so that grid times ``t0 + k*h`` that equal ``time`` in exact
        arithmetic always see the final value.
    initial, final : float or list of float
        Values before and after the step.
    """

    type_name = "source.step"
    output_ports = (Port("out", None, doc="step signal"),)
    params = (Param("time", 0.0, unit="s", doc="step time"),
              Param("initial", 0.0, kind="vector", doc="value before the step"),
              Param("final", 1.0, kind="vector", doc="value from the step time on"))
    vector_params = ("initial", "final")

    def prepare(self, p, batch):
        super().prepare(p, batch)
        # precomputed rows: the hot path only compares times (blocks never mutate signals)
        w = self.out_widths.get("out", 1)
        p.rows = tuple(np.array(np.broadcast_to(row(v), (row(v).shape[0], w))) for v in (p.initial, p.final))
        p.scalar_time = "time" not in p.batched
        if p.scalar_time:  # the same tolerance as reached(), as one float to compare with
            p.switch = float(reach_time(float(p.time)))

    def outputs(self, t, x, u, p):
        if p.scalar_time:
            return (p.rows[t >= p.switch],)
        return (row(np.where(reached(t, p.time), p.final, p.initial)),)

    def native(self, p, batch):
        """C of :meth:`outputs`: ``t`` compared with the switching time less the tolerance
        of :func:`reached` (computed here in numpy, as :meth:`prepare` does)."""
        from simwire.native import NativeCode

        from ._native import param_rows
        w = self.out_widths["out"]
        switch = reach_time(row(p.time))
        # P: switch, initial, final, each broadcast to w columns
        body = f"  for (int i = 0; i < {w}; ++i) y[0][i] = t >= P[0] ? P[{2 * w} + i] : P[{w} + i];"
        return NativeCode(body, "", param_rows(switch, p.initial, p.final, width=w))


class Ramp(VectorSource):
    """Ramp: out = initial + slope * max(0, t - start).

    Parameters
    ----------
    slope : float or list of float
        Rate of change after ``start`` (output unit per s).
    start : float
        Time in s at which the ramp starts rising.
    initial : float or list of float
        Output before ``start`` (the offset of the ramp).
    """

    type_name = "source.ramp"
    output_ports = (Port("out", None, doc="ramp signal"),)
    params = (Param("slope", 1.0, kind="vector", doc="slope after the start time (per s)"),
              Param("start", 0.0, unit="s", doc="start time"),
              Param("initial", 0.0, kind="vector", doc="output before the start time"))
    vector_params = ("slope", "initial")

    def outputs(self, t, x, u, p):
        return (row(p.initial + p.slope * np.maximum(0.0, t - np.asarray(p.start))),)

    def native(self, p, batch):
        """C of :meth:`outputs` (``np.maximum(0, d)`` keeps a NaN ``d``, as the C does)."""
        from simwire.native import NativeCode

        from ._native import param_rows
        w = self.out_widths["out"]
        body = (f"  const double d = t - P[{2 * w}];\n"
                f"  for (int i = 0; i < {w}; ++i) y[0][i] = P[{w} + i] + P[i] * (d < 0.0 ? 0.0 : d);")
        return NativeCode(body, "", param_rows(p.slope, p.initial, p.start, width=w))


class Sine(VectorSource):
    """Sine wave: out = bias + amplitude * sin(frequency * t + phase).

    Parameters
    ----------
    amplitude : float or list of float
        Peak deviation from ``bias``; a list gives a vector signal.
    frequency : float or list of float
        Angular frequency in rad/s (not Hz: ``2*pi*f``).
    phase : float or list of float
        Phase in rad at ``t = 0``.
    bias : float or list of float
        Offset added to the wave.
    """

    type_name = "source.sine"
    output_ports = (Port("out", None, doc="sine wave"),)
    params = (Param("amplitude", 1.0, kind="vector", doc="amplitude"),
              Param("frequency", 1.0, unit="rad/s", kind="vector", doc="angular frequency"),
              Param("phase", 0.0, unit="rad", kind="vector", doc="phase at t = 0"),
              Param("bias", 0.0, kind="vector", doc="offset"))
    vector_params = ("amplitude", "frequency", "phase", "bias")

    def prepare(self, p, batch):
        super().prepare(p, batch)
        # the common case, one unbatched scalar wave, with math.sin on floats
        p.scalar = not p.batched and all(np.size(getattr(p, n)) == 1 for n in self.vector_params)
        if p.scalar:
            p.coef = tuple(float(np.asarray(getattr(p, n)).reshape(-1)[0]) for n in self.vector_params)

    def outputs(self, t, x, u, p):
        if p.scalar:
            amplitude, frequency, phase, bias = p.coef
            return (np.array([[bias + amplitude * math.sin(frequency * t + phase)]]),)
        return (row(p.bias + p.amplitude * np.sin(p.frequency * t + p.phase)),)

    def native(self, p, batch):
        """C of :meth:`outputs`; libm's ``sin`` (as ``math.sin``; numpy's may differ by an ulp)."""
        from simwire.native import NativeCode

        from ._native import param_rows
        w = self.out_widths["out"]
        A, F, PH, BI = (f"P[{k * w} + i]" for k in range(4))
        body = f"  for (int i = 0; i < {w}; ++i) y[0][i] = {BI} + {A} * sin({F} * t + {PH});"
        return NativeCode(body, "", param_rows(*(getattr(p, n) for n in self.vector_params), width=w))


class Pulse(VectorSource):
    """Periodic pulse train: amplitude for the first duty*period of each period.

    Parameters
    ----------
    amplitude : float or list of float
        Value while the pulse is high; it is 0 otherwise and before ``delay``.
    period : float
        Period in s (> 0).
    duty : float
        High fraction of each period, 0 to 1.
    delay : float
        Time in s of the first rising edge.

    Notes
    -----
    Edges are found from the phase ``(t - delay) / period`` with a tolerance of 1e-12
    relative to ``t``, so a grid time that lies on an edge in exact arithmetic is
    classified as the value after the edge (high at a rising edge, low at a falling one).
    """

    type_name = "source.pulse"
    output_ports = (Port("out", None, doc="pulse train"),)
    params = (Param("amplitude", 1.0, kind="vector", doc="value while high"),
              Param("period", 1.0, unit="s", doc="period"),
              Param("duty", 0.5, doc="high fraction of the period (0..1)"),
              Param("delay", 0.0, unit="s", doc="time of the first rising edge"))
    vector_params = ("amplitude",)

    def validate(self, p):
        super().validate(p)
        if np.any(np.asarray(p.period) <= 0):
            raise self.error(f"period must be positive, got {p.period}")
        if np.any((np.asarray(p.duty) < 0) | (np.asarray(p.duty) > 1)):
            raise self.error(f"duty must be a fraction between 0 and 1, got {p.duty}")

    def outputs(self, t, x, u, p):
        period = np.asarray(p.period, dtype=float)
        phase = (t - np.asarray(p.delay, dtype=float)) / period
        tol = TIME_TOL * max(1.0, abs(t)) / period     # the time tolerance, in periods
        cycles = np.floor(phase + tol)
        frac = phase - cycles                          # in [-tol, 1 - tol)
        high = (phase >= -tol) & (frac < p.duty - tol)
        return (row(np.where(high, p.amplitude, 0.0)),)

    def native(self, p, batch):
        """C of :meth:`outputs`, the same phase, tolerance and comparisons."""
        from simwire.native import NativeCode

        from ._native import param_rows
        w = self.out_widths["out"]
        # P: amplitude (w), period, duty, delay
        body = (f"  const double period = P[{w}], phase = (t - P[{w + 2}]) / period;\n"
                f"  const double tol = {TIME_TOL!r} * (fabs(t) > 1.0 ? fabs(t) : 1.0) / period;\n"
                "  const double frac = phase - floor(phase + tol);\n"
                f"  const int high = phase >= -tol && frac < P[{w + 1}] - tol;\n"
                f"  for (int i = 0; i < {w}; ++i) y[0][i] = high ? P[i] : 0.0;")
        amplitude = row(p.amplitude)
        P = param_rows(np.broadcast_to(amplitude, (amplitude.shape[0], w)), p.period, p.duty, p.delay)
        return NativeCode(body, "", P)


class CubicTrajectory(VectorSource):
    """Cubic point-to-point trajectory from q0 to qf with zero end velocities.

    The third-order polynomial of the exoskeleton thesis (appendix D), started at ``t0``:
    with ``tau = t - t0`` and ``d = qf - q0``,
    ``pos = a0 + a2 tau^2 + a3 tau^3``, ``vel = 2 a2 tau + 3 a3 tau^2``,
    ``acc = 2 a2 + 6 a3 tau``, where ``a0 = q0``, ``a1 = 0``, ``a2 = 3 d / tf^2`` and
    ``a3 = -2 d / tf^3``.  Before ``t0`` the output holds ``q0``, after ``t0 + tf`` it
    holds ``qf``, both with zero velocity and acceleration.

    Parameters
    ----------
    q0 : list of float
        Start position of each joint.
    qf : list of float
        End position of each joint (as many as ``q0``).
    tf : float
        Duration of the motion in s (> 0).
    t0 : float
        Start time in s.
    """

    type_name = "source.cubic"
    output_ports = (Port("pos", None, doc="position"),
                    Port("vel", None, doc="velocity (per s)"),
                    Port("acc", None, doc="acceleration (per s^2)"))
    params = (Param("q0", kind="vector", doc="start positions"),
              Param("qf", kind="vector", doc="end positions"),
              Param("tf", unit="s", doc="duration of the motion"),
              Param("t0", 0.0, unit="s", doc="start time"))
    vector_params = ("q0", "qf")

    def validate(self, p):
        n0, nf = member_shape(p, "q0"), member_shape(p, "qf")
        if n0 != nf:
            raise self.error(f"q0 has {n0[0]} elements but qf has {nf[0]}; give one end "
                             f"position per start position")
        if np.any(np.asarray(p.tf) <= 0):
            raise self.error(f"tf (the duration) must be positive, got {p.tf}")

    def prepare(self, p, batch):
        super().prepare(p, batch)
        # unbatched: coefficients as rows once, the hot path then only does arithmetic
        p.fast = not p.batched
        if p.fast:
            d = row(p.qf) - row(p.q0)
            tf = float(p.tf)
            p.rows = (row(p.q0), row(p.qf), 3.0 * d / tf**2, -2.0 * d / tf**3, np.zeros_like(d))

    def outputs(self, t, x, u, p):
        if getattr(p, "fast", False):
            return self._fast(t, p)
        tf = np.asarray(p.tf, dtype=float)
        tau = t - np.asarray(p.t0, dtype=float)
        moving, done = (tau >= 0) & (tau <= tf), tau > tf
        tau = np.clip(tau, 0.0, tf)
        d = p.qf - p.q0
        a2, a3 = 3.0 * d / tf**2, -2.0 * d / tf**3
        # outside the motion hold q0 / qf exactly (the polynomial would round off)
        pos = np.where(done, p.qf, p.q0 + a2 * tau**2 + a3 * tau**3)
        vel = np.where(moving, 2.0 * a2 * tau + 3.0 * a3 * tau**2, 0.0)
        acc = np.where(moving, 2.0 * a2 + 6.0 * a3 * tau, 0.0)
        return row(pos), row(vel), row(acc)

    @staticmethod
    def _fast(t, p):
        """The same arithmetic as the general path, for scalar times and unbatched rows."""
        q0, qf, a2, a3, zero = p.rows
        tau = t - float(p.t0)
        if tau > float(p.tf):
            return qf, zero, zero
        if tau < 0:
            return q0, zero, zero
        return q0 + a2 * tau**2 + a3 * tau**3, 2.0 * a2 * tau + 3.0 * a3 * tau**2, 2.0 * a2 + 6.0 * a3 * tau

    def native(self, p, batch):
        """C of :meth:`outputs`, the fast or the general path as :meth:`prepare` chose.

        The coefficients ``a2``, ``a3`` are computed here in numpy, as the Python does
        them (so they are its bits); the C then repeats the per-time arithmetic.

        Notes
        -----
        The powers of ``tau`` follow the type numpy gives it: a float or ``np.float64``
        (the fast path; the general one when neither ``t0`` nor ``tf`` varies) raises
        with libm's ``pow`` for both ``**2`` and ``**3``, which the C calls too (through
        :data:`PYPOW`, so that the compiler cannot fold ``pow(x, 2.0)`` into ``x * x``:
        the two differ by an ulp now and then).  An array ``tau`` (batched ``t0`` or
        ``tf``) squares as ``x * x``, but ``**3`` goes through numpy's SIMD power loop,
        which matches libm's ``pow`` only to an ulp or so: that case agrees to rounding,
        not bit for bit.
        """
        from simwire.native import NativeCode

        from ._native import CLIP, param_rows
        w = self.out_widths["pos"]
        if getattr(p, "fast", False):
            q0, qf, a2, a3, _zero = p.rows
        else:
            q0, qf = p.q0, p.qf
            tf = np.asarray(p.tf, dtype=float)
            d = p.qf - p.q0
            a2, a3 = 3.0 * d / tf**2, -2.0 * d / tf**3
        wide = [np.broadcast_to(r, (r.shape[0], w)) for r in map(row, (q0, qf, a2, a3))]
        # P: t0, tf, then q0, qf, a2, a3 (w each)
        P = param_rows(p.t0, p.tf, *wide)
        Q0, QF, A2, A3 = (f"P[{2 + k * w} + i]" for k in range(4))
        head = "  const double tf = P[1], tau0 = t - P[0];\n"
        if getattr(p, "fast", False):
            body = (head + f"  if (tau0 > tf || tau0 < 0) {{\n"
                    f"    for (int i = 0; i < {w}; ++i) {{ y[0][i] = tau0 > tf ? {QF} : {Q0}; "
                    "y[1][i] = 0.0; y[2][i] = 0.0; }\n    return;\n  }\n"
                    "  const double tau = tau0, sq = simwire_pypow(tau, 2.0), cu = simwire_pypow(tau, 3.0);\n"
                    f"  for (int i = 0; i < {w}; ++i) {{\n"
                    f"    y[0][i] = {Q0} + {A2} * sq + {A3} * cu;\n"
                    f"    y[1][i] = 2.0 * {A2} * tau + 3.0 * {A3} * sq;\n"
                    f"    y[2][i] = 2.0 * {A2} + 6.0 * {A3} * tau;\n  }}")
        else:
            array_tau = bool({"t0", "tf"} & set(p.batched))
            sq = "tau * tau" if array_tau else "simwire_pypow(tau, 2.0)"
            cu = "pow(tau, 3.0)" if array_tau else "simwire_pypow(tau, 3.0)"
            body = (head + "  const int moving = tau0 >= 0 && tau0 <= tf, done = tau0 > tf;\n"
                    f"  const double tau = simwire_clip(tau0, 0.0, tf), sq = {sq}, cu = {cu};\n"
                    f"  for (int i = 0; i < {w}; ++i) {{\n"
                    f"    y[0][i] = done ? {QF} : {Q0} + {A2} * sq + {A3} * cu;\n"
                    f"    y[1][i] = moving ? 2.0 * {A2} * tau + 3.0 * {A3} * sq : 0.0;\n"
                    f"    y[2][i] = moving ? 2.0 * {A2} + 6.0 * {A3} * tau : 0.0;\n  }}")
        return NativeCode(body, "", P, support=(CLIP, PYPOW))


#: Python's ``float ** float``: libm's ``pow``, the exponent hidden from the compiler (which
#: would turn ``pow(x, 2.0)`` into ``x * x``, not always libm's result)
PYPOW = ("static double simwire_pypow(double x, double y) {\n"
         "  volatile double e = y;\n  return pow(x, e);\n}\n")

#: numpy's ``searchsorted(a, v, "right")``: how many ``a[k] <= v`` (a NaN ``v`` sorts last)
SEARCH_RIGHT = ("static long simwire_search_right(const double *a, long n, double v) {\n"
                "  long lo = 0, hi = n;\n"
                "  while (lo < hi) {\n    const long mid = lo + (hi - lo) / 2;\n"
                "    if (v < a[mid]) hi = mid; else lo = mid + 1;\n  }\n  return lo;\n}\n")

#: Python's float ``a % b`` (CPython's float_rem): ``fmod``, moved to the sign of ``b``
PYMOD = ("static double simwire_pymod(double a, double b) {\n"
         "  double r = fmod(a, b);\n"
         "  if (r != 0.0) { if ((b < 0) != (r < 0)) r += b; } else r = copysign(0.0, b);\n"
         "  return r;\n}\n")


# ----------------------------------------------------------------------------- table
class Table(Block):
    """Signals read from a CSV file and interpolated in time (one output per column).

    The file has a header row; only the time column and the selected columns must be
    numeric (other columns, such as event labels, are ignored).  Each output is 1 wide.

    Parameters
    ----------
    file : str
        CSV file, found next to the diagram, then along ``SIMWIRE_DATA_PATH``.
    columns : list of str or mapping
        Columns to output.  A list names outputs after the columns; a mapping
        ``output: column`` renames them (``knee_angle: knee_theta_deg``).
    time_column : str
        Column holding the time in s (ignored when ``sample_rate`` is given).
    sample_rate : float, optional
        Rows per second.  Row ``i`` (0-based) is then at ``i / sample_rate + t_offset``;
        use it when the tabulated times are rounded.
    t_offset : float
        Time in s added to every row time.
    units : str or mapping, optional
        Unit conversion ``"FROM->TO"`` (``"deg->rad"``) per output, or one for all.
        The converted unit becomes the output port's unit.
    scale : float or mapping, optional
        Factor per output (or one for all), applied after the unit conversion.
    interpolation : {'linear', 'zoh', 'nearest', 'cubic'}
        Between rows: straight lines; the last row at or before ``t`` (zero-order hold);
        the nearest row (ties take the later row); or a not-a-knot cubic spline
        (scipy ``CubicSpline``).
    extrapolation : {'hold', 'error', 'periodic', 'linear'}
        Outside the rows: hold the first/last value; raise ``BlockRuntimeError``; repeat
        the table with period ``last time - first time`` (its last row should repeat its
        first); or continue the straight line through the two end rows.
    """

    type_name = "source.table"
    params = (Param("file", kind="file", confined=True, doc="CSV file with a header row"),
              Param("columns", kind="any", doc="column names, or a mapping output: column"),
              Param("time_column", "time", kind="string", doc="column holding the time in s"),
              Param("sample_rate", None, unit="Hz", doc="row rate; row i is at i/sample_rate + t_offset"),
              Param("t_offset", 0.0, unit="s", doc="time added to every row time"),
              Param("units", None, kind="any", doc="conversion per output, e.g. {knee: deg->rad}"),
              Param("scale", None, kind="any", doc="factor per output, after the unit conversion"),
              Param("interpolation", "linear", kind="choice",
                    choices=("linear", "zoh", "nearest", "cubic"), doc="between rows"),
              Param("extrapolation", "hold", kind="choice",
                    choices=("hold", "error", "periodic", "linear"), doc="outside the rows"))

    # ------------------------------------------------------------------ ports
    def _column_map(self) -> dict:
        """Output name -> column name, from the ``columns`` parameter."""
        cols = self.p.columns
        if isinstance(cols, dict):
            return {str(k): str(v) for k, v in cols.items()}
        if isinstance(cols, str):
            return {cols: cols}
        return {str(c): str(c) for c in cols}

    def output_names(self):
        return list(self._column_map())

    def port(self, name, direction):
        if direction != "out" or name not in self._column_map():
            return None
        units = self._per_output(self.p.units, "units")
        unit = parse_spec(units[name])[1] if name in units else None
        return Port(name, 1, unit=unit, doc=f"column '{self._column_map()[name]}'")

    def configure(self, in_widths):
        return {name: 1 for name in self.output_names()}

    # ------------------------------------------------------------------ loading
    def validate(self, p):
        self._check_columns(p.columns)
        if p.sample_rate is not None and p.sample_rate <= 0:
            raise self.error(f"sample_rate must be positive, got {p.sample_rate}")
        names = self.output_names()
        conversions = {o: conversion(s) for o, s in self._per_output(p.units, "units").items()}
        scales = self._per_output(p.scale, "scale")
        wanted = list(self._column_map().values())
        time_col = None if p.sample_rate is not None else p.time_column
        data, lines = read_columns(Path(p.file), wanted + ([time_col] if time_col else []))
        times = (np.arange(len(lines)) / float(p.sample_rate) if time_col is None
                 else data[time_col]) + float(p.t_offset)
        _check_times(Path(p.file), times, lines)
        values = np.column_stack([data[c] for c in wanted])
        for j, name in enumerate(names):
            if name in conversions:
                values[:, j] = conversions[name](values[:, j])
            if name in scales:
                factor = to_float(evaluate(scales[name], self.ctx.names))
                if np.ndim(factor) != 0:
                    raise self.error(f"scale of '{name}' must be one number, got {scales[name]!r}")
                values[:, j] *= float(factor)
        self._build(times, values)

    def prepare(self, p, batch):
        if p.batched:
            raise self.error(f"parameters of {self.type_name} cannot vary across a batch "
                             f"({', '.join(sorted(p.batched))})")

    def _check_columns(self, cols):
        ok = (isinstance(cols, dict) and cols and all(isinstance(v, str) for v in cols.values())) \
            or (isinstance(cols, (list, tuple)) and cols and all(isinstance(c, str) for c in cols)) \
            or (isinstance(cols, str) and cols)
        if not ok:
            raise self.error("columns must be a column name, a list of column names or a "
                             f"mapping output: column, got {cols!r}")
        names = [cols] if isinstance(cols, str) else list(cols)
        dupes = sorted({c for c in names if names.count(c) > 1})
        if dupes:
            raise self.error(f"columns lists {', '.join(dupes)} more than once")

    def _per_output(self, value, what) -> dict:
        """A per-output mapping from a mapping, or one value for every output."""
        names = self.output_names()
        if value is None:
            return {}
        if not isinstance(value, dict):
            return {name: value for name in names}
        unknown = [k for k in value if k not in names]
        if unknown:
            raise self.error(f"{what}: no output named {', '.join(map(str, unknown))} "
                             f"(outputs: {', '.join(names)})")
        return dict(value)

    def _build(self, times, values):
        """Precompute what the hot loop needs for the chosen interpolation."""
        self._t, self._v = times, values
        self._t0, self._t1 = float(times[0]), float(times[-1])
        self._slope = np.diff(values, axis=0) / np.diff(times)[:, None]
        self._mid = 0.5 * (times[:-1] + times[1:])
        if self.p.interpolation == "cubic":
            from scipy.interpolate import CubicSpline
            self._coef = CubicSpline(times, values, axis=0).c      # (4, n-1, m)

    # ------------------------------------------------------------------ run time
    def outputs(self, t, x, u, p):
        y = self._value(self._inside(t))
        return [y[:, j:j + 1] for j in range(y.shape[1])]

    def _inside(self, t):
        """Map ``t`` into the table's time range as the extrapolation mode says."""
        tol = TIME_TOL * max(1.0, abs(t))
        if self._t0 - tol <= t <= self._t1 + tol:
            return min(max(t, self._t0), self._t1)
        mode = self.p.extrapolation
        if mode == "hold":
            return min(max(t, self._t0), self._t1)
        if mode == "periodic":
            return self._t0 + (t - self._t0) % (self._t1 - self._t0)
        if mode == "linear":
            return t
        raise BlockRuntimeError(f"time {t:.10g} s is outside the table {Path(self.p.file).name} "
                                f"({self._t0:.10g} to {self._t1:.10g} s) and extrapolation "
                                f"is 'error'", block=self.name, time=t)

    def _value(self, t):
        """Table values at ``t`` as a ``(1, columns)`` array."""
        mode = self.p.interpolation
        if mode == "linear" or not self._t0 <= t <= self._t1:
            # also the straight-line extrapolation of every other mode
            i = min(max(int(np.searchsorted(self._t, t, "right")) - 1, 0), len(self._t) - 2)
            return (self._v[i] + (t - self._t[i]) * self._slope[i])[None, :]
        if mode == "zoh":
            i = int(np.searchsorted(self._t, t + TIME_TOL * max(1.0, abs(t)), "right")) - 1
            return self._v[max(i, 0)][None, :]
        if mode == "nearest":
            return self._v[int(np.searchsorted(self._mid, t, "right"))][None, :]
        i = min(max(int(np.searchsorted(self._t, t, "right")) - 1, 0), len(self._t) - 2)
        dt, c = t - self._t[i], self._coef[:, i, :]
        return (((c[0] * dt + c[1]) * dt + c[2]) * dt + c[3])[None, :]

    def native(self, p, batch):
        """C of :meth:`outputs`: the table in ``P``, rows found by binary search.

        ``P`` holds the row times, the values and slopes (row-major, one column per
        output), then the midpoints (nearest) or the spline coefficients (cubic) that
        :meth:`_build` computed, so the C repeats only :meth:`_inside` and :meth:`_value`.

        With ``extrapolation: error`` the body returns 1 outside the table and the run
        raises :meth:`_inside`'s error, at the same time as the Python engine.
        """
        from simwire.native import NativeCode

        n, m = self._v.shape
        if n < 2:           # the Python fails on one row (no slope); leave it there
            return None
        mode, extra = self.p.interpolation, self.p.extrapolation
        parts = [self._t, self._v.ravel(), self._slope.ravel()]
        if mode == "nearest":
            parts.append(self._mid)
        if mode == "cubic":
            parts.append(self._coef.ravel())        # c[k, i, j] at (k * (n-1) + i) * m + j
        P = np.concatenate([np.asarray(a, dtype=float).ravel() for a in parts])[None, :]
        V, S, X = n, n + n * m, n + n * m + (n - 1) * m    # offsets of values, slopes, extra
        tol = f"{TIME_TOL!r} * (fabs({{0}}) > 1.0 ? fabs({{0}}) : 1.0)"
        outside = {"hold": "    s = P[0] > t ? P[0] : t;\n    s = P[{last}] < s ? P[{last}] : s;\n",
                   "periodic": "    s = P[0] + simwire_pymod(t - P[0], P[{last}] - P[0]);\n",
                   "linear": "    s = t;\n",
                   "error": "    return 1;  /* the Python raises */\n"}[extra].format(last=n - 1)
        lines = [f"  const double tol = {tol.format('t')};",
                 "  double s;  /* t mapped into the table's range (_inside) */",
                 f"  if (P[0] - tol <= t && t <= P[{n - 1}] + tol) {{",
                 f"    s = P[0] > t ? P[0] : t;\n    s = P[{n - 1}] < s ? P[{n - 1}] : s;",
                 "  } else {", outside.rstrip("\n"), "  }"]
        segment = (f"    long i = simwire_search_right(P, {n}, s) - 1;\n"
                   f"    i = i < 0 ? 0 : (i > {n - 2} ? {n - 2} : i);\n")
        linear = (segment + f"    for (int j = 0; j < {m}; ++j) "
                  f"y[j][0] = P[{V} + i * {m} + j] + (s - P[i]) * P[{S} + i * {m} + j];\n    return;")
        lines += [f"  if ({int(mode == 'linear')} || !(P[0] <= s && s <= P[{n - 1}])) {{", linear, "  }"]
        if mode == "zoh":
            lines += [f"  long i = simwire_search_right(P, {n}, s + {tol.format('s')}) - 1;",
                      "  if (i < 0) i = 0;",
                      f"  for (int j = 0; j < {m}; ++j) y[j][0] = P[{V} + i * {m} + j];"]
        elif mode == "nearest":
            lines += [f"  const long i = simwire_search_right(P + {X}, {n - 1}, s);",
                      f"  for (int j = 0; j < {m}; ++j) y[j][0] = P[{V} + i * {m} + j];"]
        elif mode == "cubic":
            c = [f"P[{X} + ({k} * {n - 1} + i) * {m} + j]" for k in range(4)]
            lines += ["  {", segment.rstrip("\n"), "    const double dt = s - P[i];",
                      f"    for (int j = 0; j < {m}; ++j) "
                      f"y[j][0] = (({c[0]} * dt + {c[1]}) * dt + {c[2]}) * dt + {c[3]};", "  }"]
        body = "\n".join(lines)
        support = (SEARCH_RIGHT, PYMOD) if extra == "periodic" else (SEARCH_RIGHT,)
        if extra != "error":
            return NativeCode(body, "", P, support=support)

        def error(member, code, t):
            try:
                self._inside(t)
            except BlockRuntimeError as exc:
                return exc
            return BlockRuntimeError(f"failed in C at t = {t:.10g} s", block=self.name, time=t)
        # a body with an error channel returns a status: 0 where it returned before
        return NativeCode(body.replace("return;", "return 0;"), "", P, support=support, error=error)


def _check_times(path: Path, times, lines):
    bad = np.flatnonzero(np.diff(times) <= 0)
    if len(bad):
        k = int(bad[0])
        raise DiagramError(f"{path}:{lines[k + 1]}: times must increase strictly, but "
                           f"{times[k + 1]:.10g} s follows {times[k]:.10g} s (line {lines[k]})")
