"""Diagram drawings: layout geometry (every block, port and wire where it belongs) and output files.

The checks are geometric facts of a correct drawing, computed here independently of the
layout code: ports on box edges, wire ends on the ports of the connection (from the
compiled diagram's drivers), orthogonal segments, no wire through a box, no two signals
on one stretch of line, no overlapping boxes, feedback below the blocks.
"""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET

import networkx as nx
import pytest
import yaml

from simwire.compiler import compile_graph
from simwire.diagram import load_diagram
from simwire.draw import Layout, draw, feedback_edges, layout, render
from simwire.errors import DiagramError

from conftest import DIAGRAMS, fmu_overrides, shipped_diagrams, write_diagram

EPS = 1e-6


def _chain():
    return {"name": "chain", "time": {"stop": 0.1, "step": 0.01},
            "blocks": {"src": {"type": "source.step"}, "g": {"type": "math.gain", "k": 2},
                       "x": {"type": "linear.integrator"}, "rec": {"type": "sink.recorder"}},
            "connect": ["src.out -> g.in", "g.out -> x.in", "x.out -> rec.x"]}


def _cascade():
    """Two nested loops, a disturbance source entering mid-way, two recorders."""
    motor = {"type": "motor.dc", "Jm": 0.1, "Bm": 1e-4, "Km": 0.633, "Kb": 0.633, "Ra": 0.3, "La": 12e-3}
    return {"name": "cascade", "time": {"stop": 0.1, "step": 1e-3},
            "blocks": {"ref": {"type": "source.step"}, "dist": {"type": "source.sine", "amplitude": 0.1},
                       "e1": {"type": "math.sum", "signs": "+-"}, "pos": {"type": "math.gain", "k": 20},
                       "e2": {"type": "math.sum", "signs": "+-"},
                       "vel": {"type": "control.pid", "kp": 2, "ki": 10, "kd": 0},
                       "load": {"type": "math.sum", "signs": "++"}, "motor": motor,
                       "rec": {"type": "sink.recorder"}, "rec2": {"type": "sink.recorder"}},
            "connect": ["ref.out -> [e1.in1, rec.ref]", "e1.out -> pos.in", "pos.out -> e2.in1",
                        "e2.out -> vel.in", "vel.out -> [load.in1, rec2.u]", "dist.out -> [load.in2, rec2.dist]",
                        "load.out -> motor.voltage", "motor.angle -> [e1.in2, rec.angle]",
                        "motor.speed -> [e2.in2, rec.speed]"]}


def _with_sub(folder):
    write_diagram(folder, {"name": "ctrl", "inputs": {"r": "err.in1", "y": "err.in2"},
                           "outputs": {"u": "pid.out"},
                           "blocks": {"err": {"type": "math.sum", "signs": "+-"},
                                      "pid": {"type": "control.pid", "kp": 9, "ki": 50, "kd": 0.4, "N": 1000}},
                           "connect": ["err.out -> pid.in"]}, name="ctrl.yaml")
    motor = {"type": "motor.dc", "Jm": 0.1, "Bm": 1e-4, "Km": 0.633, "Kb": 0.633, "Ra": 0.3, "La": 12e-3}
    return write_diagram(folder, {
        "name": "with_sub", "time": {"stop": 0.1, "step": 1e-3},
        "blocks": {"ref": {"type": "source.step"}, "c": {"type": "diagram", "file": "ctrl.yaml"},
                   "motor": motor, "rec": {"type": "sink.recorder"}},
        "connect": ["ref.out -> [c.r, rec.ref]", "c.u -> motor.voltage", "motor.angle -> [c.y, rec.angle]"]})


def _drivers(path):
    return compile_graph(load_diagram(path)).drivers


def _segments(wire):
    return list(zip(wire.points, wire.points[1:]))


