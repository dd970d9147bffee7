"""Python-backed FMU export (pythonfmu): any block or sub-diagram, run by simwire itself.

The FMU holds pythonfmu's FMI wrapper binary (``binaries/linux64/<id>.so``,
``binaries/win64/<id>.dll``), the slave class (``resources/<id>_slave.py``), a copy of
the simwire package sources (``resources/simwire/``), pythonfmu's own Python files, and
the exported blocks as a standalone diagram (``resources/unit.yaml``, with
``resources/unit.json`` mapping FMU variables to blocks).  Inside, the blocks run on
simwire's master at the diagram's step and solver (:mod:`simwire.fmus.export_runtime`),
sub-stepping each communication step; the FMU inputs are held over a communication step.
Any communication step is accepted (partial steps reach points off the diagram's grid),
the grid starts at the experiment's start time, and the FMU state can be got, set and
serialized (``canGetAndSetFMUstate``, ``canSerializeFMUstate``) unless the unit holds an
imported FMU.  Outputs of blocks with a sample time are declared ``variability="discrete"``
(held between their hits), as in the C back end (:func:`simwire.fmus.export.discrete_outputs`).

What the target machine needs (:data:`TARGET_REQUIREMENTS`, also written into the FMU's
``documentation/requirements.txt``):

- a host process with CPython 3.11 or newer already loaded: pythonfmu's binary calls the
  Python C API of the process that loads it and links no libpython itself.  Python
  masters (fmpy, simwire) satisfy this as they are; a C/C++ master must be started with
  the Python shared library preloaded (``LD_PRELOAD=libpython3.11.so.1.0``);
- in that Python, the packages simwire's master and block library import: numpy
  (>= 1.26), networkx (>= 3.0) and pyyaml (>= 6.0) for every FMU; scipy (>= 1.11) and
  python-control (>= 0.10) when the unit realizes a transfer function (linear.tf,
  linear.tf_discrete); sympy (>= 1.12) when it holds a symbolic model (plant.planar_2link,
  the BLDC blocks, the serial_* arm blocks); pint (>= 0.23) when it converts units
  (math.unit_convert, a table's ``units:``) or joins units spelled differently.
  Not needed: simwire and pythonfmu (both bundled in the FMU), fmpy, matplotlib, dask.
  (If the host process has imported simwire already, that copy is used instead.)
"""

from __future__ import annotations

import json
import shutil
import string
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import yaml

from simwire.block import NUMERIC_KINDS
from simwire.errors import DiagramError
from simwire.extras import require

from .export import Unit, discrete_outputs, fmt_time, identifier, model_description, new_guid

TARGET_REQUIREMENTS = """\
Python-backed FMU exported by simwire (pythonfmu back end).  The target needs:
- a host process with CPython >= 3.11 loaded (pythonfmu's binary uses the Python C API
  of the process that loads it and links no libpython): Python masters such as fmpy
  work as they are; a C/C++ master needs LD_PRELOAD=libpython3.11.so.1.0 (or newer);
- in that Python: numpy >= 1.26, networkx >= 3.0 and pyyaml >= 6.0 (always); scipy
  >= 1.11 and control >= 0.10 (python-control) for units holding a transfer function
  (linear.tf, linear.tf_discrete); sympy >= 1.12 for symbolic models (plant.planar_2link,
  the BLDC blocks, the serial_* arm blocks); pint >= 0.23 for unit conversions
  (math.unit_convert, a table's units:).
Not needed: simwire and pythonfmu (both are bundled in resources/), fmpy, matplotlib.
Platforms: linux64 and win64 (pythonfmu's binaries).
"""

_TEMPLATE = Path(__file__).parent / "templates" / "python_slave.py"


def _unit_names(unit: Unit) -> dict:
    """Block names of the standalone diagram (no ``/``), unique."""
    names, used = {}, set()
    for name in [*unit.blocks, *unit.stops]:
        ident = identifier(name.replace("/", "__"))
        while ident in used:
            ident += "_"
        used.add(ident)
        names[name] = ident
    return names


