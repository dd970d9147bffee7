"""A small, safe expression language for parameter values.

Diagram values such as ``1/69.9``, ``2*pi*f`` or ``deg(30)`` are parsed with :mod:`ast`
and evaluated by walking a whitelist of node types; nothing is ever passed to ``eval``.
Rational arithmetic is kept exact (``fractions.Fraction``) as long as only numbers, + - *
/ and integer powers are involved, so that sample times such as ``1/69.9`` and steps such
as ``1/699`` compare exactly.  Functions and irrational constants give floats.

Grammar: numbers, names (``pi``, ``e``, ``inf``, diagram parameters), unary and binary
``+ - * / **``, parentheses, list literals ``[..]`` (vectors and matrices; arithmetic on
them is elementwise) and calls of the functions in :data:`FUNCTIONS` (one-argument
functions apply elementwise to lists).

Every failure raises :class:`~simwire.errors.ExpressionError` saying what was wrong;
the size of the input, its nesting and the size of exact intermediate numbers are
bounded so that no input can hang or exhaust memory.

Expressions of signals (the ``math.expr`` and ``continuous.expr`` blocks) use the same
grammar with indexing and more functions: :func:`parse_signal` turns them into a tree of
:class:`SignalNode` that the blocks compile to numpy and C, never evaluating text.
"""

from __future__ import annotations

import ast
import difflib
import math
import warnings
from dataclasses import dataclass
from fractions import Fraction
from numbers import Integral, Number, Rational, Real
from typing import Any

import numpy as np

from .errors import ExpressionError

FUNCTIONS = {
    "deg": lambda x: x * math.pi / 180.0,   # degrees -> radians
    "rad2deg": lambda x: x * 180.0 / math.pi,
    "sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan,
    "asin": math.asin, "acos": math.acos, "atan": math.atan, "atan2": math.atan2,
    "exp": math.exp, "log": math.log, "log10": math.log10, "abs": abs,
    "min": min, "max": max,
}
CONSTANTS = {"pi": math.pi, "e": math.e, "inf": math.inf}

#: longest expression text accepted
MAX_LENGTH = 2000
#: most numbers in a list value (YAML aliases can make small files describe huge lists)
MAX_ITEMS = 1_000_000
#: exact rationals whose numerator or denominator would have more bits than this are
#: computed in floating point instead (keeps ``2**2**2**2**2`` from hanging)
MAX_BITS = 16384
#: deepest nesting of lists a value may have (numpy arrays have at most 64 dimensions;
#: parameters are at most matrices, blocks of matrices or tables)
MAX_DIMENSIONS = 32
#: functions that take one number and apply elementwise to lists
_ELEMENTWISE = {"deg", "rad2deg", "sqrt", "sin", "cos", "tan", "asin", "acos", "atan",
                "exp", "log", "log10", "abs"}
#: functions that keep exact rationals exact
_EXACT = {"abs", "min", "max"}
_GRAMMAR = ("numbers, + - * / **, parentheses, [lists], pi, e, inf, diagram parameters "
            "and the functions " + ", ".join(sorted(FUNCTIONS)))

_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b,
           ast.Pow: lambda a, b: _power(a, b)}
_OPERATOR_TEXT = {ast.Mod: "%", ast.FloorDiv: "//", ast.MatMult: "@", ast.LShift: "<<",
                  ast.RShift: ">>", ast.BitOr: "|", ast.BitXor: "^", ast.BitAnd: "&",
                  ast.Not: "not", ast.Invert: "~"}
_FORBIDDEN = {
    ast.Attribute: "attribute access ('x.name')",
    ast.Subscript: "indexing and slicing ('x[i]')",
    ast.Lambda: "lambda",
    ast.ListComp: "comprehensions", ast.SetComp: "comprehensions",
    ast.DictComp: "comprehensions", ast.GeneratorExp: "comprehensions",
    ast.Compare: "comparisons",
    ast.BoolOp: "'and' / 'or'",
    ast.IfExp: "conditional expressions ('a if c else b')",
    ast.Dict: "dicts", ast.Set: "sets",
    ast.JoinedStr: "strings", ast.FormattedValue: "strings",
    ast.NamedExpr: "assignments (':=')",
    ast.Starred: "'*' unpacking",
    ast.Await: "'await'", ast.Yield: "'yield'", ast.YieldFrom: "'yield'",
}


