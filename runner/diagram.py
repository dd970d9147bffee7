"""Diagram files: loading, overrides and flattening of sub-diagrams.

A diagram file has ``name``, ``description``, ``time``, ``parameters``, ``blocks`` and
``connect``; a file meant to be used as a sub-diagram also declares ``inputs`` and
``outputs`` (exposed ports mapped to inner ``block.port``).  :func:`load_diagram` returns
a flat :class:`Diagram`: sub-diagram blocks are replaced by their inner blocks, named
``outer/inner``.  Every problem is collected with its file:line and reported together.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from fractions import Fraction
from importlib import resources
from pathlib import Path

from .block import Context
from .errors import DiagramError, ExpressionError, Location, Problem
from .expr import evaluate
from .yamlio import LocDict, LocList, load_file

TOP_KEYS = ("name", "description", "time", "parameters", "blocks", "connect", "inputs",
            "outputs", "options")
TIME_KEYS = ("start", "stop", "step", "solver")
SOLVERS = ("rk4", "euler", "heun")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_ENDPOINT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_/]*)(?:\.([A-Za-z_][A-Za-z0-9_]*))?\s*$")


@dataclass
class BlockSpec:
    """One block as written in a diagram (raw values, not yet checked by its class)."""

    name: str
    type: str
    values: dict
    lines: dict
    where: Location
    ctx: Context


@dataclass
class Wire:
    """A connection ``src block.port -> dst block.port``; a port of None means 'the only one'."""

    src: tuple
    dst: tuple
    where: Location

    def text(self) -> str:
        return f"{_fmt(self.src)} -> {_fmt(self.dst)}"


def _fmt(endpoint):
    block, port = endpoint
    return f"{block}.{port}" if port else block


@dataclass
class TimeSpec:
    start: object = Fraction(0)
    stop: object = None
    step: object = None
    solver: str = "rk4"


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

    @property
    def hash(self) -> str:
        """sha256 over every file's text and the overrides: identifies the exact input."""
        digest = hashlib.sha256()
        for path in self.sources:
            digest.update(Path(path).read_bytes())
        digest.update(json.dumps(self.overrides, sort_keys=True, default=str).encode())
        return digest.hexdigest()


def find_diagram(name) -> Path:
    """A diagram path as given, or a diagram shipped with simwire (``motor_pid``)."""
    path = Path(name)
    if path.exists():
        return path
    shipped = resources.files("simwire.diagrams")
    for candidate in (str(name), f"{name}.yaml"):
        item = shipped / candidate
        if item.is_file():
            return Path(str(item))
    return path


def load_diagram(path, overrides: dict | None = None) -> Diagram:
    """Load a diagram file, apply overrides and flatten sub-diagrams.

    Parameters
    ----------
    path : str or Path
        The YAML file, or the name of a diagram shipped with simwire.
    overrides : dict, optional
        ``{"block.param": value, "time.stop": value, "PARAM": value}``, values as YAML
        would give them (numbers, expression strings, lists).

    Raises
    ------
    DiagramError
        Listing every problem with its file:line.
    """
    loader = _Loader()
    diagram = loader.load(find_diagram(path), dict(overrides or {}), prefix="", top=True)
    loader.raise_problems()
    return diagram


