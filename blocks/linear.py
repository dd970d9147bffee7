"""Linear blocks: transfer functions, state space, delays, holds and the integrator.

State layouts (the master and the linear-fusion optimizer rely on them):

- ``linear.tf`` / ``linear.tf_discrete``: state ``x`` of ``deg(den)`` elements, the
  realization python-control's ``tf2ss(..., method="scipy")`` returns (controller
  canonical form: ``A[0, :] = -den[1:]/den[0]``, ones on the subdiagonal, ``B = e1``).
  :meth:`linear_model` returns exactly these matrices.
- ``linear.ss`` / ``linear.ss_discrete``: the user's state, in the user's order.
- ``linear.unit_delay`` / ``linear.memory``: state = the held value (``width``).
- ``linear.zoh``: no state.
- ``linear.integrator``: state = the (unclipped) integral (``width``).
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, DiscreteBlock, Param, Port, State
from simwire.errors import DiagramError

from ._lti import (any_nonzero, batch_of, batched, matvec, per_member, realize_tf, tf_order,
                   tf_problem)


def _width(value) -> int:
    """Length of a vector parameter, batched ``(B, n)`` or not."""
    return int(np.shape(np.atleast_1d(value))[-1])


def _state_batch(x, u):
    """Broadcast the input to the state's batch (update must return ``(B, nx)``)."""
    return np.broadcast_to(u, np.broadcast_shapes(np.shape(x), np.shape(u))).copy()


