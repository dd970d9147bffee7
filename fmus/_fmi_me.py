"""Model exchange: FMI 2.0 and 3.0 FMUs whose continuous states simwire integrates.

An FMU block with ``interface: model-exchange`` is a *continuous* block: its states are
the FMU's continuous states (``numberOfContinuousStates``, from ``<ModelStructure>
<Derivatives>`` / ``<ContinuousStateDerivative>``), integrated by the master's own
fixed-step solver (euler, heun, rk4) together with the native continuous blocks.
:class:`MEExchange` holds one instance per batch member and answers the block's calls:

``initial_state``
    Instantiate (model exchange), set up the experiment, set the start values, enter and
    exit initialization mode, iterate the initial event (FMI 2.0 ``fmi2NewDiscreteStates``,
    FMI 3.0 ``fmi3UpdateDiscreteStates``, until no further iteration is asked for), enter
    continuous-time mode; ``getContinuousStates`` gives the block's ``x0``.
``derivatives(t, x, u)``
    Per member: ``setTime(t)``, the wired inputs, ``setContinuousStates(x)``, then
    ``getDerivatives`` (FMI 3.0 ``getContinuousStateDerivatives``).  The master calls it
    at every solver stage.
``outputs(t, x, u)``
    The same, then reads the outputs.

Events are located to the step, not within it.  At the end of every step (the master's
output pass at ``t_{k+1}``) each instance gets ``completedIntegratorStep``; then, if the
FMU asked for it there, if a time event is due (``t_{k+1} >= nextEventTime``) or if an
event indicator changed sign since the end of the last step, the instance enters event
mode, iterates ``newDiscreteStates`` / ``updateDiscreteStates``, reads its states back
when it says ``valuesOfContinuousStatesChanged`` and returns to continuous-time mode; the
outputs recorded at ``t_{k+1}`` are already those after the event.  So an event
happening inside a step takes effect at the end of that step (a delay below one step
``h``; a time event exactly on the grid takes effect at its own time), and the step that
contains it is integrated with the model before the event: refine ``time.step`` where the
timing of events matters.  Event indicators are evaluated with the inputs the block sees
in the output pass (this instant's where an output depends on them, else the last ones).

The master owns the state vector, and FMI's state resets are not one of its operations:
after an event that changes the states, each member keeps the jump as an offset, and the
FMU's state is ``x + offset`` from then on (the master integrates ``x`` with the FMU's
derivatives, which is the same ODE shifted by a constant).  Outputs are always the FMU's;
a recorded ``BLOCK.x`` (``states=True``) shows the master's ``x``, without the jumps.

The master's output pass at an accepted step calls the block's ``step_outputs``
(:meth:`simwire.block.Block.step_outputs`), its solver stages ``outputs``: the step end
is where the integrator step is completed and events are handled.  A second run of the
same model (a call back at the start time) resets the instances and initializes them
again.

The native engine cannot call an FMU's model-exchange functions from C: a diagram with
such a block runs on the Python engine (``engine: auto`` says why).  Every FMI call goes
through :meth:`simwire.fmus._fmi_units.Unit._call`: a failing status is an
:class:`~simwire.errors.FMUError` naming the FMU, the function, the time and the status.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

from simwire.errors import FMUError, SimulationTerminated

from ._fmi_exchange import _CONVERT, input_check, range_error
from ._fmi_units import Unit2, Unit3, make_groups

#: most event iterations (newDiscreteStates calls) at one instant before giving up
MAX_EVENT_ITERATIONS = 100
INTERFACE_ME, INTERFACE_CS = "model-exchange", "co-simulation"
NATIVE_OBSTACLE = ("is a model-exchange FMU: its derivatives are evaluated by simwire's Python "
                   "solver at every stage (the native engine cannot call an FMU's model-exchange "
                   "functions from C)")

class _Clock:
    time = 0.0


#: the model-exchange calls of :class:`_MEMixin`: their FMI names without the ``fmi2`` /
#: ``fmi3`` prefix (the derivatives' name differs between the versions: see :func:`_me_names`)
_ME_CALLS = {"set_time": "SetTime", "set_states": "SetContinuousStates",
             "get_states": "GetContinuousStates", "indicators": "GetEventIndicators",
             "event_mode": "EnterEventMode", "ct_mode": "EnterContinuousTimeMode", "reset": "Reset"}


def _me_names(prefix: str, derivatives: str) -> dict:
    """The FMI function names of the model-exchange calls for ``prefix`` (``fmi2``/``fmi3``)."""
    return {key: prefix + name for key, name in {**_ME_CALLS, "derivatives": derivatives}.items()}


class _MEMixin:
    """The model-exchange calls shared by both versions (their names in :attr:`FN`)."""

    FN: dict = {}

    def prepare_buffers(self, nx: int, nz: int) -> None:
        self.nx, self.nz = nx, nz
        self.xbuf = np.zeros(max(nx, 1))
        self.dbuf = np.zeros(max(nx, 1))
        self.zbuf = np.zeros(max(nz, 1))
        ptr = ctypes.POINTER(ctypes.c_double)
        self.xptr, self.dptr, self.zptr = (b.ctypes.data_as(ptr) for b in (self.xbuf, self.dbuf, self.zbuf))

    def set_time(self, t: float) -> None:
        self._call(self.FN["set_time"], self.component, t)

    def set_states(self, x) -> None:
        if self.nx:
            self.xbuf[:self.nx] = x
            self._call(self.FN["set_states"], self.component, self.xptr, self.nx)

    def get_states(self) -> np.ndarray:
        if self.nx:
            self._call(self.FN["get_states"], self.component, self.xptr, self.nx)
        return self.xbuf[:self.nx].copy()

    def get_derivatives(self) -> np.ndarray:
        if self.nx:
            self._call(self.FN["derivatives"], self.component, self.dptr, self.nx)
        return self.dbuf[:self.nx]

    def get_indicators(self) -> np.ndarray:
        if self.nz:
            self._call(self.FN["indicators"], self.component, self.zptr, self.nz)
        return self.zbuf[:self.nz].copy()

    def enter_event_mode(self) -> None:
        self._call(self.FN["event_mode"], self.component)

    def enter_continuous_time_mode(self) -> None:
        self._call(self.FN["ct_mode"], self.component)

    def reset(self) -> None:
        self.initialized = False
        self._call(self.FN["reset"], self.component)


class MEUnit2(_MEMixin, Unit2):
    """An FMI 2.0 model-exchange instance."""

    FN = _me_names("fmi2", derivatives="GetDerivatives")
    fn_discrete = "fmi2NewDiscreteStates"

    def instantiate(self, t0: float) -> None:
        from fmpy.fmi2 import FMU2Model, fmi2EventInfo, fmi2ModelExchange
        self.info = fmi2EventInfo()
        self.flags = (ctypes.c_int(0), ctypes.c_int(0))
        self.instantiate_as(t0, FMU2Model, fmi2ModelExchange, self.md.modelExchange)

    def update_discrete_states(self):
        """One ``fmi2NewDiscreteStates``: ``(again, terminate, values changed, next time or None)``."""
        info = self.info
        self._call(self.fn_discrete, self.component, ctypes.byref(info))
        return (bool(info.newDiscreteStatesNeeded), bool(info.terminateSimulation),
                bool(info.valuesOfContinuousStatesChanged),
                float(info.nextEventTime) if info.nextEventTimeDefined else None)

    def completed_step(self):
        """``fmi2CompletedIntegratorStep``: ``(enter event mode, terminate)``."""
        enter, term = self.flags
        self._call("fmi2CompletedIntegratorStep", self.component, 1, ctypes.byref(enter), ctypes.byref(term))
        return bool(enter.value), bool(term.value)


class MEUnit3(_MEMixin, Unit3):
    """An FMI 3.0 model-exchange instance."""

    FN = _me_names("fmi3", derivatives="GetContinuousStateDerivatives")
    fn_discrete = "fmi3UpdateDiscreteStates"

    def instantiate(self, t0: float) -> None:
        from fmpy.fmi3 import FMU3Model, fmi3LogMessageCallback
        self.clock.time = t0
        self.load(FMU3Model, self.md.modelExchange)
        self.logger = fmi3LogMessageCallback(lambda env, status, cat, msg: self._log(status, cat, msg))
        self.bools = [ctypes.c_bool() for _ in range(5)]
        self.next_time = ctypes.c_double()
        resources = str(self.folder / "resources") + os.sep
        self.component = self._call("fmi3InstantiateModelExchange", self.instance_name.encode(),
                                    self.md.guid.encode(), resources.encode(), False, self.log,
                                    None, self.logger)
        if not self.component:
            self.component = None
            raise self._failure("fmi3InstantiateModelExchange",
                                "returned NULL: the FMU refused to create an instance")

    def update_discrete_states(self):
        """One ``fmi3UpdateDiscreteStates``: ``(again, terminate, values changed, next time or None)``."""
        again, term, nominals, values, defined = self.bools
        self._call(self.fn_discrete, self.component, ctypes.byref(again), ctypes.byref(term),
                   ctypes.byref(nominals), ctypes.byref(values), ctypes.byref(defined),
                   ctypes.byref(self.next_time))
        return (bool(again.value), bool(term.value), bool(values.value),
                float(self.next_time.value) if defined.value else None)

    def completed_step(self):
        """``fmi3CompletedIntegratorStep``: ``(enter event mode, terminate)``."""
        enter, term = self.bools[0], self.bools[1]
        self._call("fmi3CompletedIntegratorStep", self.component, True, ctypes.byref(enter), ctypes.byref(term))
        return bool(enter.value), bool(term.value)


ME_UNITS = {2: MEUnit2, 3: MEUnit3}


class MEExchange:
    """The model-exchange instances of one block (one per batch member) and their calls.

    Parameters
    ----------
    block : FMUBlock
        The block (its model description, ports, start values, names).
    folder : pathlib.Path
        The extracted FMU.
    batch : int
        Number of members.
    p : simwire.block.Params
        The block's parameters (``tolerance``).
    """

    def __init__(self, block, folder, batch: int, p):
        self.block, self.folder, self.batch, self.p = block, folder, int(batch), p
        md = block.md
        self.nx = int(md.numberOfContinuousStates)
        self.nz = int(md.numberOfEventIndicators)
        self.clock = _Clock()
        self.units = []
        self.where = f"block '{block.name}'"
        wired = block.input_names()
        in_vars = [block.input_vars[n] for n in wired]
        in_widths = [block.port(n, "in").width for n in wired]
        self.in_groups, self.in_place = make_groups(block.version, in_vars, in_widths)
        #: per wired input: how a float signal becomes its values (None: as it is)
        self.in_converts = [_CONVERT.get(group.kind, np.rint) for group, _sl in self.in_place]
        self.in_ports = tuple((block.input_vars[n].name, n) for n in wired)
        #: per wired input: ``check(value, t)`` of an integer input (None for the others),
        #: the co-simulation exchange's refusal with the same text
        self.in_checks = [input_check(group, var.name, self._range_error)
                          for (group, _sl), var in zip(self.in_place, in_vars)]
        out_widths = [port.width for port in block.output_ports]
        self.out_groups, self.out_place = make_groups(block.version, block.out_vars, out_widths)
        for group in self.in_groups + self.out_groups:
            group.allocate(self.batch)
        self.t_start = None    # the start time the instances were initialized at
        self.t_last = None     # the end of the last step handled (None: none yet)
        self.offset = np.zeros((self.batch, self.nx))
        self.z_prev = np.zeros((self.batch, self.nz))
        self.next_time = [None] * self.batch
        #: ``(time, member, why)`` of every event handled at a step's end (why: "time",
        #: "state" or "step": the FMU asked in completedIntegratorStep)
        self.events: list = []

    def _range_error(self, b: int, name: str, value: float, t: float) -> FMUError:
        unit = self.units[b] if b < len(self.units) else self.units[0]
        return range_error(self.block.md, self.block.version, self.block.label, self.where,
                           self.in_ports, unit.instance_name, name, value, t)

    # ------------------------------------------------------------------ life cycle
    def start(self, t0: float) -> np.ndarray:
        """Instantiate and initialize every member; return ``x0``, shape ``(batch, nx)``."""
        block = self.block
        unit_class = ME_UNITS[block.version]
        self.clock.time = t0
        x0 = np.zeros((self.batch, self.nx))
        for b in range(self.batch):
            unit = unit_class(block.md, self.folder, block.label, self.where,
                              block.member_instance_name(b, self.batch), self.clock, block=block.name,
                              log=block.log)
            unit.prepare_buffers(self.nx, self.nz)
            self.units.append(unit)
            unit.instantiate(t0)
            x0[b] = self._initialize(b, t0)
        self.t_start, self.t_last = float(t0), None
        self.offset[:] = 0.0
        self.x_init = x0
        return x0

    def _initialize(self, b: int, t0: float) -> np.ndarray:
        """Initialization mode, the initial event iteration, continuous-time mode; the
        member's initial states."""
        unit = self.units[b]
        unit.enter_initialization(t0, self.block.member_tolerance(self.p, b), self.block.member_start(b))
        unit.exit_initialization()
        self._iterate_events(b, t0, initial=True)
        unit.enter_continuous_time_mode()
        self.z_prev[b] = unit.get_indicators()
        return unit.get_states()

    def _restart(self) -> None:
        """A new run from :attr:`t_start`: reset every member and initialize it again (the
        first step end then matches the master's ``x0`` to the new initial states)."""
        t0 = self.t_start
        self.clock.time = t0
        for b, unit in enumerate(self.units):
            unit.reset()
            self.x_init[b] = self._initialize(b, t0)
        self.t_last = None
        self.events = []

    def close(self) -> None:
        """Terminate and free every instance (never raises)."""
        units, self.units = self.units, []
        for unit in units:
            unit.release()

    # ------------------------------------------------------------------ per call
    def _fill_inputs(self, t, u) -> None:
        """Every member's wired inputs from ``u`` into the groups' buffers, converted and
        range-checked once for the whole batch (as the co-simulation exchange does)."""
        for (group, sl), value, convert, check in zip(self.in_place, u, self.in_converts, self.in_checks):
            if convert is not None:
                value = convert(value)
                if check is not None:
                    check(value, t)
            group.buf[:, sl] = value  # broadcasts a batch of 1

    def _set(self, unit, b, t, x) -> None:
        """Time, inputs (filled by :meth:`_fill_inputs`) and states of member ``b`` (``x``
        in the master's coordinates)."""
        unit.set_time(t)
        for group in self.in_groups:
            unit.set(group, group.ptrs[b])
        if self.nx:
            unit.set_states(x[b if x.shape[0] > 1 else 0] + self.offset[b])

    def derivatives(self, t, x, u) -> np.ndarray:
        """``dx/dt``, shape ``(batch, nx)``, at ``(t, x, u)``."""
        self.clock.time = t
        self._fill_inputs(t, u)
        dx = np.empty((self.batch, self.nx))
        for b, unit in enumerate(self.units):
            self._set(unit, b, t, x)
            dx[b] = unit.get_derivatives()
        return dx

    def outputs(self, t, x, u, step_end: bool = False) -> list:
        """The outputs at ``(t, x, u)``, one ``(batch, width)`` array per output port;
        ``step_end``: this is the end of an accepted step (see the module's description)."""
        self.clock.time = t
        self._fill_inputs(t, u)
        if step_end:
            self._step_end(t, x)
        for b, unit in enumerate(self.units):
            self._set(unit, b, t, x)
            for group in self.out_groups:
                unit.get(group, group.ptrs[b])
        return [np.asarray(group.buf[:, sl], dtype=float) for group, sl in self.out_place]

    # ------------------------------------------------------------------ events
    def _step_end(self, t, x) -> None:
        last = self.t_last
        if last is not None and t == last:  # the same point again (a refresh)
            return
        if (t < last) if last is not None else (t != self.t_start):
            # back in time: a new run of the model (or a run starting elsewhere)
            self.t_start = float(t)
            self._restart()
            last = None
        if last is None:  # the first point: the master's x0 may not be these instances' own
            self.offset = self.x_init - x
            self.t_last = t
            return
        slack = 1e-9 * (t - last)  # a time event this close after t counts as at t
        for b, unit in enumerate(self.units):
            self._set(unit, b, t, x)
            asked, terminate = unit.completed_step()
            if terminate:
                raise self._terminated(b, t, "completedIntegratorStep")
            z = unit.get_indicators()
            crossed = bool(np.any((z > 0) != (self.z_prev[b] > 0)))
            due = self.next_time[b] is not None and t >= self.next_time[b] - slack
            if asked or crossed or due:
                self.events.append((t, b, "time" if due else "state" if crossed else "step"))
                unit.enter_event_mode()
                changed = self._iterate_events(b, t)
                if changed:
                    self.offset[b] = unit.get_states() - x[b if x.shape[0] > 1 else 0]
                unit.enter_continuous_time_mode()
                z = unit.get_indicators()
            self.z_prev[b] = z
        self.t_last = t

    def _iterate_events(self, b: int, t: float, initial: bool = False) -> bool:
        """Iterate the discrete states of member ``b`` until the FMU needs no more; whether
        its continuous states changed.  Notes the next time event."""
        unit, changed = self.units[b], False
        for _ in range(MAX_EVENT_ITERATIONS):
            again, terminate, values, next_time = unit.update_discrete_states()
            changed = changed or values
            self.next_time[b] = next_time
            if terminate:
                raise self._terminated(b, t, "the event iteration")
            if not again:
                return changed
        raise FMUError(f"the event iteration did not settle after {MAX_EVENT_ITERATIONS} calls "
                       f"({self.where}, instance '{unit.instance_name}')", fmu=self.block.label,
                       function=unit.fn_discrete, time=t)

    def _terminated(self, b: int, t: float, where: str) -> SimulationTerminated:
        unit = self.units[b]
        return SimulationTerminated(
            f"FMU '{self.block.label}' ({self.where}, instance '{unit.instance_name}') asked to end "
            f"the simulation in {where} at t = {t:.10g} s", block=self.block.name,
            instance=unit.instance_name, time=t, step_from=self.t_last if self.t_last is not None else t)


__all__ = ["MEExchange", "INTERFACE_ME", "INTERFACE_CS", "NATIVE_OBSTACLE"]
