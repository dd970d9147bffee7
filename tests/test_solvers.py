"""The Runge-Kutta schemes are defined once (runner/solvers.py) and every stepper derives
from that table: the Python master, the collapsed linear step and the generated C.

Expected values: a scheme written out by hand in the test (explicit midpoint), the exact
solution of a linear ODE for the orders of convergence, and python-control-free closed
forms of the collapsed matrices.
"""

from __future__ import annotations

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.compiler import compile
from simwire.solvers import SCHEMES, Scheme, linear_step

from conftest import write_diagram
from simwire.diagram import load_diagram

# x' = -a x + u, u = sin(w t): one linear block, driven by time only (so it collapses)
A_, W_ = 2.0, 3.0


def lag_diagram(tmp_path, step, stop=1.0, solver="rk4", extra=None):
    """``rec.y`` = the lag's output (times one), stepped with ``solver``."""
    spec = {"name": "lag", "time": {"stop": stop, "step": step, "solver": solver},
            "blocks": {"u": {"type": "source.sine", "amplitude": 1.0, "frequency": W_},
                       "g": {"type": "linear.tf", "num": [1.0], "den": [1.0, A_]},
                       "one": {"type": "math.gain", "k": 1.0},  # a second linear block: fusion needs two
                       "rec": {"type": "sink.recorder"}, **(extra or {})},
            "connect": ["u.out -> g.in", "g.out -> one.in", "one.out -> rec.y"]}
    return load_diagram(write_diagram(tmp_path, spec))


def exact(t):
    # y' = -a y + sin(w t), y(0) = 0
    return (A_ * np.sin(W_ * t) - W_ * np.cos(W_ * t) + W_ * np.exp(-A_ * t)) / (A_**2 + W_**2)


@pytest.mark.parametrize("solver,order", [("euler", 1), ("heun", 2), ("rk4", 4)])
def test_orders_of_convergence(tmp_path, solver, order):
    errors = []
    for h in (0.02, 0.01):
        r = compile(lag_diagram(tmp_path, h, solver=solver), engine="python", fuse=False).run()
        errors.append(np.max(np.abs(r["rec.y"].ravel() - exact(r.time))))
    assert np.log2(errors[0] / errors[1]) == pytest.approx(order, abs=0.15)


def midpoint_by_hand(h, n):
    """Explicit midpoint on y' = -a y + sin(w t): k1 = f(t, y), k2 = f(t + h/2, y + h/2 k1)."""
    f = lambda t, y: -A_ * y + np.sin(W_ * t)  # noqa: E731
    y, out = 0.0, [0.0]
    for k in range(n):
        t = k * h
        k1 = f(t, y)
        y = y + h * f(t + 0.5 * h, y + 0.5 * h * k1)
        out.append(y)
    return np.array(out)


def test_a_changed_table_changes_every_stepper(tmp_path, monkeypatch):
    """Heun's entry replaced by the explicit midpoint rule: the Python master, the collapsed
    step and the native C all step the midpoint rule from that one change."""
    monkeypatch.setitem(SCHEMES, "heun", Scheme((("half", "half"),), "h", 2))
    h, n = 0.01, 100
    d = lag_diagram(tmp_path, h, solver="heun")
    want = midpoint_by_hand(h, n)
    stages = compile(d, engine="python", fuse=False).run()["rec.y"].ravel()
    collapsed = compile(d, engine="python").run()
    assert collapsed.meta["step_form"] == "collapsed linear"
    np.testing.assert_allclose(stages, want, rtol=0, atol=1e-15)
    np.testing.assert_allclose(collapsed["rec.y"].ravel(), want, rtol=0, atol=1e-13)
    if find_compiler() is not None:
        native = compile(d, engine="native", fuse=False).run()["rec.y"].ravel()
        np.testing.assert_array_equal(native, stages)
    # and the real Heun differs from it by far more than rounding
    monkeypatch.undo()
    heun = compile(lag_diagram(tmp_path, h, solver="heun"), engine="python", fuse=False).run()["rec.y"].ravel()
    assert np.max(np.abs(heun - want)) > 1e-7


@pytest.mark.parametrize("solver", ["euler", "heun", "rk4"])
def test_collapsed_matrices_are_the_closed_forms(solver):
    rng = np.random.default_rng(4)
    A, B, h = rng.normal(size=(3, 3)), rng.normal(size=(3, 2)), 0.05
    M, I = h * A, np.eye(3)
    closed = {"euler": (I + M, {0.0: h * B}),
              "heun": (I + M + M @ M / 2, {0.0: h / 2 * (I + M) @ B, 1.0: h / 2 * B}),
              "rk4": (I + M + M @ M / 2 + M @ M @ M / 6 + M @ M @ M @ M / 24,
                      {0.0: h / 6 * (I + M + M @ M / 2 + M @ M @ M / 4) @ B,
                       0.5: h / 6 * (4 * I + 2 * M + M @ M / 2) @ B, 1.0: h / 6 * B})}[solver]
    phi, terms = linear_step(SCHEMES[solver], A, [B], h)
    np.testing.assert_allclose(phi, closed[0], rtol=0, atol=1e-14)
    assert {c for c, _g in terms} == set(closed[1])
    for c, (G,) in terms:
        np.testing.assert_allclose(G, closed[1][c], rtol=0, atol=1e-14)
