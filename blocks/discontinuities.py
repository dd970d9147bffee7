"""Simulink's Discontinuities library: quantizer, Coulomb and viscous friction, relay,
rate limiter, backlash and a hit-crossing detector.

Names.  The two static maps (the output a function of the input at the same instant,
evaluated at every solver stage) are ``math.quantizer`` and ``math.coulomb_friction``,
beside ``math.saturation`` and ``math.deadzone`` (Simulink lists those two under
Discontinuities as well).  The blocks that remember something are discrete blocks, under
``discontinuity.*``: like ``linear.memory`` they have a ``sample_time`` (default: every
master step) and an ``offset``.

The state rule of the discrete ones, on the fixed-step master.  At each sample hit ``k``
the output is computed from the input at that hit and the state left by the hit before
(``y_k = f(u_k, x_k)``: direct feedthrough, as Simulink's blocks), and the update at the
same hit stores what that output needs next (``x_{k+1} = g(u_k, x_k)``).  Between hits
and within the solver's stages the output is held, in both engines alike (the master's
zero-order hold of discrete outputs), so a relay switches at a step, never inside one,
and the master locates no zero crossing (it never cuts a step at one; the blocks'
``time`` outputs below record when a crossing happened, and a run lists them).  At the very first step the master computes
every output, hit or not, from the initial state.

Event times.  Where the switching instant matters, ``discontinuity.relay`` and
``discontinuity.hit_crossing`` report it too, as an output ``time``: the crossing that
made the block act at hit ``k`` is located between the previous hit ``(t_{k-1}, u_{k-1})``
and this one ``(t_k, u_k)`` by linear interpolation,
``t* = t_{k-1} + (level - u_{k-1}) / (u_k - u_{k-1}) * (t_k - t_{k-1})``, computed as
``t_k - (u_k - level) / (u_k - u_{k-1}) * (t_k - t_{k-1})`` (the same value, exactly
``t_k`` when ``u_k == level``, and within ``[t_{k-1}, t_k]``); it is held until the next
crossing, and before the first it is the parameter ``no_crossing`` (default -1.0; it must
be finite, since the master stops a run on a non-finite output).  A recorder wired to
``time`` records the event times in both engines.  Nothing else changes: the master and
its solver know nothing of the event, the step stays fixed and is not cut at the event
(the solver integrates across it), and the block's own output still switches at the hit
``t_k``, so what the event does downstream is up to one hit interval late; ``time`` is a
record of when it happened.  Both blocks also count their events (output ``count``) and
declare them (:attr:`simwire.block.Block.event_outputs`): a run lists every one, with
its located time, in ``result.meta["events"]`` (``meta.json``), in both engines alike
(:mod:`simwire.events`).

The accuracy of ``time``.  Exact (to rounding) when the input is linear between the two
hits, as a ramp is.  Otherwise, with ``h = t_k - t_{k-1}`` (the sample time, or the master
step) and ``u`` twice differentiable on ``[t_{k-1}, t_k]`` with ``u'`` nonzero there (one
crossing, ``t*``): the interpolant differs from
``u`` by ``e(t) = u''(xi)/2 (t - t_{k-1}) (t - t_k)``, so ``|e| <= (h^2/8) max|u''|``; at
the located ``t^`` the interpolant is at the level, ``u(t^) - u(t*) = e(t^)``, and by the
mean value theorem ``|t^ - t*| = |e(t^)| / |u'(eta)|``, hence::

    |t^ - t*| <= (h^2 / 8) * max|u''| / min|u'|      (max, min over [t_{k-1}, t_k])

second order in ``h``: halving the hit interval quarters the error (to leading order,
``|u''/(2 u')| (t* - t_{k-1}) (t_k - t*)`` at the crossing, largest at mid-interval).
It grows where the input grazes the level (``u'`` small), and an even number of crossings
within one interval (out through the level and back between two hits) is not seen at
all.  ``u_k`` are
the samples the block is given: an input computed by the fixed-step solver carries the
solver's own error ``du`` at the hits, which moves the located time by about
``du / |u'|`` more.

Every numeric parameter is a scalar or one value per element, and may vary across a
batch (``(1 or B, width)``).  Each block's C repeats its numpy operation for operation.
"""

