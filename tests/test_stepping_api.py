"""The public stepping API (start, advance, advance_to, outputs, signal, copy) and the rule
that modules reach each other only through public names."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram
from simwire.errors import DiagramError, SimwireError

from conftest import HeldUnit, compile_spec

ROOT = Path(__file__).resolve().parents[1]


def _motor_pid(fuse):
    diagram = load_diagram(find_diagram("motor_pid"), {"time.stop": 0.1})
    return compile(diagram, fuse=fuse, engine="python")


def _sampled(tmp_path):
    """A discrete PID (batch of 3 gains) around a continuous plant, with a zoh and a
    unit delay on other rates."""
    spec = {
        "name": "sampled",
        "time": {"stop": 1.0, "step": 0.001},
        "blocks": {
            "r": {"type": "source.step"},
            "pid": {"type": "control.pid_discrete", "kp": 2.0, "ki": 1.5, "kd": 0.1, "sample_time": 0.05},
            "zoh": {"type": "linear.zoh", "sample_time": 0.025},
            "delay": {"type": "linear.unit_delay", "sample_time": 0.003, "initial": 0.5},
            "plant": {"type": "linear.tf", "num": [1], "den": [1, 1.2, 0]},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["r.out -> pid.reference", "plant.out -> [pid.measurement, zoh.in, delay.in]",
                    "pid.out -> [plant.in, rec.u]", "zoh.out -> rec.y", "delay.out -> rec.d"],
    }
    return compile_spec(tmp_path, spec, batch=Batch(size=3, values={"pid.kp": [1.0, 2.0, 3.5]}),
                        fuse=False, engine="python")


def _models(tmp_path):
    return {"motor_pid no-fuse": _motor_pid(False), "motor_pid fused": _motor_pid(True),
            "sampled batch 3": _sampled(tmp_path)}


def _trajectory(model, state, steps):
    """Every recorded signal after each of ``steps`` single steps, stacked like a result."""
    rows = [model.outputs(state)]
    for _ in range(steps):
        rows.append(model.outputs(model.advance(state, 1)))
    return {name: np.stack([row[name] for row in rows]) for name in rows[0]}


@pytest.mark.parametrize("which", ["motor_pid no-fuse", "motor_pid fused", "sampled batch 3"])
def test_pieces_equal_whole_equal_run(tmp_path, which):
    model = _models(tmp_path)[which]
    n = model.n_steps
    assert n == 1000
    result = model.run()
    whole = model.advance(model.start(), n)
    pieces = model.start()
    for _ in range(10):
        model.advance(pieces, n // 10)
    assert (pieces.k, whole.k) == (n, n)
    assert pieces.t == whole.t == result.time[-1]
    np.testing.assert_array_equal(pieces.X, whole.X)
    for a, b in zip(pieces.XD, whole.XD):
        np.testing.assert_array_equal(a, b)
    for name, value in model.outputs(whole).items():
        np.testing.assert_array_equal(value, result.signal(name)[-1])
        np.testing.assert_array_equal(pieces.signal(name), value)
    # step by step, every recorded instant is run()'s, bit for bit
    for name, data in _trajectory(model, model.start(), n).items():
        np.testing.assert_array_equal(data, result.signal(name))


def test_batch_members_differ_and_signal_names(tmp_path):
    model = _sampled(tmp_path)
    state = model.advance(model.start(), 200)
    u = state.signal("rec.u")
    assert u.shape == (3, 1)
    assert len(set(u[:, 0])) == 3  # three gains, three controller outputs
    np.testing.assert_array_equal(state.signal("pid.out"), u)  # an output port, by its block
    np.testing.assert_array_equal(state.signal("plant.in"), u)  # an input port: what arrives
    with pytest.raises(KeyError, match="did you mean rec.u"):
        state.signal("rec.uu")


def test_start_is_the_initial_point(tmp_path):
    model = _sampled(tmp_path)
    state = model.start()
    assert (state.k, state.t) == (0, 0.0)
    np.testing.assert_array_equal(state.signal("rec.d"), np.full((3, 1), 0.5))  # the delay's initial
    np.testing.assert_array_equal(state.signal("rec.y"), np.zeros((3, 1)))  # plant starts at rest


@pytest.mark.parametrize("which", ["motor_pid no-fuse", "sampled batch 3"])
def test_copy_restores_the_trajectory(tmp_path, which):
    model = _models(tmp_path)[which]
    state = model.advance(model.start(), 300)
    snapshot = state.copy()
    X_then = np.array(state.X)
    ahead = _trajectory(model, state, 400)
    assert snapshot.k == 300
    np.testing.assert_array_equal(snapshot.X, X_then)  # advancing the original left it alone
    again = _trajectory(model, snapshot, 400)
    for name in ahead:
        np.testing.assert_array_equal(again[name], ahead[name])
    assert state.k == 700 and snapshot.k == 700


def test_advancing_a_copy_leaves_the_original(tmp_path):
    model = _sampled(tmp_path)
    state = model.advance(model.start(), 50)
    before = {name: np.array(value) for name, value in model.outputs(state).items()}
    XD_before = [np.array(x) for x in state.XD]
    model.advance(state.copy(), 120)
    assert state.k == 50
    for name, value in model.outputs(state).items():
        np.testing.assert_array_equal(value, before[name])
    for a, b in zip(state.XD, XD_before):
        np.testing.assert_array_equal(a, b)


def test_advance_to(tmp_path):
    model = _motor_pid(False)
    state = model.advance_to(model.start(), 0.0123)
    assert state.k == 123
    np.testing.assert_array_equal(state.X, model.advance(model.start(), 123).X)
    model.advance_to(state, 0.0123)  # where it is already: no step
    assert state.k == 123
    with pytest.raises(DiagramError, match="not on the time grid"):
        model.advance_to(state, 0.01235)
    with pytest.raises(DiagramError, match="before the state"):
        model.advance_to(state, 0.01)
    with pytest.raises(DiagramError, match="whole number"):
        model.advance(state, 1.5)
    assert state.k == 123  # the refused calls did not move it


def test_advance_reports_a_nonfinite_state(tmp_path):
    spec = {
        "name": "blowup",
        "time": {"stop": 1.0, "step": 0.01},
        "blocks": {"x": {"type": "linear.integrator", "x0": 1},
                   "sq": {"type": "math.product", "ops": "**"},
                   "rec": {"type": "sink.recorder"}},
        "connect": ["x.out -> [sq.in1, sq.in2, rec.x]", "sq.out -> x.in"],  # x' = x^2 blows up at t = 1
    }
    model = compile_spec(tmp_path, spec, overrides={"time.stop": 3.0}, engine="python")
    state = model.start()
    with pytest.raises(SimwireError, match="block 'x'.*non-finite"):
        model.advance(state, 300)
    assert 90 <= state.k < 300 and np.isfinite(state.X).all()  # the last finite step is kept
    kept = model.advance(model.start(), 300, nonfinite="keep")
    assert not np.isfinite(kept.X).all()


class _Unit(HeldUnit):
    """Test co-simulation unit: a counter of its own steps, held in the unit."""

    type_name = "test.stepping_unit"
    calls: list = []

    def update(self, t, x, u, p):
        self.y = self.y + np.asarray(u[0])


def test_cosim_units_started_stepped_and_not_copied(tmp_path):
    spec = {
        "name": "cosim",
        "time": {"stop": 0.2, "step": 0.01},
        "blocks": {"u": {"type": "source.constant", "value": 1.0},
                   "a": {"type": "test.stepping_unit", "step_multiple": 2},
                   "rec": {"type": "sink.recorder"}},
        "connect": ["u.out -> a.in", "a.out -> rec.y"],
    }
    model = compile_spec(tmp_path, spec)
    expected = model.run()["rec.y"]
    _Unit.calls = []
    state = model.advance(model.start(), model.n_steps)
    assert _Unit.calls == [("start", 0.0, 0.02)]
    assert state.signal("rec.y")[0, 0] == expected[-1] == 10.0  # 20 steps, a step every 2
    with pytest.raises(SimwireError, match="co-simulation units \\(a\\) cannot be copied"):
        state.copy()
    model.stop_units()
    assert _Unit.calls[-1] == ("stop",)


# ----------------------------------------------------------------------------- private access
# attributes with a leading underscore that belong to the standard library or numpy/ctypes
ALLOWED = {"_exit", "_getframe", "_Pointer", "_fields_", "_as_parameter_", "_fields", "_replace",
           "_asdict", "_make", "_field_defaults"}


def _defined_names(tree):
    """Names a module defines itself: functions, classes, and attributes it assigns."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)  # class-level attributes and aliases
    slots = [n for n in ast.walk(tree) if isinstance(n, ast.Assign)
             and any(isinstance(t, ast.Name) and t.id == "__slots__" for t in n.targets)]
    for node in slots:
        names.update(c.value for c in ast.walk(node.value) if isinstance(c, ast.Constant)
                     and isinstance(c.value, str))
    return names


