"""Math: static, direct-feedthrough operations on signals.

Gain, sum, product, mux/demux, selector, the saturation and dead-zone nonlinearities
and the unit conversion.  Inputs arrive with shape ``(batch or 1, width)``; a signal whose
array is narrower than its port (a width-1 array on a wide port) is broadcast first where
the operation depends on element positions.
"""

from __future__ import annotations

import numpy as np

from simwire.block import Block, Param, Port
from simwire.expr import evaluate, to_float
from simwire.units import conversion

from ._batch import batch_size, common_length, full_width, member_shape


def _whole(block, raw, what):
    """``raw`` (number or expression) as an int, or a DiagramError naming ``what``."""
    value = float(to_float(evaluate(raw, block.ctx.names)))
    if value != int(value):
        raise block.error(f"{what} must be whole numbers, got {raw!r}")
    return int(value)


def _wiring(D):
    """State-space form of a static block that only routes signals: ``y = D u``."""
    return np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D


class NumberedInputs(Block):
    """Base of blocks with inputs in1 .. inN, N told by a parameter."""

    def n_inputs(self) -> int:
        raise NotImplementedError

    def input_names(self):
        return [f"in{i + 1}" for i in range(self.n_inputs())]

    def port(self, name, direction):
        if direction == "in" and name in self.input_names():
            return Port(name, None, doc=f"input {name[2:]}")
        return super().port(name, direction)


class Gain(Block):
    """Gain: out = k * in (elementwise), or out = K @ in for a matrix k.

    Parameters
    ----------
    k : float, list of float or list of lists
        A scalar or a vector multiplies elementwise (a vector of length n needs an input
        of width n or 1, and gives width n).  A matrix of shape (m, n) needs an input of
        width n and gives ``out = K u`` of width m.
    """

    type_name = "math.gain"
    inputs = (Port("in", None, doc="input u"),)
    output_ports = (Port("out", None, doc="k u"),)
    params = (Param("k", 1.0, kind="array", doc="scalar, vector (elementwise) or matrix (K u)"),)

    def _shape(self, p):
        # the compiler stacks batched 0-d values to (B,), so (B,) is a batched scalar
        return member_shape(p, "k")

    def validate(self, p):
        if len(self._shape(p)) > 2:
            raise self.error(f"k must be a scalar, a vector or a matrix, got shape {self._shape(p)}")

    def configure(self, in_widths):
        w, shape = in_widths.get("in"), self._shape(self.p)
        if len(shape) == 2:
            return {"out": shape[0]}
        n = int(np.prod(shape))
        if n == 1:
            return {"out": w}
        return {"out": n if w in (None, 1, n) else w}

    def check_widths(self, in_widths):
        w, shape = in_widths.get("in"), self._shape(self.p)
        if len(shape) == 2 and w != shape[1]:
            return [("in", f"width mismatch: k is a {shape[0]}x{shape[1]} matrix, so input 'in' "
                           f"must be {shape[1]} wide, but it is {w} wide")]
        n = int(np.prod(shape))
        if len(shape) < 2 and n != 1 and w not in (1, n):
            return [("in", f"width mismatch: k has {n} elements, so input 'in' must be {n} "
                           f"(or 1) wide, but it is {w} wide")]
        return []

    def prepare(self, p, batch):
        if "k" in p.batched and np.ndim(p.k) == 1:
            p.k = np.asarray(p.k)[:, None]            # batched scalar: (B,) -> (B, 1)
        self.validate(p)
        messages = self.check_widths(self.in_widths)
        if messages:
            raise self.error(messages[0][1], port="in")
        self._matrix = len(self._shape(p)) == 2

    def linear_model(self, p):
        """``(A, B, C, D)`` of the static gain (no states): ``D = K`` or ``diag(k)``."""
        w_in, w_out = self.in_widths["in"], self.out_widths["out"]
        k = np.asarray(p.k, dtype=float)
        if k.ndim == 2 and self._matrix:
            D = k
        else:
            diag = np.broadcast_to(k.reshape(-1), (w_out,))
            D = np.diag(diag) if w_in == w_out else diag[:, None] * np.ones((w_out, w_in))
        return np.zeros((0, 0)), np.zeros((0, w_in)), np.zeros((w_out, 0)), D

    def outputs(self, t, x, u, p):
        if self._matrix:
            return (np.einsum("...ij,...j->...i", p.k, full_width(u[0], self.in_widths["in"])),)
        return (p.k * u[0],)

    def native(self, p, batch):
        """C of :meth:`outputs`: ``k u`` elementwise, or ``K u`` summed over ``j`` in order."""
        from simwire.native import NativeCode, matvec_c

        from ._native import index, param_rows
        w_in, w = self.in_widths["in"], self.out_widths["out"]
        k = np.asarray(p.k, dtype=float)
        P = param_rows(k.reshape(k.shape[0] if "k" in p.batched else 1, -1))
        if self._matrix:
            return NativeCode(matvec_c("y[0]", 0, w, w_in, lambda j: f"u[0][{j}]"), "", P)
        n = int(np.prod(self._shape(p)))
        body = f"  for (int i = 0; i < {w}; ++i) y[0][i] = P[{index(n, w)}] * u[0][{index(w_in, w)}];"
        return NativeCode(body, "", P)


