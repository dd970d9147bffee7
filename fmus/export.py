"""Export a block, a sub-diagram or a whole diagram as an FMI 2.0 (C back end: or 3.0) co-simulation FMU.

The exported *unit* is a set of blocks of a diagram.  Its interface follows from the
diagram's wiring:

- **inputs**: the unit's inputs driven from outside it, and its optional inputs left
  unconnected (every input of a single exported block).  One outside signal driving
  several inputs of the unit is one FMU input.
- **outputs**: outputs read outside the unit (by other blocks or by recorders) and
  outputs read by nobody (every output of a single exported block).
- **parameters**: the numeric parameters of the unit's blocks (causality ``parameter``),
  with the diagram's values as start values, their units and docs.

Vector signals and parameters become scalar variables ``name[0]``, ``name[1]``, ...
(matrices ``name[i,j]``), 0-based as everywhere in simwire.  Names: a single block's
variables are its port and parameter names; a selection's are ``block_port`` (ports) and
``block.param`` (parameters), or the names a top diagram exposes in ``inputs:`` /
``outputs:``, or, for recorded outputs of a whole diagram, the recorder's input name.  A
sub-diagram exported on its own (``--subsystem sub``) names its ports after its declared
interface (its file's ``inputs: {u: pid.in}``, ``outputs: {y: motor.angle}``: ``u``, ``y``);
a port outside that interface (an inner output read by nobody) keeps ``block_port``.

The model description (:func:`model_description`) is the same for both back ends:
``generationTool="simwire <version>"``, units in ``UnitDefinitions``, descriptions from
the port and parameter docs, ``DefaultExperiment`` from the diagram's ``time`` section
(its step is the FMU's natural communication step) and ``ModelStructure/Outputs`` with
the direct dependencies on inputs computed from the blocks' :meth:`feeds`.  Back ends:
:mod:`simwire.fmus.export_python` (pythonfmu) and :mod:`simwire.fmus.export_c` (native).
"""

from __future__ import annotations

import datetime
import re
import uuid
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring
from xml.dom.minidom import parseString

import networkx as nx
import numpy as np

from simwire.block import NUMERIC_KINDS
from simwire.errors import DiagramError
from simwire.units import fmi_base_unit

RECORDER = "sink.recorder"


def is_sink(type_name: str) -> bool:
    """Whether blocks of this type are the master's own (recorders, to-file sinks, stop
    blocks: :attr:`Block.records`, :attr:`Block.stops_run`), never exported."""
    from simwire.block import block_class
    cls = block_class(type_name)
    return cls is not None and (cls.records or cls.stops_run)
_IDENT = re.compile(r"[^A-Za-z0-9_]")


# ----------------------------------------------------------------------------- interface
@dataclass
class UnitPort:
    """An FMU input or output port of the unit (``width`` scalar variables)."""

    name: str
    width: int
    unit: str | None
    doc: str
    #: inputs: the unit's (block, port) inputs it drives; outputs: the one (block, port)
    ends: list
    #: outputs: names of the FMU inputs it depends on at the same instant
    depends: list = field(default_factory=list)

    def names(self) -> list[str]:
        return [self.name] if self.width == 1 else [f"{self.name}[{i}]" for i in range(self.width)]


@dataclass
class UnitParam:
    """One scalar FMU parameter: element ``index`` of parameter ``param`` of ``block``."""

    name: str
    block: str
    param: str
    index: tuple
    value: float
    unit: str | None
    doc: str
    variability: str = "tunable"
    #: ``parameter``, or ``calculatedParameter`` for one a back end fixes at export
    causality: str = "parameter"


