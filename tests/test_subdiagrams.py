"""Sub-diagrams: flattening into ``outer/inner`` names, parameters, overrides, nesting.

A sub-diagram is a block ``{type: diagram, file: ..., PARAM: value}``; its file declares
``parameters`` (the values the block may set), ``inputs`` and ``outputs`` (exposed ports
mapped to inner ``block.port``).  Values are checked numerically after running.
"""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError

from conftest import write_text_diagram

REPO = Path(__file__).resolve().parents[1]

GAIN_SUB = """\
description: a gain with a recorder inside
parameters:
  k: 1
blocks:
  g:
    type: math.gain
    k: k
  rec:
    type: sink.recorder
inputs:
  u: g.in
outputs:
  y: g.out
connect:
  - g.out -> rec.x
"""

OUTER = """\
name: outer
time: {stop: 0.2, step: 0.1}
parameters:
  K: 3
blocks:
  c:
    type: source.constant
    value: 2
  sub:
    type: diagram
    file: gain.yaml
    k: K
  rec:
    type: sink.recorder
connect:
  - c.out -> sub.u
  - sub.y -> rec.y
"""


def write(folder, name, text):
    return write_text_diagram(folder, text, name)


def run(path, overrides=None):
    return compile_model(load_diagram(path, overrides)).run(quiet=True)


@pytest.fixture
def outer(tmp_path):
    write(tmp_path, "gain.yaml", GAIN_SUB)
    return write(tmp_path, "outer.yaml", OUTER)


# ----------------------------------------------------------------------------- flattening
def test_flattened_names_and_wires(outer):
    diagram = load_diagram(outer)
    assert sorted(diagram.blocks) == ["c", "rec", "sub/g", "sub/rec"]
    assert diagram.blocks["sub/g"].type == "math.gain"
    wires = sorted(w.text() for w in diagram.wires)
    assert wires == ["c.out -> sub/g.in", "sub/g.out -> rec.y", "sub/g.out -> sub/rec.x"]
    # the sub-diagram file is part of what identifies the input
    assert str(outer.parent / "gain.yaml") in diagram.sources


def test_flattened_diagram_compiles_and_runs(outer):
    model = compile_model(load_diagram(outer))
    assert set(model.graph.blocks) == {"c", "rec", "sub/g", "sub/rec"}
    result = model.run(quiet=True)
    assert list(result["rec.y"]) == [6.0, 6.0, 6.0]          # 2 * K, K = 3


def test_recorder_inside_a_sub_diagram_records_with_its_path(outer):
    result = run(outer)
    assert "sub/rec.x" in result.names
    assert np.allclose(result["sub/rec.x"], 6.0)


def test_sub_diagram_default_parameter(tmp_path):
    write(tmp_path, "gain.yaml", GAIN_SUB)
    path = write(tmp_path, "outer.yaml", OUTER.replace("    k: K\n", ""))
    assert np.allclose(run(path)["rec.y"], 2.0)               # the sub-diagram's k: 1


def test_block_parameter_uses_the_outer_names(tmp_path):
    # 'k: 2*k' is evaluated with the including diagram's names, where k is 5
    write(tmp_path, "gain.yaml", GAIN_SUB)
    path = write(tmp_path, "outer.yaml",
                 OUTER.replace("  K: 3", "  K: 3\n  k: 5").replace("k: K", "k: 2*k"))
    assert np.allclose(run(path)["rec.y"], 20.0)


def test_sub_diagram_parameters_feed_its_own_parameters(tmp_path):
    write(tmp_path, "gain.yaml", GAIN_SUB.replace("  k: 1", "  k: 1\n  k2: 2*k")
          .replace("    k: k", "    k: k2"))
    path = write(tmp_path, "outer.yaml", OUTER)
    assert np.allclose(run(path)["rec.y"], 12.0)              # 2 * (2 * 3)


def test_two_instances_are_independent(tmp_path):
    write(tmp_path, "gain.yaml", GAIN_SUB)
    path = write(tmp_path, "outer.yaml", """\
        time: {stop: 0.1, step: 0.1}
        blocks:
          c: {type: source.constant, value: 1}
          a: {type: diagram, file: gain.yaml, k: 2}
          b: {type: diagram, file: gain.yaml, k: 5}
          rec: {type: sink.recorder}
        connect:
          - c.out -> [a.u, b.u]
          - a.y -> rec.a
          - b.y -> rec.b
        """)
    result = run(path)
    assert np.allclose(result["rec.a"], 2.0) and np.allclose(result["rec.b"], 5.0)
    assert np.allclose(result["a/rec.x"], 2.0) and np.allclose(result["b/rec.x"], 5.0)