class _Loader:
    def __init__(self):
        self.problems: list[Problem] = []
        self.stack: list[Path] = []

    def add(self, message, file, line=None, block=None, port=None):
        self.problems.append(Problem(message, Location(file, line, block, port)))

    def raise_problems(self):
        if self.problems:
            raise DiagramError(self.problems)

    # ------------------------------------------------------------------ one file
    def load(self, path: Path, overrides: dict, prefix: str, top: bool,
             where: Location | None = None) -> Diagram:
        path = Path(path)
        file = str(path)
        if path.resolve() in self.stack:
            chain = " -> ".join(p.name for p in self.stack + [path])
            self.add(f"sub-diagram includes itself ({chain})", where.file if where else file,
                     where.line if where else None, where.block if where else None)
            return Diagram(name=path.stem, file=file)
        if not path.is_file():
            if where is not None:
                self.add(f"sub-diagram file '{path}' not found", where.file, where.line, where.block)
            else:
                self.add("diagram file not found", file)
            return Diagram(name=path.stem, file=file)
        doc = load_file(path) if top else self._load_nested(path, where)
        if doc is None:
            return Diagram(name=path.stem, file=file)
        if not isinstance(doc, LocDict):
            self.add("a diagram must be a mapping with 'blocks' and 'connect'", file, 1)
            return Diagram(name=path.stem, file=file)
        for dup, line in doc.duplicates:
            self.add(f"key '{dup}' appears twice", file, line)
        for key in doc:
            if key not in TOP_KEYS:
                self.add(f"unknown top-level key '{key}' (known: {', '.join(TOP_KEYS)})", file, doc.line_of(key))
        self.stack.append(path.resolve())
        try:
            return self._build(doc, path, overrides, prefix, top)
        finally:
            self.stack.pop()

    def _load_nested(self, path, where):
        try:
            return load_file(path)
        except DiagramError as exc:
            self.problems.extend(exc.problems)
            return None

    def _build(self, doc, path, overrides, prefix, top):
        file = str(path)
        name = doc.get("name", path.stem)
        diagram = Diagram(name=str(name), file=file, description=str(doc.get("description", "") or ""),
                          sources=[str(path)], overrides=dict(overrides) if top else {})
        local, nested = self._split_overrides(overrides, doc, file)
        diagram.parameters = self._parameters(doc, local, file)
        ctx = Context(names=diagram.parameters, base_dir=path.parent.resolve(), file=file)
        if top:
            diagram.time = self._time(doc, local, ctx)
            options = doc.get("options", {}) or {}
            diagram.options = dict(options) if isinstance(options, dict) else {}
        specs = self._blocks(doc, local, ctx, prefix)
        wires = self._wires(doc, file, prefix)
        diagram.inputs, diagram.outputs = self._exposed(doc, file, prefix)
        self._flatten(diagram, specs, wires, nested)
        return diagram

    # ------------------------------------------------------------------ sections
    def _split_overrides(self, overrides, doc, file):
        """Overrides for this file's own keys, and per sub-diagram block the rest."""
        local, nested = {}, {}
        for key, value in overrides.items():
            head, sep, rest = key.partition("/")
            if sep:
                nested.setdefault(head, {})[rest] = value
            else:
                local[key] = value
        return local, nested

    def _parameters(self, doc, local, file):
        raw = doc.get("parameters", {}) or {}
        if not isinstance(raw, dict):
            self.add("'parameters' must be a mapping of name: value", file, doc.line_of("parameters"))
            return {}
        raw = LocDict(raw) if not isinstance(raw, LocDict) else raw
        for key in list(local):
            name = key[len("parameters."):] if key.startswith("parameters.") else key
            if "." not in name and name in raw:
                raw[name] = local.pop(key)
            elif key.startswith("parameters."):
                self.add(f"--set {key}: the diagram has no parameter '{name}'", file)
                local.pop(key)
        values = {}
        for key, value in raw.items():
            if not isinstance(key, str) or not _NAME.match(key):
                self.add(f"parameter name {key!r} is not a valid name", file, raw.line_of(key))
                continue
            try:
                values[key] = evaluate(value, values)
            except ExpressionError as exc:
                self.add(f"parameter '{key}': {exc.problems[0].message}", file, raw.line_of(key))
        return values

    def _time(self, doc, local, ctx):
        file = ctx.file
        raw = doc.get("time")
        spec = TimeSpec()
        if raw is None:
            self.add("missing 'time' section (time: {stop: ..., step: ...})", file, 1)
            return spec
        if not isinstance(raw, dict):
            self.add("'time' must be a mapping with stop and step", file, doc.line_of("time"))
            return spec
        raw = dict(raw) | {k[5:]: v for k, v in local.items() if k.startswith("time.")}
        line = doc.line_of("time")
        key_line = getattr(doc.get("time"), "line_of", lambda k: line)
        for key in list(local):
            if key.startswith("time."):
                local.pop(key)
        for key in raw:
            if key not in TIME_KEYS:
                self.add(f"unknown key 'time.{key}' (known: {', '.join(TIME_KEYS)})", file, key_line(key))
        for key in ("start", "stop", "step"):
            if key not in raw:
                if key != "start":
                    self.add(f"missing 'time.{key}'", file, line)
                continue
            try:
                value = evaluate(raw[key], ctx.names)
                if isinstance(value, list) or not (float(value) == float(value)):
                    raise ExpressionError("expected a number")
                setattr(spec, key, value)
            except ExpressionError as exc:
                self.add(f"time.{key}: {exc.problems[0].message}", file, key_line(key))
        solver = str(raw.get("solver", "rk4")).lower()
        if solver not in SOLVERS:
            self.add(f"unknown solver '{solver}' (known: {', '.join(SOLVERS)})", file, key_line("solver"))
        spec.solver = solver
        if spec.step is not None and float(spec.step) <= 0:
            self.add("time.step must be positive", file, key_line("step"))
        if spec.stop is not None and spec.step is not None and float(spec.stop) < float(spec.start):
            self.add("time.stop is before time.start", file, key_line("stop"))
        return spec

    def _blocks(self, doc, local, ctx, prefix):
        file = ctx.file
        raw = doc.get("blocks")
        if not isinstance(raw, dict) or not raw:
            self.add("'blocks' must be a non-empty mapping of name: {type: ..., ...}", file,
                     doc.line_of("blocks") if "blocks" in doc else 1)
            return {}
        for dup, line in getattr(raw, "duplicates", []):
            self.add(f"block '{dup}' is defined twice", file, line, dup)
        specs = {}
        for name, body in raw.items():
            line = raw.line_of(name)
            if not isinstance(name, str) or not _NAME.match(name):
                self.add(f"block name {name!r} must be a letter or _ followed by letters, digits, _",
                         file, line)
                continue
            if not isinstance(body, dict):
                self.add("a block must be a mapping with a 'type'", file, line, name)
                continue
            for dup, dline in getattr(body, "duplicates", []):
                self.add(f"parameter '{dup}' given twice", file, dline, name)
            values = {k: v for k, v in body.items() if k != "type"}
            lines = {k: body.line_of(k) for k in body} if isinstance(body, LocDict) else {}
            if "type" not in body:
                self.add("block has no 'type'", file, line, name)
                continue
            for key in list(local):
                blk, _, prm = key.partition(".")
                if blk == name and prm:
                    values[prm] = local.pop(key)
            specs[name] = BlockSpec(prefix + name, str(body["type"]), values, lines,
                                    Location(file, line, prefix + name), ctx)
        for key in local:
            blk, dot, prm = key.partition(".")
            if dot:
                self.add(f"--set {key}: no block '{blk}' in the diagram", file)
            else:
                self.add(f"--set {key}: no diagram parameter '{key}'", file)
        return specs

    def _endpoint(self, text, file, line, prefix):
        if not isinstance(text, str):
            self.add(f"expected 'block.port', got {text!r}", file, line)
            return None
        match = _ENDPOINT.match(text)
        if not match:
            self.add(f"expected 'block.port', got '{text}'", file, line)
            return None
        return (prefix + match.group(1), match.group(2))

    def _wires(self, doc, file, prefix):
        raw = doc.get("connect", []) or []
        if not isinstance(raw, list):
            self.add("'connect' must be a list of 'a.out -> b.in' lines", file, doc.line_of("connect"))
            return []
        wires = []
        for index, item in enumerate(raw):
            line = raw.line_of(index) if isinstance(raw, LocList) else None
            if isinstance(item, dict) and set(item) <= {"from", "to"} and "from" in item:
                src_text, dst_texts = item["from"], item.get("to", [])
            elif isinstance(item, str) and "->" in item:
                src_text, _, rest = item.partition("->")
                rest = rest.strip()
                if rest.startswith("[") and rest.endswith("]"):
                    dst_texts = [d for d in rest[1:-1].split(",")]
                else:
                    dst_texts = rest
            else:
                self.add(f"a connection must look like 'a.out -> b.in' or 'a.out -> [b.in, c.in]', got {item!r}",
                         file, line)
                continue
            if isinstance(dst_texts, str):
                dst_texts = [dst_texts]
            src = self._endpoint(src_text, file, line, prefix)
            if not dst_texts:
                self.add(f"connection from '{src_text}' goes nowhere", file, line)
            for dst_text in dst_texts:
                dst = self._endpoint(dst_text, file, line, prefix)
                if src and dst:
                    wires.append(Wire(src, dst, Location(file, line)))
        return wires

    def _exposed(self, doc, file, prefix):
        inputs, outputs = {}, {}
        for section, target in (("inputs", inputs), ("outputs", outputs)):
            raw = doc.get(section) or {}
            if not isinstance(raw, dict):
                self.add(f"'{section}' must map exposed port names to block.port", file, doc.line_of(section))
                continue
            for name, ref in raw.items():
                line = raw.line_of(name) if isinstance(raw, LocDict) else None
                refs = ref if isinstance(ref, list) else [ref]
                if section == "outputs" and len(refs) != 1:
                    self.add(f"exposed output '{name}' must name exactly one block.port", file, line)
                    continue
                ends = [self._endpoint(r, file, line, prefix) for r in refs]
                if all(ends):
                    target[str(name)] = (ends if section == "inputs" else ends[0], Location(file, line))
        return inputs, outputs

    # ------------------------------------------------------------------ flattening
    def _flatten(self, diagram, specs, wires, nested):
        subs = {}
        for name, spec in specs.items():
            if spec.type != "diagram":
                diagram.blocks[spec.name] = spec
                continue
            values = dict(spec.values)
            sub_file = values.pop("file", None)
            if sub_file is None:
                self.add("a 'diagram' block needs 'file'", spec.where.file, spec.where.line, spec.name)
                continue
            sub_path = (Path(spec.ctx.base_dir or ".") / str(sub_file))
            local_name = spec.name.rsplit("/", 1)[-1]
            sub_overrides = {f"parameters.{k}": v for k, v in values.items()}
            sub_overrides.update(nested.pop(local_name, {}))
            sub = self.load(sub_path, sub_overrides, prefix=spec.name + "/", top=False, where=spec.where)
            diagram.sources.extend(sub.sources)
            diagram.blocks.update(sub.blocks)
            diagram.wires.extend(sub.wires)
            subs[spec.name] = sub
        for head in nested:
            self.add(f"--set {head}/...: no sub-diagram block '{head}'", diagram.file)
        for wire in wires:
            for src in self._map_source(wire, subs):
                for dst in self._map_dest(wire, subs):
                    diagram.wires.append(Wire(src, dst, wire.where))
        # an exposed input of this diagram may point into one of its own sub-diagrams
        diagram.inputs = {n: ([d for e in ends for d in self._expand_in(e, subs, loc)], loc)
                          for n, (ends, loc) in diagram.inputs.items()}
        diagram.outputs = {n: (self._expand_out(e, subs, loc), loc) for n, (e, loc) in diagram.outputs.items()}

    def _map_source(self, wire, subs):
        block, port = wire.src
        if block not in subs:
            return [wire.src]
        return [self._expand_out((block, port), subs, wire.where)]

    def _map_dest(self, wire, subs):
        block, port = wire.dst
        if block not in subs:
            return [wire.dst]
        return self._expand_in((block, port), subs, wire.where)

    def _expand_out(self, end, subs, where):
        block, port = end
        if block not in subs:
            return end
        sub = subs[block]
        if port not in sub.outputs:
            self.add(f"sub-diagram '{block}' has no output '{port}' (exposed: "
                     f"{', '.join(sub.outputs) or 'none'})", where.file, where.line, block, port)
            return end
        return sub.outputs[port][0]

    def _expand_in(self, end, subs, where):
        block, port = end
        if block not in subs:
            return [end]
        sub = subs[block]
        if port not in sub.inputs:
            self.add(f"sub-diagram '{block}' has no input '{port}' (exposed: "
                     f"{', '.join(sub.inputs) or 'none'})", where.file, where.line, block, port)
            return []
        return list(sub.inputs[port][0])
