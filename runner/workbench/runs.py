"""Runs of the workbench: one worker thread per session runs one diagram at a time, the
others wait in a FIFO queue; each run streams its scopes to the page as server-sent events.

A run is what ``simwire run`` does: :func:`simwire.diagram.load_diagram` with the
overrides (``--set``), the batch of ``--sweep`` / ``--monte-carlo``, compile, then
:meth:`simwire.master.Model.run` with ``out_dir=FOLDER/out/workbench/<diagram>/<run id>``
(``results.csv``/``results.npz``/``meta.json`` exactly as the CLI writes them) and a
``monitor`` that the master calls with the rows so far about every 0.2 s.  The monitor
turns them into ``progress`` and ``data`` events (every recorded signal, each member and
element, on one time axis decimated to at most :data:`MAX_POINTS` samples keeping each
bin's minimum and maximum: :func:`simwire.plotting.decimate`), and raises
``KeyboardInterrupt`` when the page pressed stop: the run then ends as after Ctrl-C
(status ``interrupted``, the rows so far kept and saved).  The end sends the last
``data`` and ``done`` with the step metrics the CLI's plot shows
(:func:`simwire.plotting.overlay_map`, :func:`~simwire.plotting.panel_metrics`).

Events are serialized once, in the worker thread, and handed to each listening event
stream through its asyncio loop (``call_soon_threadsafe``); a stream opened late (or
again) first replays the last ``progress``, ``data``, every ``convergence`` and ``done``.
"""

from __future__ import annotations

import itertools
import json
import math
import queue
import re
import secrets
import threading
import time as _time
from pathlib import Path

import numpy as np

from ..errors import DiagramError
from ..results import json_value

#: samples per signal at most in a ``data`` event
MAX_POINTS = 2000
#: batch members sent to the page at most (evenly chosen); the files keep all of them
MAX_MEMBERS = 64
#: a ``data`` event is skipped until ten times the time its predecessor took to build
#: has passed, less this (the monitor itself comes every 0.2 s)
MONITOR_SLACK_S = 0.2
#: runs waiting in a session's queue at most
MAX_QUEUED = 32
#: finished runs remembered per session (their events replay; their files stay on disk)
KEEP_FINISHED = 50
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*(\.[A-Za-z_][A-Za-z0-9_]*)?$")


# ----------------------------------------------------------------------------- JSON
def dumps(obj) -> str:
    return json.dumps(json_value(obj), allow_nan=False, separators=(",", ":"))


# ----------------------------------------------------------------------------- overrides
def parse_overrides(raw) -> dict:
    """``{"block.param": value}`` of the page, values parsed as ``--set`` parses them.

    Strings are YAML texts read with simwire's safe loader (numbers, expression texts,
    lists; nothing is evaluated here: expressions are simwire's own language, checked
    when the diagram loads); numbers, booleans and lists of them pass as they are.
    """
    from ..yamlio import load_text
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise DiagramError("overrides must be a mapping {\"block.param\": \"value\"}")
    if len(raw) > 1000:
        raise DiagramError("too many overrides")
    out = {}
    for key, value in raw.items():
        if not isinstance(key, str) or not _KEY.match(key.strip()):
            raise DiagramError(f"override {key!r}: expected block.param, time.KEY or a diagram parameter")
        key = key.strip()
        if isinstance(value, str):
            if len(value) > 10000:
                raise DiagramError(f"override {key}: value too long")
            parsed = load_text(value) if value.strip() else None
            if parsed is None:
                raise DiagramError(f"override {key}: no value")
        elif isinstance(value, bool) or isinstance(value, (int, float)):
            if isinstance(value, float) and not math.isfinite(value):
                raise DiagramError(f"override {key}: {value} is not a finite number")
            parsed = value
        elif isinstance(value, list) and all(isinstance(v, (int, float, str, list)) for v in value):
            parsed = value
        else:
            raise DiagramError(f"override {key}: expected a YAML text, a number or a list, "
                               f"got {type(value).__name__}")
        out[key] = parsed
    return out


