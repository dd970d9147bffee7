"""The block model: ports, parameters and states declared as class data.

A block type is one small class.  Its interface is class data — :class:`Port`,
:class:`Param` and :class:`State` tuples — copied per instance and enforced when a diagram
is compiled: unknown parameter names and missing required ones are errors.  Blocks are pure
functions of ``(t, x, u, p)``; the master owns state and time.

Signals are numpy arrays of shape ``(batch, width)``.  A block may return arrays with a
batch dimension of 1 when an output does not vary across the population; consumers always
broadcast.  Parameters that vary across the population carry the batch axis as their
first axis (a scalar becomes shape ``(batch, 1)``, a vector ``(batch, n)``, a matrix
``(batch, m, n)``); the others keep their plain shape and broadcast.

Kinds of block
--------------
``static``      outputs only (sources, math); evaluated at every solver stage.
``continuous``  ``outputs(t, x, u, p)`` and ``derivatives(t, x, u, p)``; the master
                integrates all continuous states together as one ODE.
``discrete``    ``outputs(t, x, u, p)`` and ``update(t, x, u, p)`` on sample hits
                ``offset + k * sample_time``; outputs are held between hits.
``cosim``       a co-simulation unit (FMU) exchanging values at communication points;
                see :class:`CoSimBlock`.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from .errors import DiagramError, ExpressionError, Location, Problem
from .expr import evaluate, to_float


class _Required:
    def __repr__(self):
        return "required"


REQUIRED = _Required()

NUMERIC_KINDS = ("scalar", "vector", "matrix", "array")
KINDS = NUMERIC_KINDS + ("int", "bool", "string", "choice", "time", "file", "any")


@dataclass(frozen=True)
class Port:
    """An input or output port.

    Parameters
    ----------
    name : str
        Port name (``in``/``out`` for single-port blocks, ``in1``, ``in2``, ... numbered).
    width : int, str or None
        Fixed width, the name of an ``int`` parameter holding it, or None to inherit it
        from the inputs (see :meth:`Block.configure`).
    unit : str, optional
        Physical unit; connected ports whose units are both declared must agree.
    doc : str
        One line for ``simwire blocks``.
    optional : bool
        An input that may stay undriven (it then reads zeros).
    aliases : tuple of str
        Other names the port answers to in ``connect`` (``pd.torque`` for ``pd.out``).
    """

    name: str
    width: int | str | None = 1
    unit: str | None = None
    doc: str = ""
    optional: bool = False
    aliases: tuple = ()


@dataclass(frozen=True)
class Param:
    """A block parameter with kind, default, unit and documentation.

    ``kind`` is one of ``scalar``, ``vector``, ``matrix``, ``array`` (numeric, can vary
    across a batch), ``int``, ``bool``, ``string``, ``choice`` (one of ``choices``),
    ``time`` (a positive time kept exact when rational, e.g. a sample time), ``file``
    (a data file resolved next to the diagram, then along ``SIMWIRE_DATA_PATH``) or
    ``any`` (a raw YAML value checked by the block).
    """

    name: str
    default: Any = REQUIRED
    unit: str | None = None
    doc: str = ""
    kind: str = "scalar"
    choices: tuple = ()
    #: a ``file`` that holds user data (a table): it must lie next to the diagram or
    #: in a ``SIMWIRE_DATA_PATH`` folder (:func:`simwire.datafile.resolve_data_file`)
    confined: bool = False

    def __post_init__(self):
        if self.kind not in KINDS:
            raise TypeError(f"Param {self.name!r}: unknown kind {self.kind!r}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    @property
    def batchable(self) -> bool:
        return self.kind in NUMERIC_KINDS


@dataclass(frozen=True)
class State:
    """A named (continuous or discrete) state vector of a block.

    ``width`` is an int, or None when the block computes it in :meth:`Block.configure`.
    """

    name: str
    width: int | None = 1
    unit: str | None = None
    doc: str = ""


class Params(SimpleNamespace):
    """Parameter values of one block instance, by attribute (``p.kp``).

    ``batched`` names the parameters that carry a leading batch axis.
    """

    def __init__(self, **values):
        super().__init__(**values)
        self.batched = set()


@dataclass
class Context:
    """What converting parameter values needs: diagram parameters and where files live."""

    names: dict = field(default_factory=dict)
    base_dir: Path | None = None
    file: str | None = None


# ----------------------------------------------------------------------------- registry
_REGISTRY: dict[str, type] = {}


class Block:
    """Base class of every block type.  Subclasses set ``type_name`` to register."""

    type_name: ClassVar[str] = ""
    kind: ClassVar[str] = "static"
    inputs: ClassVar[tuple] = ()
    #: output port declarations (not ``outputs``: that name is the run-time method)
    output_ports: ClassVar[tuple] = ()
    params: ClassVar[tuple] = ()
    states: ClassVar[tuple] = ()
    #: True: every output depends on every input at the same instant; False: none does;
    #: or a dict ``{output: (inputs...)}``.
    feedthrough: ClassVar[Any] = True
    #: accepts inputs under any name wired to it (``sink.recorder``)
    variadic_inputs: ClassVar[bool] = False
    #: the master records the signals wired to it as ``block.input`` columns of the
    #: result, instead of calling it (``sink.recorder``, ``sink.to_file``); no outputs
    records: ClassVar[bool] = False
    #: a nonzero (or NaN) element of its input ends a run normally, at that step
    #: (``sink.stop``): the master checks it after each step's recording, instead of
    #: calling the block; no outputs
    stops_run: ClassVar[bool] = False
    #: the block locates events between steps (crossings, switches): ``(kind, count
    #: output, time output)``, e.g. ``("crossing", "count", "time")`` -- ``count`` the
    #: number of events so far, ``time`` the instant of the last one.  :meth:`Model.run
    #: <simwire.master.Model.run>` records both (hidden: no result columns) and lists
    #: every event as ``{"block", "kind", "member", "time"}`` in ``result.meta["events"]``
    #: (:mod:`simwire.events`); None (the default): no events
    event_outputs: ClassVar[Any] = None
    #: outputs that never change (no time, input or state dependence): the Python master
    #: computes them once, at the first step (Simulink's constant sample time)
    constant: ClassVar[bool] = False
    #: inputs left unconnected keep the block's start values instead of reading 0
    #: (model-exchange FMUs; co-simulation units always do)
    open_inputs_keep_start: ClassVar[bool] = False
    #: ``[(owner name, slice of this block's states), ...]`` when the states belong to
    #: several diagram blocks (a fused linear group: one entry per member block); None:
    #: the block owns all of its states
    member_states: ClassVar[Any] = None
    #: made by simwire itself, not for diagrams written by hand (the input of an exported
    #: FMU): ``simwire blocks`` lists it only with ``--all``
    internal: ClassVar[bool] = False
    #: whether :meth:`transition` gives the block's whole step as matrices (a fused linear
    #: group), so that the master may apply the step in that form
    matrix_step: ClassVar[bool] = False
    #: the master step ``h`` in s (a float), set on every instance by the compiler before
    #: :meth:`configure_states` and :meth:`prepare` (by :meth:`bind`'s ``step`` for a
    #: block bound alone); None when there is none (a diagram without ``time.step``).  A
    #: discrete block whose ``sample_time`` defaults to the master step reads it there
    #: (``linear.transport_delay``, which sizes its buffer with it)
    master_step: float | None = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # copy the declarations so that a subclass editing them never touches its parent
        for attr in ("inputs", "output_ports", "params", "states"):
            setattr(cls, attr, tuple(getattr(cls, attr)))
        name = cls.__dict__.get("type_name")
        if name:
            _check_hooks(cls)
            other = _REGISTRY.get(name)
            if other is not None and other.__qualname__ != cls.__qualname__:
                raise TypeError(f"block type {name!r} is defined twice "
                                f"({other.__module__}.{other.__qualname__} and {cls.__module__}.{cls.__qualname__})")
            _REGISTRY[name] = cls

    # ------------------------------------------------------------------ construction
    def __init__(self, name: str, values: dict | None = None, *, ctx: Context | None = None,
                 where: Location | None = None, lines: dict | None = None):
        """Create an instance from raw diagram values.

        Raises
        ------
        DiagramError
            With every problem found in ``values`` (unknown, missing, malformed).
        """
        self.name = name
        self.where = where or Location(block=name)
        self.ctx = ctx or Context()
        values = dict(values or {})
        lines = lines or {}
        problems: list[Problem] = []
        declared = {prm.name: prm for prm in self.params}
        converted = {}
        for key in values:
            if key not in declared:
                problems.append(self._problem(
                    f"unknown parameter '{key}' for {self.type_name}; known: "
                    f"{', '.join(declared) or '(none)'}", lines.get(key)))
        for prm in self.params:
            if prm.name in values:
                try:
                    converted[prm.name] = self.convert(prm, values[prm.name])
                except (ExpressionError, DiagramError) as exc:
                    msgs = exc.problems if isinstance(exc, DiagramError) else [exc]
                    for m in msgs:
                        text = m.message if isinstance(m, Problem) else str(m)
                        problems.append(self._problem(f"parameter '{prm.name}': {text}", lines.get(prm.name)))
            elif prm.required:
                problems.append(self._problem(f"missing required parameter '{prm.name}' for {self.type_name}"))
            else:
                converted[prm.name] = self.convert(prm, prm.default) if prm.default is not None else None
        if problems:
            raise DiagramError(problems)
        #: the parameters given a value (by the diagram, or by the block for the diagram:
        #: an expression block's ``params:``), not left at their defaults
        self.given = frozenset(values)
        self.p = Params(**converted)
        self.in_widths: dict[str, int] = {}
        self.out_widths: dict[str, int] = {}
        self.state_widths: dict[str, int] = {s.name: s.width for s in self.states}
        try:
            self.validate(self.p)
        except DiagramError as exc:
            w = self.where
            raise DiagramError([Problem(p.message, Location(w.file, p.where.line or w.line, self.name,
                                                            p.where.port)) for p in exc.problems]) from None

    def _problem(self, message, line=None):
        w = self.where
        return Problem(message, Location(w.file, line or w.line, self.name))

    def error(self, message, port=None):
        """A :class:`DiagramError` located at this block (for use in hooks)."""
        w = self.where
        return DiagramError(Problem(message, Location(w.file, w.line, self.name, port)))

    def convert(self, prm: Param, raw):
        """Convert one raw YAML value to the parameter's kind."""
        kind = prm.kind
        if kind in NUMERIC_KINDS:
            value = evaluate(raw, self.ctx.names)
            arr = to_float(value)
            arr = np.asarray(arr, dtype=float)
            if kind == "scalar":
                if arr.ndim != 0:
                    raise DiagramError(f"expected a number, got an array of shape {arr.shape}")
                return float(arr)
            if kind == "vector":
                if arr.ndim > 1:
                    raise DiagramError(f"expected a vector, got an array of shape {arr.shape}")
                return np.atleast_1d(arr)
            if kind == "matrix":
                if arr.ndim > 2:
                    raise DiagramError(f"expected a matrix, got an array of shape {arr.shape}")
                return np.atleast_2d(arr)
            return arr
        if kind == "int":
            value = evaluate(raw, self.ctx.names)
            if isinstance(value, list) or float(value) != int(float(value)):
                raise DiagramError(f"expected a whole number, got {raw!r}")
            return int(float(value))
        if kind == "time":
            value = evaluate(raw, self.ctx.names)
            if isinstance(value, list):
                raise DiagramError("expected a time, got a list")
            if not (float(value) >= 0) or not np.isfinite(float(value)):
                raise DiagramError(f"expected a non-negative time, got {raw!r}")
            return value
        if kind == "bool":
            if isinstance(raw, bool):
                return raw
            raise DiagramError(f"expected true or false, got {raw!r}")
        if kind in ("string", "file"):
            if not isinstance(raw, (str, int, float)) or isinstance(raw, bool):
                raise DiagramError(f"expected a string, got {raw!r}")
            return self.resolve_file(str(raw), confine=prm.confined) if kind == "file" else str(raw)
        if kind == "choice":
            if raw not in prm.choices:
                raise DiagramError(f"expected one of {', '.join(map(str, prm.choices))}, got {raw!r}")
            return raw
        return raw

    def set_batched(self, name: str, raw_values) -> None:
        """Give parameter ``name`` one value per batch member (raw values as in YAML).

        Members are converted like single values and stacked along a leading batch axis;
        scalar members become shape ``(batch, 1)`` so that they broadcast over a width.

        Raises
        ------
        DiagramError
            For an unknown or non-numeric parameter, or a member that does not convert.
        """
        prm = next((q for q in self.params if q.name == name), None)
        if prm is None:
            raise self.error(f"{self.type_name} has no parameter '{name}' "
                             f"(known: {', '.join(q.name for q in self.params)})")
        if not prm.batchable:
            raise self.error(f"parameter '{name}' is a {prm.kind} and cannot vary across a batch")
        try:
            stacked = np.stack([np.asarray(self.convert(prm, v), dtype=float) for v in raw_values])
        except ValueError as exc:  # members of different shapes
            raise self.error(f"batch values of '{name}' do not stack: {exc}") from None
        if stacked.ndim == 1:
            stacked = stacked.reshape(len(raw_values), 1)
        setattr(self.p, name, stacked)
        self.p.batched.add(name)

    def resolve_file(self, name: str, confine: bool = False) -> Path:
        """Find a file next to the diagram, then along ``SIMWIRE_DATA_PATH``; ``confine``
        refuses one outside those folders (data tables; FMUs and models may be anywhere).
        A block made in Python, with no diagram file, takes the path it is given."""
        from .datafile import resolve_data_file
        base = self.ctx.base_dir
        return resolve_data_file(name, base, confine=confine and base is not None)

    # ------------------------------------------------------------------ compile hooks
    def validate(self, p: Params) -> None:
        """Check parameter values together; raise ``self.error(...)`` on a problem."""

    def input_names(self) -> list[str]:
        if self.variadic_inputs:
            return list(getattr(self, "_wired_inputs", ()))
        return [port.name for port in self.inputs]

    def set_inputs(self, names) -> None:
        """For ``variadic_inputs`` blocks: the input names wired to this block, in order."""
        self._wired_inputs = list(names)

    def output_names(self) -> list[str]:
        return [port.name for port in self.output_ports]

    def port(self, name: str, direction: str) -> Port | None:
        """The declared port called ``name`` (or answering to it as an alias)."""
        for port in (self.inputs if direction == "in" else self.output_ports):
            if port.name == name or name in port.aliases:
                return port
        return None

    def canonical_port(self, name: str, direction: str) -> str | None:
        """The port's own name for ``name`` (resolving aliases), or None if unknown."""
        names = self.input_names() if direction == "in" else self.output_names()
        if name in names:
            return name
        port = self.port(name, direction)
        if port is not None and port.name in names:
            return port.name
        if direction == "in" and self.variadic_inputs:
            return name
        return None

    def bind(self, in_widths: dict, batch: int = 1, step: float | None = None) -> None:
        """Fix port and state widths for known input widths and prepare parameters.

        The compiler does this for every block; tests use it to drive one block alone.
        ``step``: the master step (:attr:`master_step`), for a block whose sample time
        defaults to it (None keeps the one set, if any).
        """
        if step is not None:
            self.master_step = float(step)
        self.in_widths = dict(in_widths)
        out = self.configure(dict(in_widths))
        self.out_widths = {k: (v if v is not None else self.default_width(k)) for k, v in out.items()}
        messages = self.check_widths(self.in_widths)
        if messages:
            raise DiagramError([Problem(m, Location(self.where.file, self.where.line, self.name, port))
                                for port, m in messages])
        self.configure_states()
        self.prepare(self.p, batch)

    def _declared_width(self, port: Port | None):
        if port is None or port.width is None:
            return None
        if isinstance(port.width, str):
            return int(getattr(self.p, port.width))
        return int(port.width)

    def configure(self, in_widths: dict) -> dict:
        """Infer output widths from known input widths.

        Parameters
        ----------
        in_widths : dict
            Width of each input port, None where not known yet.

        Returns
        -------
        dict
            Width of each output port, None where it cannot be told yet.  The default:
            declared widths are used as they are; an inherited width (``width=None``) is
            the common width of the inherited inputs, where a width of 1 broadcasts.
        """
        inherited = [w for name, w in in_widths.items()
                     if w is not None and self._declared_width(self.port(name, "in")) is None]
        common = max(inherited) if inherited else None
        out = {}
        for name in self.output_names():
            declared = self._declared_width(self.port(name, "out"))
            out[name] = declared if declared is not None else common
        return out

    def check_widths(self, in_widths: dict) -> list[tuple]:
        """``(port or None, message)`` for inputs whose width does not fit (all known by then)."""
        messages = []
        inherited = {}
        for name, w in in_widths.items():
            declared = self._declared_width(self.port(name, "in"))
            if declared is not None and w != declared:
                messages.append((name, f"width mismatch: input '{name}' expects width {declared}, "
                                       f"but is driven by a signal of width {w}"))
            elif declared is None and not self.variadic_inputs:
                inherited[name] = w
        widths = {w for w in inherited.values() if w != 1}
        if len(widths) > 1:
            detail = ", ".join(f"{n}={w}" for n, w in inherited.items())
            messages.append((None, f"width mismatch between inputs ({detail})"))
        return messages

    def default_width(self, output: str) -> int:
        """Width to assume for an output that nothing else determines (loops)."""
        return 1

    def configure_states(self) -> None:
        """Set ``self.state_widths`` once port widths are known (default: declared)."""

    @property
    def n_states(self) -> int:
        return int(sum(self.state_widths.values()))

    def feeds(self) -> dict:
        """Which inputs each output depends on at the same instant."""
        ins = self.input_names()
        if self.feedthrough is True:
            return {o: set(ins) for o in self.output_names()}
        if self.feedthrough is False:
            return {o: set() for o in self.output_names()}
        return {o: set(self.feedthrough.get(o, ())) for o in self.output_names()}

    def state_space(self, p: Params):
        """``(A, B, C, D)`` over all inputs and outputs stacked in declared order, or None.

        Used by linear fusion: :meth:`linear_model` where :meth:`is_linear` says it is exact
        for these parameters.
        """
        if not self.is_linear(p):
            return None
        return self.linear_model(p)

    def linear_model(self, p: Params):
        """``(A, B, C, D)`` of ``x' = A x + B u``, ``y = C x + D u`` over the declared inputs
        and outputs (batched parameters add a leading axis), or None (the default): the
        block is not linear and linear fusion leaves it alone."""
        return None

    def is_linear(self, p: Params) -> bool:
        """Whether :meth:`linear_model` is exact for these parameters (default True; a
        saturating block is linear only while its limits are infinite)."""
        return True

    def transition(self, h: float, solver: str):
        """``(Phi, [(c, [G per input]), ...])`` of the step ``x+ = Phi x + sum_c G_c
        u(t + c h)`` applied as matrices; defined by the fused linear group
        (:class:`simwire.fusion.FusedLinear`), which the master collapses a diagram's
        step into when it holds every state."""
        raise NotImplementedError(f"{self.type_name or type(self).__name__} has no matrix form of its step")

    def prepare(self, p: Params, batch: int) -> None:
        """Add derived, possibly batched, quantities to ``p`` (matrices, tables)."""

    def initial_state(self, p: Params, batch: int):
        """Initial state, broadcastable to ``(batch, n_states)``."""
        return np.zeros((1, self.n_states))

    # ------------------------------------------------------------------ run time
    def outputs(self, t, x, u, p):
        """Return a sequence of output arrays, one per output port, in declared order."""
        raise NotImplementedError

    def step_outputs(self, t, x, u, p):
        """The outputs at an accepted step: the master's output pass on the step grid
        calls this, its solver stages and off-grid passes call :meth:`outputs`.

        The default is :meth:`outputs`.  A block that acts on accepted steps overrides it
        (a model-exchange FMU completes its integrator step and handles events there).
        """
        return self.outputs(t, x, u, p)

    def derivatives(self, t, x, u, p):
        raise NotImplementedError

    def update(self, t, x, u, p):
        raise NotImplementedError

    def native(self, p: Params, batch: int):
        """C for the native engine (:class:`simwire.native.NativeCode`), or None (the
        default): a diagram runs natively only when every block returns code here."""
        return None

    def finish(self, result, out_dir) -> None:
        """Called once when :meth:`simwire.master.Model.run` ends (completed, stopped or
        failed) with the run's :class:`~simwire.results.Result` and output folder (None
        without one); nothing by default.  A sink that writes a file of its own
        (``sink.to_file``) writes it here, from the columns the master recorded for it.

        Raises
        ------
        OSError
            The file could not be written (the run reports it as a write error).
        """

    def native_obstacle(self) -> str | None:
        """Why :meth:`native` gives no C for this instance, said after the block's name
        (None: the block type has none, "has no C implementation")."""
        return None

    # ------------------------------------------------------------------ docs
    @classmethod
    def summary(cls) -> str:
        doc = inspect.getdoc(cls) or ""
        return doc.strip().splitlines()[0] if doc.strip() else ""

    def __repr__(self):
        return f"<{type(self).__name__} {self.name!r} ({self.type_name})>"


