"""The JSON Schema of diagram files, generated from the loader and the block registry.

:func:`diagram_schema` builds the schema (draft 2020-12) that ``simwire schema`` writes
and that ships as ``simwire/schema/diagram.schema.json``, so that an editor (the YAML
extension of VS Code, with ``# yaml-language-server: $schema=...`` at the top of a
diagram) completes and checks block types, their parameters and the diagram's sections.

Everything it says comes from the loader's own constants (:mod:`simwire.diagram`: keys,
solvers, options, name and endpoint patterns) and from the block classes' declarations
(:class:`~simwire.block.Param`, :class:`~simwire.block.Port`), never from a second copy.
Each block is checked by a discriminated ``if type == X then ...`` branch: an editor then
reports the one error that matters (``kpp`` is not a parameter of ``control.pid``)
instead of one failure per block type, as a ``oneOf`` would.

Internal block types (:attr:`Block.internal <simwire.block.Block.internal>`, made by
simwire itself inside exported FMUs) are left out: a diagram written by hand has no use
for them, and the schema rejects them.
"""

from __future__ import annotations

import copy
import json
import math
from fractions import Fraction
from importlib import resources
from importlib.metadata import entry_points
from numbers import Integral, Real

import numpy as np

from .block import registry
from .diagram import (OPTIONS, SOLVERS, SUBDIAGRAM_FILE, SUBDIAGRAM_TYPE, TIME_KEYS, TIME_REQUIRED,
                      TOP_KEYS, WHOLE_OPTIONS, ENDPOINT_PATTERN, NAME_PATTERN, TimeSpec)
from .expr import MAX_LENGTH
from .loops import DEFAULT_MAX_ITER, DEFAULT_TOL

DRAFT = "https://json-schema.org/draft/2020-12/schema"
SCHEMA_ID = "https://simwire.example/schema/diagram.schema.json"
#: the shipped schema, as a resource of the ``simwire`` package
SHIPPED = ("schema", "diagram.schema.json")
#: the command that rewrites the shipped file (said by ``simwire schema --check``)
REGENERATE = "simwire schema -o runner/schema/diagram.schema.json"
#: the ``simwire.blocks`` entry-point group through which plug-ins register block types
PLUGIN_GROUP = "simwire.blocks"

_REF = "#/$defs/"
#: numeric text as Python's float() reads it (the loader's options accept ``1e-10`` as text)
#: (the lookahead: some digit of the mantissa is not 0, as the value must be > 0)
_NUMBER_TEXT = r"^(?=\s*[+]?[\d_.]*[1-9])\s*[+]?(\d[\d_]*\.?[\d_]*|\.\d[\d_]*)([eE][+-]?\d+)?\s*$"
_WHOLE_TEXT = r"^(?=\s*[+]?[\d_]*[1-9])\s*[+]?\d[\d_]*(\.0*)?\s*$"

#: what each kind of parameter value looks like (:meth:`simwire.block.Block.convert`);
#: ``pattern`` and ``maxLength`` apply to the text of an expression only
_EXPRESSION = {"pattern": r"\S", "maxLength": MAX_LENGTH}
_VALUES = {
    "scalar": {"type": ["number", "string"], **_EXPRESSION,
               "description": "a number or a safe expression of the diagram parameters (2*pi*f)"},
    "vector": {"type": ["number", "string", "array"], **_EXPRESSION,
               "items": {"type": ["number", "string"], **_EXPRESSION},
               "description": "a number, a list of numbers or an expression (lists elementwise)"},
    "matrix": {"type": ["number", "string", "array"], **_EXPRESSION,
               "items": {"$ref": _REF + "value.vector"},
               "description": "a number, a list or a list of rows, or an expression"},
    "array": {"type": ["number", "string", "array"], **_EXPRESSION,
              "items": {"$ref": _REF + "value.array"},
              "description": "a number, an expression or nested lists of them"},
    "int": {"type": ["integer", "string"], **_EXPRESSION,
            "description": "a whole number or an expression giving one"},
    "time": {"type": ["number", "string"], **_EXPRESSION, "minimum": 0,
             "description": "a time >= 0 in s, or an expression (1/69.9 is kept exact)"},
    "bool": {"type": "boolean"},
    "string": {"type": ["string", "number"]},
    "file": {"type": ["string", "number"],
             "description": "a file name, next to the diagram or along SIMWIRE_DATA_PATH"},
    "any": {"description": "any YAML value; the block checks it"},
}