class _Fail(Exception):
    """Internal: a problem found while evaluating (turned into an ExpressionError)."""


def suggest(word, known, n=3) -> list:
    """Names in ``known`` close to ``word``: same letters in another case first."""
    word = str(word)
    known = [str(k) for k in known]
    same = [k for k in known if k.lower() == word.lower() and k != word]
    if same:
        return same[:n]
    lowered = {k.lower(): k for k in known}
    close = [lowered[c] for c in difflib.get_close_matches(word.lower(), list(lowered), n=n, cutoff=0.5)]
    return list(dict.fromkeys(close))[:n]


def _short(text, limit=80) -> str:
    text = str(text)
    return text if len(text) <= limit else text[:limit - 3] + "..."


_FLOAT_MAX = Fraction(float(np.finfo(float).max))


def _checked(value):
    """Keep exact rationals within float range and of bounded size."""
    if isinstance(value, Fraction):
        if abs(value) > _FLOAT_MAX:
            raise _Fail("number too large")
        if max(value.numerator.bit_length(), value.denominator.bit_length()) > MAX_BITS:
            return float(value)
    elif isinstance(value, complex):
        raise _Fail("the result is a complex number")
    return value


def _power(a, b):
    if isinstance(b, Fraction) and b.denominator == 1 and isinstance(a, Fraction):
        n = int(b)
        bits = max(a.numerator.bit_length(), a.denominator.bit_length())
        if abs(n) * bits <= MAX_BITS:
            return a ** n
    base, exponent = float(a), float(b)
    if base < 0 and math.isfinite(exponent) and exponent != int(exponent):
        raise _Fail(f"a negative number ({base:g}) to a fractional power ({exponent:g})")
    if base == 0 and exponent < 0:
        raise ZeroDivisionError
    result = base ** exponent
    if isinstance(result, complex):
        raise _Fail("the result is a complex number")
    return result


def _number(value):
    """A plain number from YAML or Python: exact when it is rational."""
    if isinstance(value, (bool, np.bool_)):
        raise ExpressionError(f"expected a number, got the boolean {value!r}")
    if isinstance(value, (Integral, Rational)):
        # a YAML integer may have any number of digits: keep it within float range
        exact = Fraction(int(value)) if isinstance(value, Integral) else Fraction(value.numerator, value.denominator)
        if abs(exact) > _FLOAT_MAX:
            raise ExpressionError(f"number too large: {_short(str(value), 40)} "
                                  f"({len(str(abs(int(exact))))} digits; the largest is about 1.8e308)")
        return exact
    if isinstance(value, Real):
        value = float(value)
        if math.isnan(value):
            raise ExpressionError("expected a number, got NaN (not a number)")
        if math.isinf(value):
            return value
        # a YAML float such as 0.1 stands for the decimal written in the file
        exact = _literal(repr(value))
        return exact if exact is not None and float(exact) == value else value
    if isinstance(value, Number):
        raise ExpressionError(f"expected a real number, got {value!r}")
    raise ExpressionError(f"unsupported constant {_short(repr(value))}")


def _literal(text: str):
    """Exact value of a numeric literal as written (``69.9`` -> 699/10)."""
    try:
        return Fraction(text)
    except (ValueError, ZeroDivisionError, OverflowError):
        return None


def _elementwise(op, a, b):
    """``op`` on numbers, or elementwise on (nested) lists of equal length or a list and a number."""
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            raise _Fail(f"lists of different lengths ({len(a)} and {len(b)}) cannot be combined "
                        f"elementwise")
        return [_elementwise(op, x, y) for x, y in zip(a, b)]
    if isinstance(a, list):
        return [_elementwise(op, x, b) for x in a]
    if isinstance(b, list):
        return [_elementwise(op, a, y) for y in b]
    return _checked(op(a, b))


def _map(func, value):
    if isinstance(value, list):
        return [_map(func, v) for v in value]
    return _checked(func(value))


