"""Batches from the command line: sweeps (``pid.kp=1:0.5:20``, ``pid.kp=linspace(1, 20, 100)``,
``pid.kp=[5, 10]``), lists and CSV files."""

from __future__ import annotations

import csv
import math
from fractions import Fraction
from pathlib import Path

import numpy as np

from .compiler import BATCH_MEMBER_BYTES, Batch, check_batch_size
from .errors import DiagramError
from .expr import _short, evaluate, to_float
from .yamlio import load_text


#: how far from a whole number of steps the stop of ``a:step:b`` may be (relative, in
#: steps): rounding of decimal steps such as ``0:0.1:0.3`` is on the grid, ``0:0.3:1`` is not
GRID_TOLERANCE = 1e-10

_FORMS = "start:step:stop (MATLAB-style), linspace(start, stop, count) or [v1, v2, ...]"


def _axis(text: str):
    """One sweep's values: ``[v1, v2, ...]``, one value, ``a:step:b`` or ``linspace(a, b, n)``.

    Parameters
    ----------
    text : str
        The text after ``block.param=``.

    Returns
    -------
    list or tuple
        A list of values, or for a range not yet made ``("linspace", start, stop, count)``
        or ``("step", start, step, count, stop)``: :func:`parse_sweeps` checks the count against
        memory before making it.

    Raises
    ------
    DiagramError
        For a malformed text, bounds that are not finite, a count that is not a positive
        whole number, a zero step, a step away from the stop, or a stop off the grid.

    Notes
    -----
    ``a:step:b`` is MATLAB's colon: ``a, a + step, ...`` up to ``b``.  The three-part
    colon form used to mean ``start:stop:count``; that is now
    ``linspace(start, stop, count)``.  A stop that is not ``a + k*step`` (within
    :data:`GRID_TOLERANCE`) is refused rather than cut short, which also refuses most texts
    written in the old meaning (``1:20:100``), with what to write instead.
    """
    text = text.strip()
    if not text:
        raise DiagramError(f"--sweep: no values after '=' (expected {_FORMS})")
    if text.startswith("["):
        values = load_text(text)
        if not isinstance(values, list) or not values:
            raise DiagramError(f"--sweep: expected a non-empty list, got {text!r}")
        for v in values:
            evaluate(v)  # fail early, with the sweep's text, on a bad element
        return list(values)  # raw: the block converts each member like a YAML value
    if text.startswith("linspace"):
        inner = text[len("linspace"):].strip()
        if not (inner.startswith("(") and inner.endswith(")")):
            raise DiagramError(f"--sweep: expected linspace(start, stop, count), got {text!r}")
        parts = _split_arguments(inner[1:-1])
        if len(parts) != 3:
            raise DiagramError(f"--sweep: linspace takes 3 values (start, stop, count), "
                               f"got {len(parts)} in {text!r}")
        return ("linspace", *_linspace(text, parts))
    parts = text.split(":")
    if len(parts) == 3:
        return _step_range(text, parts)
    if len(parts) == 2:
        a, b = (p.strip() for p in parts)
        raise DiagramError(f"--sweep: a range needs a step: write {a}:STEP:{b} (start:step:stop, "
                           f"MATLAB-style) or linspace({a}, {b}, COUNT), got {text!r}")
    if len(parts) == 1:
        return [evaluate(text)]
    raise DiagramError(f"--sweep: expected {_FORMS}, got {text!r}")


def _split_arguments(text: str) -> list:
    """The comma-separated arguments of ``text``, commas inside brackets left alone."""
    parts, depth, current = [], 0, ""
    for char in text:
        if char in "([{":
            depth += 1
        elif char in ")]}":
            depth -= 1
        if char == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += char
    parts.append(current)
    return [p.strip() for p in parts]


def _number(text, part, what):
    """One finite number of a range's ``part`` text (``what`` names it in the message)."""
    value = to_float(evaluate(part))
    if np.ndim(value):
        raise DiagramError(f"--sweep: the {what} in {text!r} must be a single number")
    if not np.isfinite(value):
        raise DiagramError(f"--sweep: the {what} in {text!r} must be a finite number (got {value:g})")
    return float(value)


