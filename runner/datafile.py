"""Reading numeric columns of CSV data files (tables, gait recordings, parameter values)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .errors import DiagramError


def read_columns(path: Path, wanted: list) -> tuple[dict, list]:
    """Numeric columns ``wanted`` of CSV file ``path`` by name, and each row's line number.

    Raises
    ------
    DiagramError
        For a missing column (listing the available ones), a non-numeric cell
        (naming file:line:column) or fewer than two data rows.
    """
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            rows = list(_rows(csv.reader(handle)))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DiagramError(f"{path}: cannot read the file ({exc})") from None
    if not rows:
        raise DiagramError(f"{path}: the file is empty (expected a header row)")
    header = [h.strip() for h in rows[0][1]]
    missing = [c for c in wanted if c not in header]
    if missing:
        raise DiagramError(f"{path}: no column {', '.join(repr(c) for c in missing)}; "
                           f"available columns: {', '.join(header)}")
    data = {c: np.empty(len(rows) - 1) for c in wanted}
    for k, (line, r) in enumerate(rows[1:]):
        for c in wanted:
            j = header.index(c)
            cell = r[j].strip() if j < len(r) else ""
            try:
                data[c][k] = float(cell)
            except ValueError:
                data[c][k] = np.nan
            if not np.isfinite(data[c][k]):
                raise DiagramError(f"{path}:{line}: column '{c}': cannot read {cell!r} "
                                   f"as a finite number")
    if len(rows) < 3:
        raise DiagramError(f"{path}: needs at least two data rows, found {len(rows) - 1}")
    return data, [line for line, _ in rows[1:]]


def _rows(reader):
    """Non-blank rows of a CSV reader with their 1-based line numbers."""
    for r in reader:
        if any(cell.strip() for cell in r):
            yield reader.line_num, r


def data_value(spec: dict, base_dir) -> float:
    """The number a ``{data: FILE, column: NAME, row: N}`` parameter value stands for.

    ``row`` counts data rows from 1 (the first row under the header), so that a diagram
    can start from a recording's first frame without copying its numbers.  The file is
    found like any data file: next to the diagram, then along ``SIMWIRE_DATA_PATH``.
    """
    from .block import resolve_data_file
    unknown = set(spec) - {"data", "column", "row"}
    if unknown or "column" not in spec:
        raise DiagramError("a data value is {data: FILE, column: NAME, row: N}"
                           + (f"; unknown key(s) {', '.join(sorted(map(str, unknown)))}" if unknown else ""))
    row = spec.get("row", 1)
    if isinstance(row, bool) or not isinstance(row, int) or row < 1:
        raise DiagramError(f"data value: row must be a whole number >= 1, got {row!r}")
    path = resolve_data_file(str(spec["data"]), base_dir)
    values, _lines = read_columns(path, [str(spec["column"])])
    column = values[str(spec["column"])]
    if row > len(column):
        raise DiagramError(f"{path}: row {row} asked for, but the file has {len(column)} data rows")
    return float(column[row - 1])