@dataclass
class Unit:
    """What is exported: blocks (in feedthrough order), ports, parameters, timing."""

    model_name: str
    diagram: object
    graph: object
    blocks: list
    inputs: list
    outputs: list
    params: list
    single: bool
    #: the diagram's stop blocks (``sink.stop``) the unit computes the input of: the
    #: exported C ends the simulation where one of them would end the run (not a block
    #: of the unit: it has no port; see :func:`watched_stops`)
    stops: list = field(default_factory=list)

    @property
    def h(self):
        return self.graph.h

    @property
    def t0(self) -> float:
        return float(self.diagram.time.start)

    def variables(self):
        """``(name, causality, port or param, element)`` of every scalar variable, by value
        reference (0-based): inputs, then outputs, then parameters."""
        out = []
        for causality, ports in (("input", self.inputs), ("output", self.outputs)):
            for port in ports:
                out += [(n, causality, port, i) for i, n in enumerate(port.names())]
        out += [(prm.name, "parameter", prm, 0) for prm in self.params]
        return out


def identifier(name: str) -> str:
    """A C identifier (and file name) made from ``name``."""
    ident = _IDENT.sub("_", str(name)) or "unit"
    return ident if not ident[0].isdigit() else "_" + ident


def select(diagram, block: str | None = None, subsystem: str | None = None) -> list[str]:
    """Names of the blocks to export: one block, a prefix (or comma list), or all."""
    names = [n for n, spec in diagram.blocks.items() if not is_sink(spec.type)]
    if block is not None and subsystem is not None:
        raise DiagramError("give --block or --subsystem, not both")
    if block is not None:
        spec = diagram.blocks.get(block)
        if spec is None:
            raise DiagramError(f"no block '{block}' in {diagram.file} (blocks: {', '.join(names)})")
        if is_sink(spec.type):
            raise DiagramError(f"'{block}' is a {spec.type}; recorders, to-file and stop sinks are not exported")
        return [block]
    if subsystem is None:
        return names
    chosen = []
    for item in (s.strip() for s in subsystem.split(",")):
        hits = [n for n in names if n == item or n.startswith(item.rstrip("/") + "/")]
        if not hits:
            raise DiagramError(f"--subsystem {item!r} matches no block of {diagram.file} "
                               f"(blocks: {', '.join(names)})")
        chosen += [n for n in hits if n not in chosen]
    return chosen


def _port_graph(graph, chosen):
    """Ports of the unit as a directed graph: wires inside it and feedthrough in blocks."""
    g = nx.DiGraph()
    for (dst, port), conn in graph.drivers.items():
        if dst in chosen and conn.src[0] in chosen:
            g.add_edge((conn.src[0], conn.src[1], "out"), (dst, port, "in"))
    for name in chosen:
        for out, ins in graph.blocks[name].feeds().items():
            g.add_node((name, out, "out"))
            for inp in ins:
                g.add_edge((name, inp, "in"), (name, out, "out"))
    return g


def _local(name, prefix):
    return name[len(prefix):] if prefix and name.startswith(prefix) else name


def _exposed_names(diagram):
    """``{(block, port): name}`` of the top diagram's ``inputs:`` and ``outputs:``."""
    names = {}
    for name, item in list(diagram.inputs.items()) + list(diagram.outputs.items()):
        ends = item[0] if isinstance(item[0], list) else [item[0]]
        for end in ends:
            names[tuple(end)] = name
    return names