def _name(value):
    """A diagram parameter's value as the evaluator handles it (lists, not arrays)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


class _Evaluator:
    def __init__(self, names, source):
        self.names = names
        self.source = source

    def fail(self, message):
        raise _Fail(message)

    def segment(self, node) -> str:
        return _short(ast.get_source_segment(self.source, node) or type(node).__name__, 60)

    def visit(self, node):
        if isinstance(node, ast.Expression):
            return self.visit(node.body)
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
            value = self.visit(node.operand)
            return value if isinstance(node.op, ast.UAdd) else _map(lambda v: -v, value)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = self.visit(node.left), self.visit(node.right)
            try:
                return _elementwise(_BINOPS[type(node.op)], left, right)
            except ZeroDivisionError:
                self.fail(f"division by zero in '{self.segment(node)}'")
            except OverflowError:
                self.fail(f"number too large in '{self.segment(node)}'")
            except TypeError:
                self.fail(f"cannot compute '{self.segment(node)}'")
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, (ast.List, ast.Tuple)):
            return [self.visit(e) for e in node.elts]
        if isinstance(node, (ast.BinOp, ast.UnaryOp)):
            op = _OPERATOR_TEXT.get(type(node.op), type(node.op).__name__)
            self.fail(f"operator '{op}' is not allowed (in '{self.segment(node)}'); allowed: {_GRAMMAR}")
        what = _FORBIDDEN.get(type(node), f"'{type(node).__name__}'")
        self.fail(f"{what} not allowed (in '{self.segment(node)}'); allowed: {_GRAMMAR}")

    def constant(self, node):
        value = node.value
        if isinstance(value, (str, bytes)):
            self.fail(f"strings are not allowed (got {_short(repr(value), 40)}); expected a number "
                      f"or an expression such as 2*pi")
        if isinstance(value, bool):
            self.fail(f"'{value}' is not a number")
        if value is None or value is Ellipsis:
            self.fail(f"'{value}' is not a number")
        if isinstance(value, complex):
            self.fail(f"complex numbers are not allowed ('{self.segment(node)}')")
        if isinstance(value, float):
            if math.isinf(value):
                self.fail(f"number too large: {self.segment(node)}")
            text = ast.get_source_segment(self.source, node)
            exact = _literal(text) if text and value != 0.0 else None
            if exact is not None and float(exact) == value:
                return exact
            return value
        if isinstance(value, int):
            return _checked(Fraction(value))
        self.fail(f"unsupported constant '{self.segment(node)}'")

    def name(self, node):
        if node.id in self.names:
            return _name(self.names[node.id])
        if node.id in CONSTANTS:
            return CONSTANTS[node.id]
        if node.id in FUNCTIONS:
            self.fail(f"'{node.id}' is a function; call it as {node.id}(...)")
        known = sorted(set(self.names) | set(CONSTANTS))
        close = suggest(node.id, known)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        self.fail(f"unknown name '{_short(node.id, 40)}'{hint} (known names: {', '.join(known)})")

    def call(self, node):
        if not isinstance(node.func, ast.Name):
            self.visit(node.func)  # reports what is wrong inside first (lambda, attributes)
            self.fail(f"only the functions {', '.join(sorted(FUNCTIONS))} may be called "
                      f"(not '{self.segment(node.func)}')")
        fname = node.func.id
        func = FUNCTIONS.get(fname)
        if func is None:
            close = suggest(fname, FUNCTIONS)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            self.fail(f"unknown function '{_short(fname, 40)}'{hint} (known: {', '.join(sorted(FUNCTIONS))})")
        if node.keywords:
            self.fail(f"keyword arguments are not allowed in '{self.segment(node)}'; "
                      f"pass the arguments by position")
        args = [self.visit(a) for a in node.args]
        try:
            if fname in _ELEMENTWISE and len(args) == 1:
                exact = fname in _EXACT
                return _map(lambda v: func(v if exact else float(v)), args[0])
            if fname not in _EXACT:
                args = [float(a) if isinstance(a, Fraction) else a for a in args]
            return _checked(func(*args))
        except _Fail:
            raise
        except (TypeError, ValueError, OverflowError, ZeroDivisionError) as exc:
            self.fail(f"{fname}(): {exc}")


def _count(value, limit, depth=0) -> int:
    """Number of leaves of nested lists, stopping early above ``limit``."""
    if depth > 100:
        raise RecursionError
    if not isinstance(value, (list, tuple)):
        return 1
    total = 0
    for item in value:
        total += _count(item, limit - total, depth + 1)
        if total > limit:
            break
    return total


def _check_result(value, source):
    if isinstance(value, list):
        for item in value:
            _check_result(item, source)
    elif isinstance(value, float) and math.isnan(value):
        raise ExpressionError(f"bad expression {_short(source)!r}: the result is not a number (NaN)")


def evaluate(source, names=None):
    """Evaluate a parameter expression safely.

    Parameters
    ----------
    source : str or number or list
        The expression text, or an already numeric value (lists are evaluated elementwise).
    names : dict, optional
        Values of the diagram parameters usable in the expression.

    Returns
    -------
    Fraction, float or list
        Exact rationals where the expression is rational, floats otherwise.

    Raises
    ------
    ExpressionError
        On syntax errors, unknown names or functions, and any construct outside the grammar.
    """
    names = names or {}
    try:
        if isinstance(source, (list, tuple)) and _count(source, MAX_ITEMS) > MAX_ITEMS:
            raise ExpressionError(f"a list of more than {MAX_ITEMS} numbers is too large for a "
                                  f"parameter; put the data in a file")
        return _evaluate(source, names)
    except RecursionError:
        raise ExpressionError(f"bad expression {_short(source)!r}: nested too deeply") from None


def _evaluate(source, names):
    if isinstance(source, (bool, np.bool_)):
        raise ExpressionError(f"expected a number, got the boolean {source!r}")
    if isinstance(source, Number):
        return _number(source)
    if isinstance(source, (list, tuple)):
        return [_evaluate(item, names) for item in source]
    if isinstance(source, np.ndarray):
        return _evaluate(source.tolist(), names)
    if source is None:
        raise ExpressionError("expected a number or an expression, got nothing (null)")
    if isinstance(source, dict):
        raise ExpressionError("expected a number or an expression, got a mapping "
                              f"{_short(dict(source))}")
    if not isinstance(source, str):
        raise ExpressionError(f"expected a number or an expression, got {type(source).__name__}")
    if len(source) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters "
                              f"({len(source)}): {_short(source, 40)!r}")
    # YAML block scalars may spread a matrix over several lines
    text = " ".join(source.split())
    if not text:
        raise ExpressionError("empty expression: expected a number or an expression")
    try:
        with warnings.catch_warnings():  # e.g. "invalid decimal literal" for '1if': ours to report
            warnings.simplefilter("ignore")
            tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        where = f" at column {exc.offset}" if exc.offset else ""
        detail = f" ({exc.msg})" if exc.msg and exc.msg != "invalid syntax" else ""
        raise ExpressionError(f"bad expression {_short(source)!r}: syntax error{where}{detail}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError(f"bad expression {_short(source)!r}: cannot be parsed") from None
    try:
        value = _Evaluator(names, text).visit(tree)
    except _Fail as exc:
        raise ExpressionError(f"bad expression {_short(source)!r}: {exc}") from None
    _check_result(value, source)
    return value


def to_float(value):
    """Convert an evaluated value (Fraction, float, nested lists) to float / float arrays."""
    if isinstance(value, list):
        items = [to_float(v) for v in value]
        shapes = {np.shape(v) for v in items}
        if len(shapes) > 1:
            raise ExpressionError("the rows of a matrix must all have the same length (got rows "
                                  f"of shapes {', '.join(str(s) for s in sorted(shapes))})")
        if items and np.ndim(items[0]) + 1 > MAX_DIMENSIONS:
            raise ExpressionError(f"lists nested more than {MAX_DIMENSIONS} deep are not a parameter "
                                  f"value (a matrix is a list of lists)")
        return np.asarray(items, dtype=float)
    if isinstance(value, np.ndarray):
        return value.astype(float)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Number):
        raise ExpressionError(f"expected a number, got {_short(repr(value))}")
    return float(value)


# ----------------------------------------------------------------------------- signal expressions
#: functions of signal expressions (:func:`parse_signal`): name -> (least, most arguments,
#: what it does); most None: any number.  One-argument functions apply elementwise.
SIGNAL_FUNCTIONS = {
    **{name: (1, 1, "elementwise") for name in
       ("sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log",
        "log10", "sqrt", "abs", "sign", "floor", "ceil", "deg", "rad2deg")},
    "atan2": (2, 2, "atan2(y, x), elementwise"),
    "hypot": (2, 2, "hypot(a, b) = sqrt(a**2 + b**2) without overflow, elementwise"),
    "pow": (2, 2, "pow(a, b) = a**b, elementwise"),
    "min": (1, None, "min(a, b, ...) elementwise; min(v) the smallest element of v"),
    "max": (1, None, "max(a, b, ...) elementwise; max(v) the largest element of v"),
    "sum": (1, 1, "sum(v): the elements of v added in order"),
    "where": (3, 3, "where(c, a, b): a where c is nonzero (NaN counts as nonzero), else b, "
                    "elementwise; both a and b are computed"),
}
_SIGNAL_GRAMMAR = ("numbers, names, + - * / **, comparisons < <= > >= == != (chains as in "
                   "Python), and, or, not, a if c else b, parentheses, [lists] (concatenation), "
                   "indexing x[i] and slicing x[a:b] with whole numbers, pi, e, inf and the "
                   "functions " + ", ".join(sorted(SIGNAL_FUNCTIONS)))
_SIGNAL_BINOPS = {ast.Add: "add", ast.Sub: "sub", ast.Mult: "mul", ast.Div: "div", ast.Pow: "pow"}
#: comparisons of signal expressions: elementwise 1.0 (true) or 0.0 (false), IEEE (a NaN
#: operand makes every comparison false but ``!=``)
_SIGNAL_COMPARE = {ast.Lt: "lt", ast.LtE: "le", ast.Gt: "gt", ast.GtE: "ge", ast.Eq: "eq",
                   ast.NotEq: "ne"}
_COMPARE_TEXT = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=",
                 ast.Is: "is", ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in"}


@dataclass(frozen=True)
class SignalNode:
    """One operation of a parsed signal expression (see :func:`parse_signal`).

    Attributes
    ----------
    op : str
        ``num`` (``value``: a float), ``name`` (``value``: the name), ``neg``, ``add``,
        ``sub``, ``mul``, ``div``, ``pow`` (on ``args``), the comparisons ``lt``, ``le``,
        ``gt``, ``ge``, ``eq``, ``ne`` and the logical ``and``, ``or`` (of two ``args``),
        ``not`` (of one; all give 1.0 or 0.0 elementwise, an operand counting as true when
        nonzero), ``call`` (``value``: the function of :data:`SIGNAL_FUNCTIONS`; ``a if c
        else b`` is the call ``where(c, a, b)``), ``list`` (the ``args`` one after another),
        ``index`` (``value``: a whole number, negative from the end) or ``slice``
        (``value``: ``(start, stop, step)``, each an int or None) of ``args[0]``.
    args : tuple of SignalNode
    value : object
    column : int
        1-based column of the operation's text in the expression.
    text : str
        The operation's text.
    """

    op: str
    args: tuple = ()
    value: Any = None
    column: int = 1
    text: str = ""

    def names(self) -> set:
        """The names the expression reads."""
        if self.op == "name":
            return {self.value}
        return set().union(*(a.names() for a in self.args)) if self.args else set()


class _At(Exception):
    """Internal: a problem at a column of a signal expression."""

    def __init__(self, column, message):
        super().__init__(message)
        self.column, self.message = column, message


class _SignalParser:
    """Turns a Python :mod:`ast` of a signal expression into :class:`SignalNode`; any node
    outside the grammar is refused (the whitelist of :class:`_Evaluator`, plus indexing)."""

    def __init__(self, text, names):
        self.text, self.names = text, names
        self._bytes = text.encode()

    def column(self, node) -> int:
        # ast columns count UTF-8 bytes: back to characters
        return len(self._bytes[:node.col_offset].decode(errors="ignore")) + 1

    def fail(self, node, message):
        raise _At(self.column(node), message)

    def segment(self, node) -> str:
        return _short(ast.get_source_segment(self.text, node) or type(node).__name__, 60)

    def make(self, node, op, args=(), value=None):
        return SignalNode(op, tuple(args), value, self.column(node), self.segment(node))

    def compare(self, node):
        """``a < b``: one node; a chain ``a < b <= c`` is, as in Python, ``(a < b) and (b <= c)``
        (elementwise, each operand parsed once and read by the comparisons next to it)."""
        operands = [node.left, *node.comparators]
        parsed = [self.visit(o) for o in operands]
        pairs = []
        for j, op in enumerate(node.ops):
            lo, hi, left, right = operands[j], operands[j + 1], parsed[j], parsed[j + 1]
            if type(op) not in _SIGNAL_COMPARE:
                self.fail(node, f"operator '{_COMPARE_TEXT.get(type(op), type(op).__name__)}' is not "
                                f"allowed (in '{self.segment(node)}'); allowed: {_SIGNAL_GRAMMAR}")
            text = _short(f"{self.segment(lo)} {_COMPARE_TEXT[type(op)]} {self.segment(hi)}", 60)
            pairs.append(SignalNode(_SIGNAL_COMPARE[type(op)], (left, right), None, self.column(lo), text))
        if len(pairs) == 1:
            return self.make(node, pairs[0].op, pairs[0].args)
        result = pairs[0]
        for pair in pairs[1:]:
            result = self.make(node, "and", (result, pair))
        return result

    def boolean(self, node):
        """``a and b or c``: elementwise on nonzero-ness, 1.0 or 0.0 (not Python's values)."""
        op = "and" if isinstance(node.op, ast.And) else "or"
        values = [self.visit(v) for v in node.values]
        result = values[0]
        for v in values[1:]:
            result = self.make(node, op, (result, v))
        return result

    def visit(self, node):
        if isinstance(node, ast.Constant):
            try:
                value = _Evaluator({}, self.text).constant(node)
            except _Fail as exc:
                self.fail(node, str(exc))
            return self.make(node, "num", value=float(value))
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
            operand = self.visit(node.operand)
            return operand if isinstance(node.op, ast.UAdd) else self.make(node, "neg", (operand,))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return self.make(node, "not", (self.visit(node.operand),))
        if isinstance(node, ast.BinOp) and type(node.op) in _SIGNAL_BINOPS:
            return self.make(node, _SIGNAL_BINOPS[type(node.op)], (self.visit(node.left), self.visit(node.right)))
        if isinstance(node, ast.Compare):
            return self.compare(node)
        if isinstance(node, ast.BoolOp):
            return self.boolean(node)
        if isinstance(node, ast.IfExp):   # elementwise, both branches computed: where(c, a, b)
            return self.make(node, "call", [self.visit(node.test), self.visit(node.body),
                                            self.visit(node.orelse)], "where")
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, (ast.List, ast.Tuple)):
            if not node.elts:
                self.fail(node, "an empty list has no value")
            return self.make(node, "list", [self.visit(e) for e in node.elts])
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, (ast.BinOp, ast.UnaryOp)):
            op = _OPERATOR_TEXT.get(type(node.op), type(node.op).__name__)
            self.fail(node, f"operator '{op}' is not allowed (in '{self.segment(node)}'); "
                            f"allowed: {_SIGNAL_GRAMMAR}")
        what = _FORBIDDEN.get(type(node), f"'{type(node).__name__}'")
        self.fail(node, f"{what} not allowed (in '{self.segment(node)}'); allowed: {_SIGNAL_GRAMMAR}")

    def name(self, node):
        if node.id in self.names:
            return self.make(node, "name", value=node.id)
        if node.id in CONSTANTS:
            return self.make(node, "num", value=float(CONSTANTS[node.id]))
        if node.id in SIGNAL_FUNCTIONS:
            self.fail(node, f"'{node.id}' is a function; call it as {node.id}(...)")
        known = sorted(set(self.names) | set(CONSTANTS))
        close = suggest(node.id, known)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        self.fail(node, f"unknown name '{_short(node.id, 40)}'{hint} (known names: {', '.join(known)})")

    def call(self, node):
        known = ", ".join(sorted(SIGNAL_FUNCTIONS))
        if not isinstance(node.func, ast.Name):
            self.visit(node.func)  # reports what is wrong inside first (attributes, lambda)
            self.fail(node, f"only the functions {known} may be called (not '{self.segment(node.func)}')")
        fname = node.func.id
        if fname not in SIGNAL_FUNCTIONS:
            close = suggest(fname, SIGNAL_FUNCTIONS)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            self.fail(node, f"unknown function '{_short(fname, 40)}'{hint} (known: {known})")
        if node.keywords:
            self.fail(node, f"keyword arguments are not allowed in '{self.segment(node)}'; "
                            f"pass the arguments by position")
        least, most, _ = SIGNAL_FUNCTIONS[fname]
        n = len(node.args)
        if n < least or (most is not None and n > most):
            wanted = str(least) if least == most else f"at least {least}"
            self.fail(node, f"{fname}() takes {wanted} argument{'s' if wanted != '1' else ''}, got {n}")
        return self.make(node, "call", [self.visit(a) for a in node.args], fname)

    def whole(self, node):
        """A whole-number literal (optionally negated) of an index, or None for no node."""
        if node is None:
            return None
        sign, inner = 1, node
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            sign, inner = (-1 if isinstance(node.op, ast.USub) else 1), node.operand
        if (isinstance(inner, ast.Constant) and isinstance(inner.value, int)
                and not isinstance(inner.value, bool)):
            return sign * inner.value
        self.fail(node, f"an index must be a whole number such as 0 or -1, got '{self.segment(node)}'")

    def subscript(self, node):
        base = self.visit(node.value)
        s = node.slice
        if isinstance(s, ast.Slice):
            value = (self.whole(s.lower), self.whole(s.upper), self.whole(s.step))
            if value[2] == 0:
                self.fail(s, "a slice step cannot be zero")
            return self.make(node, "slice", (base,), value)
        if isinstance(s, ast.Tuple):
            self.fail(node, f"signals are vectors: one index only (in '{self.segment(node)}')")
        return self.make(node, "index", (base,), self.whole(s))


