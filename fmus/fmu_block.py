"""FMU import: FMI 2.0 and 3.0 co-simulation and model-exchange FMUs as blocks (``type: fmu``).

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

from ._fmi_archive import ArchiveError, check_archive, extract, extract_shared, remove
from ._fmi_exchange import Exchange, Plan
from ._fmi_me import INTERFACE_CS, INTERFACE_ME, NATIVE_OBSTACLE, MEExchange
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


def _bound(var, declared, which) -> float | None:
    """A variable's declared ``min`` or ``max`` as a float (its own, else its type's)."""
    for source in (var, declared):
        raw = getattr(source, which, None) if source is not None else None
        if raw not in (None, ""):
            try:
                return float(raw)
            except (TypeError, ValueError):
                return None
    return None


def _num(value) -> str:
    return f"{float(value):.10g}"


def _unit(var) -> str | None:
    declared = getattr(var, "declaredType", None)
    return var.unit or (declared.unit if declared is not None else None)


@dataclass
class _Session:
    """What one run holds: the extracted folder and the exchange with the instances."""

    folder: Path | None = None
    exchange: Any = None  # Exchange, or IsolatedExchange (a worker process)
    owned: bool = True  # the folder is this run's (else shared by the process: extract_shared)

    def close(self) -> None:
        """Release the instances, then delete the folder (also when that fails or is
        interrupted); resumable: the block's finalizer calls it again if needed."""
        try:
            if self.exchange is not None:
                self.exchange.close()
                self.exchange = None
        finally:
            if self.owned:
                remove(self.folder)
            self.folder = None


@dataclass(frozen=True)
class Isolation:
    """How an isolated FMU block runs: in its own worker process, starting its instances
    and each communication step within ``timeout`` seconds (None: no limit)."""

    timeout: float | None = None