def check_file_overrides(folder, diagram, overrides) -> None:
    """Refuse an override naming a file (a parameter of kind ``file``: a data table, an
    output CSV) outside ``folder``: the page may read and write inside FOLDER only."""
    from ..block import registry
    types = registry()
    root = Path(folder).resolve()
    base = Path(diagram.file).resolve().parent if diagram.file else root
    for key, value in overrides.items():
        name, dot, param = key.rpartition(".")
        spec = diagram.blocks.get(name) if dot else None
        cls = types.get(spec.type) if spec is not None else None
        prm = next((p for p in getattr(cls, "params", ()) if p.name == param), None)
        if prm is None or prm.kind != "file":
            continue
        target = Path(str(value)).expanduser()
        target = (target if target.is_absolute() else base / target).resolve()
        try:
            target.relative_to(root)
        except ValueError:
            raise DiagramError(f"override {key}: the file {value!r} is outside the workbench folder") from None


def text_list(raw, what) -> list:
    if raw is None:
        return []
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list) or not all(isinstance(s, str) for s in raw) or len(raw) > 100:
        raise DiagramError(f"{what} must be a list of texts such as \"pid.kp=[5,10]\"")
    return raw


# ----------------------------------------------------------------------------- decimation
def common_index(series, n, limit=MAX_POINTS):
    """Sample indices, at most ``limit``, keeping every series' min/max per bin."""
    from ..plotting import decimate
    if n <= limit:
        return np.arange(n)
    rows = np.arange(n)
    budget = limit
    while True:
        idx = np.unique(np.concatenate([decimate(rows, y, budget)[0] for y in series] + [[0, n - 1]]))
        if len(idx) <= limit:
            return idx
        if budget <= 8:
            return np.unique(np.linspace(0, n - 1, limit).round().astype(int))
        budget = max(8, int(budget * limit / len(idx) * 0.95))


def _members(batch):
    if batch <= MAX_MEMBERS:
        return list(range(batch))
    return sorted(set(np.linspace(0, batch - 1, MAX_MEMBERS).round().astype(int).tolist()))


#: percentiles of a batch's ``envelope`` (besides its minimum and maximum)
ENVELOPE_PERCENTILES = (5, 50, 95)


