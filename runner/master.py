"""The fixed-step co-simulation master.

Time runs on an integer grid ``t_k = t0 + k*h``.  At each step ``k``:

1. **Output pass** in feedthrough order: static and continuous blocks compute their
   outputs; discrete blocks only on their sample hits (outputs are held between hits);
   co-simulation units exchange at their communication points (Gauss-Seidel along the
   order, so a unit downstream sees this instant's upstream outputs).  An algebraic
   loop (``options: {algebraic_loops: solve}``) is solved where its blocks are in the
   order, by Newton's method on its torn signals (:mod:`simwire.loops`), in this pass
   and at every solver stage.
2. **Record** the recorders' inputs; check them for non-finite values.
3. **Discrete updates** of every block with a hit (all from the pre-update values), and
   ``doStep`` of co-simulation units.
4. **Integrate** all native continuous states together as one ODE from ``t_k`` to
   ``t_{k+1}`` (RK4, Heun or Euler); stage evaluations re-run only static and continuous
   blocks, discrete outputs held (zero-order hold).

Sample hits are integers: a block with period ``m`` steps and offset ``o`` fires when
``k >= o`` and ``(k - o) % m == 0``, so multi-rate timing never drifts.  The loop runs
over a precompiled schedule of bound methods and slot indices.
"""

from __future__ import annotations

import signal
import sys
import threading
import time as _time
import weakref
from math import isclose, isfinite
from dataclasses import dataclass
from operator import itemgetter

import numpy as np

from .block import Block
from .errors import BlockRuntimeError, DiagramError, NonFiniteError, SimulationInterrupted, SimwireError
from .progress import Progress
from .results import ResultStream, versions
from .solvers import SCHEMES, evaluate, factors, partial_scheme


@dataclass
class _Entry:
    name: str
    block: object
    mode: int          # 0 static/continuous, 1 discrete, 2 co-simulation
    outputs: object
    ins: list
    outs: list
    p: object
    sl: slice | None = None
    xi: int = -1
    period: int = 1
    offset: int = 0


@dataclass
class _LoopItem:
    """One algebraic loop in a pass plan: its solver and its blocks' plan items, in order."""

    solver: object
    items: list


def _gather(ins):
    """``sig -> inputs``: the signals at slots ``ins`` as a tuple (``itemgetter`` runs in C,
    three times faster than a list comprehension for a few inputs)."""
    if not ins:
        return lambda sig: ()
    if len(ins) == 1:
        i = ins[0]
        return lambda sig: (sig[i],)
    return itemgetter(*ins)


class _Terminated(BaseException):
    """SIGTERM arrived during the loop (a BaseException, like KeyboardInterrupt, so that
    no block's ``except Exception`` swallows it)."""


