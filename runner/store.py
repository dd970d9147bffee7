"""The chunked results store of a population: ``DIR/results.zarr``.

A population (sweep, parameter sets, Monte Carlo) run by :mod:`simwire.population` writes
its traces chunk by chunk into one Zarr store (format 2, readable by zarr 2.18+ and 3.x)
instead of one CSV.  The layout is xarray's (every array carries ``_ARRAY_DIMENSIONS``),
so ``xarray.open_zarr(DIR / "results.zarr")`` opens it as a Dataset:

============================ ================================ ==========================================
array                        dimensions                       what
============================ ================================ ==========================================
``time``                     ``time``                         the recorded times (s)
``member``                   ``member``                       member index 0 .. N-1
``<signal>`` (``rec.angle``) ``member, time, <signal>.element`` the recorded values, NaN where not written
``<block.param>``            ``member`` (or ``member, <p>.k``) each member's parameter value (a coordinate)
``done``                     ``member``                       the member's chunk has been written
``failed``                   ``member``                       the member failed alone (see ``failures``)
``failure_time``             ``member``                       when it failed (s), NaN otherwise
``statistics/<key>``         (as given)                       the population statistics, merged so far
============================ ================================ ==========================================

The root attributes hold ``meta`` (what ``meta.json`` holds), ``status`` (``running``,
``completed``, ``interrupted``, ``failed``), ``reason``, ``chunks_done`` (``[member0,
size]`` of every written chunk), ``members_done``, ``members_failed`` and ``failures``
(``{"member", "time", "block", "port", "reason", "parameters"}`` each).  Every signal is
chunked by the population's member chunks (and in time, so that no Zarr chunk passes
~64 MB), so each finished population chunk fills whole Zarr chunks: only the client
process writes (workers send their chunk back), one chunk at a time, so no locking is
needed, and after each chunk the attributes and the consolidated metadata are brought up
to date -- an interrupted or failed run leaves a valid store with every finished chunk.

Reading: :func:`open_population` (the zarr group), :func:`read_result` (a
:class:`simwire.results.Result` whose signals are lazy :class:`MemberMajor` views;
``Result.read(DIR)`` calls it when ``DIR/results.zarr`` exists).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .extras import require
from .results import json_value

#: the store's folder name inside a run's output folder
STORE_NAME = "results.zarr"
#: the largest Zarr chunk of a signal, bytes (uncompressed): longer runs chunk time too
MAX_CHUNK_BYTES = 64 * 2**20
#: layout version in the root attributes
STORE_VERSION = 1


def _zarr():
    return require("zarr", "the population results store results.zarr")


def _create(group, name, shape, chunks, dtype, dims, fill=None, **attrs):
    """An array in ``group`` (zarr 3 ``create_array`` or zarr 2 ``create_dataset``) with
    xarray's dimension names and ``attrs``."""
    kwargs = dict(shape=tuple(int(s) for s in shape), chunks=tuple(max(1, int(c)) for c in chunks),
                  dtype=dtype, fill_value=fill)
    make = getattr(group, "create_array", None)
    array = make(name, **kwargs) if make is not None else group.create_dataset(name, **kwargs)
    array.attrs.update({"_ARRAY_DIMENSIONS": list(dims), **attrs})
    return array


