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


def test_absolute_file_name(folders, monkeypatch):
    data = csv(folders["data1"], 5.0)
    set_path(monkeypatch, folders["data1"])     # an absolute name must lie in a data folder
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


# ----------------------------------------------------------------------------- confinement
# Data values ({data: FILE, column: NAME}) go through simwire.datafile.resolve_data_file:
# files next to the diagram or in SIMWIRE_DATA_PATH folders only, and no error quotes a file.
SECRET = "s3cr3t-Pa55"


def value_diagram(folder, file, column="x") -> Path:
    path = Path(folder) / "v.yaml"
    path.write_text(textwrap.dedent(f"""\
        time: {{stop: 0.2, step: 0.1}}
        parameters:
          x0: {{data: '{file}', column: {column}, row: 1}}
        blocks:
          c: {{type: source.constant, value: x0}}
          rec: {{type: sink.recorder}}
        connect:
          - c.out -> rec.c
        """))
    return path


def load_problem(path) -> str:
    with pytest.raises(DiagramError) as info:
        load_diagram(path)
    (problem,) = info.value.problems
    return problem.message


def test_a_dotdot_escape_is_refused_without_reading_the_file(folders, tmp_path):
    (tmp_path / "secret.csv").write_text(f"x\n{SECRET}\n1\n")
    text = load_problem(value_diagram(folders["diagrams"], "../secret.csv"))
    assert "outside the folders data may come from" in text
    assert str((tmp_path / "secret.csv").resolve()) in text and str(folders["diagrams"]) in text
    assert "SIMWIRE_DATA_PATH" in text and "SIMWIRE_DATA_ANYWHERE=1" in text
    assert SECRET not in text


def test_the_issues_etc_shadow_example_is_refused(folders):
    text = load_problem(value_diagram(folders["diagrams"], "../../../../../../../../etc/shadow"))
    assert "is /etc/shadow, outside the folders" in text and "root:" not in text


def test_an_absolute_path_outside_is_refused_unless_its_folder_is_listed(folders, monkeypatch):
    data = csv(folders["data1"], 5.0)
    path = value_diagram(folders["diagrams"], data)
    assert "outside the folders data may come from" in load_problem(path)
    set_path(monkeypatch, folders["data1"])
    assert load_diagram(path).parameters["x0"] == 5.0


def test_simwire_data_anywhere_lifts_the_confinement(folders, monkeypatch, tmp_path):
    csv(tmp_path, 7.0, name="elsewhere.csv")
    monkeypatch.setenv("SIMWIRE_DATA_ANYWHERE", "1")
    assert load_diagram(value_diagram(folders["diagrams"], "../elsewhere.csv")).parameters["x0"] == 7.0


def test_a_link_pointing_out_is_refused(folders, tmp_path):
    target = csv(tmp_path, 8.0, name="target.csv")
    (folders["diagrams"] / "link.csv").symlink_to(target)
    assert "outside the folders data may come from" in load_problem(value_diagram(folders["diagrams"], "link.csv"))


def test_dotdot_that_stays_inside_is_fine(folders):
    csv(folders["diagrams"], 9.0)
    (folders["diagrams"] / "sub").mkdir()
    assert load_diagram(value_diagram(folders["diagrams"], "sub/../data.csv")).parameters["x0"] == 9.0


def test_a_binary_file_is_not_quoted(folders):
    (folders["diagrams"] / "blob.csv").write_bytes(b"\x89PNG\r\n\x1a\n" + SECRET.encode() + b"\xff\xfe\n")
    text = load_problem(value_diagram(folders["diagrams"], "blob.csv"))
    assert "not UTF-8 text" in text and SECRET not in text and "0x89" not in text and "PNG" not in text


def test_a_text_file_that_is_no_csv_table_is_not_quoted(folders):
    (folders["diagrams"] / "notes.csv").write_text(f"root:{SECRET}:19000:0:99999:7:::\nbin:*:19000\n")
    text = load_problem(value_diagram(folders["diagrams"], "notes.csv"))
    assert "no column 'x'" in text and "does not parse as a CSV table" in text
    assert SECRET not in text and "19000" not in text


def test_a_csv_table_lists_its_columns_but_not_its_cells(folders):
    (folders["diagrams"] / "t.csv").write_text(f"time,x,label\n0,{SECRET},a\n1,2,b\n")
    assert "available columns: time, x, label" in load_problem(value_diagram(folders["diagrams"], "t.csv", "nope"))
    text = load_problem(value_diagram(folders["diagrams"], "t.csv"))
    assert f"{folders['diagrams'] / 't.csv'}:2: column 'x'" in text
    assert "non-numeric cell" in text and SECRET not in text


def test_not_found_without_any_folder_says_how_to_set_the_path(monkeypatch):
    from simwire.datafile import resolve_data_file
    monkeypatch.delenv("SIMWIRE_DATA_PATH", raising=False)
    with pytest.raises(DiagramError) as info:
        resolve_data_file("winter_knee_prosthesis_inputs.csv", None)
    text = str(info.value)
    assert "(nowhere)" not in text and "SIMWIRE_DATA_PATH is not set" in text
    assert "Biomechanics and Motor Control of Human Movement" in text and "README.md" in text


def test_not_found_names_every_folder_searched(folders, monkeypatch):
    from simwire.datafile import resolve_data_file
    set_path(monkeypatch, folders["data1"], folders["data2"])
    with pytest.raises(DiagramError) as info:
        resolve_data_file("gone.csv", folders["diagrams"])
    text = str(info.value)
    positions = [text.index(str(folders[f])) for f in ("diagrams", "data1", "data2")]
    assert positions == sorted(positions) and "set SIMWIRE_DATA_PATH" in text
    assert "Winter" not in text                   # the data's origin only for Winter's tables



def test_a_table_outside_the_data_folders_is_refused_too(folders, tmp_path, monkeypatch):
    """source.table files are data too; FMU and model paths (../fmus/build) stay free."""
    (tmp_path / "secret.csv").write_text(f"time,x\n0,{SECRET}\n1,2\n")
    with pytest.raises(DiagramError) as info:
        compile_model(load_diagram(diagram(folders["diagrams"], "../secret.csv")))
    text = str(info.value)
    assert "outside the folders data may come from" in text and SECRET not in text
    csv(tmp_path, 3.0, name="secret.csv")
    set_path(monkeypatch, tmp_path)
    assert recorded(diagram(folders["diagrams"], "../secret.csv")) == 3.0
