"""Fuzzing the loader and compiler: a valid diagram, mutated, fails only with DiagramError.

A valid diagram (a Python dict, dumped to YAML, with a sub-diagram and a CSV table) is
mutated structurally (keys dropped or renamed, values replaced by random YAML values,
block/port/parameter names changed) and textually (garbage injected, lines duplicated
or dropped, text truncated).  Loading and compiling must then either succeed or raise a
:class:`simwire.errors.SimwireError` whose problems all have a message -- never a
KeyError, TypeError, AttributeError or any other crash.
"""

import copy
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError, SimwireError

SUB = {
    "parameters": {"k": 2},
    "blocks": {
        "g": {"type": "math.gain", "k": "k"},
        "srec": {"type": "sink.recorder"},
    },
    "inputs": {"u": "g.in"},
    "outputs": {"y": "g.out"},
    "connect": ["g.out -> srec.x"],
}

VALID = {
    "name": "fuzz",
    "description": "a valid diagram to mutate",
    "time": {"stop": "0.01", "step": "1/1000", "solver": "rk4"},
    "parameters": {"Kp": 2, "T": "2/1000", "v": [1, 2]},
    "blocks": {
        "ref": {"type": "source.step", "time": 0, "initial": 0, "final": 1},
        "tab": {"type": "source.table", "file": "data.csv", "columns": ["a"]},
        "vec": {"type": "source.constant", "value": "v"},
        "err": {"type": "math.sum", "signs": "+-"},
        "pid": {"type": "control.pid", "kp": "Kp", "ki": 1, "kd": 0.1, "N": 100},
        "motor": {"type": "motor.dc"},
        "tf": {"type": "linear.tf", "num": [1], "den": [1, 1]},
        "dly": {"type": "linear.unit_delay", "sample_time": "T"},
        "vg": {"type": "math.gain", "k": [[1, 0], [0, 1]]},
        "sub": {"type": "diagram", "file": "sub.yaml", "k": 3},
        "rec": {"type": "sink.recorder"},
    },
    "connect": [
        "ref.out -> [err.in1, rec.ref]",
        "err.out -> pid.in",
        "pid.out -> motor.voltage",
        "tab.a -> motor.load",
        "motor.angle -> [err.in2, tf.in]",
        "tf.out -> dly.in",
        "dly.out -> sub.u",
        "sub.y -> rec.y",
        "vec.out -> vg.in",
        "vg.out -> rec.v",
        {"from": "motor.speed", "to": ["rec.speed"]},
    ],
}

CSV = "time,a\n0,0\n0.005,0.5\n0.01,1\n"

# ----------------------------------------------------------------------------- strategies
_WORDS = ["in", "out", "in1", "in2", "k", "type", "file", "math.gain", "diagram", "sub.yaml",
          "data.csv", "a.out -> b.in", "ref.out -> rec.z", "sub.u", "1/0", "x.y", "-1", "1e400",
          "[1, 2", "inf", "nan", "sample_time", "sub/g.k", "..", "", " ", "0", "time", "stop",
          "step", "blocks", "connect", "__class__", "sub/../..", "\x00", "é", "k: [1,2]"]
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True),
    st.sampled_from(_WORDS), st.text(max_size=12))
values = st.recursive(
    scalars,
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.one_of(st.sampled_from(_WORDS), st.text(max_size=6), st.integers()),
                      children, max_size=4),
    max_leaves=12)


def _paths(obj, prefix=()):
    """Every path (tuple of keys / indices) into a nested dict/list, the root excluded."""
    out = []
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, list):
        items = enumerate(obj)
    else:
        return out
    for key, child in items:
        out.append(prefix + (key,))
        out += _paths(child, prefix + (key,))
    return out


def _parent(doc, path):
    for key in path[:-1]:
        doc = doc[key]
    return doc


def _drop(doc, path):
    parent = _parent(doc, path)
    del parent[path[-1]]


def _replace(doc, path, value):
    _parent(doc, path)[path[-1]] = value


def _rename(doc, path, new):
    parent = _parent(doc, path)
    if isinstance(parent, dict):
        value = parent.pop(path[-1])
        parent[new] = value
    else:  # a list item: rename inside the connection text
        item = parent[path[-1]]
        if isinstance(item, str) and "." in item:
            parent[path[-1]] = item.replace(".", "." + new, 1)