def parse_signal(source, names=()) -> SignalNode:
    """Parse an expression of signals (a Fcn block's output, an ODE's derivative).

    The grammar of :func:`evaluate` with names that stand for signals (vectors), whole
    number indexing ``x[i]`` and slicing ``x[a:b:c]``, the functions of
    :data:`SIGNAL_FUNCTIONS`, and (signals only, not parameter values) comparisons
    ``< <= > >= == !=``, ``and``, ``or``, ``not`` and ``a if c else b``.  Comparisons and
    logical operators give 1.0 or 0.0 elementwise: IEEE comparisons (NaN compares false
    but for ``!=``), a chain ``a < b < c`` meaning ``(a < b) and (b < c)`` as in Python;
    ``and``/``or``/``not`` look at nonzero-ness (NaN is nonzero) and, unlike Python's,
    give 1.0/0.0, not an operand.  ``a if c else b`` is ``where(c, a, b)``: elementwise,
    both branches computed, the one selected where ``c`` is nonzero taken.  The result is a tree of :class:`SignalNode` that a block
    compiles (to numpy and C); nothing is evaluated here and nothing reaches ``eval``.

    Parameters
    ----------
    source : str or number
        The expression (a number is the constant).
    names : iterable of str
        The names the expression may read (besides ``pi``, ``e`` and ``inf``).

    Returns
    -------
    SignalNode

    Raises
    ------
    ExpressionError
        ``'<expression>' at column <c>: <what is wrong>`` for syntax errors, unknown names
        (listing the known ones) and functions, wrong numbers of arguments and anything
        outside the grammar (attributes, ``is``/``in``, strings, ...).
    """
    names = set(names)
    if isinstance(source, (bool, np.bool_)):
        raise ExpressionError(f"expected an expression, got the boolean {source!r}")
    if isinstance(source, Number):
        try:
            value = float(to_float(_number(source)))
        except OverflowError:
            raise ExpressionError(f"number too large: {_short(str(source), 40)}") from None
        return SignalNode("num", value=value, text=repr(source))
    if not isinstance(source, str):
        raise ExpressionError(f"expected an expression (a string such as 'k*sin(x)'), got "
                              f"{_short(repr(source))}")
    if len(source) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters "
                              f"({len(source)}): {_short(source, 40)!r}")
    # a YAML block scalar may spread it over lines: columns count in the text on one line
    text = "".join(" " if c.isspace() else c for c in source).strip()
    shown = _short(text, 80)
    if not text:
        raise ExpressionError("empty expression")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        # Python gives no offset for an expression cut short ('x +'): its end
        column = exc.offset if exc.offset and exc.lineno == 1 else len(text) + 1
        detail = f" ({exc.msg})" if exc.msg and exc.msg != "invalid syntax" else ""
        if column > len(text) and not detail:
            detail = " (the expression ends too early)"
        raise ExpressionError(f"'{shown}' at column {column}: syntax error{detail}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError(f"'{shown}': cannot be parsed") from None
    try:
        return _SignalParser(text, names).visit(tree.body)
    except _At as exc:
        raise ExpressionError(f"'{shown}' at column {exc.column}: {exc.message}") from None
    except RecursionError:
        raise ExpressionError(f"'{shown}': nested too deeply") from None