def numeric_values(values) -> np.ndarray | None:
    """Member values of one batch parameter as a float array ``(N,)`` or ``(N, k)``, or
    None when they are not numbers (texts, ragged lists)."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        from .expr import evaluate, to_float
        try:
            arr = np.asarray([to_float(evaluate(v)) if isinstance(v, str) else v for v in values], dtype=float)
        except Exception:  # noqa: BLE001 - not numbers: kept in the attributes only
            return None
    if arr.ndim > 2:
        arr = arr.reshape(arr.shape[0], -1)
    return arr


class PopulationStore:
    """A ``results.zarr`` being written, chunk by chunk (see the module docstring).

    Parameters
    ----------
    path : Path
        The store's folder (``DIR/results.zarr``); an existing one is replaced.
    members : int
        Population size N.
    time : array (T,)
        The recorded times.
    signals : list of (name, width, unit)
        The recorded signals; empty for a statistics-only run.
    chunk : int
        Members per population chunk (the member chunking of every signal).
    parameters : dict
        ``{"block.param": [N values]}``: the coordinates.
    meta : dict
        The run's metadata (attribute ``meta``).
    """

    def __init__(self, path, members, time, signals, chunk, parameters=None, meta=None):
        zarr = _zarr()
        self.path = Path(path)
        if self.path.exists():
            import shutil
            shutil.rmtree(self.path)
        self.members, self.chunk = int(members), max(1, int(chunk))
        self.signals = [(str(n), int(w), u) for n, w, u in signals]
        self.root = root = zarr.open_group(str(self.path), mode="w", zarr_format=2)
        time = np.asarray(time, dtype=float)
        n_time = len(time)
        _create(root, "time", (n_time,), (max(1, n_time),), "f8", ["time"], unit="s")[:] = time
        _create(root, "member", (self.members,), (self.members,), "i8", ["member"])[:] = np.arange(self.members)
        self.coordinates, self.parameter_keys = [], []
        self.parameters_given = list(parameters or {})
        names = {n for n, _w, _u in self.signals}
        for key, values in (parameters or {}).items():
            arr = numeric_values(values)
            if arr is None or len(arr) != self.members:
                continue
            name = key if key not in names and key not in ("time", "member") else f"param:{key}"
            dims = ["member"] if arr.ndim == 1 else ["member", f"{name}.k"]
            _create(root, name, arr.shape, arr.shape, "f8", dims, parameter=key)[:] = arr
            self.parameter_keys.append(key)
            self.coordinates.append(name)
        for name, fill, dtype in (("done", False, "bool"), ("failed", False, "bool"),
                                  ("failure_time", np.nan, "f8")):  # written whole: no fill value
            _create(root, name, (self.members,), (self.members,), dtype, ["member"])[:] = fill
        self.coordinates += ["done", "failed", "failure_time"]
        for name, width, unit in self.signals:
            per_member = 8 * max(1, n_time) * width
            time_chunk = n_time if self.chunk * per_member <= MAX_CHUNK_BYTES else \
                max(1, MAX_CHUNK_BYTES // (8 * width * self.chunk))
            array = _create(root, name, (self.members, n_time, width), (self.chunk, max(1, time_chunk), width),
                            "f8", ["member", "time", f"{name}.element"], np.nan,
                            unit=unit or "", coordinates=" ".join(self.coordinates))
        self.chunks_done, self.failures = [], []
        self.status, self.reason = "running", None
        self.meta = self._attrs_meta(meta)
        self.statistics_keys = []
        self._flush_attrs()

    # ------------------------------------------------------------------ writing
    def write_chunk(self, member0, size, traces=None, failures=(), statistics=None) -> None:
        """Write one finished chunk: members ``member0 .. member0 + size - 1``.

        ``traces`` maps signal names to ``(T, size, width)`` arrays (the Result layout);
        ``failures`` lists the chunk's failed members (global indices);
        ``statistics`` is the population's merged statistics so far (``to_arrays()``).
        """
        sl = slice(int(member0), int(member0) + int(size))
        if traces:
            for name, _width, _unit in self.signals:
                data = traces.get(name)
                if data is not None:
                    self.root[name][sl] = np.transpose(np.asarray(data, dtype=float), (1, 0, 2))
        self.root["done"][sl] = True
        if failures:
            flags, times = np.zeros(size, bool), np.full(size, np.nan)
            for f in failures:
                k = int(f["member"]) - int(member0)
                if 0 <= k < size:
                    flags[k] = True
                    t = f.get("time")
                    times[k] = np.nan if t is None else float(t)
            self.root["failed"][sl] = flags
            self.root["failure_time"][sl] = times
            self.failures.extend(json_value(list(failures)))
        if statistics is not None:
            self.write_statistics(statistics, flush=False)
        self.chunks_done.append([int(member0), int(size)])
        self._flush_attrs()

    def write_statistics(self, arrays: dict, flush=True) -> None:
        """Replace ``statistics/*`` with ``arrays`` (``PopulationStatistics.to_arrays()``)."""
        if "statistics" in self.root:
            del self.root["statistics"]
        group = self.root.create_group("statistics")
        other, keys = {}, []
        for key, value in dict(arrays).items():
            arr = np.asarray(value) if not isinstance(value, (str, dict)) else None
            if arr is None or arr.dtype.kind not in "biuf":
                other[str(key)] = json_value(value)
                continue
            name = str(key).replace("/", "|")
            dims = [f"{name}.d{i}" for i in range(arr.ndim)]
            shape = arr.shape if arr.ndim else (1,)
            array = _create(group, name, shape, shape, arr.dtype.str, dims or [f"{name}.d0"],
                            key=str(key), scalar=arr.ndim == 0)
            array[...] = arr.reshape(shape)
            keys.append(str(key))
        group.attrs["other"] = other
        self.statistics_keys = keys
        if flush:
            self._flush_attrs()

    def finish(self, status, reason=None, meta=None) -> None:
        """The run's end: ``status`` and ``reason``, and the final ``meta``."""
        self.status, self.reason = str(status), None if reason is None else str(reason)
        if meta is not None:
            self.meta = self._attrs_meta(meta)
        self._flush_attrs()

    def _attrs_meta(self, meta) -> dict:
        """``meta`` as the attributes keep it: the members' values are the coordinate
        arrays (rewriting them with the attributes after every chunk would cost N per chunk)."""
        meta = dict(meta or {})
        if "members" in meta and set(self.parameters_given) <= set(self.parameter_keys):
            meta["members"] = "see the parameter coordinates"
        return json_value(meta)

    def _flush_attrs(self) -> None:
        done = sum(s for _m, s in self.chunks_done)
        self.root.attrs.update({
            "simwire_store": STORE_VERSION, "status": self.status, "reason": self.reason,
            "members": self.members, "chunk": self.chunk, "chunks_done": self.chunks_done,
            "members_done": done, "members_failed": len(self.failures),
            "failures": self.failures, "signals": {n: {"width": w, "unit": u} for n, w, u in self.signals},
            "meta": self.meta})
        try:
            _zarr().consolidate_metadata(str(self.path), zarr_format=2)
        except TypeError:  # zarr 2: no zarr_format keyword
            _zarr().consolidate_metadata(str(self.path))


# ----------------------------------------------------------------------------- reading
def open_population(path):
    """The zarr group of a store (``DIR/results.zarr`` or ``DIR``), read-only."""
    path = Path(path)
    if path.name != STORE_NAME and (path / STORE_NAME).is_dir():
        path = path / STORE_NAME
    zarr = _zarr()
    try:
        return zarr.open_consolidated(str(path), mode="r", zarr_format=2)
    except TypeError:
        return zarr.open_consolidated(str(path), mode="r")
    except Exception:  # noqa: BLE001 - no consolidated metadata: read the files
        return zarr.open_group(str(path), mode="r")


class MemberMajor:
    """A stored signal ``(member, time, element)`` seen in the Result layout
    ``(time, member, element)``, read lazily.

    Indexing reads only what is asked (``view[:, 3]``: member 3 over time;
    ``view[-1]``: the last row of every member); ``np.asarray(view)`` reads it all.
    :meth:`members` reads a block of members in the store's own (member-major) order,
    the cheap direction.
    """

    def __init__(self, array):
        self.array = array
        m, t, w = array.shape
        self.shape = (t, m, w)
        self.ndim = 3
        self.dtype = np.dtype(array.dtype)

    def __len__(self):
        return self.shape[0]

    def __getitem__(self, key):
        if not isinstance(key, tuple):
            key = (key,)
        if any(k is Ellipsis for k in key):
            i = next(j for j, k in enumerate(key) if k is Ellipsis)
            key = key[:i] + (slice(None),) * (3 - len(key) + 1) + key[i + 1:]
        key = key + (slice(None),) * (3 - len(key))
        t, m, w = key
        simple = all(isinstance(k, (slice, int, np.integer)) for k in key)
        data = np.asarray(self.array[m, t, w] if simple else self.array.oindex[m, t, w])
        kept = [axis for axis, k in zip((1, 0, 2), (m, t, w)) if not isinstance(k, (int, np.integer))]
        # kept: the Result axes (0 time, 1 member, 2 element) of data's axes, in data's order
        order = sorted(range(len(kept)), key=lambda i: kept[i])
        return np.transpose(data, order)

    def __array__(self, dtype=None, copy=None):
        data = np.transpose(np.asarray(self.array[...]), (1, 0, 2))
        return data.astype(dtype) if dtype is not None else data

    def members(self, start=0, stop=None) -> np.ndarray:
        """Members ``start .. stop - 1`` as ``(member, time, element)`` (the store's order)."""
        return np.asarray(self.array[start:stop])

    def __repr__(self):
        return f"MemberMajor(shape={self.shape} as (time, member, element), store {self.array.shape})"


def read_result(folder):
    """A :class:`simwire.results.Result` of ``folder``'s ``results.zarr``, read lazily.

    ``result.signals[name]`` are :class:`MemberMajor` views (time, member, element);
    ``result.meta`` is the store's ``meta`` with its ``status``, ``failures`` and the
    written chunks; ``result.batch_values`` the members' parameter values;
    ``result.statistics`` the merged population statistics when the run computed them
    (a :class:`simwire.stats.PopulationStatistics`), else None; ``result.store`` the group.
    """
    from .results import Result
    group = open_population(folder)
    attrs = dict(group.attrs)
    meta = dict(attrs.get("meta") or {})
    for key in ("status", "reason", "chunks_done", "members_done", "members_failed", "failures"):
        meta[key] = attrs.get(key)
    signals, units = {}, {}
    for name, info in (attrs.get("signals") or {}).items():
        signals[name] = MemberMajor(group[name])
        units[name] = info.get("unit")
    values = {}
    for name in group.array_keys() if hasattr(group, "array_keys") else group:
        arr = group[name]
        key = arr.attrs.get("parameter")
        if key:
            values[key] = np.asarray(arr[...]).tolist()
    if values:
        meta["members"] = values
    else:
        values = dict(meta.get("members") or {}) if isinstance(meta.get("members"), dict) else {}
    result = Result(np.asarray(group["time"][...]), signals, units, meta, values)
    result.statistics = read_statistics(group)
    result.store = group
    return result


def statistics_arrays(group) -> dict | None:
    """The ``statistics/*`` arrays of a store as the dict they were written from, or None."""
    if "statistics" not in group:
        return None
    stats = group["statistics"]
    out = dict(stats.attrs.get("other") or {})
    for name in (stats.array_keys() if hasattr(stats, "array_keys") else stats):
        arr = stats[name]
        data = np.asarray(arr[...])
        out[arr.attrs.get("key", name)] = data.reshape(()) if arr.attrs.get("scalar") else data
    return out


def read_statistics(group):
    """:class:`simwire.stats.PopulationStatistics` of a store, or None (none stored, not
    those of a PopulationStatistics, or :mod:`simwire.stats` missing; the arrays are still
    :func:`statistics_arrays`)."""
    arrays = statistics_arrays(group)
    if arrays is None:
        return None
    try:
        from .stats import PopulationStatistics
        return PopulationStatistics.from_arrays(arrays)
    except (ImportError, KeyError, TypeError, ValueError):
        return None


def store_meta_json(path) -> str:
    """The root attributes of a store as JSON text (for a quick look)."""
    return json.dumps(dict(open_population(path).attrs), indent=1)
