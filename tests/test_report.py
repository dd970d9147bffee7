"""Reports: self-contained HTML and Markdown with the drawing, summary, plots, final values
and sections added by other tools.

Numbers in the report are checked against an independent run of the same diagram
through simwire.compiler, and the block list against the YAML file read with PyYAML.
"""

from __future__ import annotations

import base64
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from html.parser import HTMLParser

import matplotlib
import pytest
import yaml

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from simwire.compiler import compile as compile_model  # noqa: E402
from simwire.diagram import load_diagram  # noqa: E402
from simwire.report import ReportSection, Table, build_report, markdown_table  # noqa: E402
from simwire.sweep import parse_sweeps  # noqa: E402

from conftest import DIAGRAMS, REPO, write_diagram  # noqa: E402

MOTOR = DIAGRAMS / "motor_pid.yaml"
SHORT = {"time.stop": 0.5}
PNG = b"\x89PNG\r\n\x1a\n"


class _Page(HTMLParser):
    """Tables (caption, header, rows), images and inline SVG of an HTML page."""

    def __init__(self):
        super().__init__()
        self.tables, self.images, self.svgs, self.headings = [], [], [], []
        self._cell = self._table = self._svg = self._heading = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table":
            self._table = {"caption": "", "rows": []}
        elif tag == "tr" and self._table is not None:
            self._table["rows"].append([])
        elif tag in ("td", "th", "caption") and self._table is not None:
            self._cell = ""
        elif tag == "img":
            self.images.append(attrs)
        elif tag == "svg":
            self._svg = []
        elif tag in ("h1", "h2"):
            self._heading = ""

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._table is not None:
            self._table["rows"][-1].append(self._cell)
            self._cell = None
        elif tag == "caption" and self._table is not None:
            self._table["caption"], self._cell = self._cell, None
        elif tag == "table":
            self.tables.append(self._table)
            self._table = None
        elif tag == "svg":
            self.svgs.append(self._svg)
            self._svg = None
        elif tag in ("h1", "h2"):
            self.headings.append(self._heading)
            self._heading = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data
        if self._svg is not None and data.strip():
            self._svg.append(data.strip())
        if self._heading is not None:
            self._heading += data


def _page(path):
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def _table(page, caption):
    [table] = [t for t in page.tables if t["caption"] == caption]
    return table["rows"]


def _md_tables(text):
    """Every pipe table of a Markdown text as lists of raw lines."""
    tables, current = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    return tables


def _md_cells(line):
    """Cells of one pipe-table row, honouring escaped pipes."""
    assert line.startswith("| ") and line.endswith(" |"), line
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line[1:-1])]


def _md_section(text, title):
    return text.split(f"\n## {title}\n", 1)[1].split("\n## ", 1)[0]


@pytest.fixture(scope="module")
def custom():
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    section = ReportSection(
        "Paper vs reproduced <check>",
        text="The overshoot is **53.7 %** with the filtered derivative (x < 3 & y).",
        tables=[Table(["quantity", "paper", "reproduced"], [["overshoot | %", 53.2, 53.7], ["<b>N</b>", None, 1000]],
                      caption="Reproduction")],
        figures=[(fig, "A custom figure")])
    yield section
    plt.close(fig)


@pytest.fixture(scope="module")
def report(tmp_path_factory, custom):
    out = tmp_path_factory.mktemp("report")
    return build_report(MOTOR, out, overrides=SHORT, analyses=[custom])


@pytest.fixture(scope="module")
def reference():
    """The same run, done independently through the compiler and master."""
    return compile_model(load_diagram(MOTOR, overrides=SHORT)).run()


def test_both_files_and_figures_exist(report):
    assert report.html.name == "report.html" and report.html.is_file()
    assert report.markdown.name == "report.md" and report.markdown.is_file()
    md = report.markdown.read_text()
    pngs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(pngs) == 3        # drawing, one recorder, the custom figure
    for name in pngs:
        assert "/" not in name and (report.markdown.parent / name).read_bytes()[:8] == PNG
    assert md.index("## Diagram") < md.index("## Summary") < md.index("## Recorded signals") \
        < md.index("## Final values") < md.index("## Paper vs reproduced")


def test_html_embeds_the_drawing_and_a_plot_per_recorder(report):
    page = _page(report.html)
    assert "src=\"http" not in report.html.read_text() and "<link" not in report.html.read_text()
    [svg_text] = page.svgs                                 # the drawing, inline
    spec = yaml.safe_load(MOTOR.read_text())
    for name, block in spec["blocks"].items():
        assert name in svg_text and block["type"] in svg_text
    svg = report.html.read_text().split("<svg", 1)[1].split("</svg>", 1)[0]
    ET.fromstring("<svg" + svg + "</svg>")                 # well-formed XML
    recorders = [n for n, b in spec["blocks"].items() if b["type"] == "sink.recorder"]
    plots = [i for i in page.images if i["alt"].startswith("Recorder ")]
    assert [i["alt"].split(":")[0] for i in plots] == [f"Recorder {r}" for r in recorders]
    for img in page.images:
        assert img["src"].startswith("data:image/png;base64,")
        assert base64.b64decode(img["src"].split(",", 1)[1])[:8] == PNG


