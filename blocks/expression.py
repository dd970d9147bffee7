"""Expression blocks: Simulink's Fcn block and a user-written ODE, without Python code.

``math.expr`` computes outputs as expressions of named inputs, parameters and ``t``;
``continuous.expr`` adds named states whose derivatives are expressions too::

    f:   {type: math.expr, inputs: [x, v], params: {k: 2.0},
          outputs: {y: "k*sin(x) + v**2", z: "[x, -v]"}}
    osc: {type: continuous.expr, inputs: [u], params: {k: 4.0, c: 0.4},
          states: {x: 1.0, v: 0.0}, derivatives: {x: v, v: "-k*x - c*v + u"},
          outputs: {y: x}}

The text is parsed once by :func:`simwire.expr.parse_signal` (the diagram's safe
expression language: a whitelist of syntax, no ``eval``) into a tree that is compiled
here twice: to numpy closures (the Python master) and to C (the native engine), one
operation of the one for each of the other, so that the engines agree to rounding
(libm and numpy may differ by an ulp in ``sin`` and the like).

Signals are vectors: widths come from the inputs, parameters and initial states; an
operation on a vector and a width-1 value broadcasts, ``[a, b]`` concatenates, ``x[i]``
and ``x[a:b]`` pick elements.  Comparisons, ``and``/``or``/``not`` and ``where(c, a, b)``
(``a if c else b``) are elementwise too, a truth being 1.0 or 0.0: a switching law such as
``where(x > 0, -1, 1)`` is a Simulink Switch inside the expression.  Parameters
(``params:``) are block parameters like any other: ``--set f.k=3`` and batch sweeps of
``f.k`` work, each member with its own value.
"""

from __future__ import annotations

import keyword
import math
import re

import numpy as np

from simwire.block import Block, Param, Port, State
from simwire.errors import DiagramError, ExpressionError
from simwire.expr import CONSTANTS, SIGNAL_FUNCTIONS, SignalNode, parse_signal

from ._batch import member_shape, row

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

# ----------------------------------------------------------------------------- numpy


def _deg(a):
    return a * math.pi / 180.0          # as simwire.expr's deg(): the same rounding


def _rad2deg(a):
    return a * 180.0 / math.pi


_NP_UNARY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
             "atan": np.arctan, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp,
             "log": np.log, "log10": np.log10, "sqrt": np.sqrt, "abs": np.abs, "sign": np.sign,
             "floor": np.floor, "ceil": np.ceil, "deg": _deg, "rad2deg": _rad2deg}
_NP_BINARY = {"add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.divide,
              "pow": np.power, "atan2": np.arctan2, "hypot": np.hypot, "min": np.minimum,
              "max": np.maximum}
_REDUCE = {"sum": "add", "min": "min", "max": "max"}
#: comparisons: elementwise booleans, given as 1.0 / 0.0
_NP_COMPARE = {"lt": np.less, "le": np.less_equal, "gt": np.greater, "ge": np.greater_equal,
               "eq": np.equal, "ne": np.not_equal}


def _true(a):
    """Where a value counts as true: nonzero (NaN included), as C's ``a != 0.0``."""
    return np.not_equal(a, 0.0)

# ----------------------------------------------------------------------------- C
_PI = float.hex(math.pi)
_C_UNARY = {"sin": "sin({})", "cos": "cos({})", "tan": "tan({})", "asin": "asin({})",
            "acos": "acos({})", "atan": "atan({})", "sinh": "sinh({})", "cosh": "cosh({})",
            "tanh": "tanh({})", "exp": "exp({})", "log": "log({})", "log10": "log10({})",
            "sqrt": "sqrt({})", "abs": "fabs({})", "sign": "simwire_sign({})", "floor": "floor({})",
            "ceil": "ceil({})", "deg": f"(({{}}) * {_PI}) / 180.0", "rad2deg": f"(({{}}) * 180.0) / {_PI}"}
_C_BINARY = {"add": "({}) + ({})", "sub": "({}) - ({})", "mul": "({}) * ({})", "div": "({}) / ({})",
             "pow": "pow({}, {})", "atan2": "atan2({}, {})", "hypot": "hypot({}, {})",
             "min": "simwire_min({}, {})", "max": "simwire_max({}, {})"}
