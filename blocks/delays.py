"""Delays and calculus: the discrete-time integrator, the filtered derivative and the
transport delays (Simulink's Discrete-Time Integrator, Derivative, Transport Delay and
Variable Transport Delay).

State layouts (recorded as ``<block>.x`` / ``<block>.xd``):

- ``linear.discrete_integrator``: ``x`` (``width``: the integrator state ``x_k``), then
  ``previous_reset`` (1: the reset input at the previous hit, for the rising edge).
- ``linear.derivative``: ``x`` (``width``): the input low-pass filtered with ``tau``.
- ``linear.transport_delay`` / ``linear.variable_transport_delay``: ``buffer``
  (``N * width``: the inputs of the last ``N`` sample hits, oldest first, one row of
  ``width`` per hit), then ``count`` (1: hits stored so far, capped at ``N``).

A transfer function with an input delay, ``G(s) e^{-L s}``, is no block of its own:
wire a ``linear.transport_delay`` before a ``linear.tf`` (diagrams/examples/delays.yaml).
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, DiscreteBlock, Param, Port, State

from ._batch import common_length, full_width, row


def _width_from(block, in_widths, names):
    """Output width: the input's, else the common length of the vector parameters."""
    w = in_widths.get("in")
    n = common_length(block, block.p, names)
    return w if w is not None else (n if n > 1 else None)


def _length_problems(block, in_widths, names):
    """``check_widths`` messages for vector parameters that fit neither 1 nor the input."""
    from ._batch import member_shape
    w = in_widths.get("in")
    messages = []
    for name in names:
        n = int(np.prod(member_shape(block.p, name)))
        if w is not None and n not in (1, w):
            messages.append(("in", f"'{name}' has {n} elements but the input has width {w}"))
    return messages


def _sample_time(block, p) -> float | None:
    """The sample time as a positive float (a zero one is refused, naming the parameter);
    None when it is not given (it is then the master step, see :func:`_period`)."""
    if p.sample_time is None:
        return None
    T = float(p.sample_time)
    if not T > 0:
        raise block.error(f"{block.type_name}: parameter 'sample_time' must be positive, got {T:g}")
    return T


def _period(block, p) -> float:
    """The sample time in s: the parameter's, else the master step
    (:attr:`simwire.block.Block.master_step`, set by the compiler before the states are
    sized), kept as ``p.period`` for the equations of both engines."""
    T = _sample_time(block, p)
    if T is None:
        if block.master_step is None:
            raise block.error(f"{block.type_name}: no sample_time given and no master step (time.step) "
                              f"to default to")
        T = float(block.master_step)
    p.period = T
    return T


#: the sample time of the blocks below: the master step unless given
_SAMPLE_TIME_DOC = "period of the buffer's samples (default: the master step; else a multiple of it)"


class _VectorParams:
    """The output width of a block whose ``_vectors`` parameters are scalars or one value
    per element: their common length, or the input's width."""

    _vectors: tuple = ()

    def configure(self, in_widths):
        return {"out": _width_from(self, in_widths, self._vectors)}

    def default_width(self, output):
        return common_length(self, self.p, self._vectors)

    def check_widths(self, in_widths):
        return super().check_widths(in_widths) + _length_problems(self, in_widths, self._vectors)


# ----------------------------------------------------------------------------- integrator
#: the share of ``K T u_k`` that enters the output at hit k (the rest enters the next state)
_OUTPUT_SHARE = {"forward_euler": 0.0, "backward_euler": 1.0, "trapezoidal": 0.5}


