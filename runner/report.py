"""Reports of a diagram run: self-contained HTML and Markdown with figures and tables.

A report is a list of :class:`ReportSection` (a title, Markdown text, :class:`Table` s
and matplotlib figures) written by :func:`write_report` to ``report.html`` (figures
embedded: PNG as base64, the diagram drawing as inline SVG, so the one file is all one
needs to view it) and ``report.md`` (PNG files beside it, referenced relatively).

:func:`build_report` compiles and runs a diagram and writes the standard report: the
drawing of the diagram, a summary (time span, solver, batch, blocks and parameters,
hash, versions, wall time, status), one plot per recorder and the final values, followed
by any analysis sections other tools pass in (design tables, root loci, step responses,
"paper vs reproduced" tables)::

    from simwire.report import ReportSection, Table, build_report
    extra = ReportSection("PD design", "Gains from the root locus.",
                          tables=[Table(["quantity", "paper", "reproduced"], [["Ko", 314, 314.6]])],
                          figures=[(fig, "Root locus with the design point")])
    build_report("diagrams/knee_pd.yaml", "out/knee_pd/report", analyses=[extra])
"""

from __future__ import annotations

import base64
import html
import io
import re
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from .errors import BlockRuntimeError, SimulationInterrupted
from .extras import require

FINAL_DIGITS = 10        # final values are shown to 10 significant digits
MAX_MEMBERS = 50         # batch members listed per signal in the final-values table


@dataclass
class Table:
    """A table of a report: column titles, rows of cells and an optional caption.

    Cells may be numbers (floats shown with ``digits`` significant digits), strings or
    anything with a ``str``; pass strings to control the formatting yourself.
    """

    columns: list
    rows: list
    caption: str = ""
    digits: int = 6

    def __post_init__(self):
        self.columns = [str(c) for c in self.columns]
        self.rows = [list(r) for r in self.rows]
        for i, row in enumerate(self.rows):
            if len(row) != len(self.columns):
                raise ValueError(f"table {self.caption or self.columns!r}: row {i} has {len(row)} cells "
                                 f"for {len(self.columns)} columns")


@dataclass
class ReportFigure:
    """A matplotlib figure with a caption; ``fmt="svg"`` embeds it as inline SVG in HTML."""

    figure: object
    caption: str = ""
    fmt: str = "png"
    dpi: int = 110
    name: str = ""      # file stem beside report.md (default: from the section title)


@dataclass
class ReportSection:
    """One section of a report.

    Parameters
    ----------
    title : str
    text : str
        Markdown (paragraphs, lists, ``code``, emphasis) shown under the title.
    tables : list of Table
    figures : list
        matplotlib Figures, ``(figure, caption)`` pairs or :class:`ReportFigure` s.
    """

    title: str
    text: str = ""
    tables: list = field(default_factory=list)
    figures: list = field(default_factory=list)

    def figure_items(self) -> list:
        items = []
        for item in self.figures:
            if isinstance(item, ReportFigure):
                items.append(item)
            elif isinstance(item, tuple):
                items.append(ReportFigure(*item))
            else:
                items.append(ReportFigure(item))
        return items


@dataclass
class Report:
    """What :func:`build_report` wrote, and the run behind it."""

    html: Path
    markdown: Path
    result: object
    model: object


