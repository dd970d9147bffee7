"""Smoke test of benchmarks/reproduce_exo.py: a tiny tuning, the report's numbers checked.

The floor-free PSO study (benchmarks/exo_pso_study.py) runs its own swarm of 8 x 6 (about
half a minute) and has its own tests (tests/test_pso_study.py): here its section is replaced
by a stub that records how reproduce_exo calls it.
"""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

import control as ct

import exo_reference as ref
from conftest import REPO

from benchmarks import exo_pso_study
from simwire.report import ReportSection

_spec = importlib.util.spec_from_file_location("reproduce_exo", REPO / "benchmarks" / "reproduce_exo.py")
reproduce_exo = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(reproduce_exo)

POSES = [(0, 0, 0), (20, 70, 55), (80, 65, 55), (37, 93, 27)]
# Table 4.1 of the thesis, in the spec's order Kp1 Ki1 Kd1 Kp2 Ki2 Kd2 Kp3 Ki3 Kd3
TABLE_4_1 = [30.5720, 0.4875, 0.0979, 27.4306, 0.3887, 0.0, 4.5126, 1.7286, 0.0]


PSO_CALLS = []


def _pso_stub(out, quick, title="PSO study"):
    PSO_CALLS.append((out, quick, title))
    return ReportSection(title, "stub of the PSO study")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("exo")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(exo_pso_study, "pso_section", _pso_stub)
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
    # 10 plots (FK paths, torques, motor steps, 4 tracking, disturbance, convergence, gains)
    # and 4 diagram drawings (PNG beside report.md, SVG inline in the HTML)
    assert len(list(report.glob("report-*.png"))) == 14
    html = (report / "report.html").read_text()
    assert "Table 4.1" in html and "figure only" in html
    assert PSO_CALLS == [(report, True, "5b. PSO study: eq. (3.88) without its gain-independent floor")]
    assert "stub of the PSO study" in html


def test_report_opens_with_the_table_of_what_is_reproduced(report):
    md = (report / "report.md").read_text()
    headings = [line for line in md.splitlines() if line.startswith("## ")]
    assert headings[0].startswith("## 0. What is reproduced, what differs and why")
    summary = md[md.index(headings[0]):md.index(headings[1])]
    for paper in ["Figs. 4.2, 4.4, 4.6", "Figs. 4.7-4.9", "Figs. 3.29-3.36", "Figs. 4.13-4.14", "Figs. 4.15-4.17",
                  "Figs. 4.22-4.24 (drawn with Table 4.1's gains)", "Table 3.3", "appendices B and C",
                  "App. E: d3 = +19.8 mm"]:
        assert paper in summary, paper
    differences = md[md.index("## 7. Differences explained"):]
    assert "disagree" not in differences              # appendices A and E: one geometry, two conventions
    assert "one geometry in two sign conventions" in summary


def test_diagram_drawings_show_the_thesis_loops(report):
    """Figs. 3.29-3.36 drawn from the shipped diagrams: the SVGs hold their blocks' names."""
    for name, blocks in [("exo_motor_step", ["arm_circuit", "rotor", "kb", "motor"]), ("motor_pid", ["pid", "motor"]),
                         ("exo_pid", ["dist_hold", "m3", "arm"]), ("exo_cascade", ["pos_pid", "vel_pid", "acc_pid"])]:
        svg = (report / f"report-diagram-{name.replace('_', '-')}.svg").read_text()
        assert all(f">{b}<" in svg for b in blocks), name


def test_motor_rows_equal_eq_3_85_and_python_control(report):
    md = (report / "report.md").read_text()
    Jm, Bm, Km, Kb, Ra, La = 0.1, 1e-4, 0.633, 0.633, 0.3, 12e-3
    cells = row(md, "motor: steady speed per volt \\[rad/s\\]")
    assert float(cells[2]) == pytest.approx(Km / (Bm * Ra + Km * Kb), rel=2e-5)      # eq. (3.85) at s = 0
    s = ct.tf("s")
    motor = Km / (s * ((Jm * s + Bm) * (La * s + Ra) + Km * Kb))
    loop = ct.feedback((9.5059 + 55.3120 / s + 0.4084 * s / (1 + s / 1000)) * motor, 1)
    cells = row(md, "PID position step: overshoot \\[%\\]")
    assert float(cells[2]) == pytest.approx(ct.step_info(loop)["Overshoot"], abs=0.02)  # printed to 0.01 %


def test_gravity_rows_equal_newton_euler(report):
    """The model's G2, G3 in section 6 against the independent Newton-Euler code at rest."""
    md = (report / "report.md").read_text()
    for pose in [(90, -90, 0), (70, -20, -55), (0, 0, 0), (30, 45, 60)]:
        cells = row(md, f"q = {pose}")
        model = [float(v) for v in cells[2].split(",")]
        g = ref.rnea(np.radians(pose), np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(model, g[1:], atol=6e-5)           # printed to 4 decimals
        assert float(cells[3]) < 1e-12                                 # appendix E as printed: the same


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
