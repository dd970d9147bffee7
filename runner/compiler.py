"""Compile a flat diagram into a runnable :class:`~simwire.master.Model`.

Compilation instantiates the blocks, resolves every wire, checks that each input is
driven exactly once, infers and checks port widths and units, orders the blocks along
the direct-feedthrough graph (networkx) and reports algebraic loops with their cycle of
``block.port`` names (or, with ``options: {algebraic_loops: solve}``, tears them for the
master to solve: :mod:`simwire.loops`), checks sample times against the step, and applies
a batch (sweep, Monte Carlo) to the parameters.  All problems are collected and raised together.
"""

from __future__ import annotations

import difflib
import math
import warnings as _warnings
from dataclasses import dataclass, field
from fractions import Fraction

import networkx as nx
import numpy as np

from .block import Block, Params, registry
from .diagram import Diagram
from .errors import DiagramError, Location, Problem, SimwireWarning
from .extras import MissingExtraError
from .units import connection_problem


@dataclass
class Batch:
    """A population of parameter sets run as one vectorized simulation.

    ``values`` maps ``"block.param"`` to a sequence of ``size`` raw values.
    """

    size: int = 1
    values: dict = field(default_factory=dict)
    labels: list = field(default_factory=list)


# ----------------------------------------------------------------------------- batch size
#: bytes a :class:`Batch` holds per member before any simulation (its label and the list
#: slots of its values; measured on ``parse_sweeps``: ~104): a lower bound
BATCH_MEMBER_BYTES = 100
#: copies of the state vector a solver step holds at once (the state, its stages, the
#: stage argument)
SOLVER_STATE_COPIES = {"euler": 2, "heun": 3, "rk4": 6, "expm": 2}
#: bytes one instance of a co-simulation unit (an FMU) takes at least: a batch runs one
#: instance per member, each with its own model data and fmpy wrapper
COSIM_INSTANCE_BYTES = 64 * 2**10


def batch_memory_limit() -> int:
    """Bytes a batch may take: ``$SIMWIRE_MAX_BATCH_GB``, default half the physical memory.

    Raises
    ------
    DiagramError
        When the variable is set to something other than a positive number.
    """
    import os
    text = os.environ.get("SIMWIRE_MAX_BATCH_GB")
    if text is None:
        return _physical_memory() // 2
    try:
        gb = float(text)
    except ValueError:
        gb = math.nan
    if not (math.isfinite(gb) and gb > 0):
        raise DiagramError(f"SIMWIRE_MAX_BATCH_GB={text!r}: expected a positive number of GB")
    return int(gb * 2**30)


def _physical_memory() -> int:
    import os
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):  # no sysconf (Windows): assume 8 GB
        return 8 * 2**30


def check_batch_size(members: int, member_bytes: float, what: str, counted: str = "") -> None:
    """Refuse a batch whose members would not fit in memory, before any is made.

    Parameters
    ----------
    members : int
        Number of members (any size: counted exactly, never allocated).
    member_bytes : float
        Bytes each member takes (a lower bound).
    what : str
        Names the batch in the message (``--sweep 'pid.kp=linspace(1, 2, 1000000000)'``).
    counted : str, optional
        What ``member_bytes`` covers, for the message (default: the batch's own values
        and labels, before the diagram's signals and states are known).

    Raises
    ------
    DiagramError
        Saying how much is needed, the limit, and how many members fit.
    """
    limit = batch_memory_limit()
    per = max(1, math.ceil(member_bytes))
    if members * per <= limit:  # exact integers: no overflow for any count
        return
    fit = limit // per
    counted = counted or "for its values and labels alone"
    raise DiagramError(f"{what}: {_count_text(members)} batch members need about "
                       f"{_bytes_text(members * per)} ({per} bytes each {counted}), over the limit of "
                       f"{_bytes_text(limit)} (SIMWIRE_MAX_BATCH_GB, default half the physical "
                       f"memory); at most {fit:,} members fit")


def _count_text(n: int) -> str:
    return f"{n:,}" if n < 10**15 else f"about 10^{len(str(n)) - 1}"


def _bytes_text(n: int) -> str:
    if n >= 2**70:
        return f"2^{n.bit_length() - 1} bytes"
    return f"{n / 2**30:.1f} GB" if n >= 2**30 else f"{n / 2**20:.1f} MB"


class _ReadLog(Params):
    """Parameters that note which of them a check reads (see :meth:`_Compiler.validate_members`)."""

    def __init__(self, **values):
        super().__init__(**values)
        object.__getattribute__(self, "__dict__")["_read_log"] = set()

    def __getattribute__(self, name):
        # vars(p) / p.__dict__ show every value at once: count that as reading them all
        d = object.__getattribute__(self, "__dict__")
        d["_read_log"].add("*" if name == "__dict__" else name)
        return d[name] if name in d else object.__getattribute__(self, name)


def _member_columns(blk) -> dict:
    """Every member's value of each batched parameter, shaped as
    :func:`simwire.fusion.member_values` gives it, converted for the whole batch at once."""
    kinds = {prm.name: prm.kind for prm in blk.params}
    columns = {}
    for name in blk.p.batched:
        arr = np.asarray(getattr(blk.p, name))
        if kinds[name] == "scalar":
            columns[name] = arr.reshape(arr.shape[0], -1)[:, 0].tolist()
        elif kinds[name] == "array" and arr.shape[1:] == (1,):
            columns[name] = [np.asarray(v) for v in arr[:, 0]]
        else:
            columns[name] = list(arr)
    return columns