class Sum(NumberedInputs):
    """Sum with Simulink-style signs: signs "+-" gives out = in1 - in2.

    With a single sign the block sums the elements of its one input, as Simulink's Sum
    block does: ``signs: "+"`` gives ``out = sum(in)`` (width 1).

    Parameters
    ----------
    signs : str
        One ``+`` or ``-`` per input, in order; ``|`` characters (Simulink's spacers) are
        ignored.  Inputs of width 1 broadcast against wider ones.
    """

    type_name = "math.sum"
    output_ports = (Port("out", None, doc="signed sum"),)
    params = (Param("signs", "++", kind="string", doc="one + or - per input, e.g. '+-'"),)

    def _signs(self):
        return [1.0 if c == "+" else -1.0 for c in self.p.signs if c in "+-"]

    def n_inputs(self):
        return len(self._signs())

    def validate(self, p):
        bad = sorted(set(p.signs) - set("+-| "))
        if bad or not self._signs():
            raise self.error(f"signs must be a string of + and - (one per input), got {p.signs!r}")

    def configure(self, in_widths):
        return {"out": 1} if self.n_inputs() == 1 else super().configure(in_widths)

    def linear_model(self, p):
        """``(A, B, C, D)`` of the signed sum (no states); width-1 inputs broadcast."""
        w = self.out_widths["out"]
        names, signs = self.input_names(), self._signs()
        if len(signs) == 1:
            D = signs[0] * np.ones((1, self.in_widths[names[0]]))
        else:
            D = np.hstack([s * (np.eye(w) if self.in_widths[n] == w else np.ones((w, 1)))
                           for s, n in zip(signs, names)])
        return np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D

    def outputs(self, t, x, u, p):
        signs = self._signs()
        if len(signs) == 1:
            return (signs[0] * np.sum(u[0], axis=1, keepdims=True),)
        y = signs[0] * u[0]
        for s, ui in zip(signs[1:], u[1:]):
            y = y + ui if s > 0 else y - ui
        return (y,)

    def native(self, p, batch):
        """C of :meth:`outputs`.  One input: its elements summed in order, which is numpy's
        order up to 7 elements (wider, numpy sums in blocks: equal to rounding)."""
        from simwire.native import NativeCode

        from ._native import fold_c, index
        signs, names, w = self._signs(), self.input_names(), self.out_widths["out"]
        if len(signs) == 1:
            return NativeCode(f"{fold_c('+', self.in_widths[names[0]])}  y[0][0] = {signs[0]!r} * acc;")
        terms = "".join(f" {'+' if s > 0 else '-'} u[{k}][{index(self.in_widths[n], w)}]"
                        for k, (s, n) in enumerate(zip(signs[1:], names[1:]), 1))
        first = f"{signs[0]!r} * u[0][{index(self.in_widths[names[0]], w)}]"
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = {first}{terms};")


