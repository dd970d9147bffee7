"""Native FMU export: the native engine's C wrapped as FMI 2.0 or 3.0, no Python on the target.

Any block or sub-diagram whose blocks all have C for the native engine
(:meth:`simwire.block.Block.native`) exports: sources, saturations, controllers with
limits and anti-windup, the serial arm, the BLDC controller, ...  The exported unit is
built exactly as for the Python back end (:func:`simwire.fmus.export_python.unit_diagram`:
the unit's blocks as a standalone diagram, one ``fmu.export_input`` block per FMU input),
compiled with ``engine="native"``, and its step is printed by the same emitter as the
native engine's loop (:meth:`simwire.native.Emitter.member_source`): the output pass of
step ``k`` (``simwire_outputs``), the discrete updates plus the solver step to ``k + 1``
(``simwire_advance``), and for communication points off the step grid the updates alone
(``simwire_update``), the output pass between grid points (``simwire_held``) and a solver
step of any length (``simwire_partial``).  The FMI 2.0 wrapper (``templates/fmu2_cs.c``)
calls them, through the version-independent C it shares with the FMI 3.0 one
(``templates/fmu_cs_common.c``: instance, output pass, stepping, FMU state):

- ``fmi2SetReal`` of an input writes the input block's parameter column (its C reads its
  value from there); of a tunable parameter, the parameter columns (and initial states)
  it maps to;
- ``fmi2GetReal`` of an output runs the output pass of the current step again when an
  input or parameter changed since (direct feedthrough sees the inputs just set);
- ``fmi2DoStep(t, H)`` takes any positive ``H`` (``canHandleVariableCommunicationStepSize``)
  and keeps the diagram's step grid ``t0 + k h`` (``t0``: fmi2SetupExperiment's start
  time): whole steps (output pass, updates and solver step) on the grid, FMU inputs held
  (zero-order hold).  A communication point off the grid, ``t_k + r``, is reached by a
  partial step: the output pass and the discrete updates of step ``k``, then the solver's
  stages with step ``r`` (discrete states and outputs held: blocks with a sample time hit
  on the grid only), the grid point ``k`` kept as the step left it; the next ``doStep``
  first completes step ``k``: with the inputs and parameters unchanged bit for bit since
  ``t_k``, by one whole step from the kept grid point (every grid point is then exactly
  that of a run on the grid), with an input changed at ``t_k + r`` (held from there), by a
  partial step ``h - r``; and goes on on the grid.  A point within ``1e-9`` of a step
  (plus the rounding of the times) of a grid point is that grid point.  Outputs read off
  the grid are the output pass at that time (the partial step's).  The partial steps use
  the solver's stages through the blocks' derivatives also where whole steps are
  collapsed into matrices; under ``expm``
  (which has no stages) they are RK4's -- for a unit of linear blocks, the only kind
  ``expm`` steps (its linear blocks are then fused, as in the diagram).  A stop time
  (fmi2SetupExperiment) off the grid is reached the same way; a step past it is an error.
  A stop block of the diagram whose input the unit computes (``Unit.stops``) ends the
  simulation at the grid point where its input is nonzero after the output pass (as it
  ends a run): the instance stays there and ``fmi2DoStep`` returns ``fmi2Discard``, with
  ``fmi2GetBooleanStatus(fmi2Terminated)`` true and ``fmi2LastSuccessfulTime`` that time
  (FMI 3.0: ``terminateSimulation``, status OK); a later step is an error;
- the FMU state (``canGetAndSetFMUstate``, ``canSerializeFMUstate``) is every field the
  calls evolve (states, signals, inputs and parameters, position on the grid including a
  pending partial step and its kept grid point, failure flags); serialized with a magic,
  a format version, this FMU's GUID hash, the size and a checksum, and refused with a
  logged reason otherwise;
- outputs of blocks with a sample time are declared ``variability="discrete"``.

So on the step grid the FMU computes what simwire's native engine computes for these
blocks with inputs held over each communication step, to the bit at the exported
parameter values, also after communication points off it whose inputs held (the split
step completed whole); at those points, the partial step to them.

Parameters: an FMU parameter stays settable where the block's C reads its value as it
is -- found by perturbation: the unit compiled with the parameter changed differs from
the exported one only in parameter columns (or initial-state entries) that hold the new
value, and prints the same C.  Those parameters keep the causality ``parameter`` and are
written into their columns when set.  Every other numeric parameter (one the block
transforms before its C sees it, one that changes the C, a sample time) is fixed at
export: it is listed as ``causality="calculatedParameter" variability="fixed"`` with its
value, and named in the model description's description text.

Not exported: blocks that need Python while running (``source.noise`` draws its numbers
in Python, FMU blocks call their FMUs through simwire), blocks without C, blocks reading
data files.  These raise :class:`~simwire.errors.DiagramError` saying which block and why.

The FMU holds ``binaries/linux64/<id>.so`` (compiled with :data:`simwire.cbuild.CFLAGS`,
``-std=c99``, links libc and libm only), the generated ``sources/<id>.c`` and the FMI 2.0
headers it was compiled with (fmpy's copies).

FMI 3.0 (``fmi_version=3``, ``simwire export-fmu --backend c --fmi-version 3``): the same
member functions and the same stepping (grid, partial steps, stop time, FMU state: the C of
``templates/fmu_cs_common.c``) in ``templates/fmu3_cs.c``: ``fmi3InstantiateCoSimulation``
(the instantiation token is the GUID; ``eventModeUsed`` and required intermediate variables are refused: no event mode, no
intermediate update), ``fmi3EnterInitializationMode`` takes the start and stop times
(fmi2SetupExperiment's), ``fmi3DoStep`` returns no events, no termination request, no early
return and ``lastSuccessfulTime`` = where the FMU is, ``fmi3Get/SetFloat64`` are scalar
(``nValues == nValueReferences``), the FMU state functions as in FMI 2.0 (their own
serialization magic).  Every other FMI 3.0 function is present (importers such as FMPy bind
them all) and returns ``fmi3Error`` with a logged reason; other variable types with no value
references asked for return ``fmi3OK``.  The model description (:func:`fmi3_description`) is
the FMI 2.0 one in FMI 3.0's words, plus the independent variable ``time`` (value reference
after the parameters); the binary is ``binaries/x86_64-linux/<id>.so`` (FMI 3.0's platform
tuple), with the FMI 3.0 headers and ``sources/buildDescription.xml``.
"""