class DiscreteIntegrator(_VectorParams, DiscreteBlock):
    """Discrete-time integrator ``K T / (z - 1)`` and its backward-Euler and trapezoidal forms.

    With ``c = 0`` (forward Euler), ``1`` (backward Euler) or ``1/2`` (trapezoidal), on
    every sample hit ``k``::

        y_k     = x_k + c K T u_k
        x_{k+1} = y_k + (1 - c) K T u_k

    which is Simulink's Discrete-Time Integrator: ``K T/(z - 1)``, ``K T z/(z - 1)`` and
    ``K T/2 (z + 1)/(z - 1)`` (python-control's ``c2d(K/s, T)`` with methods ``euler``,
    ``backward_diff`` and ``tustin``).  ``x_0 = x0`` is the state (Simulink's "initial
    condition setting: state"): backward Euler's first output is ``x0 + K T u_0``.

    **Limits** (Simulink's "limit output"): with finite ``lower``/``upper`` the output
    and the state are both clipped, ``y_k = clip(...)`` and ``x_{k+1} = clip(...)``, so the
    integrator never winds up and leaves a limit on the first hit the input reverses.

    **Reset**: the optional scalar ``reset`` input (undriven: never) restarts every
    element on a hit where it fires -- ``external_reset: rising`` (default) on a rising
    edge, ``r_k > 0`` after ``r_{k-1} <= 0`` (``r_{-1} = 0``, so a reset high at the first
    hit fires there); ``external_reset: level`` on every hit with ``r_k != 0``.  A reset replaces ``x_k`` by ``x0``
    before the two equations above: from that hit on, the block outputs what a fresh
    integrator started at that hit would (backward Euler: ``y_k = x0 + K T u_k``).

    Forward Euler has no direct feedthrough from ``in`` (it breaks algebraic loops); the
    other methods have.  The width follows the input, else the vector parameters.
    ``sample_time`` (``T``) is the master step unless given.
    """

    type_name = "linear.discrete_integrator"
    kind = "discrete"
    inputs = (Port("in", None, doc="rate"),
              Port("reset", 1, optional=True, doc="reset trigger (undriven: no reset)"))
    output_ports = (Port("out", None, doc="integral, clipped to [lower, upper]"),)
    params = (Param("sample_time", None, unit="s", kind="time",
                    doc="sample period T (default: the master step)"),
              DiscreteBlock.params[1],
              Param("method", "forward_euler", kind="choice", choices=tuple(_OUTPUT_SHARE),
                    doc="integration rule: forward_euler K T/(z-1), backward_euler K T z/(z-1), "
                        "trapezoidal K T/2 (z+1)/(z-1)"),
              Param("gain", 1.0, kind="vector", doc="gain K (integrates K u)"),
              Param("x0", 0.0, kind="vector", doc="initial condition (and the value a reset restarts from)"),
              Param("lower", -np.inf, kind="vector", doc="lower limit of output and state"),
              Param("upper", np.inf, kind="vector", doc="upper limit of output and state"),
              Param("external_reset", "rising", kind="choice", choices=("rising", "level"),
                    doc="when the reset input fires: rising (r > 0 after r <= 0) or level (r != 0)"))
    states = (State("x", None, doc="the integrator state x_k"),
              State("previous_reset", 1, doc="the reset input at the previous hit"))

    _vectors = ("gain", "x0", "lower", "upper")

    def validate(self, p):
        _sample_time(self, p)
        common_length(self, p, self._vectors)
        if np.any(np.asarray(p.lower) > np.asarray(p.upper)):
            raise self.error(f"{self.type_name}: parameter 'lower' ({p.lower}) exceeds "
                             f"parameter 'upper' ({p.upper})")

    def feeds(self):
        reads = {"reset"} if self.p.method == "forward_euler" else {"in", "reset"}
        return {"out": reads}

    def configure_states(self):
        _period(self, self.p)
        self.state_widths = {"x": self.out_widths["out"], "previous_reset": 1}

    def prepare(self, p, batch):
        T, c = _period(self, p), _OUTPUT_SHARE[p.method]
        p.x0c = np.clip(row(p.x0), p.lower, p.upper)   # a reset restarts here too
        # K T split between the output and the next state, computed once for both engines
        p.kt_out, p.kt_next = c * T * row(p.gain), (1.0 - c) * T * row(p.gain)
        p.limited = bool(np.any(np.isfinite(p.lower)) or np.any(np.isfinite(p.upper)))

    def initial_state(self, p, batch):
        w = self.state_widths["x"]
        x0 = full_width(p.x0c, w)
        return np.hstack([x0, np.zeros((x0.shape[0], 1))])

    def _output(self, x, u, p):
        """``(y_k, x_k after a reset, r_k)``: the output (clipped where limited), the state
        the equations start from and the reset input."""
        w = self.state_widths["x"]
        r = np.asarray(u[1], dtype=float)
        fire = (r > 0) & (x[:, w:] <= 0) if p.external_reset == "rising" else r != 0
        xk = np.where(fire, p.x0c, x[:, :w])
        # forward Euler's output is the state alone (no 0 * u: an infinite input stays out)
        y = xk if p.method == "forward_euler" else xk + p.kt_out * u[0]
        return (np.clip(y, p.lower, p.upper) if p.limited else y), xk, r

    def outputs(self, t, x, u, p):
        return [self._output(x, u, p)[0]]

    def update(self, t, x, u, p):
        y, _xk, r = self._output(x, u, p)
        nxt = y if p.method == "backward_euler" else y + p.kt_next * u[0]
        nxt = np.clip(nxt, p.lower, p.upper) if p.limited else nxt
        rows = max(nxt.shape[0], r.shape[0])
        return np.hstack([np.broadcast_to(nxt, (rows, nxt.shape[1])), np.broadcast_to(r, (rows, 1))])

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`update`, operation for operation.

        ``P`` = x0 (clipped), ``c K T``, ``(1 - c) K T``, lower, upper (``width`` each)."""
        from simwire.native import NativeCode

        from ._native import CLIP, index, param_rows
        w = self.state_widths["x"]
        ui = f"u[0][{index(self.in_widths.get('in', w), w)}]"
        fire = "r > 0 && x[%d] <= 0" % w if p.external_reset == "rising" else "r != 0"
        clip = (lambda v: f"simwire_clip({v}, P[{3 * w} + i], P[{4 * w} + i])") if p.limited else (lambda v: v)
        head = (f"  const double r = u[1][0];\n  const int fire = {fire};\n"
                f"  for (int i = 0; i < {w}; ++i) {{\n"
                f"    const double xk = fire ? P[i] : x[i];\n"
                + ("    const double yu = xk;\n" if p.method == "forward_euler" else
                   f"    const double yu = xk + P[{w} + i] * {ui};\n")
                + f"    const double yv = {clip('yu')};\n")
        out = head + "    y[0][i] = yv;\n  }"
        nxt = "yv" if p.method == "backward_euler" else f"yv + P[{2 * w} + i] * {ui}"
        upd = head + f"    xn[i] = {clip(nxt)};\n  }}\n  xn[{w}] = r;"
        P = param_rows(p.x0c, p.kt_out, p.kt_next, p.lower, p.upper, width=w)
        return NativeCode(out, params=P, support=(CLIP,), update=upd)


# ----------------------------------------------------------------------------- derivative
class Derivative(_VectorParams, Block):
    """Filtered derivative ``s / (tau s + 1)``: the rate of change of the input.

    ``x' = (u - x)/tau``, ``y = (u - x)/tau``: ``x`` is the input low-pass filtered with
    time constant ``tau``, and ``y = x'``.  Simulink's Derivative block is unfiltered,
    ``du/dt ~ (u_k - u_{k-1})/h``: its result depends on the step and it has no state a
    solver can integrate, so a derivative inside a loop changes with ``h``.  The filter
    makes it an ordinary proper LTI block (``linear_model`` is exact: fusion and
    ``linearize`` see it), whose result converges with the solver's order.

    ``tau -> 0`` gives the exact derivative (the gain error at ``omega`` is ``1 -
    1/sqrt(1 + (omega tau)^2)``, the phase lag ``atan(omega tau)``) but a stiff pole at
    ``-1/tau``: the explicit solvers need ``h < 2.78 tau`` (rk4) or ``h < 2 tau`` (euler,
    heun), and noise is amplified up to ``1/tau``.  Choose ``tau`` a few times the step
    and well below the time scale of the signal.

    ``x0`` is the input value the filter starts from: ``x0 = u(0)`` starts the output at 0,
    the default 0 gives an initial kick ``u(0)/tau``.  Direct feedthrough.
    """

    type_name = "linear.derivative"
    kind = "continuous"
    inputs = (Port("in", None, doc="signal to differentiate"),)
    output_ports = (Port("out", None, doc="filtered derivative of the input"),)
    params = (Param("tau", unit="s", kind="vector", doc="filter time constant (> 0; required: it sets the bandwidth)"),
              Param("x0", 0.0, kind="vector", doc="initial filter state (the input value it starts from)"))
    states = (State("x", None, doc="the input low-pass filtered with tau"),)

    _vectors = ("tau", "x0")

    def validate(self, p):
        common_length(self, p, self._vectors)
        tau = np.asarray(p.tau, dtype=float)
        if not np.all(np.isfinite(tau) & (tau > 0)):
            raise self.error(f"{self.type_name}: parameter 'tau' must be positive and finite, got {p.tau}"
                             " (an unfiltered derivative is improper)")

    def configure_states(self):
        self.state_widths = {"x": self.out_widths["out"]}

    def initial_state(self, p, batch):
        return np.array(full_width(p.x0, self.state_widths["x"]))

    def outputs(self, t, x, u, p):
        return [(u[0] - x) / p.tau]

    def derivatives(self, t, x, u, p):
        return (u[0] - x) / p.tau

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives` (``P`` = tau, ``width`` of it)."""
        from simwire.native import NativeCode

        from ._native import index, param_rows
        w = self.state_widths["x"]
        rate = f"(u[0][{index(self.in_widths.get('in', w), w)}] - x[i]) / P[i]"
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = {rate};",
                          f"  for (int i = 0; i < {w}; ++i) dx[i] = {rate};",
                          param_rows(p.tau, width=w))

    def linear_model(self, p):
        """``A = C = -diag(1/tau)``, ``B = D = diag(1/tau)`` (batched tau: a leading axis)."""
        w = self.state_widths["x"]
        inv = 1.0 / full_width(p.tau, w)                      # (1 or B, w)
        diag = inv[:, None, :] * np.eye(w)                  # (1 or B, w, w)
        if "tau" not in p.batched:
            diag = diag[0]
        return -diag, diag.copy(), -diag, diag.copy()