def envelope(rows) -> dict:
    """``{"min", "max", "p5", "p50", "p95"}`` across the members (columns) of ``rows``
    (``(samples, members)``), NaN-aware: a member that failed alone is NaN from its failure
    on and left out; a sample where every member is NaN is NaN."""
    import warnings
    rows = np.asarray(rows, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN samples: NaN, no warning
        out = {"min": np.nanmin(rows, axis=1), "max": np.nanmax(rows, axis=1)}
        pct = np.nanpercentile(rows, ENVELOPE_PERCENTILES, axis=1)
    for q, values in zip(ENVELOPE_PERCENTILES, pct):
        out[f"p{q}"] = values
    return out


def data_event(result, span=None) -> dict:
    """``{"time", "signals", "units", "members", "batch", "rows", "span"}`` of the rows so
    far (decimated); a batch run also ``envelope``: per signal element, the minimum,
    maximum and percentiles across ALL its members (not only the ones sent) at the sent
    times.  ``span``: the run's ``(start, stop)`` (the scopes' time axis)."""
    time = np.array(result.time, dtype=float)
    n = len(time)
    names = list(result.names)
    batch = int(getattr(result, "batch", 1) or 1)
    members = _members(batch)
    series, keys = [], []
    for name in names:
        sig = np.asarray(result.signal(name))[:n]
        width = sig.shape[2] if sig.ndim == 3 else 1
        sig = sig.reshape(n, -1, width)
        for e in range(width):
            key = name if width == 1 else f"{name}[{e}]"
            cols = [sig[:, min(m, sig.shape[1] - 1), e] for m in members]
            keys.append((key, name, cols, sig[:, :, e]))
            series.extend(cols)
    idx = common_index(series, n) if n else np.arange(0)
    signals, units, envelopes = {}, {}, {}
    for key, name, cols, every in keys:
        signals[key] = [np.asarray(c, dtype=float)[idx] for c in cols]
        units[key] = result.units.get(name)
        if batch > 1:
            envelopes[key] = envelope(every[idx])
    out = {"time": time[idx], "signals": signals, "units": units, "members": members, "batch": batch,
           "rows": n}
    if span is not None:
        out["span"] = [float(span[0]), float(span[1])]
    if batch > 1:
        out["envelope"] = envelopes
    return out


def step_metrics(result) -> dict:
    """Step metrics of every signal drawn with a step reference, as ``simwire run --plot``
    shows them: ``{"rec.angle": {"overshoot_percent", "rise_time", "settling_time", "final", ...}}``
    (batch runs: member 0's, plus ``members``: one entry per member)."""
    from ..plotting import overlay_map, panel_metrics
    if not len(result.time):
        return {}
    try:
        over = overlay_map(result, list(result.names))
    except (KeyError, ValueError):
        return {}
    time = np.asarray(result.time, dtype=float)
    out = {}
    for name, refs in over.items():
        sig = np.asarray(result.signal(name))
        ref = np.asarray(result.signal(refs[0]))
        width = sig.shape[2]
        for e in range(width):
            key = name if width == 1 else f"{name}[{e}]"
            per = []
            for m in range(min(sig.shape[1], MAX_MEMBERS)):
                rows = panel_metrics(time, ref[:, [m % ref.shape[1]], :], sig[:, [m], :], element=e)
                per.append(_metric_dict(rows[0][1], sig[-1, m, e]) if rows else None)
            if per[0] is None and not any(per):
                continue
            entry = dict(per[0] or {})
            if sig.shape[1] > 1:
                entry["members"] = per
            out[key] = entry
    return out


def _metric_dict(m, final) -> dict:
    return {"overshoot_percent": m.overshoot, "rise_time": m.rise_time, "settling_time": m.settling_time,
            "final": float(final), "step_time": m.step_time, "step_size": m.step_size, "iae": m.iae,
            "steady_state_error": m.steady_state_error}


# ----------------------------------------------------------------------------- runs
class Run:
    """One queued, running or finished run and its event history."""

    _ids = itertools.count(1)

    def __init__(self, folder, path, display, overrides, sweep=(), monte_carlo=(), seed=None, kind="run",
                 spec=None):
        self.id = f"{_time.strftime('%Y%m%d-%H%M%S')}-{next(self._ids):03d}-{secrets.token_hex(2)}"
        self.folder, self.path, self.display = Path(folder), Path(path), display
        self.overrides, self.sweep, self.monte_carlo, self.seed = overrides, list(sweep), list(monte_carlo), seed
        self.kind, self.spec = kind, spec
        self.tune_options: dict = {}
        self.status = "queued"
        self.reason = None
        self.metrics: dict = {}
        self.meta: dict = {}
        self.out_dir: Path | None = None
        self.stop_requested = False
        self._next_data = 0.0
        self.finished = threading.Event()
        self._lock = threading.Lock()
        self._last: dict = {}
        self._convergence: list = []
        self._listeners: list = []

    # events
    def emit(self, name, payload) -> None:
        text = dumps(payload)
        with self._lock:
            if name == "convergence":
                self._convergence.append(text)
            else:
                self._last[name] = text
            listeners = list(self._listeners)
        for loop, q in listeners:
            try:
                loop.call_soon_threadsafe(q.put_nowait, (name, text))
            except RuntimeError:  # that loop has closed
                pass

    def subscribe(self, loop, q) -> list:
        """Register a listener; the events to replay first, ``done`` last if the run ended."""
        with self._lock:
            replay = [("progress", self._last["progress"])] if "progress" in self._last else []
            replay += [("convergence", t) for t in self._convergence]
            if "data" in self._last:
                replay.append(("data", self._last["data"]))
            if "done" in self._last:
                replay.append(("done", self._last["done"]))
            else:
                self._listeners.append((loop, q))
        return replay

    def unsubscribe(self, q) -> None:
        with self._lock:
            self._listeners = [(lp, qq) for lp, qq in self._listeners if qq is not q]

    def state(self) -> dict:
        out = None
        if self.out_dir is not None:
            try:
                out = self.out_dir.relative_to(self.folder.resolve()).as_posix()
            except ValueError:
                out = str(self.out_dir)
        return {"run": self.id, "path": self.display, "status": self.status, "done": self.finished.is_set(),
                "reason": self.reason, "out_dir": out, "metrics": self.metrics, "meta": self.meta}

    # the worker's side
    def monitor(self, result) -> None:
        """``Model.run(monitor=...)``: progress and scopes so far; stop when asked."""
        if self.stop_requested:
            raise KeyboardInterrupt
        n = len(result.time)
        if n:
            t = float(result.time[n - 1])
            self.emit("progress", {"fraction": self._fraction(t), "t": t})
            now = _time.perf_counter()
            if now >= self._next_data:  # scopes cost at most ~10 % of the run's thread
                self.emit("data", data_event(result, self._span))
                spent = _time.perf_counter() - now
                self._next_data = now + max(0.0, 10 * spent - MONITOR_SLACK_S)
        if self.stop_requested:
            raise KeyboardInterrupt

    def _fraction(self, t) -> float:
        t0, t1 = self._span
        return float(min(1.0, max(0.0, (t - t0) / (t1 - t0)))) if t1 > t0 else 1.0

    def execute(self) -> None:
        if self.stop_requested:
            self._finish("interrupted", "stopped before it started")
            return
        self.status = "running"
        try:
            if self.kind == "tune":
                self._tune()
            else:
                self._simulate()
        except DiagramError as exc:
            self._finish("failed", str(exc))
        except Exception as exc:  # noqa: BLE001 - a run's failure is reported, the worker goes on
            self._finish("failed", f"{type(exc).__name__}: {exc}")

    def _simulate(self) -> None:
        from ..compiler import compile as compile_model
        from ..diagram import load_diagram
        from ..errors import SimwireError
        from ..sweep import combine, parse_sweeps
        diagram = load_diagram(self.path, overrides=self.overrides)
        check_file_overrides(self.folder, diagram, self.overrides)
        batch = parse_sweeps(self.sweep) if self.sweep else None
        extra = {"workbench": {"run": self.id, "path": self.display}}
        if self.monte_carlo:
            from ..montecarlo import draw_seed, monte_carlo_batch, monte_carlo_meta
            from ..sweep import Batch
            seed = self.seed if self.seed is not None else draw_seed()
            batch = combine(batch or Batch(), monte_carlo_batch(self.monte_carlo, diagram, seed=seed))
            extra["monte_carlo"] = monte_carlo_meta(self.monte_carlo, seed)
        model = compile_model(diagram, batch=batch, warn=False)
        self._span = (float(diagram.time.start or 0), float(diagram.time.stop or 0))
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", diagram.name or self.path.stem) or "diagram"
        self.out_dir = self.folder.resolve() / "out" / "workbench" / safe / self.id
        failures = "alone" if model.batch > 1 else "stop"
        try:
            result = model.run(out_dir=self.out_dir, quiet=True, monitor=self.monitor, failures=failures,
                               extra_meta=extra)
        except SimwireError as exc:
            result = getattr(exc, "result", None)
            if result is None:
                raise
        status = result.meta.get("status") or "failed"
        if status == "terminated":  # an FMU ended the run: a normal end; SIGTERM: as Ctrl-C
            status = "completed" if (result.meta.get("terminated_by") or {}).get("block") else "interrupted"
        if status not in ("completed", "interrupted"):
            status = "failed"
        self.emit("progress", {"fraction": self._fraction(float(result.meta.get("t_end", 0.0))),
                               "t": result.meta.get("t_end")})
        self.emit("data", data_event(result, self._span))
        self.metrics = step_metrics(result)
        self.meta = {k: result.meta.get(k) for k in ("wall_time_s", "steps_done", "t_end", "batch",
                                                     "members_failed", "files")}
        self._finish(status, result.meta.get("reason"))

    def _tune(self) -> None:
        """``simwire tune`` in this thread: a ``convergence`` event per iteration, stop
        between iterations, ``tune.json`` as the CLI writes it (``TuneResult.write_json``)."""
        from ..tune.evaluate import EvaluationSetup, SwarmEvaluator
        from ..tune.run import TuneResult, run_optimizer
        from ..tune.spec import load_spec
        spec = load_spec(self.spec)
        o = self.tune_options or {}
        spec = spec.with_optimizer(o.get("optimizer"), iterations=o.get("iterations"),
                                   particles=o.get("particles"), seed=o.get("seed"))
        setup = EvaluationSetup.create(self.path, spec)
        local = SwarmEvaluator(setup)
        iterations = int(spec.options.get("iterations") or 1)
        self._span = (0.0, float(iterations))

        def callback(k, _x, best_cost, costs):
            costs = np.asarray(costs, dtype=float)
            finite = costs[np.isfinite(costs)]
            self.emit("convergence", {"iteration": k + 1, "best": float(best_cost),
                                      "mean": float(finite.mean()) if finite.size else None})
            self.emit("progress", {"fraction": self._fraction(k + 1), "t": None, "iteration": k + 1})
            if self.stop_requested:
                raise KeyboardInterrupt

        started = _time.perf_counter()
        try:
            opt = run_optimizer(spec, local, callback)
        except KeyboardInterrupt:
            self._finish("interrupted", "stopped by the page")
            return
        wall = _time.perf_counter() - started
        tracking, terms = local.breakdown(np.vstack([local.initial, opt.x]))
        total = np.sum(list(terms.values()), axis=0)
        total = np.where(np.isfinite(total), total, spec.penalty)
        result = TuneResult(str(self.path), spec, spec.names, opt, local.initial, float(total[0]),
                            float(total[1]), wall, 1, None, int(getattr(local, "failures", 0)), tracking, terms)
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.path.stem) or "diagram"
        self.out_dir = self.folder.resolve() / "out" / "workbench" / safe / self.id
        result.write_json(self.out_dir / "tune.json")
        self.meta = {"best": result.best, "best_cost": float(opt.cost), "initial_cost": float(total[0]),
                     "iterations": opt.iterations, "wall_time_s": wall, "files": ["tune.json"]}
        self._finish("completed", None)

    def _finish(self, status, reason) -> None:
        self.status, self.reason = status, reason
        self.finished.set()
        self.emit("done", {"status": status, "reason": reason, "meta": self.meta, "metrics": self.metrics,
                           "out_dir": self.state()["out_dir"], "run": self.id})