# ----------------------------------------------------------------------------- LTI base
class _StateSpaceRun:
    """Run-time of a realized LTI block: ``p.lti = (A, B, C, D)`` set by ``prepare``."""

    def outputs(self, t, x, u, p):
        _, _, C, D = p.lti
        direct = matvec(D, u[0])
        # a static gain (no state) is run like a static block: the master passes x=None
        return [direct if x is None else matvec(C, x) + direct]

    def derivatives(self, t, x, u, p):
        A, B, _, _ = p.lti
        return matvec(A, x) + matvec(B, u[0])

    # a discrete LTI block's next state has the same formula as a continuous derivative
    update = derivatives

    def _native_lti(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives` (:meth:`update` for a discrete
        block): ``y = C x + D u``, ``x' = A x + B u`` (``x+`` for a discrete one), the two
        products summed separately and then added, as :func:`matvec` and ``+`` do."""
        from simwire.native import NativeCode, matvec_c

        from ._native import param_rows
        A, B, C, D = (np.asarray(M, dtype=float) for M in p.lti)
        n, m, q = A.shape[-1], B.shape[-1], C.shape[-2]
        flat = [M.reshape(M.shape[0] if M.ndim == 3 else 1, -1) for M in (A, B, C, D)]  # param_rows broadcasts
        a0, b0 = 0, n * n
        c0, d0 = b0 + n * m, b0 + n * m + q * n
        vin = lambda j: f"u[0][{j}]"  # noqa: E731
        if n:
            out = "\n".join([matvec_c("y[0]", c0, q, n, lambda j: f"x[{j}]", matrix=C),
                              matvec_c("y[0]", d0, q, m, vin, add=True, matrix=D)])
            nxt = "xn" if self.kind == "discrete" else "dx"  # the next state has the derivative's formula
            der = "\n".join([matvec_c(nxt, a0, n, n, lambda j: f"x[{j}]", matrix=A),
                             matvec_c(nxt, b0, n, m, vin, add=True, matrix=B)])
        else:  # a static gain: the direct term alone
            out, der = matvec_c("y[0]", d0, q, m, vin, matrix=D), ""
        if self.kind == "discrete":
            return NativeCode(out, params=param_rows(*flat), update=der)
        return NativeCode(out, der, param_rows(*flat))

    def is_linear(self, p):
        """Whether :meth:`linear_model` describes the block exactly (always, for LTI)."""
        return True

    def feeds(self):
        """Feedthrough only where the direct term ``D`` is nonzero (instance-dependent)."""
        direct = any_nonzero(self.linear_model(self.p)[3])
        return {o: (set(self.input_names()) if direct else set()) for o in self.output_names()}


class _TransferFunction(_StateSpaceRun):
    """Shared code of the continuous and the discrete SISO transfer function."""

    var = "s"
    inputs = (Port("in", 1, doc="input"),)
    output_ports = (Port("out", 1, doc="output"),)
    tf_params = (Param("num", kind="vector", doc="numerator coefficients, highest power first"),
                 Param("den", kind="vector", doc="denominator coefficients, highest power first"))
    states = (State("x", None, doc="realization state (python-control tf2ss, scipy method)"),)

    def validate(self, p):
        problem = tf_problem(p.num, p.den, self.var)
        if problem:
            raise self.error(f"{self.type_name}: {problem}")

    def configure_states(self):
        den = np.asarray(self.p.den, dtype=float)
        self.state_widths = {"x": tf_order(den[0] if "den" in batched(self.p) else den)}

    def _dt(self, p):
        return None

    def _realize(self, p):
        problem = tf_problem(p.num, p.den, self.var)
        if problem:
            raise self.error(f"{self.type_name}: {problem}")
        return realize_tf(p.num, p.den, self._dt(p))

    def linear_model(self, p):
        """``(A, B, C, D)`` of the realization used (batched: leading batch axis)."""
        return per_member(self, p, self._realize, names={"num", "den"})

    def prepare(self, p, batch):
        p.lti = self.linear_model(p)


class TransferFunction(_TransferFunction, Block):
    """Continuous SISO transfer function num(s)/den(s) (proper; realized by python-control).

    Coefficients are highest power first, as in python-control (``num: [1]``,
    ``den: [1, 2, 1]`` is ``1/(s+1)^2``).  The initial state is zero.  The block has
    direct feedthrough only if ``deg(num) == deg(den)`` (nonzero ``D``).
    """

    type_name = "linear.tf"
    kind = "continuous"
    params = _TransferFunction.tf_params
    native = _TransferFunction._native_lti


class TransferFunctionDiscrete(_TransferFunction, DiscreteBlock):
    """Discrete SISO transfer function num(z)/den(z) with a sample time.

    Coefficients in powers of ``z``, highest first (python-control with ``dt``).
    ``y_k = C x_k + D u_k``, ``x_{k+1} = A x_k + B u_k`` on each sample hit; zero initial
    state.  Feedthrough only if ``deg(num) == deg(den)``.
    """

    type_name = "linear.tf_discrete"
    kind = "discrete"
    var = "z"
    params = DiscreteBlock.params + _TransferFunction.tf_params
    native = _TransferFunction._native_lti

    def _dt(self, p):
        return float(p.sample_time) if p.sample_time is not None else True


# ----------------------------------------------------------------------------- state space
class _StateSpace(_StateSpaceRun):
    """Shared code of the continuous and discrete state-space blocks."""

    inputs = (Port("in", None, doc="input u (width = columns of B)"),)
    output_ports = (Port("out", None, doc="output y (width = rows of C)"),)
    ss_params = (Param("A", kind="matrix", doc="state matrix (n x n)"),
                 Param("B", kind="matrix", doc="input matrix (n x m); a column is [[b1], [b2]]"),
                 Param("C", kind="matrix", doc="output matrix (p x n)"),
                 Param("D", None, kind="matrix", doc="direct matrix (p x m), default zeros"),
                 Param("x0", None, kind="vector", doc="initial state (n), default zeros"))
    states = (State("x", None, doc="the state, in the order of A"),)

    def _shapes(self, p):
        """``(n, m, q)``: states, inputs, outputs (from the last two axes, batched or not)."""
        return np.shape(p.A)[-1], np.shape(p.B)[-1], np.shape(p.C)[-2]

    def validate(self, p):
        problems = []
        A, B, C = (np.shape(m) for m in (p.A, p.B, p.C))
        n = A[0]
        if A[0] != A[1]:
            problems.append(f"A must be square, got shape {A[0]}x{A[1]}")
        if B[0] != n:
            problems.append(f"B must have {n} rows (one per state, like A), got shape {B[0]}x{B[1]}"
                            + ("; write a column as [[b1], [b2], ...]" if B[0] == 1 else ""))
        if C[1] != n:
            problems.append(f"C must have {n} columns (one per state, like A), got shape {C[0]}x{C[1]}")
        if p.D is not None and np.shape(p.D) != (C[0], B[1]):
            problems.append(f"D must be {C[0]}x{B[1]} (rows of C x columns of B), "
                            f"got shape {np.shape(p.D)[0]}x{np.shape(p.D)[1]}")
        if p.x0 is not None and _width(p.x0) != n:
            problems.append(f"x0 must have {n} elements (one per state), got {_width(p.x0)}")
        if problems:
            raise DiagramError([f"{self.type_name}: {m}" for m in problems])

    def configure(self, in_widths):
        return {"out": self._shapes(self.p)[2]}

    def check_widths(self, in_widths):
        messages = []
        m = self._shapes(self.p)[1]
        w = in_widths.get("in")
        if w is not None and w != m:
            messages.append(("in", f"width mismatch: input 'in' expects width {m} (columns of B), "
                                   f"but is driven by a signal of width {w}"))
        return messages

    def configure_states(self):
        self.state_widths = {"x": self._shapes(self.p)[0]}

    def initial_state(self, p, batch):
        n = self._shapes(p)[0]
        return np.zeros((1, n)) if p.x0 is None else np.atleast_2d(np.asarray(p.x0, dtype=float))

    def _matrices(self, p):
        n, m, q = self._shapes(p)
        D = p.D if p.D is not None else np.zeros((q, m))
        return tuple(np.asarray(M, dtype=float) for M in (p.A, p.B, p.C, D))

    def prepare(self, p, batch):
        p.lti = self._matrices(p)

    def linear_model(self, p):
        """``(A, B, C, D)``; if any is batched all four get the leading batch axis."""
        mats = self._matrices(p)
        if not batched(p) & {"A", "B", "C", "D"}:
            return mats
        nb = batch_of(p, {"A", "B", "C", "D"})
        return tuple(M if M.ndim == 3 else np.broadcast_to(M, (nb,) + M.shape).copy() for M in mats)


class StateSpace(_StateSpace, Block):
    """Continuous state space x' = A x + B u, y = C x + D u.

    Input width is the number of columns of ``B``, output width the rows of ``C``.
    ``D`` defaults to zeros (then the block has no direct feedthrough), ``x0`` to zeros.
    """

    type_name = "linear.ss"
    kind = "continuous"
    params = _StateSpace.ss_params
    native = _StateSpace._native_lti


class StateSpaceDiscrete(_StateSpace, DiscreteBlock):
    """Discrete state space x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k].

    Updated on sample hits; widths and defaults as :class:`StateSpace`.
    """

    type_name = "linear.ss_discrete"
    kind = "discrete"
    params = DiscreteBlock.params + _StateSpace.ss_params
    native = _StateSpace._native_lti


# ----------------------------------------------------------------------------- holds, delays
_MASTER_STEP = Param("sample_time", None, unit="s", kind="time",
                     doc="sample period (default: every master step)")


class ZeroOrderHold(DiscreteBlock):
    """Zero-order hold: samples its input on each hit and holds it until the next.

    Stateless with direct feedthrough: the output at a hit is the input at that hit;
    the master holds it in between.
    """

    type_name = "linear.zoh"
    kind = "discrete"
    inputs = (Port("in", None, doc="signal to sample"),)
    output_ports = (Port("out", None, doc="sampled and held signal"),)
    feedthrough = True

    def outputs(self, t, x, u, p):
        return [np.asarray(u[0], dtype=float)]

    def update(self, t, x, u, p):
        return x

    def native(self, p, batch):
        """C of :meth:`outputs`: the input copied on each hit (the loop holds it between)."""
        from simwire.native import NativeCode

        from ._native import index
        w = self.out_widths["out"]
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = u[0][{index(self.in_widths['in'], w)}];")

    def linear_model(self, p):
        """No state, ``D = I`` (as a discrete system sampled at ``sample_time``)."""
        w = self.out_widths.get("out", 1)
        return np.zeros((0, 0)), np.zeros((0, w)), np.zeros((w, 0)), np.eye(w)

    def is_linear(self, p):
        return True


class UnitDelay(DiscreteBlock):
    """Unit delay z^-1: outputs the input of the previous sample hit.

    ``y_k = x_k``, ``x_{k+1} = u_k``, ``x_0 = initial``.  No direct feedthrough, so it
    breaks algebraic loops.  The width follows the input; where that is unknown (inside
    a loop) it is the length of ``initial``.  A scalar ``initial`` applies to every
    element.
    """

    type_name = "linear.unit_delay"
    kind = "discrete"
    inputs = (Port("in", None, doc="signal to delay"),)
    output_ports = (Port("out", None, doc="the input one sample earlier"),)
    params = (_MASTER_STEP, DiscreteBlock.params[1],
              Param("initial", 0.0, kind="vector", doc="output before the first update"))
    states = (State("x", None, doc="the held (previous) input"),)
    feedthrough = False

    def configure(self, in_widths):
        w = in_widths.get("in")
        n = _width(self.p.initial)
        return {"out": w if w is not None else (n if n > 1 else None)}

    def default_width(self, output):
        return _width(self.p.initial)

    def check_widths(self, in_widths):
        messages = super().check_widths(in_widths)
        w, n = in_widths.get("in"), _width(self.p.initial)
        if w is not None and n not in (1, w):
            messages.append(("in", f"'initial' has {n} elements but the input has width {w}"))
        return messages

    def configure_states(self):
        self.state_widths = {"x": self.out_widths["out"]}

    def initial_state(self, p, batch):
        x0 = np.atleast_2d(np.asarray(p.initial, dtype=float))
        return np.broadcast_to(x0, (x0.shape[0], self.state_widths["x"])).copy()

    def outputs(self, t, x, u, p):
        return [x]

    def update(self, t, x, u, p):
        return _state_batch(x, u[0])

    def native(self, p, batch):
        """C of :meth:`outputs` (the held value) and :meth:`update` (the input taken)."""
        from simwire.native import NativeCode

        from ._native import index
        w = self.state_widths["x"]
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = x[i];",
                          update=f"  for (int i = 0; i < {w}; ++i) xn[i] = u[0][{index(self.in_widths['in'], w)}];")

    def linear_model(self, p):
        """Discrete ``A = 0, B = C = I, D = 0`` (``initial`` is the initial state)."""
        w = self.state_widths["x"]
        return np.zeros((w, w)), np.eye(w), np.eye(w), np.zeros((w, w))

    def is_linear(self, p):
        return True


class Memory(UnitDelay):
    """Memory: outputs the input of the previous master step (Simulink's Memory block).

    A unit delay that always runs at the master step (``sample_time`` is fixed to None);
    no direct feedthrough, so it breaks algebraic loops.
    """

    type_name = "linear.memory"
    params = (Param("initial", 0.0, kind="vector", doc="output before the first step"),)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # the master reads these like any discrete block's
        self.p.sample_time, self.p.offset = None, 0


# ----------------------------------------------------------------------------- integrator
class Integrator(Block):
    """Integrator 1/s with optional output limits (a saturating integrator).

    The output is ``clip(x, lower, upper)``; the derivative is held at zero while the
    state is at or beyond a limit and the input pushes further out, so the integrator
    does not wind up and leaves a limit as soon as the input reverses.  No direct
    feedthrough.  The width follows the input, or the length of ``x0``.  An ``x0``
    outside the limits starts at the nearest limit.
    """

    type_name = "linear.integrator"
    kind = "continuous"
    inputs = (Port("in", None, doc="rate"),)
    output_ports = (Port("out", None, doc="integral, clipped to [lower, upper]"),)
    params = (Param("x0", 0.0, kind="vector", doc="initial value"),
              Param("lower", -np.inf, kind="vector", doc="lower output limit"),
              Param("upper", np.inf, kind="vector", doc="upper output limit"))
    states = (State("x", None, doc="the integral"),)
    feedthrough = False

    def validate(self, p):
        lengths = {name: _width(getattr(p, name)) for name in ("x0", "lower", "upper")}
        if len(set(lengths.values()) - {1}) > 1:
            detail = ", ".join(f"{k} has {v}" for k, v in lengths.items())
            raise self.error(f"{self.type_name}: x0, lower and upper must each have 1 element or "
                             f"the same number ({detail})")
        if np.any(np.asarray(p.lower) > np.asarray(p.upper)):
            raise self.error(f"{self.type_name}: lower limit {p.lower} exceeds upper limit {p.upper}")

    def configure(self, in_widths):
        w = in_widths.get("in")
        n = _width(self.p.x0)
        return {"out": w if w is not None else (n if n > 1 else None)}

    def default_width(self, output):
        return _width(self.p.x0)

    def check_widths(self, in_widths):
        messages = super().check_widths(in_widths)
        w = in_widths.get("in")
        for name in ("x0", "lower", "upper"):
            n = _width(getattr(self.p, name))
            if w is not None and n not in (1, w):
                messages.append(("in", f"'{name}' has {n} elements but the input has width {w}"))
        return messages

    def configure_states(self):
        self.state_widths = {"x": self.out_widths["out"]}

    def initial_state(self, p, batch):
        x0 = np.clip(np.atleast_2d(np.asarray(p.x0, dtype=float)), p.lower, p.upper)
        return np.broadcast_to(x0, (x0.shape[0], self.state_widths["x"])).copy()

    def outputs(self, t, x, u, p):
        return [np.clip(x, p.lower, p.upper)]

    def derivatives(self, t, x, u, p):
        rate = np.asarray(u[0], dtype=float)
        held = ((x >= p.upper) & (rate > 0)) | ((x <= p.lower) & (rate < 0))
        return np.where(held, 0.0, rate + np.zeros_like(x))

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives` (``simwire_clip``: numpy's clip)."""
        from simwire.native import NativeCode

        from ._native import CLIP, index, param_rows
        w = self.state_widths["x"]
        out = f"  for (int i = 0; i < {w}; ++i) y[0][i] = simwire_clip(x[i], P[i], P[{w} + i]);"
        der = (f"  for (int i = 0; i < {w}; ++i) {{\n    const double r = u[0][{index(self.in_widths['in'], w)}];\n"
               f"    const int held = (x[i] >= P[{w} + i] && r > 0) || (x[i] <= P[i] && r < 0);\n"
               "    dx[i] = held ? 0.0 : r + 0.0;\n  }")
        return NativeCode(out, der, param_rows(p.lower, p.upper, width=w), (CLIP,))

    def linear_model(self, p):
        """The unlimited integrator: ``A = 0, B = C = I, D = 0``."""
        w = self.state_widths["x"]
        return np.zeros((w, w)), np.eye(w), np.eye(w), np.zeros((w, w))

    def is_linear(self, p):
        """True without finite limits (then :meth:`linear_model` is exact)."""
        return bool(np.all(np.isneginf(p.lower)) and np.all(np.isposinf(p.upper)))