def _segment_enters(seg, box, margin=0.5):
    """True when an axis-parallel segment passes through the box's interior."""
    (x1, y1), (x2, y2) = seg
    lo_x, hi_x, lo_y, hi_y = box.x + margin, box.x + box.w - margin, box.y + margin, box.y + box.h - margin
    overlap_x = min(max(x1, x2), hi_x) > max(min(x1, x2), lo_x)
    overlap_y = min(max(y1, y2), hi_y) > max(min(y1, y2), lo_y)
    if abs(y1 - y2) < 0.5:                                   # horizontal
        return lo_y < y1 < hi_y and overlap_x
    return lo_x < x1 < hi_x and overlap_y                  # vertical


def _shared_stretch(seg_a, seg_b, tol=1.0) -> float:
    """Length over which two axis-parallel segments lie on one line (within tol)."""
    (a1, a2), (b1, b2) = seg_a, seg_b
    if abs(a1[1] - a2[1]) < EPS and abs(b1[1] - b2[1]) < EPS and abs(a1[1] - b1[1]) < tol:
        lo, hi = max(min(a1[0], a2[0]), min(b1[0], b2[0])), min(max(a1[0], a2[0]), max(b1[0], b2[0]))
        return max(0.0, hi - lo)
    if abs(a1[0] - a2[0]) < EPS and abs(b1[0] - b2[0]) < EPS and abs(a1[0] - b1[0]) < tol:
        lo, hi = max(min(a1[1], a2[1]), min(b1[1], b2[1])), min(max(a1[1], a2[1]), max(b1[1], b2[1]))
        return max(0.0, hi - lo)
    return 0.0


def _check_geometry(lay: Layout, drivers):
    """Every fact a correct drawing has; returns nothing, asserts everything."""
    # boxes: none overlap
    for a, b in itertools.combinations(lay.boxes.values(), 2):
        apart = a.x + a.w <= b.x or b.x + b.w <= a.x or a.y + a.h <= b.y or b.y + b.h <= a.y
        assert apart, f"boxes {a.name} and {b.name} overlap"
    # ports on the edges: inputs on the left, outputs on the right, inside the height
    for box in lay.boxes.values():
        for x, y in box.inputs.values():
            assert x == pytest.approx(box.x) and box.y < y < box.y + box.h
        for x, y in box.outputs.values():
            assert x == pytest.approx(box.x + box.w) and box.y < y < box.y + box.h
    # one wire per connection, ending on the right ports
    assert len(lay.wires) == len(drivers)
    by_ends = {(w.src, w.dst): w for w in lay.wires}
    for dst, conn in drivers.items():
        wire = by_ends[(conn.src, dst)]
        src_box, dst_box = lay.boxes[conn.src[0]], lay.boxes[dst[0]]
        assert wire.points[0] == pytest.approx(src_box.outputs[conn.src[1]])
        assert wire.points[-1] == pytest.approx(dst_box.inputs[dst[1]])
        # the last segment enters the input port horizontally from the left
        (xa, ya), (xb, yb) = wire.points[-2], wire.points[-1]
        assert abs(ya - yb) < 0.5 and xa < xb
    for wire in lay.wires:
        for (x1, y1), (x2, y2) in _segments(wire):
            assert abs(x1 - x2) < EPS or abs(y1 - y2) < 0.5, f"slanted segment in {wire}"
        for seg in _segments(wire):
            for box in lay.boxes.values():
                assert not _segment_enters(seg, box), f"wire {wire.src}->{wire.dst} crosses box {box.name}"
    # wires of different signals never run along one stretch of line
    for wa, wb in itertools.combinations(lay.wires, 2):
        if wa.src == wb.src:
            continue
        for sa in _segments(wa):
            for sb in _segments(wb):
                assert _shared_stretch(sa, sb) < 1.0, f"{wa.src} and {wb.src} share a line"
    # the drawing holds everything
    xs = [x for w in lay.wires for x, _ in w.points] + [b.x + b.w for b in lay.boxes.values()]
    ys = [y for w in lay.wires for _, y in w.points] + [b.y + b.h for b in lay.boxes.values()]
    assert min(xs) >= 0 and max(xs) <= lay.width and min(ys) >= 0 and max(ys) <= lay.height