def _value(prm, value, raw):
    if prm.kind in NUMERIC_KINDS:
        arr = np.asarray(value, dtype=float)
        return float(arr) if arr.ndim == 0 else arr.tolist()
    if prm.kind == "time":
        return fmt_time(value)
    if prm.kind == "file":
        raise DiagramError(f"parameter '{prm.name}' names a data file; blocks reading files are "
                           f"not exported (export the blocks downstream of it)")
    return _plain(raw)


def _plain(raw):
    """The loader's located lists and mappings as the plain ones YAML writes."""
    if isinstance(raw, dict):
        return {str(k): _plain(v) for k, v in raw.items()}
    if isinstance(raw, (list, tuple)):
        return [_plain(v) for v in raw]
    return raw


def unit_diagram(unit: Unit, given: dict | None = None) -> tuple[dict, dict]:
    """The exported blocks as a standalone diagram dict, and the block renames.

    ``given`` maps ``(block, param)`` to a value written as it is (the C back end gives a
    data file's absolute path, see :func:`simwire.fmus.export_c.unit_spec`).  The blocks
    are not fused, so that every port is the FMU's, except under the ``expm`` solver,
    which steps only a fused linear group.
    """
    names = _unit_names(unit)
    given = given or {}
    blocks, connect = {}, []
    for name in unit.blocks:
        blk, spec = unit.graph.blocks[name], unit.diagram.blocks[name]
        values = {}
        for prm in blk.params:
            if (name, prm.name) in given:
                values[prm.name] = given[(name, prm.name)]
            elif prm.name in blk.given:
                values[prm.name] = _value(prm, getattr(blk.p, prm.name), spec.values.get(prm.name))
        blocks[names[name]] = {"type": blk.type_name, **values}
    for name in unit.stops:  # they end the simulation where the diagram's run would end
        blocks[names[name]] = {"type": unit.graph.blocks[name].type_name}
    for (dst, port), conn in unit.graph.drivers.items():
        if dst in names and conn.src[0] in names:
            connect.append(f"{names[conn.src[0]]}.{conn.src[1]} -> {names[dst]}.{port}")
    for i, port in enumerate(unit.inputs):
        src = f"input_{i}__"
        blocks[src] = {"type": "fmu.export_input", "width": port.width}
        connect += [f"{src}.out -> {names[b]}.{p}" for b, p in port.ends]
    d = unit.diagram
    h = unit.h
    spec = {"name": unit.model_name,
            "description": f"blocks {', '.join(unit.blocks)} of {Path(d.file).name}, exported as an FMU",
            "time": {"start": fmt_time(d.time.start), "stop": fmt_time(d.time.start + h),
                     "step": fmt_time(h), "solver": d.time.solver},
            "options": {"fuse_linear": False},
            "blocks": blocks, "connect": connect}
    if d.time.solver == "expm":
        # expm steps only a fused linear group (Model._check_expm): the one solver for
        # which the unit's linear blocks are fused, as in the diagram; a recorder on the
        # FMU outputs keeps them computed (a fused group computes only what is read)
        spec["options"] = {"fuse_linear": True}
        spec["blocks"]["fmu_outputs__"] = {"type": "sink.recorder"}
        spec["connect"] = connect + [f"{names[port.ends[0][0]]}.{port.ends[0][1]} -> fmu_outputs__.y{j}"
                                     for j, port in enumerate(unit.outputs)]
    return spec, names


