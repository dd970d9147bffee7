"""Diagram files: loading, overrides and flattening of sub-diagrams.

A diagram file has ``name``, ``description``, ``time``, ``parameters``, ``blocks`` and
``connect``; a file meant to be used as a sub-diagram also declares ``inputs`` and
``outputs`` (exposed ports mapped to inner ``block.port``).  :func:`load_diagram` returns
a flat :class:`Diagram`: sub-diagram blocks are replaced by their inner blocks, named
``outer/inner``.  Every problem is collected with its file:line and reported together.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from fractions import Fraction
from importlib import resources
from pathlib import Path

from .block import Context
from .datafile import data_value
from .errors import DiagramError, ExpressionError, Location, Problem
from .expr import evaluate, suggest
from .yamlio import LocDict, LocList, load_file

TOP_KEYS = ("name", "description", "time", "parameters", "blocks", "connect", "inputs",
            "outputs", "options")
TIME_KEYS = ("start", "stop", "step", "solver")
#: the ``time`` keys a top diagram must give
TIME_REQUIRED = ("stop", "step")
SOLVERS = ("rk4", "euler", "heun", "expm")
#: the diagram's ``options``: name -> allowed values (for a number: what it must be)
OPTIONS = {"fuse_linear": (True, False), "engine": ("auto", "python", "native"),
           "flush_subnormals": (False, True),
           # algebraic loops (simwire.loops): a compile error, or solved at every output pass
           "algebraic_loops": ("error", "solve"),
           "algebraic_tol": "a number > 0", "algebraic_max_iter": "a whole number >= 1"}
#: the number options of :data:`OPTIONS` that must be whole
WHOLE_OPTIONS = ("algebraic_max_iter",)
#: the block ``type`` that includes another diagram file, and the key naming that file
SUBDIAGRAM_TYPE = "diagram"
SUBDIAGRAM_FILE = "file"


def _option_number(value, whole=False) -> bool:
    """Whether an option's ``value`` is a finite number > 0 (a whole one >= 1 if ``whole``);
    YAML reads ``1e-10`` as text, so numeric text counts."""
    if isinstance(value, bool):
        return False
    try:
        number = float(value)
    except (TypeError, ValueError):
        return False
    if not (math.isfinite(number) and number > 0):
        return False
    return not whole or (number >= 1 and number.is_integer())


NAME_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_BLOCK_REF = re.compile(r"([A-Za-z_][A-Za-z0-9_/]*)\.")
ENDPOINT_PATTERN = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_/]*)(?:\.([A-Za-z_][A-Za-z0-9_]*))?\s*$")


@dataclass
class BlockSpec:
    """One block as written in a diagram (raw values, not yet checked by its class)."""

    name: str
    type: str
    values: dict
    lines: dict
    where: Location
    ctx: Context
    #: parameters whose value came from an override (``--set``), with the override key
    overridden: dict = field(default_factory=dict)


@dataclass
class Wire:
    """A connection ``src block.port -> dst block.port``; a port of None means 'the only one'.

    ``src_via`` / ``dst_via`` locate the exposed port (``outputs:`` / ``inputs:`` line of
    a sub-diagram) through which an endpoint was reached, so that a bad inner port is
    reported where it is written.
    """

    src: tuple
    dst: tuple
    where: Location
    src_via: Location | None = None
    dst_via: Location | None = None

    def text(self) -> str:
        return f"{_fmt(self.src)} -> {_fmt(self.dst)}"


def _fmt(endpoint):
    block, port = endpoint
    return f"{block}.{port}" if port else block


@dataclass
class TimeSpec:
    """The ``time`` section: start, stop and step (exact Fractions where the text is).

    ``lines`` gives the file line of each key written in the file (the ``time:`` line
    for keys it lacks) and ``set_keys`` the keys that came from ``--set``, so that the
    compiler can locate a horizon problem where the user wrote it.
    """

    start: object = Fraction(0)
    stop: object = None
    step: object = None
    solver: str = "rk4"
    lines: dict = field(default_factory=dict)
    set_keys: frozenset = frozenset()


@dataclass
class Diagram:
    """A loaded, flattened diagram."""

    name: str
    file: str | None
    description: str = ""
    time: TimeSpec = field(default_factory=TimeSpec)
    parameters: dict = field(default_factory=dict)
    blocks: dict = field(default_factory=dict)
    wires: list = field(default_factory=list)
    inputs: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    sources: list = field(default_factory=list)
    overrides: dict = field(default_factory=dict)
    #: inputs ``(block, port)`` wired from an endpoint that was reported as bad (a missing
    #: or broken sub-diagram output): driven in intent, so not "not connected"
    dangling: set = field(default_factory=set)
    #: blocks (``name``) and sub-diagram instances (``name/``) that may have lost an
    #: incoming connection to a reported problem (a connection line that does not parse, a
    #: bad exposed input): their open inputs are not reported as "not connected"
    unsure: set = field(default_factory=set)

    @property
    def hash(self) -> str:
        """sha256 over every file's text and the overrides: identifies the exact input."""
        digest = hashlib.sha256()
        for path in self.sources:
            digest.update(Path(path).read_bytes())
        digest.update(json.dumps(self.overrides, sort_keys=True, default=str).encode())
        return digest.hexdigest()