def subdiagram_interface(diagram, subsystem: str | None) -> dict:
    """``{(block, port): name}`` of the declared interface of the sub-diagram ``subsystem``
    names (``--subsystem sub``, also ``a/b`` for a nested one): its file's ``inputs:`` and
    ``outputs:`` (``u: pid.in``), mapped to the flat diagram's blocks (``sub/pid``), through
    sub-diagrams of its own.  Empty when ``subsystem`` is not one sub-diagram (a comma list,
    a block, nothing) or its file declares no interface."""
    from simwire.yamlio import load_file
    if not subsystem or "," in subsystem or not diagram.file:
        return {}
    docs = {}

    def doc_of(path):
        if path not in docs:
            doc = load_file(path)
            docs[path] = doc if isinstance(doc, dict) else {}
        return docs[path]

    def sub_file(path, block):
        spec = (doc_of(path).get("blocks") or {}).get(block)
        if not isinstance(spec, dict) or spec.get("type") != "diagram" or not isinstance(spec.get("file"), str):
            return None
        return (Path(path).parent.resolve() / spec["file"]).resolve()

    def ends(path, prefix, section, name, depth=0):
        raw = (doc_of(path).get(section) or {})
        refs = raw.get(name) if isinstance(raw, dict) else None
        refs = refs if isinstance(refs, list) else [refs] if refs is not None else []
        out = []
        for ref in refs:
            match = re.match(r"^\s*([A-Za-z_][A-Za-z0-9_/]*)\.([A-Za-z_][A-Za-z0-9_]*)\s*$", str(ref))
            if not match:
                continue
            block, port = match.groups()
            inner = sub_file(path, block) if depth < 32 else None
            if inner is not None:
                out += ends(inner, f"{prefix}{block}/", section, port, depth + 1)
            else:
                out.append((prefix + block, port))
        return out

    path, prefix = Path(diagram.file).resolve(), ""
    for part in subsystem.strip().strip("/").split("/"):
        path = sub_file(path, part)
        if path is None:
            return {}
        prefix += part + "/"
    names = {}
    for section in ("inputs", "outputs"):
        raw = doc_of(path).get(section)
        for name in (raw if isinstance(raw, dict) else {}):
            for end in ends(path, prefix, section, name):
                names.setdefault(end, str(name))
    return names


def build_unit(diagram, graph, chosen: list[str], model_name: str | None = None,
               interface: dict | None = None) -> Unit:
    """The interface of the blocks ``chosen`` of a compiled diagram.

    Parameters
    ----------
    diagram : Diagram
        The loaded (flat) diagram.
    graph : CompiledGraph
        From :func:`simwire.compiler.compile_graph` of that diagram.
    chosen : list of str
        Block names (:func:`select`).
    model_name : str, optional
        FMU model name / identifier (default: the block or prefix, or the diagram name).
    interface : dict, optional
        ``{(block, port): name}``: the declared interface of the sub-diagram exported
        (:func:`subdiagram_interface`); its ports take these names.
    """
    single = len(chosen) == 1
    interface = interface or {}
    chosen_set = set(chosen)
    common = _common_prefix(chosen) if not single else ""
    exposed = _exposed_names(diagram)
    readers = {}
    for (dst, port), conn in graph.drivers.items():
        readers.setdefault(conn.src, []).append((dst, port))
    all_blocks = graph.blocks

    def port_name(block, port, direction):
        if single:
            return port
        if (block, port) in interface:
            return interface[(block, port)]
        if (block, port) in exposed:
            return exposed[(block, port)]
        if direction == "out":
            recs = [p for (b, p) in readers.get((block, port), ()) if all_blocks[b].type_name == RECORDER]
            if recs and len(chosen) == sum(1 for b in all_blocks.values() if not is_sink(b.type_name)):
                return recs[0]
        return identifier(f"{_local(block, common)}_{port}")

    order = [n for n in graph.order if n in chosen_set]
    inputs, by_source = [], {}
    for name in order:
        blk = all_blocks[name]
        for port in blk.input_names():
            conn = graph.drivers.get((name, port))
            if conn is not None and conn.src[0] in chosen_set:
                continue
            decl = blk.port(port, "in")
            # one FMU input per outside source, and per declared interface input (unconnected)
            key = conn.src if conn is not None else ("interface", interface.get((name, port)))
            if key[1] is not None and key in by_source:
                by_source[key].ends.append((name, port))
                continue
            item = UnitPort(port_name(name, port, "in"), blk.in_widths.get(port, 1),
                            decl.unit if decl else None, decl.doc if decl else "", [(name, port)])
            inputs.append(item)
            if key[1] is not None:
                by_source[key] = item
    outputs = []
    for name in order:
        blk = all_blocks[name]
        for port in blk.output_names():
            users = readers.get((name, port), [])
            if not single and users and all(b in chosen_set for b, _p in users):
                continue
            decl = blk.port(port, "out")
            outputs.append(UnitPort(port_name(name, port, "out"), blk.out_widths[port],
                                    decl.unit if decl else None, decl.doc if decl else "", [(name, port)]))
    _check_unique([p.name for p in inputs + outputs], "port")
    g = _port_graph(graph, chosen_set)
    for out in outputs:
        node = (out.ends[0][0], out.ends[0][1], "out")
        out.depends = [i.name for i in inputs
                       if any(g.has_node((b, p, "in")) and nx.has_path(g, (b, p, "in"), node)
                              for b, p in i.ends)]
    params = unit_params(all_blocks, order, single, common)
    name = model_name or identifier(chosen[0] if single else (common.rstrip("/") or diagram.name))
    return Unit(identifier(name), diagram, graph, order, inputs, outputs, params, single,
                watched_stops(graph, chosen_set, common) if not single else [])


