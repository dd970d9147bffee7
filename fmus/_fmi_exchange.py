"""The instances of one FMU block and the values exchanged with them, in any process.

:class:`Plan` says everything a run of an FMU block needs in plain, picklable data
(variable *names*, not fmpy objects), so that one plan drives the instances either in this
process (:class:`Exchange`) or in a worker process (:mod:`simwire.fmus.isolated`), which
builds an :class:`Exchange` of its own from the same plan.  Both run the same code on the
same values, so an isolated run gives the in-process numbers to the last bit.

Initialization.  :meth:`Exchange.start` instantiates every member, sets the start values
and enters initialization mode.  Every connected input is set to its ``t0`` value before
initialization mode is left, so the FMU initializes from them, not from their start
values.  At the first communication point, :meth:`Exchange.outputs` sets the early inputs
(those an output depends on: the master orders their producers before the FMU, so their
values at ``t0`` are final).  Without late inputs it then leaves initialization mode and
reads the ``t0`` outputs (as FMPy: inputs set in initialization mode, outputs sampled
after it).  With late inputs (their producers may come after the FMU in the output pass,
e.g. on a feedback path) it reads the ``t0`` outputs still in initialization mode (FMI
2.0 and 3.0 allow getting the initial unknowns there), and the first :meth:`Exchange.update`,
after the master's output pass at ``t0``, sets the late inputs to their ``t0`` values and
only then leaves initialization mode, just before the first ``doStep``.  (The ``t0``
outputs are then those the FMU reports in initialization mode before the late inputs are
set: an initial output that depends on a late input shows its start value there.)

Termination.  A ``doStep`` that asks to end the simulation is noted by its unit; the next
:meth:`Exchange.update` (the next communication point, its outputs recorded by then)
raises :class:`~simwire.errors.SimulationTerminated` instead of stepping, and
:meth:`Exchange.pending_termination` tells a request noted in the last step of a run.
"""

from __future__ import annotations

import ctypes
import weakref
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from simwire.errors import FMUError

from ._fmi_units import BAD_INPUT, BAD_VALUE, INITIALIZED, UNITS, integer_range, make_groups

#: how a float signal becomes an FMU input of each kind (None: as it is; other kinds: rounded)
_CONVERT = {"Boolean": lambda v: np.asarray(v) != 0, "Real": None, "Float64": None, "Float32": None}
#: kinds whose inputs are range-checked (rounded values outside the type are refused)
INTEGER_KINDS = ("Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")



def input_check(group, name: str, error):
    """``check(value, t)`` of the integer input ``name`` (of ``group``), raising
    ``error(member, name, value, t)`` (see :func:`range_error`) for a rounded value outside
    its type (not wrapped, as a C cast would); None for the other kinds."""
    if group.kind not in INTEGER_KINDS:
        return None
    low, high = integer_range(group.dtype)

    def check(value, t):
        ok = (value >= low) & (value < high)  # NaN fails both
        if not np.all(ok):
            bad = np.argwhere(~np.asarray(ok).reshape(np.shape(value)))[0]
            member = int(bad[0]) if np.ndim(value) > 1 and np.shape(value)[0] > 1 else 0
            raise error(member, name, float(np.asarray(value)[tuple(bad)]), t)
    return check


def range_error(md, version: int, fmu: str, where: str, ports, instance: str, name: str,
                value: float, t: float) -> FMUError:
    """The error of the integer input variable ``name`` of instance ``instance`` given
    ``value`` outside its type's range at ``t``: naming the FMU, the setter, the time, the
    port (``ports``: ``(variable name, port name)`` pairs), the variable, the value, the
    range, the block (``where``) and the instance."""
    var = next((v for v in md.modelVariables if v.name == name), None)
    port = dict(ports).get(name, name)
    kind = var.type if var is not None else "integer"
    group = make_groups(version, [var], [1])[0][0] if var is not None else None
    info = np.iinfo(group.dtype) if group is not None else None
    span = f"{info.min}..{info.max}" if info is not None else "its range"
    shown = f"{value:.17g}" if np.isfinite(value) else str(value)
    error = FMUError(f"input port '{port}' (variable '{name}', {kind}) got {shown}, outside the "
                     f"range of {kind} ({span}); it is not wrapped or clipped ({where}, "
                     f"instance '{instance}')",
                     fmu=fmu, function=group.setter if group else None, time=t)
    error.status = None
    return error