def unit_json(unit: Unit, names: dict) -> dict:
    """FMU variables by value reference, with the block, port or parameter behind each."""
    variables, discrete = [], set(discrete_outputs(unit))
    for vr, (name, causality, item, element) in enumerate(unit.variables()):
        if causality == "input":
            variables.append({"name": name, "causality": "input", "variability": "continuous",
                              "start": 0.0, "port": item.name, "element": element})
        elif causality == "output":
            block, port = item.ends[0]
            variables.append({"name": name, "causality": "output",
                              "variability": "discrete" if vr in discrete else "continuous",
                              "block": names[block], "port": port, "element": element})
        else:
            shape = np.shape(getattr(unit.graph.blocks[item.block].p, item.param))
            variables.append({"name": name, "causality": "parameter", "variability": item.variability,
                              "start": item.value, "block": names[item.block], "param": item.param,
                              "index": list(item.index), "shape": list(shape if item.index else ())})
    return {"model": unit.model_name, "h": float(unit.h), "t0": unit.t0,
            "inputs": {p.name: f"input_{i}__" for i, p in enumerate(unit.inputs)},
            "variables": variables}


def _copy_sources(dest: Path):
    """simwire's package sources (``simwire``, ``simwire.blocks``, ``simwire.fmus``)."""
    import simwire
    import simwire.blocks
    import simwire.fmus
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "build", "*.fmu", "*.so")
    root = Path(simwire.__file__).parent
    shutil.copytree(root, dest, ignore=ignore)
    for sub in (simwire.blocks, simwire.fmus):
        target = dest / sub.__name__.split(".")[-1]
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(Path(sub.__file__).parent, target, ignore=ignore)


def _render_slave(unit: Unit) -> str:
    from simwire import __version__
    what = (f"block {unit.blocks[0]} ({unit.graph.blocks[unit.blocks[0]].type_name})" if unit.single
            else f"blocks {', '.join(unit.blocks)}")
    return string.Template(_TEMPLATE.read_text()).substitute(
        model=unit.model_name, version=__version__, what=what, diagram=unit.diagram.name,
        hash=unit.diagram.hash, step=f"{float(unit.h):g}")


def _can_handle_state(unit: Unit) -> bool:
    """Whether the FMU state can be got, set and serialized: the model's snapshot holds
    every state unless a co-simulation unit (an imported FMU) keeps its own."""
    return not any(unit.graph.blocks[name].kind == "cosim" for name in unit.blocks)


def build_python_fmu(unit: Unit, output: Path) -> Path:
    """Write the Python-backed FMU of ``unit`` to ``output``."""
    pythonfmu = require("pythonfmu", "--backend python, a Python-backed FMU")

    from simwire.compiler import compile as compile_model
    from simwire.diagram import load_diagram
    spec, names = unit_diagram(unit)
    module = f"{unit.model_name}_slave"
    binaries = Path(pythonfmu.__file__).parent / "resources" / "binaries"
    with tempfile.TemporaryDirectory(prefix="simwire_fmu_") as tmp:
        res = Path(tmp) / "resources"
        _copy_sources(res / "simwire")
        shutil.copytree(Path(pythonfmu.__file__).parent, res / "pythonfmu",
                        ignore=shutil.ignore_patterns("__pycache__", "resources", "tests", "*.pyc"))
        (res / "unit.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
        # compiled as the FMU will be when instantiated: a unit it could not step (expm
        # without a fusable linear group) is refused here, with the reason, and not by a
        # failing fmi2Instantiate on the target
        compile_model(load_diagram(res / "unit.yaml"), engine="python", warn=False)
        (res / "unit.json").write_text(json.dumps(unit_json(unit, names), indent=1))
        (res / f"{module}.py").write_text(_render_slave(unit))
        (res / "slavemodule.txt").write_text(module)
        xml = model_description(unit, guid=new_guid(unit, "python"), backend="python", needs_tool=True,
                                fmu_state=_can_handle_state(unit))
        tmp_fmu = Path(tmp) / "out.fmu"
        with zipfile.ZipFile(tmp_fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.writestr("documentation/requirements.txt", TARGET_REQUIREMENTS)
            for f in sorted(res.rglob("*")):
                if f.is_file():
                    z.write(f, f.relative_to(tmp).as_posix())
            for lib in sorted(binaries.rglob("*")):
                if lib.suffix in (".so", ".dll", ".dylib"):
                    z.write(lib, f"binaries/{lib.parent.name}/{unit.model_name}{lib.suffix}")
        shutil.move(tmp_fmu, output)
    return output
