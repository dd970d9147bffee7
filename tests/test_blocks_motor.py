"""motor.dc against the exoskeleton thesis' transfer function (3.85) and its steady states.

References: python-control's transfer function Km/(s((Jm s + Bm)(La s + Ra) + Km Kb))
evaluated at a few frequencies (realization independent), steady-state speeds worked out
by hand from eqs. (3.81)-(3.82), and an RK4 loop written here over the block.
"""

import control
import numpy as np
import pytest

from simwire.errors import DiagramError
from simwire.testing import make_block

TABLE_3_4 = {"Jm": 0.1, "Bm": 1e-4, "Km": 0.633, "Kb": 0.633, "Ra": 0.3, "La": 12e-3}


def freq_response(A, B, C, D, s):
    n = A.shape[0]
    return C @ np.linalg.solve(s * np.eye(n) - A, B) + D


def eq_3_85(Jm, Bm, Km, Kb, Ra, La, n=1.0):
    """theta/V of eq. (3.85), divided by the gear ratio for the load-side angle."""
    s = control.tf("s")
    return Km / (s * ((Jm * s + Bm) * (La * s + Ra) + Km * Kb)) / n


def rk4(blk, volt, load, t_end, h, x=None):
    x = np.atleast_2d(blk.initial_state(blk.p, 1)) if x is None else x
    u = [np.atleast_2d(volt), np.atleast_2d(load)]
    f = lambda xx: blk.derivatives(0.0, xx, u, blk.p)  # noqa: E731
    for _ in range(int(round(t_end / h))):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x, [y[0] for y in blk.outputs(t_end, x, u, blk.p)]


def test_defaults_are_table_3_4():
    blk = make_block("motor.dc", {})
    for name, value in dict(TABLE_3_4, n=1.0, theta0=0.0).items():
        assert getattr(blk.p, name) == value
    assert blk.feeds() == {o: set() for o in ("angle", "speed", "current", "torque")}
    assert blk.state_widths == {"current": 1, "speed": 1, "angle": 1}


@pytest.mark.parametrize("n", [1.0, 3.0])
def test_angle_over_voltage_is_eq_3_85(n):
    blk = make_block("motor.dc", {"n": n})
    A, B, C, D = blk.linear_model(blk.p)
    ref = eq_3_85(**TABLE_3_4, n=n)
    for w in (0.1, 2.0, 30.0, 500.0):
        s = 1j * w
        assert freq_response(A, B, C, D, s)[0, 0] == pytest.approx(ref(s), rel=1e-10)


def test_load_torque_path():
    # speed/T_load = -(La s + Ra) / (n^2 ((Jm s + Bm)(La s + Ra) + Km Kb))  (load side)
    n = 2.0
    blk = make_block("motor.dc", {"n": n})
    A, B, C, D = blk.linear_model(blk.p)
    p = TABLE_3_4
    for w in (0.5, 10.0):
        s = 1j * w
        expect = -(p["La"] * s + p["Ra"]) / (n * n * ((p["Jm"] * s + p["Bm"]) * (p["La"] * s + p["Ra"])
                                                     + p["Km"] * p["Kb"]))
        assert freq_response(A, B, C, D, s)[1, 1] == pytest.approx(expect, rel=1e-10)


def test_steady_state_speed_for_constant_voltage():
    blk = make_block("motor.dc", {})
    x, (angle, speed, current, torque) = rk4(blk, 12.0, 0.0, 2.0, 1e-3)
    p = TABLE_3_4
    w_ss = p["Km"] * 12.0 / (p["Bm"] * p["Ra"] + p["Km"] * p["Kb"])
    assert speed[0] == pytest.approx(w_ss, rel=1e-6)
    assert current[0] == pytest.approx(p["Bm"] * w_ss / p["Km"], rel=1e-4)
    assert torque[0] == pytest.approx(p["Km"] * current[0])


def test_steady_state_with_load_and_gear():
    n, V, T = 5.0, 10.0, 2.0
    blk = make_block("motor.dc", {"n": n})
    _, (angle, speed, current, torque) = rk4(blk, V, T, 2.0, 1e-3)
    p = TABLE_3_4
    # Km (V - Kb w)/Ra = Bm w + T/n  ->  motor speed w; load side w/n
    w_m = (p["Km"] * V / p["Ra"] - T / n) / (p["Bm"] + p["Km"] * p["Kb"] / p["Ra"])
    assert speed[0] == pytest.approx(w_m / n, rel=1e-6)


def test_outputs_are_load_side_and_theta0_is_load_side():
    blk = make_block("motor.dc", {"n": 4.0, "theta0": 0.5})
    x0 = blk.initial_state(blk.p, 1)
    assert x0.tolist() == [[0.0, 0.0, 2.0]]         # motor-side angle n*theta0
    x = np.array([[1.5, 8.0, 2.0]])
    angle, speed, current, torque = blk.outputs(0, x, [np.zeros((1, 1))] * 2, blk.p)
    assert (angle[0, 0], speed[0, 0], current[0, 0], torque[0, 0]) == (0.5, 2.0, 1.5, 0.633 * 1.5)


def test_derivatives_agree_with_linear_model():
    blk = make_block("motor.dc", {"n": 2.0, "Bm": 0.01})
    A, B, _, _ = blk.linear_model(blk.p)
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=(4, 3)), rng.normal(size=(4, 2))
    dx = blk.derivatives(0, x, [u[:, :1], u[:, 1:]], blk.p)
    assert dx == pytest.approx(x @ A.T + u @ B.T)


def test_batched_inertia_equals_three_unbatched_runs():
    inertias = [0.05, 0.1, 0.4]
    blk = make_block("motor.dc", {})
    blk.p.Jm = np.array(inertias).reshape(3, 1)
    blk.p.batched.add("Jm")
    blk.prepare(blk.p, 3)
    assert blk.linear_model(blk.p)[0].shape == (3, 3, 3)
    xb, yb = rk4(blk, 12.0, 0.5, 0.2, 1e-3, x=np.zeros((3, 3)))
    for k, jm in enumerate(inertias):
        xs, _ = rk4(make_block("motor.dc", {"Jm": jm}), 12.0, 0.5, 0.2, 1e-3)
        assert xb[k] == pytest.approx(xs[0], rel=1e-12)


def test_unknown_parameter_is_named():
    with pytest.raises(DiagramError, match="unknown parameter 'J' for motor.dc"):
        make_block("motor.dc", {"J": 0.1})


def test_nonpositive_inertia_is_rejected():
    with pytest.raises(DiagramError, match="Jm must be positive"):
        make_block("motor.dc", {"Jm": 0})


def test_ports_and_units():
    blk = make_block("motor.dc", {})
    assert blk.input_names() == ["voltage", "load"] and blk.port("load", "in").optional
    assert blk.output_names() == ["angle", "speed", "current", "torque"]
    assert [blk.port(n, "out").unit for n in blk.output_names()] == ["rad", "rad/s", "A", "N*m"]
