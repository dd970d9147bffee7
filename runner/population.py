"""Populations in chunks: in this process or on the workers of a Dask cluster.

A population (a sweep, parameter sets, a Monte Carlo sample) is a
:class:`simwire.compiler.Batch`.  :func:`run_population` splits it into contiguous member
chunks (:func:`split_batch`), runs every chunk as ONE batched simulation (native where
possible) -- in this process, or as a future on a Dask cluster (``workers=N``: a local
``distributed.LocalCluster``; ``scheduler="tcp://host:port"``: an existing one) -- and
gathers what each chunk gives back (:class:`ChunkOutcome`): its traces (written at once
to the chunked store :mod:`simwire.store`, ``DIR/results.zarr``, when one is asked for),
its population statistics (``Model.run(statistics=...)``; merged exactly with
``PopulationStatistics.merged``) and its failed members.

Same members, same numbers: a member's values come with the batch (Monte Carlo draws are
made once, for the whole population, before it is split), and batch members do not
interact, so any chunking gives the single-process batch run's values (the tests check
1e-12).

What travels to the workers
---------------------------
A :class:`PopulationJob` holds the diagram as a :class:`Bundle`: the bytes of the diagram
YAML, of every YAML it includes (``Diagram.sources``) and of every file it reads by name
(data tables, ``{data: ...}`` values, robot models, FMU archives), listed by loading and
compiling the diagram inside :func:`simwire.datafile.recording_files`.  A worker writes a
bundle once per process into a temporary folder keyed by the bundle's content hash, at
the same places relative to each other, and loads the diagram from there (FMU archives
are then extracted by the FMU block as in any run).  Files named by an absolute path are
not bundled: they must exist on the workers (a shared filesystem).

Failures
--------
``failures="alone"`` (the default of populations): a member that raises or goes
non-finite is stopped alone and recorded (``{"member", "time", "block", "port",
"reason", "parameters"}``; member indices are the population's), the others run on.  It
uses ``Model.run(failures="alone")``; a chunk in which a block raises for the whole
batch (a Python-engine block: its numpy code serves every member at once) is split in
halves until the failing members are alone.  ``failures="stop"`` (``--fail-fast``): the first failure stops the
population (status ``failed``), the chunks already finished are kept.

Ctrl-C (a KeyboardInterrupt, also one raised by the ``progress`` callback) cancels the
chunks not yet finished and keeps those that did: status ``interrupted``.
"""

from __future__ import annotations

import hashlib
import math
import os
import pickle
import signal
import socket
import sys
import tempfile
import threading
import time as _time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .cluster import DaskCluster
from .compiler import Batch
from .errors import DiagramError, DistributedError, SimulationInterrupted, SimwireError

#: members per chunk at least (a batch amortizes the per-run cost past ~64 members)
MIN_CHUNK = 64
#: chunks per worker thread (keeps every worker busy while the slow chunks finish)
CHUNKS_PER_THREAD = 4
#: bytes of traces one chunk may hold (its members' rows x columns x 8)
CHUNK_BYTES = 256 * 2**20
#: seconds between the merged statistics written to the store while running (always at the end)
STATISTICS_EVERY_S = 10.0
#: chunks' statistics merged at once as they arrive (a counter in base MERGE_FAN: the
#: client holds at most (MERGE_FAN - 1) parts per level, log_MERGE_FAN(chunks) levels,
#: and the merge depth in the quantiles' rank bound grows as that logarithm)
MERGE_FAN = 4
#: failures listed in ``meta.json`` (the store's ``failed`` array flags every one)
META_FAILURES = 1000




