"""Smoke test of benchmarks/reproduce_exo.py: a tiny tuning, the report's numbers checked."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

import exo_reference as ref
from conftest import REPO

_spec = importlib.util.spec_from_file_location("reproduce_exo", REPO / "benchmarks" / "reproduce_exo.py")
reproduce_exo = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reproduce_exo)

POSES = [(0, 0, 0), (20, 70, 55), (80, 65, 55), (37, 93, 27)]
# Table 4.1 of the thesis, in the spec's order Kp1 Ki1 Kd1 Kp2 Ki2 Kd2 Kp3 Ki3 Kd3
TABLE_4_1 = [30.5720, 0.4875, 0.0979, 27.4306, 0.3887, 0.0, 4.5126, 1.7286, 0.0]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("exo")
    assert reproduce_exo.main(["-o", str(out), "--quick", "--iterations", "2", "--particles", "3"]) == 0
    return out


def row(md: str, first_cell: str) -> list:
    """The cells of the report.md table row whose first cell is ``first_cell``."""
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if cells[0] == first_cell:
            return cells
    raise AssertionError(f"no row {first_cell!r}")


def test_report_files_written(report):
    assert (report / "report.html").stat().st_size > 10_000       # figures embedded
    assert len(list(report.glob("report-*.png"))) == 6
    html = (report / "report.html").read_text()
    assert "Table 4.1" in html and "figure only" in html


def test_fk_rows_equal_homogeneous_transform_product(report):
    md = (report / "report.md").read_text()
    for pose in POSES:
        cells = row(md, f"({pose[0]}, {pose[1]}, {pose[2]})")
        printed = np.array([float(c) for c in cells[1:4]])
        np.testing.assert_allclose(printed, ref.end_effector_mm(np.radians(pose)), atol=6e-5)


def test_tuning_record_and_table_4_1_column(report):
    tune = json.loads((report / "tune.json").read_text())
    assert tune["iterations"] == 2 and tune["simulations"] == 6
    md = (report / "report.md").read_text()
    thesis = [float(row(md, f"{name} ({key})")[2])
              for name, key in zip(["Kp1", "Ki1", "Kd1", "Kp2", "Ki2", "Kd2", "Kp3", "Ki3", "Kd3"],
                                   tune["best"])]
    assert thesis == TABLE_4_1


@pytest.mark.parametrize("first_cell", ["PID: final angles [deg]", "cascade (Table 4.1), disturbed: final angles [deg]"])
def test_final_angles_reach_the_thesis_target(report, first_cell):
    cells = row((report / "report.md").read_text(), first_cell.replace("[", "\\[").replace("]", "\\]"))
    np.testing.assert_allclose([float(v) for v in cells[2].split(",")], [30.0, 0.0, 60.0], atol=1e-3)