#: what the diagram's options do (their allowed values come from simwire.diagram.OPTIONS)
_OPTION_DOCS = {
    "fuse_linear": "integrate the linear blocks as one state-space system (default true)",
    "engine": "'native' runs the step loop as generated C, 'python' the Python master, "
              "'auto' (default) native when possible",
    "flush_subnormals": "native engine: flush subnormal numbers to zero (x86 FTZ/DAZ); faster "
                        "where states decay towards 0, differs from IEEE only below 2.2e-308",
    "algebraic_loops": "a loop of direct-feedthrough blocks: a compile error (default), or solved "
                       "by Newton's method at every output pass (Python engine only)",
    "algebraic_tol": "algebraic_loops: solve: converged when |F(z) - z| <= tol (1 + |F(z)|) in "
                     "every element",
    "algebraic_max_iter": "algebraic_loops: solve: Newton iterations allowed per output pass",
}
#: the defaults of the number options, where simwire.loops defines them
_OPTION_DEFAULTS = {"algebraic_tol": DEFAULT_TOL, "algebraic_max_iter": DEFAULT_MAX_ITER}


def diagram_schema() -> dict:
    """The JSON Schema (draft 2020-12) of simwire's diagram files.

    Returns
    -------
    dict
        The schema: the loader's sections, keys, solvers and options, and one
        discriminated branch per block type of :func:`schema_types` with its parameters
        (kind, default, unit, allowed values) and ports (units, widths) as descriptions.
        The same types give the same dict, in the same order.
    """
    types = schema_types()
    defs = {f"value.{kind}": schema for kind, schema in copy.deepcopy(_VALUES).items()}
    defs["endpoint"] = {"type": "string", "pattern": ENDPOINT_PATTERN.pattern,
                        "description": "block.port (or just block when it has one port); "
                                       "sub/block.port reaches into a sub-diagram"}
    defs["data_value"] = _data_value()
    defs["block"] = _block(types)
    return {
        "$schema": DRAFT,
        "$id": SCHEMA_ID,
        "title": "simwire diagram",
        "description": _description(types),
        "type": "object",
        "additionalProperties": False,
        "required": ["blocks"],
        "properties": {key: _SECTIONS[key]() for key in TOP_KEYS},
        "$defs": defs,
    }


def schema_text() -> str:
    """:func:`diagram_schema` as the text of the shipped file: 2-space indent, ASCII, a
    final newline; reproducible, so that ``simwire schema --check`` can compare it."""
    return json.dumps(diagram_schema(), indent=2, ensure_ascii=True, allow_nan=False) + "\n"


def shipped_schema_text() -> str:
    """The text of the schema file shipped with the package."""
    folder, name = SHIPPED
    return (resources.files("simwire") / folder / name).read_text(encoding="utf-8")


def schema_types() -> dict:
    """The block types the schema describes, by name, sorted.

    Those registered by simwire's own modules and by the plug-ins of the ``simwire.blocks``
    entry-point group, that is what any simwire process knows; not the classes a script
    or a test defines on the fly, nor the internal types.
    """
    plugins = {ep.module.partition(".")[0] for ep in entry_points(group=PLUGIN_GROUP)}
    known = {"simwire"} | plugins
    return {name: cls for name, cls in sorted(registry().items())
            if cls.__module__.partition(".")[0] in known and not cls.internal
            and name != SUBDIAGRAM_TYPE}


def _description(types) -> str:
    return (f"A simwire block diagram. Generated by `simwire schema` from the loader and the "
            f"{len(types)} block types registered when it ran: simwire's own and those of the "
            f"plug-ins installed then (entry-point group {PLUGIN_GROUP}); a diagram using a "
            f"plug-in installed later needs a schema generated again. Internal types "
            f"(made by simwire inside exported FMUs) are not described. A block's parameters "
            f"are written in the block's mapping, next to its type. Regenerate the shipped "
            f"file with `{REGENERATE}`.")


# ----------------------------------------------------------------------------- sections
def _name():
    return {"type": ["string", "number", "null"],
            "description": "the diagram's name (default: the file's name); results go to out/<name>"}


def _text():
    return {"type": ["string", "null"], "description": "what the diagram is for"}


def _time():
    props = {}
    for key in TIME_KEYS:
        if key == "solver":
            props[key] = _solver()
            continue
        props[key] = {"$ref": _REF + "value.scalar", "description": f"time.{key} in s"}
    props["start"]["default"] = _json_value(TimeSpec.start)
    props["step"]["exclusiveMinimum"] = 0
    return {"type": "object", "additionalProperties": False, "required": list(TIME_REQUIRED),
            "properties": props,
            "description": "the time grid of a top diagram (a sub-diagram's is not used)"}


