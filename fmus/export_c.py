"""Native FMU export: the native engine's C wrapped as FMI 2.0, no Python on the target.

Any block or sub-diagram whose blocks all have C for the native engine
(:meth:`simwire.block.Block.native`) exports: sources, saturations, controllers with
limits and anti-windup, the serial arm, the BLDC controller, ...  The exported unit is
built exactly as for the Python back end (:func:`simwire.fmus.export_python.unit_diagram`:
the unit's blocks as a standalone diagram, one ``fmu.export_input`` block per FMU input),
compiled with ``engine="native"``, and its step is printed by the same emitter as the
native engine's loop (:meth:`simwire.native.Emitter.member_source`): the output pass of
step ``k`` (``simwire_outputs``) and the discrete updates plus the solver step to
``k + 1`` (``simwire_advance``).  The FMI 2.0 wrapper (``templates/fmu2_cs.c``) calls them:

- ``fmi2SetReal`` of an input writes the input block's parameter column (its C reads its
  value from there); of a tunable parameter, the parameter columns (and initial states)
  it maps to;
- ``fmi2GetReal`` of an output runs the output pass of the current step again when an
  input or parameter changed since (direct feedthrough sees the inputs just set);
- ``fmi2DoStep(t, H)`` runs ``H / h`` steps of the diagram step ``h``: output pass,
  updates and solver step, FMU inputs held (zero-order hold).

So the FMU computes what simwire's native engine computes for these blocks with inputs
held over each communication step, to the bit at the exported parameter values.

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
#: the FMI 2.0 headers copied into ``sources/``
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def fmi_headers() -> Path:
    """The folder of fmpy's FMI 2.0 headers (fmi2Functions.h, ...)."""
    import fmpy
    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise DiagramError(f"fmpy's FMI headers not found in {folder}")
    return folder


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
    for name in ("int simwire_outputs(", "int simwire_advance("):
        source = source.replace("\n" + name, "\nstatic " + name)
    return source.replace("\nconst long simwire_nx", "\nstatic const long simwire_nx")


def generate_c(unit: Unit, guid: str, member: Member | None = None):
    """The C source of the native FMU of ``unit`` and its FMU parameters.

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
        slot = model.slots[(names[block], pname)]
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
        + ", ".join(_c_string(model.blocks[n].type_name) for n in em.names) + ", 0};",
        "static const char *const VAR_NAME[NVARS + 1] = {"
        + ", ".join(_c_string(v[0]) for v in unit.variables()) + ", 0};"])
    text = string.Template(_TEMPLATE.read_text()).substitute(
        header=_header(unit, member, params),
        defines=defines,
        member=_static(member.source),
        gather="\n".join(gather) or "    (void) m;",
        publish="\n".join(publish) or "    (void) m;",
        apply="\n".join(apply) or "    (void) m;",
        initial="\n".join(initial) or "    (void) m;")
    assert nvars == len(unit.variables())
    return text, params


def _diagram_name(names, standalone):
    back = {v: k for k, v in names.items()}
    return back.get(standalone, standalone)


def _header(unit, member, params):
    from simwire import __version__
    d = unit.diagram
    em, model = member.emitter, member.model
    lines = [f"/* {unit.model_name}: native FMI 2.0 co-simulation FMU generated by simwire {__version__}.",
             " *",
             f" * diagram   {d.name} ({Path(d.file).name})",
             f" * sha256    {d.hash}",
             f" * step      h = {float(unit.h)!r} s, solver {model.solver}, t0 = {unit.t0!r} s",
             " * blocks (the output pass order; fmu.export_input blocks are the FMU inputs):"]
    timing = {e.name: (e.period, e.offset) for e in model.discrete}
    for i, name in enumerate(em.names):
        blk = model.blocks[name]
        when = f", every {timing[name][0]} steps from step {timing[name][1]}" if name in timing else ""
        lines.append(f" *   b{i:<3} {_diagram_name(member.names, name):<20} {blk.type_name:<28} "
                     f"P[{em.p_off[name]}..]{when}")
    fixed = [p.name for p in params if p.causality != "parameter"]
    if fixed:
        lines.append(" * parameters fixed at export: " + ", ".join(fixed))
    lines += [" *", " * The step functions below are simwire's native engine's (simwire.native.Emitter);",
              " * generated code: edit the diagram and export again rather than this file.", " */"]
    return "\n".join(lines)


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


def build_c_fmu(unit: Unit, output: Path, cc: str | None = None) -> Path:
    """Write the native FMU of ``unit`` to ``output``.

    Raises
    ------
    DiagramError
        A block has no C or needs Python while running, or the compiler failed.
    """
    guid = new_guid(unit, "c")
    member = unit_member(unit)
    source, params = generate_c(unit, guid, member)
    ident = unit.model_name
    fixed = [p.name for p in params if p.causality != "parameter"]
    note = (f"; parameters fixed at export (calculatedParameter): {', '.join(fixed)}" if fixed else "")
    xml = model_description(unit, guid=guid, backend="c", params=params, source_files=[f"{ident}.c"],
                            note=note)
    headers = fmi_headers()
    with tempfile.TemporaryDirectory(prefix="simwire_cfmu_") as tmp:
        src = Path(tmp) / f"{ident}.c"
        src.write_text(source)
        lib = Path(tmp) / f"{ident}.so"
        compile_shared(src, lib, cc)
        tmp_fmu = Path(tmp) / "out.fmu"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(lib, f"binaries/linux64/{ident}.so")
            z.write(src, f"sources/{ident}.c")
            for h in HEADERS:
                z.write(headers / h, f"sources/{h}")
        shutil.move(tmp_fmu, output)
    return output