#: comparisons and logic as numpy's: a boolean as 1.0 / 0.0 (IEEE: NaN compares false but
#: for !=; an operand is true when nonzero, NaN included)
_C_LOGIC = {"lt": "((({}) < ({})) ? 1.0 : 0.0)", "le": "((({}) <= ({})) ? 1.0 : 0.0)",
            "gt": "((({}) > ({})) ? 1.0 : 0.0)", "ge": "((({}) >= ({})) ? 1.0 : 0.0)",
            "eq": "((({}) == ({})) ? 1.0 : 0.0)", "ne": "((({}) != ({})) ? 1.0 : 0.0)",
            "and": "((({}) != 0.0 && ({}) != 0.0) ? 1.0 : 0.0)",
            "or": "((({}) != 0.0 || ({}) != 0.0) ? 1.0 : 0.0)",
            "not": "((({}) == 0.0) ? 1.0 : 0.0)"}
#: where(c, a, b): both a and b are already computed (as numpy's), one is picked
_C_WHERE = "((({}) != 0.0) ? ({}) : ({}))"
#: numpy's sign, minimum and maximum for one value: NaN propagates (fmin/fmax would drop it)
_C_SUPPORT = ("static inline double simwire_sign(double v) { return v > 0 ? 1.0 : (v < 0 ? -1.0 : v); }\n"
              "static inline double simwire_min(double a, double b) { return a != a ? a : (b != b ? b : (a < b ? a : b)); }\n"
              "static inline double simwire_max(double a, double b) { return a != a ? a : (b != b ? b : (a > b ? a : b)); }\n")
_RESERVED = set(CONSTANTS) | set(SIGNAL_FUNCTIONS) | {"t"}


class _WidthError(Exception):
    """Internal: an operation whose operands' widths do not fit."""

    def __init__(self, node, message):
        super().__init__(message)
        self.node, self.message = node, message


def _selected(node, width) -> list:
    """The element indices an ``index`` or ``slice`` node picks from a ``width``-wide value."""
    if node.op == "index":
        if not -width <= node.value < width:
            raise _WidthError(node, f"index {node.value} is out of range for a value of width {width} "
                                    f"(0 to {width - 1}, or -{width} to -1 from the end)")
        return [node.value % width]
    picked = list(range(width))[slice(*node.value)]
    if not picked:
        raise _WidthError(node, f"the slice picks no element of a value of width {width}")
    return picked


def width_of(node: SignalNode, widths: dict):
    """Width of ``node``'s value given the names' widths; None while one is unknown.

    Raises
    ------
    _WidthError
        For operands of different widths (neither 1) and indices out of range.
    """
    op = node.op
    if op == "num":
        return 1
    if op == "name":
        return widths.get(node.value)
    args = [width_of(a, widths) for a in node.args]
    if None in args:
        return None
    if op in ("index", "slice"):
        return len(_selected(node, args[0]))
    if op == "list":
        return sum(args)
    if op == "call" and len(args) == 1 and node.value in _REDUCE:
        return 1
    wide = set(args) - {1}
    if len(wide) > 1:
        raise _WidthError(node, f"values of widths {' and '.join(map(str, args))} cannot be combined "
                                f"elementwise (in '{node.text}'); each must be 1 or the same n")
    return wide.pop() if wide else 1