class Product(NumberedInputs):
    """Elementwise product and quotient: ops "*/" gives out = in1 / in2.

    With a single operator the block works on the elements of its one input, as
    Simulink's Product block does: ``"*"`` gives their product and ``"/"`` the inverse
    of their product (width 1).

    Parameters
    ----------
    ops : str
        One ``*`` (multiply) or ``/`` (divide) per input, in order; a leading ``/``
        divides 1 by that input.  Inputs of width 1 broadcast against wider ones.
    """

    type_name = "math.product"
    output_ports = (Port("out", None, doc="product"),)
    params = (Param("ops", "**", kind="string", doc="one * or / per input, e.g. '*/'"),)

    def n_inputs(self):
        return sum(c in "*/" for c in self.p.ops)

    def validate(self, p):
        bad = sorted(set(p.ops) - set("*/ "))
        if bad or not self.n_inputs():
            raise self.error(f"ops must be a string of * and / (one per input), got {p.ops!r}")

    def configure(self, in_widths):
        return {"out": 1} if self.n_inputs() == 1 else super().configure(in_widths)

    def outputs(self, t, x, u, p):
        ops = [c for c in p.ops if c in "*/"]
        if len(ops) == 1:
            y = np.prod(full_width(u[0], self.in_widths["in1"]), axis=1, keepdims=True)
            return (y if ops[0] == "*" else 1.0 / y,)
        y = u[0] if ops[0] == "*" else 1.0 / u[0]
        for op, ui in zip(ops[1:], u[1:]):
            y = y * ui if op == "*" else y / ui
        return (y,)

    def native(self, p, batch):
        """C of :meth:`outputs` (one input: its elements multiplied in order, as numpy)."""
        from simwire.native import NativeCode

        from ._native import fold_c, index
        ops, names, w = [c for c in p.ops if c in "*/"], self.input_names(), self.out_widths["out"]
        if len(ops) == 1:
            return NativeCode(f"{fold_c('*', self.in_widths[names[0]])}  "
                              f"y[0][0] = {'acc' if ops[0] == '*' else '1.0 / acc'};")
        ui = [f"u[{k}][{index(self.in_widths[n], w)}]" for k, n in enumerate(names)]
        expr = ui[0] if ops[0] == "*" else f"1.0 / {ui[0]}"
        for op, term in zip(ops[1:], ui[1:]):
            expr = f"({expr}) {op} {term}"
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = {expr};")