def test_motor_pid_layout_geometry():
    path = DIAGRAMS / "motor_pid.yaml"
    lay = layout(path)
    spec = yaml.safe_load(path.read_text())
    assert sorted(lay.boxes) == sorted(spec["blocks"])          # every block exactly once
    for name, block in spec["blocks"].items():
        assert lay.boxes[name].type == block["type"]
    _check_geometry(lay, _drivers(path))
    assert lay.boxes["rec"].role == "recorder" and lay.boxes["ref"].role == "source"
    # signal flow left to right: ref, err, pid, motor, rec in increasing columns
    xs = [lay.boxes[n].x for n in ("ref", "err", "pid", "motor", "rec")]
    assert xs == sorted(xs) and len(set(xs)) == 5


def test_feedback_wire_runs_back_below_the_blocks():
    lay = layout(DIAGRAMS / "motor_pid.yaml")
    back = [w for w in lay.wires if w.feedback]
    assert [(w.src, w.dst) for w in back] == [(("motor", "angle"), ("err", "in2"))]
    lowest_box = max(b.y + b.h for b in lay.boxes.values())
    wire = back[0]
    assert max(y for _, y in wire.points) > lowest_box + 10
    # it leaves motor to the right and enters err from the left: it runs leftwards below
    xs = [x for x, _ in wire.points]
    assert max(xs) > lay.boxes["motor"].x + lay.boxes["motor"].w and min(xs) < lay.boxes["err"].x
    # motor.angle also feeds rec.angle: the branch point is drawn as a junction dot
    assert any(abs(x - wire.points[1][0]) < EPS for x, _ in lay.junctions)


def test_chain_runs_left_to_right_in_straight_wires(tmp_path):
    path = write_diagram(tmp_path, _chain())
    lay = layout(path)
    boxes = [lay.boxes[n] for n in ("src", "g", "x", "rec")]
    assert [b.column for b in boxes] == [0, 1, 2, 3]
    for left, right in zip(boxes, boxes[1:]):
        assert left.x + left.w < right.x                      # sources left of sinks
    for wire in lay.wires:                                    # aligned ports: one straight segment
        assert len(wire.points) == 2 and wire.points[0][1] == pytest.approx(wire.points[1][1])
    _check_geometry(lay, _drivers(path))


def test_nested_loops_and_side_source(tmp_path):
    path = write_diagram(tmp_path, _cascade())
    lay = layout(path)
    _check_geometry(lay, _drivers(path))
    fb = sorted((w.src, w.dst) for w in lay.wires if w.feedback)
    assert fb == [(("motor", "angle"), ("e1", "in2")), (("motor", "speed"), ("e2", "in2"))]
    # the disturbance sits in the column just before the sum it enters, not at the far left
    assert lay.boxes["dist"].column == lay.boxes["load"].column - 1
    assert lay.boxes["rec"].column == lay.boxes["rec2"].column == max(b.column for b in lay.boxes.values())
    # the inner loop (speed) runs on a lane above the outer one (angle): no crossing of the two
    lane = {w.src[1]: max(y for _, y in w.points) for w in lay.wires if w.feedback}
    assert lane["speed"] < lane["angle"]
    # angle and speed also go straight on to the recorder: each feedback branches off with a dot
    for wire in (w for w in lay.wires if w.feedback):
        x, y = wire.points[1]
        assert any(abs(x - jx) < 0.5 and abs(y - jy) < 0.5 for jx, jy in lay.junctions), wire.src


