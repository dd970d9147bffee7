"""FMU import: FMI 2.0 and 3.0 co-simulation FMUs as blocks (``type: fmu``).

See :class:`FMUBlock` for what a diagram can say and what the master does with it.
fmpy is imported only when an FMU block is created, so listing block types stays fast.
"""

from __future__ import annotations

import difflib
import os
import re
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from simwire.block import CoSimBlock, Param, Port
from simwire.errors import DiagramError, ExpressionError, FMUError
from simwire.expr import evaluate, to_float

from ._fmi_archive import ArchiveError, check_archive, extract, remove
from ._fmi_exchange import Exchange, Plan
from ._fmi_units import TYPES

_PORT_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_SETTABLE_CAUSALITY = ("parameter", "input")
#: the worker is given pipes and polls them, which only POSIX systems can do
_POSIX_ONLY = "running FMUs in a worker process needs a POSIX system (Linux, macOS)"
_LISTED = 25  # variable names shown in a message before "... and N more"


def _port_name(variable: str) -> str:
    """A port name for an FMU variable: itself if it is one, else with ``_`` for the rest."""
    if _PORT_NAME.match(variable):
        return variable
    name = re.sub(r"\W+", "_", variable).strip("_")
    return name if _PORT_NAME.match(name or "0") else f"_{name}"


def _listing(names) -> str:
    names = list(names)
    shown = ", ".join(names[:_LISTED]) or "(none)"
    return shown + (f", ... and {len(names) - _LISTED} more" if len(names) > _LISTED else "")


def _width(var) -> int | None:
    """Number of values of a variable (FMI 3.0 arrays), None if not fixed."""
    shape = getattr(var, "shape", None) or ()
    if any(not isinstance(n, int) or n < 1 for n in shape):
        return None
    return int(np.prod(shape)) if shape else 1


def _unit(var) -> str | None:
    declared = getattr(var, "declaredType", None)
    return var.unit or (declared.unit if declared is not None else None)


@dataclass
class _Session:
    """What one run holds: the extracted folder and the exchange with the instances."""

    folder: Path | None = None
    exchange: Any = None  # Exchange, or IsolatedExchange (a worker process)

    def close(self) -> None:
        """Release the instances, then delete the folder (also when that fails or is
        interrupted); resumable: the block's finalizer calls it again if needed."""
        try:
            if self.exchange is not None:
                self.exchange.close()
                self.exchange = None
        finally:
            remove(self.folder)
            self.folder = None


@dataclass(frozen=True)
class Isolation:
    """How an isolated FMU block runs: in its own worker process, starting its instances
    and each communication step within ``timeout`` seconds (None: no limit)."""

    timeout: float | None = None


