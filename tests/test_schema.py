"""The JSON Schema of diagrams: generated from the loader and the block registry, shipped
up to date, accepting what the loader accepts and rejecting what it rejects for a key or
a value it knows (issue 14, item 4)."""

from __future__ import annotations

import copy
import json
from importlib import resources
from types import SimpleNamespace

import jsonschema
import pytest
import yaml

from conftest import DIAGRAMS, shipped_diagram_files, write_diagram
from simwire.block import KINDS, registry
from simwire.cli import main
from simwire.diagram import load_diagram
from simwire.diagram_schema import REGENERATE, diagram_schema, schema_text
from simwire.errors import DiagramError

SHIPPED = resources.files("simwire") / "schema" / "diagram.schema.json"


@pytest.fixture(scope="module")
def schema():
    return json.loads(SHIPPED.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def validator(schema):
    return jsonschema.Draft202012Validator(schema)


def _messages(validator, doc) -> str:
    """Every error the schema finds in ``doc``, with its place, one per line."""
    return "\n".join(f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
                     for e in validator.iter_errors(doc))


def _branch(schema, type_name) -> dict:
    """The ``then`` of the block type ``type_name``."""
    for item in schema["$defs"]["block"]["allOf"]:
        if item["if"]["properties"]["type"]["const"] == type_name:
            return item["then"]
    raise KeyError(type_name)


def _public_types() -> set:
    """Registered, not internal, defined by simwire (not the test blocks of conftest)."""
    return {name for name, cls in registry().items()
            if not cls.internal and cls.__module__.startswith("simwire.")}


# ----------------------------------------------------------------------------- the shipped file
def test_the_shipped_file_is_the_generated_schema():
    assert SHIPPED.read_text(encoding="utf-8") == schema_text(), (
        f"runner/schema/diagram.schema.json is out of date: run `{REGENERATE}`")
    assert "simwire schema -o runner/schema/diagram.schema.json" == REGENERATE


def test_generation_is_deterministic_and_valid_2020_12():
    assert schema_text() == schema_text() and schema_text().endswith("}\n")
    assert json.loads(schema_text()) == diagram_schema()
    jsonschema.Draft202012Validator.check_schema(diagram_schema())
    assert diagram_schema()["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    diagram_schema()["$defs"]["value.vector"]["items"]["type"] = "boolean"  # a caller's copy
    assert json.loads(schema_text()) == diagram_schema()


def _diagram_files():
    """The shipped diagrams: YAML files with blocks (not data files such as robot models)."""
    files = shipped_diagram_files() + sorted((DIAGRAMS / "models").glob("*.yaml"))
    return [p for p in files if "blocks" in (yaml.safe_load(p.read_text()) or {})]


@pytest.mark.parametrize("path", _diagram_files(), ids=lambda p: p.name)
def test_shipped_diagrams_validate(schema, path):
    jsonschema.validate(yaml.safe_load(path.read_text()), schema)


# ----------------------------------------------------------------------------- what it refuses
def _pid(d):
    return d["blocks"]["pid"]


@pytest.mark.parametrize("mutate, says", [
    (lambda d: _pid(d).update(kpp=3), "'kpp' was unexpected"),          # unknown parameter
    (lambda d: _pid(d).update(type="control.pdi"), "'control.pdi' is not one of"),
    (lambda d: _pid(d).update(type="fmu.export_input"), "is not one of"),  # internal type
    (lambda d: _pid(d).update(anti_windup="clamp"), "'clamp' is not one of"),
    (lambda d: _pid(d).update(kp=True), "True is not of type"),
    (lambda d: _pid(d).pop("type"), "'type' is a required property"),
    (lambda d: d.update(blocs={}), "'blocs' was unexpected"),            # unknown top-level key
    (lambda d: d["time"].update(solver="ode45"), "'ode45'"),
    (lambda d: d.update(options={"fuse": False}), "'fuse' was unexpected"),
    (lambda d: d.update(options={"engine": "fast"}), "'fast' is not one of"),
    (lambda d: d.update(options={"algebraic_max_iter": 0}), "algebraic_max_iter"),
    (lambda d: d["connect"].append("pid.out"), "connect/"),              # no arrow
    (lambda d: d.pop("blocks"), "'blocks' is a required property"),
])
def test_schema_rejects(validator, mutate, says):
    doc = yaml.safe_load((DIAGRAMS / "motor_pid.yaml").read_text())
    assert _messages(validator, doc) == ""
    mutate(doc)
    assert says in _messages(validator, doc)


@pytest.mark.parametrize("block", [
    {"type": "control.pid", "kp": "2*pi*f"},                 # an expression of a parameter
    {"type": "control.pid", "kp": "1/69.9", "u_max": "inf", "u_min": -12},
    {"type": "source.step", "final": [0, "pi/2", 1]},        # a vector with an expression
    {"type": "linear.ss", "A": [[0, 1], ["-w**2", 0]], "B": [[0], [1]], "C": [[1, 0]]},
    {"type": "control.pd_discrete", "sample_time": "1/69.9", "bumpless": True},
])
def test_schema_accepts_values_the_loader_reads(validator, block):
    doc = {"time": {"stop": 1, "step": 0.1, "solver": "RK4"}, "parameters": {"f": 2, "w": 3},
           "blocks": {"b": block}, "options": {"algebraic_tol": "1e-10"}}
    assert _messages(validator, doc) == ""


# ----------------------------------------------------------------------------- block types
def test_every_public_registered_type_is_known_with_its_parameters(schema):
    listed = schema["$defs"]["block"]["properties"]["type"]["enum"]
    assert set(listed) == _public_types() | {"diagram"}
    internal = {name for name, cls in registry().items() if cls.internal}
    assert internal and not internal & set(listed)  # made by simwire: not offered to editors
    for name in _public_types():
        declared = {prm.name for prm in registry()[name].params}
        assert set(_branch(schema, name)["properties"]) == {"type"} | declared, name


def test_plugin_types_are_described_and_types_made_on_the_fly_are_not(monkeypatch):
    import simwire.diagram_schema as generator
    assert "test.fault" in registry()  # conftest's block: defined by a test, not a plug-in
    assert "test.fault" not in generator.schema_types()
    plugin = SimpleNamespace(module="conftest.blocks")  # as an entry point naming its module
    monkeypatch.setattr(generator, "entry_points",
                        lambda group: [plugin] if group == generator.PLUGIN_GROUP else [])
    assert "test.fault" in diagram_schema()["$defs"]["block"]["properties"]["type"]["enum"]


def test_a_parameter_shows_its_doc_unit_default_and_choices(schema):
    pid = _branch(schema, "control.pid")["properties"]
    assert pid["ki"]["default"] == 0.0 and "[1/s]" in pid["ki"]["description"]
    assert "integral gain" in pid["ki"]["description"]
    assert pid["u_max"]["default"] == "inf"  # no Infinity in JSON: the loader's expression
    assert pid["anti_windup"]["enum"] == ["clamping", "back_calculation", "none"]
    pd = _branch(schema, "control.pd_discrete")
    assert "required" in pd["properties"]["sample_time"]["description"]
    assert pd["required"] == ["sample_time"] and "default" not in pd["properties"]["sample_time"]
    motor = _branch(schema, "motor.dc")["properties"]["type"]["description"]
    assert "voltage [V] width 1" in motor and "kind: continuous" in motor


def test_every_kind_of_parameter_has_a_value_schema(schema):
    assert {f"value.{kind}" for kind in KINDS if kind != "choice"} <= set(schema["$defs"])


def test_the_description_says_which_types_it_knows(schema):
    text = schema["description"]
    assert f"{len(_public_types())} block types" in text and "simwire.blocks" in text
    assert REGENERATE in text


# ----------------------------------------------------------------------------- the command
def test_schema_command_writes_what_diagram_schema_gives(tmp_path, capsys):
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == schema_text()
    target = tmp_path / "s.json"
    assert main(["schema", "-o", str(target)]) == 0
    assert target.read_bytes() == schema_text().encode()


def test_schema_check(tmp_path, capsys):
    assert main(["schema", "--check"]) == 0
    copied = tmp_path / "copy.json"
    copied.write_text(schema_text())
    assert main(["schema", "--check", str(copied)]) == 0
    capsys.readouterr()
    doc = json.loads(schema_text())
    doc["$defs"]["block"]["properties"]["type"]["enum"].remove("control.pid")
    copied.write_text(json.dumps(doc, indent=2) + "\n")
    assert main(["schema", "--check", str(copied)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"simwire schema -o {copied}" in err


# ----------------------------------------------------------------------------- schema vs loader
BASE = {"time": {"stop": 1, "step": 0.1},
        "blocks": {"ref": {"type": "source.step"}, "pid": {"type": "control.pid", "kp": 2},
                   "rec": {"type": "sink.recorder"}},
        "connect": ["ref.out -> pid.in", "pid.out -> rec.u"]}


def _loader_problems(path) -> str:
    """What loading and compiling the diagram says is wrong ("" when nothing)."""
    from simwire.compiler import compile
    try:
        compile(load_diagram(path), warn=False)
    except DiagramError as exc:
        return str(exc)
    return ""


def _edit(change):
    doc = copy.deepcopy(BASE)
    change(doc)
    return doc


@pytest.mark.parametrize("change, says", [
    (lambda d: d.update(blocs={}), "unknown top-level key 'blocs'"),
    (lambda d: d["time"].update(stpe=0.1), "unknown key 'time.stpe'"),
    (lambda d: d["time"].pop("step"), "missing 'time.step'"),
    (lambda d: d["time"].update(solver="ode45"), "unknown solver"),
    (lambda d: d["time"].update(step=0), "time.step must be positive"),
    (lambda d: d.update(options={"engin": "python"}), "unknown key 'options.engin'"),
    (lambda d: d.update(options={"engine": "fast"}), "options.engine"),
    (lambda d: d.update(options={"fuse_linear": 1}), "options.fuse_linear"),
    (lambda d: d.update(options={"algebraic_tol": -1}), "options.algebraic_tol"),
    (lambda d: d.update(options={"algebraic_tol": "small"}), "options.algebraic_tol"),
    (lambda d: d.update(options={"algebraic_max_iter": 2.5}), "options.algebraic_max_iter"),
    (lambda d: d.update(parameters={"2x": 1}), "parameter name '2x'"),
    (lambda d: d.update(parameters={"K": True}), "parameter 'K'"),
    (lambda d: d.update(parameters={"K": {"data": "t.csv", "colum": "x"}}), "data value"),
    (lambda d: d.update(blocks={}), "'blocks' must be a non-empty mapping"),
    (lambda d: d.pop("blocks"), "'blocks' must be a non-empty mapping"),
    (lambda d: d["blocks"].update({"my-pid": {"type": "math.gain"}}), "block name 'my-pid'"),
    (lambda d: d["blocks"]["pid"].pop("type"), "block has no 'type'"),
    (lambda d: d["blocks"]["pid"].update(type="control.pdi"), "control.pdi"),
    (lambda d: d["blocks"]["pid"].update(kpp=3), "unknown parameter 'kpp'"),
    (lambda d: d["blocks"]["pid"].update(anti_windup="clamp"), "parameter 'anti_windup'"),
    (lambda d: d["blocks"]["pid"].update(kp=[1, 2]), "parameter 'kp'"),
    (lambda d: d["blocks"]["pid"].update(kp=""), "parameter 'kp'"),
    (lambda d: d["blocks"].update(z={"type": "linear.zoh"}), "missing required parameter 'sample_time'"),
    (lambda d: d["blocks"].update(z={"type": "linear.zoh", "sample_time": -1}), "parameter 'sample_time'"),
    (lambda d: d["blocks"].update(z={"type": "control.pd_discrete", "sample_time": 1, "bumpless": 1}),
     "parameter 'bumpless'"),
    (lambda d: d["blocks"].update(sub={"type": "diagram"}), "needs 'file'"),
    (lambda d: d["blocks"].update(sub={"type": "diagram", "file": ["a.yaml"]}), "'file' must be a file name"),
    (lambda d: d["connect"].append("pid.out rec.v"), "a connection must look like"),
    (lambda d: d["connect"].append("ref.out -> pid.in -> rec.v"), "expected 'block.port'"),
    (lambda d: d["connect"].append("ref.out -> []"), "expected 'block.port'"),
    (lambda d: d["connect"].append({"from": "ref.out"}), "goes nowhere"),
    (lambda d: d["connect"].append({"from": "ref.out", "to": []}), "goes nowhere"),
    (lambda d: d["connect"].append({"from": "ref.out", "too": "rec.v"}), "a connection must look like"),
    (lambda d: d.update(outputs={"y": ["pid.out", "ref.out"]}), "exactly one block.port"),
    (lambda d: d.update(inputs={"u": []}), "at least one block.port"),
    (lambda d: d.update(inputs={"bad name": "pid.in"}), "exposed port name"),
    (lambda d: d.update(name=True), "'name' must be a string"),
])
def test_what_the_loader_rejects_the_schema_rejects(tmp_path, validator, change, says):
    doc = _edit(change)
    assert says in _loader_problems(write_diagram(tmp_path, doc))
    assert _messages(validator, doc) != ""


def test_the_base_of_those_cases_is_accepted_by_both(tmp_path, validator):
    assert _loader_problems(write_diagram(tmp_path, BASE)) == ""
    assert _messages(validator, BASE) == ""


@pytest.mark.parametrize("path", _diagram_files(), ids=lambda p: p.name)
def test_shipped_diagrams_are_accepted_by_both(validator, path, request):
    if "winter_" in path.read_text():
        request.getfixturevalue("winter_dir")  # skips without the gait data, saying so once
    load_diagram(path)
    assert _messages(validator, yaml.safe_load(path.read_text())) == ""


def test_a_sub_diagram_and_its_file_validate(tmp_path, validator):
    inner = {"parameters": {"k": 1},
             "blocks": {"g": {"type": "math.gain", "k": "k"}},
             "inputs": {"u": ["g.in"]}, "outputs": {"y": "g.out"}}
    outer = _edit(lambda d: d["blocks"].update(sub={"type": "diagram", "file": "inner.yaml", "k": "2*pi"}))
    outer["connect"] = ["ref.out -> [pid.in, sub.u]", "pid.out -> rec.u", "sub.y -> rec.y"]
    write_diagram(tmp_path, inner, "inner.yaml")
    assert _loader_problems(write_diagram(tmp_path, outer)) == ""
    assert _messages(validator, inner) == "" and _messages(validator, outer) == ""
    outer["blocks"]["sub"]["k"] = True  # the loader evaluates it: a boolean is no number
    assert "True is not of type" in _messages(validator, outer)