def _linspace(text, parts):
    """``(start, stop, count)`` of ``linspace(a, b, n)``, checked: finite bounds, a whole count >= 1."""
    start, stop = (to_float(evaluate(p)) for p in parts[:2])
    if np.ndim(start) or np.ndim(stop):
        raise DiagramError(f"--sweep: start and stop in {text!r} must be single numbers")
    # linspace steps by stop - start: it must be finite too (1e308, -1e308 is not)
    if not (np.isfinite(start) and np.isfinite(stop) and np.isfinite(stop - start)):
        raise DiagramError(f"--sweep: start and stop in {text!r} must be finite numbers "
                           f"(got {start:g} and {stop:g})")
    count = _whole_count(parts[2])
    if count is None:
        raise DiagramError(f"--sweep: the count in {text!r} must be a positive whole number "
                           f"(got {parts[2].strip()!r})")
    return float(start), float(stop), count


def _whole_count(part):
    """``part`` as a whole number >= 1, or None (exact Fraction or finite whole float)."""
    count = evaluate(part)
    whole = (count.denominator == 1 if isinstance(count, Fraction)
             else isinstance(count, float) and math.isfinite(count) and count.is_integer())
    return int(count) if whole and count >= 1 else None


def _step_range(text, parts):
    """``("step", start, step, count, stop)`` of MATLAB-style ``a:step:b``, checked."""
    a, s, b = (p.strip() for p in parts)
    start, step, stop = (_number(text, p, w) for p, w in zip(parts, ("start", "step", "stop")))
    try:
        old = _whole_count(b)  # what the old start:stop:count reading would have counted
    except DiagramError:
        old = None
    old = old if old and old >= 2 else None
    instead = (f"linspace({a}, {s}, {old}) for {old} values from {a} to {s}" if old
               else "linspace(start, stop, count) for a count of values")
    if step == 0:
        raise DiagramError(f"--sweep: the step in {text!r} (start:step:stop) must not be zero; "
                           f"for a count write {instead}")
    steps = (stop - start) / step
    if not np.isfinite(steps):
        raise DiagramError(f"--sweep: start, step and stop in {text!r} must be finite numbers")
    if stop == start:
        raise DiagramError(f"--sweep: {text!r} is start:step:stop (MATLAB-style) with start = stop, "
                           f"a single value; write {a} for it, or {instead}")
    if steps < 0:
        raise DiagramError(f"--sweep: the step {s} in {text!r} (start:step:stop) goes away from the "
                           f"stop {b}; write {a}:{_text(-step)}:{b} or {b}:{s}:{a}, or {instead}")
    whole = round(steps)
    if abs(steps - whole) > GRID_TOLERANCE * max(1.0, abs(steps)):
        last = start + math.floor(steps) * step
        raise DiagramError(f"--sweep: {text!r} is start:step:stop (MATLAB-style) and the stop {b} is "
                           f"not on its grid ({_text(start)}, {_text(start + step)}, ...); write "
                           f"{a}:{s}:{_text(last)} for {math.floor(steps) + 1} values up to "
                           f"{_text(last)}, or {instead}")
    return "step", start, step, int(whole) + 1, stop


def _values(axis):
    """The values of a checked axis of :func:`_axis` (a range made here, counted before)."""
    if isinstance(axis, list):
        return axis
    kind, a, b, n = axis[:4]
    if kind == "linspace":
        return list(np.linspace(a, b, n))
    values = a + b * np.arange(n, dtype=float)
    values[-1] = axis[4]  # the stop itself (0:0.1:0.3 ends on 0.3, not 0.30000000000000004)
    return list(values)


def _size(axis) -> int:
    return len(axis) if isinstance(axis, list) else axis[3]


def _text(value):
    try:
        return f"{float(value):g}"
    except (TypeError, ValueError, OverflowError):
        return str(value)