def _is_file(path) -> bool:
    """``Path.is_file`` that answers False for names the OS cannot even look up."""
    try:
        return Path(path).is_file()
    except (OSError, ValueError):
        return False


def find_diagram(name) -> Path:
    """A diagram path as given, or a diagram shipped with simwire (``motor_pid``)."""
    path = Path(name)
    if _is_file(path):
        return path
    try:
        shipped = resources.files("simwire.diagrams")
        for candidate in (str(name), f"{name}.yaml"):
            item = shipped / candidate
            if _is_file(str(item)):
                return Path(str(item))
    except (ModuleNotFoundError, OSError, ValueError):
        pass
    return path


def shipped_diagrams() -> list[str]:
    """Names of the diagrams shipped with simwire, sorted.

    Returns
    -------
    list of str
        ``["bldc_adaptive", ..., "examples/expr", ..., "motor_pid", ...]``: what
        ``simwire run NAME`` accepts (the examples of the block library under ``examples/``).
    """
    try:
        folder = resources.files("simwire.diagrams")
        names = [item.name[:-5] for item in folder.iterdir() if item.name.endswith(".yaml")]
        examples = folder / "examples"
        if examples.is_dir():
            names += [f"examples/{item.name[:-5]}" for item in examples.iterdir() if item.name.endswith(".yaml")]
        return sorted(names)
    except (ModuleNotFoundError, OSError, ValueError):
        return []


def _not_found(path: Path) -> str:
    """'diagram file not found', with the close names among the shipped diagrams and the
    files next to it (``motor_pd`` -> motor_pid), since a typo is the usual cause."""
    shipped = shipped_diagrams()
    try:  # files in the folder named, when it is not the current one
        siblings = sorted(p.stem for p in path.parent.glob("*.yaml")) if str(path.parent) != "." else []
    except (OSError, ValueError):
        siblings = []
    stem = path.name[:-5] if path.name.endswith(".yaml") else path.name
    close = difflib.get_close_matches(stem, shipped, n=3, cutoff=0.7)
    close += [str(path.parent / f"{s}.yaml") for s in difflib.get_close_matches(stem, siblings, n=3, cutoff=0.7)
              if s not in close]
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return (f"diagram file not found (neither a file nor a shipped diagram){hint} "
            f"(shipped: {_names(shipped)})")


def overrides_argument(overrides, legacy, function: str):
    """The overrides a public function was given: ``overrides=``, or the deprecated
    ``set=`` (``legacy``) with a DeprecationWarning; both at once is a TypeError."""
    if legacy is None:
        return overrides
    if overrides is not None:
        raise TypeError(f"{function}() got both overrides= and set=: pass overrides= only "
                        "(set= is its deprecated name)")
    import warnings
    warnings.warn(f"{function}(set=...) is deprecated: use overrides=... (the name simwire.load uses)",
                  DeprecationWarning, stacklevel=3)
    return legacy


def load_diagram(path, overrides: dict | None = None) -> Diagram:
    """Load a diagram file, apply overrides and flatten sub-diagrams.

    Parameters
    ----------
    path : str or Path
        The YAML file, or the name of a diagram shipped with simwire.
    overrides : dict, optional
        ``{"block.param": value, "time.stop": value, "PARAM": value}``, values as YAML
        would give them (numbers, expression strings, lists).  Keys with ``/`` reach into
        sub-diagrams: ``"sub/inner.k"``, ``"sub/PARAM"``.

    Raises
    ------
    DiagramError
        Listing every problem with its file:line.  When the file itself has problems,
        the blocks that could be read are checked too (unknown types, parameters and
        expressions), so that one run lists as much as possible.
    """
    loader = _Loader()
    overrides = loader.clean_overrides(overrides, str(path))
    diagram = loader.load(find_diagram(path), overrides, prefix="", top=True)
    diagram.unsure = loader.unsure
    diagram.inputs = {n: v for n, v in diagram.inputs.items() if v is not None}
    diagram.outputs = {n: v for n, v in diagram.outputs.items() if v is not None}
    if loader.problems:
        loader.problems.extend(p for p in _block_problems(diagram) if p not in loader.problems)
    loader.raise_problems()
    return diagram


