"""Finding and reading the CSV data files of a diagram (tables, gait recordings, parameter values).

Where data may come from
------------------------
A data file is looked up next to the diagram (its folder and sub-folders), then in the
folders of ``SIMWIRE_DATA_PATH`` (separated by ``:``).  A name that leaves those folders --
a relative path whose ``..`` climbs out, a link pointing out, an absolute path elsewhere --
is refused, so that a diagram from somewhere else cannot make simwire read (and quote in an
error) any file of the machine.  To read files elsewhere, list their folder in
``SIMWIRE_DATA_PATH``, or set ``SIMWIRE_DATA_ANYWHERE=1`` to lift the restriction.

Error messages name files, lines and columns but never quote a file's content: the column
names are listed only when the file parses as a CSV table, and a bad cell is described
("empty", "not a number") rather than shown.
"""

from __future__ import annotations

import csv
import os
import re
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

import numpy as np

from .errors import DiagramError

ANYWHERE_ENV = "SIMWIRE_DATA_ANYWHERE"
WINTER_SOURCE = ("Winter's gait tables are not shipped with simwire: they are the Appendix A tables of "
                 "D. A. Winter, Biomechanics and Motor Control of Human Movement (4th ed., Wiley 2009); "
                 "README.md, Gait data, says where to get them as CSV")
# A header cell that is a column name: starts with a letter or _, no ':' '$' '=' or quotes.
_NAME = re.compile(r"[^\W\d][\w .\-()\[\]/%#°^*+]{0,79}")
# Cells that say "no value"; quoting one of these in an error reveals nothing of the file.
_MISSING_MARKERS = {"na", "n/a", "nan", "null", "none", "-", "--", "?", "inf", "-inf", "+inf", "infinity"}


# ----------------------------------------------------------------------------- finding files
#: the lists of the active :func:`recording_files` blocks (this thread's / task's context)
_RECORDERS: ContextVar[tuple] = ContextVar("simwire_data_file_recorders", default=())


@contextmanager
def recording_files():
    """Record every file :func:`resolve_data_file` finds while the block runs.

    Yields a list that fills with ``(name, base_dir, path)``: the name as the diagram gave
    it, the folder it was looked up from (the diagram's, or None) and the file found.
    Every file a diagram reads by name goes through :func:`resolve_data_file` (data
    tables and ``{data: ...}`` values, and through :meth:`simwire.block.Block.resolve_file`
    FMU archives and robot model files), so loading and compiling a diagram inside this
    block lists them all; the YAML files themselves are ``Diagram.sources``.
    :mod:`simwire.population` uses it to ship a diagram with its files to Dask workers.
    Blocks nest, and each thread (each ``contextvars`` context) records its own.
    """
    seen: list = []
    token = _RECORDERS.set(_RECORDERS.get() + (seen,))
    try:
        yield seen
    finally:
        _RECORDERS.reset(token)


def data_folders() -> list[Path]:
    """The folders of ``SIMWIRE_DATA_PATH``, in order (empty entries skipped)."""
    raw = os.environ.get("SIMWIRE_DATA_PATH", "")
    return [Path(p).expanduser() for p in raw.split(os.pathsep) if p]


def resolve_data_file(name: str, base_dir: Path | None, *, confine: bool = True) -> Path:
    """The data file ``name``: next to the diagram (``base_dir``), then along ``SIMWIRE_DATA_PATH``.

    Parameters
    ----------
    name : str
        File name as the diagram gives it, relative (the usual case) or absolute.
    base_dir : Path or None
        The diagram's folder (None: only ``SIMWIRE_DATA_PATH``).
    confine : bool
        Refuse a file outside ``base_dir`` and the ``SIMWIRE_DATA_PATH`` folders (the
        module docstring says why), unless ``SIMWIRE_DATA_ANYWHERE=1``.

    Returns
    -------
    Path
        The file (resolved for a relative name, as given for an absolute one).

    Raises
    ------
    DiagramError
        The file is in none of the folders (each searched folder is named, with how to set
        ``SIMWIRE_DATA_PATH``), or it lies outside them.
    """
    if "\0" in name or len(name) > 4096:
        raise DiagramError(f"data file name {name[:80]!r} is not a usable file name")
    path = Path(name).expanduser()
    roots = ([Path(base_dir)] if base_dir else []) + data_folders()
    confine = confine and os.environ.get(ANYWHERE_ENV, "") not in ("1", "yes", "true")
    candidates = [path] if path.is_absolute() else [root / path for root in roots]
    outside = None
    for candidate in candidates:
        resolved = _resolved(candidate)
        if resolved is None:
            continue
        if confine and not _inside(resolved, roots):
            outside = outside or resolved      # checked before existence: no probing outside
            continue
        if _is_file(candidate):
            found = candidate if path.is_absolute() else resolved
            for seen in _RECORDERS.get():  # recording_files(): who asked for what, found where
                seen.append((name, None if base_dir is None else Path(base_dir), found))
            return found
    if outside is not None:
        raise DiagramError(_outside_message(name, outside, base_dir))
    raise DiagramError(_not_found_message(name, base_dir, path.is_absolute()))


def _resolved(path: Path) -> Path | None:
    try:
        return path.resolve()
    except (OSError, RuntimeError, ValueError):  # a link loop or a name the system refuses
        return None


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def _inside(path: Path, roots) -> bool:
    """True when ``path`` (resolved) lies in one of the ``roots`` (resolved here)."""
    for root in roots:
        real = _resolved(root)
        if real is not None and path.is_relative_to(real):
            return True
    return False