@dataclass(frozen=True)
class Plan:
    """What one run of an FMU block does, as plain data.

    Attributes
    ----------
    version : int
        FMI version, 2 or 3.
    fmu, where : str
        How messages name the FMU (its file name) and the block (``"block 'lag'"``).
    instances, tolerances, starts : tuple
        Per batch member: the instance name, the relative tolerance (None: the FMU's own)
        and the start values ``((variable name, value), ...)``.
    early, late : tuple
        Inputs as ``(position in u, variable name, width)``: ``early`` are set before the
        outputs are read (an output depends on them), ``late`` just before ``doStep``.
    outputs : tuple
        ``(variable name, width)`` of every output port, in port order.
    t0, step : float
        Start time and communication step ``H``.
    block : str
        The block's name (for :class:`~simwire.errors.SimulationTerminated`).
    log : bool
        Instantiate with ``loggingOn``; the FMU's messages go to the terminal and to the
        logger ``simwire.fmu``.
    ports : tuple
        ``(variable name, port name)`` of every input, for messages.
    """

    version: int
    fmu: str
    where: str
    instances: tuple
    tolerances: tuple
    starts: tuple
    early: tuple
    late: tuple
    outputs: tuple
    t0: float
    step: float
    block: str = ""
    log: bool = False
    ports: tuple = ()

    @property
    def batch(self) -> int:
        return len(self.instances)

    def packed(self) -> "Plan":
        """This plan for a worker, which is sent only the inputs it sets, in order."""
        return replace(self, early=tuple((i, n, w) for i, (_, n, w) in enumerate(self.early)),
                       late=tuple((i, n, w) for i, (_, n, w) in enumerate(self.late)))


