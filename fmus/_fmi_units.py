"""One running FMU instance behind a version-independent interface (FMI 2.0 and 3.0).

:class:`Unit2` and :class:`Unit3` wrap fmpy's low-level classes (``FMU2Slave``,
``FMU3Slave``) for one co-simulation instance: load the library, instantiate, set start
values, initialize, exchange values by value reference through preallocated buffers,
``doStep``, and release.  Every FMI call goes through :meth:`Unit._call`, the one place
where a status above warning (discard, error, fatal, pending) or any other failure of
the call becomes a :class:`~simwire.errors.FMUError` naming the FMU, the function, the
simulation time and what the FMU logged just before.

Termination.  An FMU may ask to end the simulation (FMI 2.0: ``fmi2DoStep`` returns
``fmi2Discard`` and ``fmi2GetBooleanStatus(fmi2Terminated)`` is true; FMI 3.0:
``terminateSimulation``), which FMI means as a normal end.  The unit notes the request
(:attr:`Unit.state`) instead of raising; the exchange raises
:class:`~simwire.errors.SimulationTerminated` at the next communication point, after the
master has recorded the outputs there (as FMPy records a last sample and stops).

Logging.  Every message the FMU passes to its logger is kept (the last
:data:`KEPT_MESSAGES`, for the errors of failing calls), also when the FMU was
instantiated with logging off.  With ``log`` on (``log: true``, ``simwire run
--fmu-log``) the instance is created with ``loggingOn`` and every message also goes to
the terminal (stderr) and to the Python logger ``simwire.fmu``, naming block and instance.
"""

from __future__ import annotations

import ctypes
import itertools
import logging
import os
import sys
import weakref
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from simwire.errors import FMUError, SimulationTerminated

LOG = logging.getLogger("simwire.fmu")
#: how many of an instance's last log messages an error reports
KEPT_MESSAGES = 8
#: columns of :attr:`Unit.state`, a float64 row C writes too (the native engine)
INITIALIZED, TERMINATE, STEP_FROM, REACHED, BAD_VALUE, BAD_INPUT = range(6)
STATE_WIDTH = 8
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
FATAL = 4

#: FMI type -> (name part of the get/set functions, numpy dtype), per FMI version
TYPES = {
    2: {"Real": ("Real", np.float64), "Integer": ("Integer", np.int32),
        "Enumeration": ("Integer", np.int32), "Boolean": ("Boolean", np.int32)},
    3: {"Float64": ("Float64", np.float64), "Float32": ("Float32", np.float32),
        "Int8": ("Int8", np.int8), "UInt8": ("UInt8", np.uint8), "Int16": ("Int16", np.int16),
        "UInt16": ("UInt16", np.uint16), "Int32": ("Int32", np.int32), "UInt32": ("UInt32", np.uint32),
        "Int64": ("Int64", np.int64), "UInt64": ("UInt64", np.uint64),
        "Enumeration": ("Int64", np.int64), "Boolean": ("Boolean", np.bool_)},
}


def integer_range(dtype) -> tuple[float, float]:
    """``(lowest value, one past the highest)`` of an integer dtype, as exact doubles: a
    rounded value ``v`` fits exactly when ``low <= v < high`` (NaN never does)."""
    info = np.iinfo(dtype)
    return float(info.min), float(info.max) + 1.0


@dataclass
class Group:
    """Variables of one FMI type exchanged together, with one buffer row per instance.

    ``getter``/``setter`` are the FMI functions (``fmi2GetReal``, ``fmi3SetFloat64``, ...).
    """

    kind: str              # Real, Integer, Boolean, Float64, Int32, ...
    getter: str
    setter: str
    dtype: type
    vrs: object            # ctypes array of value references
    n_vrs: int
    n_values: int
    buf: np.ndarray = field(default=None)
    ptrs: list = field(default_factory=list)

    @classmethod
    def of(cls, version: int, fmi_type: str, vrs, n_values: int) -> "Group":
        kind, dtype = TYPES[version][fmi_type]
        return cls(kind, f"fmi{version}Get{kind}", f"fmi{version}Set{kind}", dtype,
                   (ctypes.c_uint * len(vrs))(*vrs), len(vrs), n_values)

    def allocate(self, batch: int) -> None:
        self.buf = np.zeros((batch, self.n_values), dtype=self.dtype)
        ctype = np.ctypeslib.as_ctypes_type(self.buf.dtype)
        self.ptrs = [self.buf[b].ctypes.data_as(ctypes.POINTER(ctype)) for b in range(batch)]