from __future__ import annotations

import numpy as np

from simwire.block import DiscreteBlock, Param, Port, State

from ._batch import common_length
from ._native import ROUND_C, round_away
from .math import Elementwise

_SAMPLING = (Param("sample_time", None, unit="s", kind="time",
                   doc="sample period (default: every master step)"),
             Param("offset", 0, unit="s", kind="time", doc="time of the first sample hit"))
_NO_CROSSING = Param("no_crossing", -1.0, unit="s", kind="vector",
                    doc="the time output before the first crossing (finite)")  # NaN: Param refuses it


def _finite_no_crossing(p) -> list:
    if not np.all(np.isfinite(np.asarray(p.no_crossing, dtype=float))):
        return [("no_crossing", f"must be finite (the master stops a run on a non-finite output), "
                                f"got {p.no_crossing}")]
    return []


def _located(t, tprev, v, prev, level):
    """The time the input crossed ``level`` between ``(tprev, prev)`` and ``(t, v)``, by
    linear interpolation: exactly ``t`` when ``v == level`` (numpy; the C is :func:`_located_c`)."""
    return t - (v - level) / (v - prev) * (t - tprev)


def _located_c(tprev, prev, level):
    """C of :func:`_located`, operation for operation."""
    return f"t - (v - {level}) / (v - {prev}) * (t - {tprev})"


class _PerElement(Elementwise):
    """One input, outputs of its width; ``vector_params`` are scalars or one per element.

    Subclasses give ``_problems(p)``: ``[(parameter, message), ...]`` for values that do
    not fit together, checked on the raw values and again on a batch's.
    """

    output_ports = (Port("out", None, doc="output y"),)

    def _problems(self, p) -> list:
        return []

    def validate(self, p):
        common_length(self, p, self.vector_params)
        problems = self._problems(p)
        if problems:
            name, message = problems[0]
            raise self.error(f"{self.type_name}: parameter '{name}': {message}")

    def _rows(self, p, *names):
        """``P`` of the named parameters, each ``w`` wide (``P[k*w + i]``: the k-th at ``i``)."""
        from ._native import param_rows
        return param_rows(*(getattr(p, n) for n in names), width=self.out_widths["out"])

    def _in_c(self):
        """C of element ``i`` of the input (a width-1 input is read at 0, as numpy broadcasts)."""
        from ._native import index
        return f"u[0][{index(self.in_widths['in'], self.out_widths['out'])}]"


# ----------------------------------------------------------------------------- static maps
class Quantizer(_PerElement):
    """Quantizer: out = interval * round(in / interval) (Simulink's Quantizer).

    ``round`` takes halves away from zero, as Simulink's (and C's) round does: with
    interval 0.5, an input of 0.25 gives 0.5 and -0.25 gives -0.5 (numpy's ``round``
    would give 0).  Static, with direct feedthrough.

    Parameters
    ----------
    interval : float or list of float
        Quantization interval q > 0 (scalar, or one per element).
    """

    type_name = "math.quantizer"
    output_ports = (Port("out", None, doc="the input on the grid q*k"),)
    params = (Param("interval", 0.5, kind="vector", doc="quantization interval q > 0"),)
    vector_params = ("interval",)

    def _problems(self, p):
        q = np.asarray(p.interval, dtype=float)
        return [("interval", f"must be positive, got {p.interval}")] if not np.all(q > 0) else []

    def outputs(self, t, x, u, p):
        return (p.interval * round_away(u[0] / p.interval),)

    def native(self, p, batch):
        """C of :meth:`outputs` (``simwire_round_away``: :func:`round_away`)."""
        from simwire.native import NativeCode
        w = self.out_widths["out"]
        body = f"  for (int i = 0; i < {w}; ++i) y[0][i] = P[i] * simwire_round_away({self._in_c()} / P[i]);"
        return NativeCode(body, "", self._rows(p, "interval"), (ROUND_C,))


