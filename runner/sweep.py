"""Batches from the command line: sweeps (``pid.kp=1:20:100``), lists and CSV files."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import numpy as np

from .compiler import Batch
from .errors import DiagramError
from .expr import evaluate, to_float
from .yamlio import load_text


def parse_values(text: str) -> list:
    """Values of one sweep: ``a:b:n`` (n points from a to b), ``[v1, v2, ...]`` or one value."""
    text = text.strip()
    if text.startswith("["):
        values = load_text(text)
        if not isinstance(values, list) or not values:
            raise DiagramError(f"--sweep: expected a non-empty list, got {text!r}")
        for v in values:
            evaluate(v)  # fail early, with the sweep's text, on a bad element
        return list(values)  # raw: the block converts each member like a YAML value
    parts = text.split(":")
    if len(parts) == 3:
        start, stop = (float(to_float(evaluate(p))) for p in parts[:2])
        count = evaluate(parts[2])
        if float(count) != int(float(count)) or int(float(count)) < 1:
            raise DiagramError(f"--sweep: the count in {text!r} must be a positive whole number")
        return list(np.linspace(start, stop, int(float(count))))
    if len(parts) == 1:
        return [evaluate(text)]
    raise DiagramError(f"--sweep: expected start:stop:count or [v1, v2, ...], got {text!r}")


def _text(value):
    try:
        return f"{float(value):g}"
    except (TypeError, ValueError):
        return str(value)


def parse_sweeps(specs, grid=True) -> Batch:
    """A :class:`Batch` from ``["block.param=VALUES", ...]``.

    Several sweeps form a grid (every combination); all members are labelled.
    """
    axes = []
    for spec in specs:
        if "=" not in spec:
            raise DiagramError(f"--sweep {spec!r}: expected block.param=VALUES")
        key, _, values = spec.partition("=")
        key = key.strip()
        if "." not in key:
            raise DiagramError(f"--sweep {spec!r}: expected block.param=VALUES")
        axes.append((key, parse_values(values)))
    if not axes:
        return Batch()
    combos = list(itertools.product(*[vals for _, vals in axes])) if grid else list(zip(*[v for _, v in axes]))
    values = {key: [c[i] for c in combos] for i, (key, _) in enumerate(axes)}
    labels = [", ".join(f"{k}={_text(c[i])}" for i, (k, _) in enumerate(axes)) for c in combos]
    return Batch(size=len(combos), values=values, labels=labels)


def read_parameter_sets(path) -> Batch:
    """A :class:`Batch` from a CSV whose header names ``block.param`` columns, one row per member."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise DiagramError(f"{path}: cannot read parameter sets: {exc}") from None
    if len(rows) < 2:
        raise DiagramError(f"{path}: needs a header of block.param names and at least one row")
    header = [h.strip() for h in rows[0]]
    values = {h: [] for h in header}
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise DiagramError(f"{path}:{line}: {len(row)} values for {len(header)} columns")
        for name, cell in zip(header, row):
            try:
                values[name].append(float(to_float(evaluate(cell))))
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
    values = {}
    for key, vals in a.values.items():
        values[key] = [v for v in vals for _ in range(b.size)]
    for key, vals in b.values.items():
        values[key] = [v for _ in range(a.size) for v in vals]
    labels = [f"{la}; {lb}" for la in (a.labels or [""] * a.size) for lb in (b.labels or [""] * b.size)]
    return Batch(size=a.size * b.size, values=values, labels=labels)