class FMUBlock(CoSimBlock):
    """An FMI 2.0 or 3.0 co-simulation FMU; ports and units come from its model description.

    ``{type: fmu, path: motor.fmu, start: {Jm: 0.1}, rename: {inputs: {u: voltage},
    outputs: {y: angle}}, step_multiple: 1}``

    Ports.  Every variable of causality ``input`` / ``output`` whose type is numeric or
    boolean (FMI 2.0 Real, Integer, Enumeration, Boolean; FMI 3.0 Float32/64, (U)Int8..64,
    Enumeration, Boolean, also fixed-size arrays, whose width is their number of elements)
    is a port of the same name, with the variable's unit.  Names that are not valid port
    names (``der(x)``, ``a.b``) get ``_`` for the offending characters; ``rename`` gives
    any variable the port name you want.  String, Binary and Clock variables are not ports.
    Integer and boolean inputs take the nearest integer / ``value != 0`` of the signal;
    all outputs are floats.  An input left unconnected is never set: it keeps its start
    value (from the model description or ``start``).

    Start values.  ``start`` maps variable names to values (numbers and expressions of the
    diagram parameters, ``true``/``false`` for booleans, text for strings), set before the
    FMU is initialized; any parameter, input or variable with ``initial`` exact/approx may
    be given one.  ``--set BLOCK.start.NAME=V`` overrides one, and ``--sweep
    BLOCK.start.NAME=...`` (or a Monte Carlo / PSO batch over ``BLOCK.start.NAME``) gives
    each batch member its own start value.

    Co-simulation.  The FMU is one co-simulation unit of the master: it exchanges values at
    communication points ``t0 + j*H`` with ``H = step_multiple * time.step`` (multi-rate
    when > 1), its inputs held over each step (zero-order hold), its outputs held between
    points.  At a point, the block reads the outputs; inputs are set before that when an
    output depends on them, then ``doStep(t, H)`` runs with this instant's inputs.  A batch
    of B runs B instances of the FMU (one per member, named ``BLOCK[b]``), each fed its own
    rows of the input signals.  FMUs that can be instantiated only once per process cannot
    run as a batch.

    Direct feedthrough and algebraic loops.  An output feeds through (depends on inputs at
    the same instant) exactly when the model description's ``ModelStructure`` lists the
    output with a ``dependencies`` attribute naming inputs; the master then orders the FMU
    after the blocks driving those inputs (Gauss-Seidel), and a loop through such an
    output is an algebraic loop, reported when compiling.  Without declared dependencies
    (FMI itself would then assume "depends on everything") simwire treats the output as
    NOT feeding through: it is the value the FMU computed at the end of its last
    ``doStep`` (for FMUs whose outputs do depend on inputs directly: computed from the
    inputs set at the previous communication point).  A feedback loop through such an
    FMU is therefore never an algebraic loop; it closes with a delay of one communication
    step, which is the usual explicit co-simulation error and shrinks with ``H``.

    Life cycle.  Each run extracts the archive into a fresh temporary folder (members are
    checked first: no absolute paths, ``..``, links or special files), loads the library
    for this platform, instantiates, sets start values, initializes at the start time,
    and at the end, also after an error or Ctrl-C, terminates and frees every instance
    and deletes the folder (a block started but never stopped is cleaned up when Python
    exits).  A non-OK status of any FMI call raises :class:`~simwire.errors.FMUError`
    naming the FMU, the function and the time, with the FMU's last log messages; results
    up to then are kept.

    Isolation.  An FMU is native code running inside simwire: if it crashes (a
    segmentation fault) simwire dies with it, without ``meta.json``, and if it hangs in a
    call Ctrl-C cannot stop it.  ``isolate: true`` (or ``--isolate-fmus``, or
    :func:`simwire.fmus.isolated.isolate_fmus`) runs the block's instances in a worker
    process instead (:mod:`simwire.fmus.isolated`): a crash is then an ``FMUError``
    naming the FMU, the function, the time and the signal, the run ends as failed with
    its results kept; Ctrl-C and SIGTERM kill the worker and end the run as interrupted;
    ``isolate: {timeout: SECONDS}`` also fails any exchange with the worker (starting the
    instances, one communication step) that takes longer.  Results are identical to the
    in-process ones; each communication step costs a round trip between the processes
    (some tens of microseconds).  POSIX systems only.
    """

    type_name: ClassVar[str] = "fmu"
    params = CoSimBlock.params + (
        Param("path", kind="file",
              doc="the .fmu file: next to the diagram, then along SIMWIRE_DATA_PATH"),
        Param("start", None, kind="any", doc="start values {variable: value} set before initialization"),
        Param("rename", None, kind="any",
              doc="port names {inputs: {variable: port}, outputs: {variable: port}}"),
        Param("instance_name", None, kind="string",
              doc="FMU instance name (default: the block's name; batch members add [b])"),
        Param("tolerance", None, doc="relative tolerance for the FMU's own solver (default: the FMU's)"),
        Param("isolate", False, kind="any",
              doc="run the FMU in a worker process, so that a crash or hang cannot take simwire "
                  "with it: true, or {timeout: SECONDS} to also limit how long starting it or "
                  "one communication step may take"),
    )
    #: filled per instance from the model description
    feedthrough: Any = False

    def __init__(self, name, values=None, *, ctx=None, where=None, lines=None):
        values = dict(values or {})
        start = values.get("start")
        self._start_lines = dict(getattr(start, "key_lines", {}) or {})
        # ``--set blk.start.K=2`` arrives as the key ``start.K``: merge it into ``start``
        folded = {k[len("start."):]: values.pop(k) for k in [k for k in values if k.startswith("start.")]}
        self._start_from_set = set(folded)
        if folded and (start is None or isinstance(start, dict)):
            values["start"] = {**(start or {}), **folded}
        self._batch_start: dict[str, list] = {}
        self._session = None
        self._finalizer = None
        self._exchange = None
        super().__init__(name, values, ctx=ctx, where=where, lines=lines)
        self.isolation = self._read_isolation(self.p.isolate, (lines or {}).get("isolate"))
        self._read_fmu(lines or {})

    # ------------------------------------------------------------------ isolation
    def _read_isolation(self, raw, line) -> Isolation | None:
        """``isolate: true | false | {timeout: SECONDS}`` as an :class:`Isolation` (None: in
        this process)."""
        if raw is None or raw is False:
            return None
        if os.name != "posix":
            raise self._fail(f"parameter 'isolate': {_POSIX_ONLY}", line)
        if raw is True:
            return Isolation()
        expected = f"parameter 'isolate': expected true, false or {{timeout: SECONDS}}, got {raw!r}"
        if not isinstance(raw, dict) or set(raw) - {"timeout"}:
            raise self._fail(expected, line)
        if raw.get("timeout") is None:
            return Isolation()
        try:
            timeout = float(to_float(evaluate(raw["timeout"], self.ctx.names)))
        except (DiagramError, TypeError, ValueError):
            timeout = float("nan")
        if not 0 < timeout < float("inf"):
            raise self._fail(f"parameter 'isolate': timeout must be a positive number of seconds, "
                             f"got {raw['timeout']!r}", line)
        return Isolation(timeout)

    def isolate(self, timeout: float | None = None) -> None:
        """Run this FMU in a worker process from the next start on (``--isolate-fmus``).

        Parameters
        ----------
        timeout : float, optional
            Seconds starting the instances or one communication step may take; None
            keeps the diagram's (or no limit).

        Raises
        ------
        DiagramError
            On a system that is not POSIX.
        """
        if os.name != "posix":
            raise self.error(f"--isolate-fmus: {_POSIX_ONLY}")
        kept = self.isolation.timeout if self.isolation is not None else None
        self.isolation = Isolation(timeout if timeout is not None else kept)

    # ------------------------------------------------------------------ model description
    def _fail(self, message, line=None) -> DiagramError:
        return DiagramError(self._problem(message, line))

    def _read_fmu(self, lines) -> None:
        import fmpy
        from fmpy.model_description import ValidationError
        path: Path = self.p.path
        self.label = path.name
        where = f"FMU '{self.label}'"
        try:
            archive = check_archive(path)
            md = fmpy.read_model_description(str(path), validate=True)
        except ArchiveError as exc:
            raise self._fail(f"{where} {exc}", lines.get("path")) from None
        except ValidationError as exc:
            raise self._fail(f"{where}: its modelDescription.xml is not valid: "
                             f"{'; '.join(map(str, exc.problems))}", lines.get("path")) from None
        except Exception as exc:  # noqa: BLE001 - lxml and fmpy raise many kinds
            raise self._fail(f"{where}: cannot read its modelDescription.xml ({exc})",
                             lines.get("path")) from None
        self.archive, self.md = archive, md
        version = 2 if md.fmiVersion == "2.0" else 3 if str(md.fmiVersion).startswith("3.") else None
        if version is None:
            raise self._fail(f"{where} is an FMI {md.fmiVersion} FMU; simwire imports FMI 2.0 and 3.0 "
                             f"co-simulation FMUs", lines.get("path"))
        if md.coSimulation is None:
            raise self._fail(f"{where} has no co-simulation interface (model exchange only); simwire "
                             f"imports co-simulation FMUs", lines.get("path"))
        self.version = version
        self._check_binary(archive, md, version, where, lines.get("path"))
        problems = self._build_ports(md, version)
        problems += self._check_start()
        if problems:
            raise DiagramError(problems)

    def _check_binary(self, archive, md, version, where, line) -> None:
        import fmpy
        platform = fmpy.platform if version == 2 else fmpy.platform_tuple
        wanted = f"binaries/{platform}/{md.coSimulation.modelIdentifier}{fmpy.sharedLibraryExtension}"
        if archive.has(wanted):
            return
        found = archive.platforms()
        has = f"it has binaries for: {', '.join(found)}" if found else "it has no binaries at all"
        hint = ("; it ships C sources: build a binary for this platform first "
                "(fmpy.util.compile_platform_binary)" if "c-code" in found else "")
        raise self._fail(f"{where} has no binary for this platform ({platform}): {wanted} is missing; "
                         f"{has}{hint}", line)

    def _build_ports(self, md, version) -> list:
        problems = []
        rename = self._renames(md, problems)
        usable, self.skipped = {"input": [], "output": []}, []
        for var in md.modelVariables:
            if var.causality in usable:
                if var.type in TYPES[version] and _width(var) is not None:
                    usable[var.causality].append(var)
                else:
                    self.skipped.append(var.name)
        ports = {}
        for causality, direction in (("input", "inputs"), ("output", "outputs")):
            made, seen = [], {}
            for var in usable[causality]:
                name = rename[direction].get(var.name, _port_name(var.name))
                if name in seen:
                    problems.append(self._problem(
                        f"FMU '{self.label}': {direction[:-1]}s '{seen[name]}' and '{var.name}' would "
                        f"both be port '{name}'; give one another name with "
                        f"rename: {{{direction}: {{...}}}}"))
                seen[name] = var.name
                doc = var.description or f"FMU variable '{var.name}'"
                made.append(Port(name, _width(var), _unit(var), doc))
            ports[direction] = made
        # instance attributes shadow the (empty) class declarations the base class reads
        self.inputs, self.output_ports = tuple(ports["inputs"]), tuple(ports["outputs"])
        self.in_vars, self.out_vars = usable["input"], usable["output"]
        self._input_var = {port.name: var for port, var in zip(self.inputs, self.in_vars)}
        self.feedthrough = self._feedthrough(md)
        # the compiler tells a "variadic" block which inputs are wired (set_inputs): an
        # input left open is then never set and keeps its start value
        self.variadic_inputs = True
        return problems

    def input_names(self) -> list[str]:
        """The wired inputs once the compiler has told them, before that every input."""
        wired = getattr(self, "_wired_inputs", None)
        return list(wired) if wired is not None else [port.name for port in self.inputs]

    def canonical_port(self, name: str, direction: str):
        if direction == "in":  # only the FMU's own inputs, wired or not
            port = self.port(name, "in")
            return port.name if port is not None else None
        return super().canonical_port(name, direction)

    def feeds(self) -> dict:
        wired = set(self.input_names())
        return {out: set(ins) & wired for out, ins in self.feedthrough.items()}

    def _renames(self, md, problems) -> dict:
        raw = self.p.rename
        result = {"inputs": {}, "outputs": {}}
        if raw is None:
            return result
        if not isinstance(raw, dict) or set(raw) - set(result):
            problems.append(self._problem("rename must look like {inputs: {variable: port}, "
                                          "outputs: {variable: port}}"))
            return result
        for direction, mapping in raw.items():
            causality = direction[:-1]
            names = [v.name for v in md.modelVariables if v.causality == causality]
            if not isinstance(mapping, dict):
                problems.append(self._problem(f"rename.{direction} must map FMU {direction} to port names"))
                continue
            for var, port in mapping.items():
                if var not in names:
                    close = difflib.get_close_matches(str(var), names, n=3)
                    hint = f"; did you mean {', '.join(close)}?" if close else ""
                    problems.append(self._problem(
                        f"rename.{direction}: FMU '{self.label}' has no {causality} '{var}'{hint} "
                        f"({direction}: {_listing(names)})"))
                elif not isinstance(port, str) or not _PORT_NAME.match(port):
                    problems.append(self._problem(f"rename.{direction}: '{port}' is not a port name "
                                                  f"(a letter or _ followed by letters, digits, _)"))
                else:
                    result[direction][var] = port
        return result

    def _feedthrough(self, md) -> dict:
        """``{output port: input ports}`` from the declared dependencies (none if undeclared)."""
        in_port = {id(v): p.name for v, p in zip(self.in_vars, self.inputs)}
        unknowns = {id(u.variable): u for u in md.outputs}
        feeds = {}
        for var, port in zip(self.out_vars, self.output_ports):
            unknown = unknowns.get(id(var))
            deps = unknown.dependencies if unknown is not None else None
            feeds[port.name] = tuple(dict.fromkeys(in_port[id(d)] for d in deps or () if id(d) in in_port))
        return feeds

    # ------------------------------------------------------------------ start values
    def _settable(self, name, line=None):
        """The variable ``name`` if it can be given a start value, else a DiagramError."""
        variables = {v.name: v for v in self.md.modelVariables}
        settable = [v.name for v in self.md.modelVariables if self._can_start(v)]
        var = variables.get(name)
        if var is None:
            close = difflib.get_close_matches(str(name), list(variables), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise self._fail(f"start value for '{name}': FMU '{self.label}' has no variable '{name}'{hint} "
                             f"(variables that take a start value: {_listing(settable)})", line)
        if not self._can_start(var):
            initial = f" (initial={var.initial})" if var.initial else ""
            raise self._fail(f"start value for '{name}': in FMU '{self.label}' it is a "
                             f"{var.variability or ''} {var.causality} variable{initial} and takes no "
                             f"start value (variables that do: {_listing(settable)})", line)
        return var

    def _can_start(self, var) -> bool:
        if var.variability == "constant" or var.causality in ("independent", "structuralParameter"):
            return False
        if var.type not in TYPES[self.version] and var.type != "String":
            return False
        return var.causality in _SETTABLE_CAUSALITY or var.initial in ("exact", "approx")

    def _start_value(self, var, raw):
        """A start value converted to the variable's type (DiagramError if it does not fit)."""
        if var.type == "String":
            if not isinstance(raw, str):
                raise DiagramError(f"'{var.name}' is a string variable; give it text, not {raw!r}")
            return raw
        if var.type == "Boolean" and isinstance(raw, bool):
            return np.full(_width(var), raw)
        value = np.atleast_1d(np.asarray(to_float(evaluate(raw, self.ctx.names)), dtype=float)).reshape(-1)
        width = _width(var)
        if value.size != width:
            raise DiagramError(f"'{var.name}' has {width} value(s), got {value.size}")
        dtype = TYPES[self.version][var.type][1]
        if var.type == "Boolean":
            return value != 0
        if np.issubdtype(dtype, np.integer):
            info = np.iinfo(dtype)
            if np.any(value != np.round(value)) or np.any(value < info.min) or np.any(value > info.max):
                raise DiagramError(f"'{var.name}' is a {var.type}; {raw!r} is not a whole number "
                                   f"in its range")
        return value.astype(dtype)

    def _check_start(self) -> list:
        raw = self.p.start
        if raw is None:
            self.start_values = []
            return []
        if not isinstance(raw, dict):
            return [self._problem("start must map FMU variable names to values, e.g. {Jm: 0.1}")]
        problems, values = [], []
        for name, text in raw.items():
            line = None if name in self._start_from_set else self._start_lines.get(name)
            source = f"--set {self.name}.start.{name}: " if name in self._start_from_set else ""
            try:
                var = self._settable(name, line)
                values.append((var, self._start_value(var, text)))
            except (DiagramError, ExpressionError) as exc:
                for p in exc.problems:
                    message = p.message
                    if not message.startswith("start value"):
                        message = f"start value for '{name}': {message}"
                    problems.append(self._problem(source + message, line))
        self.start_values = values
        return problems

    def set_batched(self, name: str, raw_values) -> None:
        """Batch members' own start values come as ``start.NAME``; the rest as usual."""
        if not name.startswith("start."):
            if any(v.name == name for v in self.md.modelVariables):
                raise self.error(f"'{name}' is a variable of FMU '{self.label}', not a block parameter: "
                                 f"vary its start value as {self.name}.start.{name}")
            super().set_batched(name, raw_values)
            return
        var = self._settable(name[len("start."):])
        converted = []
        for b, raw in enumerate(raw_values):
            try:
                converted.append(self._start_value(var, raw))
            except DiagramError as exc:
                raise self.error(f"batch member {b}: {exc.problems[0].message}") from None
        self._batch_start[var.name] = (var, converted)

    def _member_start(self, b: int) -> list:
        values = {var.name: (var, value) for var, value in self.start_values}
        for name, (var, members) in self._batch_start.items():
            values[name] = (var, members[b])
        return list(values.values())

    def prepare(self, p, batch: int) -> None:
        if batch > 1 and self.md.coSimulation.canBeInstantiatedOnlyOncePerProcess:
            raise self.error(f"FMU '{self.label}' can be instantiated only once per process, so it "
                             f"cannot run as a batch of {batch}")

    # ------------------------------------------------------------------ run time
    def _instance_name(self, b: int, batch: int) -> str:
        base = self.p.instance_name or self.name
        return f"{base}[{b}]" if batch > 1 else base

    def _tolerance(self, p, b):
        tol = p.tolerance
        if tol is None:
            return None
        return float(np.asarray(tol).reshape(-1)[b if np.size(tol) > 1 else 0])

    def start(self, t0, step, batch, p) -> None:
        """Extract the FMU, then instantiate and initialize one instance per batch member
        (in this process, or in a worker process when the block is isolated)."""
        self.stop()
        session = self._session = _Session()
        self._finalizer = weakref.finalize(self, session.close)  # also if stop() is never reached
        try:
            session.folder = extract(self.archive)
        except (ArchiveError, OSError) as exc:
            raise FMUError(f"cannot extract the archive: {exc}", fmu=self.label, function="extract",
                           time=t0) from None
        plan = self._plan(t0, step, batch, p)
        if self.isolation is None:
            session.exchange = Exchange(plan, self.md, session.folder)
        else:
            from .isolated import IsolatedExchange
            session.exchange = IsolatedExchange(plan, session.folder, timeout=self.isolation.timeout)
        self._exchange = session.exchange
        session.exchange.start()

    def _plan(self, t0, step, batch, p) -> Plan:
        """This run as plain data: instances, start values and the order of the exchange.

        Inputs that an output depends on are set before the outputs are read (their drivers
        come earlier in the order, so their values are final for the instant); the others
        are set just before ``doStep``, when every block has computed this instant's outputs.
        """
        wired = self.input_names()
        needed = set().union(*self.feeds().values()) if self.output_ports else set()
        inputs = [(i, self._input_var[n].name, self.port(n, "in").width) for i, n in enumerate(wired)]
        return Plan(
            version=self.version, fmu=self.label, where=f"block '{self.name}'",
            instances=tuple(self._instance_name(b, batch) for b in range(batch)),
            tolerances=tuple(self._tolerance(p, b) for b in range(batch)),
            starts=tuple(tuple((var.name, value) for var, value in self._member_start(b))
                         for b in range(batch)),
            early=tuple(x for x in inputs if wired[x[0]] in needed),
            late=tuple(x for x in inputs if wired[x[0]] not in needed),
            outputs=tuple((var.name, port.width) for var, port in zip(self.out_vars, self.output_ports)),
            t0=float(t0), step=float(step))

    def outputs(self, t, x, u, p):
        return self._exchange.outputs(t, u)

    def native_obstacle(self):
        if self.isolation is not None:
            return "runs isolated in a worker process (C calls the FMUs in this process only)"
        return None

    def native(self, p, batch):
        """C of the exchange (:mod:`simwire.fmus._fmi_native`): the FMU's own functions
        called from the native loop.  None for an isolated block (its instances live in
        another process)."""
        from simwire.native import NativeCode

        from . import _fmi_native
        if self.native_obstacle():
            return None
        plan = self._plan(0.0, 1.0, batch, p)  # the order of the exchange (times come at run time)
        layout = _fmi_native.groups(plan, {v.name: v for v in self.md.modelVariables})
        outputs, update = _fmi_native.bodies(plan, layout)

        def units():
            return self._exchange.native_table(layout)

        def error(member, code, t):
            function, status = _fmi_native.function_of(self.version, layout, code)
            return self._exchange.native_error(member, function, status, t)

        return NativeCode(outputs, update=update, support=(_fmi_native.SUPPORT,), error=error,
                          units=units, unit_width=_fmi_native.unit_width(layout))

    def update(self, t, x, u, p) -> None:
        """Set this instant's other inputs and advance every instance from ``t`` to ``t + H``."""
        self._exchange.update(t, u)

    def stop(self) -> None:
        """Terminate and free every instance (stop the worker), delete the extracted folder."""
        session, self._session, self._exchange = self._session, None, None
        if session is not None:
            session.close()
        if self._finalizer is not None:  # kept until closed: it finishes an interrupted close
            self._finalizer.detach()
            self._finalizer = None
