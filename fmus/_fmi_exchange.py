"""The instances of one FMU block and the values exchanged with them, in any process.

:class:`Plan` says everything a run of an FMU block needs in plain, picklable data
(variable *names*, not fmpy objects), so that one plan drives the instances either in this
process (:class:`Exchange`) or in a worker process (:mod:`simwire.fmus.isolated`), which
builds an :class:`Exchange` of its own from the same plan.  Both run the same code on the
same values, so an isolated run gives the in-process numbers to the last bit.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ._fmi_units import UNITS, make_groups

#: how a float signal becomes an FMU input of each kind (None: as it is; other kinds: rounded)
_CONVERT = {"Boolean": lambda v: np.asarray(v) != 0, "Real": None, "Float64": None, "Float32": None}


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
        self._early = self._late = ([], [])
        self._get_calls, self._out_plan, self._steps = [], [], []

    # ------------------------------------------------------------------ life cycle
    def start(self) -> None:
        """Instantiate and initialize one instance per member, then prepare the exchange."""
        plan = self.plan
        variables = {v.name: v for v in self.md.modelVariables}
        unit_class = UNITS[plan.version]
        for b, name in enumerate(plan.instances):
            unit = unit_class(self.md, self.folder, plan.fmu, plan.where, name, self.clock)
            self.units.append(unit)  # before instantiating: close() frees whatever exists
            if self._wrap is not None:  # loading and the one-off calls, naming member b
                unit.route_calls(lambda name, call, b=b: self._wrap(b, name, call))
            unit.instantiate(plan.t0)
            unit.initialize(plan.t0, plan.tolerances[b], [(variables[n], v) for n, v in plan.starts[b]])
        self._prepare(variables)

    def close(self) -> None:
        """Terminate and free every instance (never raises; resumable if interrupted)."""
        while self.units:
            self.units.pop().release()
        self._get_calls, self._steps = [], []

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
        plan = [(i, group.buf[:, sl], _CONVERT.get(group.kind, np.rint))
                for (i, _n, _w), (group, sl) in zip(inputs, placed)]
        return plan, [call for g in groups for call in self._calls(g.setter, g)]

    @staticmethod
    def _set_inputs(exchange, u) -> None:
        plan, set_calls = exchange
        for i, view, convert in plan:
            view[...] = u[i] if convert is None else convert(u[i])  # broadcasts a batch of 1
        for call in set_calls:
            call()

    def outputs(self, t: float, u) -> list:
        """Set the early inputs from ``u``, read every output; fresh float arrays (B, width)."""
        self.clock.time = t
        if self._early[0]:
            self._set_inputs(self._early, u)
        for call in self._get_calls:
            call()
        # fresh arrays: the master holds them until the next exchange
        return [view.copy() if is_float else view.astype(np.float64) for view, is_float in self._out_plan]

    def update(self, t: float, u) -> None:
        """Set the late inputs from ``u`` and advance every instance from ``t`` to ``t + H``."""
        self.clock.time = t
        if self._late[0]:
            self._set_inputs(self._late, u)
        h = self.plan.step
        for step in self._steps:
            step(t, h)

    # ------------------------------------------------------------------ native engine
    def native_table(self, layout) -> np.ndarray | None:
        """What C needs to call the instances: one row per member of addresses
        ``[doStep, instance]`` then ``[function, value references]`` of each group of
        ``layout`` (:func:`simwire.fmus._fmi_native.groups`, which keeps the value
        references alive); None when a function has no C entry point."""
        version = self.plan.version
        rows = []
        for unit in self.units:
            row = [unit.address(f"fmi{version}DoStep"), unit.component]
            for role, group, _members in layout:
                row += [unit.address(group.getter if role == "out" else group.setter), ctypes.addressof(group.vrs)]
            if None in row:
                return None
            rows.append(row)
        return np.array(rows, dtype=np.uint64)

    def native_error(self, b: int, function: str, status: int, t: float):
        """The :class:`FMUError` of member ``b``'s ``function`` returning ``status`` at ``t``
        in C (status -1: an FMI 3 ``doStep`` asked to terminate)."""
        self.clock.time = t
        unit = self.units[b]
        if status < 0:
            return unit.terminated(t + self.plan.step)
        return unit.status_error(function, status)
