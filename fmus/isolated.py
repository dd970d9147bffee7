"""FMUs run out of process: a crash or a hang in an FMU cannot take simwire with it.

An FMU is native code from an arbitrary source, loaded into the process that runs it.  If
it writes through a null pointer the whole simulation dies (exit 139, no ``meta.json``);
if it loops forever in ``doStep`` it never returns to Python, so Ctrl-C is never acted
on.  An *isolated* FMU block (``isolate: true`` in the diagram, ``--isolate-fmus`` on the
command line, :func:`isolate_fmus` from Python) runs its instances -- all batch members of
the block -- in one worker process::

    python -m simwire.fmus.isolated REQUEST_FD REPLY_FD PARENT_PID

The parent extracts the archive and owns the folder: it deletes it however the worker
ends.  The worker builds the same :class:`~simwire.fmus._fmi_exchange.Exchange` the
in-process block uses, from the same :class:`~simwire.fmus._fmi_exchange.Plan`, so the
numbers are identical.  They talk over two pipes, one request and one reply at a time,
each a length-prefixed message: a pickle for starting and stopping, raw float64 rows for
the exchange of a step (pickling numpy arrays would cost as much as the round trip).
When no output feeds through, the reply to ``doStep`` carries the next communication
point's outputs, so a step costs one round trip: some 30-60 microseconds on a loaded
2-core machine, against 10-20 for the whole in-process step of a small FMU.

Failures.  Before every FMI call the worker notes the instance, the function and the
simulation time in a small file shared with the parent (``mmap``), so that when it dies
the parent can still say where: ``FMU 'x.fmu', fmi2DoStep(), t = 0.5 s: the FMU crashed:
its worker process was killed by signal 11 (SIGSEGV) (block 'lag', instance 'lag')``.
That is an ordinary :class:`~simwire.errors.FMUError`, so the master keeps the results so
far and writes ``meta.json`` (status failed).  Ctrl-C or SIGTERM in the parent interrupt
its wait for a reply and the worker is killed; ``isolate: {timeout: S}`` bounds each
request (starting every instance; one communication step), Python's own start-up of the
worker not included.  The worker ignores Ctrl-C from the terminal (the parent decides),
and if the parent itself is killed, the worker deletes the extraction folder and exits.

Logging.  Every message an FMU logs in the worker is sent to the parent as it is logged
(a :data:`LOGGED` message before the reply), and the parent shows it as an in-process
block does (:func:`~simwire.fmus._fmi_units.emit_message`: with ``log`` on, the terminal
and the Python logger ``simwire.fmu``), also the messages sent just before a crash.
Errors quote the FMU's last messages as in process (the worker makes their text).
"""

from __future__ import annotations

import itertools
import logging
import mmap
import os
import pickle
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time as _time
import weakref
from pathlib import Path

import numpy as np

from simwire.errors import FMUError, SimulationTerminated

from . import _fmi_units
from ._fmi_exchange import Exchange, Plan

LOG = logging.getLogger("simwire.fmus")
_HEADER = struct.Struct("<Qc")           # body length, kind of message
_TIME = struct.Struct("<d")
_TRACE = struct.Struct("<dI52s")         # simulation time, batch member, FMI function
#: kinds of message: a pickle, or the hot path's raw float64 rows (no pickling of arrays,
#: which would cost as much as the round trip itself)
PICKLED, OUTPUTS, UPDATE, VALUES, DONE = b"P", b"O", b"U", b"V", b"D"
#: a message the FMU logged (a pickled record of :func:`~simwire.fmus._fmi_units.emit_message`),
#: sent by the worker as it is logged, before the reply, and emitted by the parent
LOGGED = b"L"
#: seconds a healthy worker gets to terminate and free its instances before it is killed
CLOSE_TIMEOUT = 10.0
#: seconds a new worker gets to start Python and import fmpy (not counted in a timeout)
STARTUP_TIMEOUT = 120.0


# ----------------------------------------------------------------------------- wire
def _write(fd: int, kind: bytes, body: bytes = b"") -> None:
    view = memoryview(_HEADER.pack(len(body), kind) + body)
    while view:
        view = view[os.write(fd, view):]