class Mux(NumberedInputs):
    """Concatenate in1 .. inN (any widths) into one vector signal.

    Parameters
    ----------
    n : int
        Number of inputs; the output width is the sum of their widths.
    """

    type_name = "math.mux"
    output_ports = (Port("out", None, doc="in1, in2, ... one after another"),)
    params = (Param("n", 2, kind="int", doc="number of inputs"),)

    def n_inputs(self):
        return self.p.n

    def validate(self, p):
        if p.n < 1:
            raise self.error(f"n must be at least 1, got {p.n}")

    def configure(self, in_widths):
        widths = [in_widths.get(name) for name in self.input_names()]
        return {"out": None if None in widths else sum(widths)}

    def check_widths(self, in_widths):
        return []                                    # every input may have any width

    def outputs(self, t, x, u, p):
        b = batch_size(u)
        parts = [np.broadcast_to(ui, (b, self.in_widths[name]))
                 for name, ui in zip(self.input_names(), u)]
        return (np.concatenate(parts, axis=1),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the inputs copied one after another (width 1 broadcast)."""
        from simwire.native import NativeCode

        from ._native import parts_c
        widths = [self.in_widths[name] for name in self.input_names()]
        return NativeCode(parts_c(widths, lambda k, col: f"y[0][{col} + i] = u[{k}][i]"))

    def linear_model(self, p):
        """``(A, B, C, D)`` with ``D = I``: a pure wiring of the stacked inputs (for fusion)."""
        return _wiring(np.eye(self.out_widths["out"]))


class Demux(Block):
    """Split a vector signal into out1 .. outK.

    Parameters
    ----------
    widths : list of int, optional
        Width of each output, in order; they must add up to the input width.
    n : int, optional
        Number of outputs of equal width (the input width must be a multiple of n).
        Give ``widths`` or ``n``, not both; without either, n = 2.
    """

    type_name = "math.demux"
    inputs = (Port("in", None, doc="vector to split"),)
    params = (Param("widths", None, kind="any", doc="width of each output"),
              Param("n", None, kind="int", doc="number of equal outputs (default 2)"))

    def validate(self, p):
        if p.widths is not None and p.n is not None:
            raise self.error("give either widths or n, not both")
        if p.widths is not None:
            items = p.widths if isinstance(p.widths, (list, tuple)) else [p.widths]
            self._widths = [_whole(self, w, "widths") for w in items]
            if not self._widths or min(self._widths) < 1:
                raise self.error(f"widths must be positive whole numbers, got {p.widths!r}")
        elif (p.n if p.n is not None else 2) < 1:
            raise self.error(f"n must be at least 1, got {p.n}")

    def _n(self):
        if self.p.widths is not None:
            return len(self._widths)
        return self.p.n if self.p.n is not None else 2

    def output_names(self):
        return [f"out{i + 1}" for i in range(self._n())]

    def port(self, name, direction):
        if direction == "out" and name in self.output_names():
            return Port(name, None, doc=f"part {name[3:]} of the input")
        return super().port(name, direction)

    def configure(self, in_widths):
        names, w = self.output_names(), in_widths.get("in")
        if self.p.widths is not None:
            return dict(zip(names, self._widths))
        each = w // len(names) if w is not None and w % len(names) == 0 else None
        return {name: each for name in names}

    def check_widths(self, in_widths):
        w = in_widths.get("in")
        if self.p.widths is not None and w != sum(self._widths):
            return [("in", f"width mismatch: widths {self._widths} add up to {sum(self._widths)}, "
                           f"but input 'in' is {w} wide")]
        if self.p.widths is None and w % self._n():
            return [("in", f"width mismatch: input 'in' is {w} wide, which does not split into "
                           f"{self._n()} equal parts")]
        return []

    def prepare(self, p, batch):
        widths = [self.out_widths[name] for name in self.output_names()]
        self._edges = np.cumsum(widths)[:-1]

    def outputs(self, t, x, u, p):
        return np.split(full_width(u[0], self.in_widths["in"]), self._edges, axis=1)

    def native(self, p, batch):
        """C of :meth:`outputs`: consecutive parts of the input copied out."""
        from simwire.native import NativeCode

        from ._native import parts_c
        widths = [self.out_widths[name] for name in self.output_names()]
        return NativeCode(parts_c(widths, lambda k, col: f"y[{k}][i] = u[0][{col} + i]"))

    def linear_model(self, p):
        """``(A, B, C, D)`` with ``D = I`` from the input to the stacked outputs (for fusion)."""
        return _wiring(np.eye(self.in_widths["in"]))


class Selector(Block):
    """Pick elements of a vector signal: out = in[indices].

    Parameters
    ----------
    indices : int or list of int
        0-based element indices as in numpy (``-1`` is the last element); repeats and any
        order are allowed.  The output width is the number of indices.
    """

    type_name = "math.selector"
    inputs = (Port("in", None, doc="vector to pick from"),)
    output_ports = (Port("out", None, doc="the selected elements"),)
    params = (Param("indices", kind="any", doc="0-based element indices (numpy style)"),)

    def validate(self, p):
        items = p.indices if isinstance(p.indices, (list, tuple)) else [p.indices]
        self._indices = [_whole(self, i, "indices") for i in items]
        if not self._indices:
            raise self.error("indices must name at least one element")

    def configure(self, in_widths):
        return {"out": len(self._indices)}

    def check_widths(self, in_widths):
        w = in_widths.get("in")
        bad = [i for i in self._indices if not -w <= i < w]
        if bad:
            return [("in", f"indices {bad} are out of range for input 'in' of width {w} "
                           f"(0-based: 0 to {w - 1}, or -{w} to -1 from the end)")]
        return []

    def outputs(self, t, x, u, p):
        return (full_width(u[0], self.in_widths["in"])[:, self._indices],)

    def native(self, p, batch):
        """C of :meth:`outputs`: the picked elements copied (negative indices from the end)."""
        from simwire.native import NativeCode
        w = self.in_widths["in"]
        return NativeCode("\n".join(f"  y[0][{k}] = u[0][{i % w}];" for k, i in enumerate(self._indices)))

    def linear_model(self, p):
        """``(A, B, C, D)`` with ``D`` the selected rows of ``I`` (for fusion)."""
        return _wiring(np.eye(self.in_widths["in"])[self._indices])


class Elementwise(Block):
    """Base of one-input nonlinearities whose vector parameters apply per element: the
    ``vector_params`` are scalars or one value per element of the input, checked against
    its width at compile time and again with a batch's values."""

    inputs = (Port("in", None, doc="input u"),)
    vector_params: tuple = ()

    def check_widths(self, in_widths):
        w = in_widths.get("in")
        n = common_length(self, self.p, self.vector_params)
        if n not in (1, w):
            return [("in", f"width mismatch: {', '.join(self.vector_params)} have {n} "
                           f"elements, but input 'in' is {w} wide")]
        return []

    def prepare(self, p, batch):
        # batch values arrive after widths were checked: check them again
        self.validate(p)
        messages = self.check_widths(self.in_widths)
        if messages:
            raise self.error(messages[0][1], port="in")


class Saturation(Elementwise):
    """Limit a signal to [lower, upper]: out = clip(in, lower, upper).

    Parameters
    ----------
    lower, upper : float or list of float
        Limits (scalars, or one per element); ``lower <= upper``.  Defaults leave that
        side unlimited.
    """

    type_name = "math.saturation"
    output_ports = (Port("out", None, doc="limited signal"),)
    params = (Param("lower", -np.inf, kind="vector", doc="lower limit"),
              Param("upper", np.inf, kind="vector", doc="upper limit"))
    vector_params = ("lower", "upper")

    def validate(self, p):
        common_length(self, p, self.vector_params)
        if np.any(np.asarray(p.lower) > np.asarray(p.upper)):
            raise self.error(f"lower limit {p.lower} is above upper limit {p.upper}")

    def outputs(self, t, x, u, p):
        return (np.clip(u[0], p.lower, p.upper),)

    def native(self, p, batch):
        """C of :meth:`outputs` (``simwire_clip``: numpy's clip for one value)."""
        from simwire.native import NativeCode

        from ._native import CLIP, index, param_rows
        w = self.out_widths["out"]
        body = (f"  for (int i = 0; i < {w}; ++i) y[0][i] = simwire_clip(u[0][{index(self.in_widths['in'], w)}], "
                f"P[i], P[{w} + i]);")
        return NativeCode(body, "", param_rows(p.lower, p.upper, width=w), (CLIP,))


class DeadZone(Elementwise):
    """Dead zone: zero inside [start, end], shifted by the nearer edge outside.

    ``out = in - end`` for ``in > end``, ``in - start`` for ``in < start``, else 0.

    Parameters
    ----------
    start, end : float or list of float
        Lower and upper edge of the dead zone (scalars, or one per element);
        ``start <= end``.
    """

    type_name = "math.deadzone"
    output_ports = (Port("out", None, doc="signal outside the dead zone"),)
    params = (Param("start", -0.5, kind="vector", doc="lower edge"),
              Param("end", 0.5, kind="vector", doc="upper edge"))
    vector_params = ("start", "end")

    def validate(self, p):
        common_length(self, p, self.vector_params)
        if np.any(np.asarray(p.start) > np.asarray(p.end)):
            raise self.error(f"start {p.start} is above end {p.end}")

    def outputs(self, t, x, u, p):
        v = u[0]
        return (np.where(v > p.end, v - p.end, np.where(v < p.start, v - p.start, 0.0)),)

    def native(self, p, batch):
        """C of :meth:`outputs`, the same comparisons in the same order."""
        from simwire.native import NativeCode

        from ._native import index, param_rows
        w = self.out_widths["out"]
        body = (f"  for (int i = 0; i < {w}; ++i) {{\n    const double v = u[0][{index(self.in_widths['in'], w)}];\n"
                f"    y[0][i] = v > P[{w} + i] ? v - P[{w} + i] : (v < P[i] ? v - P[i] : 0.0);\n  }}")
        return NativeCode(body, "", param_rows(p.start, p.end, width=w))


class UnitConvert(Block):
    """Unit conversion from unit 'from' to unit 'to': out = scale * in + offset.

    The one place a diagram changes a signal's unit: connecting ports of one dimension
    but different units (``rad/s`` to ``rpm``) is a compile error that points here.  The
    input port is in ``from`` and the output in ``to`` (per instance, so the compiler's
    unit check sees them); ``scale`` and ``offset`` come from simwire's unit registry
    (:func:`simwire.units.conversion`), an offset only for temperatures (``degC`` to ``K``).

    Parameters
    ----------
    from, to : str
        Units of one dimension, e.g. ``rad/s`` and ``rpm``.
    """

    type_name = "math.unit_convert"
    inputs = (Port("in", None, doc="input in unit 'from'"),)
    output_ports = (Port("out", None, doc="the input in unit 'to'"),)
    params = (Param("from", kind="string", doc="unit of the input, e.g. rad/s"),
              Param("to", kind="string", doc="unit of the output, e.g. rpm"))

    @staticmethod
    def conversion(p):
        """The :class:`simwire.units.Conversion` from ``p.from`` to ``p.to``."""
        return conversion(f"{getattr(p, 'from')}->{p.to}")  # 'from' is a keyword: no p.from

    def validate(self, p):
        self.conversion(p)

    def port(self, name, direction):
        port = super().port(name, direction)
        if port is not None:
            # the instance's units, not the class's: the compiler checks these
            unit = getattr(self.p, "from") if direction == "in" else self.p.to
            return Port(port.name, port.width, unit=unit, doc=port.doc)
        return port

    def prepare(self, p, batch):
        p.convert = self.conversion(p)

    def is_linear(self, p):
        return self.conversion(p).offset == 0.0

    def linear_model(self, p):
        """``(A, B, C, D)`` of ``out = scale * in`` (linear without an offset only)."""
        w = self.out_widths["out"]  # the input's width (the default configure)
        D = self.conversion(p).scale * np.eye(w)
        return np.zeros((0, 0)), np.zeros((0, w)), np.zeros((w, 0)), D

    def outputs(self, t, x, u, p):
        return (p.convert(u[0]),)

    def native(self, p, batch):
        """C of :meth:`outputs`: ``scale * u``, then ``+ offset`` where there is one."""
        from simwire.native import NativeCode

        from ._native import index, param_rows
        w, scale, offset = self.out_widths["out"], p.convert.scale, p.convert.offset
        term = f"P[0] * u[0][{index(self.in_widths['in'], w)}]" + (" + P[1]" if offset else "")
        return NativeCode(f"  for (int i = 0; i < {w}; ++i) y[0][i] = {term};", "",
                          param_rows(scale, offset))