def _solver():
    # the loader reads the solver in any case: the enum completes, the pattern accepts RK4
    any_case = "|".join("".join(f"[{c.lower()}{c.upper()}]" if c.isalpha() else c for c in name)
                        for name in SOLVERS)
    return {"anyOf": [{"enum": list(SOLVERS)}, {"type": "string", "pattern": f"^({any_case})$"}],
            "default": TimeSpec.solver,
            "description": f"the fixed-step solver: {', '.join(SOLVERS)}"}


def _parameters():
    return {"type": ["object", "null"], "propertyNames": {"pattern": NAME_PATTERN.pattern},
            "additionalProperties": {"anyOf": [{"$ref": _REF + "value.array"},
                                               {"$ref": _REF + "data_value"}]},
            "description": "diagram parameters, usable by name in every expression of the file"}


def _data_value():
    # the keys simwire.datafile.data_value reads
    return {"type": "object", "additionalProperties": False, "required": ["data", "column"],
            "properties": {"data": {"type": ["string", "number"], "description": "the data file"},
                           "column": {"type": ["string", "number"], "description": "its column"},
                           "row": {"type": "integer", "minimum": 1, "default": 1,
                                   "description": "the data row, counted from 1"}},
            "description": "a number read from a data file: {data: FILE, column: NAME, row: N}"}


def _blocks():
    return {"type": "object", "minProperties": 1, "propertyNames": {"pattern": NAME_PATTERN.pattern},
            "additionalProperties": {"$ref": _REF + "block"},
            "description": "the blocks by name: name: {type: math.gain, k: 2}"}


def _connect():
    endpoint = ENDPOINT_PATTERN.pattern.removeprefix("^").removesuffix("$")  # to build a whole line
    line = rf"^{endpoint}->\s*(\[{endpoint}(,{endpoint})*\]|{endpoint})\s*$"
    targets = {"type": "array", "minItems": 1, "items": {"$ref": _REF + "endpoint"}}
    mapping = {"type": "object", "additionalProperties": False, "required": ["from", "to"],
               "properties": {"from": {"$ref": _REF + "endpoint"},
                              "to": {"anyOf": [{"$ref": _REF + "endpoint"}, targets]}}}
    return {"type": ["array", "null"],
            "items": {"anyOf": [{"type": "string", "pattern": line,
                                 "description": "a.out -> b.in  or  a.out -> [b.in, c.in]"},
                                mapping]},
            "description": "the connections, one per line: a.out -> b.in"}


def _exposed(section):
    many = {"type": "array", "minItems": 1, "items": {"$ref": _REF + "endpoint"}}
    if section == "outputs":  # an exposed output names exactly one block.port
        many["maxItems"] = 1
    return {"type": ["object", "null"], "propertyNames": {"pattern": NAME_PATTERN.pattern},
            "additionalProperties": {"anyOf": [{"$ref": _REF + "endpoint"}, many]},
            "description": f"the {section} a sub-diagram exposes: name -> block.port"}


def _options():
    props = {}
    for key, allowed in OPTIONS.items():
        doc = _OPTION_DOCS.get(key, "")
        if isinstance(allowed, str):  # a number, described by the string
            props[key] = _number_option(key in WHOLE_OPTIONS)
            doc = f"{doc}; {allowed}" if doc else allowed
            if key in _OPTION_DEFAULTS:
                props[key]["default"] = _OPTION_DEFAULTS[key]
                doc += f" (default {_OPTION_DEFAULTS[key]:g})"
        else:
            props[key] = {"enum": list(allowed)}
        props[key]["description"] = doc or f"one of {', '.join(map(str, allowed))}"
    return {"type": ["object", "null"], "additionalProperties": False, "properties": props,
            "description": "run options of the diagram"}


def _number_option(whole):
    if whole:
        return {"anyOf": [{"type": "integer", "minimum": 1}, {"type": "string", "pattern": _WHOLE_TEXT}]}
    return {"anyOf": [{"type": "number", "exclusiveMinimum": 0},
                      {"type": "string", "pattern": _NUMBER_TEXT}]}


#: the schema of each top-level key of the loader (a new key in TOP_KEYS needs one here)
_SECTIONS = {"name": _name, "description": _text, "time": _time, "parameters": _parameters,
             "blocks": _blocks, "connect": _connect, "inputs": lambda: _exposed("inputs"),
             "outputs": lambda: _exposed("outputs"), "options": _options}