@st.composite
def mutated(draw):
    """(main YAML text, sub-diagram YAML text) after a few random mutations."""
    docs = {"main": copy.deepcopy(VALID), "sub": copy.deepcopy(SUB)}
    for _ in range(draw(st.integers(1, 4))):
        which = draw(st.sampled_from(["main", "main", "main", "sub"]))
        doc = docs[which]
        paths = _paths(doc)
        if not paths:
            continue
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["drop", "replace", "rename", "rename_word"]))
        try:
            if op == "drop":
                _drop(doc, path)
            elif op == "replace":
                _replace(doc, path, draw(values))
            elif op == "rename":
                _rename(doc, path, draw(st.one_of(st.sampled_from(_WORDS), st.text(max_size=8))))
            else:
                _rename(doc, path, draw(st.sampled_from(_WORDS)))
        except (KeyError, IndexError, TypeError):
            pass
    texts = {}
    for which, doc in docs.items():
        text = yaml.safe_dump(doc, sort_keys=False, allow_unicode=True)
        for _ in range(draw(st.integers(0, 2))):
            op = draw(st.sampled_from(["garbage", "dup_line", "drop_line", "truncate", "none"]))
            lines = text.splitlines(keepends=True)
            if op == "garbage":
                pos = draw(st.integers(0, len(text)))
                junk = draw(st.one_of(st.text(max_size=10),
                                      st.sampled_from([":", "- ", "{", "]", "&a ", "*a", "!!int ",
                                                       "!!python/object ", "<<: ", "\t", "'",
                                                       "? ", "---\n", "%YAML 1.1\n", "|\n"])))
                text = text[:pos] + junk + text[pos:]
            elif op == "dup_line" and lines:
                i = draw(st.integers(0, len(lines) - 1))
                lines.insert(i, lines[i])
                text = "".join(lines)
            elif op == "drop_line" and lines:
                del lines[draw(st.integers(0, len(lines) - 1))]
                text = "".join(lines)
            elif op == "truncate":
                text = text[:draw(st.integers(0, len(text)))]
        texts[which] = text
    return texts


# ----------------------------------------------------------------------------- tests
def _write(folder: Path, texts: dict) -> Path:
    (folder / "data.csv").write_text(CSV)
    (folder / "sub.yaml").write_text(texts["sub"], encoding="utf-8")
    main = folder / "main.yaml"
    main.write_text(texts["main"], encoding="utf-8")
    return main


def _check(path):
    try:
        compile_model(load_diagram(path))
    except SimwireError as exc:
        assert isinstance(exc, DiagramError), f"bad input must give DiagramError, got {exc!r}"
        assert exc.problems, "a DiagramError without problems"
        for problem in exc.problems:
            assert str(problem).strip()
            assert "Traceback" not in str(problem)
            # the compiler turns a crashing block type into an "internal error" problem
            # (so that the CLI still exits 2 without a traceback); it is still a bug
            assert "internal error" not in problem.message, str(problem)
        return exc
    return None


def test_the_unmutated_diagram_compiles(tmp_path):
    texts = {"main": yaml.safe_dump(VALID, sort_keys=False),
             "sub": yaml.safe_dump(SUB, sort_keys=False)}
    assert _check(_write(tmp_path, texts)) is None


def test_a_simple_mutation_is_reported(tmp_path):
    doc = copy.deepcopy(VALID)
    doc["blocks"]["tf"]["den"] = "1/0"
    texts = {"main": yaml.safe_dump(doc, sort_keys=False), "sub": yaml.safe_dump(SUB)}
    exc = _check(_write(tmp_path, texts))
    assert exc is not None and "division by zero" in str(exc)


# derandomized: the same examples every run, so that CI does not fail at random; run
# with a different seed (or more examples) to hunt for new crashes
@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_diagrams_fail_only_with_diagram_errors(texts):
    with tempfile.TemporaryDirectory() as folder:
        _check(_write(Path(folder), texts))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.dictionaries(st.sampled_from(["time.stop", "time.step", "time.start", "time.solver",
                                        "pid.kp", "pid.nope", "sub/g.k", "sub/k", "sub.k", "Kp",
                                        "parameters.Kp", "parameters.zz", "nob.k", "sub/zz",
                                        "zz/g.k", "T", "dly.sample_time", "tab.file"]),
                       values, max_size=3))
def test_random_overrides_fail_only_with_diagram_errors(overrides):
    with tempfile.TemporaryDirectory() as folder:
        texts = {"main": yaml.safe_dump(VALID, sort_keys=False), "sub": yaml.safe_dump(SUB)}
        path = _write(Path(folder), texts)
        try:
            compile_model(load_diagram(path, overrides))
        except DiagramError as exc:
            assert exc.problems


@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(VALID["blocks"])), st.sampled_from(["k", "num", "den", "value", "kp",
                                                                 "sample_time", "columns", "signs",
                                                                 "initial", "file", "Jm", "time", "scale"]),
       values)
def test_random_parameter_values_fail_only_with_diagram_errors(block, param, value):
    """Block parameters replaced by random YAML values: checked by the block classes."""
    doc = copy.deepcopy(VALID)
    doc["blocks"][block][param] = value
    texts = {"main": yaml.safe_dump(doc, sort_keys=False, allow_unicode=True),
             "sub": yaml.safe_dump(SUB, sort_keys=False)}
    with tempfile.TemporaryDirectory() as folder:
        _check(_write(Path(folder), texts))


@pytest.mark.parametrize("block, param, value", [
    ("tf", "num", []),
    ("tab", "scale", []),
    ("tab", "scale", [1, 2]),
])
def test_former_block_crashes_are_diagram_errors(tmp_path, block, param, value):
    doc = copy.deepcopy(VALID)
    doc["blocks"][block][param] = value
    texts = {"main": yaml.safe_dump(doc, sort_keys=False), "sub": yaml.safe_dump(SUB)}
    exc = _check(_write(tmp_path, texts))
    assert exc is not None       # and _check found no "internal error"
