"""Data files: found next to the diagram file first, then along SIMWIRE_DATA_PATH.

Each folder gets a CSV of the same name with different values, so the recorded signal
tells which file was used.
"""

import os
import textwrap
from pathlib import Path

import numpy as np
import pytest

from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError

DIAGRAM = """\
time: {stop: 0.2, step: 0.1}
blocks:
  tab:
    type: source.table
    file: FILE
    columns: [x]
  rec:
    type: sink.recorder
connect:
  - tab.x -> rec.x
"""


def csv(folder, value, name="data.csv") -> Path:
    """A table whose column x is ``value`` everywhere (and time 0..1)."""
    path = Path(folder) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"time,x\n0,{value}\n1,{value}\n")
    return path


def diagram(folder, file="data.csv", name="d.yaml") -> Path:
    path = Path(folder) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(DIAGRAM).replace("FILE", str(file)))
    return path


def recorded(path) -> float:
    x = compile_model(load_diagram(path)).run(quiet=True)["rec.x"]
    assert np.all(x == x[0])
    return float(x[0])


@pytest.fixture
def folders(tmp_path, monkeypatch):
    """diagram folder, two data-path folders and an unrelated working directory."""
    names = ["diagrams", "data1", "data2", "cwd"]
    paths = {n: tmp_path / n for n in names}
    for p in paths.values():
        p.mkdir()
    monkeypatch.chdir(paths["cwd"])
    monkeypatch.delenv("SIMWIRE_DATA_PATH", raising=False)
    return paths


def set_path(monkeypatch, *entries):
    monkeypatch.setenv("SIMWIRE_DATA_PATH", os.pathsep.join(str(e) for e in entries))


def test_next_to_the_diagram(folders):
    csv(folders["diagrams"], 1.0)
    assert recorded(diagram(folders["diagrams"])) == 1.0


def test_next_to_the_diagram_wins_over_the_data_path(folders, monkeypatch):
    csv(folders["diagrams"], 1.0)
    csv(folders["data1"], 2.0)
    set_path(monkeypatch, folders["data1"])
    assert recorded(diagram(folders["diagrams"])) == 1.0


def test_relative_to_the_diagram_not_the_working_directory(folders):
    csv(folders["diagrams"], 1.0)
    csv(folders["cwd"], 9.0)
    assert recorded(diagram(folders["diagrams"])) == 1.0


def test_working_directory_is_not_searched(folders):
    csv(folders["cwd"], 9.0)
    with pytest.raises(DiagramError, match="data file 'data.csv' not found"):
        compile_model(load_diagram(diagram(folders["diagrams"])))


def test_along_the_data_path(folders, monkeypatch):
    csv(folders["data1"], 2.0)
    set_path(monkeypatch, folders["data1"])
    assert recorded(diagram(folders["diagrams"])) == 2.0


def test_several_entries_are_searched_in_order(folders, monkeypatch):
    csv(folders["data1"], 2.0)
    csv(folders["data2"], 3.0)
    set_path(monkeypatch, folders["data1"], folders["data2"])
    assert recorded(diagram(folders["diagrams"])) == 2.0
    set_path(monkeypatch, folders["data2"], folders["data1"])
    assert recorded(diagram(folders["diagrams"])) == 3.0


def test_entries_without_the_file_are_skipped(folders, monkeypatch, tmp_path):
    csv(folders["data2"], 3.0)
    set_path(monkeypatch, tmp_path / "does_not_exist", folders["data1"], "", folders["data2"])
    assert recorded(diagram(folders["diagrams"])) == 3.0


def test_subfolder_names_resolve_along_the_data_path(folders, monkeypatch):
    csv(folders["data2"], 4.0, name="gait/winter.csv")
    set_path(monkeypatch, folders["data1"], folders["data2"])
    assert recorded(diagram(folders["diagrams"], file="gait/winter.csv")) == 4.0


def test_absolute_file_name(folders):
    data = csv(folders["data1"], 5.0)
    assert recorded(diagram(folders["diagrams"], file=data)) == 5.0


def test_not_found_lists_where_it_looked(folders, monkeypatch):
    set_path(monkeypatch, folders["data1"], folders["data2"])
    path = diagram(folders["diagrams"])
    with pytest.raises(DiagramError) as info:
        compile_model(load_diagram(path))
    (problem,) = info.value.problems
    text = problem.message
    assert "data file 'data.csv' not found" in text
    for folder in ("diagrams", "data1", "data2"):
        assert str(folders[folder]) in text
    assert text.index(str(folders["diagrams"])) < text.index(str(folders["data1"])) \
        < text.index(str(folders["data2"]))
    assert "SIMWIRE_DATA_PATH" in text
    assert problem.where.file == str(path) and problem.where.block == "tab"
    assert problem.where.line == 5                     # the 'file:' line


def test_table_in_a_sub_diagram_resolves_next_to_the_sub_diagram(folders, monkeypatch):
    lib = folders["diagrams"] / "lib"
    csv(lib, 6.0)
    csv(folders["diagrams"], 1.0)            # same name next to the outer diagram: not used
    (lib / "source.yaml").write_text(textwrap.dedent("""\
        blocks:
          tab: {type: source.table, file: data.csv, columns: [x]}
        outputs:
          y: tab.x
        """))
    outer = folders["diagrams"] / "outer.yaml"
    outer.write_text(textwrap.dedent("""\
        time: {stop: 0.1, step: 0.1}
        blocks:
          src: {type: diagram, file: lib/source.yaml}
          rec: {type: sink.recorder}
        connect:
          - src.y -> rec.x
        """))
    assert recorded(outer) == 6.0