def private_accesses(source):
    """``(line, text)`` of every ``x._name`` where ``x`` is not ``self``, ``cls`` or
    ``super()``, ``_name`` is not a dunder, not allowed, and not defined in this module."""
    tree = ast.parse(source)
    own = _defined_names(tree)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or not node.attr.startswith("_"):
            continue
        name, value = node.attr, node.value
        if name.startswith("__") and name.endswith("__") or name in ALLOWED or name in own:
            continue
        if isinstance(value, ast.Name) and value.id in ("self", "cls"):
            continue
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id == "super":
            continue
        found.append((node.lineno, ast.unparse(node)))
    return found


def test_the_scanner_flags_private_access_across_modules():
    source = ("class A:\n    def f(self):\n        return self._own + self.model._x\n"
              "    def g(self, o):\n        return o._helper() + o._mine + o.__class__\n"
              "    _mine = 1\n")
    assert private_accesses(source) == [(3, "self.model._x"), (5, "o._helper")]


def test_no_module_uses_another_modules_private_names():
    violations = []
    for folder in ("runner", "blocks", "fmus"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "templates" in path.parts:  # string.Template sources, not Python until filled
                continue
            violations += [f"{path.relative_to(ROOT)}:{line}: {text}"
                           for line, text in private_accesses(path.read_text())]
    assert violations == []