def _send(fd: int, obj) -> None:
    _write(fd, PICKLED, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


class _Reader:
    """Messages ``(kind, body)`` from one pipe, one ``read`` per message when it fits."""

    def __init__(self, fd: int):
        self.fd, self.buf = fd, bytearray()
        self.poller = select.poll()
        self.poller.register(fd, select.POLLIN)

    def read(self, deadline: float | None = None) -> tuple:
        """The next message; EOFError when the writer is gone, TimeoutError after
        ``deadline`` (a ``time.monotonic()`` value)."""
        while True:
            if len(self.buf) >= _HEADER.size:
                size, kind = _HEADER.unpack_from(self.buf)
                end = _HEADER.size + size
                if len(self.buf) >= end:
                    body = bytes(self.buf[_HEADER.size:end])
                    del self.buf[:end]
                    return kind, body
            self._fill(deadline)

    def _fill(self, deadline) -> None:
        if deadline is not None:
            left = deadline - _time.monotonic()
            if left <= 0 or not self.poller.poll(left * 1000):
                raise TimeoutError
        chunk = os.read(self.fd, 1 << 16)  # a signal handler that raises (Ctrl-C) interrupts this
        if not chunk:
            raise EOFError
        self.buf += chunk


class _Rows:
    """Arrays of ``(batch, width)`` values, one per width, as float64 bytes and back."""

    def __init__(self, batch: int, widths):
        self.batch = batch
        edges = np.cumsum([0, *widths])
        self.slices = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]
        self.block = np.empty((batch, int(edges[-1])))

    def pack(self, arrays) -> bytes | None:
        """The arrays' values (a batch of 1 broadcast), None if one is not float64."""
        block = self.block
        for array, sl in zip(arrays, self.slices):
            if getattr(array, "dtype", None) != np.float64:
                return None
            block[:, sl] = array
        return block.tobytes()

    def unpack(self, body, offset: int = 0, copy: bool = False) -> list:
        block = np.frombuffer(body, np.float64, offset=offset).reshape(self.batch, -1)
        return [block[:, sl].copy() if copy else block[:, sl] for sl in self.slices]


def _rows_of(plan: Plan) -> dict:
    """The rows of each kind of message: early inputs, late inputs, outputs."""
    return {OUTPUTS: _Rows(plan.batch, [w for _i, _n, w in plan.early]),
            UPDATE: _Rows(plan.batch, [w for _i, _n, w in plan.late]),
            VALUES: _Rows(plan.batch, [w for _n, w in plan.outputs])}


def _payload(exc: FMUError) -> tuple:
    return str(exc), exc.fmu, exc.function, exc.time, getattr(exc, "status", None)


def _ended(exc: SimulationTerminated) -> tuple:
    return str(exc), exc.block, exc.instance, exc.time, exc.step_from


def _rebuild_ended(payload) -> SimulationTerminated:
    text, block, instance, time, step_from = payload
    return SimulationTerminated(text, block=block, instance=instance, time=time, step_from=step_from)


def _rebuild(payload) -> FMUError:
    """The worker's :class:`FMUError` again, with its attributes and its exact text."""
    text, fmu, function, time, status = payload
    prefix = str(FMUError("", fmu=fmu, function=function, time=time))
    error = FMUError(text[len(prefix):] if text.startswith(prefix) else text,
                     fmu=fmu, function=function, time=time)
    error.status = status
    return error


