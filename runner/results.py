"""Labelled simulation results, their writers, and streaming to disk during a run.

A :class:`Result` holds the time vector, every recorded signal (shape
``(n_times, batch, width)``), their units, the batch members' parameter values and
metadata (diagram hash, solver, step, versions, wall time, completion status).

A result folder holds one run's consistent set of files:

- ``results.csv`` streamed while the run goes, so that a fault, Ctrl-C, SIGTERM or a full
  disk leaves a valid file holding every complete row computed before it.  It is written
  by default when a row has at most :data:`CSV_AUTO_COLUMNS` signal columns (members x
  elements); wider batches (a 100-gain sweep) skip it unless asked (``csv=True``,
  ``--csv``), since text costs ~3x the npz's size and most of the run's time.  A run
  without CSV checkpoints ``results.npz`` + ``meta.json`` (status ``"running"``) every
  :data:`CHECKPOINT_S` seconds instead, so even a killed process leaves its rows.
- ``results.npz`` and ``meta.json`` written when the run ends, however it ends, each
  through a temporary file renamed into place (never half a file).  ``meta.json`` lists
  the ``files`` written.

:class:`OutputLock` (``DIR/.simwire.lock``, an ``flock``) keeps a second simwire process
from writing into a folder in use; starting a run removes the files simwire owns
(:data:`OWNED_FILES`, ``plot.png`` included) so that nothing of an earlier run survives.
"""

from __future__ import annotations

import errno
import functools
import json
import math
import os
import platform
import tempfile
import threading
import time as _time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DiagramError, SimwireError

try:  # POSIX; elsewhere folders are not locked
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

OWNED_FILES = ("results.csv", "results.npz", "meta.json", "plot.png")
LOCK_FILE = ".simwire.lock"
CSV_AUTO_COLUMNS = 64
CHECKPOINT_S = 30.0  # default seconds between checkpoints; $SIMWIRE_CHECKPOINT_S overrides
MEMBER_PREFIX = "member:"


class OutputPathError(DiagramError):
    """An output folder or file that cannot be created or written (bad input, exit 2)."""


class OutputBusyError(OutputPathError):
    """Another simwire run is writing into the same result folder."""


class ResultWriteError(SimwireError):
    """Writing results failed during a run (a full disk, ...): the run stopped there and
    every complete row before it was kept.  ``error.result`` holds them."""


def os_reason(exc: OSError) -> str:
    """``"No space left on device"`` and the like: the OS's words for ``exc``."""
    return exc.strerror or str(exc) or type(exc).__name__


def column_names(name: str, width: int, batch: int) -> list[str]:
    """CSV column names of one signal: ``rec.y``, ``rec.y[i]``, with ``@k`` per batch member."""
    elems = [name] if width == 1 else [f"{name}[{i}]" for i in range(width)]
    if batch == 1:
        return elems
    return [f"{e}@{k}" for k in range(batch) for e in elems]


def format_rows(table) -> str:
    """CSV lines of a 2-D float table, each value the shortest text that reads back to the
    same double (``repr``: ``0.0002``, not ``0.00020000000000000001``), whole numbers
    without ``.0`` and never ``-0``.

    About as fast as ``np.savetxt(fmt="%.17g")`` (0.8-1.3x on 100k rows):
    ``float.__repr__`` runs in C through ``map``.

    Parameters
    ----------
    table : array_like, shape (rows, columns)

    Returns
    -------
    str
        One line per row, values separated by commas, each line ending in a newline.
    """
    rows = (np.asarray(table, dtype=float) + 0.0).tolist()  # + 0.0 turns -0.0 into 0.0
    text = "".join([",".join(map(repr, row)) + "\n" for row in rows])
    # repr writes a fraction's trailing zero only in "1.0": the cut is exact
    return text.replace(".0,", ",").replace(".0\n", "\n")


def _member_arrays(batch_values: dict) -> dict:
    """``{"member:block.param": array}`` of the batch's parameter values, for the npz."""
    out = {}
    for key, values in (batch_values or {}).items():
        try:
            arr = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            arr = np.asarray([str(v) for v in values])
        out[MEMBER_PREFIX + key] = arr
    return out


