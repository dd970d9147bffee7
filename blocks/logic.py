"""Logic, routing and elementwise math: Simulink's Switch, Multiport Switch, Relational and
Logical Operator, MinMax, Abs, Sign, Sqrt, Math Function, Rounding Function and the
saturating conversion to an integer type (Data Type Conversion).

All are static blocks with direct feedthrough (no state).  Inputs arrive with shape
``(batch or 1, width)``; inputs of width 1 broadcast against wider ones.  Logical results
are 1.0 (true) and 0.0 (false); a value is true where it is nonzero (NaN is nonzero).

Out-of-domain values (``sqrt`` or ``log`` of a negative number, ``1/0``) give NaN or inf as
numpy does, in both engines; the master's non-finite check then stops the run with a
:class:`~simwire.errors.NonFiniteError` naming the block and the time (unless the run
keeps non-finite values, ``nonfinite="keep"``).
"""

from __future__ import annotations

import difflib

import numpy as np

from simwire.block import Block, Param, Port
from simwire.errors import BlockRuntimeError

from ._batch import common_length, full_width
from ._native import CLIP, ROUND_C, round_away
from .math import NumberedInputs


# ----------------------------------------------------------------------------- helpers
def _key(text) -> str:
    return str(text).strip().lower().replace(" ", "")


def choose(block, what: str, raw, spellings: dict) -> str:
    """The canonical name ``raw`` stands for (``spellings``: ``{spelling: canonical}``,
    compared without case and spaces), or a DiagramError naming the known ones, with the
    closest as "did you mean"."""
    table = {_key(s): c for s, c in spellings.items()}
    if _key(raw) in table:
        return table[_key(raw)]
    shown = {_key(s): s for s in spellings}
    close = [shown[k] for k in difflib.get_close_matches(_key(raw), list(table), n=3, cutoff=0.5)]
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    known = ", ".join(dict.fromkeys(spellings.values()))
    raise block.error(f"{what} {raw!r} is not known{hint} (known: {known})")


def inputs_c(block, w: int) -> list:
    """C of element ``i`` of each input in a ``w``-wide operation (width 1 read at 0)."""
    from ._native import index
    return [f"u[{k}][{index(block.in_widths[n], w)}]" for k, n in enumerate(block.input_names())]


def _code(body, params=None, support=(), error=None):
    from simwire.native import NativeCode
    return NativeCode(body, "", np.zeros((1, 0)) if params is None else params, tuple(support), error=error)


def _truth(v) -> np.ndarray:
    return np.asarray(v, dtype=float) != 0.0


# ----------------------------------------------------------------------------- switches
#: Simulink's criteria for passing the first input (spellings -> canonical)
CRITERIA = {"u2 >= threshold": ">=", ">=": ">=", "u2 > threshold": ">", ">": ">",
            "u2 != 0": "!=0", "u2 ~= 0": "!=0", "!= 0": "!=0", "~= 0": "!=0"}