#: where :meth:`Unit._log` sends its records instead of :func:`emit_message` (None: emit
#: here); an isolated worker sends them to its parent (:mod:`simwire.fmus.isolated`)
_SINK = None


def set_message_sink(sink) -> None:
    """Send every FMU message's record (see :func:`emit_message`) to ``sink(record)``
    instead of emitting it in this process; None emits here again."""
    global _SINK
    _SINK = sink


def emit_message(record) -> None:
    """Show one FMU message, ``(status, label, category, text, log, where, instance,
    block)`` as :meth:`Unit._log` makes it: with ``log`` on, on the terminal (stderr) and to
    the logger ``simwire.fmu`` (naming block and instance); with it off, to that logger
    only (errors reach the user inside the FMUError; warnings only here).  An isolated
    block's parent emits its worker's records with this too."""
    try:
        status, label, category, text, log, where, instance, block = record
        if not log:
            level = logging.WARNING if status == 1 else logging.INFO if status else logging.DEBUG
            LOG.log(level, "%s [%s] %s", instance, label, text)
            return
        where = f"FMU {where}, instance '{instance}'"
        cat = f" {category}:" if category else ""
        print(f"simwire: {where} [{label}]{cat} {text}", file=sys.stderr, flush=True)
        if LOG.hasHandlers():  # someone listens (else only logging's last resort would print it again)
            level = (logging.INFO if status == 0 else logging.WARNING if status in (1, 2)
                     else logging.ERROR)
            LOG.log(level, "%s [%s]%s %s", where, label, cat, text,
                    extra={"fmu_block": block, "fmu_instance": instance,
                           "fmu_status": label, "fmu_category": category})
    except Exception:  # noqa: BLE001 - called from an FMU's logger: must never raise into C
        pass


def _as_ctype(value, ctype):
    """``value`` as an instance of the argument type ``ctype`` (what ctypes' argtypes
    would make of it on every call)."""
    if isinstance(value, ctype):
        return value
    if isinstance(value, ctypes.Array) or isinstance(value, ctypes._Pointer):
        return ctypes.cast(value, ctype)
    return ctype(value)


def make_groups(version: int, variables, widths) -> tuple[list[Group], list[tuple]]:
    """Group ``variables`` (fmpy ModelVariables, ``widths`` values each) by FMI type.

    Returns the groups and, for each variable in order, ``(group, slice)``: where its
    values sit in a row of the group's buffer.
    """
    by_kind: dict[str, list] = {}
    for i, (var, width) in enumerate(zip(variables, widths)):
        by_kind.setdefault(TYPES[version][var.type][0], []).append((i, var, width))
    groups, placement = [], [None] * len(variables)
    for members in by_kind.values():
        group = Group.of(version, members[0][1].type, [v.valueReference for _, v, _ in members],
                         sum(w for _, _, w in members))
        start = 0
        for i, _var, width in members:
            placement[i] = (group, slice(start, start + width))
            start += width
        groups.append(group)
    return groups, placement