def numpy_function(node: SignalNode, widths: dict):
    """``f(env) -> ndarray (1 or batch, width)`` computing ``node``; ``env`` maps each name
    to its value ``(1 or batch, its width)``.  Widths must be known (:func:`width_of`)."""
    op = node.op
    if op == "num":
        value = np.full((1, 1), node.value)
        return lambda env: value
    if op == "name":
        name = node.value
        return lambda env: env[name]
    args = [numpy_function(a, widths) for a in node.args]
    if op == "neg":
        (a,) = args
        return lambda env: np.negative(a(env))
    if op in _NP_COMPARE:
        (a, b), compare = args, _NP_COMPARE[op]
        return lambda env: compare(a(env), b(env)).astype(float)
    if op in ("and", "or"):
        (a, b), logical = args, (np.logical_and if op == "and" else np.logical_or)
        return lambda env: logical(_true(a(env)), _true(b(env))).astype(float)
    if op == "not":
        (a,) = args
        return lambda env: np.equal(a(env), 0.0).astype(float)
    if op == "call" and node.value == "where":
        c, a, b = args        # both branches computed, as the C: the selected one counts
        return lambda env: np.where(_true(c(env)), a(env), b(env))
    if op in ("index", "slice"):
        (a,), picked = args, _selected(node, width_of(node.args[0], widths))
        cols = slice(picked[0], picked[0] + 1) if len(picked) == 1 else picked
        return lambda env: a(env)[:, cols]
    if op == "list":
        sizes = [width_of(n, widths) for n in node.args]

        def concat(env):
            parts = [f(env) for f in args]
            rows = max(v.shape[0] for v in parts)
            return np.concatenate([np.broadcast_to(v, (rows, w)) for v, w in zip(parts, sizes)], axis=1)
        return concat
    fname = node.value if op == "call" else op
    if op == "call" and len(args) == 1 and fname in _REDUCE:
        (a,), ufunc = args, _NP_BINARY[_REDUCE[fname]]

        def fold(env):        # in index order, as the C folds
            v = a(env)
            acc = v[:, 0:1]
            for j in range(1, v.shape[1]):
                acc = ufunc(acc, v[:, j:j + 1])
            return acc
        return fold
    if len(args) == 1:
        (a,), func = args, _NP_UNARY[fname]
        return lambda env: func(a(env))
    ufunc = _NP_BINARY[fname]
    first, rest = args[0], args[1:]

    def elementwise(env):     # min(a, b, c) = min(min(a, b), c), as the C
        acc = first(env)
        for f in rest:
            acc = ufunc(acc, f(env))
        return acc
    return elementwise


class _C:
    """C statements computing tree nodes into local arrays ``e0``, ``e1``, ...; a node's
    value is an accessor ``element(index C text) -> C text``."""

    def __init__(self, slots, widths):
        self.slots, self.widths, self.lines, self.count = slots, widths, [], 0

    def temp(self, width, fill):
        name = f"e{self.count}"
        self.count += 1
        self.lines.append(f"  double {name}[{width}];")
        self.lines.append(f"  for (int i = 0; i < {width}; ++i) {name}[i] = {fill};")
        return lambda idx: f"{name}[{idx}]"

    def value(self, node):
        op = node.op
        w = width_of(node, self.widths)
        if op == "num":
            text = "HUGE_VAL" if math.isinf(node.value) else float.hex(node.value)
            return lambda idx: text
        if op == "name":
            return self.slots[node.value]
        parts = [self.value(a) for a in node.args]
        sizes = [width_of(a, self.widths) for a in node.args]
        # element i of each operand in a w-wide loop (a width-1 operand broadcasts)
        at = [p("i" if s == w else "0") for p, s in zip(parts, sizes)]
        if op == "neg":
            return self.temp(w, f"-({at[0]})")
        if op in _C_LOGIC:
            return self.temp(w, _C_LOGIC[op].format(*at))
        if op == "call" and node.value == "where":
            return self.temp(w, _C_WHERE.format(*at))
        if op in ("index", "slice"):
            picked = _selected(node, sizes[0])
            step = picked[1] - picked[0] if len(picked) > 1 else 1
            base = parts[0]
            return lambda idx: base(f"{picked[0]} + {step} * ({idx})")
        if op == "list":
            name = f"e{self.count}"
            self.count += 1
            self.lines.append(f"  double {name}[{w}];")
            col = 0
            for p, s in zip(parts, sizes):
                self.lines.append(f"  for (int i = 0; i < {s}; ++i) {name}[{col} + i] = {p('i')};")
                col += s
            return lambda idx: f"{name}[{idx}]"
        fname = node.value if op == "call" else op
        if op == "call" and len(parts) == 1 and fname in _REDUCE:
            name, combine = f"e{self.count}", _C_BINARY[_REDUCE[fname]]
            self.count += 1
            self.lines.append(f"  double {name}[1];\n  {name}[0] = {parts[0]('0')};")
            self.lines.append(f"  for (int j = 1; j < {sizes[0]}; ++j) {name}[0] = "
                              f"{combine.format(f'{name}[0]', parts[0]('j'))};")
            return lambda idx: f"{name}[{idx}]"
        if len(parts) == 1:
            return self.temp(w, _C_UNARY[fname].format(at[0]))
        combine = _C_BINARY[fname]
        acc = self.temp(w, combine.format(at[0], at[1]))
        for a in at[2:]:
            acc = self.temp(w, combine.format(acc("i"), a))
        return acc