# ----------------------------------------------------------------------------- cells
def format_cell(value, digits: int = 6) -> str:
    """Text of one table cell: floats to ``digits`` significant digits, arrays as short lists."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_, str)):
        return str(value)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, Fraction):
        return str(value) if value.denominator != 1 else str(value.numerator)
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.{digits}g}"
    if isinstance(value, (complex, np.complexfloating)):
        return f"{value.real:.{digits}g}{value.imag:+.{digits}g}j"
    if isinstance(value, (list, tuple, np.ndarray)):
        flat = np.asarray(value, dtype=object).ravel()
        inner = ", ".join(format_cell(v, digits) for v in flat[:8])
        return f"[{inner}{', ...' if flat.size > 8 else ''}]"
    return str(value)


def markdown_table(table: Table) -> str:
    """A pipe table; cells show as written (``|``, ``*``, ``<`` ... escaped), line breaks become spaces."""
    cell = lambda v: _md_cell(v, table.digits)
    lines = ["| " + " | ".join(cell(c) for c in table.columns) + " |",
             "| " + " | ".join("---" for _ in table.columns) + " |"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.rows]
    caption = f"*{_md_escape(table.caption)}*\n\n" if table.caption else ""
    return caption + "\n".join(lines)


def html_table(table: Table) -> str:
    """An HTML table, every cell escaped; numeric cells right-aligned."""
    esc = lambda v: html.escape(v if isinstance(v, str) else format_cell(v, table.digits))
    num = lambda v: ' class="num"' if isinstance(v, (int, float, np.number)) and not isinstance(v, bool) else ""
    parts = ["<table>"]
    if table.caption:
        parts.append(f"<caption>{html.escape(table.caption)}</caption>")
    parts.append("<thead><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in table.columns) + "</tr></thead>")
    parts.append("<tbody>")
    parts += ["<tr>" + "".join(f"<td{num(v)}>{esc(v)}</td>" for v in row) + "</tr>" for row in table.rows]
    parts.append("</tbody></table>")
    return "\n".join(parts)


def _md_escape(text: str) -> str:
    """Inline Markdown text that shows as written (``_`` inside words needs no escape)."""
    text = " ".join(str(text).split()).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return re.sub(r"([\\`*\[\]|])", r"\\\1", text)


def _md_cell(value, digits) -> str:
    # entities for & < > (every Markdown flavour reads them), backslashes for the rest
    return _md_escape(value if isinstance(value, str) else format_cell(value, digits))


# ----------------------------------------------------------------------------- figures
def figure_bytes(fig, fmt="png", dpi=110) -> bytes:
    """A matplotlib figure as PNG or SVG bytes (SVG keeps text as text, no timestamp)."""
    from .draw import save_figure
    buffer = io.BytesIO()
    save_figure(fig, buffer, fmt, dpi)
    return buffer.getvalue()


def _inline_svg(data: bytes) -> str:
    text = data.decode("utf-8")
    return text[text.index("<svg"):]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "figure"


# ----------------------------------------------------------------------------- writing
CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; max-width: 1100px;
       margin: 2em auto; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { border-bottom: 2px solid #1f3b57; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0 1.4em; font-size: 0.92em; }
caption { caption-side: top; text-align: left; font-style: italic; padding-bottom: .3em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: left; vertical-align: top; }
th { background: #eef2f6; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0 1.8em; }
figure img, figure svg { max-width: 100%; height: auto; }
figcaption { font-style: italic; color: #555; }
code { background: #f3f3f3; padding: 0 .2em; }
"""


def _markdown_to_html(text: str) -> str:
    markdown = require("markdown", "HTML reports")
    return markdown.markdown(text, extensions=["tables", "fenced_code"])