from __future__ import annotations

import os
import shutil
import string
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from simwire.block import NUMERIC_KINDS
from simwire.errors import DiagramError

from .export import Unit, new_guid, model_description

_TEMPLATE = Path(__file__).parent / "templates" / "fmu2_cs.c"
#: the C wrapper of each FMI version (the same member functions inside)
TEMPLATES = {2: _TEMPLATE, 3: Path(__file__).parent / "templates" / "fmu3_cs.c"}
#: the version-independent C both wrappers paste in (``${common}``): the instance, the
#: output pass, the stepping with partial steps, the FMU state and its serialization
COMMON_TEMPLATE = Path(__file__).parent / "templates" / "fmu_cs_common.c"
#: the FMI 2.0 headers copied into ``sources/``
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
#: the headers of each FMI version
VERSION_HEADERS = {2: HEADERS, 3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
#: ``binaries/<platform>`` of each FMI version (FMI 3.0 names platforms by tuple)
PLATFORMS = {2: "linux64", 3: "x86_64-linux"}
FMI_VERSIONS = (2, 3)


def fmi_headers() -> Path:
    """The folder of fmpy's FMI 2.0 and 3.0 headers (fmi2Functions.h, fmi3Functions.h, ...)."""
    import fmpy
    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise DiagramError(f"fmpy's FMI headers not found in {folder}")
    return folder


def check_version(fmi_version) -> int:
    """``fmi_version`` as 2 or 3 (raises DiagramError for any other)."""
    try:
        number = float(fmi_version)
    except (TypeError, ValueError):
        number = None
    if number not in FMI_VERSIONS:
        raise DiagramError(f"unknown FMI version {fmi_version!r} (known: 2, 3)")
    return int(number)


# ----------------------------------------------------------------------------- the unit's model
@dataclass
class Member:
    """The compiled standalone diagram of a unit and its C (one member)."""

    model: object
    emitter: object
    source: str
    names: dict          # diagram block name -> standalone block name
    P: np.ndarray        # row 0 of the emitter's parameter matrix
    x0: np.ndarray
    xd0: np.ndarray
    s0: np.ndarray


def unit_spec(unit: Unit) -> tuple[dict, dict]:
    """The unit as a standalone diagram dict and the block renames.

    :func:`simwire.fmus.export_python.unit_diagram`'s diagram, except that a parameter
    naming a data file (a robot model) is given as the absolute path the block read:
    the file is read when the C is generated, and the FMU does not need it.
    """
    from .export_python import unit_diagram
    files = {}
    for name in unit.blocks:
        blk, spec = unit.graph.blocks[name], unit.diagram.blocks[name]
        for prm in blk.params:
            if prm.kind == "file" and prm.name in spec.values:
                files[(name, prm.name)] = str(Path(getattr(blk.p, prm.name)).resolve())
    spec, names = unit_diagram(unit, files)
    if files:
        spec["description"] = (f"blocks {', '.join(unit.blocks)} of {Path(unit.diagram.file).name}, "
                               f"exported as a C FMU")
    return spec, names


def _copy_files(spec, folder: Path) -> None:
    """Copy the data files the unit's blocks read (absolute paths, set by :func:`unit_spec`)
    next to its standalone diagram, where a confined file may be read; the C holds their
    values afterwards, so the FMU does not need them."""
    for i, block in enumerate(spec["blocks"].values()):
        for key, value in block.items():
            if isinstance(value, str) and Path(value).is_absolute() and Path(value).is_file():
                local = f"data_{i}_{Path(value).name}"
                shutil.copyfile(value, folder / local)
                block[key] = local


def unit_member(unit: Unit, overrides: dict | None = None) -> Member:
    """Compile the unit's standalone diagram for the native engine and print its C.

    Parameters
    ----------
    unit : Unit
    overrides : dict, optional
        ``block.param`` overrides (standalone block names).

    Raises
    ------
    DiagramError
        A block has no C, or needs Python while running.
    """
    from simwire.compiler import compile as compile_model
    from simwire.diagram import load_diagram

    spec, names = unit_spec(unit)
    with tempfile.TemporaryDirectory(prefix="simwire_cunit_") as tmp:
        _copy_files(spec, Path(tmp))
        path = Path(tmp) / "unit.yaml"
        path.write_text(yaml.safe_dump(spec, sort_keys=False))
        diagram = load_diagram(path, overrides=overrides)
        model = compile_model(diagram, engine="native", warn=False)
    emitter = model.native_emitter()
    source = emitter.member_source()
    P = np.asarray(emitter.P, dtype=float)[0].copy()
    x0 = np.asarray(model.x0, dtype=float).reshape(-1) if model.nx else np.zeros(0)
    xd0 = np.hstack(model.xd0)[0].astype(float) if model.xd0 else np.zeros(0)
    s0 = np.zeros(emitter.S_width)
    for slot, value in enumerate(model.signals0):
        off = emitter.S_off[slot]
        s0[off:off + value.shape[1]] = np.asarray(value, dtype=float)[0]
    return Member(model, emitter, source, names, P, x0, xd0, s0)


def output_slot(model, name: str, port: str) -> int:
    """The signal slot of output ``port`` of block ``name`` (standalone names), also when
    the block is part of a fused linear group (its port is then ``name.port`` of the group)."""
    if (name, port) in model.slots:
        return model.slots[(name, port)]
    for (block, group_port), slot in model.slots.items():
        if group_port == f"{name}.{port}" and block in model.blocks:
            return slot
    raise DiagramError(f"output {name}.{port} of the unit has no signal in its compiled model")


def _perturbed(value: np.ndarray) -> np.ndarray:
    """Distinct, ordinary new values for the elements of a parameter (signs kept)."""
    flat = value.reshape(-1)
    out = np.empty_like(flat)
    for i, v in enumerate(flat):
        if not np.isfinite(v):
            out[i] = np.copysign(1.0e6 + 17.0 * i, v)
        elif v == 0.0:
            out[i] = 0.0390625 * (i + 1)
        else:
            out[i] = v * (1.0 + 0.0390625 * (i + 1)) + np.copysign(1e-3, v)
    return out.reshape(value.shape)


def _same(a, b) -> bool:
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def parameter_targets(unit: Unit, base: Member) -> dict:
    """Where each settable FMU parameter goes: ``{param name: [(array, index), ...]}``.

    ``array`` is ``"p"`` (a parameter column), ``"x"`` or ``"xd"`` (an initial continuous
    or discrete state).  A parameter is settable when the unit compiled with it changed
    (all elements of the block parameter at once, each to a different value) prints the
    same C and differs only in entries that hold an element's new value where the
    exported unit holds its old one.  Parameters not in the result are fixed at export.
    """
    groups = {}
    for prm in unit.params:
        if prm.variability == "tunable":
            groups.setdefault((prm.block, prm.param), []).append(prm)
    out = {}
    for (block, param), elements in groups.items():
        blk = unit.graph.blocks[block]
        decl = next((q for q in blk.params if q.name == param), None)
        if decl is None or decl.kind not in NUMERIC_KINDS:
            continue
        value = np.asarray(getattr(blk.p, param), dtype=float)
        new = _perturbed(value)
        override = float(new) if new.ndim == 0 else new.tolist()
        try:
            other = unit_member(unit, {f"{base.names[block]}.{param}": override})
        except Exception:  # noqa: BLE001 - the changed value is invalid or changes the unit
            continue
        if other.source != base.source or other.s0.shape != base.s0.shape:
            continue
        found, ok = {prm.name: [] for prm in elements}, True
        for array, old, changed in (("p", base.P, other.P), ("x", base.x0, other.x0),
                                    ("xd", base.xd0, other.xd0)):
            if old.shape != changed.shape:
                ok = False
                break
            for col in np.flatnonzero(~((old == changed) | (np.isnan(old) & np.isnan(changed)))):
                hits = [prm for prm in elements
                        if changed[col] == new[prm.index] and old[col] == value[prm.index]]
                if len(hits) != 1:
                    ok = False
                    break
                found[hits[0].name].append((array, int(col)))
            if not ok:
                break
        if ok and _same(base.s0, other.s0):
            out.update(found)
    return out


# ----------------------------------------------------------------------------- code generation
def _c_value(v) -> str:
    v = float(v)
    if np.isnan(v):
        return "NAN"
    return "INFINITY" if v == np.inf else "(-INFINITY)" if v == -np.inf else repr(v)


def _array(name, values, ctype="double") -> str:
    body = ", ".join(_c_value(v) for v in values) if len(values) else "0.0"
    return f"static const {ctype} {name}[{max(len(values), 1)}] = {{{body}}};"


def _c_string(text: str) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"') + '"'


def _static(source: str) -> str:
    """The member functions and sizes as file-local symbols (several FMUs in a process)."""
    for name in ("int simwire_outputs(", "int simwire_advance(", "int simwire_update(", "int simwire_held(",
                 "int simwire_partial("):
        source = source.replace("\n" + name, "\nstatic " + name)
    return source.replace("\nconst long simwire_nx", "\nstatic const long simwire_nx")


def generate_c(unit: Unit, guid: str, member: Member | None = None, fmi_version: int = 2):
    """The C source of the native FMU of ``unit`` and its FMU parameters.

    Parameters
    ----------
    unit : Unit
    guid : str
        The GUID (FMI 2.0) or instantiation token (FMI 3.0) the FMU checks.
    member : Member, optional
        The unit's compiled member (default: compiled here).
    fmi_version : {2, 3}
        The FMI API wrapped around the member functions (``templates/fmu<version>_cs.c``).

    Returns
    -------
    source : str
    params : list of UnitParam
        Every numeric parameter, settable ones with causality ``parameter``, the others
        ``calculatedParameter`` (fixed at export).
    """
    member = member or unit_member(unit)
    targets = parameter_targets(unit, member)
    em, model, names = member.emitter, member.model, member.names
    nu = sum(p.width for p in unit.inputs)
    ny = sum(p.width for p in unit.outputs)
    params = []
    for prm in unit.params:
        if prm.name in targets:
            params.append(prm)
        else:
            params.append(replace(prm, causality="calculatedParameter", variability="fixed"))
    nvars = nu + ny + len(params)

    gather, vr = [], 0
    for i, port in enumerate(unit.inputs):
        off = em.p_off[f"input_{i}__"]
        for j in range(port.width):
            gather.append(f"    m->p[{off + j}] = m->r[{vr}];")
            vr += 1
    publish = []
    for port in unit.outputs:
        block, pname = port.ends[0]
        slot = output_slot(model, names[block], pname)
        for j in range(port.width):
            publish.append(f"    m->r[{vr}] = m->s[{em.S_off[slot] + j}];")
            vr += 1
    apply, initial, kinds = [], [], []
    for prm in params:
        kinds.append("1" if prm.causality == "parameter" else "2")
        for array, col in targets.get(prm.name, ()):
            if array == "p":
                apply.append(f"    m->p[{col}] = m->r[{vr}];  /* {prm.name} */")
            else:
                initial.append(f"    m->{array}[{col}] = m->r[{vr}];  /* {prm.name} */")
        vr += 1
    stops = [f"    for (j = 0; j < {width}; j++) if (m->s[{em.S_off[slot] + j}] != 0.0) return {i + 1};"
             for i, (_name, slot, width) in enumerate(model.stops)]
    starts = [0.0] * (nu + ny) + [prm.value for prm in params]
    defines = "\n".join([
        f'#define MODEL_NAME {_c_string(unit.model_name)}',
        f'#define MODEL_GUID {_c_string(guid)}',
        f"#define NU {nu}        /* scalar inputs: value references 0 .. NU-1 */",
        f"#define NY {ny}        /* scalar outputs: NU .. NU+NY-1 */",
        f"#define NPAR {len(params)}        /* parameters: NU+NY .. NVARS-1 */",
        "#define NVARS (NU + NY + NPAR)",
        f"#define N_X {model.nx}",
        f"#define N_XD {len(member.xd0)}",
        f"#define N_S {em.S_width}",
        f"#define N_P {len(member.P)}",
        f"#define NBLOCKS {len(em.names)}",
        f"#define H_STEP {float(unit.h)!r}",
        f"#define T0 {unit.t0!r}",
        "",
        _array("START", starts),
        "/* 0 input, output; 1 settable parameter; 2 parameter fixed at export */",
        f"static const signed char KIND[NVARS + 1] = {{{', '.join(['0'] * (nu + ny) + kinds + ['0'])}}};",
        _array("P0", member.P),
        _array("X0", member.x0),
        _array("XD0", member.xd0),
        _array("S0", member.s0),
        "static const char *const BLOCK_NAME[NBLOCKS + 1] = {"
        + ", ".join(_c_string(_diagram_name(names, n)) for n in em.names) + ", 0};",
        "static const char *const BLOCK_TYPE[NBLOCKS + 1] = {"
        + ", ".join(_c_string(_type_name(model.blocks[n])) for n in em.names) + ", 0};",
        f"#define NSTOPS {len(model.stops)}",
        "static const char *const STOP_NAME[NSTOPS + 1] = {"
        + "".join(f"{_c_string(_diagram_name(names, n))}, " for n, _s, _w in model.stops) + "0};",
        "static const char *const VAR_NAME[NVARS + 1] = {"
        + ", ".join(_c_string(v[0]) for v in unit.variables()) + ", 0};"])
    fmi_version = check_version(fmi_version)
    common = string.Template(COMMON_TEMPLATE.read_text()).substitute(
        gather="\n".join(gather) or "    (void) m;",
        publish="\n".join(publish) or "    (void) m;",
        apply="\n".join(apply) or "    (void) m;",
        initial="\n".join(initial) or "    (void) m;",
        stops="\n".join(["    long j;", *stops]) if stops else "    (void) m;")
    text = string.Template(TEMPLATES[fmi_version].read_text()).substitute(
        header=_header(unit, member, params, fmi_version),
        defines=defines,
        member=_static(member.source),
        common=common)
    assert nvars == len(unit.variables())
    return text, params


def _type_name(blk) -> str:
    """A block's type, or what a fused linear group (expm units) is."""
    return blk.type_name or "fused linear group"


def _diagram_name(names, standalone):
    back = {v: k for k, v in names.items()}
    return back.get(standalone, standalone)


def _header(unit, member, params, fmi_version=2):
    from simwire import __version__
    d = unit.diagram
    em, model = member.emitter, member.model
    lines = [f"/* {unit.model_name}: native FMI {fmi_version}.0 co-simulation FMU generated by simwire "
             f"{__version__}.",
             " *",
             f" * diagram   {d.name} ({Path(d.file).name})",
             f" * sha256    {d.hash}",
             f" * step      h = {float(unit.h)!r} s, solver {model.solver}, t0 = {unit.t0!r} s",
             " * blocks (the output pass order; fmu.export_input blocks are the FMU inputs):"]
    timing = {e.name: (e.period, e.offset) for e in model.discrete}
    for i, name in enumerate(em.names):
        blk = model.blocks[name]
        when = f", every {timing[name][0]} steps from step {timing[name][1]}" if name in timing else ""
        lines.append(f" *   b{i:<3} {_diagram_name(member.names, name):<20} {_type_name(blk):<28} "
                     f"P[{em.p_off[name]}..]{when}")
    fixed = [p.name for p in params if p.causality != "parameter"]
    if fixed:
        lines.append(" * parameters fixed at export: " + ", ".join(fixed))
    lines += [" *", " * The step functions below are simwire's native engine's (simwire.native.Emitter);",
              " * generated code: edit the diagram and export again rather than this file.", " */"]
    return "\n".join(lines)


def fmi3_description(xml: str, unit: Unit) -> str:
    """The FMI 3.0 model description of the C FMU, from its FMI 2.0 one (:func:`model_description`).

    The same model, variables (same value references), units, log categories, default
    experiment and dependencies, in FMI 3.0's words: ``instantiationToken`` for ``guid``;
    ``CoSimulation`` with FMI 3.0's capability flags (FMU state, variable communication
    steps, ``fixedInternalStepSize`` = the diagram's step; no event mode, no early return,
    no intermediate update); ``Float64`` variables with ``start`` and ``unit`` as
    attributes; the independent variable ``time`` (required by FMI 3.0), value reference
    after the parameters; ``ModelStructure`` entries ``Output`` / ``InitialUnknown`` naming
    value references (FMI 2.0: indices).  The source files are listed in
    ``sources/buildDescription.xml`` (:func:`build_description`).
    """
    from xml.dom.minidom import parseString
    from xml.etree.ElementTree import Element, SubElement, fromstring, tostring
    old = fromstring(xml.encode())
    for node in old.iter():  # the pretty-printer's whitespace (it indents again below)
        node.text = node.text if node.text and node.text.strip() else None
        node.tail = None
    root = Element("fmiModelDescription", {"fmiVersion": "3.0"})
    for key, value in old.attrib.items():
        if key == "guid":
            root.set("instantiationToken", value)
        elif key not in ("fmiVersion", "numberOfEventIndicators"):
            root.set(key, value)
    cs = old.find("CoSimulation")
    SubElement(root, "CoSimulation", {
        "modelIdentifier": cs.get("modelIdentifier"), "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true", "canHandleVariableCommunicationStepSize": "true",
        "fixedInternalStepSize": repr(float(unit.h)), "maxOutputDerivativeOrder": "0",
        "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false"})
    for tag in ("UnitDefinitions", "LogCategories", "DefaultExperiment"):
        if old.find(tag) is not None:
            root.append(old.find(tag))
    variables = SubElement(root, "ModelVariables")
    vrs, names = [], set()
    for sv in old.find("ModelVariables"):
        real = sv.find("Real")
        attrs = {k: sv.get(k) for k in ("name", "valueReference", "description", "causality", "variability",
                                        "initial") if sv.get(k) is not None}
        attrs.update({k: real.get(k) for k in ("start", "unit") if real.get(k) is not None})
        SubElement(variables, "Float64", attrs)
        vrs.append(sv.get("valueReference"))
        names.add(sv.get("name"))
    time_name = next(n for n in ("time", "time_", "simwire_time") if n not in names)
    SubElement(variables, "Float64", {"name": time_name, "valueReference": str(len(vrs)),
                                      "description": "simulation time", "causality": "independent",
                                      "variability": "continuous"})
    structure = SubElement(root, "ModelStructure")
    old_structure = old.find("ModelStructure")

    def entries(group, tag):
        for unknown in old_structure.findall(f"{group}/Unknown"):
            attrs = {"valueReference": vrs[int(unknown.get("index")) - 1]}
            if unknown.get("dependencies") is not None:
                attrs["dependencies"] = " ".join(vrs[int(i) - 1] for i in unknown.get("dependencies").split())
            if unknown.get("dependenciesKind"):
                attrs["dependenciesKind"] = unknown.get("dependenciesKind")
            SubElement(structure, tag, attrs)

    entries("Outputs", "Output")
    entries("InitialUnknowns", "InitialUnknown")
    return parseString(tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8").decode()


def build_description(ident: str) -> str:
    """``sources/buildDescription.xml`` of the FMI 3.0 FMU: one C99 file, libm."""
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<fmiBuildDescription fmiVersion="3.0">\n'
            f'  <BuildConfiguration modelIdentifier="{ident}">\n'
            f'    <SourceFileSet language="C99">\n'
            f'      <SourceFile name="{ident}.c"/>\n'
            f'    </SourceFileSet>\n'
            f'    <Library name="m"/>\n'
            f'  </BuildConfiguration>\n'
            f'</fmiBuildDescription>\n')


# ----------------------------------------------------------------------------- build
def compile_flags() -> list[str]:
    """The compiler flags of the native engine plus the FMU's own."""
    from simwire.cbuild import CFLAGS
    return [*CFLAGS, "-std=c99", "-Wall", "-Wno-unused-function", f"-I{fmi_headers()}"]


def compile_shared(source: Path, output: Path, cc: str | None = None) -> None:
    """Compile the generated C into a shared library (raises DiagramError with the log)."""
    cc = cc or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise DiagramError("no C compiler found (install cc/gcc or set CC) for --backend c")
    cmd = [cc, *compile_flags(), "-o", str(output), str(source), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise DiagramError(f"compiling {source.name} failed ({' '.join(cmd)}):\n{done.stderr[-4000:]}")


def build_c_fmu(unit: Unit, output: Path, cc: str | None = None, fmi_version: int = 2) -> Path:
    """Write the native FMU of ``unit`` to ``output``.

    Parameters
    ----------
    unit : Unit
    output : Path
        The ``.fmu`` file.
    cc : str, optional
        The C compiler (default ``$CC``, ``cc`` or ``gcc``).
    fmi_version : {2, 3}
        FMI 2.0 (``binaries/linux64``, ``templates/fmu2_cs.c``) or FMI 3.0
        (``binaries/x86_64-linux``, ``templates/fmu3_cs.c``, :func:`fmi3_description`):
        the same model and step functions either way.

    Raises
    ------
    DiagramError
        A block has no C or needs Python while running, the compiler failed, or an
        unknown FMI version.
    """
    fmi_version = check_version(fmi_version)
    guid = new_guid(unit, "c")
    member = unit_member(unit)
    source, params = generate_c(unit, guid, member, fmi_version)
    ident = unit.model_name
    fixed = [p.name for p in params if p.causality != "parameter"]
    note = (f"; parameters fixed at export (calculatedParameter): {', '.join(fixed)}" if fixed else "")
    xml = model_description(unit, guid=guid, backend="c", params=params, source_files=[f"{ident}.c"],
                            note=note, fmu_state=True)
    if fmi_version == 3:
        xml = fmi3_description(xml, unit)
    headers = fmi_headers()
    with tempfile.TemporaryDirectory(prefix="simwire_cfmu_") as tmp:
        src = Path(tmp) / f"{ident}.c"
        src.write_text(source)
        lib = Path(tmp) / f"{ident}.so"
        compile_shared(src, lib, cc)
        tmp_fmu = Path(tmp) / "out.fmu"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(lib, f"binaries/{PLATFORMS[fmi_version]}/{ident}.so")
            z.write(src, f"sources/{ident}.c")
            if fmi_version == 3:
                z.writestr("sources/buildDescription.xml", build_description(ident))
            for h in VERSION_HEADERS[fmi_version]:
                z.write(headers / h, f"sources/{h}")
        shutil.move(tmp_fmu, output)
    return output
