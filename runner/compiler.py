"""Compile a flat diagram into a runnable :class:`~simwire.master.Model`.

Compilation instantiates the blocks, resolves every wire, checks that each input is
driven exactly once, infers and checks port widths and units, orders the blocks along
the direct-feedthrough graph (networkx) and reports algebraic loops with their cycle of
``block.port`` names, checks sample times against the step, and applies a batch (sweep,
Monte Carlo) to the parameters.  All problems are collected and raised together.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from fractions import Fraction

import networkx as nx
import numpy as np

from .block import Block, block_class, registry
from .diagram import Diagram
from .errors import DiagramError, Location, Problem


@dataclass
class Batch:
    """A population of parameter sets run as one vectorized simulation.

    ``values`` maps ``"block.param"`` to a sequence of ``size`` raw values.
    """

    size: int = 1
    values: dict = field(default_factory=dict)
    labels: list = field(default_factory=list)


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


class _Compiler:
    def __init__(self, diagram: Diagram):
        self.d = diagram
        self.problems: list[Problem] = []
        self.blocks: dict[str, Block] = {}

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
        """A block type crashed on this input: report it, located, as a bug of that type."""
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
            return None
        return block, canonical

    def wire(self):
        drivers = {}
        variadic: dict[str, list] = {}
        #: inputs wired from a block that could not be created: not "unconnected"
        unknown_driver = set()
        for w in self.d.wires:
            src = self.resolve_port(w.src, "out", w.where, getattr(w, "src_via", None))
            dst = self.resolve_port(w.dst, "in", w.where, getattr(w, "dst_via", None))
            if dst and not src and w.src[0] in self.d.blocks and w.src[0] not in self.blocks:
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
        for name, blk in self.blocks.items():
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
        for (dst_block, dst_port), conn in self.drivers.items():
            src_blk, dst_blk = self.blocks[conn.src[0]], self.blocks[dst_block]
            out_port, in_port = src_blk.port(conn.src[1], "out"), dst_blk.port(dst_port, "in")
            u_out = out_port.unit if out_port else None
            u_in = in_port.unit if in_port else None
            if u_out and u_in and u_out != u_in:
                self.add(f"unit mismatch: {conn.src[0]}.{conn.src[1]} is in {u_out}, "
                         f"but {dst_block}.{dst_port} expects {u_in}", conn.where, dst_block, dst_port)

    # ------------------------------------------------------------------ ordering
    def order(self):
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
        for (dst, port), conn in self.drivers.items():
            if any(port in ins for ins in feeds[dst].values()):
                blocks.add_edge(conn.src[0], dst)
        loops = [c for c in nx.strongly_connected_components(ports) if len(c) > 1]
        for component in sorted(loops, key=lambda c: sorted(map(str, c))):
            self.report_loop(ports.subgraph(component), wire_of, index)
        if loops:
            return []
        if not nx.is_directed_acyclic_graph(blocks):
            cycle = nx.find_cycle(blocks)
            self.add("blocks depend on each other within one instant in a way that needs splitting "
                     f"a block's outputs: {' -> '.join(e[0] for e in cycle)}")
            return []
        return list(nx.lexicographical_topological_sort(blocks, key=lambda n: index[n]))

    def report_loop(self, graph, wire_of, index):
        """One problem for an algebraic loop, as a readable cycle of block.port names.

        The cycle starts at an output of the block written first in the diagram and
        follows the signal: ``sum.out -> gain.in -> gain.out -> sum.in2``; the last
        input feeds the first output directly (feedthrough), which closes the loop.
        """
        cycle = [tuple(edge[:2]) for edge in nx.find_cycle(graph)]
        starts = [i for i, edge in enumerate(cycle) if edge in wire_of]
        start = min(starts or range(len(cycle)),
                    key=lambda i: (index.get(cycle[i][0][0], len(index)), str(cycle[i][0])))
        cycle = cycle[start:] + cycle[:start]
        nodes = [f"{edge[0][0]}.{edge[0][1]}" for edge in cycle]
        first, last = nodes[0], nodes[-1]
        name = cycle[0][0][0]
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
                 f"(linear.unit_delay, linear.memory, or an integrator)",
                 self.blocks[name].where if name in self.blocks else None, name)

    # ------------------------------------------------------------------ time
    def timing(self):
        time = self.d.time
        if time.step is None or time.stop is None:
            return None, 0, {}
        h = time.step
        try:
            span = time.stop - time.start
            steps = float(span / h)
        except (ZeroDivisionError, TypeError, OverflowError):
            steps = float("nan")
        if not (np.isfinite(steps) and float(h) > 0):
            self.add(f"time.step {float(h):g} s and time.stop {float(time.stop):g} s do not give a "
                     f"finite number of steps")
            return None, 0, {}
        n_steps = int(np.floor(steps + 1e-9))
        periods, timed = {}, []
        for name, blk in self.blocks.items():
            if blk.kind == "discrete":
                ts = getattr(blk.p, "sample_time", None)
                offset = getattr(blk.p, "offset", 0) or 0
                timed += [v for v in (ts, offset) if v]
                periods[name] = [(ts, "sample_time", False), (offset, "offset", True)]
            elif blk.kind == "cosim":
                periods[name] = (int(blk.p.step_multiple), 0)
        self._proposal = self.common_step(timed, h)
        for name, value in periods.items():
            if isinstance(value, list):
                blk = self.blocks[name]
                (ts, _, _), (offset, _, _) = value
                periods[name] = (self.multiple(ts, h, blk, "sample_time") if ts else 1,
                                 self.multiple(offset, h, blk, "offset", allow_zero=True) if offset else 0)
        return h, n_steps, periods

    @staticmethod
    def common_step(values, h):
        """The largest step not above ``h`` dividing every exact value, or None."""
        if not values or not all(isinstance(v, Fraction) for v in values) or not isinstance(h, Fraction):
            return None
        num, den = 0, 1
        for v in values:  # gcd of rationals: gcd of numerators over lcm of denominators
            num = math.gcd(num, v.numerator)
            den = den * v.denominator // math.gcd(den, v.denominator)
        g = Fraction(num, den)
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
            advice = (f"use time.step = {_fmt_time(common)}, which divides every sample time and "
                      f"offset in the diagram")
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
        """Run the block's own checks on every batch member (e.g. lower <= upper)."""
        from .fusion import member_values
        for b in range(size):
            try:
                blk.validate(member_values(blk, b))
            except DiagramError as exc:
                for p in exc.problems:
                    self.add(f"batch member {b}: {p.message}", blk.where, blk.name, p.where.port)
                return

    def prepare(self, batch: Batch):
        for name, blk in self.blocks.items():
            try:
                blk.configure_states()
                blk.prepare(blk.p, batch.size)
            except DiagramError as exc:
                self.problems.extend(exc.problems)
            except Exception as exc:  # noqa: BLE001
                self.internal(name, blk.type_name, blk.where, "preparing its parameters", exc)