class FMUBlock(CoSimBlock):
    """An FMI 2.0 or 3.0 FMU (co-simulation or model exchange); ports and units come from its
    model description.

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

    Model exchange.  ``interface: model-exchange | co-simulation`` chooses the FMU's
    interface; without it an FMU with a co-simulation interface runs as co-simulation (as
    described above and below), one with only model exchange as model exchange.  Through
    model exchange the block is a *continuous* block whose states (``BLOCK.x``) are the
    FMU's continuous states, integrated by the master's solver (euler, heun, rk4) with
    the other continuous blocks, its outputs and derivatives evaluated at every solver
    stage; one instance per batch member.  Time and state events are handled at the end
    of the step in which they happen (not located within it), and the instances are
    created when the diagram is compiled (their initial states are the block's ``x0``):
    see :mod:`simwire.fmus._fmi_me`.  ``isolate`` and ``step_multiple`` do not apply;
    such a diagram runs on the Python engine.

    Direct feedthrough and algebraic loops.  An output feeds through (depends on inputs at
    the same instant) on the inputs its ``ModelStructure`` entry names in ``dependencies``;
    an output without a ``dependencies`` attribute depends on ALL inputs (FMI's default),
    ``dependencies=""`` on none.  The master orders the FMU after the blocks driving the
    inputs its outputs depend on (Gauss-Seidel), and a loop through such an output is an
    algebraic loop, reported when compiling.  An output that depends on no input is the
    value the FMU computed at the end of its last ``doStep``: a feedback loop through it
    closes with a delay of one communication step, the usual explicit co-simulation error,
    which shrinks with ``H``.

    Initialization.  Every connected input is set to its ``t0`` value in initialization
    mode, so the FMU initializes from them.  The inputs an output depends on (their
    producers come before the FMU, and do not depend on its outputs at ``t0``) are set
    at the FMU's turn in the ``t0`` output pass.  Without other inputs initialization
    mode is then left and the ``t0`` outputs read (the ``t0`` sample shows the
    initialization).  With other inputs (their producers may come after the FMU, e.g. on
    a feedback path) the ``t0`` outputs are read still in initialization mode (FMI 2.0
    and 3.0 allow it); those inputs are set once the output pass at ``t0`` is complete
    and initialization mode is left just before the first ``doStep``.  The ``t0`` sample
    is then what the FMU reports in initialization mode before they are set.

    Values.  Start values (and parameter values) outside the variable's declared
    ``min``/``max`` are refused when compiling; an integer input whose (rounded) value is
    outside its type's range (130 into an Int8) stops the run with an
    :class:`~simwire.errors.FMUError` naming block, port, value, range and time.

    Termination.  An FMU that asks to end the simulation (FMI 2.0: ``fmi2DoStep`` returns
    ``fmi2Discard`` and ``fmi2GetBooleanStatus(fmi2Terminated)`` is true; FMI 3.0:
    ``terminateSimulation``) ends the run normally at the communication point its step
    reached, that point's outputs recorded (as FMPy does): ``meta["status"] ==
    "terminated"`` with ``meta["terminated_by"] = {"block", "instance", "time",
    "step_from"}``; ``simwire run`` exits 0.  In a batch the first member to ask ends
    every member.

    Logging.  ``log: true`` (``simwire run --fmu-log`` for every FMU) instantiates with
    ``loggingOn`` and prints every message the FMU logs to the terminal, also passing it to
    the Python logger ``simwire.fmu`` (naming block and instance).  Either way the last
    messages are kept and every error of a failing FMI call quotes them.  An isolated
    block's worker sends each message to simwire as it is logged, shown there the same way.

    Life cycle.  The first run in a process extracts the archive into a temporary folder
    (members are checked first: no absolute paths, ``..``, links or special files) that
    later runs of the same archive bytes share (an isolated block's worker gets a fresh
    one of its own every run); each run loads the library for this platform, instantiates,
    sets start values, enters initialization mode (left at the first communication point
    or just before the first ``doStep``, see Initialization), and at the end, also after an
    error or Ctrl-C, terminates and frees every instance (a block started but never
    stopped is cleaned up when Python exits, and so are the extracted folders).  A non-OK status of any
    FMI call raises :class:`~simwire.errors.FMUError` naming the FMU, the function and the
    time, with the FMU's last log messages; results up to then are kept.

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
    #: an input nothing drives is never set, whichever the interface: it keeps its start
    #: value (what the compiler's open-input warning says)
    open_inputs_keep_start: ClassVar[bool] = True
    params = CoSimBlock.params + (
        Param("path", kind="file",
              doc="the .fmu file: next to the diagram, then along SIMWIRE_DATA_PATH"),
        Param("start", None, kind="any", doc="start values {variable: value} set before initialization"),
        Param("rename", None, kind="any",
              doc="port names {inputs: {variable: port}, outputs: {variable: port}}"),
        Param("instance_name", None, kind="string",
              doc="FMU instance name (default: the block's name; batch members add [b])"),
        Param("tolerance", None, doc="relative tolerance for the FMU's own solver (default: the FMU's)"),
        Param("log", False, kind="bool",
              doc="instantiate with loggingOn and show the FMU's log messages (terminal and the "
                  "Python logger simwire.fmu)"),
        Param("interface", None, kind="choice", choices=(INTERFACE_CS, INTERFACE_ME),
              doc="which interface of the FMU to use: co-simulation (the default when it has "
                  "one) or model-exchange (simwire's solver integrates the FMU's states)"),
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
        self._me = None  # the model-exchange instances (MEExchange), when interface is ME
        super().__init__(name, values, ctx=ctx, where=where, lines=lines)
        self.isolation = self._read_isolation(self.p.isolate, (lines or {}).get("isolate"))
        self.log = bool(self.p.log)
        self._read_fmu(lines or {})

    def enable_log(self) -> None:
        """Instantiate with ``loggingOn`` and show the FMU's messages from the next start on
        (``simwire run --fmu-log``; the diagram's ``log: true``)."""
        self.log = True
        if self._me is not None:  # model exchange starts when compiled: start again with logging
            self.stop()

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
        if self.interface == INTERFACE_ME:
            raise self.error(f"--isolate-fmus: FMU '{self.label}' is used through model exchange, which "
                             f"cannot run in a worker process (its derivatives are called at every "
                             f"solver stage); use interface: co-simulation to isolate it")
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
                             f"co-simulation and model-exchange FMUs", lines.get("path"))
        self.interface = self._choose_interface(md, where, lines)
        self.version = version
        if self.interface == INTERFACE_ME:
            self._as_model_exchange(md, lines)
        self._check_binary(archive, md, version, where, lines.get("path"))
        problems = self._build_ports(md, version)
        problems += self._check_start()
        if problems:
            raise DiagramError(problems)

    def _choose_interface(self, md, where, lines) -> str:
        """``interface:`` as asked, else co-simulation when the FMU has it, else model
        exchange; a DiagramError when the FMU has not the one asked for (or neither)."""
        has = {INTERFACE_CS: md.coSimulation is not None, INTERFACE_ME: md.modelExchange is not None}
        asked = self.p.interface
        if asked is None:
            asked = INTERFACE_CS if has[INTERFACE_CS] or not has[INTERFACE_ME] else INTERFACE_ME
        if has[asked]:
            return asked
        kinds = [k for k, ok in (("co-simulation", has[INTERFACE_CS]), ("model exchange", has[INTERFACE_ME]),
                                 ("scheduled execution", getattr(md, "scheduledExecution", None)))
                 if ok]
        listed = f"only {' and '.join(kinds)}" if kinds else "no interface at all"
        other = next((k for k in has if k != asked and has[k]), None)
        hint = (f"; use interface: {other}" if other else
                "; simwire imports co-simulation and model-exchange FMUs")
        raise self._fail(f"{where} has no {asked} interface (it has {listed}){hint}",
                         lines.get("interface") or lines.get("path"))

    @property
    def _attributes(self):
        """The model description's element of the chosen interface (modelIdentifier, ...)."""
        return self.md.modelExchange if self.interface == INTERFACE_ME else self.md.coSimulation

    def _as_model_exchange(self, md, lines) -> None:
        """Make this block a continuous block whose states are the FMU's continuous states
        (:mod:`simwire.fmus._fmi_me`)."""
        from simwire.block import State
        if self.isolation is not None:
            raise self._fail("isolate: a model-exchange FMU cannot run in a worker process (its "
                             "derivatives are called at every solver stage); use interface: "
                             "co-simulation or leave isolate out", lines.get("isolate"))
        if int(self.p.step_multiple) != 1:
            raise self._fail("step_multiple: a model-exchange FMU has no communication step (the "
                             "master's solver integrates it at every step); leave step_multiple out",
                             lines.get("step_multiple"))
        nx = int(md.numberOfContinuousStates)
        # instance attributes shadow the co-simulation class declarations the master reads
        self.kind = "continuous"
        self.states = (State("x", nx, doc="the FMU's continuous states"),) if nx else ()
        self.state_widths = {"x": nx} if nx else {}

    def _check_binary(self, archive, md, version, where, line) -> None:
        import fmpy
        platform = fmpy.platform if version == 2 else fmpy.platform_tuple
        wanted = f"binaries/{platform}/{self._attributes.modelIdentifier}{fmpy.sharedLibraryExtension}"
        if archive.has(wanted):
            return
        found = archive.platforms()
        has = f"it has binaries for: {', '.join(found)}" if found else "it has no binaries at all"
        hint = ("; it ships C sources: build a binary for this platform first, e.g. with FMPy's "
                f"command line: fmpy compile {self.label} (it needs CMake; in Python "
                "fmpy.build.build_platform_binary on the extracted FMU)" if "c-code" in found else "")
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
        self.input_vars = {port.name: var for port, var in zip(self.inputs, self.in_vars)}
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
        """``{output port: input ports}`` from the declared dependencies.

        FMI's default: an output whose ``ModelStructure`` entry has no ``dependencies``
        attribute (or that has no entry) depends on every input; ``dependencies=""``
        means none.
        """
        in_port = {id(v): p.name for v, p in zip(self.in_vars, self.inputs)}
        every = tuple(p.name for p in self.inputs)
        unknowns = {id(u.variable): u for u in md.outputs}
        feeds = {}
        for var, port in zip(self.out_vars, self.output_ports):
            unknown = unknowns.get(id(var))
            deps = unknown.dependencies if unknown is not None else None
            if deps is None:
                feeds[port.name] = every
                continue
            feeds[port.name] = tuple(dict.fromkeys(in_port[id(d)] for d in deps if id(d) in in_port))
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
                                   f"in its range ({info.min}..{info.max})")
        self._check_bounds(var, value, raw)
        return value.astype(dtype)

    def _check_bounds(self, var, value, raw) -> None:
        """DiagramError if ``value`` is outside the variable's declared ``min``/``max`` (its
        own, else its declared type's)."""
        declared = getattr(var, "declaredType", None)
        low = _bound(var, declared, "min")
        high = _bound(var, declared, "max")
        if low is None and high is None:
            return
        bad = [float(v) for v in value.reshape(-1)
               if (low is not None and v < low) or (high is not None and v > high)]
        if bad:
            span = f"[{_num(low) if low is not None else '-inf'}, {_num(high) if high is not None else 'inf'}]"
            shown = raw if not isinstance(raw, (list, tuple)) else _num(bad[0])
            raise DiagramError(f"FMU variable '{var.name}' ({var.type}) has min/max {span} in the "
                               f"model description of FMU '{self.label}'; {shown!r} is outside it"
                               + (f" (= {_num(bad[0])})" if str(shown) != _num(bad[0]) else ""))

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

    def member_start(self, b: int) -> list:
        """``[(variable, value)]``: the start values of member ``b``."""
        values = {var.name: (var, value) for var, value in self.start_values}
        for name, (var, members) in self._batch_start.items():
            values[name] = (var, members[b])
        return list(values.values())

    def prepare(self, p, batch: int) -> None:
        if batch > 1 and self._attributes.canBeInstantiatedOnlyOncePerProcess:
            raise self.error(f"FMU '{self.label}' can be instantiated only once per process, so it "
                             f"cannot run as a batch of {batch}")
        self._batch = batch

    # ------------------------------------------------------------------ run time
    def member_instance_name(self, b: int, batch: int) -> str:
        """The instance name of member ``b`` (``name[b]`` in a batch)."""
        base = self.p.instance_name or self.name
        return f"{base}[{b}]" if batch > 1 else base

    def member_tolerance(self, p, b):
        """Member ``b``'s ``tolerance`` parameter (None: not given)."""
        tol = p.tolerance
        if tol is None:
            return None
        return float(np.asarray(tol).reshape(-1)[b if np.size(tol) > 1 else 0])

    def _new_session(self, t0: float) -> "_Session":
        """Stop what runs, then a new session with the archive extracted into its folder."""
        self.stop()
        session = self._session = _Session()
        self._finalizer = weakref.finalize(self, session.close)  # also if stop() is never reached
        try:
            # in this process: extracted once and shared by later runs; an isolated block's
            # worker owns (and on a crash removes) a folder of its own
            if self.isolation is None:
                session.folder, session.owned = extract_shared(self.archive), False
            else:
                session.folder = extract(self.archive)
        except (ArchiveError, OSError) as exc:
            raise FMUError(f"cannot extract the archive: {exc}", fmu=self.label, function="extract",
                           time=t0) from None
        return session

    def start(self, t0, step, batch, p) -> None:
        """Extract the FMU, then instantiate and initialize one instance per batch member
        (in this process, or in a worker process when the block is isolated)."""
        session = self._new_session(t0)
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
        inputs = [(i, self.input_vars[n].name, self.port(n, "in").width) for i, n in enumerate(wired)]
        return Plan(
            version=self.version, fmu=self.label, where=f"block '{self.name}'",
            instances=tuple(self.member_instance_name(b, batch) for b in range(batch)),
            tolerances=tuple(self.member_tolerance(p, b) for b in range(batch)),
            starts=tuple(tuple((var.name, value) for var, value in self.member_start(b))
                         for b in range(batch)),
            early=tuple(x for x in inputs if wired[x[0]] in needed),
            late=tuple(x for x in inputs if wired[x[0]] not in needed),
            outputs=tuple((var.name, port.width) for var, port in zip(self.out_vars, self.output_ports)),
            t0=float(t0), step=float(step), block=self.name, log=self.log,
            ports=tuple((self.input_vars[n].name, n) for n in wired))

    def outputs(self, t, x, u, p):
        if self.interface == INTERFACE_ME:
            return self._me_exchange().outputs(t, x, u, False)
        return self._exchange.outputs(t, u)

    def step_outputs(self, t, x, u, p):
        """At an accepted step a model-exchange FMU also completes its integrator step
        and handles its events (:meth:`simwire.block.Block.step_outputs`)."""
        if self.interface == INTERFACE_ME:
            return self._me_exchange().outputs(t, x, u, True)
        return self._exchange.outputs(t, u)

    # ------------------------------------------------------------------ model exchange
    def initial_state(self, p, batch: int):
        """Model exchange: instantiate and initialize one instance per member; their
        ``getContinuousStates`` (co-simulation: no states)."""
        if self.interface != INTERFACE_ME:
            return super().initial_state(p, batch)
        return self._start_me(p, batch)

    def _start_me(self, p, batch: int):
        t0 = float(getattr(self, "t0", 0.0))
        session = self._new_session(t0)
        session.exchange = self._me = MEExchange(self, session.folder, batch, p)
        return self._me.start(t0)

    def _me_exchange(self) -> MEExchange:
        if self._me is None:  # driven without a master (tests): start as the master would
            self._start_me(self.p, getattr(self, "_batch", 1))
        return self._me

    def derivatives(self, t, x, u, p):
        """Model exchange: the FMU's state derivatives at ``(t, x, u)``, per member."""
        return self._me_exchange().derivatives(t, x, u)

    @property
    def events(self) -> list:
        """Model exchange: ``(time, member, why)`` of every event handled at a step's end
        in the current run (why: ``time``, ``state`` or ``step``)."""
        return list(self._me.events) if self._me is not None else []

    def native_obstacle(self):
        if self.interface == INTERFACE_ME:
            return NATIVE_OBSTACLE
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
                          units=units, unit_width=_fmi_native.unit_width(layout, self.version))

    def pending_termination(self):
        """The :class:`~simwire.errors.SimulationTerminated` of an instance that asked, in
        the last step of a run, to end the simulation (the master ends the run as
        terminated, not completed), or None."""
        return self._exchange.pending_termination() if self._exchange is not None else None

    def save_state(self):
        """Every instance's FMU state and the exchange's own values, for a snapshot of
        the stepping API (:meth:`simwire.master.ModelState.copy`); restore it with
        :meth:`restore_state`.  Raises :class:`~simwire.errors.FMUError` naming the block
        and ``canGetAndSetFMUstate`` when the FMU cannot get and set its state."""
        return self._exchange.save_state()

    def restore_state(self, saved) -> None:
        """Put every instance back to ``saved`` (from :meth:`save_state` of this start)."""
        self._exchange.restore_state(saved)

    def update(self, t, x, u, p) -> None:
        """Set this instant's other inputs and advance every instance from ``t`` to ``t + H``."""
        self._exchange.update(t, u)

    def stop(self) -> None:
        """Terminate and free every instance (stop the worker), delete the extracted folder."""
        session, self._session, self._exchange, self._me = self._session, None, None, None
        if session is not None:
            session.close()
        if self._finalizer is not None:  # kept until closed: it finishes an interrupted close
            self._finalizer.detach()
            self._finalizer = None


def log_fmus(model):
    """Instantiate every FMU block of a compiled model with ``loggingOn`` and show the
    FMUs' messages (what ``simwire run --fmu-log`` does; the diagram's ``log: true``).

    Parameters
    ----------
    model : simwire.master.Model

    Returns
    -------
    simwire.master.Model
        The same model, for chaining.
    """
    for blk in fmu_blocks(model):
        blk.enable_log()
    return model


def fmu_blocks(model) -> list:
    """The FMU blocks of a compiled model, each once (those of its graph and its own).

    Parameters
    ----------
    model : simwire.master.Model

    Returns
    -------
    list of FMUBlock
    """
    blocks = {id(b): b for b in [*model.graph.blocks.values(), *model.blocks.values()]}
    return [blk for blk in blocks.values() if isinstance(blk, FMUBlock)]