def _where_searched(base_dir) -> str:
    here = f"{base_dir} (the diagram's folder)" if base_dir else ""
    folders = data_folders()
    along = (f"SIMWIRE_DATA_PATH: {', '.join(map(str, folders))}" if folders
             else "SIMWIRE_DATA_PATH (not set)")
    return f"{here} and {along}" if here else along


def _not_found_message(name, base_dir, absolute) -> str:
    how = f"set SIMWIRE_DATA_PATH to the folder holding it (several separated by '{os.pathsep}')"
    if absolute:
        text = f"data file '{name}' not found"
    elif base_dir or data_folders():
        text = f"data file '{name}' not found; searched {_where_searched(base_dir)}: put it there or {how}"
    else:
        text = f"data file '{name}' not found: no folder to search, SIMWIRE_DATA_PATH is not set; {how}"
    if Path(name).name.startswith("winter_"):
        text += f". {WINTER_SOURCE}"
    return text


def _outside_message(name, resolved, base_dir) -> str:
    return (f"data file '{name}' is {resolved}, outside the folders data may come from "
            f"({_where_searched(base_dir)}); list its folder in SIMWIRE_DATA_PATH, or set "
            f"{ANYWHERE_ENV}=1 to allow files anywhere")


# ----------------------------------------------------------------------------- reading
def read_columns(path: Path, wanted: list) -> tuple[dict, list]:
    """Numeric columns ``wanted`` of CSV file ``path`` by name, and each row's line number.

    Raises
    ------
    DiagramError
        For a missing column (listing the available ones if the file is a CSV table), a
        non-numeric cell (naming file:line:column) or fewer than two data rows.  No
        message quotes the file's content.
    """
    rows = _read_rows(path)
    if not rows:
        raise DiagramError(f"{path}: the file is empty (expected a header row)")
    header = [h.strip() for h in rows[0][1]]
    missing = [c for c in wanted if c not in header]
    if missing:
        raise DiagramError(f"{path}: no column {', '.join(repr(c) for c in missing)}; {_columns_text(header, rows)}")
    data = {c: np.empty(len(rows) - 1) for c in wanted}
    for k, (line, r) in enumerate(rows[1:]):
        for c in wanted:
            j = header.index(c)
            data[c][k] = _number(r[j].strip() if j < len(r) else "", f"{path}:{line}: column '{c}'")
    if len(rows) < 3:
        raise DiagramError(f"{path}: needs at least two data rows, found {len(rows) - 1}")
    return data, [line for line, _ in rows[1:]]


def _read_rows(path) -> list:
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            return list(_rows(csv.reader(handle)))
    except UnicodeDecodeError:   # its message quotes bytes of the file
        raise DiagramError(f"{path}: cannot read the file: it is not UTF-8 text (a binary file?)") from None
    except (OSError, csv.Error) as exc:
        raise DiagramError(f"{path}: cannot read the file ({exc})") from None


def _rows(reader):
    """Non-blank rows of a CSV reader with their 1-based line numbers."""
    for r in reader:
        if any(cell.strip() for cell in r):
            yield reader.line_num, r


def _columns_text(header, rows) -> str:
    """The available columns, or why they are not shown (the file is not a CSV table)."""
    table = all(_NAME.fullmatch(h) for h in header) and all(len(r) == len(header) for _, r in rows)
    if table:
        return f"available columns: {', '.join(header)}"
    return ("the file does not parse as a CSV table (a header row of column names, every row as "
            "wide), so its content is not shown")


def _number(cell: str, where: str) -> float:
    """``cell`` as a finite float; the error describes the cell without quoting data."""
    try:
        value = float(cell)
    except ValueError:
        value = np.nan
    if np.isfinite(value):
        return value
    if not cell:
        what = "the cell is empty"
    elif cell.lower() in _MISSING_MARKERS:
        what = f"cannot read {cell!r}"
    else:
        what = f"a non-numeric cell ({len(cell)} characters, not shown)"
    raise DiagramError(f"{where}: {what}; expected a finite number")


def data_value(spec: dict, base_dir) -> float:
    """The number a ``{data: FILE, column: NAME, row: N}`` parameter value stands for.

    ``row`` counts data rows from 1 (the first row under the header), so that a diagram
    can start from a recording's first frame without copying its numbers.  The file is
    found like any data file: next to the diagram, then along ``SIMWIRE_DATA_PATH``, and
    must lie in one of those folders (:func:`resolve_data_file`).
    """
    unknown = set(spec) - {"data", "column", "row"}
    missing = [key for key in ("data", "column") if key not in spec]
    if unknown or missing:
        raise DiagramError("a data value is {data: FILE, column: NAME, row: N}"
                           + (f"; unknown key(s) {', '.join(sorted(map(str, unknown)))}" if unknown else "")
                           + (f"; missing {' and '.join(missing)}" if missing else ""))
    row = spec.get("row", 1)
    if isinstance(row, bool) or not isinstance(row, int) or row < 1:
        raise DiagramError(f"data value: row must be a whole number >= 1, got {row!r}")
    path = resolve_data_file(str(spec["data"]), base_dir)
    values, _lines = read_columns(path, [str(spec["column"])])
    column = values[str(spec["column"])]
    if row > len(column):
        raise DiagramError(f"{path}: row {row} asked for, but the file has {len(column)} data rows")
    return float(column[row - 1])