class Unit:
    """One FMU instance.  Subclasses fill in the FMI version's calls.

    Parameters
    ----------
    fmu : str
        How messages name the FMU (its file name).
    where : str
        The block it belongs to, for messages.
    clock : object
        Whose ``time`` attribute is the current communication point (shared by the
        instances of a block, so that one assignment per exchange dates every message).
    """

    version = 0

    def __init__(self, description, folder, fmu: str, where: str, instance_name: str, clock,
                 block: str | None = None, log: bool = False):
        self.md, self.folder, self.clock = description, folder, clock
        self.fmu, self.where, self.instance_name = fmu, where, instance_name
        self.block, self.log = block, bool(log)
        self.slave = None
        self.component = None
        self.failed = None          # FMI status of a failed call (error or fatal)
        self.messages = deque(maxlen=KEPT_MESSAGES)
        self._fns: dict = {}
        #: what C and Python both note: initialized, a termination request (see the columns)
        self.state = np.zeros(STATE_WIDTH)
        #: FMU states got and not yet freed (freed before the instance, in :meth:`release`)
        self.fmu_states: list = []

    @property
    def initialized(self) -> bool:
        """Initialization mode was left (``exitInitializationMode`` returned)."""
        return bool(self.state[INITIALIZED])

    @initialized.setter
    def initialized(self, value: bool) -> None:
        self.state[INITIALIZED] = 1.0 if value else 0.0

    # ------------------------------------------------------------------ termination
    def request_termination(self, step_from: float, h: float, last: float) -> None:
        """Note that the ``doStep`` from ``step_from`` (step ``h``) asked to end the
        simulation, the FMU having got to ``last`` (its ``lastSuccessfulTime``; the end of
        the step when that is not in it).  Kept: a later request does not move it."""
        reached = last if step_from <= last <= step_from + h * (1 + 1e-9) else step_from + h
        if not self.state[TERMINATE]:
            self.state[TERMINATE], self.state[STEP_FROM], self.state[REACHED] = 1.0, step_from, reached

    def pending_termination(self) -> SimulationTerminated | None:
        """The :class:`SimulationTerminated` of a noted request, or None."""
        if not self.state[TERMINATE]:
            return None
        step_from, reached = float(self.state[STEP_FROM]), float(self.state[REACHED])
        block = self.block or self.where
        return SimulationTerminated(
            f"FMU '{self.fmu}' ({self.where}, instance '{self.instance_name}') asked to end the "
            f"simulation in its step from t = {step_from:.10g} s (it got to t = {reached:.10g} s)",
            block=block, instance=self.instance_name, time=reached, step_from=step_from)

    def route_calls(self, wrap) -> None:
        """Send loading the library and the one-off FMI calls (instantiate, initialize,
        terminate) through ``wrap``.

        Parameters
        ----------
        wrap : callable
            ``wrap(name, call) -> call``: the call to make in place of ``call`` (an
            isolated worker traces every call with it).  Instance attributes shadow the
            methods, so the calls made by this class itself go through it too.
        """
        call, load = self._call, self.load
        self._call = lambda name, *args: wrap(name, call)(name, *args)
        self.load = wrap("load library", load)

    # ------------------------------------------------------------------ the choke point
    def _call(self, name: str, *args):
        """Call the FMI function ``name``; any failure becomes an :class:`FMUError`.

        A status above warning (discard, error, fatal, pending) is a failure; a warning
        goes on, its message already passed to logging by the FMU's logger callback.
        """
        entry = self._fns.get(name) or self._bind(name)
        try:
            result = entry[0](*args)
        except Exception as exc:  # noqa: BLE001 - fmpy raises plain Exceptions too
            raise self._failure(name, exc) from exc
        if entry[1] and result > 1:
            raise self._failure(name, _Status(result))
        return result

    def _bind(self, name: str):
        """``(callable, returns a status)`` for ``name``: the C function as fmpy loaded it
        (argument types set) when available, else fmpy's wrapper, which raises on a bad status."""
        raw = getattr(self.slave, "_functions", {}).get(name)
        if raw is not None and raw.restype in (ctypes.c_int, None, ctypes.c_void_p, ctypes.c_char_p):
            entry = (raw, raw.restype is ctypes.c_int)
        else:
            entry = (getattr(self.slave, name), False)
        self._fns[name] = entry
        return entry

    def prepared(self, name: str, args) -> "callable":
        """``name(*args)`` as a call without arguments, for the exchange of every step.

        The arguments are converted to their C types once, here, and the function pointer
        is called without ctypes' per-call conversion (a third of the cost of
        :meth:`_call`); a failing status still becomes the :class:`FMUError` of
        :meth:`_failure`, so this stays the same choke point.
        """
        fn, returns_status = self._fns.get(name) or self._bind(name)
        types = getattr(fn, "argtypes", None)
        if not returns_status or types is None or len(types) != len(args):
            return lambda: self._call(name, *args)
        bare = ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(fn, ctypes.c_void_p).value)
        cargs = tuple(_as_ctype(a, t) for a, t in zip(args, types))

        def call():
            status = bare(*cargs)
            if status > 1:
                raise self._failure(name, _Status(status))
        return call

    def address(self, name: str) -> int | None:
        """The address of the FMI function ``name`` as loaded, for callers in C (the
        native engine), or None when fmpy offers only a Python wrapper for it."""
        fn, returns_status = self._fns.get(name) or self._bind(name)
        if not returns_status or getattr(fn, "argtypes", None) is None:
            return None
        return ctypes.cast(fn, ctypes.c_void_p).value

    def status_error(self, function: str, status: int | str) -> FMUError:
        """The :class:`FMUError` of ``function`` returning ``status`` (or failing with the
        text ``status``) when called from C, the same error as :meth:`_call` raises."""
        return self._failure(function, status if isinstance(status, str) else _Status(status))

    def _failure(self, function: str, exc: BaseException | str) -> FMUError:
        """The :class:`FMUError` for a failed call (a status, an exception or a text)."""
        status = getattr(exc, "status", None)
        if status is not None:
            self.failed = max(self.failed or 0, status)
            text = f"returned status {status} ({_STATUS[status] if 0 <= status < 6 else 'illegal'})"
        else:
            text = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
        logged = self.last_messages()
        error = FMUError(f"{text} ({self.where}, instance '{self.instance_name}')"
                         + (f"; the FMU logged: {logged}" if logged else ""),
                         fmu=self.fmu, function=function, time=self.clock.time)
        error.status = status
        return error

    def last_messages(self) -> str:
        """The FMU's last logged messages (at most :data:`KEPT_MESSAGES`), ``"; "``-joined."""
        return "; ".join(f"[{s}] {m}" for s, m in self.messages)

    def _log(self, status: int, category, message) -> None:
        """The FMU's logger: keep the last messages for error reports and pass each to
        :func:`emit_message` (or, in an isolated worker, to the sink sending it to the
        parent, which emits it there: :func:`set_message_sink`)."""
        try:
            text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
            label = _STATUS[status] if 0 <= status < 6 else str(status)
            self.messages.append((label, text))
            if isinstance(category, bytes):
                category = category.decode("utf-8", "replace")
            record = (int(status), label, None if category is None else str(category), text,
                      self.log, self.where, self.instance_name, self.block)
            (_SINK or emit_message)(record)
        except Exception:  # noqa: BLE001 - an exception must never cross into C
            pass

    # ------------------------------------------------------------------ FMU state
    @property
    def capability(self) -> str:
        """The model description's flag for get/set FMU state (its spelling differs
        between FMI 2.0 and 3.0)."""
        return "canGetAndSetFMUstate" if self.version == 2 else "canGetAndSetFMUState"

    @property
    def can_get_state(self) -> bool:
        """The FMU declares it can get and set its state (``canGetAndSetFMUstate``)."""
        return bool(getattr(self.md.coSimulation, "canGetAndSetFMUstate", False))

    def get_fmu_state(self) -> ctypes.c_void_p:
        """A new FMU state of this instance (``fmi2GetFMUstate`` / ``fmi3GetFMUState``),
        kept in :attr:`fmu_states` until :meth:`free_fmu_state`."""
        handle = ctypes.c_void_p()
        self._call(self.fn_get_state, self.component, ctypes.byref(handle))
        if not handle.value:
            raise self._failure(self.fn_get_state, "returned no state (NULL)")
        self.fmu_states.append(handle)
        return handle

    def set_fmu_state(self, handle: ctypes.c_void_p) -> None:
        """Put the instance back to the FMU state ``handle`` (of this instance)."""
        if self.component is None or not any(h is handle for h in self.fmu_states):
            raise self._failure(self.fn_set_state, "the FMU state was freed (the instance was "
                                "stopped or the snapshot freed)")
        self._call(self.fn_set_state, self.component, handle)

    def free_fmu_state(self, handle: ctypes.c_void_p) -> None:
        """Free the FMU state ``handle``; nothing if it is already freed (also with the
        instance, by :meth:`release`).  Never raises: a failure is logged."""
        kept = [h for h in self.fmu_states if h is not handle]
        if len(kept) == len(self.fmu_states):
            return
        self.fmu_states = kept
        if self.component is None or self.failed == FATAL:
            return
        try:
            self._call(self.fn_free_state, self.component, ctypes.byref(handle))
        except FMUError as exc:
            LOG.warning("%s", exc)

    # ------------------------------------------------------------------ life cycle
    def load(self, slave_class, interface=None) -> None:
        """Load the shared library (``binaries/<platform>/<modelIdentifier>``) of
        ``interface`` (the model description's ``coSimulation`` unless given)."""
        interface = self.md.coSimulation if interface is None else interface
        cwd = os.getcwd()
        try:
            self.slave = slave_class(guid=self._token(), unzipDirectory=str(self.folder),
                                     modelIdentifier=interface.modelIdentifier,
                                     instanceName=self.instance_name)
        except Exception as exc:  # noqa: BLE001
            raise self._failure("load library", exc) from exc
        finally:
            os.chdir(cwd)  # fmpy changes into the library's folder and stays there if loading fails

    def exchange_args(self, group: Group, ptr) -> tuple:
        """Arguments of ``group.getter`` / ``group.setter`` for values at ``ptr``."""
        raise NotImplementedError

    def prepared_step(self):
        """``step(t, h)``: :meth:`do_step` (FMI 2 binds the library function once)."""
        return self.do_step

    def get(self, group: Group, ptr) -> None:
        """Read the group's variables into the buffer at ``ptr``."""
        self._call(group.getter, *self.exchange_args(group, ptr))

    def set(self, group: Group, ptr) -> None:
        """Write the group's variables from the buffer at ``ptr``."""
        self._call(group.setter, *self.exchange_args(group, ptr))

    def set_value(self, var, value) -> None:
        """Set one variable (start values); ``value`` already has the variable's FMI type."""
        if var.type == "String":
            self._set_string(var, value)
            return
        group = Group.of(self.version, var.type, [var.valueReference], 0)
        arr = np.ascontiguousarray(np.atleast_1d(np.asarray(value, dtype=group.dtype)))
        group.n_values = arr.size
        self.set(group, arr.ctypes.data_as(ctypes.POINTER(np.ctypeslib.as_ctypes_type(arr.dtype))))

    def release(self) -> None:
        """Terminate (when initialized and healthy), free the instance, unload the library.

        Never raises; after a fatal status nothing more may be called on the FMU.
        """
        slave = self.slave
        if slave is None:
            return
        try:
            while self.fmu_states:  # before the instance they belong to
                self.free_fmu_state(self.fmu_states[-1])
            if self.component is not None and self.failed != FATAL:
                if self.initialized and self.failed is None:
                    try:
                        self._call(self.fn_terminate, self.component)
                    except FMUError as exc:
                        LOG.warning("%s", exc)
                getattr(slave, self.fn_free)(self.component)
        except Exception as exc:  # noqa: BLE001 - cleanup must go on
            LOG.warning("freeing FMU instance %s failed: %s", self.instance_name, exc)
        finally:
            self.component, self.slave = None, None
            if self.failed != FATAL:
                try:
                    slave.freeLibrary()
                except Exception:  # noqa: BLE001
                    pass