# ----------------------------------------------------------------------------- parent side
class IsolatedExchange:
    """The parent's end of a worker running the instances of one FMU block.

    Same interface as :class:`~simwire.fmus._fmi_exchange.Exchange`: :meth:`start`,
    :meth:`outputs`, :meth:`update`, :meth:`close`, :meth:`save_state`, :meth:`restore_state`.

    Parameters
    ----------
    plan : Plan
    folder : Path
        The extracted archive; the caller deletes it after :meth:`close`.
    timeout : float, optional
        Seconds one request (starting every instance, or one communication step) may
        take before the worker is killed and an :class:`FMUError` raised; None waits as
        long as it takes.
    """

    def __init__(self, plan: Plan, folder, timeout: float | None = None):
        self.plan, self.folder, self.timeout = plan, Path(folder), timeout
        self._early = [i for i, _n, _w in plan.early]
        self._late = [i for i, _n, _w in plan.late]
        self._rows = _rows_of(plan)
        self._proc = self._trace = self._reader = None
        self._fds: list[int] = []
        self._busy = False        # a request is out: the worker's state is unknown
        self._prefetched = None   # (time, reply) of the outputs sent with the last doStep
        self._discarded: list = []  # keys of saved states garbage collected, to free in the worker

    def start(self) -> None:
        """Start the worker; it instantiates every instance and enters initialization mode
        (left as in ``Exchange``: at the first outputs, or before the first ``doStep``)."""
        trace_fd, trace_path = tempfile.mkstemp(prefix=".simwire-trace-", dir=self.folder)
        with os.fdopen(trace_fd, "wb+") as f:
            f.write(bytes(_TRACE.size))
            f.flush()
            self._trace = mmap.mmap(f.fileno(), _TRACE.size, access=mmap.ACCESS_READ)
        self._spawn()
        message = ("start", self.plan.packed(), str(self.folder), trace_path)
        self._keep(self.plan.t0, self._request(PICKLED, pickle.dumps(message)))

    def _spawn(self) -> None:
        request_r, request_w = os.pipe()
        reply_r, reply_w = os.pipe()
        self._fds, self._reader = [request_w, reply_r], _Reader(reply_r)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "simwire.fmus.isolated", str(request_r), str(reply_w),
                 str(os.getpid())], stdin=subprocess.DEVNULL, pass_fds=(request_r, reply_w))
        except OSError as exc:
            raise FMUError(f"cannot start a worker process: {exc}", fmu=self.plan.fmu,
                           function="start worker", time=self.plan.t0) from None
        finally:
            for fd in (request_r, reply_w):  # the worker's ends: EOF here once it is gone
                os.close(fd)
        try:  # its hello: Python is up, fmpy imported; from here on the FMU's time counts
            self._read(_time.monotonic() + STARTUP_TIMEOUT)
        except (EOFError, TimeoutError):
            raise self._died() from None

    def outputs(self, t: float, u) -> list:
        """The outputs at ``t`` after setting the early inputs (see ``Exchange.outputs``)."""
        kept, self._prefetched = self._prefetched, None
        if kept is not None and abs(kept[0] - t) <= 1e-9 * max(1.0, abs(t)):
            return self._outputs_of(kept[1])
        return self._outputs_of(self._values_request(OUTPUTS, t, [u[i] for i in self._early]))

    def update(self, t: float, u) -> None:
        """Set the late inputs and ``doStep`` every instance from ``t`` to ``t + H``."""
        self._prefetched = None
        self._keep(t + self.plan.step, self._values_request(UPDATE, t, [u[i] for i in self._late]))

    def _keep(self, t: float, reply) -> None:
        if reply is not None:
            self._prefetched = (t, reply)

    @staticmethod
    def _outputs_of(reply) -> list:
        kind, value = reply
        if kind == "error":  # reading them failed: raised where the in-process block raises it
            raise _rebuild(value)
        return value

    def _values_request(self, kind: bytes, t: float, arrays):
        """``outputs``/``update`` as raw rows (as a pickle for inputs that are not floats)."""
        body = self._rows[kind].pack(arrays)
        if body is None:
            op = "outputs" if kind == OUTPUTS else "update"
            return self._request(PICKLED, pickle.dumps((op, t, arrays)))
        return self._request(kind, _TIME.pack(t) + body)

    def close(self) -> None:
        """Ask the worker to free its instances, kill it if it does not; never raises an
        error (Ctrl-C still interrupts the wait and the worker is killed)."""
        proc, self._proc = self._proc, None
        try:
            if proc is not None and not self._busy and proc.poll() is None:
                self._close_worker(proc)
        finally:
            if proc is not None and proc.poll() is None:
                proc.kill()
            if proc is not None:
                proc.wait()
            for fd in self._fds:
                os.close(fd)
            self._fds = []
            if self._trace is not None:
                self._trace.close()
                self._trace = None

    def _close_worker(self, proc) -> None:
        """Let the worker terminate and free its instances (within the block's timeout, at
        most :data:`CLOSE_TIMEOUT`), then exit; :meth:`close` kills it if it does not."""
        limit = min(self.timeout or CLOSE_TIMEOUT, CLOSE_TIMEOUT)
        try:
            _send(self._fds[0], ("close",))
            self._read(_time.monotonic() + limit)
        except (OSError, EOFError, TimeoutError):
            LOG.warning("the worker process of FMU '%s' (%s) did not free its instances within "
                        "%g s; it was killed", self.plan.fmu, self.plan.where, limit)
            return
        try:
            proc.wait(CLOSE_TIMEOUT)  # freed: only Python's own exit is left
        except subprocess.TimeoutExpired:
            pass

    # ------------------------------------------------------------------ requests
    def _request(self, kind: bytes, body: bytes):
        """Send one request and return its reply's value: None, ``("outputs", arrays)`` or
        ``("error", payload)``; every way the worker can fail becomes an :class:`FMUError`."""
        self._busy = True
        deadline = None if self.timeout is None else _time.monotonic() + self.timeout
        try:
            _write(self._fds[0], kind, body)
            kind, body = self._read(deadline)
        except (EOFError, BrokenPipeError):
            raise self._died() from None
        except TimeoutError:
            raise self._timed_out() from None
        self._busy = False
        if kind == VALUES:
            return "outputs", self._rows[VALUES].unpack(body, copy=True)
        if kind == DONE:
            return None
        status, value = pickle.loads(body)
        if status == "ok":
            return value
        if status == "fmu_error":
            raise _rebuild(value)
        if status == "terminated":  # the FMU asked to end the simulation: a normal end
            raise _rebuild_ended(value)
        raise self._error(f"its worker process failed: {value}")

    def _read(self, deadline: float | None) -> tuple:
        """The worker's next reply, emitting the FMU messages it sends before it (as the
        in-process block does: terminal and logger ``simwire.fmu``), also those sent
        just before the worker died or while it hangs."""
        while True:
            kind, body = self._reader.read(deadline)
            if kind != LOGGED:
                return kind, body
            try:
                record = pickle.loads(body)
            except Exception:  # noqa: BLE001 - a message must not fail the run
                continue
            _fmi_units.emit_message(record)

    # ------------------------------------------------------------------ FMU state
    def save_state(self) -> "SavedIsolated":
        """The worker's :meth:`Exchange.save_state` (kept there, under a key) and the
        outputs prefetched here.

        Raises
        ------
        FMUError
            As :meth:`Exchange.save_state` (e.g. the FMU cannot get its state).
        """
        reply = self._request(PICKLED, pickle.dumps(("save", self._take_discarded())))
        return SavedIsolated(self, reply[1], _copied(self._prefetched))

    def restore_state(self, saved: "SavedIsolated") -> None:
        """The worker's :meth:`Exchange.restore_state` of ``saved`` (from :meth:`save_state`
        of this worker)."""
        if saved.exchange is not self or saved.freed or self._proc is None:
            raise FMUError(f"the saved FMU state cannot be restored: it was freed or made by "
                           f"another worker process (the units were restarted since) "
                           f"({self.plan.where})", fmu=self.plan.fmu, function="restore state",
                           time=self.plan.t0)
        self._request(PICKLED, pickle.dumps(("restore", saved.key, self._take_discarded())))
        self._prefetched = _copied(saved.prefetched)  # the master may keep what it is given

    def discard_state(self, key: int) -> None:
        """Free the worker's saved state ``key`` with the next request (not now: this
        runs at garbage collection, possibly while a request is out)."""
        self._discarded.append(key)

    def _take_discarded(self) -> list:
        keys, self._discarded = self._discarded, []
        return keys

    def pending_termination(self) -> SimulationTerminated | None:
        """The worker's :meth:`Exchange.pending_termination` (a request made in the last
        step of a run), or None; None too when the worker is gone."""
        if self._proc is None or self._busy or self._proc.poll() is not None:
            return None
        reply = self._request(PICKLED, pickle.dumps(("pending",)))
        return _rebuild_ended(reply) if reply is not None else None

    def _where(self) -> tuple:
        """``(instance, function, time)`` of the FMI call the worker noted last."""
        t, member, function = _TRACE.unpack(self._trace[:_TRACE.size])
        function = function.rstrip(b"\0").decode()
        instances = self.plan.instances
        if not function:  # no FMI call yet: the worker failed while starting
            return instances[0], "start worker", self.plan.t0
        return instances[min(member, len(instances) - 1)], function, t

    def _error(self, text: str) -> FMUError:
        instance, function, t = self._where()
        return FMUError(f"{text} ({self.plan.where}, instance '{instance}')", fmu=self.plan.fmu,
                        function=function, time=t)

    def _died(self) -> FMUError:
        try:
            code = self._proc.wait(CLOSE_TIMEOUT)  # its pipe is closed: it is exiting
        except subprocess.TimeoutExpired:
            self._proc.kill()
            code = self._proc.wait()
        if code >= 0:
            error = self._error(f"its worker process ended unexpectedly with exit status {code}")
            error.signal = None
            return error
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = None
        error = self._error(f"the FMU crashed: its worker process was killed by signal {-code}"
                            + (f" ({name})" if name else ""))
        error.signal = name or str(-code)  # a name, as SimulationInterrupted.signal has it
        return error

    def _timed_out(self) -> FMUError:
        self._proc.kill()
        self._proc.wait()
        return self._error(f"did not return within {self.timeout:g} s (isolate: {{timeout: "
                           f"{self.timeout:g}}}); its worker process was killed")