class _SignalGuard:
    """SIGTERM (and Ctrl-C) as exceptions while the loop runs, held back while the
    results are written.

    Installed only in the main thread (Python runs handlers there) and, for SIGINT, only
    over Python's default handler; the previous handlers come back on exit, and a signal
    held back after the loop ended for another reason is then re-delivered to them (a
    SIGTERM during the final writes still terminates the process, after the writes).
    """

    def __init__(self):
        self.armed = self.fired = False
        self.pending, self.saved = [], {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._install(signal.SIGTERM)
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                self._install(signal.SIGINT)
        self.armed = True
        return self

    def _install(self, signum):
        try:
            self.saved[signum] = signal.signal(signum, self._handle)
        except (ValueError, OSError):  # not settable here: leave it as it is
            pass

    def _handle(self, signum, _frame):
        if not self.armed:
            if signum not in self.pending:
                self.pending.append(signum)
            return
        self.armed, self.fired = False, True  # one exception per run: a second one waits
        raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated(signum)

    def disarm(self):
        self.armed = False

    def __exit__(self, *exc):
        self.armed = False
        for signum, previous in self.saved.items():
            signal.signal(signum, signal.SIG_DFL if previous is None else previous)
        if not self.fired:  # the run already ended for a signal: it has been answered
            for signum in self.pending:
                signal.raise_signal(signum)
        return False


def _wrap(exc, name, t):
    if isinstance(exc, BlockRuntimeError):
        if exc.block is None:
            return BlockRuntimeError(str(exc), block=name, time=t)
        return exc
    if isinstance(exc, SimwireError):
        return exc
    return BlockRuntimeError(f"{type(exc).__name__}: {exc}", block=name, time=t)


def scheme_step(scheme, h, deriv, stage):
    """``step(t, X, sig) -> X+``: one step of ``scheme`` (:data:`simwire.solvers.SCHEMES`)
    with ``deriv(t, X, sig)`` the derivatives and ``stage(t, X, sig)`` the blocks evaluated
    between steps, in the operations the table prescribes."""
    f = factors(h)
    weight, combine = f[scheme.weight], scheme.combine
    stages = [(f[c], f[a]) for c, a in scheme.stages]

    def step(t, X, sig):
        ks = [deriv(t, X, sig)]
        for c, a in stages:
            Xs = X + a * ks[-1]
            tc = t + c
            stage(tc, Xs, sig)
            ks.append(deriv(tc, Xs, sig))
        return X + weight * evaluate(combine, ks)
    return step


class ModelState:
    """Where a stepped model is: step ``k``, time ``t``, states and every signal.

    Made by :meth:`Model.start` and moved on by :meth:`Model.advance`; the signals are
    those of the output pass at ``t`` (the values :meth:`Model.run` records at step
    ``k``), and the next advance begins with the discrete updates at ``k``.

    Attributes
    ----------
    model : Model
        The model this state belongs to.
    k : int
        Step index on the grid ``t_k = t0 + k*h``.
    t : float
        ``t0 + k*h``, computed as the master computes it.
    X : ndarray, shape (batch, nx)
        Continuous states.
    XD : list of ndarray
        Discrete states, one ``(batch, n)`` array per discrete block.
    signals : list of ndarray
        Every signal slot, ``(1 or batch, width)``; read them by name with :meth:`signal`.

    Notes
    -----
    Co-simulation units (FMU blocks) hold their state in their instances, which every
    state of a start shares.  The instances are at the point of one state, the last one
    advanced (or made by :meth:`Model.start`); every other state of the model holds a
    saved point of the units (one FMU state per instance, ``fmi2GetFMUstate``), made by
    :meth:`copy` or when the units moved on to another state, and restored
    (``fmi2SetFMUstate``) when it is advanced: each state is a trajectory of its own.
    Saved FMU states are freed when no state holds them any more (garbage collection,
    or :meth:`free`), and all of them when the units stop.
    """

    __slots__ = ("model", "k", "t", "X", "XD", "signals", "_stepper", "_units", "_epoch", "__weakref__")

    def __init__(self, model, k, t, X, XD, signals, stepper, units=None, epoch=0):
        self.model, self.k, self.t = model, k, t
        self.X, self.XD, self.signals = X, XD, signals
        self._stepper = stepper  # stateless closures over the schedule, shared by copies
        # the units' saved point (a _UnitsSaved, shared by copies of it); None: the units
        # are at this state (or there are none); _FREED after free()
        self._units = units
        self._epoch = epoch  # the start of the units this state belongs to

    def signal(self, name: str) -> np.ndarray:
        """The signal ``name`` at ``t`` as a ``(batch, width)`` copy.

        Parameters
        ----------
        name : str
            A recorded name (``rec.angle``), a block's output port (``motor.angle``) or
            input port (the signal arriving there), as :meth:`Model.signal_slot` takes.
        """
        value = self.signals[self.model.signal_slot(name)]
        return np.array(np.broadcast_to(value, (self.model.batch, value.shape[1])))

    def copy(self) -> "ModelState":
        """A deep snapshot: advancing either one leaves the other as it was.

        With co-simulation units (FMU blocks) the snapshot also holds the units' point:
        every instance's FMU state (``fmi2GetFMUstate`` / ``fmi3GetFMUState``) and the
        values the exchange holds about it.  Advancing the snapshot (or any other state
        of the model) later puts the instances back there first (``fmi2SetFMUstate``),
        so re-stepping reproduces the trajectory exactly; to return to one point more
        than once, advance copies of it (``model.advance(snapshot.copy(), n)``).

        Raises
        ------
        FMUError
            An FMU block's FMU does not declare ``canGetAndSetFMUstate`` (FMI 3.0
            ``canGetAndSetFMUState``); the message names the block and the flag.
        SimwireError
            A co-simulation unit that is not an FMU cannot save its state; or the units
            were stopped or started again since this state was made.
        """
        units = self.model._units_saved(self) if self.model.cosim else None
        return ModelState(self.model, self.k, self.t, self.X.copy(), [x.copy() for x in self.XD],
                          [s.copy() for s in self.signals], self._stepper, units, self._epoch)

    def free(self) -> None:
        """Let go of this state's saved point of the co-simulation units now, instead of
        at garbage collection; its FMU states are freed unless a copy shares them.  The
        state can no longer be advanced.  Without co-simulation units: nothing."""
        if not self.model.cosim or self._units is _FREED:
            return
        self.model._forget_units(self)
        self._units = _FREED

    def __repr__(self):
        return f"ModelState(k={self.k}, t={self.t:.10g}, nx={self.X.shape[1]}, batch={self.X.shape[0]})"


#: ModelState._units of a state whose saved point was let go of (ModelState.free)
_FREED = "freed"


class _UnitsSaved:
    """One saved point of a model's co-simulation units: ``[(entry, saved), ...]`` as each
    block's ``save_state`` made it (immutable: restored as often as wanted).  Each saved
    object frees its FMU states itself when garbage collected, so dropping this frees them."""

    __slots__ = ("parts",)

    def __init__(self, parts):
        self.parts = parts


class Model:
    """A compiled diagram, ready to run (possibly as a batch).

    Build it with :func:`simwire.compiler.compile`.  :meth:`run` may be called more than
    once; each run starts from the initial states.

    Tools that step the model themselves (linearization, the exported FMU's run time,
    rollback) use the stepping API: ``state = model.start()``, :meth:`advance` /
    :meth:`advance_to`, :meth:`outputs` or ``state.signal("block.port")``, and
    ``state.copy()`` to keep a point to return to (FMU blocks included, through their
    FMU state: see :class:`ModelState`).  It runs the run loop's own pieces, so its
    values are :meth:`run`'s to the last bit (Python engine).
    """

    #: the state whose point the co-simulation units are at (a weak reference), and the
    #: count of unit starts and stops (a state of an earlier one cannot be advanced)
    _units_at = None
    _units_epoch = 0

    def __init__(self, diagram, graph, solver="rk4", fuse=True, collapse=True, engine="auto"):
        self.diagram = diagram
        self.graph = graph
        self.solver = solver
        self.batch = graph.batch.size
        self.h = graph.h
        self.t0 = float(diagram.time.start)
        self.n_steps = graph.n_steps
        self.collapse = collapse
        self._record_times = (None, None)  # (every, its times): see record_times
        blocks, order, drivers = graph.blocks, graph.order, graph.drivers
        self.fused = []
        # a loop's blocks stay as they are: the solver evaluates them side by side in the
        # order (fusing could not order the loop anyway)
        if fuse and not graph.loops:
            from .blas import one_thread
            from .fusion import fuse_linear
            with one_thread():  # small products: BLAS threads would only spin against ours
                blocks, order, drivers, self.fused = fuse_linear(graph, singles=solver == "expm")
        self.blocks, self.order, self.drivers = blocks, order, drivers
        self._layout()
        if solver == "expm":
            self._check_expm()
        self.requested_engine = engine
        self.flush_subnormals = bool(diagram.options.get("flush_subnormals", False))
        self.set_engine(engine)

    def set_engine(self, engine: str = "auto") -> None:
        """Choose the engine again (after a change that decides it: FMU blocks isolated
        in worker processes cannot be called from C).

        Parameters
        ----------
        engine : {"auto", "python", "native"}
            As ``options: {engine: ...}``; sets :attr:`engine` and :attr:`engine_reason`.
        """
        self.engine, self.engine_reason, self._native_codes = self._choose_engine(engine)
        self._native_loops = {}

    def _choose_engine(self, requested):
        """``(engine, why, codes)``: the native engine when asked for or (``auto``) when every
        block has C and a compiler exists.

        Also where the Python engine collapses the step into matrices: the native loop
        applies the same matrices in C, member by member (``x+ = Phi x + G w``, entries zero
        in every member skipped), which for motor_pid (5 states, RK4) is 2-3x fewer
        operations than its four solver stages.
        """
        from . import native
        from .cbuild import find_compiler
        if requested not in native.ENGINES:
            raise DiagramError(f"unknown engine {requested!r} (known: {', '.join(native.ENGINES)})")
        if requested == "python":
            return "python", "asked for", None
        why, codes = [], {}
        for solver in self.loop_solvers:
            why.append(f"algebraic loop {solver.loop.text} is solved by Newton's method "
                       f"(options.algebraic_loops: solve), which only the Python engine does")
        for e in self.major:
            code = e.block.native(e.p, self.batch)
            if code is None:
                kind = e.block.type_name or "fused linear group"
                obstacle = e.block.native_obstacle() or "has no C implementation"
                why.append(f"block '{e.name}' ({kind}) {obstacle}")
            codes[e.name] = code
        if find_compiler() is None:
            why.append("no C compiler (cc or gcc; or set CC)")
        if requested == "native" and why:
            raise DiagramError("engine 'native' is not possible: " + "; ".join(why))
        if why:
            return "python", "; ".join(why), None
        if self.collapsed_block is None:
            return "native", "every block has C", codes
        return "native", "every block has C (the linear group's step runs in C as matrices)", codes

    def native_emitter(self):
        """The :class:`simwire.native.Emitter` of this model: its C, as the native engine
        prints it (the exported C FMU's step too).

        Raises
        ------
        DiagramError
            A block has no C (the reason :attr:`engine_reason` gives).
        """
        from .native import Emitter
        codes = self._native_codes
        if codes is None:
            _engine, why, codes = self._choose_engine("native")  # raises naming the blocks
        return Emitter(self, codes)

    def _native_loop(self, state_cols, recorded):
        # what is recorded shapes the loop: a run with the blocks' event columns
        # (simwire.events) and a statistics run without them are two loops
        key = (bool(state_cols), tuple(n for n, *_ in recorded))
        if key not in self._native_loops:
            from .native import build
            offs = []
            if state_cols:
                offs = [(n, sl.stop - sl.start, "x", sl.start) for n, sl in self.state_owner]
                offs += [(e.name, e.block.n_states, "xd", self.xd_offsets[e.name])
                         for e in self.discrete if e.block.n_states]
            self._native_loops[key] = build(self, self._native_codes, offs, recorded)
        return self._native_loops[key]

    def _check_expm(self):
        """``expm`` steps only a diagram that collapses into one linear group (else: why)."""
        if not self.nx or self.collapsed_block is not None:
            return
        owners = [d[4] for d in self.derivs]
        if len(owners) > 1:
            why = f"its states belong to {len(owners)} separate blocks/groups ({', '.join(owners)})"
        elif not self.blocks[owners[0]].matrix_step:
            why = f"block '{owners[0]}' is not linear"
        elif not self.collapse:
            why = "collapsing the step into matrices is turned off"
        else:
            why = "a block evaluated between steps reads the linear group (a non-linear feedback)"
        raise DiagramError(f"solver 'expm' needs every continuous state in one fused linear group "
                           f"driven by time-only inputs, but {why}; use rk4")

    # ------------------------------------------------------------------ layout
    def _layout(self):
        B = self.batch
        slots, signals = {}, []
        for name in self.order:
            blk = self.blocks[name]
            for port in blk.output_names():
                slots[(name, port)] = len(signals)
                signals.append(np.zeros((1, blk.out_widths[port])))
        tear_in, tear_slots = self._tear_slots(slots, signals)
        self.signals0 = signals
        nx = 0
        self.major, self.minor, self.derivs, self.discrete, self.cosim = [], [], [], [], []
        self.recorded = []
        #: ``(block, input slot, width)`` of every stop block (:attr:`Block.stops_run`)
        self.stops = []
        x0_parts, self.xd0 = [], []
        self.state_owner = []
        for name in self.order:
            blk = self.blocks[name]
            ins = []
            for port in blk.input_names():
                conn = self.drivers.get((name, port))
                if conn is None:  # an optional input left open reads zeros
                    slots[("", f"{name}.{port}")] = len(signals)
                    signals.append(np.zeros((1, blk.in_widths.get(port, 1))))
                    ins.append(len(signals) - 1)
                else:  # a torn wire of an algebraic loop reads the loop's unknown
                    ins.append(tear_in.get((name, port), slots[conn.src]))
            if blk.stops_run:
                self.stops.append((name, ins[0], blk.in_widths.get("in", 1)))
                continue
            if blk.records:
                for port, slot in zip(blk.input_names(), ins):
                    conn = self.drivers[(name, port)]
                    src_port = self.blocks[conn.src[0]].port(conn.src[1], "out")
                    # the compiler infers units on the unfused graph (consumers' units);
                    # a fused group's ports declare none of their own
                    unit = (self.graph.recorded_units.get((name, port))
                            or (src_port.unit if src_port else None))
                    self.recorded.append((f"{name}.{port}", slot, blk.in_widths[port], unit))
                continue
            outs = [slots[(name, port)] for port in blk.output_names()]
            entry = _Entry(name, blk, 0, blk.outputs, ins, outs, blk.p)
            if blk.kind == "continuous" and blk.n_states:
                entry.sl = slice(nx, nx + blk.n_states)
                nx += blk.n_states
                x0_parts.append(np.broadcast_to(np.asarray(blk.initial_state(blk.p, B), float),
                                                (B, blk.n_states)))
                self.derivs.append((blk.derivatives, entry.sl, ins, blk.p, name))
                members = blk.member_states or [(name, slice(0, blk.n_states))]
                for member, local in members:  # a fused group reports its blocks' own states
                    self.state_owner.append((member, slice(entry.sl.start + local.start,
                                                           entry.sl.start + local.stop)))
            elif blk.kind in ("discrete", "cosim"):
                entry.mode = 1 if blk.kind == "discrete" else 2
                entry.period, entry.offset = self.graph.periods.get(name, (1, 0))
                if blk.kind == "discrete":
                    entry.xi = len(self.xd0)
                    self.xd0.append(np.array(np.broadcast_to(
                        np.asarray(blk.initial_state(blk.p, B), float), (B, blk.n_states))))
                    self.discrete.append(entry)
                else:
                    self.cosim.append(entry)
            self.major.append(entry)
        needed = self._needed_between_steps()
        self.minor = [(e.outputs, e.sl, e.ins, e.outs, e.p, e.name) for e in self.major
                      if e.mode == 0 and e.name in needed and not getattr(e.block, "constant", False)]
        self.nx = nx
        self.single_ode = len(self.derivs) == 1
        self._pass_plans = (self._pass_plan(first=True), self._pass_plan(first=False))
        self._minor_plan = [(fn, sl, _gather(ins), outs, p, name) for fn, sl, ins, outs, p, name in self.minor]
        self._deriv_plan = [(fn, sl, _gather(ins), p, name) for fn, sl, ins, p, name in self.derivs]
        self._held_plan = [(e.outputs, e.sl, _gather(e.ins), e.outs, e.p, e.name) for e in self.major
                           if e.mode == 0 and not getattr(e.block, "constant", False)]
        self._loop_solvers(tear_slots)
        self.update_plan = [(e.block.update, _gather(e.ins), e.p, e.period, e.offset, e.name)
                            for e in self.cosim]
        self.x0 = np.hstack(x0_parts) if x0_parts else np.zeros((B, 0))
        # the discrete states side by side, in the order of self.discrete (the native
        # engine's XD row): block name -> first column
        self.xd_offsets, col = {}, 0
        for e in self.discrete:
            self.xd_offsets[e.name] = col
            col += e.block.n_states
        self.slots = slots
        self.collapsed_block = self._collapsible()

    def _collapsible(self):
        """The one LTI block (a fused group) holding every state, with time-only inputs, whose
        solver step can be applied as matrices; None when the stages must be stepped."""
        if not (self.single_ode and self.collapse):
            return None
        name = self.derivs[0][4]
        if not self.blocks[name].matrix_step or self._downstream_in_minor(name):
            return None
        return name

    def _needed_between_steps(self):
        """Blocks whose outputs the solver stages need: the upstream of every state's inputs.

        Outputs only recorded or read by discrete blocks are computed at the steps alone.
        """
        needed, todo = set(), [n for n in self.order if self.blocks[n].kind == "continuous"
                               and self.blocks[n].n_states]
        while todo:
            name = todo.pop()
            for port in self.blocks[name].input_names():
                conn = self.drivers.get((name, port))
                if conn and conn.src[0] not in needed and self.blocks[conn.src[0]].kind in ("static", "continuous"):
                    needed.add(conn.src[0])
                    todo.append(conn.src[0])
        return needed

    # ------------------------------------------------------------------ algebraic loops
    def _tear_slots(self, slots, signals):
        """``(tear_in, per_loop)``: a signal slot for each unknown of every algebraic loop
        (appended to ``signals``, zeros: the first iteration's start), the slot each torn
        input reads, and per loop the ``(z_slot, y_slot, width)`` of its unknowns."""
        tear_in, per_loop = {}, []
        for loop in self.graph.loops:
            mine = []
            for src, dsts in loop.tears:
                width = self.blocks[src[0]].out_widths[src[1]]
                mine.append((len(signals), slots[src], width))
                for dst in dsts:
                    tear_in[dst] = len(signals)
                signals.append(np.zeros((1, width)))
            per_loop.append(mine)
        return tear_in, per_loop

    def _loop_solvers(self, tear_slots):
        """:attr:`loop_solvers` (one :class:`~simwire.loops.LoopSolver` per loop) and the
        pass plans with each loop's blocks grouped into one item."""
        from .loops import DEFAULT_MAX_ITER, DEFAULT_TOL, LoopSolver
        options = self.diagram.options
        tol = float(options.get("algebraic_tol", DEFAULT_TOL))
        max_iter = int(float(options.get("algebraic_max_iter", DEFAULT_MAX_ITER)))
        self.loop_solvers = [LoopSolver(loop, mine, tol, max_iter)
                             for loop, mine in zip(self.graph.loops, tear_slots)]
        if self.loop_solvers:
            self._loop_plans = tuple(self._group_loops(plan, 9) for plan in self._pass_plans)
            self._minor_loop_plan = self._group_loops(self._minor_plan, 5)
            self._held_plan = self._group_loops(self._held_plan, 5)
            # the passes solve the loops (instance attributes over the plain methods)
            self._output_pass = self._solving_pass
            self._minor_pass = lambda t, X, sig: self._solving_minor(self._minor_loop_plan, t, X, sig)

    def _group_loops(self, plan, name_at):
        """``plan`` with the items of each loop's blocks (side by side in the order: the
        compiler put them so) replaced by one :class:`_LoopItem`; ``item[name_at]`` is an
        item's block name."""
        member = {n: solver for solver in self.loop_solvers for n in solver.loop.blocks}
        out = []
        for item in plan:
            solver = member.get(item[name_at])
            if solver is None:
                out.append(item)
            elif out and isinstance(out[-1], _LoopItem) and out[-1].solver is solver:
                out[-1].items.append(item)
            else:
                out.append(_LoopItem(solver, [item]))
        return out

    def _solving_pass(self, k, t, X, XD, sig):
        """The output pass at step ``k`` of a model with algebraic loops, each solved where
        its blocks are in the order."""
        for item in self._loop_plans[k > 0]:
            if isinstance(item, _LoopItem):
                items = item.items
                item.solver.solve(lambda: self._pass_items(items, k, t, X, XD, sig), sig, t)
            else:
                self._pass_items((item,), k, t, X, XD, sig)

    def _solving_minor(self, plan, t, X, sig):
        """A pass between steps (or off the grid) of a model with algebraic loops: those of
        the loops' blocks in ``plan`` solved again, the held ones' outputs kept."""
        for item in plan:
            if isinstance(item, _LoopItem):
                items = item.items
                item.solver.solve(lambda: self._minor_items(items, t, X, sig), sig, t)
            else:
                self._minor_items((item,), t, X, sig)

    def _loops_meta(self) -> dict:
        """``{"algebraic_loops": [...]}`` for ``meta.json`` ({} without loops): per loop its
        cycle, blocks, tears, tolerance and iteration limit, and statistics counted afresh
        from this call on (:meth:`meta` is called as a run starts: they are the run's)."""
        if not self.loop_solvers:
            return {}
        return {"algebraic_loops": [{**s.loop.info(), "tol": s.tol, "max_iter": s.max_iter,
                                     "stats": s.reset_stats()} for s in self.loop_solvers]}

    # ------------------------------------------------------------------ passes
    def _pass_plan(self, first):
        """The output pass as tuples ``(fn, sl, xi, gather, out1, outs, p, period, offset, name)``.

        ``period`` 0 means every step (continuous and static blocks, and at the first step
        every block); ``out1`` is the slot of a block's only output (else -1).  After the
        first step, blocks declared ``constant`` (Simulink's constant sample time: outputs
        that never change) are left out.
        """
        plan = []
        for e in self.major:
            if not first and getattr(e.block, "constant", False):
                continue
            periodic = not first and e.mode and not (e.period == 1 and e.offset == 0)
            # accepted steps: a block overriding Block.step_outputs is called there
            fn = e.block.step_outputs if type(e.block).step_outputs is not Block.step_outputs else e.outputs
            plan.append((fn, e.sl if e.mode == 0 else None, e.xi if e.mode == 1 else -1,
                         _gather(e.ins), e.outs[0] if len(e.outs) == 1 else -1, e.outs, e.p,
                         e.period if periodic else 0, e.offset, e.name))
        return plan

    def _output_pass(self, k, t, X, XD, sig):
        # with algebraic loops this is _solving_pass (bound in _loop_solvers: no test here)
        self._pass_items(self._pass_plans[k > 0], k, t, X, XD, sig)

    def _pass_items(self, plan, k, t, X, XD, sig):
        """Evaluate the items of an output pass plan (:meth:`_pass_plan`) at step ``k``."""
        name = None
        try:
            for fn, sl, xi, gather, out1, outs, p, period, offset, name in plan:
                if period and (k < offset or (k - offset) % period):
                    continue
                y = fn(t, XD[xi] if xi >= 0 else None if sl is None else X[:, sl], gather(sig), p)
                if out1 >= 0:
                    sig[out1] = y[0]
                else:
                    for slot, value in zip(outs, y):
                        sig[slot] = value
        except Exception as exc:
            raise _wrap(exc, name, t) from exc

    def _minor_pass(self, t, X, sig):
        # with algebraic loops the grouped plan is solved instead (bound in _loop_solvers)
        self._minor_items(self._minor_plan, t, X, sig)

    def _minor_items(self, plan, t, X, sig):
        """Evaluate items ``(fn, sl, gather, outs, p, name)`` between steps (or off the grid)."""
        name = None
        try:
            for fn, sl, gather, outs, p, name in plan:
                y = fn(t, None if sl is None else X[:, sl], gather(sig), p)
                for slot, value in zip(outs, y):
                    sig[slot] = value
        except Exception as exc:
            raise _wrap(exc, name, t) from exc

    def _derivatives(self, t, X, sig):
        name = None
        if self.single_ode:  # one block holds every state: no assembly needed
            fn, _sl, gather, p, name = self._deriv_plan[0]
            try:
                return fn(t, X, gather(sig), p)
            except Exception as exc:
                raise _wrap(exc, name, t) from exc
        dX = np.empty_like(X)
        try:
            for fn, sl, gather, p, name in self._deriv_plan:
                dX[:, sl] = fn(t, X[:, sl], gather(sig), p)
        except Exception as exc:
            raise _wrap(exc, name, t) from exc
        return dX

    def _updates(self, k, t, XD, sig):
        e = name = None
        try:
            new = []
            for e in self.discrete:
                if k >= e.offset and (k - e.offset) % e.period == 0:
                    new.append((e.xi, e.block.update(t, XD[e.xi], [sig[i] for i in e.ins], e.p)))
            for xi, value in new:
                XD[xi] = value
            e = None
            for update, gather, p, period, offset, name in self.update_plan:
                if period == 1 and not offset or k >= offset and (k - offset) % period == 0:
                    update(t, None, gather(sig), p)
        except Exception as exc:
            raise _wrap(exc, e.name if e else name, t) from exc

    def _step(self, t, X, sig):
        """One solver step naming the failing block (the slow path of :meth:`_tick`)."""
        return scheme_step(SCHEMES[self.solver], float(self.h), self._derivatives, self._minor_pass)(t, X, sig)

    def _build_stepper(self):
        """The solver step as closures over the schedule, without per-call attribution.

        :meth:`run` falls back to :meth:`_step` (same arithmetic, names the failing block)
        when this raises, so the hot path pays for no bookkeeping.
        """
        minor = self._minor_plan
        if self.single_ode:
            dfn, _sl, dgather, dp, _name = self._deriv_plan[0]

            def deriv(t, X, sig):
                return dfn(t, X, dgather(sig), dp)
        else:
            deriv = self._derivatives

        def stage(t, X, sig):
            for fn, sl, gather, outs, p, _name in minor:
                y = fn(t, None if sl is None else X[:, sl], gather(sig), p)
                for slot, value in zip(outs, y):
                    sig[slot] = value

        if len(minor) == 1 and not self.minor[0][2] and len(minor[0][3]) == 1 and minor[0][1] is None:
            sfn, _sl, _gather_, (sout,), sp, _name = minor[0]

            def stage(t, X, sig):  # noqa: F811 - the common case: one source feeds the ODE
                sig[sout] = sfn(t, None, (), sp)[0]

        if self.loop_solvers:
            stage = self._minor_pass  # noqa: F811 - every stage solves the loops again

        collapsed = self._collapsed_linear_step(stage)
        if collapsed is not None:
            return collapsed
        return scheme_step(SCHEMES[self.solver], float(self.h), deriv, stage)

    def _collapsed_linear_step(self, stage):
        """The step as matrices when every state belongs to one LTI block (a fused group)
        whose inputs depend on time only: see :meth:`FusedLinear.transition`.  None otherwise."""
        if self.collapsed_block is None:
            return None
        blk = self.blocks[self.collapsed_block]
        h = float(self.h)
        phi, terms = blk.transition(h, self.solver)
        ins = self.derivs[0][2]
        batched = phi.ndim == 3
        phi_t = phi if batched else phi.T
        plan = [(c, [(ins[i], G if batched else G.T) for i, G in enumerate(mats) if np.any(G)])
                for c, mats in terms]
        # every input term of the step as one product: the inputs of all stages side by
        # side against their matrices stacked the same way
        mats = [G for _c, group in plan for _slot, G in group]
        G_all = (np.concatenate(mats, axis=2 if batched else 0) if mats else None)

        def inputs(t, X, sig):
            ws = []
            for c, group in plan:
                if c:
                    stage(t + c * h, X, sig)
                ws.extend(sig[slot] for slot, _G in group)
            rows = max(w.shape[0] for w in ws)
            return np.concatenate([w if w.shape[0] == rows else np.broadcast_to(w, (rows, w.shape[1]))
                                   for w in ws], axis=1)

        if batched:
            def step(t, X, sig):
                # einsum is numpy's fastest small batched mat-vec (matmul is ~1.5x slower here)
                x = np.einsum("bij,bj->bi", phi_t, X)
                if G_all is None:
                    return x
                W = inputs(t, X, sig)
                return x + (np.einsum("bij,j->bi", G_all, W[0]) if W.shape[0] == 1 else
                            np.einsum("bij,bj->bi", G_all, W))
        else:
            def step(t, X, sig):
                x = X @ phi_t
                return x if G_all is None else x + inputs(t, X, sig) @ G_all
        return step

    def _downstream_in_minor(self, name):
        """Whether a block evaluated between steps reads (through others) block ``name``."""
        reached, todo = {name}, [name]
        consumers = {}
        for (dst, _port), conn in self.drivers.items():
            consumers.setdefault(conn.src[0], set()).add(dst)
        while todo:
            for dst in consumers.get(todo.pop(), ()):
                if dst not in reached:
                    reached.add(dst)
                    todo.append(dst)
        return any(entry[5] in reached for entry in self.minor)

    # ------------------------------------------------------------------ stop blocks
    def stop_request(self, index: int, member: int, t: float):
        """The :class:`~simwire.errors.SimulationTerminated` of stop block ``index`` of
        :attr:`stops` (its input nonzero for batch ``member`` at time ``t``): raised by
        either engine's loop, it ends :meth:`run` normally there."""
        from .errors import SimulationTerminated
        name = self.stops[index][0]
        instance = f"{name}[{member}]" if self.batch > 1 else name
        return SimulationTerminated(f"{self.blocks[name].type_name} '{instance}': its input became nonzero "
                                    f"at t = {t:.10g} s", block=name, instance=instance, time=t, step_from=t)

    def check_stops(self, sig, t) -> None:
        """Raise :meth:`stop_request` for the first stop block whose input holds a nonzero
        (or NaN) element in some member (the lowest such member)."""
        for index, (_name, slot, _width) in enumerate(self.stops):
            hit = np.any(sig[slot] != 0.0, axis=1)
            if hit.any():
                raise self.stop_request(index, int(np.argmax(hit)), t)

    # ------------------------------------------------------------------ diagnosis
    def nonfinite_error(self, sig, X, t) -> NonFiniteError:
        """The error naming the first block output or state that is NaN or infinite.

        Parameters
        ----------
        sig : list of ndarray
            Signal slots, as in :attr:`ModelState.signals`.
        X : ndarray, shape (rows, nx)
            Continuous states.
        t : float
            Time to report.

        Returns
        -------
        NonFiniteError
            Naming the block (and port) when one is found, else a generic one.
        """
        for e in self.major:
            for port, slot in zip(e.block.output_names(), e.outs):
                if not np.all(np.isfinite(sig[slot])):
                    return NonFiniteError("output became non-finite (NaN or inf)", block=e.name,
                                          port=port, time=t)
        for name, sl in self.state_owner:
            if not np.all(np.isfinite(X[:, sl])):
                return NonFiniteError("state became non-finite (NaN or inf) during the step",
                                      block=name, time=t)
        return NonFiniteError("a value became non-finite", time=t)

    # ------------------------------------------------------------------ stepping API
    def start(self) -> ModelState:
        """The model at its first step, ``t0``: initial states, outputs computed.

        Co-simulation units are started as :meth:`run` starts them; stop them with
        :meth:`stop_units`.  Stepping always uses the Python engine: it reproduces a
        ``run(engine="python")`` to the last bit (the native engine agrees to rounding).

        Returns
        -------
        ModelState
        """
        t0 = self.t0
        self._start_units()
        state = ModelState(self, 0, t0, self.x0.copy(), [x.copy() for x in self.xd0],
                           list(self.signals0), self._build_stepper() if self.nx else None,
                           epoch=self._units_epoch)
        if self.cosim:
            self._units_at = weakref.ref(state)
        self._output_pass(0, t0, state.X, state.XD, state.signals)
        return state

    def restore(self, state: ModelState) -> ModelState:
        """Put the co-simulation units (FMU instances) back to ``state``'s point now.

        :meth:`advance`, :meth:`advance_to` and :meth:`refresh` do this themselves; call
        it to restore at a moment of your choosing (its errors then, not in the next
        step).  The state the units were at keeps its point (saved first, as
        :meth:`ModelState.copy` does).  Without co-simulation units: nothing.

        Parameters
        ----------
        state : ModelState
            From :meth:`start` of this model, or a copy of one.

        Returns
        -------
        ModelState
            ``state`` itself.

        Raises
        ------
        SimwireError
            The units were stopped or started again since ``state`` was made, or the
            state was freed (:meth:`ModelState.free`).
        FMUError
            An FMU's get or set FMU state call failed.
        """
        if state.model is not self:
            raise DiagramError("this state belongs to another model")
        self._bring_units(state)
        return state

    # ------------------------------------------------------------------ units' saved points
    def _check_units_epoch(self, state) -> None:
        if state._units is _FREED:
            raise SimwireError("this state was freed (ModelState.free): its co-simulation units' "
                               "saved point is gone")
        if state._epoch != self._units_epoch:
            names = ", ".join(e.name for e in self.cosim)
            raise SimwireError(f"the co-simulation units ({names}) were stopped or started again "
                               f"(stop_units, start or run) since this state was made: its FMU "
                               f"states are gone; start again with model.start()")

    def _save_units(self) -> _UnitsSaved:
        """The units' current point (each block's ``save_state``)."""
        parts = []
        for e in self.cosim:
            save = getattr(e.block, "save_state", None)
            if save is None:
                names = ", ".join(x.name for x in self.cosim)
                raise SimwireError(f"a state of a model with co-simulation units ({names}) cannot be "
                                   f"copied: unit '{e.name}' cannot save and restore its own state")
            parts.append((e, save()))  # on a failure, those made so far are freed with `parts`
        return _UnitsSaved(parts)

    def _units_saved(self, state) -> _UnitsSaved:
        """The saved point of the units at ``state`` (for a copy): its own when it has
        one, else (the units are at it) a new one."""
        self._check_units_epoch(state)
        if state._units is not None:
            return state._units  # immutable: shared with the copy
        return self._save_units()

    def _bring_units(self, state) -> None:
        """Make the units be at ``state``: save the point of the state they are at (if it
        is still alive), restore ``state``'s."""
        if not self.cosim:
            return
        self._check_units_epoch(state)
        at = self._units_at() if self._units_at is not None else None
        if at is state:
            return
        if state._units is None:
            raise SimwireError("this state has no saved point of its co-simulation units")
        if at is not None and at._units is None:
            at._units = self._save_units()  # it keeps its point
        saved, self._units_at = state._units, None  # half restored: at no state
        for e, part in saved.parts:
            e.block.restore_state(part)
        state._units, self._units_at = None, weakref.ref(state)  # copies keep `saved`

    def _forget_units(self, state) -> None:
        """``state`` lets go of its saved point (:meth:`ModelState.free`); the units no
        longer keep to it if they are at it."""
        if self._units_at is not None and self._units_at() is state:
            self._units_at = None

    def advance(self, state: ModelState, steps: int = 1, nonfinite: str = "raise",
                stops: str = "raise") -> ModelState:
        """Move ``state`` on by ``steps`` steps, in place, as :meth:`run` does.

        Each step is the run loop's: discrete updates and unit steps at ``k``, one solver
        step, then the output pass at ``k + 1``; so advancing in pieces gives what one
        advance (and :meth:`run`) gives, bit for bit.  The grid goes on past
        ``time.stop``.

        Stop blocks (:attr:`Block.stops_run`, ``sink.stop``) end the stepping where they
        end :meth:`run`: after the output pass of the step at which a stop input holds a
        nonzero (or NaN) element, advance raises the
        :class:`~simwire.errors.SimulationTerminated` :meth:`run` ends with
        (:meth:`stop_request`: ``error.block``, ``error.instance``, ``error.time``), the
        state complete at that step (``state.k``, ``state.t``, its signals and states
        are the ones :meth:`run` records last).  Advancing a state that is already at
        such a step (``steps > 0``; also the one :meth:`start` gives, when the input is
        nonzero at ``t0``) raises it again without stepping: the run ended there.

        Parameters
        ----------
        state : ModelState
            From :meth:`start` (or a copy of one); changed in place.
        steps : int
            Number of steps, >= 0.
        nonfinite : {"raise", "keep"}
            As in :meth:`run`, for the states after each step (outputs are not checked:
            read them and decide).
        stops : {"raise", "ignore"}
            ``"ignore"`` steps on through stop blocks (as exported FMUs and
            :func:`simwire.analysis.linearize` do).

        Returns
        -------
        ModelState
            ``state`` itself.  After an exception it holds the last complete step's ``k``
            and ``X`` but possibly part of the failing step's signals: keep a
            :meth:`ModelState.copy` to go back to.

        Raises
        ------
        SimulationTerminated
            A stop block's input became nonzero (see above): a normal end, the state
            complete at that step.
        """
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise DiagramError(f"steps must be a whole number >= 0, not {steps!r}")
        if nonfinite not in ("raise", "keep"):
            raise ValueError(f"nonfinite must be 'raise' or 'keep', not {nonfinite!r}")
        if stops not in ("raise", "ignore"):
            raise ValueError(f"stops must be 'raise' or 'ignore', not {stops!r}")
        if state.model is not self:
            raise DiagramError("this state belongs to another model")
        watch = bool(self.stops) and stops == "raise"
        if steps and watch:  # a state where the run ended: no step beyond it
            self.check_stops(state.signals, state.t)
        if steps:
            self._bring_units(state)  # the FMU instances at this state's point
        with np.errstate(all="ignore"):  # as in run(): a NaN is reported by block, not warned
            self._advance(state, int(steps), nonfinite == "raise", watch)
        return state

    def _advance(self, state, steps, check, watch=False):
        """The steps of :meth:`advance`: the run loop's own step and output pass (and,
        with ``watch``, its check of the stop blocks after the pass)."""
        h, t0, nx = float(self.h), self.t0, self.nx
        output_pass, tick, step = self._output_pass, self._tick, state._stepper
        k, X, XD, sig = state.k, state.X, state.XD, state.signals
        try:
            for k in range(k, k + steps):
                X = tick(k, t0 + k * h, X, XD, sig, step)
                if nx and check and not np.isfinite(X).all():
                    raise self.nonfinite_error(sig, X, t0 + (k + 1) * h)
                output_pass(k + 1, t0 + (k + 1) * h, X, XD, sig)
                state.k, state.X = k + 1, X  # only complete steps count
                if watch:
                    self.check_stops(sig, t0 + (k + 1) * h)
        finally:
            state.t = t0 + state.k * h

    def _tick(self, k, t, X, XD, sig, step):
        """Step ``k`` after its output pass (shared by run and advance): discrete updates
        and unit steps at ``k``, then the solver step with ``step`` (from
        :meth:`_build_stepper`); returns the states at ``k + 1``."""
        self._updates(k, t, XD, sig)
        if not self.nx:
            return X
        try:
            return step(t, X, sig)
        except Exception:  # noqa: BLE001 - redo with attribution; raises
            return self._step(t, X, sig)

    def advance_to(self, state: ModelState, t: float, nonfinite: str = "raise",
                   stops: str = "raise") -> ModelState:
        """Move ``state`` on to the grid point ``t`` (see :meth:`advance`; a stop block
        ends it as there, with :class:`~simwire.errors.SimulationTerminated`).

        Parameters
        ----------
        state : ModelState
        t : float
            A grid time ``t0 + k*h`` at or after ``state.t``, matched with
            :func:`math.isclose` (relative 1e-12, absolute 1e-9 h).
        nonfinite : {"raise", "keep"}
        stops : {"raise", "ignore"}

        Returns
        -------
        ModelState
            ``state`` itself.

        Raises
        ------
        DiagramError
            ``t`` is not on the grid or lies before ``state.t``.
        """
        h, t = float(self.h), float(t)
        k = round((t - self.t0) / h) if np.isfinite(t) else -1
        if k < 0 or not isclose(self.t0 + k * h, t, rel_tol=1e-12, abs_tol=1e-9 * h):
            raise DiagramError(f"t = {t!r} s is not on the time grid t0 + k*h "
                               f"(t0 = {self.t0:g} s, h = {h:g} s)")
        if k < state.k:
            raise DiagramError(f"t = {t:g} s is before the state's t = {state.t:g} s "
                               f"(go back to a ModelState.copy() made earlier)")
        return self.advance(state, k - state.k, nonfinite, stops)

    def advance_partial(self, state: ModelState, dt: float, nonfinite: str = "raise") -> ModelState:
        """Move ``state`` on by ``dt`` seconds short of (or up to) the next grid point, in
        place: a partial step, for a master whose communication points fall off the grid.

        The grid ``t0 + k*h`` is kept.  A state off the grid is one with ``state.t``
        strictly between ``t_k`` (``state.k``) and ``t_{k+1}``; it is reached and left
        only through this method (:meth:`advance` steps from grid points only: bring an
        off-grid state to ``t_{k+1}`` with ``advance_partial(state, t_{k+1} - state.t)``
        first).  One call:

        1. the output pass at ``state.t``: on a grid point the full one (as
           :meth:`refresh`); off the grid without discrete hits (discrete outputs held);
        2. leaving a grid point (``dt > 0``): the discrete updates at ``k``, as the full
           step does them, from the signals at ``t_k``; discrete states are then held
           until the next grid point;
        3. one step of the solver's stages (:data:`simwire.solvers.SCHEMES`, the scheme
           table with step ``dt``) over the blocks' derivatives, blocks between steps
           evaluated at the stage times.  The collapsed matrix step of a fused linear
           group is not used: its stage form is the same arithmetic rearranged (equal
           to rounding).  ``expm`` has no stages: its partial steps are RK4's (within
           RK4's local error, ``O(dt^5)``, of the exact step), as in the C FMU, so that
           both exported back ends agree;
        4. landing within ``1e-9 h`` of ``t_{k+1}``: the state is on the grid point
           ``k + 1``, ``t`` the master's ``t0 + (k+1)*h``, and the full output pass at
           ``k + 1`` runs (discrete hits included), exactly as after :meth:`advance`;
           landing short of it, the output pass at the new time without discrete hits.

        Two partial steps ``r`` and ``h - r`` therefore reach ``t_{k+1}`` with the same
        discrete behaviour as one full step; the continuous states differ from the full
        step by the solver's local error (two shorter steps instead of one).

        Parameters
        ----------
        state : ModelState
            From :meth:`start` (or a copy of one); changed in place.
        dt : float
            Seconds, ``0 <= dt <= t_{k+1} - state.t`` (+ ``1e-9 h``).  ``0`` only
            computes the outputs again (the off-grid :meth:`refresh`).
        nonfinite : {"raise", "keep"}
            As in :meth:`advance`.

        Returns
        -------
        ModelState
            ``state`` itself.  After an exception its ``k``, ``t``, ``X`` and ``XD``
            are as before the call, its signals possibly not (keep a
            :meth:`ModelState.copy` to go back to).

        Raises
        ------
        DiagramError
            ``dt`` is negative, not finite or goes past the next grid point.
        SimwireError
            The model has co-simulation units: they communicate on the grid only.
        """
        if nonfinite not in ("raise", "keep"):
            raise ValueError(f"nonfinite must be 'raise' or 'keep', not {nonfinite!r}")
        if state.model is not self:
            raise DiagramError("this state belongs to another model")
        h, t0, k, t = float(self.h), self.t0, state.k, state.t
        dt = float(dt)
        if not (isfinite(dt) and dt >= 0):
            raise DiagramError(f"a partial step must be a finite time >= 0, not {dt!r} s")
        if self.cosim:
            names = ", ".join(e.name for e in self.cosim)
            raise SimwireError(f"no partial steps with co-simulation units ({names}): they "
                               f"communicate on the grid t0 + k*h only")
        t_next = t0 + (k + 1) * h
        tol = 1e-9 * h
        if t + dt > t_next + tol:
            raise DiagramError(f"a partial step of {dt:.17g} s from t = {t:.17g} s goes past the next "
                               f"grid point t = {t_next:.17g} s (h = {h:g} s)")
        on_grid = t == t0 + k * h  # grid states carry the master's own t (see _advance)
        with np.errstate(all="ignore"):  # as in run(): a NaN is reported by block, not warned
            self._partial(state, dt, on_grid, t_next - t <= dt + tol, nonfinite == "raise")
        return state

    def _partial(self, state, dt, on_grid, lands, check):
        """The pieces of :meth:`advance_partial` (its arguments checked)."""
        k, t, X, sig = state.k, state.t, state.X, state.signals
        if on_grid:
            self._output_pass(k, t, X, state.XD, sig)
        else:
            self._held_pass(t, X, sig)
        if dt <= 1e-9 * float(self.h) and not lands:
            return  # nothing to integrate: the outputs at t were all that was asked for
        XD = list(state.XD)  # the updates replace entries: commit them with the step
        if on_grid:
            self._updates(k, t, XD, sig)
        if self.nx:
            X = self._partial_step(t, dt, X, sig)
            t_end = self.t0 + (k + 1) * float(self.h) if lands else t + dt
            if check and not np.isfinite(X).all():
                raise self.nonfinite_error(sig, X, t_end)
        if lands:
            k, t = k + 1, self.t0 + (k + 1) * float(self.h)
            self._output_pass(k, t, X, XD, sig)
        else:
            t = t + dt
            self._held_pass(t, X, sig)
        state.k, state.t, state.X, state.XD = k, t, X, XD  # only a complete step counts

    def _held_pass(self, t, X, sig):
        """The output pass off the grid: static and continuous blocks only, every discrete
        (and constant) block's outputs held from the last grid point."""
        (self._solving_minor if self.loop_solvers else self._minor_items)(self._held_plan, t, X, sig)

    def _partial_step(self, t, dt, X, sig):
        """The continuous states after a solver step of length ``dt`` from ``(t, X)``; the
        expm solver has no stages: its partial steps are RK4's (as the C FMU's)."""
        return scheme_step(partial_scheme(self.solver), dt, self._derivatives, self._minor_pass)(t, X, sig)

    def refresh(self, state: ModelState) -> ModelState:
        """Compute the outputs at ``state.k`` and ``state.t`` again, in place.

        For after changing what they depend on: an external input held in a block's
        parameters, a tuned parameter, or ``state.X`` / ``state.XD`` set by hand.
        Discrete blocks off their sample hit keep their held outputs, as in the step.

        Returns
        -------
        ModelState
            ``state`` itself.
        """
        self._bring_units(state)  # the FMU instances at this state's point
        self._output_pass(state.k, state.t, state.X, state.XD, state.signals)
        return state

    def outputs(self, state: ModelState) -> dict:
        """``{name: (batch, width) array}`` of the recorded signals at ``state.t``, named
        as in :meth:`run`'s result."""
        return {name: state.signal(name) for name, _slot, _w, _u in self.recorded}

    def signal_slot(self, name: str) -> int:
        """The index in :attr:`ModelState.signals` of the signal ``name``.

        Parameters
        ----------
        name : str
            ``block.port``: an output port (the signal leaving it) or an input port (the
            signal arriving there, e.g. a recorder's ``rec.angle``; zeros when open).
            Blocks of a fused linear group keep no ports of their own.

        Raises
        ------
        KeyError
            No such block or port.
        """
        block, dot, port = str(name).rpartition(".")
        blk = self.blocks.get(block) if dot else None
        if blk is not None:
            out = blk.canonical_port(port, "out")
            if out is not None:
                return self.slots[(block, out)]
            inp = blk.canonical_port(port, "in")
            conn = self.drivers.get((block, inp)) if inp is not None else None
            if conn is not None:
                return self.slots[conn.src]
            if ("", f"{block}.{inp}") in self.slots:  # an optional input left open
                return self.slots[("", f"{block}.{inp}")]
        import difflib
        known = [f"{b}.{p}" for b, p in self.slots if b] + [n for n, _s, _w, _u in self.recorded]
        close = difflib.get_close_matches(str(name), known, n=3)
        raise KeyError(f"no signal '{name}'" + (f"; did you mean {', '.join(close)}?" if close else ""))

    def _start_units(self):
        self._units_epoch, self._units_at = self._units_epoch + 1, None  # older states: gone
        for e in self.cosim:  # each unit communicates every `period` master steps
            e.block.start(self.t0, float(self.h) * e.period, self.batch, e.p)

    def stop_units(self) -> None:
        """Stop every co-simulation unit (after :meth:`start`; :meth:`run` does it itself),
        freeing every saved FMU state of the stepped states (which can then no longer
        be advanced).  A unit failing to stop does not keep the others running."""
        self._units_epoch, self._units_at = self._units_epoch + 1, None
        for e in self.cosim:
            try:
                e.block.stop()
            except Exception:  # noqa: BLE001 - cleanup must reach every unit
                pass

    # ------------------------------------------------------------------ run
    def meta(self) -> dict:
        d = self.diagram
        return {"diagram": d.name, "file": d.file, "diagram_hash": d.hash, "solver": self.solver,
                "step": float(self.h), "start": self.t0, "stop": float(d.time.stop),
                "n_steps": self.n_steps, "batch": self.batch,
                "batch_parameters": sorted(self.graph.batch.values),
                "fused_linear_groups": [sorted(g) for g in self.fused],
                "step_form": "collapsed linear" if self.collapsed_block else "stages",
                "engine": self.engine, "engine_reason": self.engine_reason,
                "flush_subnormals": self.flush_subnormals and self.engine == "native",
                "overrides": {k: str(v) for k, v in d.overrides.items()},
                "members": self._batch_values(), "member_labels": list(self.graph.batch.labels),
                "versions": versions(), **self._loops_meta()}

    def record_times(self, every: int = 1) -> np.ndarray:
        """The times of the rows a run recording every ``every`` steps writes, read-only.

        ``t0 + k*h`` for ``k = 0, every, 2 every, ... <= n_steps``, computed as the engines
        compute ``t`` (the integer ``k`` times ``h``, plus ``t0``), so the values are the
        ones a step sees.  Made once per model and ``every`` and shared by its results
        (every run of a model has the same grid).
        """
        if self._record_times[0] != every:
            k = np.arange(self.n_steps // every + 1, dtype=np.int64) * every
            times = self.t0 + k * float(self.h)
            times.setflags(write=False)
            self._record_times = (every, times)
        return self._record_times[1]

    def state_columns(self) -> list:
        """``(name, width, getter)`` of every state, for results recorded with ``states=True``."""
        cols = [(f"{name}.x", sl.stop - sl.start, (lambda X, XD, sl=sl: X[:, sl]))
                for name, sl in self.state_owner]
        cols += [(f"{e.name}.xd", e.block.n_states, (lambda X, XD, i=e.xi: XD[i]))
                 for e in self.discrete if e.block.n_states]
        return cols

    def run(self, out_dir=None, quiet=True, record_every=1, progress_stream=None, states=False,
            nonfinite="raise", csv=None, extra_meta=None, failures="stop", statistics=None, threads=None,
            monitor=None):
        """Run the model from its initial state.

        Parameters
        ----------
        out_dir : str or Path, optional
            The result folder: created and locked against other runs, the files of an
            earlier run removed; ``results.csv`` streams there while running,
            ``results.npz`` and ``meta.json`` are written when the run ends (however it
            ends: a fault, Ctrl-C, SIGTERM or a full disk).
        quiet : bool
            No progress bar (one is shown on a terminal for runs longer than ~2 s).
        record_every : int
            Record every n-th step only.
        states : bool
            Also record every block's states as ``block.x`` (continuous) and
            ``block.xd`` (discrete).
        nonfinite : {"raise", "keep"}
            ``"keep"`` lets NaN and inf run on in the members that produce them (batch
            members are independent, so the others are unaffected) instead of stopping
            the whole batch: a PSO swarm with some unstable particles still gives the
            costs of the stable ones.  Either way numpy's floating-point warnings are
            silenced during the run: ``"raise"`` reports the first non-finite value with
            its block instead.
        csv : bool, optional
            Write ``results.csv``; default: when a row has at most
            :data:`simwire.results.CSV_AUTO_COLUMNS` signal columns (a large batch
            writes only ``results.npz``, with periodic checkpoints).
        extra_meta : dict, optional
            More entries for ``meta.json`` (the CLI's Monte Carlo seed and distributions).
        failures : {"stop", "alone"}
            ``"alone"``: a member whose value goes non-finite or whose block fails is
            stopped alone and the others run on (:mod:`simwire.failures`): its rows from
            the failure on read NaN, ``meta["failures"]`` lists each such member with
            block, port, time, reason and parameter values (``meta["members_failed"]``
            counts them), and the run completes; only when every member failed does it
            raise, with the first failure.  ``"stop"`` (default): the first failure
            stops the run (``nonfinite`` says whether a non-finite value is one).
        statistics : simwire.stats.StatisticsSpec, optional
            Record statistics across the members instead of traces
            (:mod:`simwire.stat_stream`): ``result.statistics`` holds mean, std, min,
            max and quantiles per recorded row and per-member summaries; the folder gets
            ``statistics.npz`` instead of ``results.csv``/``results.npz``.  Memory is
            proportional to the trace length, not to members x trace.
        threads : int, optional
            Most threads the native engine splits the members over (default: the
            machine's cores, up to 8); a Dask worker running one chunk per thread
            passes 1.
        monitor : callable, optional
            ``monitor(result)`` with the rows recorded so far (a
            :class:`~simwire.results.Result` of views into the run's buffers: copy what
            you keep) about every 0.2 s of wall time while the run goes, from the thread
            that runs the model (a live scope, a workbench).  A ``KeyboardInterrupt`` it
            raises stops the run as Ctrl-C does (status ``interrupted``, results kept).

        Returns
        -------
        simwire.results.Result

        Raises
        ------
        simwire.results.OutputPathError
            Before running: ``out_dir`` cannot be created or written, or another run
            is writing there (a :class:`DiagramError`: bad input).
        BlockRuntimeError
            A block raised or produced a non-finite value; ``error.result`` holds every
            step recorded before it (also on disk).
        SimulationInterrupted
            Ctrl-C (``meta["status"] == "interrupted"``) or SIGTERM (``"terminated"``,
            ``error.signal == "SIGTERM"``, ``meta["terminated_by"] == {"signal": "SIGTERM"}``);
            ``error.result`` as above.

        Notes
        -----
        An FMU that asks to end the simulation (:class:`~simwire.errors.SimulationTerminated`)
        ends the run normally: it stops at the communication point the FMU's step reached,
        that point's outputs recorded, and the results are returned (nothing is raised)
        with ``meta["status"] == "terminated"`` and ``meta["terminated_by"] == {"block",
        "instance", "time", "step_from"}`` (``reason``: the FMU's request in words).
        simwire.results.ResultWriteError
            Writing the results failed (a full disk): the run stopped, the CSV keeps
            every complete row; ``error.result`` as above.
        """
        from .errors import SimulationTerminated
        if nonfinite not in ("raise", "keep"):
            raise ValueError(f"nonfinite must be 'raise' or 'keep', not {nonfinite!r}")
        if failures not in ("stop", "alone"):
            raise ValueError(f"failures must be 'stop' or 'alone', not {failures!r}")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, (int, np.integer))
                                    or threads < 1):
            raise ValueError(f"threads must be a whole number >= 1, not {threads!r}")
        if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) \
                or record_every < 1:
            raise DiagramError(f"record_every must be a whole number of steps >= 1, not {record_every!r}")
        rows = self.n_steps // record_every + 1
        state_cols = self.state_columns() if states else []
        specs = [(n, w, u) for n, _slot, w, u in self.recorded] + [(n, w, None) for n, w, _g in state_cols]
        # before the stream exists: creating it replaces the results already in out_dir
        if statistics is None:
            self._check_record_size(rows, sum(w for _n, w, _u in specs))
        base = self.meta()
        values = base["members"]  # what meta() computed: the members' values, once
        meta = {**base, **(extra_meta or {})}
        stream, events, ledger = self._recording(specs, rows, out_dir, csv, meta, values, record_every,
                                                 statistics, failures)
        if monitor is not None:
            stream.monitor(monitor)
        progress = Progress(self.n_steps, enabled=not quiet, stream=progress_stream or sys.stderr,
                            label=self.diagram.name)
        started = _time.perf_counter()
        pos, status, failure = [0, self.t0], "failed", None
        self._build_time = 0.0  # generating, compiling (or finding cached) and loading the C
        with _SignalGuard() as guard, np.errstate(all="ignore"):
            try:
                status, failure = self._run_loop(stream, progress, record_every, state_cols,
                                                 nonfinite == "raise" or ledger is not None, pos, ledger,
                                                 threads, recorded=self.recorded + events.columns)
            finally:  # also for what _run_loop lets through (SystemExit): the folder is closed
                guard.disarm()
                self.stop_units()
                progress.close()
                wall = _time.perf_counter() - started
                meta.update(status=status, reason=str(failure) if failure else None,
                            wall_time_s=wall, build_time_s=self._build_time, loop_time_s=wall - self._build_time,
                            steps_done=pos[0], t_end=float(pos[1]))
                if isinstance(failure, SimulationTerminated):  # an FMU ended the run: a normal end
                    meta["terminated_by"] = failure.info()
                elif status == "terminated":
                    meta["terminated_by"] = {"signal": getattr(failure, "signal", "SIGTERM")}
                if ledger is not None:
                    meta.update(ledger.meta())
                events.finish(stream, meta)  # meta["events"]
                result = stream.close(meta, values)
                sink_error = self._finish_blocks(result, out_dir)
        if isinstance(failure, SimulationTerminated):
            failure = None
        failure = failure or stream.write_error or sink_error  # the last rows or the npz did not fit
        if failure is not None:
            failure.result = result
            raise failure
        return result

    def _recording(self, specs, rows, out_dir, csv, meta, values, every, statistics, failures):
        """``(stream, events, ledger)`` of a run: where its rows go (every row, or
        statistics across the members: :mod:`simwire.stat_stream`), the blocks' events
        (:mod:`simwire.events`, recorded in hidden columns of a traces run) and the
        members failing alone (:mod:`simwire.failures`, or None)."""
        from .events import EventLog
        events = EventLog(self)
        times = self.record_times(every)
        if statistics is not None:
            from .stat_stream import StatisticsStream
            stream = StatisticsStream(specs, self.batch, rows, out_dir, meta=meta, batch_values=values,
                                      times=times, spec=statistics)
        else:
            stream = events.stream(specs, self.batch, rows, out_dir, csv=csv, meta=meta, batch_values=values,
                                   times=times)
        ledger = None
        if failures == "alone":
            from .failures import FailureLedger
            ledger = FailureLedger(self.batch, stream, values, self.graph.batch.labels)
        return stream, events, ledger

    def _finish_blocks(self, result, out_dir):
        """:meth:`Block.finish` of every block; the error of a file that could not be
        written (a :class:`~simwire.results.ResultWriteError`), or None."""
        from .results import ResultWriteError, os_reason
        for name, blk in self.blocks.items():
            try:
                blk.finish(result, out_dir)
            except OSError as exc:
                return ResultWriteError(f"block '{name}' ({blk.type_name}) could not write its file: "
                                        f"{os_reason(exc)}")
        return None

    def _run_loop(self, stream, progress, record_every, state_cols, check, pos, ledger=None, threads=None,
                  recorded=None):
        """``(status, failure)`` of the loop over every step: the exception that stopped
        it, as the run's error, or None (``"terminated"`` with a
        :class:`~simwire.errors.SimulationTerminated`: an FMU ended the run, normally).
        ``ledger``: the :class:`~simwire.failures.FailureLedger` of members failing alone;
        ``recorded``: the signals a row holds (default :attr:`recorded`)."""
        recorded = self.recorded if recorded is None else recorded
        from .errors import SimulationTerminated
        try:
            if self.engine == "native":
                built = _time.perf_counter()
                loop = self._native_loop(state_cols, recorded)  # compiled before the units start
                self._build_time = _time.perf_counter() - built
                self._start_units()
                loop.loop(stream, progress, record_every, check, pos, ledger, threads)
            else:
                self._start_units()
                self._python_loop(stream, progress, record_every, state_cols, check, pos, ledger, recorded)
            for e in self.cosim:  # an FMU that asked in the last step: it ended the run too
                pending = getattr(e.block, "pending_termination", None)
                ended = pending() if callable(pending) else None
                if ended is not None:
                    return "terminated", ended
            return "completed", None
        except SimulationTerminated as ended:  # an FMU asked to end the run: a normal end
            return "terminated", ended
        except KeyboardInterrupt:
            return "interrupted", SimulationInterrupted(
                f"interrupted at t = {pos[1]:.10g} s; results up to then were kept")
        except _Terminated:
            failure = SimulationInterrupted(
                f"terminated by SIGTERM at t = {pos[1]:.10g} s; results up to then were kept")
            failure.signal = "SIGTERM"
            return "terminated", failure
        except SimwireError as exc:
            return "failed", exc
        except Exception as exc:  # noqa: BLE001 - every failure keeps the results
            failure = BlockRuntimeError(f"{type(exc).__name__}: {exc}", time=pos[1])
            failure.__cause__ = exc
            return "failed", failure

    def _check_record_size(self, rows, width):
        """Refuse, before running, a recording that would not fit in memory (the limit is
        ``$SIMWIRE_MAX_RECORD_GB``, default 4): a 30 s Monte Carlo of 200 members at
        h = 1e-4 would otherwise ask for ~10 GB and swap."""
        import os
        text = os.environ.get("SIMWIRE_MAX_RECORD_GB", "4")
        try:
            gb = float(text)
        except ValueError:
            gb = float("nan")
        if not (np.isfinite(gb) and gb > 0):  # nan, inf or <= 0 would let anything through or nothing
            raise DiagramError(f"SIMWIRE_MAX_RECORD_GB={text!r}: expected a positive number of GB")
        limit = gb * 2**30
        row_bytes = 8.0 * self.batch * max(width, 1)
        need = rows * row_bytes
        if need > limit:
            fit = int(limit // row_bytes) - 1  # rows that fit, less the one at t0
            hint = (f"record every {int(np.ceil(self.n_steps / fit))} steps (--every N; run(record_every=N))"
                    if fit > 0 else "record fewer members or signals")
            size = lambda b: f"{b / 2**30:.1f} GB" if b >= 2**30 else f"{b / 2**20:.1f} MB"  # noqa: E731
            raise DiagramError(f"recording {rows} rows x {self.batch} members x {width} columns needs "
                               f"{size(need)}, over the limit of {size(limit)} (SIMWIRE_MAX_RECORD_GB): "
                               f"{hint}, or record fewer signals")

    def _python_loop(self, stream, progress, record_every, state_cols, check, pos, ledger=None, recorded=None):
        """The master's loop in Python (every block kind); ``pos = [k, t]`` says where it
        stopped; members failing alone go into ``ledger`` (then ``check`` is ignored)."""
        rec, col = [], 0
        for _n, slot, width, _u in (self.recorded if recorded is None else recorded):
            rec.append((slot, slice(col, col + width)))
            col += width
        states = []
        for _name, width, get in state_cols:
            states.append((get, slice(col, col + width)))
            col += width
        fast_step = self._build_stepper()
        # finiteness by a plain sum: NaN and inf propagate through it (a finite overflow to
        # inf only triggers the exact check), and np.add.reduce runs on this thread, where a
        # dot product with ones woke OpenBLAS threads that spin on a busy machine
        add_reduce = np.add.reduce
        X = self.x0.copy()
        XD = [x.copy() for x in self.xd0]
        sig = list(self.signals0)
        h, t0, n, nx = float(self.h), self.t0, self.n_steps, self.nx
        output_pass, tick, row_of, stops = self._output_pass, self._tick, stream.row, self.stops
        alone = ledger is not None
        check = check and not alone
        look = check or alone  # a non-finite value is looked for (raised, or its member failed)
        k, t = 0, t0
        try:
            for k in range(n + 1):
                t = t0 + k * h
                output_pass(k, t, X, XD, sig)
                if k % record_every == 0:
                    i = stream.fill
                    row = row_of(i)
                    for slot, cols in rec:
                        row[:, cols] = sig[slot]
                    for get, cols in states:
                        row[:, cols] = get(X, XD)
                    if look and not isfinite(add_reduce(row.reshape(-1))) and not np.isfinite(row).all():
                        if check:
                            raise self.nonfinite_error(sig, X, t)
                        self._fail_alone(ledger, row, sig, X, t, i)
                    stream.commit()
                if stops:
                    self.check_stops(sig, t)
                if k == n:
                    break
                X = tick(k, t, X, XD, sig, fast_step)
                if nx:
                    # a sum is the cheapest test; confirm before blaming a block
                    if look and not isfinite(add_reduce(X.reshape(-1))) and not np.isfinite(X).all():
                        if check:
                            raise self.nonfinite_error(sig, X, t0 + (k + 1) * h)
                        self._fail_alone(ledger, X, sig, X, t0 + (k + 1) * h, -(-(k + 1) // record_every))
                if not k & 255:
                    progress.update(k)
        finally:
            pos[0], pos[1] = k, t

    def _fail_alone(self, ledger, values, sig, X, t, row):
        """Members of ``values`` holding a non-finite value fail alone (recorded in
        ``ledger``, rows from ``row`` on); when none is left the run fails with the first."""
        ledger.check_rows(self, values, sig, X, t, row)
        if ledger.all_failed:
            raise ledger.errors[0]

    def _batch_values(self) -> dict:
        """``{"block.param": [one value per member]}``: what each member ran with, as the
        block converted it (numbers, or lists for vector parameters)."""
        return {key: self._member_values(key, raw) for key, raw in self.graph.batch.values.items()}

    def _member_values(self, key, raw) -> list:
        block, _, param = key.partition(".")
        p = getattr(self.graph.blocks.get(block), "p", None)
        if p is not None and param in getattr(p, "batched", ()):
            value = np.asarray(getattr(p, param), dtype=float)
            if value.ndim == 2 and value.shape[1] == 1:  # scalar members are stored (batch, 1)
                value = value[:, 0]
            return value.tolist()
        return [_plain(v) for v in raw]  # e.g. an FMU's start values, kept by the FMU block


def _plain(value):
    """A raw batch value as JSON can hold it: a number, a list of numbers, else its text."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return str(value)
    return arr.tolist()