# ----------------------------------------------------------------------------- transport delays
def _snap(ratio):
    """``ratio`` (delay / sample time) with a value within 1e-9 (relative) of a whole number
    made that number, so that a delay written as a multiple of the sample time (``0.3``
    with ``0.1``) reads exact samples; the C of the variable delay does the same."""
    whole = np.round(ratio)
    return np.where(np.abs(ratio - whole) <= 1e-9 * np.maximum(1.0, whole), whole, ratio)


def _lags(delay, sample_time):
    """``(m, f)``: ``delay / sample_time = m + f``, ``m`` whole, ``0 <= f < 1`` (rows)."""
    ratio = _snap(row(delay)[:, :1] / float(sample_time))
    m = np.floor(ratio)
    return m, ratio - m


class _DelayBuffer(DiscreteBlock):
    """Shared state of the transport delays: the inputs of the last ``N`` sample hits.

    ``buffer`` row ``j`` (``width`` values at ``j * width``) is the input ``N - j`` hits
    ago (row ``N - 1``: the previous hit); ``count`` the hits stored, capped at ``N``.
    Each hit shifts the rows by one and appends the input: ``O(N)``, as the engines copy
    a block's whole next discrete state anyway.  Any ``N`` runs natively: the native
    engine computes a large next discrete state in heap scratch
    (:data:`simwire.native.HEAP_SCRATCH`), not on the C stack.
    """

    kind = "discrete"
    states = (State("buffer", None, doc="inputs of the last N hits, oldest first"),
              State("count", 1, doc="hits stored so far (capped at N)"))
    #: the parameter giving the longest delay (which sizes the buffer)
    longest = "delay"

    def check_period(self, p, T) -> None:
        """Refuse delays that do not fit the sample time ``T`` (raise ``self.error``)."""

    def configure(self, in_widths):
        w = in_widths.get("in")
        n = common_length(self, self.p, ("initial",))
        return {"out": w if w is not None else (n if n > 1 else None)}

    def default_width(self, output):
        return common_length(self, self.p, ("initial",))

    def check_widths(self, in_widths):
        return super().check_widths(in_widths) + _length_problems(self, in_widths, ("initial",))

    def configure_states(self):
        # N: enough samples for the longest delay of any batch member
        T = _period(self, self.p)
        self.check_period(self.p, T)
        self.samples = int(_lags(getattr(self.p, self.longest), T)[0].max()) + 1
        self.state_widths = {"buffer": self.samples * self.out_widths["out"], "count": 1}

    def initial_state(self, p, batch):
        start = full_width(p.initial, self.out_widths["out"])
        return np.hstack([np.tile(start, (1, self.samples)), np.zeros((start.shape[0], 1))])

    def _rows(self, x, extra, rows):
        """The buffer as ``(rows, N + extra, width)``; ``extra`` = the current input appended."""
        N, w = self.samples, self.out_widths["out"]
        buf = x[:, :N * w].reshape(x.shape[0], N, w)
        if extra is not None:
            buf = np.concatenate([np.broadcast_to(buf, (rows, N, w)),
                                  np.broadcast_to(extra, (rows, w))[:, None, :]], axis=1)
        return np.broadcast_to(buf, (rows,) + buf.shape[1:])

    def _interpolate(self, buf, m, f, count, p):
        """``s(m) + f (s(m + 1) - s(m))`` of the samples ``s(j)`` ``j`` hits back (row
        ``N - j``), or ``initial`` where the older one is not stored yet."""
        rows, _, w = buf.shape
        idx = np.broadcast_to(m.astype(int)[:, :, None], (rows, 1, w))
        N = self.samples
        a = np.take_along_axis(buf, N - idx, axis=1)[:, 0]
        b = np.take_along_axis(buf, N - 1 - idx, axis=1)[:, 0]
        ready = count >= m + (f > 0)
        return np.where(ready, a + f * (b - a), row(p.initial))

    def update(self, t, x, u, p):
        N, w = self.samples, self.out_widths["out"]
        newest = np.broadcast_to(np.asarray(u[0], dtype=float), (max(x.shape[0], np.shape(u[0])[0]), w))
        rows = newest.shape[0]
        return np.hstack([np.broadcast_to(x[:, w:N * w], (rows, (N - 1) * w)), newest,
                          np.broadcast_to(np.minimum(x[:, N * w:] + 1.0, N), (rows, 1))])

    def _native_update(self):
        """C of :meth:`update`."""
        from ._native import index
        N, w = self.samples, self.out_widths["out"]
        nw = N * w
        return (f"  for (int j = 0; j < {nw - w}; ++j) xn[j] = x[j + {w}];\n"
                f"  for (int i = 0; i < {w}; ++i) xn[{nw - w} + i] = u[0][{index(self.in_widths.get('in', w), w)}];\n"
                f"  xn[{nw}] = x[{nw}] + 1.0 < {N}.0 ? x[{nw}] + 1.0 : {N}.0;")