# fmpy's native logger proxy (which formats the variadic FMI 2.0 messages) remembers ONE
# Python logger for the whole process, so every FMI 2.0 instance shares one callback that
# finds its unit by the componentEnvironment the instance was given.
_UNITS_BY_ENV: "weakref.WeakValueDictionary[int, Unit]" = weakref.WeakValueDictionary()
_ENV_IDS = itertools.count(1)
_FMI2_LOGGER = []


def _register(unit) -> int:
    env = next(_ENV_IDS)
    _UNITS_BY_ENV[env] = unit
    return env


def _dispatch_fmi2(env, instance_name, status, category, message) -> None:
    unit = _UNITS_BY_ENV.get(env or 0)
    if unit is not None:
        unit._log(status, category, message)
        return
    try:  # an FMU loaded by someone else through fmpy: fmpy's own default
        from fmpy.fmi1 import printLogMessage
        printLogMessage(None, instance_name, status, category, message)
    except Exception:  # noqa: BLE001 - never raise into C
        pass


def _fmi2_logger(logger_type):
    if not _FMI2_LOGGER:
        _FMI2_LOGGER.append(logger_type(_dispatch_fmi2))
    return _FMI2_LOGGER[0]


class Unit2(Unit):
    """An FMI 2.0 co-simulation instance."""

    version = 2
    fn_terminate, fn_free = "fmi2Terminate", "fmi2FreeInstance"
    fn_get_state, fn_set_state, fn_free_state = "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate"

    def _token(self):
        return self.md.guid

    def instantiate(self, t0: float) -> None:
        from fmpy.fmi2 import FMU2Slave, fmi2CoSimulation
        self.instantiate_as(t0, FMU2Slave, fmi2CoSimulation, self.md.coSimulation)

    def instantiate_as(self, t0: float, model_class, fmu_type: int, interface) -> None:
        """Load the library of ``interface`` with fmpy's ``model_class`` and ``fmi2Instantiate``
        an instance of ``fmu_type`` (``fmi2CoSimulation`` or ``fmi2ModelExchange``)."""
        from fmpy import calloc, free
        from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        self.clock.time = t0
        self.load(model_class, interface)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _fmi2_logger(fmi2CallbackLoggerTYPE)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.componentEnvironment = self._env = _register(self)
        try:  # fmpy's native proxy formats the printf-style arguments of the message
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(callbacks))
        except Exception:  # noqa: BLE001 - messages then arrive unformatted
            pass
        self.callbacks = callbacks  # the FMU keeps pointers into it: keep it alive
        resources = (self.folder / "resources").as_uri()
        self.component = self._call("fmi2Instantiate", self.instance_name.encode(), fmu_type,
                                    self.md.guid.encode(), resources.encode(),
                                    ctypes.byref(callbacks), False, self.log)
        if not self.component:
            self.component = None
            raise self._failure("fmi2Instantiate", "returned NULL: the FMU refused to create an instance")

    def enter_initialization(self, t0: float, tolerance, start: list) -> None:
        """Set up the experiment, set the start values, enter initialization mode (the
        exchange sets the inputs it can, then calls :meth:`exit_initialization`)."""
        self.clock.time = t0
        c = self.component
        self._call("fmi2SetupExperiment", c, tolerance is not None, tolerance or 0.0, t0, False, 0.0)
        for var, value in start:
            self.set_value(var, value)
        self._call("fmi2EnterInitializationMode", c)

    def exit_initialization(self) -> None:
        self._call("fmi2ExitInitializationMode", self.component)
        self.initialized = True

    def discarded(self, t: float, h: float) -> bool:
        """After ``fmi2DoStep`` returned ``fmi2Discard``: True (and the request noted) if
        the FMU asks to end the simulation (``fmi2GetBooleanStatus(fmi2Terminated)``),
        False for a plain discard (an error, as before), also when it cannot say."""
        flag, last = ctypes.c_int(0), ctypes.c_double(t + h)
        try:
            self._call("fmi2GetBooleanStatus", self.component, 3, ctypes.byref(flag))  # fmi2Terminated
        except FMUError:
            return False
        if not flag.value:
            return False
        try:
            self._call("fmi2GetRealStatus", self.component, 2, ctypes.byref(last))  # fmi2LastSuccessfulTime
        except FMUError:
            last.value = t + h  # it cannot say: the end of the step
        self.request_termination(t, h, last.value)
        return True

    def exchange_args(self, group: Group, ptr) -> tuple:
        return (self.component, group.vrs, group.n_vrs, ptr)

    def _set_string(self, var, value: str) -> None:
        vr = (ctypes.c_uint * 1)(var.valueReference)
        self._call("fmi2SetString", self.component, vr, 1, (ctypes.c_char_p * 1)(value.encode()))

    def do_step(self, t: float, h: float) -> None:
        try:
            self._call("fmi2DoStep", self.component, t, h, True)
        except FMUError as exc:
            if getattr(exc, "status", None) == 2 and self.discarded(t, h):
                self.failed = None  # not a failure: the FMU ends the run
                return
            raise

    def prepared_step(self):
        """:meth:`do_step` as ``step(t, h)`` with the library function looked up once (the
        exchange of every step); the same status check and error as :meth:`_call`."""
        fn, returns_status = self._fns.get("fmi2DoStep") or self._bind("fmi2DoStep")
        if not returns_status:
            return self.do_step
        proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
        bare = proto(ctypes.cast(fn, ctypes.c_void_p).value)
        component = ctypes.c_void_p(self.component)

        def step(t, h):
            status = bare(component, t, h, 1)
            if status > 1 and not (status == 2 and self.discarded(t, h)):
                raise self._failure("fmi2DoStep", _Status(status))
        return step