def test_sub_diagram_blocks_are_flattened_and_framed(tmp_path):
    path = _with_sub(tmp_path)
    lay = layout(path)
    assert sorted(lay.boxes) == ["c/err", "c/pid", "motor", "rec", "ref"]
    _check_geometry(lay, _drivers(path))
    [group] = lay.groups
    assert group.prefix == "c"
    for name, box in lay.boxes.items():
        inside = any(x <= box.x and box.x + box.w <= x + w and y <= box.y and box.y + box.h <= y + h
                     for x, y, w, h in group.rects)
        touches = any(box.x < x + w and box.x + box.w > x and box.y < y + h and box.y + box.h > y
                      for x, y, w, h in group.rects)
        assert inside == name.startswith("c/") and touches == inside, name


def test_barycentre_ordering_removes_a_crossing(tmp_path):
    # declared so that the naive order crosses: s1 feeds the second gain, s2 the first
    spec = {"name": "x", "time": {"stop": 0.1, "step": 0.01},
            "blocks": {"s1": {"type": "source.step"}, "s2": {"type": "source.ramp"},
                       "g1": {"type": "math.gain", "k": 1}, "g2": {"type": "math.gain", "k": 2},
                       "m": {"type": "math.sum", "signs": "++"}, "rec": {"type": "sink.recorder"}},
            "connect": ["s1.out -> g2.in", "s2.out -> g1.in", "g1.out -> m.in1", "g2.out -> m.in2",
                        "m.out -> rec.m"]}
    path = write_diagram(tmp_path, spec)
    lay = layout(path)
    _check_geometry(lay, _drivers(path))
    crossings = 0
    segs = [(w.src, s) for w in lay.wires for s in _segments(w)]
    for (na, (a1, a2)), (nb, (b1, b2)) in itertools.combinations(segs, 2):
        if na == nb:
            continue
        h, v = ((a1, a2), (b1, b2)) if abs(a1[1] - a2[1]) < EPS else ((b1, b2), (a1, a2))
        if abs(h[0][1] - h[1][1]) < EPS and abs(v[0][0] - v[1][0]) < EPS:
            x, y = v[0][0], h[0][1]
            crossings += (min(h[0][0], h[1][0]) < x < max(h[0][0], h[1][0])
                          and min(v[0][1], v[1][1]) < y < max(v[0][1], v[1][1]))
    assert crossings == 0
    assert (lay.boxes["s1"].y < lay.boxes["s2"].y) == (lay.boxes["g2"].y < lay.boxes["g1"].y)