def parse_sweeps(specs, grid=True) -> Batch:
    """A :class:`Batch` from ``["block.param=VALUES", ...]``.

    Several sweeps form a grid (every combination; ``grid=False`` pairs them member by
    member, which needs equal lengths); all members are labelled.  The number of members
    is counted (the product of the counts) and checked against the memory limit
    (:func:`simwire.compiler.check_batch_size`) before any value is made.
    """
    keys, axes = [], []
    for spec in specs:
        key, sep, values = spec.partition("=")
        key = key.strip()
        if not sep or "." not in key or key.startswith(".") or key.endswith("."):
            raise DiagramError(f"--sweep {_short(spec)!r}: expected block.param=VALUES")
        try:
            axes.append(_axis(values))
        except DiagramError as exc:
            raise DiagramError(f"--sweep {_short(spec)!r}: {_unprefixed(exc)}") from None
        if key in keys:  # a second axis of the same value would silently replace the first
            raise DiagramError(f"--sweep {_short(spec)!r}: '{key}' is swept twice; give its values once")
        keys.append(key)
    if not axes:
        return Batch()
    sizes = [_size(a) for a in axes]
    if not grid and len(set(sizes)) > 1:
        raise DiagramError(f"--sweep: paired sweeps need the same number of values (got {sizes})")
    members = math.prod(sizes) if grid else sizes[0]
    check_batch_size(members, BATCH_MEMBER_BYTES + 8 * len(axes),
                     "--sweep " + " --sweep ".join(repr(_short(s)) for s in specs))
    columns = [_values(a) for a in axes]
    # per axis, the index of its value in every member (as Python ints, made once)
    index = [idx.tolist() for idx in _grid_index(sizes)] if grid else [list(range(members))] * len(columns)
    values = {key: [col[i] for i in idx] for key, col, idx in zip(keys, columns, index)}
    texts = [[f"{key}={_text(v)}" for v in col] for key, col in zip(keys, columns)]
    labels = [", ".join(row) for row in zip(*([t[i] for i in idx] for t, idx in zip(texts, index)))]
    return Batch(size=members, values=values, labels=labels)


def _grid_index(sizes):
    """Per axis, the index of its value in every member of the grid (the last axis fastest,
    as ``itertools.product``)."""
    return list(np.indices(sizes).reshape(len(sizes), -1))


def _unprefixed(exc) -> str:
    """The message of a sweep error without its leading ``--sweep:`` (the caller adds the spec)."""
    message = exc.problems[0].message if exc.problems else str(exc)
    return message[len("--sweep: "):] if message.startswith("--sweep: ") else message


def read_parameter_sets(path) -> Batch:
    """A :class:`Batch` from a CSV whose header names ``block.param`` columns, one row per member."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DiagramError(f"{path}: cannot read parameter sets: {exc}") from None
    if len(rows) < 2:
        raise DiagramError(f"{path}: needs a header of block.param names and at least one row")
    header = [h.strip() for h in rows[0]]
    bad = [h for h in header if "." not in h.strip(".")]
    if bad or len(set(header)) != len(header):
        raise DiagramError(f"{path}:1: the header must name distinct block.param columns "
                           f"(got {', '.join(repr(h) for h in header)})")
    values = {h: [] for h in header}
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise DiagramError(f"{path}:{line}: {len(row)} values for {len(header)} columns")
        for name, cell in zip(header, row):
            try:
                number = to_float(evaluate(cell))
                if np.ndim(number):
                    raise DiagramError(f"expected one number, got {cell.strip()!r}")
                values[name].append(float(number))
            except DiagramError as exc:
                raise DiagramError(f"{path}:{line}: column '{name}': {exc.problems[0].message}") from None
    size = len(rows) - 1
    return Batch(size=size, values=values, labels=[f"row {i + 2}" for i in range(size)])


def combine(a: Batch, b: Batch) -> Batch:
    """Every member of ``a`` with every member of ``b``."""
    if a.size == 1 and not a.values:
        return b
    if b.size == 1 and not b.values:
        return a
    both = sorted(set(a.values) & set(b.values))
    if both:  # one member cannot take two values of a parameter
        raise DiagramError(f"{', '.join(both)}: given by two batch options (--sweep, --sets, "
                           f"--monte-carlo); give each parameter's values once")
    # the product of two batches that each fit may not: count before building it
    check_batch_size(a.size * b.size, BATCH_MEMBER_BYTES + 8 * (len(a.values) + len(b.values)),
                     f"a batch of {a.size} x {b.size} members")
    values = {}
    for key, vals in a.values.items():
        values[key] = [v for v in vals for _ in range(b.size)]
    for key, vals in b.values.items():
        values[key] = [v for _ in range(a.size) for v in vals]
    labels = [f"{la}; {lb}" for la in (a.labels or [""] * a.size) for lb in (b.labels or [""] * b.size)]
    return Batch(size=a.size * b.size, values=values, labels=labels)