class Unit3(Unit):
    """An FMI 3.0 co-simulation instance."""

    version = 3
    fn_terminate, fn_free = "fmi3Terminate", "fmi3FreeInstance"
    fn_get_state, fn_set_state, fn_free_state = "fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState"

    def _token(self):
        return self.md.guid

    def instantiate(self, t0: float) -> None:
        from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3LogMessageCallback
        self.clock.time = t0
        self.load(FMU3Slave)
        self.logger = fmi3LogMessageCallback(lambda env, status, cat, msg: self._log(status, cat, msg))
        self.no_update = fmi3IntermediateUpdateCallback()
        self.flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        self.flag_refs = [ctypes.byref(f) for f in self.flags]
        resources = str(self.folder / "resources") + os.sep
        self.component = self._call("fmi3InstantiateCoSimulation", self.instance_name.encode(),
                                    self.md.guid.encode(), resources.encode(),
                                    False, self.log, False, False, (ctypes.c_uint * 0)(), 0, None,
                                    self.logger, self.no_update)
        if not self.component:
            self.component = None
            raise self._failure("fmi3InstantiateCoSimulation",
                                "returned NULL: the FMU refused to create an instance")

    def enter_initialization(self, t0: float, tolerance, start: list) -> None:
        """Set the start values and enter initialization mode (see :class:`Unit2`)."""
        self.clock.time = t0
        for var, value in start:
            self.set_value(var, value)
        self._call("fmi3EnterInitializationMode", self.component, tolerance is not None,
                   tolerance or 0.0, t0, False, 0.0)

    def exit_initialization(self) -> None:
        self._call("fmi3ExitInitializationMode", self.component)
        self.initialized = True

    def exchange_args(self, group: Group, ptr) -> tuple:
        return (self.component, group.vrs, group.n_vrs, ptr, group.n_values)

    def _set_string(self, var, value: str) -> None:
        vr = (ctypes.c_uint * 1)(var.valueReference)
        self._call("fmi3SetString", self.component, vr, 1, (ctypes.c_char_p * 1)(value.encode()), 1)

    def do_step(self, t: float, h: float) -> None:
        event, terminate, early, last = self.flag_refs
        self._call("fmi3DoStep", self.component, t, h, True, event, terminate, early, last)
        if self.flags[1].value:
            self.request_termination(t, h, self.flags[3].value)


class _Status(Exception):
    """A status returned by a C function called directly (as fmpy's FMICallException has it)."""

    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


UNITS = {2: Unit2, 3: Unit3}