class SavedIsolated:
    """A saved point of an :class:`IsolatedExchange`: the key of the worker's
    :class:`~simwire.fmus._fmi_exchange.SavedExchange` and the parent's prefetched outputs.

    Its worker-side FMU states are freed with the next request after :meth:`free` or
    garbage collection, and all of them when the worker closes.
    """

    def __init__(self, exchange: IsolatedExchange, key: int, prefetched):
        self.exchange, self.key, self.prefetched = exchange, key, prefetched
        self._finalizer = weakref.finalize(self, exchange.discard_state, key)

    @property
    def freed(self) -> bool:
        return not self._finalizer.alive

    def free(self) -> None:
        """Let the worker free the FMU states (with the next request)."""
        self._finalizer()


def _copied(kept):
    """A prefetched ``(time, reply)`` with fresh output arrays (None stays None)."""
    if kept is None:
        return None
    t, (kind, value) = kept
    return t, (kind, [v.copy() for v in value] if kind == "outputs" else value)


def isolate_fmus(model, timeout: float | None = None):
    """Run every FMU block of a compiled model in its own worker process.

    What ``--isolate-fmus`` does to the model ``simwire run`` compiles.

    Parameters
    ----------
    model : simwire.master.Model
    timeout : float, optional
        Seconds starting the instances or one communication step may take; None keeps
        each block's own (or no limit).

    Returns
    -------
    simwire.master.Model
        The same model, for chaining.
    """
    from .fmu_block import fmu_blocks
    for blk in fmu_blocks(model):
        blk.isolate(timeout)
    model.set_engine(model.requested_engine)  # C cannot call a worker's instances
    return model


