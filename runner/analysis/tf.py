"""Transfer functions from expressions such as ``"3.492/s^2"`` — parsed, never evaluated.

The grammar is small: numbers, one variable (``s`` for continuous, ``z`` for discrete
systems), the constants ``pi`` and ``e``, named numbers passed in ``names``, unary and
binary ``+ - * /``, powers ``^`` or ``**`` with an integer exponent (negative ones
included, so ``1 - z^-1`` works) and parentheses.  The text is parsed with :mod:`ast`
and the tree walked over a whitelist; every value is a pair of polynomial coefficient
arrays, combined exactly as written (no cancellation of common factors).
"""

from __future__ import annotations

import ast
import math
from numbers import Number

import control as ct
import numpy as np

from ..errors import DiagramError
from ..expr import evaluate

MAX_LENGTH = 2000
MAX_POWER = 64
MAX_DEGREE = 200
_CONSTANTS = {"pi": math.pi, "e": math.e}


class _Rational:
    """``num(v)/den(v)`` as numpy coefficient arrays, highest power first."""

    __slots__ = ("num", "den")

    def __init__(self, num, den=(1.0,)):
        self.num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f") if np.any(num) else np.zeros(1)
        self.den = np.trim_zeros(np.atleast_1d(np.asarray(den, float)), "f")

    def is_constant(self):
        return self.num.size == 1 and self.den.size == 1

    def __add__(self, other):
        if self.den.shape == other.den.shape and np.array_equal(self.den, other.den):
            return _Rational(np.polyadd(self.num, other.num), self.den)
        return _Rational(np.polyadd(np.polymul(self.num, other.den), np.polymul(other.num, self.den)),
                         np.polymul(self.den, other.den))

    def __neg__(self):
        return _Rational(-self.num, self.den)

    def __mul__(self, other):
        return _Rational(np.polymul(self.num, other.num), np.polymul(self.den, other.den))

    def inverse(self):
        if not np.any(self.num):
            raise ZeroDivisionError
        return _Rational(self.den, self.num)


class _Parser:
    def __init__(self, original, parsed, names):
        # ``parsed`` has ^ replaced by **: source segments must be cut from it
        self.original, self.text, self.names = original, parsed, names
        self.variables = ("s", "z")
        self.used = set()

    def fail(self, message):
        raise DiagramError(f"bad transfer function {self.original!r}: {message}")

    def visit(self, node):
        if isinstance(node, ast.Expression):
            return self.visit(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                self.fail(f"{node.value!r} is not a real number")
            try:
                value = float(node.value)
            except OverflowError:
                value = np.inf
            if not np.isfinite(value):
                self.fail(f"the number {str(node.value)[:20]}... is too large" if len(str(node.value)) > 20
                          else f"the number {node.value!r} is too large")
            return _Rational([value])
        if isinstance(node, ast.Name):
            return self.name(node.id)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.UAdd, ast.USub)):
            value = self.visit(node.operand)
            return -value if isinstance(node.op, ast.USub) else value
        if isinstance(node, ast.BinOp):
            value = self.binop(node)
            # bounds the work: nested powers would otherwise build huge polynomials
            if max(value.num.size, value.den.size) > MAX_DEGREE + 1:
                self.fail(f"polynomial degree above {MAX_DEGREE}")
            return value
        segment = ast.get_source_segment(self.text, node) or type(node).__name__
        hint = " (write products with *, e.g. s*(s+1))" if isinstance(node, ast.Call) else ""
        self.fail(f"'{segment}' is not allowed{hint}; use numbers, s or z, + - * / ^ and parentheses")

    def name(self, name):
        if name in self.variables:
            self.used.add(name)
            return _Rational([1.0, 0.0])
        if name in self.names:
            value = self.names[name]
            if isinstance(value, bool) or not isinstance(value, Number):
                self.fail(f"'{name}' is not a number")
            return _Rational([float(value)])
        if name in _CONSTANTS:
            return _Rational([_CONSTANTS[name]])
        known = sorted(set(self.variables) | set(self.names) | set(_CONSTANTS))
        self.fail(f"unknown name '{name}' (known: {', '.join(known)})")

    def binop(self, node):
        left = self.visit(node.left)
        if isinstance(node.op, ast.Pow):
            return self.power(left, node.right)
        right = self.visit(node.right)
        if isinstance(node.op, ast.Add):
            return left + right
        if isinstance(node.op, ast.Sub):
            return left + (-right)
        if isinstance(node.op, ast.Mult):
            return left * right
        if isinstance(node.op, ast.Div):
            try:
                return left * right.inverse()
            except ZeroDivisionError:
                self.fail("division by zero")
        self.fail(f"operator '{type(node.op).__name__}' is not allowed")

    def power(self, base, exponent_node):
        exponent = self.visit(exponent_node)
        if not exponent.is_constant():
            self.fail("the exponent must be a number")
        value = float(exponent.num[0] / exponent.den[0])
        if value != int(value) or abs(value) > MAX_POWER:
            self.fail(f"the exponent must be a whole number between -{MAX_POWER} and {MAX_POWER}, "
                      f"got {value:g}")
        n = int(value)
        if abs(n) * max(base.num.size - 1, base.den.size - 1) > MAX_DEGREE:
            self.fail(f"polynomial degree above {MAX_DEGREE}")
        result = _Rational([1.0])
        for _ in range(abs(n)):
            result = result * base
        if n < 0:
            try:
                result = result.inverse()
            except ZeroDivisionError:
                self.fail("division by zero")
        return result