class Exchange:
    """The instances of one FMU block (one per batch member) in this process.

    Parameters
    ----------
    plan : Plan
    md : fmpy.model_description.ModelDescription
    folder : Path
        The extracted archive (owned by the caller, who deletes it after :meth:`close`).
    wrap : callable, optional
        ``wrap(member, function, call) -> call`` around every FMI call; the worker
        process uses it to note which function runs, in case the FMU crashes in it.
    """

    def __init__(self, plan: Plan, md, folder, wrap=None):
        self.plan, self.md, self.folder = plan, md, Path(folder)
        self.clock = SimpleNamespace(time=plan.t0)  # the units date their messages with it
        self.units: list = []
        self._wrap = wrap
        self._initialized = False
        self._early = self._late = ([], [])
        self._get_calls, self._out_plan, self._steps = [], [], []

    # ------------------------------------------------------------------ life cycle
    def start(self) -> None:
        """Instantiate and initialize one instance per member, then prepare the exchange."""
        plan = self.plan
        variables = {v.name: v for v in self.md.modelVariables}
        unit_class = UNITS[plan.version]
        for b, name in enumerate(plan.instances):
            unit = unit_class(self.md, self.folder, plan.fmu, plan.where, name, self.clock,
                              block=plan.block or None, log=plan.log)
            self.units.append(unit)  # before instantiating: close() frees whatever exists
            if self._wrap is not None:  # loading and the one-off calls, naming member b
                unit.route_calls(lambda name, call, b=b: self._wrap(b, name, call))
            unit.instantiate(plan.t0)
            unit.enter_initialization(plan.t0, plan.tolerances[b],
                                      [(variables[n], v) for n, v in plan.starts[b]])
        self._prepare(variables)
        self._initialized = False

    def _exit_initialization(self) -> None:
        """Leave initialization mode in every member (at the first communication point)."""
        for b, unit in enumerate(self.units):
            if not unit.state[INITIALIZED]:
                self._traced(b, f"fmi{self.plan.version}ExitInitializationMode", unit.exit_initialization)()
        self._initialized = True

    def pending_termination(self):
        """The :class:`~simwire.errors.SimulationTerminated` of the first member whose FMU
        asked to end the simulation, or None."""
        for unit in self.units:
            ended = unit.pending_termination()
            if ended is not None:
                return ended
        return None

    def close(self) -> None:
        """Terminate and free every instance (never raises; resumable if interrupted)."""
        while self.units:
            self.units.pop().release()  # its FMU states first
        self._get_calls, self._steps = [], []

    # ------------------------------------------------------------------ FMU state
    def check_state_capability(self) -> None:
        """Raise unless the FMU can get and set its state (the snapshot's precondition).

        Raises
        ------
        FMUError
            Naming the block and the model description's flag that is not true.
        """
        unit = self.units[0] if self.units else None
        if unit is not None and not unit.can_get_state:
            error = FMUError(f"{self.plan.where} cannot be part of a snapshot (ModelState.copy): "
                             f"the FMU does not declare {unit.capability}=\"true\" in its "
                             f"modelDescription.xml, so its state cannot be saved and restored",
                             fmu=self.plan.fmu, function=unit.fn_get_state, time=self.clock.time)
            error.status = None
            raise error

    def save_state(self) -> "SavedExchange":
        """Every member's FMU state (``GetFMUstate``) and what the exchange itself holds
        about the instances (initialized, a noted termination request).

        Returns
        -------
        SavedExchange
            Restore it with :meth:`restore_state` (as often as wanted); its FMU states are
            freed by :meth:`SavedExchange.free`, when it is garbage collected, or with
            the instances (:meth:`close`), whichever comes first.

        Raises
        ------
        FMUError
            The FMU cannot get its state (:meth:`check_state_capability`), or a call failed.
        """
        self.check_state_capability()
        handles = []
        saved = SavedExchange(self, handles, [u.state.copy() for u in self.units],
                              self._initialized, self.clock.time)
        for b, unit in enumerate(self.units):  # filled in place: a failure frees what was got
            handles.append(self._traced(b, unit.fn_get_state, unit.get_fmu_state)())
        return saved

    def restore_state(self, saved: "SavedExchange") -> None:
        """Put every member back to ``saved`` (``SetFMUstate``), from :meth:`save_state`
        of this exchange.

        Raises
        ------
        FMUError
            ``saved`` is of other instances (the units were restarted since) or freed, or
            a call failed.
        """
        if saved.exchange is not self or len(saved.handles) != len(self.units) or saved.freed:
            raise FMUError(f"the saved FMU state cannot be restored: it was freed or made of other "
                           f"instances (the units were restarted since) ({self.plan.where})",
                           fmu=self.plan.fmu, function=UNITS[self.plan.version].fn_set_state,
                           time=self.clock.time)
        for b, (unit, handle, row) in enumerate(zip(self.units, saved.handles, saved.rows)):
            self._traced(b, unit.fn_set_state, unit.set_fmu_state)(handle)
            unit.state[...] = row
        self._initialized, self.clock.time = saved.initialized, saved.time

    def free_state(self, saved: "SavedExchange") -> None:
        """Free the FMU states of ``saved`` (nothing if freed already); never raises."""
        for b, (unit, handle) in enumerate(zip(self.units, saved.handles)):
            self._traced(b, unit.fn_free_state, unit.free_fmu_state)(handle)


    # ------------------------------------------------------------------ exchange
    def _prepare(self, variables) -> None:
        """Buffers and call lists, so that a step only copies and calls."""
        plan, version = self.plan, self.plan.version
        self._steps = [self._traced(b, f"fmi{version}DoStep", unit.prepared_step())
                       for b, unit in enumerate(self.units)]
        self._early = self._input_exchange(plan.early, variables)
        self._late = self._input_exchange(plan.late, variables)
        groups, placed = make_groups(version, [variables[n] for n, _w in plan.outputs],
                                     [w for _n, w in plan.outputs])
        for group in groups:
            group.allocate(plan.batch)
        # views into the buffers: a port's columns in the rows of all instances
        self._out_plan = [(group.buf[:, sl], group.dtype is np.float64) for group, sl in placed]
        self._get_calls = [call for g in groups for call in self._calls(g.getter, g)]

    def _traced(self, b: int, function: str, call):
        return call if self._wrap is None else self._wrap(b, function, call)

    def _calls(self, name, group) -> list:
        """One prepared call of ``name`` per instance, on its row of the group's buffer."""
        return [self._traced(b, name, unit.prepared(name, unit.exchange_args(group, ptr)))
                for b, (unit, ptr) in enumerate(zip(self.units, group.ptrs))]

    def _input_exchange(self, inputs, variables):
        """``(plan, calls)`` setting the inputs ``(position, name, width)`` from ``u``."""
        groups, placed = make_groups(self.plan.version, [variables[n] for _i, n, _w in inputs],
                                     [w for _i, _n, w in inputs])
        for group in groups:
            group.allocate(self.plan.batch)
        plan = [(i, group.buf[:, sl], _CONVERT.get(group.kind, np.rint),
                 input_check(group, name, self.range_error))
                for (i, name, _w), (group, sl) in zip(inputs, placed)]
        return plan, [call for g in groups for call in self._calls(g.setter, g)]

    def range_error(self, b: int, name: str, value: float, t: float) -> FMUError:
        """:func:`range_error` of member ``b``'s integer input variable ``name``."""
        unit = self.units[b] if b < len(self.units) else self.units[0]
        return range_error(self.md, self.plan.version, self.plan.fmu, self.plan.where,
                           self.plan.ports, unit.instance_name, name, value, t)

    def _set_inputs(self, exchange, u) -> None:
        plan, set_calls = exchange
        t = self.clock.time
        for i, view, convert, check in plan:
            if convert is None:
                view[...] = u[i]  # broadcasts a batch of 1
                continue
            value = convert(u[i])
            if check is not None:
                check(value, t)
            view[...] = value
        for call in set_calls:
            call()

    def outputs(self, t: float, u) -> list:
        """Set the early inputs from ``u``, read every output; fresh float arrays (B, width)."""
        self.clock.time = t
        if self._early[0]:
            self._set_inputs(self._early, u)
        if not self._initialized and not self._late[0]:  # nothing left to set: leave now
            self._exit_initialization()
        # else the t0 outputs are read in initialization mode (FMI 2 and 3 allow it), which
        # is left in update(), once the late inputs have their t0 values
        for call in self._get_calls:
            call()
        # fresh arrays: the master holds them until the next exchange
        return [view.copy() if is_float else view.astype(np.float64) for view, is_float in self._out_plan]

    def update(self, t: float, u) -> None:
        """Set the late inputs from ``u`` and advance every instance from ``t`` to ``t + H``.

        Raises
        ------
        SimulationTerminated
            Instead, when a member's FMU asked to end the simulation in its last step
            (the outputs of this point, where it got to, are recorded by now).
        """
        self.clock.time = t
        ended = self.pending_termination()
        if ended is not None:
            raise ended
        if self._late[0]:
            self._set_inputs(self._late, u)
        if not self._initialized:  # every connected input has its t0 value by now
            self._exit_initialization()
        h = self.plan.step
        for step in self._steps:
            step(t, h)

    # ------------------------------------------------------------------ native engine
    def native_table(self, layout) -> np.ndarray | None:
        """What C needs to call the instances: one row per member of addresses
        ``[doStep, instance]``, then ``[function, value references]`` of each group of
        ``layout`` (:func:`simwire.fmus._fmi_native.groups`, which keeps the value
        references alive), then the address of the unit's :attr:`~Unit.state` row and of
        ``ExitInitializationMode``, for FMI 2.0 also of ``fmi2GetBooleanStatus`` and
        ``fmi2GetRealStatus``; None when a function has no C entry point."""
        version = self.plan.version
        rows = []
        for unit in self.units:
            row = [unit.address(f"fmi{version}DoStep"), unit.component]
            for role, group, _members in layout:
                row += [unit.address(group.getter if role == "out" else group.setter), ctypes.addressof(group.vrs)]
            row += [unit.state.ctypes.data, unit.address(f"fmi{version}ExitInitializationMode")]
            if version == 2:
                row += [unit.address("fmi2GetBooleanStatus"), unit.address("fmi2GetRealStatus")]
            if None in row:
                return None
            rows.append(row)
        return np.array(rows, dtype=np.uint64)

    def native_error(self, b: int, function: str, status: int, t: float):
        """The :class:`FMUError` of member ``b``'s ``function`` returning ``status`` at ``t``
        in C; status -1: the FMU asked to end the simulation in its last step (a
        :class:`~simwire.errors.SimulationTerminated`), -2: an integer input out of range
        (the value and the input's position noted in the unit's state)."""
        self.clock.time = t
        unit = self.units[b]
        if status == -1:
            return unit.pending_termination()
        if status == -2:  # positions in u: this plan is not packed (C runs in this process only)
            position = int(unit.state[BAD_INPUT])
            name = next((n for i, n, _w in (*self.plan.early, *self.plan.late) if i == position), "?")
            return self.range_error(b, name, float(unit.state[BAD_VALUE]), t)
        return unit.status_error(function, status)


class SavedExchange:
    """The saved point of an :class:`Exchange`: one FMU state per member and the
    exchange's own values there (see :meth:`Exchange.save_state`).

    Its FMU states are freed once: by :meth:`free`, when it is garbage collected (a
    ``weakref.finalize``), or with the instances, whichever comes first.
    """

    def __init__(self, exchange, handles, rows, initialized, time):
        self.exchange, self.handles, self.rows = exchange, handles, rows
        self.initialized, self.time = initialized, time
        # the finalizer holds the exchange and handles, never this object
        self._finalizer = weakref.finalize(self, exchange.free_state, _Handles(handles))

    @property
    def freed(self) -> bool:
        return not self._finalizer.alive

    def free(self) -> None:
        """Free the FMU states now (nothing if freed already)."""
        self._finalizer()


class _Handles:
    """The handles list as :meth:`Exchange.free_state` reads it (``saved.handles``)."""

    def __init__(self, handles):
        self.handles = handles
