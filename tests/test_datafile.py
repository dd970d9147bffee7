"""Parameter values read from data files ({data: FILE, column: NAME, row: N})."""

from __future__ import annotations

import pytest

from simwire.diagram import load_diagram
from simwire.errors import DiagramError

from conftest import write_diagram


def _spec(value):
    return {"name": "d", "time": {"stop": 1, "step": 0.1}, "parameters": {"x0": value},
            "blocks": {"c": {"type": "source.constant", "value": "x0"}, "rec": {"type": "sink.recorder"}},
            "connect": ["c.out -> rec.c"]}


def test_value_from_csv_row(tmp_path, monkeypatch):
    data = tmp_path / "data"
    data.mkdir()
    (data / "gait.csv").write_text("frame,angle\n1,82.7\n2,85.5\n")
    monkeypatch.setenv("SIMWIRE_DATA_PATH", str(data))
    d = load_diagram(write_diagram(tmp_path, _spec({"data": "gait.csv", "column": "angle", "row": 2})))
    assert d.parameters["x0"] == 85.5


@pytest.mark.parametrize("value, text", [
    ({"data": "gait.csv", "column": "nope"}, "no column 'nope'"),
    ({"data": "gait.csv", "column": "angle", "row": 9}, "row 9"),
    ({"data": "gait.csv", "column": "angle", "frame": 1}, "unknown key(s) frame"),
    ({"data": "missing.csv", "column": "angle"}, "SIMWIRE_DATA_PATH"),
    ({"column": "angle"}, "missing data"),           # once a KeyError
    ({"data": "gait.csv"}, "missing column"),
])
def test_bad_data_values_name_the_line(tmp_path, value, text):
    (tmp_path / "gait.csv").write_text("frame,angle\n1,82.7\n2,85.5\n")
    with pytest.raises(DiagramError) as info:
        load_diagram(write_diagram(tmp_path, _spec(value)))
    problem = info.value.problems[0]
    assert text in problem.message and problem.where.line == 6   # the line of x0 in the dump