class CoulombFriction(_PerElement):
    """Coulomb and viscous friction: out = sign(in) * (offset + gain * |in|).

    Simulink's Coulomb & Viscous Friction: a step of height ``offset`` at zero plus a
    linear term; the output is 0 at in = 0 (NaN stays NaN, as numpy's sign).  Static.

    Parameters
    ----------
    offset : float or list of float
        Coulomb friction (the output's jump at zero is twice it).
    gain : float or list of float
        Viscous friction coefficient.
    """

    type_name = "math.coulomb_friction"
    output_ports = (Port("out", None, doc="friction sign(u) (offset + gain |u|)"),)
    params = (Param("offset", 1.0, kind="vector", doc="Coulomb friction level"),
              Param("gain", 1.0, kind="vector", doc="viscous friction coefficient"))
    vector_params = ("offset", "gain")

    def outputs(self, t, x, u, p):
        v = u[0]
        return (np.sign(v) * (p.offset + p.gain * np.abs(v)),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the sign as ``math.sign``'s, times the magnitude."""
        from simwire.native import NativeCode
        w = self.out_widths["out"]
        body = (f"  for (int i = 0; i < {w}; ++i) {{\n    const double v = {self._in_c()};\n"
                "    const double s = v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : (v == 0.0 ? 0.0 : v));\n"
                f"    y[0][i] = s * (P[i] + P[{w} + i] * fabs(v));\n  }}")
        return NativeCode(body, "", self._rows(p, "offset", "gain"))


# ----------------------------------------------------------------------------- with memory
class _Sampled(_PerElement, DiscreteBlock):
    """A discrete block of :data:`_SAMPLING` whose output and next state come from one rule.

    Subclasses define :meth:`step` (numpy: ``(y, next state)`` from ``t, x, u_k``) and
    :meth:`step_c` (the same in C, element ``i``), which :meth:`outputs`,
    :meth:`update` and :meth:`native` share, so that the output and the state can never
    follow two readings of the rule.  States whose declared width is None are as wide as
    the signal; ``started`` (width 1) is 0 before the first hit and 1 after.
    """

    kind = "discrete"
    feedthrough = True

    def configure_states(self):
        w = self.out_widths["out"]
        self.state_widths = {s.name: (w if s.width is None else s.width) for s in self.states}

    def split(self, x):
        """The state columns of each named state, in declared order."""
        parts, start = {}, 0
        for s in self.states:
            n = self.state_widths[s.name]
            parts[s.name], start = x[:, start:start + n], start + n
        return parts

    def offsets(self):
        """Where each named state starts in ``x`` (for the C)."""
        out, start = {}, 0
        for s in self.states:
            out[s.name], start = start, start + self.state_widths[s.name]
        return out

    def step(self, t, s, v, p):
        """``(y, [next state parts in declared order])`` at a hit: ``s`` from :meth:`split`;
        ``y`` the output, or a tuple of the outputs in declared order."""
        raise NotImplementedError

    def step_c(self, w):
        """``(body, y, nxt, after)``: C inside ``for (i < w)`` defining ``v`` (the input)
        and what ``y`` (the output's expression, or a tuple of one per output) needs;
        ``nxt`` the statements writing element ``i`` of the next state to ``xn``;
        ``after`` those after the loop."""
        raise NotImplementedError

    def _time_initial(self, p):
        """The initial state with the ``time`` state (the held event time) at ``no_crossing``."""
        fill = np.atleast_2d(np.asarray(p.no_crossing, dtype=float))
        x0 = np.zeros((fill.shape[0], self.n_states))
        at, w = self.offsets()["time"], self.state_widths["time"]
        x0[:, at:at + w] = np.broadcast_to(fill, (fill.shape[0], w))
        return x0

    def _state_rows(self, x, parts):
        rows = x.shape[0]
        for part in parts:
            rows = max(rows, np.shape(part)[0])
        return np.concatenate([np.broadcast_to(np.asarray(part, dtype=float), (rows, np.shape(part)[1]))
                               for part in parts], axis=1)

    def outputs(self, t, x, u, p):
        with np.errstate(all="ignore"):  # the unused branch of a where may divide by zero
            y = self.step(t, self.split(x), np.asarray(u[0], dtype=float), p)[0]
        return y if isinstance(y, tuple) else (y,)

    def update(self, t, x, u, p):
        with np.errstate(all="ignore"):
            return self._state_rows(x, self.step(t, self.split(x), np.asarray(u[0], dtype=float), p)[1])

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`update`, both from :meth:`step_c`."""
        from simwire.native import NativeCode
        w = self.out_widths["out"]
        body, y, nxt, after = self.step_c(w)
        loop = f"  for (int i = 0; i < {w}; ++i) {{\n    const double v = {self._in_c()};\n{body}"
        ys = "".join(f"    y[{j}][i] = {e};\n" for j, e in enumerate(y if isinstance(y, tuple) else (y,)))
        return NativeCode(f"{loop}{ys}  }}", params=self._params_c(p), update=f"{loop}{nxt}  }}\n{after}")

    def _params_c(self, p):
        return self._rows(p, *self.vector_params)


class Relay(_Sampled):
    """Relay with hysteresis: on_value once in >= switch_on, off_value once in <= switch_off.

    Simulink's Relay.  Between the two points the relay keeps its last output; it starts
    off.  At each sample hit ``k`` (default: every master step):
    ``on_k = 1 if u_k >= switch_on, else 0 if u_k <= switch_off, else on_{k-1}``
    (``on_{-1} = 0``; with equal points the on test wins), and
    ``out_k = on_value if on_k else off_value``, held until the next hit (also within the
    solver's stages).

    ``time`` is the time of the most recent switch, on or off, located between the hits
    (see the module's "Event times" and its accuracy): at a hit where ``on_k != on_{k-1}``
    the crossing of ``switch_on`` (switching on: the input rose through it) or of
    ``switch_off`` (switching off: it fell through it), interpolated between the previous
    hit and this one; held until the next switch; ``no_crossing`` before the first.  A
    relay that switches on at its very first hit (no previous hit to interpolate from)
    reports that hit's time.  With equal points an input leaving the point downward
    reports the hit where it was at the point.  ``count`` is the number of switches so
    far (on and off).  The states are ``on`` (0 or 1 per element), the input and time of
    the last hit, the held ``time``, ``count`` and ``started``.

    Every switch is listed in a run's ``meta["events"]`` (kind ``switch``; see
    :mod:`simwire.events`).

    Parameters
    ----------
    switch_on, switch_off : float or list of float
        Switch-on and switch-off points, ``switch_off <= switch_on``.
    on_value, off_value : float or list of float
        The output when on and when off.
    no_crossing : float or list of float
        ``time`` before the first switch (finite; default -1.0).
    """

    type_name = "discontinuity.relay"
    output_ports = (Port("out", None, doc="on_value or off_value"),
                    Port("time", None, doc="time of the last switch, interpolated between hits"),
                    Port("count", None, doc="number of switches so far"))
    params = _SAMPLING + (
        Param("switch_on", 0.5, kind="vector", doc="input at or above which the relay turns on"),
        Param("switch_off", -0.5, kind="vector", doc="input at or below which the relay turns off"),
        Param("on_value", 1.0, kind="vector", doc="output when on"),
        Param("off_value", 0.0, kind="vector", doc="output when off"),
        _NO_CROSSING)
    states = (State("on", None, doc="1 while the relay is on, else 0 (starts off)"),
              State("previous", None, doc="the input at the last hit"),
              State("t", 1, unit="s", doc="the time of the last hit"),
              State("time", None, unit="s", doc="the time of the last switch (no_crossing before)"),
              State("count", None, doc="switches so far"),
              State("started", 1, doc="1 once a hit has been taken"))
    vector_params = ("switch_on", "switch_off", "on_value", "off_value", "no_crossing")
    event_outputs = ("switch", "count", "time")

    def _problems(self, p):
        if np.any(np.asarray(p.switch_off, dtype=float) > np.asarray(p.switch_on, dtype=float)):
            return [("switch_off", f"switch_off {p.switch_off} is above switch_on {p.switch_on}")]
        return _finite_no_crossing(p)

    def initial_state(self, p, batch):
        return self._time_initial(p)

    def step(self, t, s, v, p):
        was = s["on"]
        on = np.where(v >= p.switch_on, 1.0, np.where(v <= p.switch_off, 0.0, was))
        level = np.where(on > 0.5, p.switch_on, p.switch_off)
        at = np.where(s["started"] > 0.5, _located(t, s["t"], v, s["previous"], level), t)
        time = np.where(on != was, at, s["time"])
        count = s["count"] + np.where(on != was, 1.0, 0.0)
        y = np.where(on > 0.5, p.on_value, p.off_value)
        return (y, time, count), [on, v + np.zeros_like(was), np.full((1, 1), float(t)), time, count,
                                  np.ones((1, 1))]

    def step_c(self, w):
        at = self.offsets()
        prev, time, tprev = f"x[{at['previous']} + i]", f"x[{at['time']} + i]", f"x[{at['t']}]"
        body = (f"    const double on = v >= P[i] ? 1.0 : (v <= P[{w} + i] ? 0.0 : x[i]);\n"
                f"    const double lv = on > 0.5 ? P[i] : P[{w} + i];\n"
                f"    const double at = x[{at['started']}] > 0.5 ? {_located_c(tprev, prev, 'lv')} : t;\n"
                f"    const double tm = on != x[i] ? at : {time};\n"
                f"    const double ct = x[{at['count']} + i] + (on != x[i] ? 1.0 : 0.0);\n")
        nxt = (f"    xn[i] = on;\n    xn[{at['previous']} + i] = v + 0.0;\n"
               f"    xn[{at['time']} + i] = tm;\n    xn[{at['count']} + i] = ct;\n")
        after = f"  xn[{at['t']}] = t;\n  xn[{at['started']}] = 1.0;\n"
        return body, (f"on > 0.5 ? P[{2 * w} + i] : P[{3 * w} + i]", "tm", "ct"), nxt, after

    def _params_c(self, p):
        return self._rows(p, "switch_on", "switch_off", "on_value", "off_value")


class RateLimiter(_Sampled):
    """Rate limiter: the output's slope kept within [falling, rising] per second.

    Simulink's Rate Limiter, against the output of the previous sample hit: at hit ``k``
    (time ``t_k``; default every master step) with ``dt = t_k - t_{k-1}``,
    ``rate = (u_k - y_{k-1}) / dt`` and
    ``y_k = y_{k-1} + rising dt`` if ``rate > rising``, ``y_{k-1} + falling dt`` if
    ``rate < falling``, else ``u_k``.  The output at the first hit is ``initial``, or
    without it the input itself (the limiter starts without a jump, as Simulink's
    continuous Rate Limiter passes the initial input).  Held between hits.

    Parameters
    ----------
    rising : float or list of float
        Largest rate of increase, (signal unit)/s.
    falling : float or list of float
        Largest rate of decrease (negative for a decrease), ``falling <= rising``.
    initial : float or list of float, optional
        Output at the first sample hit (default: the input there).
    """

    type_name = "discontinuity.rate_limiter"
    output_ports = (Port("out", None, doc="rate-limited signal"),)
    params = _SAMPLING + (
        Param("rising", 1.0, kind="vector", doc="rising slew rate, per s"),
        Param("falling", -1.0, kind="vector", doc="falling slew rate (negative), per s"),
        Param("initial", None, kind="vector", doc="output at the first hit (default: the input)"))
    states = (State("y", None, doc="the output at the last hit"),
              State("t", 1, unit="s", doc="the time of the last hit"),
              State("started", 1, doc="1 once a hit has been taken"))
    vector_params = ("rising", "falling", "initial")   # an absent initial counts as 1 wide

    def _problems(self, p):
        if np.any(np.asarray(p.falling, dtype=float) > np.asarray(p.rising, dtype=float)):
            return [("falling", f"falling rate {p.falling} is above rising rate {p.rising}")]
        return []

    def step(self, t, s, v, p):
        prev = s["y"]
        dt = t - s["t"]
        rate = (v - prev) / dt
        limited = np.where(rate > p.rising, prev + p.rising * dt,
                           np.where(rate < p.falling, prev + p.falling * dt, v))
        first = v if p.initial is None else p.initial
        y = np.where(s["started"] > 0.5, limited, first)
        return y, [y, np.full((1, 1), float(t)), np.ones((1, 1))]

    def step_c(self, w):
        at = self.offsets()
        first = "v" if self.p.initial is None else f"P[{2 * w} + i]"
        body = (f"    const double prev = x[i], dt = t - x[{at['t']}];\n"
                "    const double rate = (v - prev) / dt;\n"
                f"    const double lim = rate > P[i] ? prev + P[i] * dt\n"
                f"                     : (rate < P[{w} + i] ? prev + P[{w} + i] * dt : v);\n"
                f"    const double yi = x[{at['started']}] > 0.5 ? lim : {first};\n")
        after = f"  xn[{at['t']}] = t;\n  xn[{at['started']}] = 1.0;\n"
        return body, "yi", "    xn[i] = yi;\n", after

    def _params_c(self, p):
        return self._rows(p, "rising", "falling", *(("initial",) if p.initial is not None else ()))


class Backlash(_Sampled):
    """Backlash: the output follows the input only while the input pushes a side of the gap.

    Simulink's Backlash (play in a gear train).  A deadband of ``width`` is centred on
    the output; at each sample hit ``k`` (default every master step)
    ``y_k = u_k - width/2`` if that is above ``y_{k-1}`` (the input drives the upper side),
    ``u_k + width/2`` if that is below ``y_{k-1}`` (the lower side), else ``y_{k-1}``
    (disengaged), with ``y_{-1} = initial``: an input already outside the deadband about
    ``initial`` engages at the first hit.  Held between hits.

    Parameters
    ----------
    width : float or list of float
        Deadband width >= 0 (0: the output is the input).
    initial : float or list of float
        Output before the first hit.
    """

    type_name = "discontinuity.backlash"
    output_ports = (Port("out", None, doc="output with backlash"),)
    params = _SAMPLING + (
        Param("width", 1.0, kind="vector", doc="deadband width >= 0"),
        Param("initial", 0.0, kind="vector", doc="output before the first hit"))
    states = (State("y", None, doc="the output at the last hit"),)
    vector_params = ("width", "initial")

    def _problems(self, p):
        if np.any(np.asarray(p.width, dtype=float) < 0):
            return [("width", f"deadband width must not be negative, got {p.width}")]
        return []

    def initial_state(self, p, batch):
        x0 = np.atleast_2d(np.asarray(p.initial, dtype=float))
        return np.broadcast_to(x0, (x0.shape[0], self.state_widths["y"])).copy()

    def step(self, t, s, v, p):
        prev, half = s["y"], 0.5 * p.width
        lo, hi = v - half, v + half
        y = np.where(lo > prev, lo, np.where(hi < prev, hi, prev))
        return y, [y]

    def step_c(self, w):
        body = ("    const double half = 0.5 * P[i], lo = v - half, hi = v + half;\n"
                "    const double yi = lo > x[i] ? lo : (hi < x[i] ? hi : x[i]);\n")
        return body, "yi", "    xn[i] = yi;\n", ""

    def _params_c(self, p):
        return self._rows(p, "width")


class HitCrossing(_Sampled):
    """Hit crossing: 1.0 at the sample hit where the input reached or crossed ``level``,
    with the crossing's time located between the hits and a count of the crossings.

    Like Simulink's Hit Crossing block's output port, on the step grid: at hit ``k``
    (default every master step) ``out`` is 1 when ``u_{k-1} < level <= u_k`` (rising)
    or ``u_{k-1} > level >= u_k`` (falling), as ``direction`` selects, else 0, and 0 at
    the first hit.  The crossing is seen at the first hit at or after it.

    ``time`` is the time of the most recent crossing, located by linear interpolation
    between the previous hit and this one,
    ``t* = t_{k-1} + (level - u_{k-1}) / (u_k - u_{k-1}) * (t_k - t_{k-1})`` (exactly
    ``t_k`` when the input reaches the level at the hit; see the module's "Event times"
    for its accuracy, ``(h^2/8) max|u''| / min|u'|``), held until the next crossing, and
    ``no_crossing`` before the first.  An input at the level at ``t_{k-1}`` crossed (or
    touched) it there, counted at hit ``k-1`` with time ``t_{k-1}``; leaving the level is
    no new crossing, so the interpolation never divides by zero.  ``count`` is the number
    of crossings so far (of the direction watched): in a run recorded every N steps, a
    jump of ``count`` by more than one between recorded rows tells the crossings the rows
    missed.  All three per element.

    Every crossing is listed in a run's ``meta["events"]`` (kind ``crossing``; see
    :mod:`simwire.events`).

    Parameters
    ----------
    level : float or list of float
        The level watched: Simulink's "hit crossing offset" (``offset`` is the time of
        the first sample hit here, as for every discrete block).
    direction : {'either', 'rising', 'falling'}
    no_crossing : float or list of float
        ``time`` before the first crossing (finite; default -1.0).
    """

    type_name = "discontinuity.hit_crossing"
    output_ports = (Port("out", None, doc="1.0 at a crossing, else 0"),
                    Port("time", None, doc="time of the last crossing, interpolated between hits"),
                    Port("count", None, doc="number of crossings so far"))
    params = _SAMPLING + (
        Param("level", 0.0, kind="vector", doc="the hit-crossing offset"),
        Param("direction", "either", kind="choice", choices=("either", "rising", "falling"),
              doc="crossings counted: either, rising or falling"),
        _NO_CROSSING)
    states = (State("previous", None, doc="the input at the last hit"),
              State("t", 1, unit="s", doc="the time of the last hit"),
              State("time", None, unit="s", doc="the time of the last crossing (no_crossing before)"),
              State("count", None, doc="crossings so far"),
              State("started", 1, doc="1 once a hit has been taken"))
    vector_params = ("level", "no_crossing")
    event_outputs = ("crossing", "count", "time")

    def _problems(self, p):
        return _finite_no_crossing(p)

    def initial_state(self, p, batch):
        return self._time_initial(p)

    def step(self, t, s, v, p):
        prev, level = s["previous"], p.level
        up = (prev < level) & (v >= level) if p.direction != "falling" else False
        down = (prev > level) & (v <= level) if p.direction != "rising" else False
        hit = (s["started"] > 0.5) & (up | down)
        time = np.where(hit, _located(t, s["t"], v, prev, level), s["time"])
        count = s["count"] + np.where(hit, 1.0, 0.0)
        y = np.where(hit, 1.0, 0.0)
        return (y, time, count), [v + np.zeros_like(prev), np.full((1, 1), float(t)), time, count,
                                  np.ones((1, 1))]

    def step_c(self, w):
        at = self.offsets()
        up = "(x[i] < P[i] && v >= P[i])"
        down = "(x[i] > P[i] && v <= P[i])"
        hit = {"either": f"{up} || {down}", "rising": up, "falling": down}[self.p.direction]
        time, count, tprev = f"x[{at['time']} + i]", f"x[{at['count']} + i]", f"x[{at['t']}]"
        body = (f"    const int hit = x[{at['started']}] > 0.5 && ({hit});\n"
                f"    const double tm = hit ? {_located_c(tprev, 'x[i]', 'P[i]')} : {time};\n"
                f"    const double ct = {count} + (hit ? 1.0 : 0.0);\n")
        nxt = (f"    xn[i] = v + 0.0;\n    xn[{at['time']} + i] = tm;\n"
               f"    xn[{at['count']} + i] = ct;\n")
        after = f"  xn[{at['t']}] = t;\n  xn[{at['started']}] = 1.0;\n"
        return body, ("hit ? 1.0 : 0.0", "tm", "ct"), nxt, after

    def _params_c(self, p):
        return self._rows(p, "level")
