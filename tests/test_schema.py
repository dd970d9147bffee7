"""The JSON Schema shipped with the package accepts the shipped diagrams and rejects bad ones."""

from __future__ import annotations

import json
from importlib import resources

import jsonschema
import pytest
import yaml

from conftest import DIAGRAMS


@pytest.fixture(scope="module")
def schema():
    text = (resources.files("simwire") / "schema" / "diagram.schema.json").read_text()
    return json.loads(text)


def _diagram_files():
    """The shipped diagrams: YAML files with blocks (not data files such as robot models)."""
    return [p for p in sorted(DIAGRAMS.glob("*.yaml")) if "blocks" in (yaml.safe_load(p.read_text()) or {})]


@pytest.mark.parametrize("path", _diagram_files(), ids=lambda p: p.name)
def test_shipped_diagrams_validate(schema, path):
    jsonschema.validate(yaml.safe_load(path.read_text()), schema)


@pytest.mark.parametrize("mutate", [
    lambda d: d.update(blocs={}),                       # unknown top-level key
    lambda d: d["time"].update(solver="ode45"),         # unknown solver
    lambda d: d["blocks"]["pid"].pop("type"),           # block without a type
    lambda d: d["connect"].append("pid.out"),           # connection without an arrow
    lambda d: d.pop("blocks"),
])
def test_schema_rejects(schema, mutate):
    doc = yaml.safe_load((DIAGRAMS / "motor_pid.yaml").read_text())
    mutate(doc)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, schema)