# ----------------------------------------------------------------------------- blocks
def _block(types) -> dict:
    """A block: its ``type`` from the known ones, then the branch of that type."""
    names = [*types, SUBDIAGRAM_TYPE]
    branches = [_branch(name, _type_schema(cls, name)) for name, cls in types.items()]
    branches.append(_branch(SUBDIAGRAM_TYPE, _subdiagram()))
    return {"type": "object", "required": ["type"],
            "properties": {"type": {"enum": names, "description": "the block type (simwire blocks "
                                    f"lists them), or '{SUBDIAGRAM_TYPE}' to include a sub-diagram"}},
            "allOf": branches}


def _branch(name, then) -> dict:
    return {"if": {"required": ["type"], "properties": {"type": {"const": name}}}, "then": then}


def _type_schema(cls, name) -> dict:
    """The mapping of one block type: its ``type`` and its parameters, nothing else."""
    about = _about(cls, name)
    props = {"type": {"const": name, "description": about}}
    props.update((prm.name, _param(prm)) for prm in cls.params)
    schema = {"description": about.partition("\n")[0], "properties": props, "additionalProperties": False}
    required = [prm.name for prm in cls.params if prm.required]
    if required:
        schema["required"] = required
    return schema


def _about(cls, name) -> str:
    """What ``simwire blocks NAME`` says in short: summary, kind and ports."""
    lines = [f"{name}: {cls.summary()}".rstrip(": "), f"kind: {cls.kind}"]
    for title, ports in (("inputs", cls.inputs), ("outputs", cls.output_ports)):
        if ports:
            lines.append(f"{title}: " + "; ".join(_port(port) for port in ports))
        elif title == "inputs" and cls.variadic_inputs:
            lines.append("inputs: any name you wire to it")
    return "\n".join(lines)


def _port(port) -> str:
    width = ("inherited" if port.width is None else
             f"parameter {port.width}" if isinstance(port.width, str) else port.width)
    parts = [port.name + (f" (also {', '.join(port.aliases)})" if port.aliases else "")]
    parts += [f"[{port.unit}]"] if port.unit else []
    parts.append(f"width {width}" + (", optional" if port.optional else ""))
    parts += [port.doc] if port.doc else []
    return " ".join(parts)


def _param(prm) -> dict:
    """One parameter: the schema of its kind with its doc, unit and default."""
    schema = {"enum": list(prm.choices)} if prm.kind == "choice" else {"$ref": _REF + f"value.{prm.kind}"}
    default = "required" if prm.required else _default_text(prm.default)
    unit = f" [{prm.unit}]" if prm.unit else ""
    kind = f"one of {', '.join(map(str, prm.choices))}" if prm.kind == "choice" else prm.kind
    schema["description"] = f"{prm.doc}{unit} ({kind}, default {default})".strip()
    if not prm.required and _json_value(prm.default) is not None:
        schema["default"] = _json_value(prm.default)
    return schema


def _default_text(value) -> str:
    shown = _json_value(value)
    return "none (set by the block)" if shown is None else json.dumps(shown)


def _json_value(value):
    """A default as JSON, or None where it has none; a non-finite number becomes the
    expression the loader reads for it (``-inf``), an exact fraction its text (``1/3``)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        items = [_json_value(v) for v in value]
        return None if any(v is None for v in items) else items
    if isinstance(value, (bool, str)):
        return value
    if isinstance(value, Fraction):
        return int(value) if value.denominator == 1 else f"{value.numerator}/{value.denominator}"
    if isinstance(value, Integral):
        return int(value)
    if isinstance(value, Real):
        number = float(value)
        if math.isnan(number):
            return None
        return number if math.isfinite(number) else ("inf" if number > 0 else "-inf")
    return None


def _subdiagram() -> dict:
    """A ``type: diagram`` block: the file to include and values for its parameters."""
    return {"description": f"a sub-diagram: the blocks of the YAML file '{SUBDIAGRAM_FILE}', named "
                           "name/inner; the other keys give values to its parameters",
            "properties": {"type": {"const": SUBDIAGRAM_TYPE},
                           SUBDIAGRAM_FILE: {"type": ["string", "number"],
                                             "description": "the sub-diagram's YAML file, next to "
                                                            "this one"}},
            "required": [SUBDIAGRAM_FILE],
            "propertyNames": {"pattern": NAME_PATTERN.pattern},
            "additionalProperties": {"$ref": _REF + "value.array",
                                     "description": "a value for the sub-diagram's parameter of "
                                                    "this name"}}