class Session:
    """One worker thread and its FIFO queue: one run at a time, the others wait."""

    def __init__(self, name="default"):
        self.name = name
        self.runs: dict = {}
        self._queue: queue.Queue = queue.Queue()
        self._waiting: list = []
        self._current: Run | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._work, name=f"simwire-workbench-{name}", daemon=True)
        self._thread.start()

    def submit(self, run: Run) -> int:
        """Queue ``run``; how many runs are ahead of it (running or waiting)."""
        with self._lock:
            if self._closed:
                raise DiagramError("the workbench is shutting down")
            if len(self._waiting) >= MAX_QUEUED:
                raise DiagramError(f"{MAX_QUEUED} runs are already waiting: stop some first")
            ahead = len(self._waiting) + (self._current is not None)
            self._waiting.append(run)
            self.runs[run.id] = run
            self._forget_old()
        self._queue.put(run)
        return ahead

    def _forget_old(self):
        done = [r for r in self.runs.values() if r.finished.is_set()]
        for r in done[:max(0, len(done) - KEEP_FINISHED)]:
            self.runs.pop(r.id, None)

    def _work(self):
        while True:
            run = self._queue.get()
            if run is None:
                return
            with self._lock:
                if run in self._waiting:
                    self._waiting.remove(run)
                self._current = run
            try:
                run.execute()
            finally:
                with self._lock:
                    self._current = None

    def stop(self, run_id) -> bool:
        run = self.runs.get(run_id)
        if run is None:
            return False
        run.stop_requested = True
        return True

    def close(self, timeout=10.0) -> None:
        """Stop every run (the current one as after Ctrl-C) and end the worker."""
        with self._lock:
            self._closed = True
            pending = list(self._waiting) + ([self._current] if self._current else [])
        for run in pending:
            run.stop_requested = True
        self._queue.put(None)
        self._thread.join(timeout)


class Runs:
    """The sessions of one workbench (one per access token; the server has one)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self._sessions: dict = {}
        self._lock = threading.Lock()

    def session(self, name="default") -> Session:
        with self._lock:
            if name not in self._sessions:
                self._sessions[name] = Session(name)
            return self._sessions[name]

    def find(self, run_id) -> Run | None:
        with self._lock:
            sessions = list(self._sessions.values())
        for s in sessions:
            if run_id in s.runs:
                return s.runs[run_id]
        return None

    def close(self) -> None:
        with self._lock:
            sessions = list(self._sessions.values())
        for s in sessions:
            s.close()