_DELAY_DOC = """\
    On each sample hit ``t_k`` the block outputs the input ``delay`` earlier, from a
    buffer of the inputs at its previous hits: with ``delay = (m + f) T`` (``m`` whole,
    ``0 <= f < 1``, ``T = sample_time``), ``y_k = u_{k-m} + f (u_{k-m-1} - u_{k-m})``,
    linear interpolation between the two stored samples around ``t_k - delay``.  A delay
    that is a whole multiple of ``T`` gives the exact samples ``u(t_k - delay)``;
    otherwise the interpolation error is at most ``T^2/8 max|u''|``.  Until ``t_k -
    delay`` reaches the first hit the output is ``initial`` (Simulink's initial output).
"""

_STAGES_DOC = """\
    Between hits -- the solver stages within a master step included -- the output is
    held, as every discrete block's is: a loop integrated through the delay sees it as a
    zero-order hold of ``u(t_k - delay)``, so its solution is first-order accurate in
    ``T`` whatever the solver (Simulink's continuous Transport Delay reads the buffer at
    ``t + h/2 - delay`` in the stages; the engines do not evaluate a discrete block at
    stages).
"""


class TransportDelay(_DelayBuffer):
    __doc__ = ("""Transport delay ``y(t) = u(t - delay)``, sampled every ``sample_time``.

""" + _DELAY_DOC + """
    ``sample_time`` is the master step unless given.  The buffer holds
    ``N = floor(max delay / T) + 1`` samples per element (the largest
    batch member's), a discrete state sized when the diagram is compiled and shifted by
    one sample on every hit.  A delay must be at least one sample time, so the output
    never reads the current input: the block has no direct feedthrough and breaks
    algebraic loops (dead-time loops).  ``delay`` may vary across a batch.

""" + _STAGES_DOC)

    type_name = "linear.transport_delay"
    inputs = (Port("in", None, doc="signal to delay"),)
    output_ports = (Port("out", None, doc="the input delay seconds earlier"),)
    params = (Param("delay", unit="s", doc="time delay (at least sample_time)"),
              Param("sample_time", None, unit="s", kind="time", doc=_SAMPLE_TIME_DOC),
              DiscreteBlock.params[1],
              Param("initial", 0.0, kind="vector", doc="output until t0 + delay"))
    feedthrough = False

    def validate(self, p):
        T = _sample_time(self, p)
        d = float(np.min(p.delay))
        if not np.isfinite(d) or d < 0:
            raise self.error(f"{self.type_name}: parameter 'delay' must be a non-negative finite time, got {d:g}")
        if T is not None:  # else: once the master step is known (configure_states)
            self.check_period(p, T)

    def check_period(self, p, T):
        d = float(np.min(p.delay))
        if _lags(p.delay, T)[0].min() < 1:
            raise self.error(f"{self.type_name}: parameter 'delay' ({d:g} s) must be at least one "
                             f"sample_time ({T:g} s): the block never reads its current input; "
                             f"use a smaller sample_time (or linear.variable_transport_delay)")

    def prepare(self, p, batch):
        p.lag_m, p.lag_f = _lags(p.delay, _period(self, p))

    def outputs(self, t, x, u, p):
        rows = max(x.shape[0], p.lag_m.shape[0])
        return [self._interpolate(self._rows(x, None, rows), p.lag_m, p.lag_f,
                                  x[:, self.samples * self.out_widths["out"]:], p)]

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`update`: ``P`` = m, f, initial (``width``)."""
        from simwire.native import NativeCode

        from ._native import param_rows
        N, w = self.samples, self.out_widths["out"]
        nw = N * w
        out = ("  const int m = (int)P[0];\n  const double f = P[1];\n"
               f"  const int ready = x[{nw}] >= P[0] + (f > 0);\n"
               f"  const double *a = x + ({N} - m) * {w}, *b = x + ({N - 1} - m) * {w};\n"
               f"  for (int i = 0; i < {w}; ++i) y[0][i] = ready ? a[i] + f * (b[i] - a[i]) : P[2 + i];")
        P = param_rows(param_rows(p.lag_m, p.lag_f), param_rows(p.initial, width=w))
        return NativeCode(out, params=P, update=self._native_update())


class VariableTransportDelay(_DelayBuffer):
    __doc__ = ("""Variable transport delay: the delay is a second input, clipped to [0, max_delay].

    ``delay`` (the input, one value for every element) is read at each sample hit;
    then as :class:`TransportDelay`:

""" + _DELAY_DOC + """
    A delay below one sample interpolates between the current input and the previous
    hit's (0 passes the input through), so the block has direct feedthrough from both
    inputs: in a loop with no other state between its output and its input, use
    :class:`TransportDelay` (or a unit delay) to break the algebraic loop.  The buffer
    holds ``floor(max_delay / T) + 1`` samples.  A NaN delay gives a NaN output.

""" + _STAGES_DOC)

    type_name = "linear.variable_transport_delay"
    inputs = (Port("in", None, doc="signal to delay"),
              Port("delay", 1, unit="s", doc="time delay (clipped to [0, max_delay])"))
    output_ports = (Port("out", None, doc="the input delay seconds earlier"),)
    params = (Param("max_delay", unit="s", doc="longest delay (sizes the buffer)"),
              Param("sample_time", None, unit="s", kind="time", doc=_SAMPLE_TIME_DOC),
              DiscreteBlock.params[1],
              Param("initial", 0.0, kind="vector", doc="output until the delayed time reaches t0"))
    longest = "max_delay"
    feedthrough = True

    def validate(self, p):
        _sample_time(self, p)
        d = float(np.min(p.max_delay))
        if not np.isfinite(d) or d < 0:
            raise self.error(f"{self.type_name}: parameter 'max_delay' must be a non-negative finite time, "
                             f"got {d:g}")

    def _lag(self, d, p):
        """``(m, f, bad)`` of the delay input: clipped, divided by T, snapped (NaN: bad)."""
        ratio = _snap(np.clip(d, 0.0, p.max_delay) / p.period)
        bad = np.isnan(ratio)
        ratio = np.where(bad, 0.0, ratio)
        m = np.floor(ratio)
        return m, ratio - m, bad

    def outputs(self, t, x, u, p):
        d = np.asarray(u[1], dtype=float)
        m, f, bad = self._lag(d, p)
        rows = max(x.shape[0], m.shape[0], np.shape(u[0])[0])
        buf = self._rows(x, np.asarray(u[0], dtype=float), rows)
        m, f = (np.broadcast_to(v, (rows, 1)) for v in (m, f))
        y = self._interpolate(buf, m, f, x[:, self.samples * self.out_widths["out"]:], p)
        return [np.where(bad, np.nan, y)]

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`update`: ``P`` = max_delay, T, initial (``width``)."""
        from simwire.native import NativeCode

        from ._native import CLIP, index, param_rows
        N, w = self.samples, self.out_widths["out"]
        nw, now = N * w, f"u[0][{index(self.in_widths.get('in', w), w)}]"   # the current input
        out = ("  double ratio = simwire_clip(u[1][0], 0.0, P[0]) / P[1];\n"
               "  const double whole = nearbyint(ratio);  /* np.round: half to even */\n"
               "  if (fabs(ratio - whole) <= 1e-9 * (whole > 1.0 ? whole : 1.0)) ratio = whole;\n"
               "  const int bad = ratio != ratio;\n"
               "  if (bad) ratio = 0.0;\n"
               "  const double mf = floor(ratio), f = ratio - mf;\n"
               "  const int m = (int)mf;\n"
               f"  const int ready = x[{nw}] >= mf + (f > 0);\n"
               f"  for (int i = 0; i < {w}; ++i) {{\n"
               f"    const double a = m == 0 ? {now} : x[({N} - m) * {w} + i];\n"
               f"    const double b = x[({N - 1} - m) * {w} + i];\n"
               "    y[0][i] = bad ? NAN : (ready ? a + f * (b - a) : P[2 + i]);\n  }")
        P = param_rows(param_rows(p.max_delay, p.period), param_rows(p.initial, width=w))
        return NativeCode(out, params=P, support=(CLIP,), update=self._native_update())