class DiscreteBlock(Block):
    """Base of blocks updated on sample hits ``offset + k * sample_time``."""

    kind: ClassVar[str] = "discrete"
    params = (Param("sample_time", unit="s", kind="time", doc="sample period"),
              Param("offset", 0, unit="s", kind="time", doc="time of the first sample hit"))


class CoSimBlock(Block):
    """Seam for co-simulation units (FMUs) exchanging values at communication points.

    The master calls :meth:`start` once before the run with the batch size, then at each
    communication point ``t``: :meth:`outputs` (inputs of this instant already set, so
    declared feedthrough is honoured in the Gauss-Seidel order), and :meth:`update`,
    which must advance the unit from ``t`` to ``t + communication_step``.  :meth:`stop`
    is always called, also after errors and Ctrl-C.  Unlike native blocks these hold
    their state inside the unit; ``x`` is unused.
    """

    kind: ClassVar[str] = "cosim"
    feedthrough: ClassVar[Any] = False
    params = (Param("step_multiple", 1, kind="int",
                    doc="communication step as an integer multiple of the master step"),)

    def start(self, t0: float, step: float, batch: int, p: Params) -> None:
        """Set up one unit per batch member; ``step`` is the communication step in s."""

    def stop(self) -> None:
        pass


#: the kinds of block the master knows (:attr:`Block.kind`)
BLOCK_KINDS = ("static", "continuous", "discrete", "cosim")


def _check_hooks(cls) -> None:
    """A registered block type defines the hooks its kind calls (checked when the class is
    made, so a third-party block fails at import, not in the middle of a run)."""
    kind = cls.__dict__.get("kind", getattr(cls, "kind", None))
    if isinstance(kind, str) and kind not in BLOCK_KINDS:
        raise TypeError(f"block type {cls.type_name!r} ({cls.__qualname__}): kind {kind!r} is not one of "
                        f"{', '.join(BLOCK_KINDS)}")
    needs = [("outputs", True), ("derivatives", kind == "continuous" and bool(cls.states)),
             ("update", kind in ("discrete", "cosim"))]
    missing = [hook for hook, needed in needs if needed and getattr(cls, hook) is getattr(Block, hook)]
    if missing:
        raise TypeError(f"block type {cls.type_name!r} ({cls.__qualname__}, kind {kind!r}) does not define "
                        f"{', '.join(missing)}")


def registry() -> dict[str, type]:
    """All registered block types by name (built-ins and entry points)."""
    from . import library
    library.load_all()
    return dict(_REGISTRY)


def block_class(type_name: str) -> type | None:
    from . import library
    library.load_all()
    return _REGISTRY.get(type_name)