# ----------------------------------------------------------------------------- worker side
class _Tracer:
    """Notes the FMI call about to run in the shared trace file (read after a crash)."""

    def __init__(self, path: str):
        with open(path, "r+b") as f:
            self.map = mmap.mmap(f.fileno(), _TRACE.size)
        self.clock = None

    def wrap(self, member: int, function: str, call):
        name, pack, target = function.encode()[:52], _TRACE.pack_into, self.map

        def traced(*args):
            pack(target, 0, self.clock.time, member, name)
            return call(*args)
        return traced


class _Worker:
    """The worker's state: one :class:`Exchange`, run request by request."""

    def __init__(self):
        self.exchange = None
        self.folder = None  # the parent's extraction folder, removed here only if it dies
        self.prefetch = False
        self.rows = {}
        self.saved: dict = {}  # key -> SavedExchange (see IsolatedExchange.save_state)
        self.keys = itertools.count(1)

    def handle(self, kind: bytes, body: bytes) -> tuple:
        """``(kind, body, last)``: the reply to one request and whether it is the last."""
        try:
            if kind != PICKLED:  # the hot path: outputs or update with raw rows
                t = _TIME.unpack_from(body)[0]
                u = self.rows[kind].unpack(body, _TIME.size)
                reply = self.op_outputs(t, u) if kind == OUTPUTS else self.op_update(t, u)
                return (*self._reply(reply), False)
            op, *args = pickle.loads(body)
            if op == "close":
                self.close()
                return PICKLED, pickle.dumps(("ok", None)), True
            return (*self._reply(getattr(self, "op_" + op)(*args)), False)
        except FMUError as exc:
            return PICKLED, pickle.dumps(("fmu_error", _payload(exc))), False
        except SimulationTerminated as exc:
            return PICKLED, pickle.dumps(("terminated", _ended(exc))), False
        except Exception as exc:  # noqa: BLE001 - a bug here must reach the parent as text
            LOG.debug("worker request failed", exc_info=True)
            return PICKLED, pickle.dumps(("error", f"{type(exc).__name__}: {exc}")), False

    def _reply(self, value) -> tuple:
        """``(kind, body)`` for a value: None, ``("outputs", arrays)`` or ``("error", ...)``."""
        if value is None:
            return DONE, b""
        if value[0] == "outputs":
            return VALUES, self.rows[VALUES].pack(value[1])
        return PICKLED, pickle.dumps(("ok", value))

    def op_start(self, plan: Plan, folder: str, trace_path: str):
        import fmpy
        self.folder = folder
        self.rows = _rows_of(plan)
        tracer = _Tracer(trace_path)
        md = fmpy.read_model_description(folder, validate=False)  # validated by the parent
        self.exchange = Exchange(plan, md, folder, wrap=tracer.wrap)
        tracer.clock = self.exchange.clock
        self.exchange.start()
        self.prefetch = not plan.early  # outputs depend on nothing set after doStep
        return self._outputs(plan.t0)

    def op_pending(self):
        ended = self.exchange.pending_termination() if self.exchange is not None else None
        return None if ended is None else _ended(ended)

    def op_save(self, discarded):
        self._free(discarded)
        key = next(self.keys)
        self.saved[key] = self.exchange.save_state()
        return "state", key

    def op_restore(self, key, discarded):
        self._free(discarded)
        self.exchange.restore_state(self.saved[key])

    def _free(self, keys) -> None:
        for key in keys:
            saved = self.saved.pop(key, None)
            if saved is not None:
                saved.free()

    def op_outputs(self, t, u):
        return "outputs", self.exchange.outputs(t, u)

    def op_update(self, t, u):
        self.exchange.update(t, u)
        return self._outputs(t + self.exchange.plan.step)

    def _outputs(self, t):
        """The next point's outputs, read now (nothing changes them before then), or
        the error reading them gave, for the parent to raise when they are asked for."""
        if not self.prefetch:
            return None
        try:
            return "outputs", self.exchange.outputs(t, ())
        except FMUError as exc:
            return "error", _payload(exc)

    def close(self) -> None:
        self._free(list(self.saved))  # while the instances they belong to still exist
        if self.exchange is not None:
            self.exchange.close()
            self.exchange = None