def _check_member(blk, b, columns, log=True):
    """``(reads, error)`` of ``blk.validate`` on member ``b``: the parameter names it read
    (None unless ``log``) and the DiagramError it raised (None when the member is valid)."""
    values = vars(blk.p).copy()
    del values["batched"]
    for name, column in columns.items():
        values[name] = column[b]
    p = _ReadLog(**values) if log else Params(**values)
    try:
        blk.validate(p)
        error = None
    except DiagramError as exc:
        error = exc
    reads = object.__getattribute__(p, "__dict__")["_read_log"] if log else None  # vars(p) would log a read
    return reads, error


def first_bad_member(blk, size):
    """The first batch member that ``blk``'s checks reject.

    The same verdict as ``blk.validate`` on each member in turn, with one call per group
    of members that agree on the batched values member 0's check read (grouped with numpy
    over the batch axis).  A group's first member stands for the group when its own check
    read nothing more; otherwise (a check whose reads depend on the values) the members
    from there on are checked one by one, as they are when most members differ anyway.

    Parameters
    ----------
    blk : Block
        A block with batched parameters (``blk.p.batched``).
    size : int
        The batch size.

    Returns
    -------
    (int, DiagramError) or None
        The first rejected member and the block's error for it; None if all pass.
    """
    columns = _member_columns(blk)
    reads, error = _check_member(blk, 0, columns)
    if error is not None:
        return 0, error
    batched = set(blk.p.batched)
    read = sorted(_batched_reads(reads, batched))
    if not read:  # the check never looked at what varies: every member passes as member 0
        return None
    _, firsts = np.unique(_member_keys(blk, read), axis=0, return_index=True)
    if 2 * len(firsts) > size:  # mostly distinct: checking each member is cheaper than logging reads
        return _first_bad_from(blk, 0, size, None, columns)
    for b in sorted(firsts.tolist()):  # member order: the first failing group holds the first bad
        if b == 0:
            continue
        member_reads, error = _check_member(blk, b, columns)
        if _batched_reads(member_reads, batched) - set(read):
            return _first_bad_from(blk, b, size, error, columns)
        if error is not None:
            return b, error
    return None


def _batched_reads(reads, batched) -> set:
    return set(batched) if "*" in reads else batched & reads


def _first_bad_from(blk, b, size, error, columns):
    """Members ``b, b+1, ...`` checked one by one (every member before ``b`` passed)."""
    if error is not None:
        return b, error
    for m in range(b + 1, size):
        _reads, err = _check_member(blk, m, columns, log=False)
        if err is not None:
            return m, err
    return None


def _member_keys(blk, read) -> np.ndarray:
    """One row per member: its values of the batched parameters in ``read``."""
    cols = [np.asarray(getattr(blk.p, n), dtype=float) for n in read]
    return np.concatenate([c.reshape(c.shape[0], -1) for c in cols], axis=1)


@dataclass
class Connection:
    src: tuple
    dst: tuple
    where: Location


@dataclass
class CompiledGraph:
    """What the master needs: blocks in evaluation order and where every input comes from."""

    blocks: dict
    order: list
    drivers: dict
    widths: dict
    periods: dict
    h: object
    n_steps: int
    batch: Batch
    #: ``{(recorder, input): unit or None}``, see :meth:`_Compiler.recorded_units`
    recorded_units: dict = field(default_factory=dict)
    #: the algebraic loops solved at run time (:class:`simwire.loops.AlgebraicLoop`),
    #: their blocks side by side in ``order``; empty unless ``options.algebraic_loops: solve``
    loops: list = field(default_factory=list)