def write_report(title, sections, out_dir, intro: str = "", stem: str = "report") -> tuple:
    """Write ``<stem>.html`` and ``<stem>.md`` (with PNG files beside it) into ``out_dir``.

    Parameters
    ----------
    title : str
        The report's heading.
    sections : list of ReportSection
    out_dir : str or Path
        Created if needed.
    intro : str
        Markdown under the heading.
    stem : str
        File name stem of the two reports and prefix of the figure files.

    Returns
    -------
    (Path, Path)
        The HTML and Markdown files.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    body = [f"<h1>{html.escape(title)}</h1>"]
    md = [f"# {_md_escape(title)}", ""]
    if intro:
        body.append(_markdown_to_html(intro))
        md += [intro.strip(), ""]
    used: set = set()
    for section in sections:
        body.append(f"<section>\n<h2>{html.escape(section.title)}</h2>")
        md += [f"## {_md_escape(section.title)}", ""]
        if section.text:
            body.append(_markdown_to_html(section.text))
            md += [section.text.strip(), ""]
        for table in section.tables:
            body.append(html_table(table))
            md += [markdown_table(table), ""]
        for item in section.figure_items():
            name = _unique(f"{stem}-{_slug(item.name or section.title)}", used)
            body.append(_html_figure(item, out, name))
            md += [_md_figure(item, out, name), ""]
        body.append("</section>")
    page = ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")
    html_path, md_path = out / f"{stem}.html", out / f"{stem}.md"
    html_path.write_text(page, encoding="utf-8")
    md_path.write_text("\n".join(md).rstrip() + "\n", encoding="utf-8")
    return html_path, md_path


def _unique(name, used):
    candidate, k = name, 2
    while candidate in used:
        candidate, k = f"{name}-{k}", k + 1
    used.add(candidate)
    return candidate


def _html_figure(item: ReportFigure, out: Path, name: str) -> str:
    caption = f"<figcaption>{html.escape(item.caption)}</figcaption>" if item.caption else ""
    if item.fmt == "svg":
        svg = figure_bytes(item.figure, "svg")
        (out / f"{name}.svg").write_bytes(svg)
        return f"<figure>\n{_inline_svg(svg)}\n{caption}</figure>"
    data = base64.b64encode(figure_bytes(item.figure, "png", item.dpi)).decode("ascii")
    alt = html.escape(item.caption or name, quote=True)
    return f'<figure><img alt="{alt}" src="data:image/png;base64,{data}">{caption}</figure>'


def _md_figure(item: ReportFigure, out: Path, name: str) -> str:
    dpi = max(item.dpi, 150) if item.fmt == "svg" else item.dpi
    (out / f"{name}.png").write_bytes(figure_bytes(item.figure, "png", dpi))
    alt = _md_escape(item.caption or name)
    return f"![{alt}]({name}.png)" + (f"\n\n*{_md_escape(item.caption)}*" if item.caption else "")


# ----------------------------------------------------------------------------- diagram report
def build_report(diagram_path, out_dir=None, overrides=None, analyses=None, *, batch=None,
                 solver=None, fuse=None, quiet=True, statistics=None, failures="stop",
                 record_every=1) -> Report:
    """Compile and run a diagram, then write its report (HTML and Markdown).

    Parameters
    ----------
    diagram_path : str or Path
        A diagram file or the name of a shipped diagram.
    out_dir : str or Path, optional
        Where ``report.html``, ``report.md``, its figures and the run's ``results.csv``,
        ``results.npz`` and ``meta.json`` go; default ``out/<diagram name>/report``.
    overrides : dict, optional
        ``{"block.param": value, "time.stop": value}`` as for ``--set``.
    analyses : list, optional
        Extra :class:`ReportSection` s appended after the standard ones, or callables
        ``f(model, result)`` returning a section or a list of them.
    batch : simwire.compiler.Batch, optional
        A sweep or Monte Carlo population (see :mod:`simwire.sweep`).
    solver, fuse
        As for :func:`simwire.compiler.compile`.
    statistics, failures, record_every
        As for :meth:`simwire.master.Model.run`: a population recorded as statistics
        gets envelope figures and a table of the statistics at the end instead of
        traces; members that failed alone are listed in a table of their own.

    Returns
    -------
    Report
        The two files, the :class:`~simwire.results.Result` and the compiled model.
        A run that fails still gets its report (status and reason in the summary, the
        samples up to the failure in the plots).

    Raises
    ------
    DiagramError
        When the diagram does not load or compile.
    """
    import matplotlib
    matplotlib.use("Agg", force=False)
    from .compiler import compile as compile_model
    from .diagram import load_diagram
    diagram = load_diagram(diagram_path, overrides=overrides)
    model = compile_model(diagram, batch=batch, solver=solver, fuse=fuse)
    out = Path(out_dir) if out_dir is not None else Path("out") / diagram.name / "report"
    try:
        result = model.run(out_dir=out, quiet=quiet, statistics=statistics, failures=failures,
                           record_every=record_every)
    except (BlockRuntimeError, SimulationInterrupted) as exc:
        result = exc.result
    standard = standard_sections(model, result)
    sections = list(standard)
    for extra in analyses or []:
        made = extra(model, result) if callable(extra) and not isinstance(extra, ReportSection) else extra
        sections += made if isinstance(made, list) else [made]
    for section in sections:
        if not isinstance(section, ReportSection):
            raise TypeError(f"report analyses must give ReportSection objects, got {type(section).__name__}")
    intro = _md_escape(diagram.description)     # plain text, shown as written in both files
    html_path, md_path = write_report(diagram.name, sections, out, intro=intro)
    _close(standard)   # the figures made here; callers' figures stay theirs
    return Report(html_path, md_path, result, model)


def standard_sections(model, result) -> list:
    """Diagram drawing, summary, blocks, one plot per recorder, final values."""
    from .draw import draw
    drawing = draw(model, title=None)
    sections = [
        ReportSection("Diagram", figures=[ReportFigure(drawing, f"Block diagram of {model.diagram.name}",
                                                       fmt="svg", name="diagram")]),
        ReportSection("Summary", tables=[summary_table(model, result), blocks_table(model)]),
    ]
    if result.statistics is not None:
        sections += [ReportSection("Population statistics", statistics_text(result),
                                   figures=statistics_figures(model, result)),
                     ReportSection("Final values", tables=[final_statistics_table(result)])]
    else:
        sections += [ReportSection("Recorded signals", figures=recorder_figures(model, result)),
                     ReportSection("Final values", tables=[final_values_table(result, model.graph.batch.labels)])]
    if result.meta.get("failures"):
        sections.append(ReportSection("Failed members", tables=[failures_table(result)]))
    return sections


def _close(sections):
    from matplotlib import pyplot as plt
    for section in sections:
        for item in section.figure_items():
            plt.close(item.figure)


def _seconds(value) -> str:
    """A time as written: exact fractions shown as such beside their decimal value."""
    if isinstance(value, Fraction) and value.denominator != 1 and 10 ** 12 % value.denominator:
        return f"{value} s ({float(value):.6g} s)"
    return f"{float(value):.10g} s"


def summary_table(model, result) -> Table:
    """Name, description, time span, step, solver, batch, hash, versions, wall time, status."""
    d, meta = model.diagram, result.meta
    batch = model.graph.batch
    swept = ", ".join(sorted(batch.values)) or "-"
    status = meta.get("status", "?") + (f": {meta['reason']}" if meta.get("reason") else "")
    rows = [
        ["name", d.name],
        ["description", " ".join(d.description.split()) or "-"],
        ["file", d.file or "-"],
        ["time span", f"{float(d.time.start):.10g} .. {float(d.time.stop):.10g} s "
                      f"({model.n_steps} steps, {len(result.time)} samples recorded)"],
        ["step", _seconds(d.time.step)],
        ["solver", model.solver + (f"; fused linear groups: {len(model.fused)}" if model.fused else "")],
        ["batch", f"{model.batch}" + (f" (varying {swept})" if batch.values else "")],
        ["overrides", ", ".join(f"{k}={v}" for k, v in d.overrides.items()) or "-"],
        ["blocks", f"{len(model.graph.blocks)} ({len(model.graph.drivers)} connections)"],
        ["diagram hash", meta.get("diagram_hash", d.hash)],
        ["versions", ", ".join(f"{k} {v}" for k, v in meta.get("versions", {}).items())],
        ["wall time", f"{meta.get('wall_time_s', 0.0):.3f} s"
         + (f" ({meta['build_time_s']:.3f} s of it generating and compiling the C)" if meta.get("build_time_s") else "")],
        ["data", ", ".join(meta.get("files", [])) + " beside this report" if meta.get("files") else "-"],
        ["status", status],
    ]
    return Table(["item", "value"], rows, caption="Run")


def blocks_table(model) -> Table:
    """Every block with its type, kind and the parameters the diagram sets."""
    rows = []
    for name, blk in model.graph.blocks.items():
        spec = model.diagram.blocks.get(name)
        written = spec.values if spec is not None else {}
        params = [_param_text(blk, key, raw) for key, raw in written.items()]
        rows.append([name, blk.type_name, blk.kind, "; ".join(p for p in params if p) or "-"])
    return Table(["block", "type", "kind", "parameters"], rows, caption="Blocks")


def _param_text(blk, key, raw) -> str:
    value = getattr(blk.p, key, raw)
    if key in getattr(blk.p, "batched", ()):
        arr = np.asarray(value, float)
        return f"{key} = {arr.min():.6g} .. {arr.max():.6g} (batch of {arr.shape[0]})"
    if isinstance(value, Path):
        value = value.name
    shown = format_cell(value)
    written = str(raw)
    return f"{key} = {written} = {shown}" if isinstance(raw, str) and written != shown else f"{key} = {shown}"


def recorder_figures(model, result) -> list:
    """One figure per recorder with all its signals (nothing for an empty run)."""
    figures = []
    if not len(result.time):
        return figures
    for name, blk in model.graph.blocks.items():
        if not blk.records:
            continue
        signals = [f"{name}.{port}" for port in blk.input_names() if f"{name}.{port}" in result]
        if not signals:
            continue
        fig = result.plot(names=signals, title=f"recorder {name}")
        figures.append(ReportFigure(fig, f"Recorder {name}: {', '.join(signals)}", name=f"recorder-{name}"))
    return figures


def statistics_text(result) -> str:
    """What the envelopes of a statistics run are made of."""
    stats = result.statistics
    qs = ", ".join(f"p{q:g}" for q in stats.spec.quantiles)
    exact = "exact" if stats.exact else "from merged summaries (rank error bound in simwire.stats)"
    return (f"Computed while running across {stats.members} members, per recorded step: count, mean, "
            f"std, min, max and the quantiles {qs} ({exact}).  No member's trace was kept.")


def statistics_figures(model, result) -> list:
    """One envelope figure per recorder of a run recorded as statistics."""
    if not len(result.time):
        return []
    recorded = {n for n, _w, _u in result.statistics.specs}
    figures = []
    for name, blk in model.graph.blocks.items():
        signals = [f"{name}.{port}" for port in blk.input_names() if f"{name}.{port}" in recorded] \
            if blk.records else []
        if signals:
            fig = result.plot(names=signals, title=f"recorder {name}")
            figures.append(ReportFigure(fig, f"Recorder {name}: envelopes of {', '.join(signals)} "
                                             "across the members", name=f"statistics-{name}"))
    return figures


def final_statistics_table(result) -> Table:
    """Every signal element at the end: count, mean, std, min, quantiles, max across members."""
    stats = result.statistics
    names = ["count", "mean", "std", "min"] + list(stats.spec.names) + ["max"]
    rows = []
    for name, width, unit in stats.specs:
        table = stats.signal(name)
        for i in range(width):
            label = name if width == 1 else f"{name}[{i}]"
            rows.append([label, unit or ""] + [float(table[k][-1, i]) for k in names])
    caption = f"At t = {result.time[-1]:.10g} s, across the members" if len(result.time) \
        else "No samples were recorded"
    return Table(["signal", "unit"] + names, rows, caption=caption, digits=FINAL_DIGITS)


def failures_table(result) -> Table:
    """The members that failed alone: which, when, where and why, with their parameters."""
    rows = []
    for e in result.meta.get("failures", [])[:MAX_MEMBERS * 4]:
        where = e.get("block") or "-"
        if e.get("port"):
            where += f".{e['port']}"
        params = ", ".join(f"{k}={format_cell(v)}" for k, v in (e.get("parameters") or {}).items()) or "-"
        rows.append([e["member"], e.get("label") or "-", e.get("time"), where, e.get("reason", ""), params])
    count = result.meta.get("members_failed", len(rows))
    caption = f"{count} members failed alone (stopped there; the others ran on)"
    if count > len(rows):
        caption += f"; the first {len(rows)} shown, meta.json lists every one"
    return Table(["member", "label", "time [s]", "block", "reason", "parameters"], rows, caption=caption)


def final_values_table(result, labels=None) -> Table:
    """The last recorded value of every signal element (per batch member, with its label)."""
    batch = result.batch
    columns = ["signal", "unit"] + (["member"] if batch > 1 else []) + ["final value"]
    rows = []
    if not len(result.time):
        return Table(columns, rows, caption="No samples were recorded")
    for name, data in result.signals.items():
        _, members, width = data.shape
        unit = result.units.get(name) or ""
        for k in range(min(members, MAX_MEMBERS)):
            for i in range(width):
                label = name if width == 1 else f"{name}[{i}]"
                value = float(data[-1, k, i])
                member = f"{k} ({labels[k]})" if labels and k < len(labels) and labels[k] else k
                rows.append([label, unit] + ([member] if batch > 1 else []) + [value])
    caption = f"At t = {result.time[-1]:.10g} s"
    if batch > MAX_MEMBERS:
        caption += f" (first {MAX_MEMBERS} of {batch} batch members)"
    return Table(columns, rows, caption=caption, digits=FINAL_DIGITS)