def test_crossed_wires_never_share_a_line(tmp_path):
    # out9 and out10 reach the recorder's ports in swapped order, skipping a column: the
    # wire from out10 runs through the next column at out9's height; routed naively the
    # two signals would share the stretch of line from the demux to their tracks
    spec = {"name": "ov", "time": {"stop": 0.1, "step": 0.01},
            "blocks": {"c": {"type": "source.constant", "value": list(range(1, 11))},
                       "d": {"type": "math.demux", "n": 10}, "m": {"type": "math.mux", "n": 8},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["c.out -> d.in"] + [f"d.out{i} -> m.in{i}" for i in range(1, 9)] +
                       ["m.out -> rec.m", "d.out10 -> rec.a", "d.out9 -> rec.b"]}
    path = write_diagram(tmp_path, spec)
    _check_geometry(layout(path), _drivers(path))


@pytest.mark.parametrize("perm", [(2, 1, 3), (4, 3, 2, 1), (3, 4, 1, 2)], ids=str)
def test_swapped_rows_never_share_a_line(tmp_path, perm):
    # demux outputs wired to the mux inputs of the next column in permuted order, the
    # ports level with each other: already a swap of two rows makes each wire arrive at
    # the height where the other leaves (d.out1 -> m.in2, d.out2 -> m.in1), so with one
    # vertical track per signal every order of the two tracks lets them share a stretch
    # of line (the exo diagrams' staircases of wires through dummies did the same)
    n = len(perm)
    spec = {"name": "swap", "time": {"stop": 0.1, "step": 0.01},
            "blocks": {"c": {"type": "source.constant", "value": list(range(1, n + 1))},
                       "d": {"type": "math.demux", "n": n}, "m": {"type": "math.mux", "n": n},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["c.out -> d.in"] + [f"d.out{i + 1} -> m.in{k}" for i, k in enumerate(perm)] +
                       ["m.out -> rec.m"]}
    path = write_diagram(tmp_path, spec)
    lay = layout(path)
    _check_geometry(lay, _drivers(path))
    # the demux and mux ports stay level: the swapped wires really do cross in the channel
    d, m = lay.boxes["d"], lay.boxes["m"]
    for i in range(1, n + 1):
        assert d.outputs[f"out{i}"][1] == pytest.approx(m.inputs[f"in{i}"][1])


def test_feedback_edges_break_every_cycle():
    names = ["ref", "err", "pid", "motor", "obs", "rec"]
    edges = [("ref", "err"), ("err", "pid"), ("pid", "motor"), ("motor", "err"), ("motor", "obs"),
             ("obs", "pid"), ("motor", "rec"), ("obs", "obs")]
    back = feedback_edges(names, edges)
    # by hand: DFS from ref goes ref-err-pid-motor; motor->err and obs->pid close loops, obs->obs too
    assert back == {("motor", "err"), ("obs", "pid"), ("obs", "obs")}
    dag = nx.DiGraph([e for e in edges if e not in back])
    assert nx.is_directed_acyclic_graph(dag)


def test_layout_accepts_model_diagram_and_path():
    from simwire.compiler import compile
    path = DIAGRAMS / "motor_pid.yaml"
    diagram = load_diagram(path)
    a, b, c = layout(path), layout(diagram), layout(compile(diagram))
    for other in (b, c):
        assert {n: (bx.x, bx.y) for n, bx in other.boxes.items()} == {n: (bx.x, bx.y) for n, bx in a.boxes.items()}
    with pytest.raises(DiagramError, match="cannot draw"):
        layout(42)


def test_svg_parses_and_names_every_block(tmp_path):
    out = tmp_path / "d.svg"
    draw(DIAGRAMS / "motor_pid.yaml", file=out, title="motor_pid")
    root = ET.parse(out).getroot()
    assert root.tag.endswith("svg")
    texts = {"".join(t.itertext()).strip() for t in root.iter() if t.tag.endswith("text")}
    spec = yaml.safe_load((DIAGRAMS / "motor_pid.yaml").read_text())
    for name, block in spec["blocks"].items():
        assert name in texts and block["type"] in texts
    for port in ("in1", "in2", "voltage", "angle", "current", "reference"):
        assert port in texts
    assert render(DIAGRAMS / "motor_pid.yaml") == render(DIAGRAMS / "motor_pid.yaml")   # reproducible


def test_png_and_pdf_and_bad_format(tmp_path):
    draw(DIAGRAMS / "motor_pid.yaml", file=tmp_path / "d.png")
    assert (tmp_path / "d.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert render(DIAGRAMS / "motor_pid.yaml", "pdf")[:5] == b"%PDF-"
    with pytest.raises(DiagramError, match="format 'gif'"):
        draw(DIAGRAMS / "motor_pid.yaml", file=tmp_path / "d.gif")


def test_undrawable_diagram_is_a_diagram_error(tmp_path):
    spec = _chain()
    spec["connect"] = ["src.out -> g.in"]                     # x.in left open
    with pytest.raises(DiagramError, match="not connected"):
        layout(write_diagram(tmp_path, spec))


@pytest.mark.parametrize("path", shipped_diagrams())
def test_every_shipped_diagram_draws_cleanly(path, shipped_fmu):
    if "time:" not in path.read_text():
        pytest.skip("not a runnable diagram (no time section): a sub-diagram or model file")
    overrides = fmu_overrides(path, shipped_fmu)     # the *_fmu diagrams need their FMUs built
    _check_geometry(layout(path, overrides), compile_graph(load_diagram(path, overrides)).drivers)