def watched_stops(graph, chosen, prefix="") -> list:
    """The stop blocks (:attr:`Block.stops_run`) whose input an export of the blocks
    ``chosen`` computes, inside the sub-diagram ``prefix`` (``""``: the whole diagram), in
    diagram order."""
    stops = []
    for name in graph.order:
        blk = graph.blocks[name]
        conn = graph.drivers.get((name, "in"))
        if getattr(blk, "stops_run", False) and name.startswith(prefix) and conn is not None \
                and conn.src[0] in chosen:
            stops.append(name)
    return stops


def _common_prefix(names):
    """The ``a/b/`` prefix all names share (sub-diagram blocks), or ''."""
    parts = [n.split("/")[:-1] for n in names]
    prefix = []
    for level in zip(*parts):
        if len(set(level)) != 1:
            break
        prefix.append(level[0])
    return "/".join(prefix) + "/" if prefix else ""


def _check_unique(names, what):
    seen = set()
    for n in names:
        if n in seen:
            raise DiagramError(f"two FMU {what}s would both be called '{n}'; name them with the "
                               f"diagram's inputs:/outputs: sections")
        seen.add(n)


def element_names(name, shape):
    """``name``, ``name[i]`` or ``name[i,j]`` with the element indices, for a value shape."""
    if shape == ():
        return [(name, ())]
    return [(f"{name}[{','.join(map(str, idx))}]", idx) for idx in np.ndindex(*shape)]


def unit_params(blocks, order, single, common) -> list[UnitParam]:
    """Numeric parameters of the blocks as scalar FMU parameters (python back end).

    Numeric kinds are ``tunable``; sample times and offsets (``time``) are ``fixed``
    (they set the schedule when the FMU initializes).  Strings, choices, booleans and
    integers shape the unit and are not exported.
    """
    params = []
    for name in order:
        blk = blocks[name]
        if blk.type_name.startswith("fmu"):
            continue
        for prm in blk.params:
            value = getattr(blk.p, prm.name, None)
            if value is None or (prm.kind not in NUMERIC_KINDS and prm.kind != "time"):
                continue
            base = prm.name if single else f"{identifier(_local(name, common))}.{prm.name}"
            arr = np.asarray(float(value) if prm.kind == "time" else value, dtype=float)
            for vname, idx in element_names(base, arr.shape):
                params.append(UnitParam(vname, name, prm.name, idx, float(arr[idx]), prm.unit,
                                        param_doc(prm), "fixed" if prm.kind == "time" else "tunable"))
    return params


def param_doc(prm) -> str:
    default = "required" if prm.required else repr(prm.default)
    return f"{prm.doc} (block default {default})".strip()