def test_summary_lists_every_block_with_its_type(report):
    spec = yaml.safe_load(MOTOR.read_text())
    rows = _table(_page(report.html), "Blocks")
    assert rows[0] == ["block", "type", "kind", "parameters"]
    assert {r[0]: r[1] for r in rows[1:]} == {n: b["type"] for n, b in spec["blocks"].items()}
    params = {r[0]: r[3] for r in rows[1:]}
    assert "kp = Kp = 9.5059" in params["pid"] and "La = 12e-3 = 0.012" in params["motor"]
    run = dict(_table(_page(report.html), "Run")[1:])
    assert run["name"] == "motor_pid" and run["solver"].startswith("rk4") and run["status"] == "completed"
    assert run["step"] == "0.0001 s" and run["time span"].startswith("0 .. 0.5 s (5000 steps")
    assert re.fullmatch(r"[0-9a-f]{64}", run["diagram hash"])
    assert run["diagram hash"] == load_diagram(MOTOR, overrides=SHORT).hash
    for package in ("simwire", "numpy", "control"):
        assert package in run["versions"]
    assert float(run["wall time"].split()[0]) > 0


def test_final_values_equal_an_independent_run(report, reference):
    rows = _table(_page(report.html), "At t = 0.5 s")
    assert rows[0] == ["signal", "unit", "final value"]
    html_values = {r[0]: float(r[2]) for r in rows[1:]}
    md_rows = _md_tables(_md_section(report.markdown.read_text(), "Final values"))[0]
    md_values = {c[0]: float(c[2]) for c in map(_md_cells, md_rows[2:])}
    assert set(html_values) == set(md_values) == set(reference.names)
    for name in reference.names:
        expected = reference[name][-1]
        assert html_values[name] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        assert md_values[name] == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert {r[0]: r[1] for r in rows[1:]}["rec.angle"] == "rad"


def test_markdown_tables_are_well_formed(report):
    tables = _md_tables(report.markdown.read_text())
    assert len(tables) == 4          # run, blocks, final values, the custom one
    for lines in tables:
        width = len(_md_cells(lines[0]))
        assert set(_md_cells(lines[1])) == {"---"} and len(_md_cells(lines[1])) == width
        for line in lines[2:]:
            assert len(_md_cells(line)) == width, line
    # rendered by an independent Markdown implementation, the tables hold what the HTML holds
    import markdown
    rendered = _Page()
    rendered.feed(markdown.markdown(report.markdown.read_text(), extensions=["tables"]))
    html_rows = [t["rows"] for t in _page(report.html).tables]
    assert [t["rows"] for t in rendered.tables] == html_rows


def test_custom_section_in_both_outputs_and_escaped(report):
    page = _page(report.html)
    assert "Paper vs reproduced <check>" in page.headings      # parsed back from escaped text
    rows = _table(page, "Reproduction")
    assert rows == [["quantity", "paper", "reproduced"], ["overshoot | %", "53.2", "53.7"],
                    ["<b>N</b>", "", "1000"]]
    text = report.html.read_text()
    assert "&lt;b&gt;N&lt;/b&gt;" in text and "<b>N</b>" not in text
    assert "<strong>53.7 %</strong>" in text                 # the section's Markdown rendered
    assert any(i["alt"] == "A custom figure" for i in page.images)
    md = _md_section(report.markdown.read_text(), "Paper vs reproduced &lt;check&gt;")
    assert "The overshoot is **53.7 %**" in md and "*Reproduction*" in md
    [lines] = _md_tables(md)
    assert [_md_cells(line) for line in lines[2:]] == [["overshoot | %", "53.2", "53.7"],
                                                       ["&lt;b&gt;N&lt;/b&gt;", "", "1000"]]
    assert re.search(r"!\[A custom figure\]\(report-[a-z-]+\.png\)", md)


def test_sweep_report_has_one_final_value_per_member(tmp_path):
    batch = parse_sweeps(["pid.kp=[5, 12]"])
    rep = build_report(MOTOR, tmp_path, overrides={"time.stop": 0.2}, batch=batch)
    rows = _table(_page(rep.html), "At t = 0.2 s")
    assert rows[0] == ["signal", "unit", "member", "final value"]
    got = {(r[0], r[2]): float(r[3]) for r in rows[1:]}
    for k, kp in enumerate([5, 12]):
        alone = compile_model(load_diagram(MOTOR, overrides={"time.stop": 0.2, "pid.kp": kp})).run()
        assert got[("rec.angle", f"{k} (pid.kp={kp})")] == pytest.approx(alone["rec.angle"][-1], rel=1e-9)
    assert "kp = 5 .. 12 (batch of 2)" in {r[0]: r[3] for r in _table(_page(rep.html), "Blocks")[1:]}["pid"]


