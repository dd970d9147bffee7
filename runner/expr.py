"""A small, safe expression language for parameter values.

Diagram values such as ``1/69.9``, ``2*pi*f`` or ``deg(30)`` are parsed with :mod:`ast`
and evaluated by walking a whitelist of node types; nothing is ever passed to ``eval``.
Rational arithmetic is kept exact (``fractions.Fraction``) as long as only numbers, + - *
/ and integer powers are involved, so that sample times such as ``1/69.9`` and steps such
as ``1/699`` compare exactly.  Functions and irrational constants give floats.

Grammar: numbers, names (``pi``, ``e``, ``inf``, diagram parameters), unary and binary
``+ - * / **``, parentheses, list literals ``[..]`` (vectors and matrices) and calls of
the functions in :data:`FUNCTIONS`.
"""

from __future__ import annotations

import ast
import math
from fractions import Fraction
from numbers import Number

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

_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b,
           ast.Pow: lambda a, b: _power(a, b)}


def _power(a, b):
    if isinstance(b, Fraction) and b.denominator == 1 and isinstance(a, Fraction):
        return a ** int(b)
    return float(a) ** float(b)


def _number(value):
    if isinstance(value, bool):
        raise ExpressionError("a boolean is not a number")
    if isinstance(value, int):
        return Fraction(value)
    if isinstance(value, float):
        return value
    raise ExpressionError(f"unsupported constant {value!r}")


def _literal(text: str):
    """Exact value of a numeric literal as written (``69.9`` -> 699/10)."""
    try:
        return Fraction(text)
    except (ValueError, ZeroDivisionError):
        return None


class _Evaluator:
    def __init__(self, names, source):
        self.names = names
        self.source = source

    def fail(self, message):
        raise ExpressionError(f"bad expression {self.source!r}: {message}")

    def visit(self, node):
        if isinstance(node, ast.Expression):
            return self.visit(node.body)
        if isinstance(node, ast.Constant):
            text = ast.get_source_segment(self.source, node)
            exact = _literal(text) if text and isinstance(node.value, float) else None
            if exact is not None and float(exact) == node.value:
                return exact
            try:
                return _number(node.value)
            except ExpressionError as exc:
                self.fail(str(exc))
        if isinstance(node, ast.Name):
            if node.id in self.names:
                return self.names[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            known = sorted(set(self.names) | set(CONSTANTS))
            self.fail(f"unknown name '{node.id}' (known: {', '.join(known)})")
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
            value = self.visit(node.operand)
            return value if isinstance(node.op, ast.UAdd) else -value
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            left, right = self.visit(node.left), self.visit(node.right)
            try:
                if isinstance(left, np.ndarray) or isinstance(right, np.ndarray):
                    return _BINOPS[type(node.op)](np.asarray(left, float), np.asarray(right, float))
                return _BINOPS[type(node.op)](left, right)
            except ZeroDivisionError:
                self.fail("division by zero")
            except OverflowError:
                self.fail("number too large")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            func = FUNCTIONS.get(node.func.id)
            if func is None:
                self.fail(f"unknown function '{node.func.id}' (known: {', '.join(sorted(FUNCTIONS))})")
            args = [self.visit(a) for a in node.args]
            try:
                return func(*(float(a) if isinstance(a, Fraction) else a for a in args))
            except (TypeError, ValueError, OverflowError) as exc:
                self.fail(f"{node.func.id}(): {exc}")
        if isinstance(node, (ast.List, ast.Tuple)):
            return [self.visit(e) for e in node.elts]
        self.fail(f"'{ast.get_source_segment(self.source, node) or type(node).__name__}' is not allowed")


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
    if isinstance(source, bool):
        raise ExpressionError(f"expected a number, got {source!r}")
    if isinstance(source, Number):
        return _number(source)
    if isinstance(source, (list, tuple)):
        return [evaluate(item, names) for item in source]
    if not isinstance(source, str):
        raise ExpressionError(f"expected a number or an expression, got {type(source).__name__}")
    text = source.strip()
    if len(text) > 2000:
        raise ExpressionError("expression longer than 2000 characters")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"bad expression {source!r}: syntax error at column {exc.offset}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError(f"bad expression {source!r}") from None
    try:
        return _Evaluator(names, text).visit(tree)
    except RecursionError:
        raise ExpressionError(f"bad expression {source!r}: nested too deeply") from None


def to_float(value):
    """Convert an evaluated value (Fraction, float, nested lists) to float / float arrays."""
    if isinstance(value, list):
        return np.asarray([to_float(v) for v in value], dtype=float)
    if isinstance(value, np.ndarray):
        return value.astype(float)
    return float(value)