def parse_tf(text, dt=None, names=None):
    """A transfer function from an expression in ``s`` (continuous) or ``z`` (discrete).

    Parameters
    ----------
    text : str
        E.g. ``"3.492/s^2"``, ``"(s+1)/(s^2+2*s+5)"``,
        ``"1.191e-4*(z+3.73)*(z+0.27)/(z-1)^2"``, ``"314 + 8*(1 - z^-1)/T"``.
    dt : float or str, optional
        Sample time of a ``z`` expression (required for one; an expression such as
        ``"1/69.9"`` is allowed).  An ``s`` expression must not have one.
    names : dict, optional
        Numbers usable by name (``{"T": 1/69.9}``).

    Returns
    -------
    control.TransferFunction
        Denominator scaled to be monic; common factors are kept as written.

    Raises
    ------
    DiagramError
        On a syntax error, any construct outside the grammar, both variables used,
        a ``z`` expression without ``dt``, a zero denominator.
    """
    if not isinstance(text, str):
        raise DiagramError(f"expected a transfer-function expression, got {type(text).__name__}")
    source = text.strip()
    if not source:
        raise DiagramError("empty transfer-function expression")
    if len(source) > MAX_LENGTH:
        raise DiagramError(f"transfer-function expression longer than {MAX_LENGTH} characters")
    dt = sample_time(dt)
    parsed = source.replace("^", "**")  # ^ binds like a power, not like Python's xor
    parser = _Parser(source, parsed, dict(names or {}))
    try:
        tree = ast.parse(parsed, mode="eval")
    except SyntaxError as exc:
        raise DiagramError(f"bad transfer function {text!r}: syntax error at column {exc.offset}") from None
    except (ValueError, RecursionError, MemoryError):
        raise DiagramError(f"bad transfer function {text!r}") from None
    try:
        value = parser.visit(tree)
    except RecursionError:
        raise DiagramError(f"bad transfer function {text!r}: nested too deeply") from None
    if parser.used == {"s", "z"}:
        raise DiagramError(f"transfer function {text!r} mixes s and z")
    if "z" in parser.used and not dt:
        raise DiagramError(f"transfer function {text!r} is in z: give its sample time (dt)")
    if "s" in parser.used and dt:
        raise DiagramError(f"transfer function {text!r} is in s (continuous) but a sample time "
                           f"was given: discretize it with c2d, or write it in z")
    if not np.all(np.isfinite(value.num)) or not np.all(np.isfinite(value.den)):
        raise DiagramError(f"bad transfer function {text!r}: coefficients overflow")
    lead = value.den[0]
    return ct.tf(value.num / lead, value.den / lead, dt if dt else 0)


def sample_time(dt):
    """``dt`` as a positive float (``None``/0 for continuous); strings are safe expressions."""
    if dt is None or dt is False:
        return None
    if isinstance(dt, bool):
        raise DiagramError(f"sample time must be a number, got {dt!r}")
    try:
        value = float(evaluate(dt)) if isinstance(dt, str) else float(dt)
    except (TypeError, ValueError) as exc:
        raise DiagramError(f"bad sample time {dt!r}: {exc}") from None
    if value == 0:
        return None
    if not (value > 0 and np.isfinite(value)):
        raise DiagramError(f"sample time must be positive, got {dt!r}")
    return value


def as_tf(system, dt=None, names=None):
    """A SISO :class:`control.TransferFunction` from an expression, a number or an LTI system."""
    if isinstance(system, str):
        return parse_tf(system, dt=dt, names=names)
    if isinstance(system, ct.TransferFunction):
        sys = system
    elif isinstance(system, ct.StateSpace):
        sys = ct.ss2tf(system)
    elif isinstance(system, Number) and not isinstance(system, bool):
        sys = ct.tf([float(system)], [1.0], sample_time(dt) or 0)
    else:
        raise DiagramError(f"expected a transfer function or an expression, got {type(system).__name__}")
    if not sys.issiso():
        raise DiagramError(f"expected a single-input single-output system, got "
                           f"{sys.ninputs} inputs and {sys.noutputs} outputs")
    return sys


def zpk(sys):
    """``(zeros, poles, gain)`` of a SISO system, ``gain`` the ratio of leading coefficients."""
    sys = as_tf(sys)
    num, den = np.trim_zeros(sys.num[0][0], "f"), np.trim_zeros(sys.den[0][0], "f")
    return np.roots(num), np.roots(den), float(num[0] / den[0]) if num.size else 0.0


def format_complex(value, digits=4):
    """``0.6918+0.3624j`` style, dropping an imaginary part that is rounding noise."""
    value = complex(value)
    if abs(value.imag) <= 1e-12 * max(1.0, abs(value)):
        return f"{value.real:.{digits}g}"
    return f"{value.real:.{digits}g}{value.imag:+.{digits}g}j"


def format_zpk(sys, digits=4):
    """``k (z+3.732) (z+0.2679) / (z-1)^2``-like text of a SISO system."""
    zeros, poles, gain = zpk(sys)
    var = "z" if sys.dt else "s"

    def factor(r):
        if abs(r) < 1e-12:
            return var
        text = format_complex(-r, digits)
        return f"({var}{'' if text.startswith('-') else '+'}{text})"

    def factors(roots, wrap):
        groups = []  # [factor text, multiplicity], repeated roots shown as powers
        for r in sorted(roots, key=lambda r: (r.real, r.imag)):
            text = factor(r)
            if groups and groups[-1][0] == text:
                groups[-1][1] += 1
            else:
                groups.append([text, 1])
        text = " ".join(t if n == 1 else f"{t}^{n}" for t, n in groups)
        return f"({text})" if wrap and len(groups) > 1 else text
    num = f"{gain:.{digits}g}" + (f" {factors(zeros, False)}" if len(zeros) else "")
    return f"{num} / {factors(poles, True)}" if len(poles) else num