def _c_body(targets, slots, widths) -> str:
    """C of ``targets``: ``[(node, write(i) -> C lvalue of element i, width), ...]``."""
    gen = _C(slots, widths)
    for node, write, width in targets:
        element = gen.value(node)
        source_w = width_of(node, widths)
        gen.lines.append(f"  for (int i = 0; i < {width}; ++i) {write('i')} = "
                         f"{element('i' if source_w == width else '0')};")
    return "{\n" + "\n".join(gen.lines) + "\n}"


# ----------------------------------------------------------------------------- blocks
class _Expression(Block):
    """Base of the expression blocks: named inputs, user parameters, parsed expressions."""

    def __init__(self, name, values=None, *, ctx=None, where=None, lines=None):
        values = dict(values or {})
        user = values.get("params")
        declared = {q.name for q in type(self).params}
        self._user = ()  # the names of the user parameters, see user_params
        if isinstance(user, dict):
            # each user parameter is a block parameter of this instance: converted, located
            # and batchable as any other; '--set f.k=3' arrives as a key 'k' of the block
            names = [str(k) for k in user if isinstance(k, str) and _IDENT.match(k) and k not in declared]
            self.params = type(self).params + tuple(
                Param(k, kind="vector", doc="user parameter of the expressions") for k in names)
            for k in names:
                values.setdefault(k, user[k])
            self._user = tuple(names)
        states = values.get("states")
        if isinstance(states, dict) and "states" in declared:
            self.states = tuple(State(str(k), None) for k in states)
        super().__init__(name, values, ctx=ctx, where=where, lines=lines)

    # ------------------------------------------------------------------ parsing
    def user_params(self) -> tuple:
        """The names of the parameters given under ``params:`` (block parameters of this
        instance), in their order."""
        return self._user

    @staticmethod
    def _user_keys(p) -> list:
        """The names given under ``params:`` (each checked as a name, see _check_names)."""
        return [str(k) for k in (p.params or {})]

    def _names(self, what, value) -> list:
        """A list of names (``inputs:``) checked as identifiers."""
        items = [value] if isinstance(value, str) else value
        if items is None:
            items = []
        if not isinstance(items, (list, tuple)):
            raise self.error(f"{what} must be a list of names such as [x, v], got {value!r}")
        return [str(i) for i in items]

    def _mapping(self, what, value, default_port=None) -> dict:
        if default_port and (isinstance(value, (str, int, float)) and not isinstance(value, bool)):
            return {default_port: value}
        if not isinstance(value, dict) or not value:
            raise self.error(f"{what} must be a mapping of name: expression (e.g. {{y: \"k*x\"}}), "
                             f"got {value!r}")
        return {str(k): v for k, v in value.items()}

    def _check_names(self, groups):
        """Every name a valid identifier, not reserved, and in one group only."""
        seen = {}
        for group, names in groups:
            for n in names:
                if not _IDENT.match(n) or keyword.iskeyword(n):
                    raise self.error(f"{group} name {n!r} must be a letter or _ followed by letters, "
                                     f"digits, _")
                if n in _RESERVED:
                    raise self.error(f"{group} name '{n}' is reserved (t, pi, e, inf and the functions "
                                     f"{', '.join(sorted(SIGNAL_FUNCTIONS))})")
                if n in seen:
                    raise self.error(f"name '{n}' is both {seen[n]} and {group}")
                seen[n] = group

    def _parse(self, what, source, names):
        try:
            return parse_signal(source, names)
        except ExpressionError as exc:
            raise self.error(f"{what}: {exc.problems[0].message}") from None

    def validate(self, p):
        user = p.params
        if user is not None and not isinstance(user, dict):
            raise self.error(f"params must be a mapping of name: value (e.g. {{k: 2.0}}), got {user!r}")
        declared = {q.name for q in type(self).params}
        bad = [k for k in (user or {}) if not isinstance(k, str) or k in declared]
        if bad:
            raise self.error(f"parameter name {bad[0]!r} is not allowed (reserved: {', '.join(sorted(declared))})")
        self._inputs = self._names("inputs", p.inputs)
        self.parse(p)

    # ------------------------------------------------------------------ ports
    def input_names(self):
        return list(getattr(self, "_inputs", ()))

    def output_names(self):
        return list(getattr(self, "_outputs", {}))

    def port(self, name, direction):
        if direction == "in" and name in self.input_names():
            return Port(name, None, doc=f"input {name}")
        if direction == "out" and name in self.output_names():
            return Port(name, None, doc=self._outputs[name].text)
        return super().port(name, direction)

    def feeds(self):
        """An output depends at the same instant on the inputs its expression names."""
        ins = set(self.input_names())
        return {o: node.names() & ins for o, node in self._outputs.items()}

    # ------------------------------------------------------------------ widths
    def name_widths(self, in_widths, p=None) -> dict:
        p = p or self.p
        widths = {"t": 1, **{n: in_widths.get(n) for n in self.input_names()}}
        widths.update((n, int(np.prod(member_shape(p, n)))) for n in self.user_params())
        return widths

    def _widths_or_error(self, widths, items):
        """``{key: width}`` of ``items`` ``{key: (what, node)}``, or a DiagramError."""
        out = {}
        for key, (what, node) in items.items():
            try:
                out[key] = width_of(node, widths)
            except _WidthError as exc:
                raise self.error(f"{what}: '{node.text}' at column {exc.node.column}: {exc.message}") from None
        return out

    def configure(self, in_widths):
        widths = self.name_widths(in_widths)
        out = {}
        for o, node in self._outputs.items():
            try:
                out[o] = width_of(node, widths)
            except _WidthError:
                out[o] = None       # check_widths says why
        return out

    def check_widths(self, in_widths):
        try:
            self._all_widths(self.name_widths(in_widths))
        except DiagramError as exc:
            return [(None, exc.problems[0].message)]
        return []

    def _all_widths(self, widths):
        return self._widths_or_error(widths, {o: (f"output {o}", n) for o, n in self._outputs.items()})

    def prepare(self, p, batch):
        # batch values arrive after the widths were fixed: they must keep them
        widths = self.name_widths(self.in_widths, p)
        got = self._all_widths(widths)
        for o, w in got.items():
            if o in self.out_widths and w != self.out_widths[o]:
                raise self.error(f"output {o}: '{self._outputs[o].text}' is {w} wide with the batch's "
                                 f"parameter values, but {self.out_widths[o]} wide with the diagram's", port=o)
        self._widths = widths
        self._out_fns = [self._exported(numpy_function(n, widths), n) for n in self._outputs.values()]

    @staticmethod
    def _exported(f, node):
        # a bare name or number is a stored array: hand out a copy, never it
        return (lambda env: np.array(f(env))) if node.op in ("name", "num") else f

    # ------------------------------------------------------------------ run time
    def _env(self, t, x, u, p):
        env = {"t": np.full((1, 1), float(t))}
        for name, ui in zip(self.input_names(), u):
            ui = np.asarray(ui, dtype=float)
            env[name] = np.broadcast_to(ui, (ui.shape[0], self._widths[name]))
        for name in self.user_params():
            env[name] = row(getattr(p, name))
        return env

    def outputs(self, t, x, u, p):
        env = self._env(t, x, u, p)
        return tuple(f(env) for f in self._out_fns)

    # ------------------------------------------------------------------ C
    def _slots(self):
        """C accessors of every name: inputs ``u[k]``, parameters in ``P``, ``t``."""
        slots = {"t": lambda idx: "t"}
        for k, name in enumerate(self.input_names()):
            slots[name] = (lambda k: lambda idx: f"u[{k}][{idx}]")(k)
        col = 0
        for name in self.user_params():
            slots[name] = (lambda c: lambda idx: f"P[{c} + {idx}]")(col)
            col += self._widths[name]
        return slots

    def _param_rows(self, p):
        from ._native import param_rows
        return param_rows(*(getattr(p, n) for n in self.user_params()))

    def _output_targets(self):
        return [(node, (lambda j: lambda i: f"y[{j}][{i}]")(j), self.out_widths[o])
                for j, (o, node) in enumerate(self._outputs.items())]