# ----------------------------------------------------------------------------- loading
def load_unit(diagram_path, block=None, subsystem=None, model_name=None, overrides=None) -> Unit:
    """Load and compile a diagram and return the interface of the part to export."""
    from simwire.compiler import compile_graph
    from simwire.diagram import load_diagram
    diagram = load_diagram(diagram_path, overrides=overrides)
    graph = compile_graph(diagram)
    if graph.h is None:
        raise DiagramError(f"{diagram.file}: time.step is needed (it is the FMU's internal step)")
    chosen = select(diagram, block, subsystem)
    return build_unit(diagram, graph, chosen, model_name,
                      interface=subdiagram_interface(diagram, subsystem) if block is None else None)


def fmt_time(value) -> str:
    """A time value for YAML: an exact fraction stays a fraction (``10/699``)."""
    if isinstance(value, Fraction):
        return str(value.numerator) if value.denominator == 1 else f"{value.numerator}/{value.denominator}"
    return repr(float(value))


# ----------------------------------------------------------------------------- XML
def _fmt_real(x) -> str:
    x = float(x)
    if np.isposinf(x):
        return "INF"
    if np.isneginf(x):
        return "-INF"
    return repr(x)


def model_description(unit: Unit, *, guid: str, backend: str, params=None,
                      needs_tool: bool = False, source_files=(), note: str = "",
                      discrete=None, fmu_state: bool = False) -> str:
    """The ``modelDescription.xml`` text of an exported unit.

    Parameters
    ----------
    unit : Unit
    guid : str
        Also compiled into the native FMU, which checks it on instantiation.
    backend : {"python", "c"}
        Named in the description.
    params : list of UnitParam, optional
        The parameters this back end exports (default: ``unit.params``).
    needs_tool : bool
        ``needsExecutionTool`` (true for the Python-backed FMU: it needs a Python).
    source_files : sequence of str
        C files in the FMU's ``sources/`` folder (listed in ``CoSimulation/SourceFiles``).
    note : str
        Appended to the description text (the C back end lists its fixed parameters).
    discrete : sequence of int, optional
        Value references of the outputs declared ``variability="discrete"`` (default
        :func:`discrete_outputs`: the outputs of blocks with a sample time); the others
        are ``continuous``.
    fmu_state : bool
        ``canGetAndSetFMUstate`` and ``canSerializeFMUstate`` (the C FMU always; the
        Python-backed one unless the unit holds an imported FMU).
    """
    from simwire import __version__
    params = unit.params if params is None else params
    discrete = set(discrete_outputs(unit) if discrete is None else discrete)
    d = unit.diagram
    what = (f"block '{unit.blocks[0]}' ({unit.graph.blocks[unit.blocks[0]].type_name})" if unit.single
            else f"{len(unit.blocks)} blocks ({', '.join(unit.blocks)})")
    root = Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": unit.model_name, "guid": guid,
        "description": f"{what} of diagram '{d.name}' ({Path(d.file).name}, sha256 {d.hash[:16]}), "
                       f"exported by simwire ({backend} back end); internal step {float(unit.h):g} s, "
                       f"solver {d.time.solver}{note}",
        "generationTool": f"simwire {__version__}",
        "generationDateAndTime": datetime.datetime.now(datetime.timezone.utc)
        .replace(microsecond=0).isoformat().replace("+00:00", "Z"),
        "variableNamingConvention": "structured", "numberOfEventIndicators": "0"})
    cosim = SubElement(root, "CoSimulation", {
        "modelIdentifier": unit.model_name, "needsExecutionTool": str(needs_tool).lower(),
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": str(fmu_state).lower(), "canSerializeFMUstate": str(fmu_state).lower()})
    if source_files:
        files = SubElement(cosim, "SourceFiles")
        for name in source_files:
            SubElement(files, "File", {"name": name})
    units = sorted({u for p in unit.inputs + unit.outputs for u in [p.unit] if u} |
                   {p.unit for p in params if p.unit})
    if units:
        defs = SubElement(root, "UnitDefinitions")
        for u in units:
            node = SubElement(defs, "Unit", {"name": u})
            base = fmi_base_unit(u)
            if base is not None:  # a unit the registry cannot read is declared without one
                attrs = {k: str(v) for k, v in base.exponents.items()}
                if base.factor != 1.0:
                    attrs["factor"] = repr(base.factor)
                if base.offset:
                    attrs["offset"] = repr(base.offset)
                SubElement(node, "BaseUnit", attrs)
    cats = SubElement(root, "LogCategories")
    SubElement(cats, "Category", {"name": "logStatusError", "description": "errors"})
    SubElement(cats, "Category", {"name": "logAll", "description": "all messages"})
    SubElement(root, "DefaultExperiment", {"startTime": repr(unit.t0), "stopTime": repr(float(d.time.stop)),
                                           "stepSize": repr(float(unit.h))})
    variables = SubElement(root, "ModelVariables")
    index = {}
    vr = 0
    for causality, ports in (("input", unit.inputs), ("output", unit.outputs)):
        for port in ports:
            for i, name in enumerate(port.names()):
                attrs = {"name": name, "valueReference": str(vr), "causality": causality,
                         "variability": "discrete" if causality == "output" and vr in discrete
                         else "continuous"}
                if port.doc:
                    attrs["description"] = port.doc
                sv = SubElement(variables, "ScalarVariable", attrs)
                real = {"start": "0.0"} if causality == "input" else {}
                if port.unit:
                    real["unit"] = port.unit
                SubElement(sv, "Real", real)
                vr += 1
                index[(causality, name)] = vr  # 1-based index into ModelVariables
    for prm in params:
        # a calculated parameter (fixed at export) shows its value as an approximate start
        attrs = {"name": prm.name, "valueReference": str(vr), "causality": prm.causality,
                 "variability": prm.variability,
                 "initial": "exact" if prm.causality == "parameter" else "approx"}
        if prm.doc:
            attrs["description"] = prm.doc
        sv = SubElement(variables, "ScalarVariable", attrs)
        real = {"start": _fmt_real(prm.value)}
        if prm.unit:
            real["unit"] = prm.unit
        SubElement(sv, "Real", real)
        vr += 1
    structure = SubElement(root, "ModelStructure")
    if unit.outputs:
        outs = SubElement(structure, "Outputs")
        inits = SubElement(structure, "InitialUnknowns")
        inputs_of = {p.name: p for p in unit.inputs}
        for port in unit.outputs:
            deps = [str(index[("input", n)]) for name in port.depends for n in inputs_of[name].names()]
            for name in port.names():
                attrs = {"index": str(index[("output", name)]), "dependencies": " ".join(deps)}
                if deps:
                    attrs["dependenciesKind"] = " ".join(["dependent"] * len(deps))
                SubElement(outs, "Unknown", attrs)
                SubElement(inits, "Unknown", {"index": str(index[("output", name)])})
    calculated = [i for i, prm in enumerate(params) if prm.causality == "calculatedParameter"]
    if calculated:
        if not unit.outputs:
            inits = SubElement(structure, "InitialUnknowns")
        first = sum(p.width for p in unit.inputs + unit.outputs) + 1  # 1-based index of params[0]
        for i in calculated:  # fixed at export: they depend on nothing
            SubElement(inits, "Unknown", {"index": str(first + i), "dependencies": ""})
    return parseString(tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8").decode()


def discrete_outputs(unit: Unit) -> list[int]:
    """Value references of the FMU outputs that change on sample hits only: the outputs of
    blocks with a sample time (``kind == "discrete"``), held between their hits.  Both back
    ends declare them ``variability="discrete"`` (:func:`model_description`)."""
    vrs, vr = [], sum(p.width for p in unit.inputs)
    for port in unit.outputs:
        is_discrete = unit.graph.blocks[port.ends[0][0]].kind == "discrete"
        for _j in range(port.width):
            if is_discrete:
                vrs.append(vr)
            vr += 1
    return vrs


def new_guid(unit: Unit, backend: str) -> str:
    """A GUID for one export (random: two exports are two different FMUs)."""
    return "{" + str(uuid.uuid4()) + "}"


# ----------------------------------------------------------------------------- entry point
def export_fmu(diagram_path, output, *, block=None, subsystem=None, backend="python",
               model_name=None, overrides=None, cc=None, fmi_version=2) -> Path:
    """Export a block, a sub-diagram or a whole diagram of a diagram file as an FMU.

    Parameters
    ----------
    diagram_path : str or Path
        The diagram YAML file (or a shipped diagram's name).
    output : str or Path
        The ``.fmu`` file to write (folders are created).
    block : str, optional
        Export this block alone.
    subsystem : str, optional
        Export the blocks under this prefix (a sub-diagram's ``name/``), or a comma list of
        block names and prefixes.  Neither ``block`` nor ``subsystem``: the whole diagram
        less its recorders.
    backend : {"python", "c"}
        ``python``: pythonfmu, runs simwire's own block code (needs Python on the target,
        see :mod:`simwire.fmus.export_python`).  ``c``: generated C compiled with the system
        C compiler from the native engine's C, any blocks that have it
        (:mod:`simwire.fmus.export_c`).
    model_name : str, optional
        Model name and identifier (default: the block name, the prefix or the diagram name).
    overrides : dict, optional
        ``--set`` style overrides applied when loading the diagram.
    cc : str, optional
        C compiler (default ``$CC`` or ``cc``), for the C back end.
    fmi_version : {2, 3}
        The FMI version of the FMU: 2 (FMI 2.0, the default; both back ends) or 3 (FMI 3.0
        co-simulation, the C back end only: :func:`simwire.fmus.export_c.fmi3_description`).

    Returns
    -------
    Path
        The FMU written.

    Raises
    ------
    DiagramError
        A bad selection, or a block the chosen back end cannot export (with the reason).
    """
    output = Path(output)
    if output.suffix != ".fmu":
        raise DiagramError(f"the output file must end in .fmu, got '{output}'")
    from .export_c import check_version
    fmi_version = check_version(fmi_version)
    if fmi_version == 3 and backend == "python":
        raise DiagramError("FMI 3.0 export needs --backend c (the python back end, pythonfmu, "
                           "writes FMI 2.0 only)")
    unit = load_unit(diagram_path, block, subsystem, model_name or (output.stem if output.stem else None),
                     overrides)
    output.parent.mkdir(parents=True, exist_ok=True)
    if backend == "python":
        from .export_python import build_python_fmu
        return build_python_fmu(unit, output)
    if backend == "c":
        from .export_c import build_c_fmu
        return build_c_fmu(unit, output, cc=cc, fmi_version=fmi_version)
    raise DiagramError(f"unknown FMU back end '{backend}' (known: python, c)")


def validate(path) -> list[str]:
    """Problems found in an FMU (empty: none).

    First the archive checks the importer makes before it reads anything
    (:func:`~simwire.fmus._fmi_archive.check_archive`: a zip archive, member names that stay
    inside it, no links or special files, a bounded unpacked size, a model description),
    with the same words; then every member's checksum; then fmpy's validation.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` file (it must exist).

    Returns
    -------
    list of str
    """
    from fmpy.validation import validate_fmu
    from ._fmi_archive import ArchiveError, check_archive, verify
    path = Path(path)
    try:
        verify(check_archive(path))
    except ArchiveError as exc:
        return [f"FMU '{path.name}' {exc}"]  # as `simwire run` words it
    try:
        return list(validate_fmu(str(path)))
    except Exception as exc:  # noqa: BLE001 - fmpy and lxml raise many kinds
        return [f"fmpy's validation failed: {type(exc).__name__}: {exc}"]