def _block_problems(diagram: Diagram) -> list:
    """Problems of the blocks (types, parameters), their connections and the time grid.

    The stages of compiling that do not need a sound diagram: run when the file itself
    has problems, so that those come with every other one at once.  Connections to a
    block that could not be created are skipped (that block is reported already).
    """
    from .compiler import _Compiler
    compiler = _Compiler(diagram)
    try:
        compiler.instantiate()
        compiler.wire()
        compiler.timing()
    except DiagramError as exc:  # pragma: no cover - the stages collect, but be safe
        compiler.problems.extend(exc.problems)
    return [p for p in compiler.problems if not _follows_bad_parameter(p, diagram)]


def _follows_bad_parameter(problem, diagram) -> bool:
    """A block's "unknown name 'K'" where diagram parameter K was already reported."""
    spec = diagram.blocks.get(problem.where.block)
    failed = getattr(spec.ctx, "failed", ()) if spec is not None else ()
    return any(f"unknown name '{name}'" in problem.message for name in failed)


def _names(items) -> str:
    return ", ".join(str(i) for i in items) or "none"


def _did_you_mean(word, known) -> str:
    close = suggest(word, known)
    return f"; did you mean {', '.join(close)}?" if close else ""


class _Loader:
    def __init__(self):
        self.problems: list[Problem] = []
        self.stack: list[Path] = []
        #: inner block.port -> where a sub-diagram exposes it (innermost file)
        self.exposed_at: dict = {}
        #: blocks (``name``) and sub-diagram instances (``name/``) that may have lost a
        #: connection to a problem already reported (see :attr:`Diagram.unsure`)
        self.unsure: set = set()

    def add(self, message, file, line=None, block=None, port=None):
        problem = Problem(message, Location(file, line, block, port))
        if problem not in self.problems:
            self.problems.append(problem)

    def raise_problems(self):
        if self.problems:
            raise DiagramError(self.problems)

    def clean_overrides(self, overrides, file) -> dict:
        if overrides is None:
            return {}
        if not isinstance(overrides, dict):
            self.add(f"overrides must be a mapping of 'block.param' to value, got "
                     f"{type(overrides).__name__}", file)
            return {}
        clean = {}
        for key, value in overrides.items():
            if not isinstance(key, str) or not key.strip():
                self.add(f"--set {key!r}: the name must be block.param, time.KEY or a "
                         f"diagram parameter", file)
                continue
            clean[key.strip()] = value
        return clean

    # ------------------------------------------------------------------ one file
    def load(self, path: Path, overrides: dict, prefix: str, top: bool,
             where: Location | None = None, from_block: dict | None = None) -> Diagram:
        """One diagram file.  ``where`` locates the ``type: diagram`` block including it
        and ``from_block`` the parameter values that block gives it (already evaluated)."""
        path = Path(path)
        file = str(path)
        stub = Diagram(name=path.stem, file=file)
        stub.broken = True
        try:
            resolved = path.resolve()
        except (OSError, ValueError, RuntimeError):
            resolved = path
        if resolved in self.stack:
            chain = " -> ".join(p.name for p in self.stack + [path])
            self.add(f"sub-diagram includes itself ({chain})", where.file if where else file,
                     where.line if where else None, where.block if where else None)
            return stub
        if not _is_file(path):
            if where is not None:
                self.add(f"sub-diagram file '{path}' not found", where.file, where.line, where.block)
            else:
                self.add(_not_found(path), file)
            return stub
        try:
            doc = load_file(path)
        except DiagramError as exc:
            self.problems.extend(p for p in exc.problems if p not in self.problems)
            return stub
        if doc is None:
            self.add("the diagram file is empty (expected time:, blocks: and connect:)", file, 1)
            return stub
        if not isinstance(doc, LocDict):
            self.add(f"a diagram must be a mapping with 'blocks' and 'connect', got "
                     f"{_kind(doc)}", file, getattr(doc, "line", 1) or 1)
            return stub
        for dup, line in doc.duplicates:
            self.add(f"key '{dup}' appears twice", file, line)
        for key in doc:
            if key not in TOP_KEYS:
                self.add(f"unknown top-level key '{key}'{_did_you_mean(key, TOP_KEYS)} "
                         f"(known: {', '.join(TOP_KEYS)})", file, doc.line_of(key))
        self._nested_duplicates(doc, file)
        self.stack.append(resolved)
        try:
            return self._build(doc, path, overrides, prefix, top, where, from_block)
        finally:
            self.stack.pop()

    def _nested_duplicates(self, doc, file):
        """Keys given twice in the sections not checked with their own message."""
        seen = set()

        def walk(obj, depth):
            if id(obj) in seen or depth > 50:
                return
            seen.add(id(obj))
            if isinstance(obj, LocDict):
                for dup, line in obj.duplicates:
                    self.add(f"key '{dup}' appears twice", file, line)
                children = obj.values()
            elif isinstance(obj, list):
                children = obj
            else:
                return
            for child in children:
                walk(child, depth + 1)

        for key, value in doc.items():
            if key == "blocks" and isinstance(value, LocDict):
                # the blocks mapping and each block body report duplicates themselves
                for body in value.values():
                    if isinstance(body, LocDict):
                        seen.add(id(body))
                        for child in body.values():
                            walk(child, 1)
                    else:
                        walk(body, 1)
            else:
                walk(value, 0)

    def _build(self, doc, path, overrides, prefix, top, where, from_block):
        file = str(path)
        name = doc.get("name")
        if name is None:
            name = path.stem
        elif not isinstance(name, (str, int, float)) or isinstance(name, bool):
            self.add(f"'name' must be a string, got {_kind(name)}", file, doc.line_of("name"))
            name = path.stem
        description = doc.get("description", "") or ""
        if not isinstance(description, str):
            self.add(f"'description' must be a string, got {_kind(description)}", file,
                     doc.line_of("description"))
            description = ""
        diagram = Diagram(name=str(name), file=file, description=description,
                          sources=[str(path)], overrides=dict(overrides) if top else {})
        local, nested = self._split_overrides(overrides)
        diagram.parameters = self._parameters(doc, local, file, where, from_block, prefix)
        ctx = Context(names=diagram.parameters, base_dir=path.parent.resolve(), file=file)
        ctx.failed = self.failed  # parameters already reported as bad: no "unknown name" for them
        if top:
            diagram.time = self._time(doc, local, ctx)
            options = doc.get("options", {})
            if options is None:
                options = {}
            if not isinstance(options, dict):
                self.add(f"'options' must be a mapping (e.g. options: {{fuse_linear: false}}), got "
                         f"{_kind(options)}", file, doc.line_of("options"))
                options = {}
            diagram.options = self._options(options, file)
        else:
            for key in list(local):
                if key.startswith("time."):
                    self.add(f"--set {prefix}{key}: a sub-diagram has no time settings of its own; "
                             f"set {key} on the top diagram", file)
                    local.pop(key)
        specs = self._blocks(doc, local, ctx, prefix)
        wires = self._wires(doc, file, prefix)
        diagram.inputs, diagram.outputs = self._exposed(doc, file, prefix, specs)
        self._flatten(diagram, specs, wires, nested, prefix)
        return diagram

    # ------------------------------------------------------------------ sections
    def _split_overrides(self, overrides):
        """Overrides for this file's own keys, and per sub-diagram block the rest."""
        local, nested = {}, {}
        for key, value in overrides.items():
            head, sep, rest = key.partition("/")
            if sep:
                nested.setdefault(head, {})[rest] = value
            else:
                local[key] = value
        return local, nested

    def _parameters(self, doc, local, file, where=None, from_block=None, prefix=""):
        """The evaluated diagram parameters; names that failed are in ``self.failed``."""
        self.failed = set()
        raw = doc.get("parameters", {})
        if raw is None:
            raw = LocDict()
        if not isinstance(raw, dict):
            self.add(f"'parameters' must be a mapping of name: value, got {_kind(raw)}", file,
                     doc.line_of("parameters"))
            raw = LocDict()
        lines = {k: raw.line_of(k) for k in raw} if isinstance(raw, LocDict) else {}
        raw = dict(raw)
        given = {}  # name -> evaluated value given by the including block
        set_by = {}  # name -> the --set key that gave its value
        for key, (value, line, set_key) in (from_block or {}).items():
            if key in raw:
                given[key] = value
            else:
                source = f"--set {set_key}: " if set_key else ""
                self.add(f"{source}sub-diagram {Path(file).name} has no parameter '{key}'"
                         f"{_did_you_mean(key, raw)} (its parameters: {_names(raw)})",
                         where.file if where else file, None if set_key else line,
                         where.block if where else None)
        for key in list(local):
            name = key[len("parameters."):] if key.startswith("parameters.") else key
            if "." not in name and name in raw:
                raw[name] = local.pop(key)
                given.pop(name, None)
                set_by[name] = prefix + key
            elif key.startswith("parameters."):
                self.add(f"--set {prefix}{key}: the diagram has no parameter '{name}'"
                         f"{_did_you_mean(name, raw)} (parameters: {_names(raw)})", file)
                local.pop(key)
        values = {}
        for key, value in raw.items():
            if not isinstance(key, str) or not NAME_PATTERN.match(key):
                self.add(f"parameter name {key!r} is not a valid name (a letter or _ followed by "
                         f"letters, digits, _)", file, lines.get(key))
                continue
            if key in given:
                values[key] = given[key]
                continue
            try:
                if isinstance(value, dict):  # {data: FILE, column: NAME, row: N}
                    values[key] = data_value(value, Path(file).parent.resolve())
                else:
                    values[key] = evaluate(value, values)
            except DiagramError as exc:
                follows = any(f"unknown name '{n}'" in exc.problems[0].message for n in self.failed)
                self.failed.add(key)
                if follows:  # uses a parameter reported as bad already
                    continue
                if key in set_by:
                    self.add(f"--set {set_by[key]}: {exc.problems[0].message}", file)
                else:
                    self.add(f"parameter '{key}': {exc.problems[0].message}", file, lines.get(key))
        return values

    def _options(self, options, file):
        """The ``options`` mapping, every key known and every value allowed."""
        line_of = options.line_of if isinstance(options, LocDict) else (lambda k: None)
        for key, value in options.items():
            if key not in OPTIONS:
                self.add(f"unknown key 'options.{key}'{_did_you_mean(key, OPTIONS)} "
                         f"(known: {', '.join(OPTIONS)})", file, line_of(key))
            elif isinstance(OPTIONS[key], str):  # a number, described by the string
                if not _option_number(value, whole=key in WHOLE_OPTIONS):
                    self.add(f"options.{key}: {value!r} is not {OPTIONS[key]}", file, line_of(key))
            elif not any(value is v or (isinstance(v, str) and value == v) for v in OPTIONS[key]):
                allowed = ", ".join(str(v).lower() if isinstance(v, bool) else v for v in OPTIONS[key])
                self.add(f"options.{key}: {value!r} is not one of {allowed}", file, line_of(key))
        return dict(options)

    def _time(self, doc, local, ctx):
        file = ctx.file
        raw = doc.get("time")
        spec = TimeSpec()
        set_keys = {k[5:]: v for k, v in local.items() if k.startswith("time.")}
        for key in set_keys:
            local.pop("time." + key)
        if raw is None and not set_keys:
            self.add("missing 'time' section (time: {stop: ..., step: ...})", file, 1)
            return spec
        if raw is None:
            raw = LocDict()
        if not isinstance(raw, dict):
            self.add(f"'time' must be a mapping with stop and step, got {_kind(raw)}", file,
                     doc.line_of("time"))
            return spec
        line = doc.line_of("time") if "time" in doc else None
        file_keys = set(raw)
        key_line = raw.line_of if isinstance(raw, LocDict) else (lambda k: line)
        raw = dict(raw) | set_keys
        spec.lines = {k: (key_line(k) if k in file_keys and k not in set_keys else line)
                      for k in TIME_KEYS}
        spec.set_keys = frozenset(set_keys)
        for key in raw:
            if key not in TIME_KEYS:
                hint = _did_you_mean(key, TIME_KEYS)
                if key in file_keys:
                    self.add(f"unknown key 'time.{key}'{hint} (known: {', '.join(TIME_KEYS)})", file,
                             key_line(key))
                else:
                    self.add(f"--set time.{key}: unknown time key{hint} (known: {', '.join(TIME_KEYS)})",
                             file)
        for key in ("start", "stop", "step"):
            if key not in raw:
                if key in TIME_REQUIRED:
                    self.add(f"missing 'time.{key}'", file, line or 1)
                continue
            where = key_line(key) if key in file_keys and key not in set_keys else None
            try:
                value = evaluate(raw[key], ctx.names)
                if isinstance(value, list):
                    raise ExpressionError(f"expected one number, got a list {raw[key]!r}")
                if not math.isfinite(float(value)):
                    raise ExpressionError(f"expected a finite number, got {raw[key]!r}")
                setattr(spec, key, value)
            except ExpressionError as exc:
                source = "" if where or key not in set_keys else "--set "
                self.add(f"{source}time.{key}: {exc.problems[0].message}", file, where)
        solver = raw.get("solver", "rk4")
        if not isinstance(solver, str) or solver.lower() not in SOLVERS:
            self.add(f"unknown solver {solver!r} (known: {', '.join(SOLVERS)})", file,
                     key_line("solver") if "solver" in file_keys else None)
        else:
            spec.solver = solver.lower()
        if spec.step is not None and spec.step <= 0:  # not float(): 1e-400 is positive
            self.add(f"time.step must be positive, got {float(spec.step):g}", file,
                     key_line("step") if "step" in file_keys else None)
        if spec.stop is not None and float(spec.stop) < float(spec.start):
            self.add(f"time.stop ({float(spec.stop):g}) is before time.start "
                     f"({float(spec.start):g})", file, key_line("stop") if "stop" in file_keys else None)
        return spec

    def _blocks(self, doc, local, ctx, prefix):
        file = ctx.file
        raw = doc.get("blocks")
        specs = {}
        if not isinstance(raw, dict) or not raw:
            got = "nothing" if raw is None or raw == {} else _kind(raw)
            self.add(f"'blocks' must be a non-empty mapping of name: {{type: ..., ...}}, got {got}", file,
                     doc.line_of("blocks") if "blocks" in doc else 1)
            raw = {}
        for dup, line in getattr(raw, "duplicates", []):
            self.add(f"block '{dup}' is defined twice", file, line, str(dup))
        for name, body in raw.items():
            line = raw.line_of(name)
            if not isinstance(name, str) or not NAME_PATTERN.match(name):
                self.add(f"block name {name!r} must be a letter or _ followed by letters, digits, _",
                         file, line)
                continue
            if not isinstance(body, dict):
                self.add(f"a block must be a mapping with a 'type' (e.g. {{type: math.gain, k: 2}}), "
                         f"got {_kind(body)}", file, line, prefix + name)
                continue
            for dup, dline in getattr(body, "duplicates", []):
                self.add(f"parameter '{dup}' given twice", file, dline, prefix + name)
            values = {k: v for k, v in body.items() if k != "type"}
            lines = {k: body.line_of(k) for k in body} if isinstance(body, LocDict) else {}
            if "type" not in body:
                self.add("block has no 'type'", file, line, prefix + name)
                continue
            kind = body["type"]
            if not isinstance(kind, str) or not kind.strip():
                self.add(f"block type must be a name such as math.gain, got {kind!r}", file,
                         lines.get("type", line), prefix + name)
                continue
            overridden = {}
            for key in list(local):
                blk, _, prm = key.partition(".")
                if blk == name and prm == "type":
                    self.add(f"--set {prefix}{key}: a block's type cannot be changed with --set; "
                             f"edit the diagram", file, lines.get("type", line), prefix + name)
                    local.pop(key)
                elif blk == name and prm:
                    values[prm] = local.pop(key)
                    overridden[prm] = prefix + key
                    if prm in lines:
                        del lines[prm]  # the value no longer comes from that line
            specs[name] = BlockSpec(prefix + name, kind.strip(), values, lines,
                                    Location(file, line, prefix + name), ctx, overridden)
        for key in local:
            blk, dot, prm = key.partition(".")
            if dot:
                self.add(f"--set {prefix}{key}: no block '{blk}' in the diagram"
                         f"{_did_you_mean(blk, specs)} (blocks: {_names(specs)})", file)
            else:
                params = ctx.names
                self.add(f"--set {prefix}{key}: no diagram parameter '{key}'{_did_you_mean(key, params)} "
                         f"(parameters: {_names(params)}); use block.param to set a block's parameter",
                         file)
        return specs

    def _endpoint(self, text, file, line, prefix):
        if not isinstance(text, str):
            self.add(f"expected 'block.port', got {_short(text)}", file, line)
            return None
        match = ENDPOINT_PATTERN.match(text)
        if not match:
            hint = "; write one '->' per connection" if "->" in text else ""
            self.add(f"expected 'block.port', got {_short(text.strip())}{hint}", file, line)
            return None
        return (prefix + match.group(1), match.group(2))

    def _wires(self, doc, file, prefix):
        raw = doc.get("connect", [])
        if raw is None:
            raw = []
        if not isinstance(raw, list):
            self.add(f"'connect' must be a list of 'a.out -> b.in' lines, got {_kind(raw)}", file,
                     doc.line_of("connect"))
            return []
        wires = []
        for index, item in enumerate(raw):
            line = raw.line_of(index) if isinstance(raw, LocList) else None
            if isinstance(item, dict) and "from" in item and set(item) <= {"from", "to"}:
                src_text, dst_texts = item["from"], item.get("to", [])
            elif isinstance(item, str) and "->" in item:
                src_text, _, rest = item.partition("->")
                rest = rest.strip()
                if rest.startswith("[") and rest.endswith("]"):
                    dst_texts = [d for d in rest[1:-1].split(",")]
                else:
                    dst_texts = rest
            else:
                self.add(f"a connection must look like 'a.out -> b.in' or 'a.out -> [b.in, c.in]', "
                         f"got {_short(item)}", file, line)
                self._unsure_of(item, prefix)
                continue
            if isinstance(dst_texts, str):
                dst_texts = [dst_texts]
            if not isinstance(dst_texts, list):
                self.add(f"'to' must be one block.port or a list of them, got {_short(dst_texts)}",
                         file, line)
                continue
            src = self._endpoint(src_text, file, line, prefix)
            if not dst_texts:
                self.add(f"connection from {_short(src_text)} goes nowhere", file, line)
            for dst_text in dst_texts:
                dst = self._endpoint(dst_text, file, line, prefix)
                if dst:  # a bad source (None) is reported: its inputs count as driven
                    wires.append(Wire(src, dst, Location(file, line)))
        return wires

    def _unsure_of(self, text, prefix):
        """The blocks a connection that does not parse names (``a.out => b.in``): any of
        them may have lost the connection, so their open inputs are not reported."""
        for name in _BLOCK_REF.findall(text if isinstance(text, str) else ""):
            self.unsure.update({prefix + name, prefix + name + "/"})

    def _exposed(self, doc, file, prefix, specs):
        inputs, outputs = {}, {}
        for section, target in (("inputs", inputs), ("outputs", outputs)):
            raw = doc.get(section)
            if raw is None:
                continue
            if not isinstance(raw, dict):
                self.add(f"'{section}' must map exposed port names to block.port, got {_kind(raw)}",
                         file, doc.line_of(section))
                continue
            for name, ref in raw.items():
                line = raw.line_of(name) if isinstance(raw, LocDict) else None
                if not isinstance(name, str) or not NAME_PATTERN.match(name):
                    self.add(f"exposed port name {name!r} must be a letter or _ followed by "
                             f"letters, digits, _", file, line)
                    continue
                refs = ref if isinstance(ref, list) else [ref]
                if section == "outputs" and len(refs) != 1:
                    self.add(f"exposed output '{name}' must name exactly one block.port", file, line)
                    continue
                if not refs:
                    self.add(f"exposed input '{name}' must name at least one block.port", file, line)
                    continue
                ends = [self._endpoint(r, file, line, prefix) for r in refs]
                for end in ends:
                    local = end[0][len(prefix):] if end else None
                    if end and local not in specs:
                        self.add(f"exposed {section[:-1]} '{name}' refers to unknown block '{local}'"
                                 f"{_did_you_mean(local, specs)} (blocks: {_names(specs)})", file, line)
                        end = None
                    if end is None:
                        target[name] = None  # reported; keep the name so uses of it are not
                        break
                else:
                    for end in ends:
                        self.exposed_at.setdefault(end, Location(file, line))
                    target[name] = (ends if section == "inputs" else ends[0], Location(file, line))
        return inputs, outputs

    # ------------------------------------------------------------------ flattening
    def _flatten(self, diagram, specs, wires, nested, prefix=""):
        subs = {}
        for name, spec in specs.items():
            if spec.type != SUBDIAGRAM_TYPE:
                diagram.blocks[spec.name] = spec
                continue
            values = dict(spec.values)
            sub_file = values.pop(SUBDIAGRAM_FILE, None)
            if sub_file is None or not isinstance(sub_file, (str, int, float)) or isinstance(sub_file, bool):
                self.add("a 'diagram' block needs 'file' (the sub-diagram's YAML file)" if sub_file is None
                         else f"'file' must be a file name, got {_short(sub_file)}",
                         spec.where.file, spec.lines.get(SUBDIAGRAM_FILE, spec.where.line), spec.name)
                subs[spec.name] = None
                continue
            sub_path = Path(spec.ctx.base_dir or ".") / str(sub_file)
            # values for the sub-diagram's parameters, in the names of the including diagram
            from_block = {}
            for key, value in values.items():
                set_key = spec.overridden.get(key)
                line = None if set_key else spec.lines.get(key, spec.where.line)
                try:
                    from_block[key] = (evaluate(value, spec.ctx.names), line, set_key)
                except ExpressionError as exc:
                    source = f"--set {set_key}: " if set_key else f"parameter '{key}': "
                    self.add(source + exc.problems[0].message, spec.where.file, line, spec.name)
            sub = self.load(sub_path, nested.pop(name, {}), prefix=spec.name + "/", top=False,
                            where=spec.where, from_block=from_block)
            diagram.sources.extend(sub.sources)
            diagram.blocks.update(sub.blocks)
            diagram.wires.extend(sub.wires)
            diagram.dangling.update(sub.dangling)
            subs[spec.name] = None if getattr(sub, "broken", False) else sub
        for head in nested:
            self.add(f"--set {prefix}{head}/...: no sub-diagram block '{head}'"
                     f"{_did_you_mean(head, [n for n, s in specs.items() if s.type == SUBDIAGRAM_TYPE])}",
                     diagram.file)
        for wire in wires:
            src = self._expand_out(wire.src, subs, wire.where) if wire.src else None
            # the destination is checked even when the source is bad: independent problems
            dsts = self._expand_in(wire.dst, subs, wire.where)
            if src is None:
                diagram.dangling.update(dsts)
                continue
            src_via = self.exposed_at.get(src) if src != wire.src else None
            for dst in dsts:
                dst_via = self.exposed_at.get(dst) if dst != wire.dst else None
                diagram.wires.append(Wire(src, dst, wire.where, src_via, dst_via))
        # an exposed port of this diagram may point into one of its own sub-diagrams
        inputs = {}
        for n, item in diagram.inputs.items():
            if item is None:
                inputs[n] = None
                continue
            ends, loc = item
            inputs[n] = ([d for e in ends for d in self._expand_in(e, subs, loc)], loc)
        outputs = {}
        for n, item in diagram.outputs.items():
            mapped = self._expand_out(item[0], subs, item[1]) if item is not None else None
            outputs[n] = (mapped, item[1]) if mapped is not None else None
        diagram.inputs, diagram.outputs = inputs, outputs

    def _expand_out(self, end, subs, where):
        """The inner endpoint behind ``end`` (itself if not a sub-diagram), or None."""
        block, port = end
        if block not in subs:
            return end
        sub = subs[block]
        if sub is None:  # already reported: its file is missing or broken
            return None
        if sub.outputs.get(port, False) is None:  # a bad exposed port, reported already
            return None
        if port not in sub.outputs:
            self.add(f"sub-diagram '{block}' has no output '{port}'{_did_you_mean(port, sub.outputs)} "
                     f"(exposed outputs: {_names(sub.outputs)})", where.file, where.line, block, port)
            return None
        return sub.outputs[port][0]

    def _expand_in(self, end, subs, where):
        """The inner endpoints behind ``end`` (itself if not a sub-diagram)."""
        block, port = end
        if block not in subs:
            return [end]
        sub = subs[block]
        if sub is None or port not in sub.inputs or sub.inputs[port] is None:
            # reported: which inner input was meant is unknown, so none is "not connected"
            self.unsure.add(block + "/")
        if sub is None:
            return []
        if sub.inputs.get(port, False) is None:
            return []
        if port not in sub.inputs:
            self.add(f"sub-diagram '{block}' has no input '{port}'{_did_you_mean(port, sub.inputs)} "
                     f"(exposed inputs: {_names(sub.inputs)})", where.file, where.line, block, port)
            return []
        return list(sub.inputs[port][0])


def _kind(value) -> str:
    """How a YAML value reads in a message: 'a list', 'a mapping', 'the number 3'."""
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the text {_short(value)}"
    if value is None:
        return "nothing"
    return f"a {type(value).__name__}"


def _short(value, limit=60) -> str:
    text = value if isinstance(value, str) else repr(value)
    text = repr(text) if isinstance(value, str) else text
    return text if len(text) <= limit else text[:limit - 3] + "..."