def test_analysis_callable_gets_model_and_result(tmp_path):
    def overshoot(model, result):
        angle = result["rec.angle"]
        return ReportSection("Step", tables=[Table(["overshoot %"], [[100 * (angle.max() - 1)]])])
    rep = build_report(MOTOR, tmp_path, overrides=SHORT, analyses=[overshoot])
    [[value]] = _table(_page(rep.html), "")[1:]
    alone = compile_model(load_diagram(MOTOR, overrides=SHORT)).run()["rec.angle"]
    assert float(value) == pytest.approx(100 * (alone.max() - 1), rel=1e-5)


def test_failed_run_still_gets_a_report(tmp_path):
    spec = {"name": "faulty", "time": {"stop": 1.0, "step": 0.01},
            "blocks": {"s": {"type": "source.ramp", "slope": 2}, "f": {"type": "test.fault", "time": 0.5},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["s.out -> f.in", "f.out -> rec.y"]}
    rep = build_report(write_diagram(tmp_path, spec), tmp_path / "r")
    run = dict(_table(_page(rep.html), "Run")[1:])
    assert run["status"].startswith("failed") and "simulated failure" in run["status"]
    [[_, _, last]] = _table(_page(rep.html), "At t = 0.49 s")[1:]
    assert float(last) == pytest.approx(2 * 0.49)            # the ramp up to the failure


def test_table_rows_must_match_columns():
    with pytest.raises(ValueError, match="row 1 has 1 cells for 2 columns"):
        Table(["a", "b"], [[1, 2], [3]])
    assert markdown_table(Table(["a|b"], [["x\ny"]])) == "| a\\|b |\n| --- |\n| x y |"


def test_markdown_cells_render_as_written():
    import markdown
    cells = ["x*y*z", "<b>bold?</b> & [l](u)", "a|b", "back\\slash `tick`", 2.5]
    text = markdown_table(Table(["c"] * 5, [cells]))
    page = _Page()
    page.feed(markdown.markdown(text, extensions=["tables"]))   # an independent Markdown renderer
    [table] = page.tables
    assert table["rows"][1] == ["x*y*z", "<b>bold?</b> & [l](u)", "a|b", "back\\slash `tick`", "2.5"]


def _simwire(*args, cwd):
    return subprocess.run([sys.executable, "-m", "simwire.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


def test_cli_draw_and_report(tmp_path):
    proc = _simwire("draw", MOTOR, "-o", tmp_path / "d.svg", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert ET.parse(tmp_path / "d.svg").getroot().tag.endswith("svg")
    assert "5 blocks, 8 wires (1 feedback)" in proc.stdout
    proc = _simwire("draw", "motor_pid", cwd=tmp_path)
    assert proc.returncode == 0 and (tmp_path / "out" / "motor_pid" / "diagram.svg").is_file()
    proc = _simwire("report", "motor_pid", "--set", "time.stop=0.1", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    folder = tmp_path / "out" / "motor_pid" / "report"
    assert (folder / "report.html").is_file() and (folder / "report.md").is_file()


@pytest.mark.parametrize("args, text", [
    (("draw", "motor_pid", "-o", "d.gif"), "format 'gif'"),
    (("draw", "no_such.yaml"), "not found"),
    (("report", "motor_pid", "--set", "pid.kq=1"), "kq"),
    (("report", "motor_pid", "--sweep", "pid.kp=1:2"), "start:step:stop"),
])
def test_cli_bad_input_exits_2(tmp_path, args, text):
    proc = _simwire(*args, cwd=tmp_path)
    assert proc.returncode == 2 and text in proc.stderr and "Traceback" not in proc.stderr


def test_cli_failed_run_exits_1_with_report(tmp_path):
    spec = {"name": "faulty", "time": {"stop": 1.0, "step": 0.01},
            "blocks": {"s": {"type": "source.ramp"}, "f": {"type": "test.fault", "time": 0.5},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["s.out -> f.in", "f.out -> rec.y"]}
    path = write_diagram(tmp_path, spec)
    # test.fault is registered by tests/conftest.py: import it in the child process
    code = ("import sys; sys.path.insert(0, 'tests'); import conftest; from simwire.cli import main; "
            f"sys.exit(main(['report', r'{path}', '-o', r'{tmp_path / 'r'}', '-q']))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 1 and "failed" in proc.stderr
    assert (tmp_path / "r" / "report.html").is_file()