class Expression(_Expression):
    """Fcn block: outputs as expressions of named inputs, parameters and time ``t``.

    ``{type: math.expr, inputs: [x, v], params: {k: 2.0}, outputs: {y: "k*sin(x) + v**2"}}``

    The expressions use the diagram's safe expression language (never ``eval``): numbers,
    names, ``+ - * / **``, parentheses, ``[a, b]`` (concatenation), ``x[i]`` and ``x[a:b]``
    (0-based, negative from the end), ``pi``, ``e``, ``inf`` and the functions sin, cos,
    tan, asin, acos, atan, atan2, sinh, cosh, tanh, exp, log, log10, sqrt, abs, sign,
    floor, ceil, hypot, pow, min, max, sum, deg, rad2deg, where.  Arithmetic is elementwise; a
    width-1 value broadcasts; ``min(v)``, ``max(v)`` and ``sum(v)`` of one vector reduce it.

    Comparisons ``< <= > >= == !=`` give 1.0 or 0.0 elementwise (IEEE: NaN compares false
    but for ``!=``; ``lo < u < hi`` is ``(lo < u) and (u < hi)`` as in Python); ``and``,
    ``or``, ``not`` are elementwise on nonzero-ness (NaN is nonzero) and give 1.0 or 0.0.
    ``where(c, a, b)`` -- or ``a if c else b``, the same -- is ``a`` where ``c`` is
    nonzero, else ``b``, elementwise; both are computed (as numpy's ``where``), so a NaN
    or inf of the branch not taken does not matter: a saturation is
    ``where(u > hi, hi, where(u < lo, lo, u))``.

    Parameters
    ----------
    inputs : list of str
        Names of the input ports, in order (their widths come from the signals wired to
        them).  May be empty: then the outputs are functions of ``t`` and parameters.
    outputs : dict of str to str
        Output port name -> expression (its width follows from the expression); a single
        expression gives one output named ``out``.
    params : dict of str to float or list of float
        Named constants of the expressions (scalars or vectors; expressions of diagram
        parameters allowed).  Each is a parameter of the block: ``--set f.k=3`` and batch
        sweeps of ``f.k`` work.

    Notes
    -----
    Each output depends directly on the inputs its expression names (algebraic loops are
    told from that).
    """

    type_name = "math.expr"
    params = (Param("inputs", (), kind="any", doc="names of the inputs, e.g. [x, v]"),
              Param("outputs", kind="any", doc="output name -> expression, e.g. {y: 'k*sin(x)'}"),
              Param("params", None, kind="any", doc="name -> value of the expressions' constants "
                                                    "(batchable as <block>.<name>)"))

    def parse(self, p):
        outputs = self._mapping("outputs", p.outputs, default_port="out")
        self._check_names([("input", self._inputs), ("parameter", self._user_keys(p))])
        names = set(self._inputs) | set(self.user_params()) | {"t"}
        self._outputs = {o: self._parse(f"output {o}", text, names) for o, text in outputs.items()}
        bad = [o for o in self._outputs if not _IDENT.match(o)]
        if bad:
            raise self.error(f"output name {bad[0]!r} must be a letter or _ followed by letters, digits, _")

    def native(self, p, batch):
        """C of :meth:`outputs`: the same operations on local arrays, element by element."""
        from simwire.native import NativeCode
        body = _c_body(self._output_targets(), self._slots(), self._widths)
        return NativeCode(body, "", self._param_rows(p), (_C_SUPPORT,))