def write_npz(file, arrays) -> None:
    """Write ``(name, array)`` pairs as an uncompressed npz, one array at a time.

    The same file as ``np.savez``, without first copying a whole recording into one table.
    """
    with zipfile.ZipFile(file, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, arr in arrays:
            with zf.open(name + ".npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)


def write_atomic(path, write) -> Path:
    """Write ``path`` through a temporary sibling renamed over it: readers see the old
    file or the new one, never half of one.

    Parameters
    ----------
    path : str or Path
    write : callable
        ``write(binary_file)`` fills the temporary file.

    Returns
    -------
    Path
        ``path``; on any failure the temporary file is removed and the error raised.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise
    return path


@dataclass
class Result:
    """Time, named signals (with units), batch values and metadata of one run.

    ``result["rec.y"]`` gives the signal with batch and width axes of length 1 squeezed
    away: shape ``(n,)`` for a scalar signal of a single run, ``(n, batch)`` for a scalar
    signal of a batch, ``(n, batch, width)`` in general.  :meth:`signal` gives the full
    3-D array.  ``batch_values`` maps ``"block.param"`` to one value per member (what
    each member of a sweep, parameter-set file or Monte Carlo sample ran with).
    """

    time: np.ndarray
    signals: dict
    units: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    batch_values: dict = field(default_factory=dict)
    #: a run recorded as statistics (``Model.run(statistics=...)``): its
    #: :class:`simwire.stats.PopulationStatistics` (the result then holds no traces)
    statistics: object = None

    @property
    def names(self) -> list[str]:
        """The recorded signals' names, in column order."""
        return list(self.signals)

    @property
    def batch(self) -> int:
        """How many members the run had."""
        if self.statistics is not None:
            return self.statistics.members
        first = next(iter(self.signals.values()), None)
        return 1 if first is None else first.shape[1]

    @property
    def completed(self) -> bool:
        """Whether the run reached its stop time."""
        return self.meta.get("status") == "completed"

    def signal(self, name: str) -> np.ndarray:
        """The signal as ``(n_times, batch, width)``."""
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no recorded signal '{name}' (recorded: {', '.join(self.signals)})") from None

    def __getitem__(self, name: str) -> np.ndarray:
        data = self.signal(name)
        if data.shape[2] == 1:
            data = data[:, :, 0]
        if data.shape[1] == 1:
            data = data[:, 0]
        return data

    def __contains__(self, name):
        return name in self.signals

    # ------------------------------------------------------------------ writers
    def column_arrays(self):
        """``(column name, 1-D array)`` of every CSV column, in order, without copying."""
        yield "time", self.time
        for name, data in self.signals.items():
            _n, batch, width = data.shape
            cells = ((k, i) for k in range(batch) for i in range(width))
            for col, (k, i) in zip(column_names(name, width, batch), cells):
                yield col, data[:, k, i]

    def columns(self) -> tuple[list[str], np.ndarray]:
        """Column names and the table of :meth:`to_csv` (a copy of every value)."""
        pairs = list(self.column_arrays())
        return [n for n, _ in pairs], np.column_stack([a for _, a in pairs])

    def to_csv(self, path) -> Path:
        """Write ``time`` then one column per recorded element (and batch member)."""
        names, table = self.columns()
        path = Path(path)
        with path.open("w", encoding="utf-8") as f:
            f.write(",".join(names) + "\n")
            f.write(format_rows(table))
        return path

    def to_npz(self, path) -> Path:
        """Write the columns of :meth:`to_csv` as named arrays, and each batch parameter's
        member values as ``member:block.param`` (one row per member)."""
        path = Path(path)
        write_atomic(path, self._write_npz)
        return path

    def _write_npz(self, file):
        write_npz(file, [*self.column_arrays(), *_member_arrays(self.batch_values).items()])

    def to_dict(self) -> dict:
        """Column name -> 1-D array, as in the CSV file."""
        return {name: np.array(col) for name, col in self.column_arrays()}

    def to_pandas(self):
        """The recorded signals as a pandas DataFrame indexed by time.

        The columns are those of ``results.csv`` (:func:`column_names`): ``rec.y`` for a
        scalar, ``rec.y[i]`` per vector element and, for a batch, ``@k`` per member
        (``rec.y@0``, ``rec.y[1]@0``, ...), flat rather than a MultiIndex, so
        ``pandas.read_csv(DIR / "results.csv", index_col="time")`` gives the same frame.
        Pick members with ``df.filter(like="@3")``, or ``df.filter(regex="^rec.y@")`` for one
        signal over the batch.

        Requires pandas (an optional dependency); it is imported here, not by simwire.

        Returns
        -------
        pandas.DataFrame
            Index ``time`` (s); one float column per recorded element and member.
            ``df.attrs["units"]`` maps ``"time"`` and every column to its unit (None when
            unknown); ``df.attrs["batch_values"]`` is :attr:`batch_values` (each batch
            parameter's value per member, member ``k`` at position ``k``).

        Raises
        ------
        ImportError
            pandas is not installed (``pip install pandas``).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            missing = getattr(exc, "name", None) == "pandas"
            raise ImportError("Result.to_pandas() needs pandas, which is not installed: "
                              "pip install pandas") from (None if missing else exc)
        names, units, arrays = [], {"time": "s"}, []
        for name, data in self.signals.items():
            _n, batch, width = data.shape
            cells = ((k, i) for k in range(batch) for i in range(width))
            for col, (k, i) in zip(column_names(name, width, batch), cells):
                names.append(col)
                units[col] = self.units.get(name)
                arrays.append(data[:, k, i])
        table = np.column_stack(arrays) if arrays else np.empty((len(self.time), 0))
        index = pd.Index(np.array(self.time, dtype=float), name="time")
        frame = pd.DataFrame(table, index=index, columns=names)
        frame.attrs["units"] = units
        frame.attrs["batch_values"] = {k: list(v) for k, v in self.batch_values.items()}
        return frame

    @classmethod
    def read(cls, folder) -> "Result":
        """Read a result folder written by ``simwire run``.

        Reads ``meta.json`` and ``results.npz`` (``results.csv`` when a failed write left
        no npz); the batch members' parameter values come back as :attr:`batch_values`.
        A population written in chunks (``DIR/results.zarr``, :mod:`simwire.store`) is
        opened lazily instead: its signals are :class:`simwire.store.MemberMajor` views in
        the usual ``(time, member, element)`` layout (``view.members(a, b)`` reads the
        store's own member-major blocks), see :func:`simwire.store.read_result`.  A run
        recorded as statistics (``statistics.npz``) comes back with no traces and its
        :attr:`statistics`.
        """
        folder = Path(folder)
        store = folder / "results.zarr"
        if store.is_dir() and (not (folder / "meta.json").is_file() or "results.zarr" in
                               json.loads((folder / "meta.json").read_text()).get("files", ["results.zarr"])):
            from .store import read_result  # a population's chunked store, read lazily
            return read_result(folder)
        meta = json.loads((folder / "meta.json").read_text())
        if "statistics.npz" in meta.get("files", []) and "results.npz" not in meta.get("files", []):
            return cls._read_statistics(folder, meta)
        data = _read_columns(folder)
        n = len(data["time"])
        batch = int(meta.get("batch", 1))
        signals = {}
        for name, info in meta.get("signals", {}).items():
            width = int(info["width"])
            cols = column_names(name, width, batch)
            stacked = np.stack([data[c] for c in cols], axis=1) if cols else np.empty((n, 0))
            signals[name] = stacked.reshape(n, batch, width)
        units = {n: i.get("unit") for n, i in meta.get("signals", {}).items()}
        members = {k[len(MEMBER_PREFIX):]: data[k].tolist() for k in data if k.startswith(MEMBER_PREFIX)}
        if not members:
            members = dict(meta.get("members", {}))
        return cls(np.asarray(data["time"]), signals, units, meta, members)

    @classmethod
    def _read_statistics(cls, folder: Path, meta: dict) -> "Result":
        """A run recorded as statistics (``statistics.npz``): no traces, its
        :attr:`statistics` back, the time of its rows from them."""
        from .stats import PopulationStatistics
        with np.load(folder / "statistics.npz") as saved:
            stats = PopulationStatistics.from_arrays(dict(saved))
        time = np.asarray(stats.times) if stats.times is not None else np.arange(stats.rows, dtype=float)
        units = {n: i.get("unit") for n, i in meta.get("signals", {}).items()}
        result = cls(time, {}, units, meta, dict(meta.get("members", {})))
        result.statistics = stats
        return result


    # ------------------------------------------------------------------ plotting
    def plot(self, names=None, file=None, members=None, title=None, overlay=None, metrics=True):
        """Plot recorded signals against time, one axis per signal.

        A recorded reference is drawn dashed over the signal it commands instead of on an
        axis of its own: ``rec.pos_ref`` over ``rec.pos`` (and ``rec.xd`` over ``rec.x``),
        a bare ``rec.reference`` / ``setpoint`` / ``target`` over every other signal of
        its width and unit that is not an error (the full rule is
        :func:`simwire.plotting.reference_pairs`).  When the reference is a step, the
        tracked signal's axis shows its overshoot, rise time 10-90 %, settling time (2 %),
        IAE and steady-state error.  Batch members are labelled by their parameter values
        (a legend up to 10 members, else a colormap with a colorbar of the swept
        parameter); the rules live in :mod:`simwire.plotting`.

        Parameters
        ----------
        names : list of str, optional
            Signals to plot (default: all).
        file : str or Path, optional
            Save the figure there (PNG, SVG, PDF by extension) and close it.
        members : sequence of int, optional
            Batch members to draw (default: all, up to 200 spread over the batch).
        title : str, optional
            Figure title (default: the diagram's name).
        overlay : dict or False, optional
            ``{reference: signal or [signals]}`` to draw references explicitly, False for
            none; default: the naming rule above.
        metrics : bool
            Show step metrics of tracked signals (in a box for a single run, as a table
            in the members' legend for a batch of up to 10).

        Returns
        -------
        matplotlib.figure.Figure

        Notes
        -----
        A run recorded as statistics draws envelopes across the members instead
        (:func:`simwire.plotting.plot_statistics`; ``members``, ``overlay`` and
        ``metrics`` do not apply).
        """
        if self.statistics is not None:  # no traces: the envelopes across the members
            from .plotting import plot_statistics
            return plot_statistics(self, names=names, file=file, title=title)
        from .plotting import plot_result
        return plot_result(self, names=names, file=file, members=members, title=title,
                           overlay=overlay, metrics=metrics)

    def summary(self) -> str:
        """A few lines for the terminal: status, time span, final values."""
        lines = [f"{self.meta.get('diagram', 'diagram')}: {self.meta.get('status', '?')}"
                 f" - {len(self.time)} samples, t = {self.time[0] if len(self.time) else 0:g}"
                 f" .. {self.time[-1] if len(self.time) else 0:g} s, batch {self.batch}, "
                 f"{self.meta.get('solver', '')} h = {self.meta.get('step', 0):g} s, "
                 f"{self.meta.get('wall_time_s', 0):.2f} s wall"
                 + (f" ({self.meta['build_time_s']:.2f} s building the C)" if self.meta.get("build_time_s", 0) >= 0.01
                    else "")]
        for name, data in self.signals.items():
            if not len(data):
                continue
            final = data[-1]
            unit = self.units.get(name) or ""
            if final.size <= 4:
                text = ", ".join(f"{v:.6g}" for v in final.ravel())
            elif np.isfinite(final).any():  # members that failed alone read NaN
                text = f"min {np.nanmin(final):.6g}, max {np.nanmax(final):.6g}"
            else:
                text = "no finite value"
            lines.append(f"  {name}(end) = {text} {unit}".rstrip())
        if self.statistics is not None and len(self.time):
            lines += self._statistics_lines()
        from .failures import summary_lines
        return "\n".join(lines + summary_lines(self.meta))

    def _statistics_lines(self) -> list:
        """The summary of a run recorded as statistics: each signal at the end, across members."""
        lines = []
        for name, _width, _unit in self.statistics.specs:
            table = self.statistics.signal(name)
            unit = self.units.get(name) or ""
            for i in range(table["mean"].shape[1]):
                element = f"[{i}]" if table["mean"].shape[1] > 1 else ""
                lines.append(f"  {name}{element}(end) over {int(table['count'][-1, i])} members: mean "
                             f"{table['mean'][-1, i]:.6g}, std {table['std'][-1, i]:.6g}, min "
                             f"{table['min'][-1, i]:.6g}, max {table['max'][-1, i]:.6g} {unit}".rstrip())
        return lines


def _read_columns(folder: Path) -> dict:
    """Column name -> array from ``results.npz``, else from ``results.csv``."""
    npz = folder / "results.npz"
    if npz.is_file() or not (folder / "results.csv").is_file():
        with np.load(npz) as data:
            return {k: data[k] for k in data.files}
    with (folder / "results.csv").open(encoding="utf-8") as f:
        header = f.readline().strip().split(",")
        table = np.loadtxt(f, delimiter=",", ndmin=2).reshape(-1, len(header))
    return {name: table[:, i] for i, name in enumerate(header)}


def versions() -> dict:
    """Versions of simwire, Python and the numeric libraries (read without importing them)."""
    return dict(_versions())


@functools.lru_cache(maxsize=1)
def _versions() -> tuple:
    """Read once per process: a tuning run asks for them every iteration (7 ms each)."""
    from importlib.metadata import PackageNotFoundError, version
    from . import __version__
    out = {"simwire": __version__, "python": platform.python_version()}
    for package in ("numpy", "scipy", "control", "fmpy", "networkx"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            pass
    return tuple(out.items())


# ------------------------------------------------------------------ result folders
_HELD = {}  # (real folder path, thread id) -> [lock fd, depth]: one lock per folder and thread
_HELD_GUARD = threading.Lock()


class OutputLock:
    """Hold a result folder for one run: create it, check it is writable, and lock it.

    The lock is an ``flock`` on ``DIR/.simwire.lock`` (released by the OS even when the
    process is killed), holding the PID of its owner for the message a second writer
    gets.  Holding is re-entrant within a thread, so the CLI can hold the folder across
    a run and its plot while :meth:`Model.run <simwire.master.Model.run>` holds it too.

    Parameters
    ----------
    folder : str or Path

    Raises
    ------
    OutputPathError
        From :meth:`acquire`: the folder cannot be created or written (names the path and
        the OS's reason).
    OutputBusyError
        From :meth:`acquire`: another process (or thread) holds the folder (names its PID).
    """

    def __init__(self, folder):
        self.folder = Path(folder)
        self._key = None

    def acquire(self) -> "OutputLock":
        """Take the folder (see the class); a second call without release is an error."""
        if self._key is not None:
            raise RuntimeError(f"{self.folder} is already held by this lock")
        key = (os.path.realpath(self.folder), threading.get_ident())
        with _HELD_GUARD:
            if key in _HELD:
                _HELD[key][1] += 1
                self._key = key
                return self
        fd = _lock_folder(self.folder)
        with _HELD_GUARD:
            _HELD[key] = [fd, 1]
        self._key = key
        return self

    def release(self) -> None:
        """Give the folder back (the lock file stays: removing it would race a waiter)."""
        key, self._key = self._key, None
        if key is None:
            return
        with _HELD_GUARD:
            held = _HELD[key]
            held[1] -= 1
            if held[1]:
                return
            del _HELD[key]
        os.close(held[0])  # closing the descriptor drops the flock

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False


def _lock_folder(folder: Path) -> int:
    """Create ``folder``, lock ``folder/.simwire.lock``, prove the folder writable; the fd."""
    if folder.exists() and not folder.is_dir():
        raise OutputPathError(f"output folder {folder}: it is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputPathError(f"output folder {folder}: cannot write there: {os_reason(exc)}") from None
    try:
        _flock(fd, folder)
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()}\n".encode())
        probe, name = tempfile.mkstemp(dir=folder, prefix=".simwire-probe-")
        os.close(probe)
        os.unlink(name)
    except OSError as exc:
        os.close(fd)
        raise OutputPathError(f"output folder {folder}: cannot write there: {os_reason(exc)}") from None
    except BaseException:
        os.close(fd)
        raise
    return fd


def _flock(fd: int, folder: Path) -> None:
    if fcntl is None:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.lseek(fd, 0, os.SEEK_SET)
        holder = os.read(fd, 32).decode(errors="replace").strip()
        raise OutputBusyError(
            f"output folder {folder} is in use by another simwire run"
            f"{f' (PID {holder})' if holder else ''}; wait for it to end or write elsewhere (-o DIR)") from None
    except OSError as exc:  # a file system without locks (some network mounts): run unlocked
        if exc.errno not in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
            raise


def _checkpoint_seconds() -> float:
    text = os.environ.get("SIMWIRE_CHECKPOINT_S")
    if text is None:
        return CHECKPOINT_S
    try:
        seconds = float(text)
    except ValueError:
        seconds = float("nan")
    if not seconds >= 0:  # nan too; inf means never
        raise DiagramError(f"SIMWIRE_CHECKPOINT_S={text!r}: expected a number of seconds >= 0 (inf: never)")
    return seconds


def clear_outputs(folder: Path) -> None:
    """Remove the files an earlier run left in ``folder`` (:data:`OWNED_FILES` and
    temporary files), so that the folder never mixes two runs.  Folders are left alone.

    Raises
    ------
    OutputPathError
        A file that cannot be removed (named, with the OS's reason).
    """
    stale = [folder / name for name in OWNED_FILES] + list(folder.glob(".*.tmp-*"))
    for path in stale:
        if path.is_symlink() or path.is_file():
            try:
                path.unlink()
            except OSError as exc:
                raise OutputPathError(f"cannot remove the earlier run's {path}: {os_reason(exc)}") from None


def record_file(folder, name: str) -> list:
    """Add ``name`` (written after the run, e.g. ``plot.png``) to ``meta.json``'s files.

    Parameters
    ----------
    folder : str or Path
        A result folder holding ``meta.json``.
    name : str
        The file's name inside it.

    Returns
    -------
    list of str
        ``meta.json``'s files now.
    """
    path = Path(folder) / "meta.json"
    meta = json.loads(path.read_text())
    if name not in meta.setdefault("files", []):
        meta["files"] = [f for f in meta["files"] if f != "meta.json"] + [name, "meta.json"]
        write_meta_file(path, meta)
    return meta["files"]


def write_meta_file(path, meta: dict) -> None:
    """``meta`` as indented JSON at ``path``, renamed into place (:func:`write_atomic`)."""
    text = (json.dumps(meta, indent=2, default=_jsonable) + "\n").encode()
    write_atomic(path, lambda f: f.write(text))


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def json_value(obj):
    """A JSON-able copy of ``obj`` (strict JSON: ``allow_nan=False`` takes it).

    Dicts (keys as text), lists, tuples and numpy arrays recursively; numpy scalars as
    Python numbers; NaN and infinities as None (JSON has neither); complex numbers as
    ``[re, im]``; paths and anything else as text.  The one conversion the population
    store, the workbench's answers and its analysis share.
    """
    if isinstance(obj, dict):
        return {str(k): json_value(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_value(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if obj.ndim == 0:
            return json_value(obj.item())
        if obj.dtype.kind in "biuf":
            flat = obj.astype(float) if obj.dtype.kind == "f" else obj
            if obj.dtype.kind != "f" or np.isfinite(flat).all():
                return flat.tolist()
            out = flat.astype(object)
            out[~np.isfinite(flat)] = None
            return out.tolist()
        return [json_value(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, (complex, np.complexfloating)):
        return [json_value(obj.real), json_value(obj.imag)]
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


#: seconds between the calls of a run's monitor (``Model.run(monitor=...)``)
MONITOR_S = 0.2


class ResultStream:
    """Recorded rows in one preallocated array, streamed to a result folder while running.

    Every ``chunk`` rows go to ``results.csv`` (or, without CSV, to a checkpoint of
    ``results.npz`` and ``meta.json`` every ``checkpoint_s`` seconds); :meth:`close`
    writes the rest.  A write failure (a full disk) cuts ``results.csv`` back to its last
    complete row and raises :class:`ResultWriteError`; the stream then writes no more
    rows, and :meth:`close` still tries ``results.npz`` and ``meta.json``.

    Parameters
    ----------
    signals : list of (name, width, unit)
        What is recorded, in column order.
    batch : int
    rows : int
        How many rows the run records at most.
    out_dir : Path or None
        The result folder: created, checked and locked (:class:`OutputLock`) here, the
        earlier run's files removed; None keeps everything in memory only.
    chunk : int
        Rows per flush to disk.
    csv : bool or None
        Stream ``results.csv``; None (default) when a row has at most
        :data:`CSV_AUTO_COLUMNS` signal columns (``batch * width``).
    meta, batch_values : dict, optional
        What a checkpoint writes beside the rows.
    times : numpy.ndarray, optional
        The time of every row the run can record (at least ``rows``), read-only: the
        engines then write the signal rows only.  The master passes its grid, shared by
        every run of a model, so a run touches no fresh memory for its times (for a long
        run that is as much memory as one recorded signal).  None: a writable
        :attr:`tbuf` the caller fills.
    checkpoint_s : float, optional
        Seconds between checkpoints of a run without CSV (default :data:`CHECKPOINT_S`,
        ``$SIMWIRE_CHECKPOINT_S``); a checkpoint that takes long spaces them further.

    Raises
    ------
    OutputPathError
        The folder cannot be created or written, or another run holds it.
    """

    def __init__(self, signals, batch, rows, out_dir=None, chunk=2048, csv=None, meta=None,
                 batch_values=None, checkpoint_s=None, times=None):
        self.specs = list(signals)
        self.batch = batch
        self.width = sum(w for _, w, _ in self.specs)
        self.chunk = chunk
        self.buf, self.tbuf = self._allocate(rows, times)
        self.fill = 0
        self.flushed = 0
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.streaming = self.out_dir is not None
        self.write_csv = batch * self.width <= CSV_AUTO_COLUMNS if csv is None else bool(csv)
        self.meta, self.batch_values = dict(meta or {}), batch_values or {}
        self.checkpoint_s = _checkpoint_seconds() if checkpoint_s is None else float(checkpoint_s)
        self.csv = None
        self.csv_bytes = 0  # the end of the last complete row on disk
        self.write_error = None
        #: member -> the first row it has no values for (a member failed alone:
        #: :meth:`mark_failed`); its rows from there on read NaN
        self.failed = {}
        self._monitor = None  # :meth:`monitor`
        self._lock = None
        if self.streaming:
            self._lock = OutputLock(self.out_dir).acquire()
            try:
                self._start()
            except BaseException:
                self._release()
                raise

    def _allocate(self, rows, times):
        """``(buf, tbuf)``: the row buffer the engines write and the row times."""
        tbuf = np.empty(rows) if times is None else times[:rows]
        return np.empty((rows, self.batch, self.width)), tbuf

    @property
    def csv_path(self) -> Path:
        return self.out_dir / "results.csv"

    def _start(self):
        clear_outputs(self.out_dir)
        self._next_checkpoint = _time.perf_counter() + self.checkpoint_s
        if not self.write_csv:
            return
        names = ["time"]
        for name, width, _ in self.specs:
            names += column_names(name, width, self.batch)
        try:
            self.csv = open(self.csv_path, "wb", buffering=0)
            self._write_bytes((",".join(names) + "\n").encode())
        except OSError as exc:
            if self.csv is not None:
                self._close_csv()
            raise OutputPathError(f"cannot write {self.csv_path}: {os_reason(exc)}") from None
        self.csv_bytes = self.csv.tell()

    def row(self, i: int) -> np.ndarray:
        """The ``(batch, width)`` row ``i`` for the Python engine to fill."""
        return self.buf[i]

    def reserve(self, first: int, end: int) -> int:
        """The address the native engine writes rows ``first .. end - 1`` at: row ``r``
        at ``address + r * batch * width`` doubles (here :attr:`buf` holds every row)."""
        return self.buf.ctypes.data

    def mark_failed(self, member: int, row: int) -> None:
        """Member ``member`` failed alone: it has no values from row ``row`` on (NaN)."""
        self.failed[int(member)] = min(int(row), self.failed.get(int(member), int(row)))

    def _blank_failed(self, lo: int, hi: int) -> None:
        """NaN in the rows ``lo .. hi - 1`` of every failed member from its failure on
        (the native engine writes nothing there)."""
        for member, row in self.failed.items():
            if max(lo, row) < hi:
                self.buf[max(lo, row):hi, member] = np.nan

    def monitor(self, callback, every_s: float | None = None) -> None:
        """Call ``callback(result)`` with the rows recorded so far (:meth:`result`: views,
        no copy) about every ``every_s`` seconds (default :data:`MONITOR_S`) while the run
        goes, the first time as soon as there are rows."""
        self._monitor, self._monitor_next = callback, 0.0
        self._monitor_s = float(MONITOR_S if every_s is None else every_s)

    def _watch(self):
        if _time.perf_counter() >= self._monitor_next:
            self._monitor_next = _time.perf_counter() + self._monitor_s
            self._monitor(self.result(self.meta, self.batch_values))

    def commit(self):
        """The row at ``fill`` is complete."""
        self.fill += 1
        if self.streaming and self.fill - self.flushed >= self.chunk:
            self.flush()
        if self._monitor is not None and not self.fill & 63:  # the clock, every 64 rows
            self._watch()

    def advance(self, fill):
        """Rows up to ``fill`` were written into :attr:`buf` / :attr:`tbuf` directly (the
        native engine); stream the completed chunks."""
        self.fill = max(self.fill, int(fill))
        if self.streaming and self.fill - self.flushed >= self.chunk:
            self.flush()
        if self._monitor is not None:
            self._watch()

    def flush(self):
        """Stream the rows completed since the last flush (without CSV: checkpoint if due).

        Raises
        ------
        ResultWriteError
            The disk refused them; the CSV keeps every complete row before.
        """
        if not self.streaming or self.fill == self.flushed or self.write_error is not None:
            return
        if self.csv is not None:
            self._append_rows()
        elif not self.write_csv and _time.perf_counter() >= self._next_checkpoint:
            self._checkpoint()
        self.flushed = self.fill

    def _append_rows(self):
        t = self.tbuf[self.flushed:self.fill]
        self._blank_failed(self.flushed, self.fill)
        data = self.buf[self.flushed:self.fill]
        text = format_rows(np.hstack([t[:, None], self._member_major(data)])).encode()
        try:
            self._write_bytes(text)
        except BaseException as exc:
            # a Ctrl-C or a full disk inside the write: no torn row stays in the file
            self._rewind()
            if isinstance(exc, OSError):
                raise self._write_failed(exc, "results.csv") from exc
            raise
        self.csv_bytes += len(text)

    def _write_bytes(self, data: bytes):
        """Append all of ``data`` to ``results.csv`` (the file's one write path)."""
        view = memoryview(data)
        while view:
            view = view[self.csv.write(view):]

    def _rewind(self):
        try:
            self.csv.truncate(self.csv_bytes)
            self.csv.seek(self.csv_bytes)
        except OSError:  # nothing better to do: the next reader sees the torn row
            pass

    def _write_failed(self, exc: OSError, name: str) -> ResultWriteError:
        """Stop streaming after a failed write; the error the run stops with."""
        if self.csv is not None:
            self._close_csv()
        kept = self.flushed if self.write_csv else 0
        upto = f" up to t = {self.tbuf[kept - 1]:.10g} s" if kept else ""
        note = f"; results.csv keeps the {kept} complete rows{upto}" if kept else ""
        self.write_error = ResultWriteError(f"cannot write {self.out_dir / name}: {os_reason(exc)}{note}")
        return self.write_error

    def _close_csv(self):
        try:
            self.csv.close()
        except OSError:
            pass
        self.csv = None

    def _checkpoint(self):
        started = _time.perf_counter()
        meta = dict(self.meta, status="running", reason="a checkpoint: the run had not ended",
                    rows_recorded=self.fill, t_end=float(self.tbuf[self.fill - 1]))
        try:
            write_atomic(self.out_dir / "results.npz", self.result(meta, self.batch_values)._write_npz)
            self._write_meta(meta, ["results.npz"])
        except OSError as exc:
            raise self._write_failed(exc, "results.npz") from exc
        took = _time.perf_counter() - started
        self._next_checkpoint = _time.perf_counter() + max(self.checkpoint_s, 10 * took)

    def _member_major(self, data):
        """Reorder ``(n, batch, width)`` into the CSV's per-signal, per-member columns."""
        n = data.shape[0]
        parts, start = [], 0
        for _, width, _ in self.specs:
            parts.append(data[:, :, start:start + width].reshape(n, self.batch * width))
            start += width
        return np.hstack(parts) if parts else np.empty((n, 0))

    def result(self, meta, batch_values=None) -> Result:
        """The rows recorded so far as a :class:`Result` (views, no copy, no I/O)."""
        self._blank_failed(0, self.fill)
        time, data = self.tbuf[:self.fill], self.buf[:self.fill]
        signals, units, start = {}, {}, 0
        for name, width, unit in self.specs:
            signals[name] = data[:, :, start:start + width]
            units[name] = unit
            start += width
        return Result(time, signals, units, meta, batch_values or {})

    def _write_meta(self, meta, files):
        """``meta.json`` describing the signals and the ``files`` written (renamed into place)."""
        meta["signals"] = {n: {"width": int(w), "unit": u} for n, w, u in self.specs}
        meta["batch"] = self.batch
        meta["files"] = list(files) + ["meta.json"]
        write_meta_file(self.out_dir / "meta.json", meta)

    def close(self, meta, batch_values=None) -> Result:
        """Write the last rows, then ``results.npz`` and ``meta.json``; give the :class:`Result`.

        A write that fails here or earlier makes a completed run's status ``"failed"``
        with the reason; the error is left in :attr:`write_error` for the caller to raise.
        The folder's lock is released however this ends.
        """
        try:
            if self.csv is not None:
                try:
                    self.flush()
                except ResultWriteError:
                    pass
                if self.csv is not None:
                    self._close_csv()
            result = self.result(meta, batch_values)
            if self.streaming:
                result.meta = self._finish(dict(meta), result)
            return result
        finally:
            self._release()

    def _finish(self, meta, result) -> dict:
        files = ["results.csv"] if self.write_csv and self.csv_path.is_file() else []
        for name, write in self._final_files(result):
            try:
                write_atomic(self.out_dir / name, write)
                files.append(name)
            except OSError as exc:
                if self.write_error is None:
                    self._write_failed(exc, name)
        if self.write_error is not None and meta.get("status") == "completed":
            meta.update(status="failed", reason=str(self.write_error))
        try:
            self._write_meta(meta, files)
        except OSError as exc:
            if self.write_error is None:
                self._write_failed(exc, "meta.json")
        return meta

    def _final_files(self, result) -> list:
        """``[(file name, write(binary file))]`` written when the run ends."""
        return [("results.npz", result._write_npz)]

    def _release(self):
        if self._lock is not None:
            self._lock.release()
            self._lock = None