def _guard(parent: int, request_fd: int, worker: _Worker) -> None:
    """Leave Ctrl-C to the parent, outlive it by no more than a moment, keep FMU output
    off the pipes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C reaches us too
    threading.Thread(target=_watch_parent, args=(request_fd, worker), daemon=True).start()
    if os.getppid() != parent:  # the parent died before the watch began
        os._exit(1)
    os.dup2(2, 1)  # an FMU's printf goes to stderr


def _watch_parent(request_fd: int, worker: _Worker) -> None:
    """When the parent is gone (its end of the request pipe closed: killed, or ended by a
    signal it does not handle), delete the extraction folder it can no longer delete and
    exit, even while the FMU hangs in a call (ctypes releases the GIL during calls)."""
    poller = select.poll()
    poller.register(request_fd, 0)  # no events asked for: only hang-up and error come
    while not poller.poll():
        pass
    if worker.folder is not None:
        shutil.rmtree(worker.folder, ignore_errors=True)
    os._exit(1)


def serve(request_fd: int, reply_fd: int, worker: _Worker | None = None) -> None:
    """Answer requests until ``close`` or until the parent goes away."""
    worker = worker or _Worker()
    reader = _Reader(request_fd)
    try:
        while True:
            try:
                kind, body = reader.read()
            except EOFError:
                break
            kind, body, last = worker.handle(kind, body)
            _write(reply_fd, kind, body)
            if last:
                break
    finally:
        worker.close()


def main(argv=None) -> int:
    request_fd, reply_fd, parent = map(int, sys.argv[1:] if argv is None else argv)
    worker = _Worker()
    _guard(parent, request_fd, worker)
    import fmpy.fmi2  # noqa: F401 - imported before the hello, outside any timeout
    import fmpy.fmi3  # noqa: F401
    # the FMU's messages go to the parent as they are logged (it emits them; they would
    # otherwise reach the terminal only, and not the parent's Python logging)
    _fmi_units.set_message_sink(
        lambda record: _write(reply_fd, LOGGED, pickle.dumps(record, protocol=pickle.HIGHEST_PROTOCOL)))
    try:
        _write(reply_fd, DONE)
        serve(request_fd, reply_fd, worker)
    except BrokenPipeError:  # the parent went away mid-reply
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