class Switch(Block):
    """Switch: out = in1 where the control in2 meets the criterion, else in3 (elementwise).

    Parameters
    ----------
    criterion : str
        ``"u2 >= threshold"`` (the default), ``"u2 > threshold"`` or ``"u2 != 0"``
        (Simulink's three criteria; ``">="``, ``">"`` and ``"~= 0"`` also do).  A NaN
        control passes in3 (no comparison with NaN holds) except for ``u2 != 0``.
    threshold : float or list of float
        The threshold (one, or one per element); unused by ``u2 != 0``.
    """

    type_name = "logic.switch"
    inputs = (Port("in1", None, doc="passed while the control meets the criterion"),
              Port("in2", None, doc="control u2"),
              Port("in3", None, doc="passed otherwise"))
    output_ports = (Port("out", None, doc="in1 or in3, element by element"),)
    params = (Param("criterion", "u2 >= threshold", kind="string",
                    doc="'u2 >= threshold', 'u2 > threshold' or 'u2 != 0'"),
              Param("threshold", 0.0, kind="vector", doc="threshold of the control (one or one per element)"))

    def validate(self, p):
        self._criterion = choose(self, "criterion", p.criterion, CRITERIA)
        common_length(self, p, ("threshold",))

    def check_widths(self, in_widths):
        messages = super().check_widths(in_widths)
        n, w = common_length(self, self.p, ("threshold",)), max(in_widths.values())
        if n not in (1, w):
            messages.append(("in2", f"width mismatch: threshold has {n} elements, but the inputs are {w} wide"))
        return messages

    def prepare(self, p, batch):
        self.validate(p)              # batch values arrive after the widths were checked
        messages = self.check_widths(self.in_widths)
        if messages:
            raise self.error(messages[0][1], port=messages[0][0])

    def _passes(self, u2, threshold):
        if self._criterion == ">=":
            return u2 >= threshold
        if self._criterion == ">":
            return u2 > threshold
        return u2 != 0.0

    def outputs(self, t, x, u, p):
        return (np.where(self._passes(np.asarray(u[1]), p.threshold), u[0], u[2]),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same comparison, then one of the two inputs."""
        from ._native import param_rows
        w = self.out_widths["out"]
        u1, u2, u3 = inputs_c(self, w)
        test = f"{u2} != 0.0" if self._criterion == "!=0" else f"{u2} {self._criterion} P[i]"
        return _code(f"  for (int i = 0; i < {w}; ++i) y[0][i] = {test} ? {u1} : {u3};",
                     param_rows(p.threshold, width=w))


#: the truncated controls a status code tells exactly (beyond, only their side)
PICK_LIMIT = 2 ** 29
#: the status of a truncated control ``c`` that picks no input (MultiportSwitch._status)
PICKS_NONE_C = ("static inline int simwire_picks_none(double c) {\n"
                f"  return c != c ? 1 : (c >= {PICK_LIMIT}.0 ? 2 : (c <= -{PICK_LIMIT}.0 ? 3 : "
                f"4 + (int)(c + {PICK_LIMIT}.0)));\n}}\n")


class MultiportSwitch(Block):
    """Multiport switch: the control input picks one of the data inputs in1 .. inN.

    The control (1 wide) is truncated toward zero: with ``indexing: one-based``
    (Simulink's default) 1 picks in1 and 2.7 picks in2; with ``zero-based`` 0 picks in1.
    A control that picks none of the inputs (truncated below the first number or above
    the last, or NaN) is clipped into their range by default: below the first picks the
    first input, above the last the last, NaN the first.  With ``out_of_range: error``
    it stops the run instead, with a :class:`~simwire.errors.BlockRuntimeError` naming
    the block, the time (a solver stage's included) and the truncated control (its
    integer part, or NaN; beyond +-2^29 only its side), the same in both engines.

    Parameters
    ----------
    n : int
        Number of data inputs (>= 1).
    indexing : {'one-based', 'zero-based'}
        The control value that picks in1: 1 or 0.
    out_of_range : {'clip', 'error'}
        A control that picks no input: clipped into range, or a runtime error.
    """

    type_name = "logic.multiport_switch"
    inputs = (Port("control", 1, doc="number of the data input to pass"),)
    output_ports = (Port("out", None, doc="the data input picked"),)
    params = (Param("n", 2, kind="int", doc="number of data inputs"),
              Param("indexing", "one-based", kind="choice", choices=("one-based", "zero-based"),
                    doc="the control value of in1: 1 (one-based, Simulink) or 0"),
              Param("out_of_range", "clip", kind="choice", choices=("clip", "error"),
                    doc="a control that picks no input: clip it into range, or stop the run"))

    def validate(self, p):
        if p.n < 1:
            raise self.error(f"n must be at least 1, got {p.n}")

    def prepare(self, p, batch):
        self._batch = batch

    def input_names(self):
        return ["control"] + [f"in{k + 1}" for k in range(self.p.n)]

    def port(self, name, direction):
        if direction == "in" and name in self.input_names()[1:]:
            return Port(name, None, doc=f"data input {name[2:]}")
        return super().port(name, direction)

    def _first(self):
        return 1.0 if self.p.indexing == "one-based" else 0.0

    def _status(self, k) -> np.ndarray:
        """0 where the truncated control ``k`` picks an input, else the code the C returns
        (:data:`PICKS_NONE_C`): 1 NaN, 2 at least +2^29, 3 at most -2^29, 4 + 2^29 + k."""
        first, last = self._first(), self._first() + self.p.n - 1
        with np.errstate(invalid="ignore"):
            code = np.where(np.isnan(k), 1, np.where(k >= PICK_LIMIT, 2, np.where(
                k <= -PICK_LIMIT, 3, 4 + np.clip(np.nan_to_num(k), -PICK_LIMIT, PICK_LIMIT) + PICK_LIMIT)))
        return np.where((k >= first) & (k <= last), 0, code).astype(np.int64)

    def _picks_none(self, member, code, t):
        """The runtime error of status ``code`` (the same for both engines)."""
        what = {1: "is NaN", 2: f"truncates to {PICK_LIMIT} or more",
                3: f"truncates to -{PICK_LIMIT} or less"}.get(code, f"truncates to {code - 4 - PICK_LIMIT}")
        first = self._first()
        of = f" (batch member {member})" if getattr(self, "_batch", 1) > 1 else ""
        return BlockRuntimeError(f"the control{of} {what}, which picks none of the data inputs "
                                 f"({self.p.indexing}: {first:g} to {first + self.p.n - 1:g} for in1 to "
                                 f"in{self.p.n}), and out_of_range is 'error'", block=self.name, time=t)

    def outputs(self, t, x, u, p):
        first = self._first()
        k = np.trunc(np.asarray(u[0], dtype=float))
        if p.out_of_range == "error":
            code = self._status(k)[:, 0]
            bad = np.flatnonzero(code)
            if len(bad):
                raise self._picks_none(int(bad[0]), int(code[bad[0]]), t)
        k = np.clip(k, first, first + p.n - 1)
        y = u[1]
        for j in range(1, p.n):             # the last input whose number k reaches
            y = np.where(k >= first + j, u[1 + j], y)
        return (y,)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same truncation, clip and cascade of comparisons; with
        ``out_of_range: error`` the body returns :meth:`_status`'s code for a control that
        picks no input, and the run raises :meth:`_picks_none` at that call's time."""
        w, first, last = self.out_widths["out"], self._first(), self._first() + p.n - 1
        data = inputs_c(self, w)[1:]
        picks = "".join(f"    if (k >= {first + j!r}) v = {data[j]};\n" for j in range(1, p.n))
        check = ""
        if p.out_of_range == "error":
            check = (f"  {{\n    const double c = trunc(u[0][0]);\n"
                     f"    if (!(c >= {first!r} && c <= {last!r})) return simwire_picks_none(c);\n  }}\n")
        body = (f"{check}  const double k = simwire_clip(trunc(u[0][0]), {first!r}, {last!r});\n"
                f"  for (int i = 0; i < {w}; ++i) {{\n    double v = {data[0]};\n{picks}"
                f"    y[0][i] = v;\n  }}")
        if p.out_of_range == "error":
            return _code(body, support=(CLIP, PICKS_NONE_C), error=self._picks_none)
        return _code(body, support=(CLIP,))


# ----------------------------------------------------------------------------- comparisons
RELATIONS = {"==": "==", "eq": "==", "!=": "!=", "~=": "!=", "ne": "!=", "<": "<", "lt": "<",
             "<=": "<=", "le": "<=", ">": ">", "gt": ">", ">=": ">=", "ge": ">="}
_NUMPY_RELATIONS = {"==": np.equal, "!=": np.not_equal, "<": np.less, "<=": np.less_equal,
                    ">": np.greater, ">=": np.greater_equal}


class Relational(Block):
    """Relational operator: out = 1.0 where ``in1 OP in2`` holds, else 0.0 (elementwise).

    Comparisons with NaN are false but for ``!=`` (IEEE, as numpy and C).

    Parameters
    ----------
    operator : str
        ``==``, ``!=`` (or MATLAB's ``~=``), ``<``, ``<=``, ``>``, ``>=``; or ``eq``, ``ne``,
        ``lt``, ``le``, ``gt``, ``ge``.
    """

    type_name = "logic.relational"
    inputs = (Port("in1", None, doc="left operand"), Port("in2", None, doc="right operand"))
    output_ports = (Port("out", None, doc="1.0 where the relation holds, else 0.0"),)
    params = (Param("operator", "==", kind="string", doc="==, !=, <, <=, > or >="),)

    def validate(self, p):
        self._op = choose(self, "operator", p.operator, RELATIONS)

    def outputs(self, t, x, u, p):
        return (_NUMPY_RELATIONS[self._op](u[0], u[1]).astype(float),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same IEEE comparison."""
        w = self.out_widths["out"]
        a, b = inputs_c(self, w)
        return _code(f"  for (int i = 0; i < {w}; ++i) y[0][i] = ({a} {self._op} {b}) ? 1.0 : 0.0;")


LOGICAL = {name: name for name in ("AND", "OR", "NAND", "NOR", "XOR", "NOT")}


class Logical(NumberedInputs):
    """Logical operator over in1 .. inN: AND, OR, NAND, NOR, XOR or NOT (1.0 or 0.0).

    A value is true where it is nonzero.  XOR is true where an odd number of the inputs
    are true (Simulink's).  With one input (``n: 1``) every operator but NOT works on the
    elements of that input, as Simulink's Logical Operator does (output 1 wide); NOT takes
    exactly one input and negates it element by element.

    Parameters
    ----------
    operator : str
        AND, OR, NAND, NOR, XOR or NOT (any case).
    n : int
        Number of inputs (>= 1; NOT: 1).
    """

    type_name = "logic.logical"
    output_ports = (Port("out", None, doc="1.0 (true) or 0.0 (false)"),)
    params = (Param("operator", "AND", kind="string", doc="AND, OR, NAND, NOR, XOR or NOT"),
              Param("n", 2, kind="int", doc="number of inputs (NOT: 1)"))

    def n_inputs(self):
        return self.p.n

    def validate(self, p):
        self._op = choose(self, "operator", p.operator, LOGICAL)
        if p.n < 1:
            raise self.error(f"n must be at least 1, got {p.n}")
        if self._op == "NOT" and p.n != 1:
            raise self.error(f"operator NOT takes one input, but n is {p.n}")

    def _reduces(self):
        return self.p.n == 1 and self._op != "NOT"

    def configure(self, in_widths):
        return {"out": 1} if self._reduces() else super().configure(in_widths)

    def outputs(self, t, x, u, p):
        op = self._op
        if op == "NOT":
            return ((~_truth(u[0])).astype(float),)
        if self._reduces():         # the elements of in1, folded in order as the C does
            bits = _truth(full_width(u[0], self.in_widths["in1"]))
            parts = [bits[:, j:j + 1] for j in range(bits.shape[1])]
        else:
            parts = [_truth(v) for v in u]
        acc = parts[0]
        for bit in parts[1:]:
            acc = acc & bit if op in ("AND", "NAND") else (acc | bit if op in ("OR", "NOR") else acc ^ bit)
        return ((~acc if op in ("NAND", "NOR") else acc).astype(float),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same fold over the inputs (or the elements)."""
        op, w = self._op, self.out_widths["out"]
        join = {"AND": "&", "NAND": "&", "OR": "|", "NOR": "|", "XOR": "^"}.get(op)
        neg = "!" if op in ("NAND", "NOR", "NOT") else ""
        if self._reduces():
            body = (f"  int acc = u[0][0] != 0.0;\n"
                    f"  for (int j = 1; j < {self.in_widths['in1']}; ++j) acc = acc {join} (u[0][j] != 0.0);\n"
                    f"  y[0][0] = {neg}acc ? 1.0 : 0.0;")
            return _code(body)
        terms = [f"({v} != 0.0)" for v in inputs_c(self, w)]
        expr = terms[0]
        for term in terms[1:]:
            expr = f"({expr} {join} {term})"
        return _code(f"  for (int i = 0; i < {w}; ++i) y[0][i] = {neg}{expr} ? 1.0 : 0.0;")


# ----------------------------------------------------------------------------- min and max
#: ``np.minimum`` / ``np.maximum`` for one pair: a NaN operand gives NaN
MINMAX_C = ("static inline double simwire_min(double a, double b) { return (a < b || a != a) ? a : b; }\n"
            "static inline double simwire_max(double a, double b) { return (a > b || a != a) ? a : b; }\n")


class MinMax(NumberedInputs):
    """Minimum or maximum over in1 .. inN elementwise, or over the elements of one input.

    A NaN anywhere gives NaN (numpy's ``minimum``/``maximum``, not ``fmin``/``fmax``).

    Parameters
    ----------
    function : {'min', 'max'}
    n : int
        Number of inputs; with 1 the block takes the min or max of that input's elements
        (output 1 wide), as Simulink's MinMax does.
    """

    type_name = "math.minmax"
    output_ports = (Port("out", None, doc="the smallest or largest value"),)
    params = (Param("function", "min", kind="string", doc="min or max"),
              Param("n", 2, kind="int", doc="number of inputs (1: over the elements of in1)"))

    def n_inputs(self):
        return self.p.n

    def validate(self, p):
        self._fn = choose(self, "function", p.function, {"min": "min", "max": "max"})
        if p.n < 1:
            raise self.error(f"n must be at least 1, got {p.n}")

    def configure(self, in_widths):
        return {"out": 1} if self.p.n == 1 else super().configure(in_widths)

    def outputs(self, t, x, u, p):
        if p.n == 1:
            v = full_width(u[0], self.in_widths["in1"])
            return ((np.min if self._fn == "min" else np.max)(v, axis=1, keepdims=True),)
        pair = np.minimum if self._fn == "min" else np.maximum
        y = u[0]
        for v in u[1:]:
            y = pair(y, v)
        return (np.asarray(y, dtype=float),)

    def native(self, p, batch):
        """C of :meth:`outputs`: the same pairwise fold in input (or element) order."""
        f, w = f"simwire_{self._fn}", self.out_widths["out"]
        if p.n == 1:
            body = (f"  double acc = u[0][0];\n  for (int j = 1; j < {self.in_widths['in1']}; ++j) "
                    f"acc = {f}(acc, u[0][j]);\n  y[0][0] = acc;")
            return _code(body, support=(MINMAX_C,))
        terms = inputs_c(self, w)
        expr = terms[0]
        for term in terms[1:]:
            expr = f"{f}({expr}, {term})"
        return _code(f"  for (int i = 0; i < {w}; ++i) y[0][i] = {expr};", support=(MINMAX_C,))


# ----------------------------------------------------------------------------- one input
class _Unary(Block):
    """Base of one-input elementwise functions: ``numpy(v)`` in Python, ``c(v)`` in C."""

    inputs = (Port("in", None, doc="input u"),)
    output_ports = (Port("out", None, doc="f(u), element by element"),)
    #: C functions the body of ``c(v)`` calls
    support: tuple = ()

    def numpy(self, v):
        raise NotImplementedError

    def c(self, v: str) -> str:
        raise NotImplementedError

    def outputs(self, t, x, u, p):
        with np.errstate(all="ignore"):       # NaN and inf as numpy gives them (module docstring)
            return (self.numpy(np.asarray(u[0], dtype=float)),)

    def native(self, p, batch):
        """C of :meth:`outputs`, element by element (libm for the functions)."""
        from ._native import index
        w = self.out_widths["out"]
        v = f"u[0][{index(self.in_widths['in'], w)}]"
        return _code(f"  for (int i = 0; i < {w}; ++i) {{\n    const double v = {v};\n"
                     f"    y[0][i] = {self.c('v')};\n  }}", support=self.support)


class Abs(_Unary):
    """Absolute value: out = |in|."""

    type_name = "math.abs"

    def numpy(self, v):
        return np.abs(v)

    def c(self, v):
        return f"fabs({v})"


class Sign(_Unary):
    """Sign: out = 1 for in > 0, -1 for in < 0, 0 for 0 (NaN stays NaN, as numpy's sign)."""

    type_name = "math.sign"

    def numpy(self, v):
        return np.sign(v)

    def c(self, v):
        return f"{v} > 0.0 ? 1.0 : ({v} < 0.0 ? -1.0 : ({v} == 0.0 ? 0.0 : {v}))"


class Sqrt(_Unary):
    """Square root: out = sqrt(in); a negative input gives NaN, as numpy's ``sqrt``.

    The NaN then stops the run with a NonFiniteError naming this block and the time (the
    master's non-finite check), unless the run keeps non-finite values.
    """

    type_name = "math.sqrt"

    def numpy(self, v):
        return np.sqrt(v)

    def c(self, v):
        return f"sqrt({v})"


#: Math Function / Trigonometric Function: name -> (numpy, C of v)
FUNCTIONS = {
    "exp": (np.exp, "exp(v)"), "log": (np.log, "log(v)"), "log10": (np.log10, "log10(v)"),
    "log2": (np.log2, "log2(v)"), "pow10": (lambda v: np.power(10.0, v), "pow(10.0, v)"),
    "square": (lambda v: v * v, "v * v"), "reciprocal": (lambda v: 1.0 / v, "1.0 / v"),
    "sin": (np.sin, "sin(v)"), "cos": (np.cos, "cos(v)"), "tan": (np.tan, "tan(v)"),
    "asin": (np.arcsin, "asin(v)"), "acos": (np.arccos, "acos(v)"), "atan": (np.arctan, "atan(v)"),
    "sinh": (np.sinh, "sinh(v)"), "cosh": (np.cosh, "cosh(v)"), "tanh": (np.tanh, "tanh(v)"),
    "asinh": (np.arcsinh, "asinh(v)"), "acosh": (np.arccosh, "acosh(v)"), "atanh": (np.arctanh, "atanh(v)"),
}


class Function(_Unary):
    """Math function of one input, chosen by name (Simulink's Math and Trigonometric Function).

    numpy computes it in Python and libm in C; the two agree to an ulp or so (numpy's
    ``sin``, ``exp``, ... are its own implementations), as for ``source.sine``.  Outside
    a function's domain the result is NaN or inf, as numpy's (module docstring).

    Parameters
    ----------
    function : str
        exp, log, log10, log2, pow10 (10^u), square, reciprocal (1/u), sin, cos, tan,
        asin, acos, atan, sinh, cosh, tanh, asinh, acosh or atanh.
    """

    type_name = "math.function"
    params = (Param("function", "exp", kind="string", doc=f"one of {', '.join(FUNCTIONS)}"),)

    def validate(self, p):
        spellings = {**{n: n for n in FUNCTIONS}, "arcsin": "asin", "arccos": "acos", "arctan": "atan",
                     "ln": "log", "10^u": "pow10", "1/u": "reciprocal", "u^2": "square"}
        self._fn = choose(self, "function", p.function, spellings)

    def numpy(self, v):
        return FUNCTIONS[self._fn][0](v)

    def c(self, v):
        return FUNCTIONS[self._fn][1].replace("v", v)


class Rounding(_Unary):
    """Rounding function: floor, ceil, round or fix (toward zero), element by element.

    ``round`` rounds halves away from zero, as Simulink and C's ``round`` do (2.5 -> 3,
    -2.5 -> -3), not to the even neighbour as numpy's ``round`` does (2.5 -> 2).

    Parameters
    ----------
    function : {'floor', 'ceil', 'round', 'fix'}
    """

    type_name = "math.rounding"
    support = (ROUND_C,)
    params = (Param("function", "round", kind="string", doc="floor, ceil, round (half away from zero) or fix"),)

    def validate(self, p):
        self._fn = choose(self, "function", p.function,
                          {"floor": "floor", "ceil": "ceil", "round": "round", "fix": "fix", "trunc": "fix"})

    def numpy(self, v):
        if self._fn == "floor":
            return np.floor(v)
        if self._fn == "ceil":
            return np.ceil(v)
        if self._fn == "fix":
            return np.trunc(v)
        return round_away(v)

    def c(self, v):
        if self._fn in ("floor", "ceil"):
            return f"{self._fn}({v})"
        if self._fn == "fix":
            return f"trunc({v})"
        return f"simwire_round_away({v})"


# ----------------------------------------------------------------------------- integer types
#: the range of each integer type a signal may emulate
INTEGER_TYPES = {name: (float(np.iinfo(name).min), float(np.iinfo(name).max))
                 for name in ("int8", "uint8", "int16", "uint16", "int32", "uint32")}
#: rounding of the conversion: name -> (numpy, C of v)
INTEGER_ROUNDING = {"floor": (np.floor, "floor({})"), "ceil": (np.ceil, "ceil({})"),
                    "nearest": (round_away, "simwire_round_away({})"), "zero": (np.trunc, "trunc({})")}


class SaturateInt(_Unary):
    """Conversion to an integer type with saturation (Simulink's Data Type Conversion with
    "saturate on integer overflow"), for models that emulate integer signals.

    out = the input rounded to an integer, clipped into the type's range, as a double:
    ``int8`` 300.7 -> 127, ``uint8`` -4 -> 0; inf saturates to the nearer end.  NaN gives
    0, as Simulink's conversion does.  A rounded -0 is given as 0.

    Parameters
    ----------
    dtype : {'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32'}
        The integer type, whose range the output is clipped to (``type`` names the block).
    rounding : {'zero', 'floor', 'ceil', 'nearest'}
        Toward zero (truncation, Simulink's default for conversions), down, up, or to the
        nearest integer with halves away from zero (2.5 -> 3, -2.5 -> -3).
    """

    type_name = "math.saturate_int"
    output_ports = (Port("out", None, doc="the input as the integer type, saturated"),)
    params = (Param("dtype", kind="choice", choices=tuple(INTEGER_TYPES),
                    doc="integer type: int8, uint8, int16, uint16, int32 or uint32"),
              Param("rounding", "zero", kind="choice", choices=tuple(INTEGER_ROUNDING),
                    doc="zero (truncate), floor, ceil or nearest (halves away from zero)"))
    support = (ROUND_C, CLIP)

    def numpy(self, v):
        lo, hi = INTEGER_TYPES[self.p.dtype]
        r = INTEGER_ROUNDING[self.p.rounding][0](v)
        return np.where(np.isnan(r), 0.0, np.clip(r, lo, hi) + 0.0)

    def c(self, v):
        lo, hi = INTEGER_TYPES[self.p.dtype]
        r = INTEGER_ROUNDING[self.p.rounding][1].format(v)
        return f"({r} != {r} ? 0.0 : simwire_clip({r}, {lo!r}, {hi!r}) + 0.0)"