# ----------------------------------------------------------------------------- chunks
def split_batch(batch: Batch, chunk: int) -> list:
    """Contiguous chunks of ``chunk`` members (the last may be shorter).

    Returns
    -------
    list of (member0, Batch)
        The first member's index in ``batch`` and the chunk's own :class:`Batch` (values
        and labels sliced); every member is in exactly one chunk, in order.
    """
    chunk = int(chunk)
    if chunk < 1:
        raise ValueError(f"chunk must be at least 1, not {chunk}")
    size = int(batch.size)
    out = []
    for start in range(0, size, chunk):
        stop = min(size, start + chunk)
        values = {key: list(vals[start:stop]) for key, vals in batch.values.items()}
        labels = list(batch.labels[start:stop]) if batch.labels else []
        out.append((start, Batch(size=stop - start, values=values, labels=labels)))
    return out


def default_chunk(members: int, threads: int = 1, member_bytes: int = 0, distributed: bool = True) -> int:
    """Members per chunk: :data:`CHUNKS_PER_THREAD` chunks per worker thread but at least
    :data:`MIN_CHUNK` members, and at most what fits in :data:`CHUNK_BYTES` of traces;
    in-process (``distributed=False``) one chunk when it fits."""
    members = max(1, int(members))
    cap = max(1, CHUNK_BYTES // member_bytes) if member_bytes > 0 else members
    want = members if not distributed else max(MIN_CHUNK, math.ceil(members / (CHUNKS_PER_THREAD * max(1, threads))))
    return max(1, min(want, cap, members))


# ----------------------------------------------------------------------------- bundles
@dataclass(frozen=True)
class Bundle:
    """A diagram and every file it reads, as bytes (see the module docstring).

    ``files`` maps paths relative to a common root to their bytes; ``main`` is the
    diagram's own path among them; ``digest`` the sha256 over all of them; ``external``
    the files named by absolute paths (not bundled: they must exist where it runs).
    """

    files: dict
    main: str
    digest: str
    external: tuple = ()

    @classmethod
    def create(cls, diagram, overrides=None) -> "Bundle":
        """The bundle of diagram file ``diagram`` (a path or a shipped name) with ``overrides``."""
        from .compiler import compile_graph
        from .datafile import recording_files
        from .diagram import find_diagram, load_diagram
        with recording_files() as seen:
            loaded = load_diagram(diagram, overrides=overrides)
            compile_graph(loaded)
        places, external = {}, []
        main = Path(find_diagram(diagram)).resolve()
        for source in [main, *loaded.sources]:
            source = Path(source).resolve()
            places[source] = source
        for name, base, found in seen:
            if Path(name).is_absolute() or base is None:
                external.append(str(found))
                continue
            # where the worker's lookup finds it first: next to the including diagram
            places[Path(os.path.normpath(Path(base).resolve() / name))] = Path(found)
        root = Path(os.path.commonpath([str(p.parent) for p in places]))
        files, digest = {}, hashlib.sha256()
        for place in sorted(places, key=str):
            rel = place.relative_to(root).as_posix()
            data = places[place].read_bytes()
            files[rel] = data
            digest.update(rel.encode() + b"\0" + hashlib.sha256(data).digest())
        return cls(files, main.relative_to(root).as_posix(), digest.hexdigest(), tuple(sorted(set(external))))

    @property
    def size(self) -> int:
        """Bytes of all files."""
        return sum(len(b) for b in self.files.values())

    def materialize(self) -> Path:
        """The diagram's path in this process's copy of the bundle (written on first use)."""
        with _BUNDLES_LOCK:
            folder = _BUNDLES.get(self.digest)
            if folder is None or not folder.is_dir():
                folder = Path(tempfile.mkdtemp(prefix=f"simwire-bundle-{self.digest[:12]}-"))
                for rel, data in self.files.items():
                    target = folder / rel
                    target.parent.mkdir(parents=True, exist_ok=True)
                    target.write_bytes(data)
                _BUNDLES[self.digest] = folder
                _cleanup_at_exit()
        return folder / self.main


_BUNDLES: dict = {}  # digest -> folder written in this process
_BUNDLES_LOCK = threading.Lock()
_CLEANUP = []


def _cleanup_at_exit():
    if _CLEANUP:
        return
    import atexit
    import shutil

    def clean():
        for folder in list(_BUNDLES.values()):
            shutil.rmtree(folder, ignore_errors=True)
    atexit.register(clean)
    _CLEANUP.append(clean)


# ----------------------------------------------------------------------------- the job
@dataclass(frozen=True)
class PopulationJob:
    """What a worker needs to run chunks of a population (picklable).

    ``diagram`` is the diagram as given (a path or a shipped name: used when there is no
    ``bundle``, i.e. in this process); ``bundle`` the :class:`Bundle` workers load it from;
    ``overrides`` the ``--set`` values; ``solver``, ``engine``, ``fuse`` the compile
    options; ``record_every``, ``states`` the recording; ``statistics`` a
    ``simwire.stats.StatisticsSpec`` (statistics only, no traces) or None; ``failures``
    ``"alone"`` or ``"stop"``.
    """

    diagram: str
    bundle: Bundle | None = None
    overrides: dict = field(default_factory=dict)
    solver: str | None = None
    engine: str | None = None
    fuse: bool | None = None
    record_every: int = 1
    states: bool = False
    statistics: object = None
    failures: str = "alone"
    #: native threads per chunk (``Model.run(threads=...)``): 1 on Dask, where every
    #: worker thread runs a chunk of its own; None (all cores) in this process
    threads: int | None = None
    #: ``--isolate-fmus``, ``--fmu-log`` (simwire.fmus.isolated.isolate_fmus, fmu_block.log_fmus)
    isolate_fmus: bool = False
    fmu_log: bool = False

    def __post_init__(self):
        if self.failures not in ("alone", "stop"):
            raise ValueError(f"failures must be 'alone' or 'stop', not {self.failures!r}")

    @classmethod
    def create(cls, diagram, overrides=None, bundle=True, **options) -> "PopulationJob":
        """A job for ``diagram``; ``bundle=True`` packs its files for remote workers."""
        overrides = dict(overrides or {})
        packed = Bundle.create(diagram, overrides) if bundle else None
        return cls(str(diagram), packed, overrides, **options)

    @property
    def key(self) -> str:
        """Identifies the job (the diagram's bytes and every option)."""
        what = (self.bundle.digest if self.bundle else self.diagram, sorted(self.overrides.items(), key=str),
                self.solver, self.engine, self.fuse, self.record_every, self.states,
                repr(self.statistics), self.failures)
        return hashlib.sha256(pickle.dumps(what)).hexdigest()

    def diagram_path(self):
        """Where this process loads the diagram from (the bundle's copy when there is one)."""
        return self.bundle.materialize() if self.bundle is not None else self.diagram


_LOCAL = threading.local()


def _diagram(job: PopulationJob):
    """The loaded diagram of ``job``, once per thread (loading is not shared between the
    concurrent runs of Dask's threads; compiling is per chunk, ~5 ms)."""
    from .diagram import load_diagram
    cache = getattr(_LOCAL, "diagrams", None)
    if cache is None:
        cache = _LOCAL.diagrams = {}
    key = job.key
    if key not in cache:
        cache[key] = load_diagram(job.diagram_path(), overrides=job.overrides or None)
    return cache[key]


def compile_chunk(job: PopulationJob, batch: Batch | None):
    """The compiled model of ``batch`` (None: one member) of ``job``'s diagram."""
    from .compiler import compile as compile_model
    model = compile_model(_diagram(job), batch=batch, solver=job.solver, fuse=job.fuse,
                          engine=job.engine, warn=False)
    if job.isolate_fmus:  # every FMU in a worker process of its own (--isolate-fmus)
        from simwire.fmus.isolated import isolate_fmus
        isolate_fmus(model)
    if job.fmu_log:  # loggingOn, the FMUs' messages shown (--fmu-log)
        from simwire.fmus.fmu_block import log_fmus
        log_fmus(model)
    return model


# ----------------------------------------------------------------------------- one chunk
@dataclass
class ChunkOutcome:
    """What one chunk gives back (small and picklable).

    ``traces`` maps signal names to ``(T, size, width)`` arrays (None with statistics);
    ``statistics`` is ``PopulationStatistics.to_arrays()`` of the chunk or None;
    ``failures`` its failed members with population indices and their ``parameters``;
    ``status`` ``"completed"``, ``"failed"`` (``failures="stop"``: ``reason`` says why)
    or ``"interrupted"``.
    """

    member0: int
    size: int
    time: np.ndarray | None = None
    traces: dict | None = None
    statistics: dict | None = None
    failures: list = field(default_factory=list)
    status: str = "completed"
    reason: str | None = None
    wall_time_s: float = 0.0
    worker: str = ""


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_chunk(job: PopulationJob, member0: int, batch: Batch) -> ChunkOutcome:
    """Run members ``member0 .. member0 + batch.size - 1`` as one batched simulation.

    The worker's entry point (also the in-process one).  Never raises for a failed
    member: failures are in the outcome (``failures="stop"``: the first one makes the
    outcome ``"failed"``).
    """
    started = _time.perf_counter()
    try:
        outcome = _run(job, int(member0), batch)
    except SimulationInterrupted as exc:
        outcome = ChunkOutcome(int(member0), batch.size, status="interrupted", reason=str(exc))
    outcome.wall_time_s = _time.perf_counter() - started
    outcome.worker = _worker_name()
    return outcome


def _run(job, member0, batch) -> ChunkOutcome:
    kwargs = dict(record_every=job.record_every, states=job.states, quiet=True,
                  statistics=job.statistics, failures=job.failures, threads=job.threads)
    try:
        model = compile_chunk(job, batch)
        result = model.run(**kwargs)
    except SimulationInterrupted:
        raise
    except SimwireError as exc:  # a block raised, or a member's value was refused
        if job.failures == "stop":
            return ChunkOutcome(member0, batch.size, status="failed", reason=str(exc))
        if hasattr(exc, "result"):  # the run itself: every member failed alone
            return _all_failed(job, member0, batch, exc)
        if batch.size > 1:  # e.g. a Python-engine block raised: split until the failing members are alone
            half = batch.size // 2
            parts = [_run(job, member0 + m0, sub) for m0, sub in split_batch(batch, half)]
            return _concat(parts)
        return _all_failed(job, member0, batch, exc)
    failures = list(result.meta.get("failures") or [])
    traces = None if job.statistics is not None else {n: result.signal(n) for n in result.names}
    stats = result.statistics
    if stats is not None:
        stats = stats.to_arrays(copy=False)  # the result is dropped: no copy of the summary
        stats["member"] = np.asarray(stats["member"]) + member0  # the population's indices
    return ChunkOutcome(member0, batch.size, np.asarray(result.time), traces, stats,
                        _global_failures(failures, member0, batch), result.meta.get("status", "completed"),
                        result.meta.get("reason"))


def _all_failed(job, member0, batch, exc) -> ChunkOutcome:
    """The outcome of a chunk whose run raised for all its members (one member, or every
    member under ``Model.run(failures="alone")``): their rows up to the failure, NaN after."""
    partial = getattr(exc, "result", None)
    traces, times, size = None, None, batch.size
    try:
        model = compile_chunk(job, None)
        times = np.asarray(model.record_times(job.record_every))
        specs = [(n, w) for n, _s, w, _u in model.recorded]
    except SimwireError:
        specs = []
    if job.statistics is None and times is not None:
        traces = {}
        for name, width in specs:
            data = np.full((len(times), size, width), np.nan)
            if partial is not None and name in partial.signals:
                got = np.asarray(partial.signal(name))
                if got.shape[1] == size:
                    data[:len(got)] = got
            traces[name] = data
    listed = list((getattr(partial, "meta", None) or {}).get("failures") or [])
    if len(listed) != size:
        t = getattr(exc, "time", None)
        if t is None and partial is not None and len(partial.time):
            t = float(partial.time[-1])
        where = getattr(exc, "location", None)
        listed = [{"member": b, "time": None if t is None else float(t),
                   "block": getattr(exc, "block", None) or getattr(where, "block", None),
                   "port": getattr(exc, "port", None) or getattr(where, "port", None),
                   "error": type(exc).__name__, "reason": str(exc)} for b in range(size)]
    return ChunkOutcome(member0, size, times, traces, None, _global_failures(listed, member0, batch))


def _global_failures(failures, member0, batch) -> list:
    """Failures with the population's member index and the member's parameter values."""
    from .master import _plain
    out = []
    for f in failures:
        f = dict(f)
        local = int(f.get("member", 0))
        f["member"] = member0 + local
        f.setdefault("parameters", {key: _plain(vals[local]) for key, vals in batch.values.items()})
        out.append(f)
    return out


def _concat(parts) -> ChunkOutcome:
    """One outcome of consecutive chunks' outcomes (traces only; statistics merged)."""
    first = parts[0]
    traces = None
    if all(p.traces is not None for p in parts):
        traces = {name: np.concatenate([p.traces[name] for p in parts], axis=1) for name in first.traces}
    stats = None
    if any(p.statistics is not None for p in parts):
        from .stats import PopulationStatistics
        stats = PopulationStatistics.merged([PopulationStatistics.from_arrays(p.statistics)
                                             for p in parts if p.statistics is not None]).to_arrays()
    time = next((p.time for p in parts if p.time is not None), None)
    failed = next((p for p in parts if p.status != "completed"), None)
    return ChunkOutcome(first.member0, sum(p.size for p in parts), time, traces, stats,
                        [f for p in parts for f in p.failures],
                        failed.status if failed else "completed", failed.reason if failed else None)


# ----------------------------------------------------------------------------- the population
@dataclass
class PopulationResult:
    """What :func:`run_population` gives back.

    ``status``: ``"completed"``, ``"interrupted"`` or ``"failed"``; ``failures``: the
    failed members (see the module docstring); ``statistics``: the merged
    ``PopulationStatistics`` (None without ``statistics=``); ``meta``: the run's metadata
    (``population``: members, chunks, workers, scheduler, members done / failed);
    ``store``: the ``results.zarr`` path or None.  :meth:`result` gives the traces as a
    :class:`simwire.results.Result` (from the store, lazily, when there is one).
    """

    meta: dict
    time: np.ndarray
    failures: list = field(default_factory=list)
    statistics: object = None
    store: Path | None = None
    traces: dict | None = None
    units: dict = field(default_factory=dict)
    batch_values: dict = field(default_factory=dict)

    @property
    def status(self) -> str:
        return self.meta.get("status", "completed")

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    def result(self):
        """The traces as a :class:`simwire.results.Result` (members not run are NaN)."""
        from .results import Result
        if self.store is not None:
            from .store import read_result
            return read_result(self.store)
        result = Result(self.time, dict(self.traces or {}), dict(self.units), dict(self.meta),
                        dict(self.batch_values))
        result.statistics = self.statistics
        return result

    def summary(self) -> str:
        """A few lines: members done / failed, the first failed members and why, the store."""
        pop = self.meta.get("population", {})
        lines = [f"{self.meta.get('diagram', '')}: {self.status}: {pop.get('members_done', 0)} of "
                 f"{pop.get('members', 0)} members done, {len(self.failures)} failed, in "
                 f"{pop.get('chunks_done', 0)} of {pop.get('chunks', 0)} chunks on {pop.get('where', '')} "
                 f"({self.meta.get('wall_time_s', 0.0):.3g} s)"]
        if self.meta.get("reason") and self.status != "completed":
            lines.append(f"  reason: {self.meta['reason']}")
        for f in self.failures[:5]:
            params = ", ".join(f"{k}={_short_value(v)}" for k, v in (f.get("parameters") or {}).items())
            at = f" at t = {f['time']:.6g} s" if f.get("time") is not None else ""
            lines.append(f"  member {f['member']} ({params}) failed{at}: {f.get('reason')}")
        if len(self.failures) > 5:
            lines.append(f"  ... and {len(self.failures) - 5} more (meta.json: failures)")
        if self.store is not None:
            lines.append(f"  store: {self.store}")
        return "\n".join(lines)


def _short_value(value):
    if isinstance(value, float):
        return f"{value:.6g}"
    text = str(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _progress(progress, total, label):
    """``(update(done, failed), close())`` of the ``progress`` argument."""
    if callable(progress):
        return (lambda done, failed: progress(done, failed, total)), (lambda: None)
    if not progress:
        return (lambda done, failed: None), (lambda: None)
    from .progress import Progress
    bar = Progress(total, enabled=True, stream=sys.stderr, label=label, delay=0.0, every=0.0)

    def update(done, failed):
        bar.update(done, extra=f"{done} done / {failed} failed of {total} members")
    return update, bar.close


def describe(job: PopulationJob):
    """``(model, time grid, [(name, width, unit)])`` of ``job``'s diagram with one member,
    compiled here: what the store and the chunk size need before any chunk runs."""
    from .diagram import find_diagram
    here = job.bundle is None or Path(find_diagram(job.diagram)).is_file()
    model = compile_chunk(replace(job, bundle=None) if here else job, None)  # the bundle's copy if moved
    times = np.asarray(model.record_times(job.record_every))
    specs = [(n, w, u) for n, _slot, w, u in model.recorded]
    if job.states:
        specs += [(n, w, None) for n, w, _g in model.state_columns()]
    return model, times, specs


def run_population(job: PopulationJob, batch: Batch, *, scheduler=None, workers=None, client=None,
                   chunk=None, store=None, progress=True, extra_meta=None) -> PopulationResult:
    """Run population ``batch`` of ``job`` in chunks, here or on Dask.

    Parameters
    ----------
    job : PopulationJob
    batch : Batch
        The members (:func:`simwire.sweep.parse_sweeps`, ``monte_carlo_batch``, ...).
    scheduler : str, optional
        ``tcp://host:port`` of a running Dask scheduler.
    workers : int, optional
        Start a local Dask cluster of this many worker processes (one thread each).
    client : distributed.Client, optional
        An existing client (not closed here); tests pass one of an in-process cluster.
    chunk : int, optional
        Members per chunk (default :func:`default_chunk`).
    store : str or Path, optional
        Write the traces to this ``results.zarr`` chunk by chunk (else kept in memory).
    progress : bool or callable
        True: a bar on a terminal; a callable ``progress(done, failed, total)`` after
        every chunk (a KeyboardInterrupt it raises interrupts the run, as Ctrl-C).
    extra_meta : dict, optional
        More metadata (the Monte Carlo seed).

    Without ``scheduler``, ``workers`` and ``client`` the chunks run one after the other
    in this process (no Dask).
    """
    started = _time.perf_counter()
    distributed = bool(scheduler or workers or client is not None)
    local_model, times, specs = describe(job)
    width = sum(w for _n, w, _u in specs)
    member_bytes = 8 * len(times) * width if job.statistics is None else 64 * max(1, width)
    cluster = None
    if distributed:
        cluster = DaskCluster(scheduler, workers, client,
                              purpose="populations on a Dask cluster (--workers, --scheduler)")
    if cluster is not None and job.threads is None:  # a chunk per worker thread, one thread each
        job = replace(job, threads=1)
    try:
        threads = cluster.threads if cluster else 1
        chunk = int(chunk) if chunk else default_chunk(batch.size, threads, member_bytes, distributed)
        chunks = split_batch(batch, chunk)
        where = cluster.where if cluster else "this process"
        meta = _population_meta(local_model, batch, extra_meta)
        meta["population"] = {"members": batch.size, "chunk": chunk, "chunks": len(chunks),
                              "workers": threads, "scheduler": scheduler or (
                                  client.scheduler.address if client is not None else
                                  ("local" if workers else None)),
                              "where": where, "members_done": 0, "members_failed": 0, "chunks_done": 0,
                              "failures": job.failures}
        meta["signals"] = {n: {"width": int(w), "unit": u} for n, w, u in specs}
        meta["statistics"] = None if job.statistics is None else repr(job.statistics)
        writer = None
        if store is not None:
            from .store import PopulationStore
            writer = PopulationStore(store, batch.size, times, [] if job.statistics is not None else specs,
                                     chunk, batch.values, meta)
        state = _Gather(job, batch, times, specs, writer, meta, chunks)
        update, close = _progress(progress, batch.size, local_model.diagram.name)
        try:
            if cluster is None:
                _run_here(job, chunks, state, update)
            else:
                _run_dask(cluster, job, chunks, state, update)
        except BaseException as exc:  # the store still says how it ended, with every finished chunk
            state.status, state.reason = "failed", f"{type(exc).__name__}: {exc}"
            state.finish(_time.perf_counter() - started)
            raise
        finally:
            close()
        return state.finish(_time.perf_counter() - started)
    finally:
        if cluster is not None:
            cluster.close()


def _population_meta(model, batch, extra_meta) -> dict:
    from .master import _plain
    meta = model.meta()
    meta.update(batch=batch.size, batch_parameters=sorted(batch.values),
                members={k: [_plain(v) for v in vals] for k, vals in batch.values.items()},
                member_labels=list(batch.labels))
    meta.update(extra_meta or {})
    return meta


class _Gather:
    """Takes finished chunks: the store, the statistics, the failures, the status."""

    def __init__(self, job, batch, times, specs, writer, meta, chunks=()):
        self.job, self.batch, self.times, self.specs = job, batch, times, specs
        self.chunks = list(chunks)
        self.stats_written = _time.perf_counter()
        self.writer, self.meta = writer, meta
        self.status, self.reason = "running", None
        self.done = self.chunks_done = 0
        self.failures = []
        self.levels = []  # levels[d]: parts merged d times (see _add_part)
        self.stats = None
        self.traces = None
        if writer is None and job.statistics is None:
            self.traces = {n: np.full((len(times), batch.size, w), np.nan) for n, w, _u in specs}

    @property
    def parts(self) -> list:
        """The statistics held: every level's parts (one merge of them is the whole)."""
        return [part for level in self.levels for part in level]

    def _add_part(self, part) -> None:
        """Add a chunk's statistics, merging :data:`MERGE_FAN` parts of a level into one
        of the next as they fill (memory O(log chunks) parts, not one per chunk)."""
        from .stats import PopulationStatistics
        depth = 0
        while True:
            if depth == len(self.levels):
                self.levels.append([])
            self.levels[depth].append(part)
            if len(self.levels[depth]) < MERGE_FAN:
                return
            part, self.levels[depth] = PopulationStatistics.merged(self.levels[depth]), []
            depth += 1

    def take(self, outcome: ChunkOutcome) -> None:
        if outcome.status == "interrupted":
            raise KeyboardInterrupt
        if outcome.status == "failed":
            self.status, self.reason = "failed", outcome.reason
            return
        if outcome.statistics is not None:
            from .stats import PopulationStatistics
            self._add_part(PopulationStatistics.from_arrays(outcome.statistics))
            self.stats = None  # the store's copy: every STATISTICS_EVERY_S, and at the end
            if self.writer is not None and _time.perf_counter() - self.stats_written > STATISTICS_EVERY_S:
                self.stats = PopulationStatistics.merged(self.parts)
                self.stats_written = _time.perf_counter()
        sl = slice(outcome.member0, outcome.member0 + outcome.size)
        if self.traces is not None and outcome.traces:
            for name, data in outcome.traces.items():
                self.traces[name][:, sl] = data
        if self.writer is not None:
            self.writer.write_chunk(outcome.member0, outcome.size,
                                    outcome.traces, outcome.failures,
                                    None if self.stats is None else self.stats.to_arrays())
        self.failures.extend(outcome.failures)
        self.done += outcome.size
        self.chunks_done += 1
        pop = self.meta["population"]
        pop.update(members_done=self.done, members_failed=len(self.failures), chunks_done=self.chunks_done)

    def finish(self, wall) -> PopulationResult:
        if self.status == "running":
            self.status = "completed"
        if self.parts:
            from .stats import PopulationStatistics
            self.stats = PopulationStatistics.merged(self.parts)
            if self.writer is not None:
                self.writer.write_statistics(self.stats.to_arrays(), flush=False)
        self.failures.sort(key=lambda f: f["member"])
        meta = self.meta
        meta.update(status=self.status, reason=self.reason, wall_time_s=wall,
                    failures=self.failures[:META_FAILURES], members_failed=len(self.failures))
        meta["population"]["failed_members"] = [f["member"] for f in self.failures]
        if self.writer is not None:
            self.writer.finish(self.status, self.reason, meta)
        return PopulationResult(meta, self.times, self.failures, self.stats,
                                None if self.writer is None else self.writer.path, self.traces,
                                {n: u for n, _w, u in self.specs}, dict(meta.get("members", {})))


@contextmanager
def _sigint_held():
    """Ctrl-C held back while a finished chunk is written (the store and the counts stay
    consistent), then raised as KeyboardInterrupt; main thread and default handler only."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    pending = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if pending:
        raise KeyboardInterrupt


def _run_here(job, chunks, state, update):
    try:
        for member0, sub in chunks:
            outcome = run_chunk(job, member0, sub)
            with _sigint_held():
                state.take(outcome)
            update(state.done, len(state.failures))
            if state.status == "failed":
                break
    except KeyboardInterrupt:
        state.status, state.reason = "interrupted", (f"interrupted after {state.done} of "
                                                     f"{state.batch.size} members; the finished chunks were kept")


def _run_dask(cluster, job, chunks, state, update):
    client, distributed = cluster.client, cluster.distributed
    futures = []
    try:
        shared = client.scatter(job, broadcast=True)
        futures = [client.submit(run_chunk, shared, member0, sub, pure=False) for member0, sub in chunks]
        for future in distributed.as_completed(futures):
            try:
                outcome = future.result()
            except KeyboardInterrupt:
                raise
            except SimwireError:
                raise
            except Exception as exc:  # noqa: BLE001 - a worker died or the connection dropped
                if job.failures == "stop":
                    raise DistributedError(f"a chunk failed on {cluster.where}: {type(exc).__name__}: {exc}") from exc
                outcome = _lost_chunk(future, chunks, futures, exc)
            with _sigint_held():
                state.take(outcome)
            future.release()  # the worker drops its copy of the outcome (a statistics summary: tens of MB)
            outcome = None
            update(state.done, len(state.failures))
            if state.status == "failed":
                client.cancel([f for f in futures if not f.done()])
                break
    except KeyboardInterrupt:
        client.cancel([f for f in futures if not f.done()])
        state.status, state.reason = "interrupted", (f"interrupted after {state.done} of "
                                                     f"{state.batch.size} members; the finished chunks were kept")
    except DistributedError as exc:
        client.cancel([f for f in futures if not f.done()])
        state.status, state.reason = "failed", str(exc)


def _lost_chunk(future, chunks, futures, exc) -> ChunkOutcome:
    """A chunk whose future raised (a worker lost): every member failed with the reason."""
    member0, sub = chunks[futures.index(future)]
    failures = [{"member": k, "time": None, "block": None, "port": None,
                 "reason": f"the chunk failed on a worker: {type(exc).__name__}: {exc}"} for k in range(sub.size)]
    return ChunkOutcome(member0, sub.size, None, None, None, _global_failures(failures, member0, sub))


def statistics_spec(percentiles=None):
    """A ``simwire.stats.StatisticsSpec`` for quantiles given in percent (``[5, 50, 95]``;
    None: its defaults)."""
    from .stats import StatisticsSpec
    if percentiles is None:
        return StatisticsSpec()
    return StatisticsSpec(quantiles=tuple(float(q) for q in percentiles))