def _fmt_time(value) -> str:
    """A time for a message: its decimal, and the exact fraction when that is not exact."""
    try:
        text = f"{float(value):.10g}"
    except OverflowError:
        return str(value)
    if isinstance(value, Fraction) and value.denominator != 1 and Fraction(text) != value:
        text += f" (= {value.numerator}/{value.denominator})"
    return text


def compile_graph(diagram: Diagram, batch: Batch | None = None) -> CompiledGraph:
    """Check and order a flat diagram; raise :class:`DiagramError` with every problem."""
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
    c.apply_batch(batch)
    c.check()
    c.prepare(batch)
    c.check()
    return CompiledGraph(c.blocks, order, c.drivers, c.widths, periods, h, n_steps, batch)


def compile(diagram: Diagram, batch: Batch | None = None, solver: str | None = None,
            fuse: bool | None = None, collapse: bool = True, engine: str | None = None):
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
        driven by time-only inputs).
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

    Returns
    -------
    simwire.master.Model
    """
    from .master import Model
    graph = compile_graph(diagram, batch)
    if fuse is None:
        fuse = bool(diagram.options.get("fuse_linear", True))
    engine = engine or diagram.options.get("engine", "auto")
    return Model(diagram, graph, solver=solver or diagram.time.solver, fuse=fuse, collapse=collapse,
                 engine=engine)