class ExpressionODE(_Expression):
    """A user-written ODE: named states whose derivatives are expressions.

    ``{type: continuous.expr, inputs: [u], params: {k: 4.0, c: 0.4}, states: {x: 1.0, v: 0.0},
    derivatives: {x: v, v: "-k*x - c*v + u"}, outputs: {y: x}}``

    The expressions are those of ``math.expr`` (see ``simwire blocks math.expr``) over the
    inputs, parameters, states and ``t``.

    Parameters
    ----------
    inputs : list of str
        Names of the input ports, in order (widths from the signals wired to them).
    states : dict of str to expression
        State name -> initial value: a number, a list (a vector state) or an expression
        of the parameters (``x0`` with ``params: {x0: 0.1}`` makes it batchable).
    derivatives : dict of str to str
        State name -> its time derivative (every state once; a width-1 value broadcasts
        over a vector state).
    outputs : dict of str to str, optional
        Output port name -> expression; default: each state as an output of its name.
    params : dict of str to float or list of float
        Named constants, as for ``math.expr`` (batchable as ``<block>.<name>``).

    Notes
    -----
    An output depends directly on the inputs its expression names; the derivatives'
    inputs are no direct feedthrough (they act through the states).
    """

    type_name = "continuous.expr"
    kind = "continuous"
    params = (Param("inputs", (), kind="any", doc="names of the inputs, e.g. [u]"),
              Param("states", kind="any", doc="state name -> initial value, e.g. {x: 0.0, v: 1.0}"),
              Param("derivatives", kind="any", doc="state name -> derivative, e.g. {x: v, v: '-k*x + u'}"),
              Param("outputs", None, kind="any", doc="output name -> expression (default: the states)"),
              Param("params", None, kind="any", doc="name -> value of the expressions' constants "
                                                    "(batchable as <block>.<name>)"))

    def parse(self, p):
        states = self._mapping("states", p.states)
        derivs = self._mapping("derivatives", p.derivatives)
        outputs = self._mapping("outputs", p.outputs, default_port="out") if p.outputs is not None \
            else {s: s for s in states}
        self._check_names([("input", self._inputs), ("parameter", self._user_keys(p)), ("state", list(states))])
        missing, extra = [s for s in states if s not in derivs], [d for d in derivs if d not in states]
        if missing or extra:
            raise self.error("derivatives must give each state once: "
                             + "; ".join(filter(None, [missing and f"missing {', '.join(missing)}",
                                                       extra and f"not states: {', '.join(extra)}"]))
                             + f" (states: {', '.join(states)})")
        names = set(self._inputs) | set(self.user_params()) | set(states) | {"t"}
        self._initial = {s: self._parse(f"state {s} (initial value)", self._initial_text(v), set(self.user_params()))
                         for s, v in states.items()}
        self._derivs = {s: self._parse(f"derivative of {s}", derivs[s], names) for s in states}
        self._outputs = {o: self._parse(f"output {o}", text, names) for o, text in outputs.items()}
        bad = [o for o in self._outputs if not _IDENT.match(o)]
        if bad:
            raise self.error(f"output name {bad[0]!r} must be a letter or _ followed by letters, digits, _")
        self.state_widths = self._state_widths(p)

    @staticmethod
    def _initial_text(value):
        # a YAML list of numbers is a vector state: the list literal of the language
        if isinstance(value, (list, tuple)):
            return "[" + ", ".join(repr(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool)
                                   else str(v) for v in value) + "]"
        return value

    def _state_widths(self, p):
        widths = {n: int(np.prod(member_shape(p, n))) for n in self.user_params()}
        return self._widths_or_error(widths, {s: (f"state {s} (initial value)", n)
                                              for s, n in self._initial.items()})

    def configure_states(self):
        self.state_widths = self._state_widths(self.p)

    def name_widths(self, in_widths, p=None):
        widths = super().name_widths(in_widths, p)
        widths.update(self._state_widths(p or self.p))
        return widths

    def _all_widths(self, widths):
        got = super()._all_widths(widths)
        dw = self._widths_or_error(widths, {s: (f"derivative of {s}", n) for s, n in self._derivs.items()})
        for s, w in dw.items():
            if w is not None and w not in (1, widths[s]):
                raise self.error(f"derivative of {s}: '{self._derivs[s].text}' is {w} wide, but state {s} is "
                                 f"{widths[s]} wide")
        return got

    def prepare(self, p, batch):
        super().prepare(p, batch)
        self._der_fns = [numpy_function(n, self._widths) for n in self._derivs.values()]
        self._init_fns = [numpy_function(n, self._widths) for n in self._initial.values()]

    def _env(self, t, x, u, p):
        env = super()._env(t, x, u, p)
        if x is not None:
            x = np.asarray(x, dtype=float)
            col = 0
            for s, w in self.state_widths.items():
                env[s] = x[:, col:col + w]
                col += w
        return env

    def initial_state(self, p, batch):
        env = {n: row(getattr(p, n)) for n in self.user_params()}
        return self._stack([f(env) for f in self._init_fns])

    def _stack(self, values):
        rows = max(v.shape[0] for v in values)
        return np.concatenate([np.broadcast_to(v, (rows, w)) for v, w in zip(values, self.state_widths.values())],
                              axis=1)

    def derivatives(self, t, x, u, p):
        env = self._env(t, x, u, p)
        return self._stack([f(env) for f in self._der_fns])

    def _slots(self):
        slots, col = super()._slots(), 0
        for s, w in self.state_widths.items():
            slots[s] = (lambda c: lambda idx: f"x[{c} + {idx}]")(col)
            col += w
        return slots

    def native(self, p, batch):
        """C of :meth:`outputs` and :meth:`derivatives`: the same operations, element by element."""
        from simwire.native import NativeCode
        slots, targets, col = self._slots(), [], 0
        for s, node in self._derivs.items():
            w = self.state_widths[s]
            targets.append((node, (lambda c: lambda i: f"dx[{c} + {i}]")(col), w))
            col += w
        return NativeCode(_c_body(self._output_targets(), slots, self._widths),
                          _c_body(targets, slots, self._widths), self._param_rows(p), (_C_SUPPORT,))