def test_exposed_input_may_fan_out(tmp_path):
    write(tmp_path, "two.yaml", """\
        blocks:
          g: {type: math.gain, k: 2}
          h: {type: math.gain, k: 3}
          s: {type: math.sum}
        inputs:
          u: [g.in, h.in]
        outputs:
          y: s.out
        connect:
          - g.out -> s.in1
          - h.out -> s.in2
        """)
    path = write(tmp_path, "outer.yaml", """\
        time: {stop: 0.1, step: 0.1}
        blocks:
          c: {type: source.constant, value: 1}
          two: {type: diagram, file: two.yaml}
          rec: {type: sink.recorder}
        connect:
          - c.out -> two.u
          - two.y -> [rec.y, rec.z]
        """)
    result = run(path)
    assert np.allclose(result["rec.y"], 5.0) and np.allclose(result["rec.z"], 5.0)


def test_sub_diagram_in_another_folder_resolves_its_own_files(tmp_path):
    write(tmp_path, "lib/gain.yaml", GAIN_SUB)
    write(tmp_path, "lib/wrap.yaml", """\
        blocks:
          inner: {type: diagram, file: gain.yaml, k: 4}
        inputs: {u: inner.u}
        outputs: {y: inner.y}
        """)
    path = write(tmp_path, "outer.yaml", OUTER.replace("file: gain.yaml", "file: lib/wrap.yaml")
                 .replace("    k: K\n", ""))
    assert np.allclose(run(path)["rec.y"], 8.0)


# ----------------------------------------------------------------------------- nesting
@pytest.fixture
def nested(tmp_path):
    write(tmp_path, "gain.yaml", GAIN_SUB)
    write(tmp_path, "mid.yaml", """\
        parameters:
          m: 10
        blocks:
          inner:
            type: diagram
            file: gain.yaml
            k: 4
          g2:
            type: math.gain
            k: m
        inputs:
          u: inner.u
        outputs:
          y: g2.out
        connect:
          - inner.y -> g2.in
        """)
    return write(tmp_path, "outer.yaml", OUTER.replace("file: gain.yaml", "file: mid.yaml")
                 .replace("    k: K\n", ""))


def test_nested_two_levels_flattens(nested):
    diagram = load_diagram(nested)
    assert sorted(diagram.blocks) == ["c", "rec", "sub/g2", "sub/inner/g", "sub/inner/rec"]
    assert sorted(w.text() for w in diagram.wires) == [
        "c.out -> sub/inner/g.in", "sub/g2.out -> rec.y",
        "sub/inner/g.out -> sub/g2.in", "sub/inner/g.out -> sub/inner/rec.x"]


def test_nested_two_levels_runs(nested):
    result = run(nested)
    assert np.allclose(result["rec.y"], 80.0)                 # 2 * 4 * 10
    assert np.allclose(result["sub/inner/rec.x"], 8.0)


def test_override_reaches_an_inner_block(nested):
    result = run(nested, {"sub/inner/g.k": "0.5"})
    assert np.allclose(result["sub/inner/rec.x"], 1.0)
    assert np.allclose(result["rec.y"], 10.0)


def test_override_of_a_sub_diagram_parameter(nested):
    assert np.allclose(run(nested, {"sub/m": 100})["rec.y"], 800.0)
    assert np.allclose(run(nested, {"sub/inner/k": 1})["rec.y"], 20.0)


def test_override_of_the_sub_diagram_block_parameter(outer):
    # sub.k is the value the block gives the sub-diagram; evaluated in the outer names
    assert np.allclose(run(outer, {"sub.k": "K + 1"})["rec.y"], 8.0)


def test_override_of_an_inner_block_of_one_level(outer):
    result = run(outer, {"sub/g.k": 7})
    assert np.allclose(result["rec.y"], 14.0)


def test_override_of_an_unknown_inner_block(outer):
    with pytest.raises(DiagramError) as info:
        load_diagram(outer, {"sub/gg.k": 7})
    assert "--set sub/gg.k: no block 'gg'" in str(info.value)
    assert "did you mean g" in str(info.value)


def test_override_of_an_unknown_sub_diagram(outer):
    with pytest.raises(DiagramError) as info:
        load_diagram(outer, {"sbu/g.k": 7})
    assert "--set sbu/...: no sub-diagram block 'sbu'; did you mean sub?" in str(info.value)


def test_exposed_port_of_a_nested_sub_diagram_is_checked_in_its_file(nested):
    mid = nested.parent / "mid.yaml"
    mid.write_text(mid.read_text().replace("u: inner.u", "u: inner.v"))
    with pytest.raises(DiagramError) as info:
        load_diagram(nested)
    (problem,) = info.value.problems
    assert problem.where.file == str(mid)
    assert "sub-diagram 'sub/inner' has no input 'v' (exposed inputs: u)" in problem.message


# ----------------------------------------------------------------------------- CLI
def test_cli_set_reaches_the_inner_block(outer, tmp_path):
    exe = REPO / ".venv" / "bin" / "simwire"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "simwire.cli"]
    out = tmp_path / "out"
    proc = subprocess.run(cmd + ["run", str(outer), "-o", str(out), "-q", "--set", "sub/g.k=10"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 3
    assert float(rows[-1]["rec.y"]) == 20.0
    assert float(rows[-1]["sub/rec.x"]) == 20.0