class _Compiler:
    def __init__(self, diagram: Diagram):
        self.d = diagram
        self.problems: list[Problem] = []
        self.blocks: dict[str, Block] = {}
        #: the torn algebraic loops (:class:`simwire.loops.AlgebraicLoop`), with
        #: ``options.algebraic_loops: solve``
        self.loops: list = []

    def add(self, message, where=None, block=None, port=None, line=None):
        where = where or Location(self.d.file)
        self.problems.append(Problem(message, Location(where.file, line or where.line, block, port)))

    def check(self):
        if self.problems:
            raise DiagramError(self.problems)

    # ------------------------------------------------------------------ blocks
    def instantiate(self):
        known = registry()
        for name, spec in self.d.blocks.items():
            cls = known.get(spec.type)
            if cls is None:
                close = difflib.get_close_matches(spec.type, list(known), n=3)
                hint = f"; did you mean {', '.join(close)}?" if close else "; see 'simwire blocks'"
                self.add(f"unknown block type '{spec.type}'{hint}", spec.where, name)
                continue
            try:
                self.blocks[name] = cls(name, spec.values, ctx=spec.ctx, where=spec.where, lines=spec.lines)
            except DiagramError as exc:
                self.problems.extend(self._from_overrides(spec, exc.problems))
            except Exception as exc:  # noqa: BLE001 - a block bug must not become a traceback
                self.internal(name, spec.type, spec.where, "checking its parameters", exc)

    def internal(self, name, type_name, where, stage, exc):
        """A block type crashed on this input: report it, located, as a bug of that type.

        A missing optional dependency is no bug: its one line (which extra to install)
        is raised at once, not repeated for every block that needs it."""
        if isinstance(exc, MissingExtraError):
            raise exc
        self.add(f"{type_name} failed while {stage} ({type(exc).__name__}: {exc}); this is an "
                 f"internal error in the block type, which should have said what is wrong with "
                 f"its parameters or inputs -- please report it", where, name)

    @staticmethod
    def _from_overrides(spec, problems):
        """Say so when a parameter problem comes from a ``--set`` override, not the file."""
        overridden = getattr(spec, "overridden", None) or {}
        out = []
        for problem in problems:
            for prm, key in overridden.items():
                if (problem.message.startswith(f"unknown parameter '{prm}'")
                        or problem.message.startswith(f"parameter '{prm}':")):
                    problem = Problem(f"--set {key}: {problem.message}", problem.where)
                    break
            out.append(problem)
        return out

    # ------------------------------------------------------------------ wiring
    def resolve_port(self, end, direction, where, via=None):
        """``(block, port)`` with the port's own name, or None after adding a problem.

        ``via`` locates the sub-diagram line exposing this endpoint, if it was reached
        through one: a bad inner port is reported there.
        """
        block, port = end
        blk = self.blocks.get(block)
        if blk is None:
            if block not in self.d.blocks:
                close = difflib.get_close_matches(block, list(self.d.blocks), n=3)
                hint = f"; did you mean {', '.join(close)}?" if close else ""
                self.add(f"unknown block '{block}' in connection{hint}", via or where, block)
            return None
        used = ""
        if via is not None and (via.file, via.line) != (where.file, where.line):
            used = f" (exposed by the sub-diagram, used at {where.file}:{where.line})"
            where = via
        names = blk.input_names() if direction == "in" else blk.output_names()
        if port is None:
            if len(names) == 1:
                return block, names[0]
            self.add(f"'{block}' has {len(names)} {direction}puts ({', '.join(names) or 'none'}); "
                     f"name one as {block}.PORT{used}", where, block)
            return None
        canonical = blk.canonical_port(port, direction)
        if canonical is None:
            kind = "input" if direction == "in" else "output"
            close = difflib.get_close_matches(port, names, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            self.add(f"unknown {kind} port '{port}' of {blk.type_name}{hint} "
                     f"({kind}s: {', '.join(names) or 'none'}){used}", where, block, port)
            if direction == "in" and len(close) == 1:
                # the one input meant: its "not connected" would repeat this problem
                self.meant.add((block, close[0]))  # set by wire(), the only caller
            return None
        return block, canonical

    def _quiet_inputs(self, ends) -> set:
        """``(block, port)`` endpoints resolved to their port names, dropping the unknown
        ones silently (they are reported where they were written)."""
        found = set()
        for block, port in ends:
            blk = self.blocks.get(block)
            if blk is None:
                continue
            names = blk.input_names()
            name = blk.canonical_port(port, "in") if port else (names[0] if len(names) == 1 else None)
            if name is not None:
                found.add((block, name))
        return found

    def wire(self):
        drivers = {}
        variadic: dict[str, list] = {}
        #: inputs wired from a source reported as bad (a block that could not be created,
        #: an unknown port, a broken sub-diagram output): driven in intent, not "unconnected"
        unknown_driver = self._quiet_inputs(getattr(self.d, "dangling", ()))
        self.meant = unknown_driver  # resolve_port adds the inputs a misspelt port meant
        for w in self.d.wires:
            src = self.resolve_port(w.src, "out", w.where, getattr(w, "src_via", None)) if w.src else None
            dst = self.resolve_port(w.dst, "in", w.where, getattr(w, "dst_via", None))
            if dst and not src:
                unknown_driver.add(dst)
                if self.blocks[dst[0]].variadic_inputs:
                    variadic.setdefault(dst[0], []).append(dst[1])
            if not (src and dst):
                continue
            if dst in drivers:
                first = drivers[dst]
                self.add(f"input '{dst[1]}' is driven twice: by {first.src[0]}.{first.src[1]} "
                         f"(line {first.where.line}) and by {src[0]}.{src[1]} (line {w.where.line})",
                         w.where, dst[0], dst[1])
                continue
            drivers[dst] = Connection(src, dst, w.where)
            if self.blocks[dst[0]].variadic_inputs:
                variadic.setdefault(dst[0], []).append(dst[1])
        for name, blk in self.blocks.items():
            if blk.variadic_inputs:
                blk.set_inputs(variadic.get(name, []))
        unsure = getattr(self.d, "unsure", set())
        for name, blk in self.blocks.items():
            if _is_unsure(name, unsure):
                continue
            for port in blk.input_names():
                declared = blk.port(port, "in")
                if ((name, port) not in drivers and (name, port) not in unknown_driver
                        and not (declared and declared.optional)):
                    self.add(f"input '{port}' is not connected", blk.where, name, port)
        self.drivers = drivers

    # ------------------------------------------------------------------ widths
    def in_widths(self, name, known, final=True):
        """Input widths of a block; an open optional input reads zeros of width 1.

        While widths are still propagating (``final=False``) an open input says nothing
        (None), so that a width-1 zero cannot fix a vector block's width too early.
        """
        blk = self.blocks[name]
        widths = {}
        for port in blk.input_names():
            conn = self.drivers.get((name, port))
            widths[port] = known.get(conn.src) if conn else (1 if final else None)
        return widths

    def _configure(self, name, widths):
        """``configure`` of one block; a DiagramError it raises becomes a problem."""
        blk = self.blocks[name]
        try:
            return blk.configure(widths)
        except DiagramError as exc:
            for problem in exc.problems:
                if problem not in self.problems:
                    self.problems.append(problem)
        except Exception as exc:  # noqa: BLE001
            if not any(p.where.block == name and "internal error" in p.message for p in self.problems):
                self.internal(name, blk.type_name, blk.where, "working out its port widths", exc)
        return {}

    def infer_widths(self):
        known: dict[tuple, int] = {}
        pending = list(self.blocks)
        while pending:
            progress = False
            for name in pending:
                out = self._configure(name, self.in_widths(name, known, final=False))
                for port, width in out.items():
                    if width is not None and (name, port) not in known:
                        known[(name, port)] = int(width)
                        progress = True
            pending = [n for n in pending
                       if any((n, o) not in known for o in self.blocks[n].output_names())]
            if pending and not progress:
                # a loop where nothing fixes a width: let the first block assume its default
                name = pending[0]
                blk = self.blocks[name]
                port = next(o for o in blk.output_names() if (name, o) not in known)
                known[(name, port)] = blk.default_width(port)
        for name, blk in self.blocks.items():
            in_w = self.in_widths(name, known)
            blk.in_widths = in_w
            configured = self._configure(name, dict(in_w))
            blk.out_widths = {o: known[(name, o)] for o in blk.output_names()}
            for port, width in configured.items():
                if width is not None and width != blk.out_widths[port]:
                    self.add(f"width mismatch: output '{port}' is {width} wide for its inputs, "
                             f"but the loop it is in needs {blk.out_widths[port]}", blk.where, name, port)
            try:
                messages = blk.check_widths(in_w)
            except DiagramError as exc:
                self.problems.extend(exc.problems)
                messages = []
            except Exception as exc:  # noqa: BLE001
                self.internal(name, blk.type_name, blk.where, "checking its input widths", exc)
                messages = []
            for port, message in messages:
                conn = self.drivers.get((name, port)) if port else None
                where = conn.where if conn else blk.where
                self.add(message, where, name, port)
            for port, width in blk.out_widths.items():
                if width < 1:
                    self.add(f"output '{port}' has width {width}", blk.where, name, port)
        self.widths = known

    def check_units(self):
        """Connected ports whose units are both declared must agree by dimension and scale
        (:func:`simwire.units.connection_problem`; ``Block.port`` gives an instance's units)."""
        for (dst_block, dst_port), conn in self.drivers.items():
            u_out = self._declared_unit(conn.src, "out")
            u_in = self._declared_unit((dst_block, dst_port), "in")
            if u_out and u_in:
                problem = connection_problem(f"{conn.src[0]}.{conn.src[1]}", u_out,
                                             f"{dst_block}.{dst_port}", u_in)
                if problem:
                    self.add(problem, conn.where, dst_block, dst_port)

    def recorded_units(self) -> dict:
        """The unit of every recorded signal: ``{(recorder, input): unit or None}``.

        A recorded signal is in the unit of the output port driving it.  When that port
        declares none (``pid.out``), it is in the unit the signal's other consumers expect
        (``motor.voltage [V]``), if they all agree; an input of a sum (``err.in1``) expects
        the unit of the sum's other inputs, since only like quantities add -- so a step
        reference compared with ``motor.angle [rad]`` is recorded in rad.  Disagreeing
        consumers leave the unit unknown (None) rather than guess.
        """
        consumers = {}
        for dst, conn in self.drivers.items():
            consumers.setdefault(conn.src, []).append(dst)
        return {dst: self._signal_unit(conn.src, consumers)
                for dst, conn in self.drivers.items()
                if self.blocks[dst[0]].records}

    def _declared_unit(self, end, direction):
        port = self.blocks[end[0]].port(end[1], direction)
        return port.unit if port else None

    def _signal_unit(self, src, consumers):
        """Unit of output ``src``: declared, else the one its consumers agree on."""
        declared = self._declared_unit(src, "out")
        if declared:
            return declared
        found = set()
        for dst in consumers.get(src, ()):
            unit = self._declared_unit(dst, "in")
            if unit:
                found.add(unit)
            elif self.blocks[dst[0]].type_name in _SAME_UNIT_INPUTS:
                found |= self._sibling_units(dst)
        return found.pop() if len(found) == 1 else None

    def _sibling_units(self, dst):
        """Declared units of the outputs driving the other inputs of block ``dst[0]``."""
        units = set()
        for port in self.blocks[dst[0]].input_names():
            conn = self.drivers.get((dst[0], port))
            if port != dst[1] and conn is not None:
                unit = self._declared_unit(conn.src, "out")
                if unit:
                    units.add(unit)
        return units

    # ------------------------------------------------------------------ ordering
    def order(self):
        """The blocks in evaluation order along the direct-feedthrough graph; [] after
        reporting its loops (or, with ``options.algebraic_loops: solve``, the loops torn
        into :attr:`loops`, each loop's blocks side by side in the order)."""
        ports = nx.DiGraph()
        blocks = nx.DiGraph()
        index = {name: i for i, name in enumerate(self.blocks)}
        blocks.add_nodes_from(self.blocks)
        # nodes are (block, port, "in"/"out"): an input and an output may share a name
        wire_of = {}
        for (dst, port), conn in self.drivers.items():
            edge = ((conn.src[0], conn.src[1], "out"), (dst, port, "in"))
            ports.add_edge(*edge)
            wire_of[edge] = conn
        feeds = {}
        for name, blk in self.blocks.items():
            try:
                feeds[name] = blk.feeds()
            except DiagramError as exc:
                self.problems.extend(exc.problems)
                feeds[name] = {o: set(blk.input_names()) for o in blk.output_names()}
            except Exception as exc:  # noqa: BLE001
                self.internal(name, blk.type_name, blk.where, "telling its direct feedthrough", exc)
                feeds[name] = {o: set(blk.input_names()) for o in blk.output_names()}
        for name, outs in feeds.items():
            for out, ins in outs.items():
                for inp in ins:
                    ports.add_edge((name, inp, "in"), (name, out, "out"))
        loops = [c for c in nx.strongly_connected_components(ports) if len(c) > 1]
        loops.sort(key=lambda c: sorted(map(str, c)))
        if loops and self.d.options.get("algebraic_loops", "error") != "solve":
            for component in loops:
                self.report_loop(ports.subgraph(component), wire_of, index)
            return []
        torn = self.tear_loops(ports, loops, wire_of, index) if loops else set()
        for (dst, port), conn in self.drivers.items():
            # a torn wire reads the loop's unknown: it orders nothing
            if (dst, port) not in torn and any(port in ins for ins in feeds[dst].values()):
                blocks.add_edge(conn.src[0], dst)
        if not nx.is_directed_acyclic_graph(blocks):
            cycle = nx.find_cycle(blocks)
            self.add("blocks depend on each other within one instant in a way that needs splitting "
                     f"a block's outputs: {' -> '.join(e[0] for e in cycle)}")
            return []
        order = list(nx.lexicographical_topological_sort(blocks, key=lambda n: index[n]))
        return self.loops_together(order, blocks, index) if self.loops else order

    def tear_loops(self, ports, components, wire_of, index) -> set:
        """Tear every loop (:func:`simwire.loops.tear`) into :attr:`loops`; returns the
        inputs that read an unknown.  Loops sharing a block are solved as one."""
        from .loops import AlgebraicLoop, tear
        owned = [{n[0] for n in component} for component in components]
        owners = nx.Graph()  # components linked when they share a block
        for i in range(len(components)):
            owners.add_node(i)
            owners.add_edges_from((i, j) for j in range(i) if owned[i] & owned[j])
        torn = set()
        for group in sorted(nx.connected_components(owners), key=min):
            members = sorted(group)
            cut = []
            for i in members:
                cut += tear(ports.subgraph(components[i]), wire_of, index)
            tears = {}
            for src, dst in cut:
                tears.setdefault((src[0], src[1]), []).append((dst[0], dst[1]))
                torn.add((dst[0], dst[1]))
            nodes, _name, _edges = self._loop_cycle(ports.subgraph(components[members[0]]), wire_of, index)
            names = set().union(*(owned[i] for i in members))
            self.loops.append(AlgebraicLoop(nodes, sorted(names, key=index.get), sorted(tears.items())))
        return torn

    def loops_together(self, order, blocks, index) -> list:
        """``order`` rearranged so that each loop's blocks follow each other (the master
        solves them as one item of the output pass); [] after a problem when that cannot be."""
        member = {name: i for i, loop in enumerate(self.loops) for name in loop.blocks}
        condensed = nx.DiGraph()
        node = lambda n: ("loop", member[n]) if n in member else ("block", n)  # noqa: E731
        condensed.add_nodes_from(node(n) for n in order)
        for a, b in blocks.edges:
            if node(a) != node(b):
                condensed.add_edge(node(a), node(b))
        if not nx.is_directed_acyclic_graph(condensed):
            cycle = nx.find_cycle(condensed)
            text = " -> ".join(self.loops[e[0][1]].text if e[0][0] == "loop" else e[0][1] for e in cycle)
            self.add("an algebraic loop and other blocks depend on each other within one instant "
                     f"in a way that needs splitting a block's outputs: {text}")
            return []
        first = {}
        for name in order:
            first.setdefault(node(name), index[name])
        out = []
        for kind, key in nx.lexicographical_topological_sort(condensed, key=lambda n: first[n]):
            if kind == "loop":
                mine = [n for n in order if member.get(n) == key]  # a topological order of them
                self.loops[key].blocks = mine
                out += mine
            else:
                out.append(key)
        return out

    def _loop_cycle(self, graph, wire_of, index):
        """``(nodes, block, edges)``: one cycle of ``graph`` as ``block.port`` names, starting
        at an output of the block written first in the diagram, that block, and the cycle's
        edges."""
        cycle = [tuple(edge[:2]) for edge in nx.find_cycle(graph)]
        starts = [i for i, edge in enumerate(cycle) if edge in wire_of]
        start = min(starts or range(len(cycle)),
                    key=lambda i: (index.get(cycle[i][0][0], len(index)), str(cycle[i][0])))
        cycle = cycle[start:] + cycle[:start]
        return [f"{edge[0][0]}.{edge[0][1]}" for edge in cycle], cycle[0][0][0], cycle

    def report_loop(self, graph, wire_of, index):
        """One problem for an algebraic loop, as a readable cycle of block.port names.

        The cycle starts at an output of the block written first in the diagram and
        follows the signal: ``sum.out -> gain.in -> gain.out -> sum.in2``; the last
        input feeds the first output directly (feedthrough), which closes the loop.
        """
        nodes, name, cycle = self._loop_cycle(graph, wire_of, index)
        first, last = nodes[0], nodes[-1]
        wires = [wire_of[e] for e in cycle if e in wire_of]
        lines = []
        for conn in wires:
            w = conn.where
            text = (f"{w.line}" if w.file == self.d.file else f"{w.file}:{w.line}") if w.line else None
            if text and text not in lines:
                lines.append(text)
        at = f" (connections on line{'s' if len(lines) > 1 else ''} {', '.join(lines)})" if lines else ""
        self.add(f"algebraic loop: {' -> '.join(nodes)}, and {last} feeds {first} at the same instant"
                 f"{at}; break it with a block without direct feedthrough "
                 f"(linear.unit_delay, linear.memory, or an integrator), or solve it iteratively "
                 f"at every output pass with options: {{algebraic_loops: solve}}",
                 self.blocks[name].where if name in self.blocks else None, name)

    # ------------------------------------------------------------------ time
    def timing(self):
        """``(h, n_steps, periods)``; problems for the horizon and for sample times that
        are not integer multiples of the step, each proposing steps that fit."""
        time = self.d.time
        if time.step is None or time.stop is None:
            return None, 0, {}
        h = time.step
        periods, timed = self.sample_times()
        n_steps = self.horizon_steps(time, timed)
        if n_steps is None:
            return None, 0, {}
        span = time.stop - time.start
        # the proposed step divides the horizon too, so that following the advice is enough
        self._horizon_in_proposal = isinstance(span, Fraction) and span > 0
        self._proposal = self.common_step(timed + ([span] if self._horizon_in_proposal else []), h)
        for name, value in periods.items():
            if isinstance(value, list):
                blk = self.blocks[name]
                (ts, _, _), (offset, _, _) = value
                periods[name] = (self.multiple(ts, h, blk, "sample_time") if ts else 1,
                                 self.multiple(offset, h, blk, "offset", allow_zero=True) if offset else 0)
        return h, n_steps, periods

    def sample_times(self):
        """Per block its raw sample time and offset (discrete) or ``(step_multiple, 0)``
        (co-simulation), and the list of every nonzero sample time and offset."""
        periods, timed = {}, []
        for name, blk in self.blocks.items():
            if blk.kind == "discrete":
                ts = getattr(blk.p, "sample_time", None)
                offset = getattr(blk.p, "offset", 0) or 0
                timed += [v for v in (ts, offset) if v]
                periods[name] = [(ts, "sample_time", False), (offset, "offset", True)]
            elif blk.kind == "cosim":
                periods[name] = (int(blk.p.step_multiple), 0)
        return periods, timed

    def horizon_steps(self, time, timed):
        """The number of steps from time.start to time.stop; None when there is no sense
        in checking sample times against the step (a step count no run can take).

        The horizon must be an integer multiple of the step, or the run would silently
        end before time.stop: to 1e-9 of a step (YAML floats such as 0.30000000000000004
        pass), the ratio computed exactly from the rationals the expressions give, plus
        the rounding of a float expression (``2*pi``) where there is one.
        """
        h, span = time.step, time.stop - time.start
        if h <= 0 or span < 0:  # reported by the loader
            return None
        ratio = Fraction(span) / Fraction(h)
        if ratio > MAX_STEPS:
            self.add(f"time.step = {_fmt_time(h)} s gives {_fmt_count(ratio)} steps from time.start "
                     f"to time.stop ({_fmt_time(span)} s), more than the {MAX_STEPS:.0e} a run can "
                     f"take; use a larger time.step", line=self._time_line(time, "step"))
            return None
        m = round(ratio)
        exact = all(isinstance(v, Fraction) for v in (time.start, time.stop, h))
        if abs(ratio - m) <= 1e-9 + (0 if exact else 1e-14 * ratio):
            return int(m)
        self.add(self._horizon_message(time, ratio, timed), line=self._time_line(time))
        return math.floor(ratio)  # reported; the sample times are still worth checking

    @staticmethod
    def _time_line(time, prefer=None):
        """The line of ``time.<prefer>``, else of a time key written in the file (not set
        with --set): the step's, then the stop's; else the ``time:`` line."""
        lines = getattr(time, "lines", {}) or {}
        written = [k for k in (prefer, "step", "stop") if k and k not in getattr(time, "set_keys", ())]
        return next((lines[k] for k in written if lines.get(k)), lines.get("step"))

    def _horizon_message(self, time, ratio, timed):
        """Why the horizon does not fit the step, with the nearest stops and steps that do."""
        h, span = time.step, time.stop - time.start
        set_by = [k for k in ("start", "stop", "step") if k in getattr(time, "set_keys", ())]
        source = f"; {' and '.join('time.' + k for k in set_by)} from --set" if set_by else ""
        below = math.floor(ratio)
        stops = [time.start + n * h for n in (below, below + 1) if n >= 1]
        grid = [span] + [v for v in timed if v > 0]
        exact = all(isinstance(v, Fraction) for v in grid + [h])
        # a step dividing the sample times too, so that following the advice is enough
        steps = _nearest_divisors(_rational_gcd(grid) if exact else span, h)
        what = ("the horizon and every sample time and offset in the diagram" if exact and timed
                else "the horizon")
        advice = (f"use time.stop = {' or '.join(_fmt_value(t) for t in stops)}, or time.step = "
                  f"{' or '.join(_fmt_value(s) for s in steps)}, which "
                  f"divide{'s' if len(steps) == 1 else ''} {what}")
        if below == 0:
            return (f"time.step = {_fmt_time(h)} s is longer than the horizon time.stop - time.start = "
                    f"{_fmt_time(span)} s (ratio {float(ratio):.6g}{source}), so the run would be the "
                    f"one sample t = {_fmt_time(time.start)} s; {advice}")
        return (f"time.stop - time.start = {_fmt_time(span)} s is not an integer multiple of the step "
                f"h = {_fmt_time(h)} s (ratio {float(ratio):.6g}{source}), so the run would end at "
                f"t = {_fmt_time(time.start + below * h)} s; {advice}")

    @staticmethod
    def common_step(values, h):
        """The largest step not above ``h`` dividing every exact value, or None."""
        if not values or not all(isinstance(v, Fraction) for v in values) or not isinstance(h, Fraction):
            return None
        g = _rational_gcd(values)
        if g <= 0:
            return None
        return g / max(1, math.ceil(g / h))

    def multiple(self, value, h, blk, what, allow_zero=False):
        """``value / h`` as an exact integer, or a problem proposing a step that divides it."""
        if isinstance(value, Fraction) and isinstance(h, Fraction):
            ratio = value / h
            exact = ratio.denominator == 1
            m = ratio.numerator if exact else None
            n = max(1, math.ceil(ratio))
        else:
            try:
                ratio = float(value) / float(h)
            except (OverflowError, ZeroDivisionError):
                ratio = math.inf
            m = round(ratio) if math.isfinite(ratio) else None
            exact = m is not None and abs(ratio - m) <= 1e-9 * max(1, abs(ratio))
            n = max(1, math.ceil(ratio)) if math.isfinite(ratio) else None
        if exact and (m >= 1 or allow_zero):
            return int(m)
        common = getattr(self, "_proposal", None)
        if common is not None:
            horizon = " and the horizon" if getattr(self, "_horizon_in_proposal", False) else ""
            advice = (f"use time.step = {_fmt_time(common)}, which divides every sample time and "
                      f"offset in the diagram{horizon}")
        elif n is not None:
            advice = f"use time.step = {_fmt_time(value / n)} (= {what}/{n}) or a divisor of it"
        else:
            advice = f"use a time.step that divides {what}"
        try:
            shown = f"{float(ratio):.6g}"
        except OverflowError:
            shown = "too large to show"
        spec = self.d.blocks.get(blk.name)
        line = spec.lines.get(what) if spec is not None and getattr(spec, "lines", None) else None
        self.add(f"{what} {_fmt_time(value)} s is not an integer multiple of the step "
                 f"h = {_fmt_time(h)} s (ratio {shown}); {advice}",
                 blk.where, blk.name, line=line or blk.where.line)
        return 1

    # ------------------------------------------------------------------ batch
    def check_batch_memory(self, batch: Batch, solver: str | None):
        """Refuse a batch whose run would not fit in memory, before any member value is
        converted: per member, every signal twice (the outputs and a stage's), the states
        times the solver's copies, one instance of every FMU, the batch's own bookkeeping
        (a lower bound)."""
        if batch.size <= 1:
            return
        signals = sum(self.widths.values())
        states = sum(w or 0 for blk in self.blocks.values() for w in blk.state_widths.values())
        copies = SOLVER_STATE_COPIES.get(solver or self.d.time.solver, max(SOLVER_STATE_COPIES.values()))
        floats = 2 * signals + copies * states + len(batch.values)
        units = sum(blk.kind == "cosim" for blk in self.blocks.values())
        check_batch_size(batch.size, 8 * floats + units * COSIM_INSTANCE_BYTES + BATCH_MEMBER_BYTES,
                         f"a batch of {batch.size:,} members of {self.d.name or 'the diagram'}",
                         f"for {signals} signal values and {states} states with {copies} copies"
                         + (f" and {units} FMU instance{'s' if units > 1 else ''}" if units else ""))

    def apply_batch(self, batch: Batch):
        for key, raw_values in batch.values.items():
            block, _, param = key.partition(".")  # block names hold no dots: lag.start.K
            blk = self.blocks.get(block)
            if blk is None:
                self.add(f"batch parameter '{key}': no block '{block}'")
                continue
            if len(raw_values) != batch.size:
                self.add(f"batch parameter '{key}' has {len(raw_values)} values for a batch of {batch.size}")
                continue
            try:
                blk.set_batched(param, raw_values)
            except DiagramError as exc:
                self.add(f"batch parameter '{key}': {exc.problems[0].message}", blk.where, block)
        for blk in self.blocks.values():
            if blk.p.batched:
                self.validate_members(blk, batch.size)

    def validate_members(self, blk, size):
        """Run the block's own checks on every batch member (e.g. lower <= upper).

        A member's check reads only some parameters; members that agree on the batched
        ones it reads give the same verdict.  So members are grouped (numpy over the batch
        axis) by those values and the check runs once per group: once in all for a sweep
        of a value the check never reads (``pid.kp``), once per distinct value otherwise.
        The first failing member is reported, as a loop over members would.
        """
        bad = first_bad_member(blk, size)
        if bad is not None:
            b, exc = bad
            for p in exc.problems:
                self.add(f"batch member {b}: {p.message}", blk.where, blk.name, p.where.port)

    def prepare(self, batch: Batch):
        for name, blk in self.blocks.items():
            try:
                blk.configure_states()
                blk.prepare(blk.p, batch.size)
            except DiagramError as exc:
                self.problems.extend(exc.problems)
            except Exception as exc:  # noqa: BLE001
                self.internal(name, blk.type_name, blk.where, "preparing its parameters", exc)


#: block types whose inputs are one physical quantity (a sum adds them): an input of
#: unknown unit is in the unit of the others
_SAME_UNIT_INPUTS = frozenset({"math.sum"})


#: more steps than a run can take (1e12 steps at a microsecond each are 11 days)
MAX_STEPS = 10**12


def _is_unsure(name, unsure) -> bool:
    """Whether block ``name`` is, or is inside, one that may have lost a connection to a
    problem already reported (:attr:`simwire.diagram.Diagram.unsure`)."""
    return name in unsure or any(name.startswith(prefix) for prefix in unsure if prefix.endswith("/"))


def _rational_gcd(values) -> Fraction:
    """The largest rational dividing every value: gcd of numerators over lcm of denominators."""
    num, den = 0, 1
    for v in values:
        num = math.gcd(num, v.numerator)
        den = den * v.denominator // math.gcd(den, v.denominator)
    return Fraction(num, den)


def _nearest_divisors(total, h) -> list:
    """The steps ``total/n`` nearest to ``h``: the one below it and, if any, the one above."""
    n = math.ceil(total / h)
    return [total / k for k in (n, n - 1) if k >= 1]


def _short_fraction(value) -> bool:
    return len(str(value.numerator)) + len(str(value.denominator)) <= 14


def _fmt_time(value) -> str:
    """A time for a message: its decimal, and the exact fraction when that is not exact
    (and short: a huge denominator says nothing a reader can use)."""
    try:
        text = f"{float(value):.10g}"
    except OverflowError:
        return str(value)
    if (isinstance(value, Fraction) and value.denominator != 1 and Fraction(text) != value
            and _short_fraction(value)):
        text += f" (= {value.numerator}/{value.denominator})"
    return text


def _fmt_value(value) -> str:
    """A proposed time as one can write it in a diagram: ``0.25``, ``1/3``."""
    if isinstance(value, Fraction):
        text = f"{float(value):.10g}"
        if Fraction(text) == value or not _short_fraction(value):
            return text
        return f"{value.numerator}/{value.denominator}"
    return f"{float(value):.15g}"  # a float expression: enough digits to stay on the grid


def _fmt_count(ratio) -> str:
    """A step count for a message, also one too large for a float (1e-400 s steps)."""
    try:
        return f"{float(ratio):.3g}"
    except OverflowError:
        return f"about 1e{int(math.log10(int(ratio)))}"


def connection_warnings(graph: CompiledGraph, diagram: Diagram) -> list:
    """What compiles but is likely a mistake, as :class:`Problem` objects to warn about.

    Simulink's "unconnected block input/output" diagnostics, per block rather than per
    port (a motor whose angle alone is used is normal): a block with inputs none of which
    is connected -- they are all optional, so it computes on zeros (an FMU: on its start
    values) -- and a block with outputs none of which drives anything (but one that
    declares events, :attr:`Block.event_outputs`: they are listed in a run's
    ``meta["events"]``).  Sources (no
    inputs) and sinks (no outputs) are exempt from the check that cannot apply to them;
    ports the diagram exposes (``inputs:``/``outputs:``) count as connected.

    Parameters
    ----------
    graph : CompiledGraph
        From :func:`compile_graph` (the blocks before any fusion).
    diagram : Diagram
        The diagram it was compiled from (for its exposed ports).

    Returns
    -------
    list of Problem
        One per block and kind, located at the block's line; empty for a sound diagram.
    """
    fed = {dst[0] for dst in graph.drivers} | {e[0] for ends, _ in diagram.inputs.values() for e in ends}
    used = {conn.src[0] for conn in graph.drivers.values()} | {e[0] for e, _ in diagram.outputs.values()}
    found = []
    for name, blk in graph.blocks.items():
        # a variadic block (an FMU) lists only its wired inputs once compiled: ask the ports
        declared = [port.name for port in blk.inputs] if blk.variadic_inputs else blk.input_names()
        outs = blk.output_names()
        # a sink taking any input (a recorder) has no declared inputs but needs some
        if name not in fed and (declared or (blk.variadic_inputs and not outs)):
            found.append(Problem(_open_inputs(blk, declared), Location(blk.where.file, blk.where.line, name)))
        # a block that declares events is used by the run's event list (meta["events"])
        if outs and name not in used and not blk.event_outputs:
            found.append(Problem(_unused_outputs(outs), Location(blk.where.file, blk.where.line, name)))
    return found


def _open_inputs(blk, declared) -> str:
    if not declared:  # takes any input (a recorder): nothing wired at all
        return "no input connected — it records nothing"
    which = f"{', '.join(declared)} all open" if len(declared) > 1 else f"{declared[0]} open"
    # a co-simulation block, and any FMU block (also a model-exchange one, a continuous
    # block), never sets an input nothing drives: the FMU keeps its start value
    keeps = blk.kind == "cosim" or blk.open_inputs_keep_start
    reads = "its inputs keep their start values" if keeps else "it will see 0"
    return f"no input connected ({which}) — {reads}"


def _unused_outputs(outs) -> str:
    if len(outs) == 1:
        return f"output '{outs[0]}' drives nothing — its result is unused"
    return f"no output connected ({', '.join(outs)} all drive nothing) — its results are unused"


def compile_graph(diagram: Diagram, batch: Batch | None = None, solver: str | None = None) -> CompiledGraph:
    """Check and order a flat diagram; raise :class:`DiagramError` with every problem.

    ``solver`` (default ``time.solver``) sizes the memory check of a batch."""
    batch = batch or Batch()
    c = _Compiler(diagram)
    # problems of single blocks, of the wiring and of sample times are independent of
    # each other: find them all before giving up; widths and loops need a sound wiring
    c.instantiate()
    c.wire()
    h, n_steps, periods = c.timing()
    c.check()
    c.infer_widths()
    c.check_units()
    order = c.order()
    c.check()
    c.check_batch_memory(batch, solver)
    c.apply_batch(batch)
    c.check()
    for blk in c.blocks.values():  # before the states are sized: a sample time may default to it
        blk.master_step = None if h is None else float(h)
    c.prepare(batch)
    c.check()
    return CompiledGraph(c.blocks, order, c.drivers, c.widths, periods, h, n_steps, batch,
                         recorded_units=c.recorded_units(), loops=c.loops)


def compile(diagram: Diagram, batch: Batch | None = None, solver: str | None = None,
            fuse: bool | None = None, collapse: bool = True, engine: str | None = None,
            warn: bool = True):
    """Compile a diagram into a runnable model.

    Parameters
    ----------
    diagram : Diagram
        From :func:`simwire.diagram.load_diagram`.
    batch : Batch, optional
        Parameter sets to run together (sweep, Monte Carlo); default: one.
    solver : str, optional
        Overrides ``time.solver`` (``rk4``, ``heun``, ``euler``; ``expm``: the exact
        matrix-exponential step, for diagrams whose states all fuse into one linear group
        driven by time-only inputs; under it a linear block wired to no other linear
        block is a group by itself).
    fuse : bool, optional
        Integrate groups of linear blocks as one state-space system (default: on unless
        the diagram's ``options.fuse_linear`` is false).
    collapse : bool
        When all states are in one fused linear group driven by time-only inputs, apply
        the solver step as precomputed matrices (the same RK4/Heun/Euler arithmetic,
        rearranged); False steps through the stages.
    engine : {"auto", "python", "native"}, optional
        Overrides ``options.engine``.  ``native`` runs the whole step loop as generated C
        (every block must have C: :mod:`simwire.native`); ``python`` the Python master;
        ``auto`` (default) the native engine when possible.
    warn : bool
        Also issue the model's warnings (``model.warnings``, a list of :class:`Problem`:
        blocks with nothing connected) as :class:`~simwire.errors.SimwireWarning`; the
        CLI prints them itself.

    Returns
    -------
    simwire.master.Model
    """
    from .master import Model
    graph = compile_graph(diagram, batch, solver=solver)
    if fuse is None:
        fuse = bool(diagram.options.get("fuse_linear", True))
    engine = engine or diagram.options.get("engine", "auto")
    solver = solver or diagram.time.solver
    model = Model(diagram, graph, solver=solver, fuse=fuse, collapse=collapse, engine=engine)
    model.warnings = connection_warnings(graph, diagram)
    if warn:
        for problem in model.warnings:
            _warnings.warn(str(problem), SimwireWarning, stacklevel=2)
    return model
