"""The workbench's analysis back end (simwire.workbench.analysis), against independent values:
python-control directly, simwire's analysis and CLI functions, and the knee PD numbers
(the paper's Ko = 314.6, Kt = 8.27; ``simwire rlocus ... --gain 892.6`` prints
0.102024, 0.691788 +- 0.362436j)."""

from __future__ import annotations

import argparse
import json
import math
import shutil

import control as ct
import numpy as np
import pytest

from simwire.errors import DiagramError
from simwire.workbench import analysis as wa

T = 1 / 69.9
KNEE = dict(plant="3.492/s^2", controller="(z-0.6475)/z", dt="1/69.9", hold="foh")
CLI_POLES_892_6 = [0.102024, 0.691788 - 0.362436j, 0.691788 + 0.362436j]   # simwire rlocus --gain 892.6


def as_complex(pairs):
    return np.array([complex(re, im) for re, im in pairs])


def ordered(values):
    return np.array(sorted(np.asarray(values, complex), key=lambda r: (round(r.real, 6), r.imag)))


def strict_json(doc):
    return json.loads(json.dumps(doc, allow_nan=False))


def knee_loop():
    """The knee loop built with python-control alone: foh-sampled 3.492/s^2 and (z-0.6475)/z."""
    P = ct.sample_system(ct.tf([3.492], [1, 0, 0]), T, method="foh")
    return ct.tf([1, -0.6475], [1, 0], T) * P


# ----------------------------------------------------------------------------- linearize
@pytest.fixture(scope="module")
def motor():
    return wa.linearize_view("motor_pid", {}, "motor.voltage", "motor.angle")


def test_linearize_motor_pid_matches_simwire_linearize(motor):
    from simwire.analysis import linearize
    ref = linearize("motor_pid", ["motor.voltage"], ["motor.angle"])   # 5 states (the PID's too)
    assert strict_json(motor) == motor
    poles = as_complex(motor["poles"])
    assert len(poles) == 3 and motor["zeros"] == []
    eig = np.linalg.eigvals(ref.A)
    assert all(np.min(np.abs(eig - p)) < 1e-6 for p in poles)
    H = ct.tf(motor["num"], motor["den"])
    for s in (1j, 10j, 3 + 4j, -12.5 + 13j):   # the same transfer function, whatever the realization
        assert complex(H(s)) == pytest.approx(complex(ref(s)), rel=1e-6)
    assert motor["dcgain"] is None and not np.isfinite(abs(ct.dcgain(ref)))   # an integrator
    assert motor["dt"] is None
    assert (motor["input"], motor["output"]) == ("motor.voltage", "motor.angle")


def test_linearize_bode_and_step_are_python_controls(motor):
    H = ct.tf(motor["num"], motor["den"])
    w = np.array(motor["bode"]["w"])
    assert w[0] < 18.27 / 10 and w[-1] > 18.27 * 10 and np.all(np.diff(np.log(w)) > 0)
    mag = np.abs(H(1j * w))
    np.testing.assert_allclose(motor["bode"]["mag_db"], 20 * np.log10(mag), rtol=1e-9)
    phase = np.array(motor["bode"]["phase_deg"])
    assert np.max(np.abs(np.diff(phase))) < 10                     # unwrapped
    ref = np.degrees(np.unwrap(np.angle(H(1j * w))))
    np.testing.assert_allclose(phase - 360 * np.round((phase[0] - ref[0]) / 360), ref, atol=1e-6)
    assert phase[-1] == pytest.approx(-270, abs=5)   # an integrator and a pole pair
    t, y = np.array(motor["step"]["t"]), np.array(motor["step"]["y"])
    ref = ct.step_response(H, t)
    np.testing.assert_allclose(y, np.squeeze(ref.outputs), rtol=1e-6, atol=1e-9)


def test_linearize_overrides_and_w():
    from simwire.analysis import linearize
    view = wa.linearize_view("shipped:motor_pid", {"motor.Jm": "0.2"}, "motor.voltage", "motor.angle",
                             w=[1.0, 10.0])
    ref = linearize("motor_pid", ["motor.voltage"], ["motor.angle"], overrides={"motor.Jm": 0.2})
    eig = np.linalg.eigvals(ref.A)
    assert all(np.min(np.abs(eig - p)) < 1e-6 for p in as_complex(view["poles"]))
    H = ct.tf(view["num"], view["den"])
    assert complex(H(2j)) == pytest.approx(complex(ref(2j)), rel=1e-6)
    assert view["bode"]["w"] == [1.0, 10.0]


def test_linearize_errors_name_the_port():
    with pytest.raises(DiagramError, match="no port 'volt'"):
        wa.linearize_view("motor_pid", {}, "motor.volt", "motor.angle")
    with pytest.raises(DiagramError, match="block.port"):
        wa.linearize_view("motor_pid", {}, "motor", "motor.angle")
    with pytest.raises(DiagramError, match="shipped diagram"):
        wa.linearize_view("shipped:nope", {}, "motor.voltage", "motor.angle")


# ----------------------------------------------------------------------------- root locus
@pytest.fixture(scope="module")
def knee():
    return wa.rlocus_view(**KNEE)


def cli_rlocus_poles(capsys, gain):
    """The closed-loop poles ``simwire rlocus ... --gain`` prints (cmd_rlocus run in-process)."""
    from simwire.cli_analysis import cmd_rlocus
    args = argparse.Namespace(plant=KNEE["plant"], dt=T, hold="foh", controller=KNEE["controller"],
                              gain=gain, output=None)
    capsys.readouterr()
    assert cmd_rlocus(args) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip().startswith(f"{gain:<12.6g}")][-1]
    return np.array([complex(v) for v in line.split(None, 1)[1].split(", ")])


def test_rlocus_is_simwire_rlocus(knee):
    from simwire.analysis import root_locus_map
    assert strict_json(knee) == knee
    ref = root_locus_map(knee_loop())
    np.testing.assert_allclose(knee["gains"], ref.gains, rtol=1e-9)
    branches = np.array([[complex(*p) for p in b] for b in knee["branches"]]).T
    assert branches.shape == ref.roots.shape
    np.testing.assert_allclose(ordered(as_complex(knee["open_poles"])), ordered([0, 1, 1]), atol=1e-6)
    np.testing.assert_allclose(ordered(as_complex(knee["open_zeros"])),
                               ordered([-2 - math.sqrt(3), -2 + math.sqrt(3), 0.6475]), atol=1e-9)
    assert knee["dt"] == pytest.approx(T) and isinstance(knee["session"], str)


def test_rlocus_point_gain_matches_cli_and_python_control(knee, capsys):
    got = wa.rlocus_point(knee["session"], gain=892.6)
    assert strict_json(got) == got
    poles = ordered(as_complex(got["poles"]))
    np.testing.assert_allclose(poles, ordered(CLI_POLES_892_6), atol=1e-6)
    np.testing.assert_allclose(poles, ordered(cli_rlocus_poles(capsys, 892.6)), atol=1e-6)
    closed = ct.feedback(892.6 * knee_loop(), 1)
    np.testing.assert_allclose(poles, ordered(closed.poles()), atol=1e-9)
    info = ct.step_info(closed)
    m = got["metrics"]
    assert got["stable"] is True
    assert m["overshoot_percent"] == pytest.approx(info["Overshoot"], rel=1e-6)
    assert m["rise_time"] == pytest.approx(info["RiseTime"], rel=1e-6)
    assert m["settling_time"] == pytest.approx(info["SettlingTime"], rel=1e-6)
    t, y = np.array(got["step"]["t"]), np.array(got["step"]["y"])
    np.testing.assert_allclose(np.diff(t), T, rtol=1e-9)
    np.testing.assert_allclose(y, np.squeeze(ct.step_response(closed, t[-1]).outputs)[:t.size], atol=1e-12)


def test_rlocus_point_on_the_locus_gives_its_gain(knee):
    gains = np.array(knee["gains"])
    for i in np.linspace(5, gains.size - 5, 6).astype(int):
        for branch in knee["branches"]:
            got = wa.rlocus_point(knee["session"], point=branch[i])
            assert got["gain"] == pytest.approx(gains[i], rel=1e-6)
            assert abs(complex(*got["nearest"]) - complex(*branch[i])) < 1e-6
    got = wa.rlocus_point(knee["session"], point=[0.691788, 0.362436])
    assert got["gain"] == pytest.approx(892.6, rel=1e-4)


def test_rlocus_point_off_the_locus_takes_the_nearest_pole(knee):
    p = complex(0.6, 0.5)
    got = wa.rlocus_point(knee["session"], point=[p.real, p.imag])
    best = min(abs(r - p) for r in as_complex(got["poles"]))
    L = knee_loop()
    num, den = L.num[0][0], L.den[0][0]
    num = np.concatenate([np.zeros(den.size - num.size), num])
    for k in np.geomspace(1, 1e5, 2000):   # no sampled gain comes nearer
        assert np.min(np.abs(np.roots(den + k * num) - p)) >= best - 1e-9


def test_rlocus_continuous_second_order_analytic():
    view = wa.rlocus_view("1/(s*(s+2))")
    got = wa.rlocus_point(view["session"], gain=5)   # s^2 + 2 s + 5: zeta = 1/sqrt(5)
    np.testing.assert_allclose(ordered(as_complex(got["poles"])), ordered([-1 - 2j, -1 + 2j]), atol=1e-9)
    closed = ct.feedback(ct.tf([5], [1, 2, 0]), 1)
    assert got["metrics"]["overshoot_percent"] == pytest.approx(ct.step_info(closed)["Overshoot"], rel=1e-2)
    assert got["metrics"]["overshoot_percent"] == pytest.approx(100 * math.exp(-math.pi / 2), rel=5e-3)
    assert view["dt"] is None
    assert wa.rlocus_point(view["session"], point=[-1, 2])["gain"] == pytest.approx(5, rel=1e-9)


def test_rlocus_of_a_linearized_diagram():
    from simwire.analysis import linearize
    view = wa.rlocus_view(diagram_path="motor_pid", input="motor.voltage", output="motor.angle")
    ref = linearize("motor_pid", ["motor.voltage"], ["motor.angle"])
    poles = as_complex(view["open_poles"])
    assert len(poles) == 3 and all(np.min(np.abs(np.linalg.eigvals(ref.A) - p)) < 1e-6 for p in poles)


def test_rlocus_errors_and_sessions(knee, monkeypatch):
    with pytest.raises(DiagramError, match="bad transfer function"):
        wa.rlocus_view("3.492/s^")
    with pytest.raises(DiagramError, match="'s\\+1' is in s"):
        wa.rlocus_view("3.492/s^2", controller="s+1", dt="1/69.9")
    with pytest.raises(DiagramError, match="is in z"):
        wa.rlocus_view("3.492/s^2", controller="z/(z-1)")
    with pytest.raises(DiagramError, match="either a gain or a point"):
        wa.rlocus_point(knee["session"])
    with pytest.raises(DiagramError, match=">= 0"):
        wa.rlocus_point(knee["session"], gain=-1)
    with pytest.raises(DiagramError, match=r"\[re, im\]"):
        wa.rlocus_point(knee["session"], point="here")
    with pytest.raises(DiagramError, match="session"):
        wa.rlocus_point("nope", gain=1)
    monkeypatch.setattr(wa, "MAX_SESSIONS", 2)
    first = wa.rlocus_view("1/(s+1)")["session"]
    wa.rlocus_point(knee["session"], gain=1)     # recently used: kept
    wa.rlocus_view("1/(s+2)")
    with pytest.raises(DiagramError, match="expired"):
        wa.rlocus_point(first, gain=1)
    wa.rlocus_point(knee["session"], gain=1)


# ----------------------------------------------------------------------------- design
def test_design_view_is_simwire_design():
    from simwire.analysis import design
    from simwire.analysis.present import design_rows
    view = wa.design_view("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh")
    assert strict_json(view) == view
    d = design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh")
    assert view["rows"] == [list(r) for r in design_rows(d)]
    assert view["gains"] == pytest.approx(d.gains, rel=1e-12)
    assert view["gains"]["Ko"] == pytest.approx(314.6, abs=0.05)     # the paper's numbers
    assert view["gains"]["Kt"] == pytest.approx(8.27, abs=0.005)
    assert view["design"]["loop_gain_K"] == pytest.approx(892.565, abs=1e-3)
    assert view["title"] == "PD design for 3.492/s^2, foh at T = 0.0143062 s"
    assert view["note"] == d.note and "misses its spec" in view["note"]
    assert view["step"]["y"][-1] == pytest.approx(1, abs=0.02)


def test_design_pid_and_gains_overrides():
    from simwire.analysis import design
    from simwire.block import registry
    from simwire.diagram import load_diagram
    view = wa.design_view("1/(s*(s+2))", "pid", overshoot=10, rise_time=0.5, formulas="standard")
    d = design("1/(s*(s+2))", "pid", overshoot=10, rise_time=0.5, formulas="standard")
    over = wa.gains_overrides(view, block="pid", diagram_path="motor_pid")
    assert over == pytest.approx({"pid.kp": d.gains["kp"], "pid.ki": d.gains["ki"], "pid.kd": d.gains["kd"]})
    params = {p.name for p in registry()["control.pid"].params}
    assert {k.split(".")[1] for k in over} <= params
    assert load_diagram("motor_pid", overrides=over).blocks["pid"].type == "control.pid"
    knee = wa.gains_overrides(design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh"))
    assert set(knee) == {"pid.kp", "pid.kd"} and knee["pid.kp"] == pytest.approx(314.6, abs=0.05)
    with pytest.raises(DiagramError, match="no block 'ctrl'"):
        wa.gains_overrides(view, block="ctrl", diagram_path="motor_pid")
    with pytest.raises(DiagramError, match="no parameter"):
        wa.gains_overrides(view, block="motor", diagram_path="motor_pid")


def test_design_errors():
    with pytest.raises(DiagramError, match="unknown controller kind"):
        wa.design_view("3.492/s^2", "lead", overshoot=20, rise_time=0.041)
    with pytest.raises(DiagramError, match="overshoot"):
        wa.design_view("3.492/s^2", "pd", rise_time=0.041)
    with pytest.raises(DiagramError, match="unknown option"):
        wa.design_view("3.492/s^2", "pd", overshoot=20, rise_time=0.041, bogus=1)


# ----------------------------------------------------------------------------- actions
@pytest.fixture
def folder(tmp_path):
    from simwire.diagram import find_diagram
    shutil.copy(find_diagram("motor_pid"), tmp_path / "motor_pid.yaml")
    return tmp_path


def test_export_fmu_action_c(folder):
    from fmpy import read_model_description
    from simwire.fmus.export import validate
    got = wa.export_fmu_action(folder, "motor_pid.yaml", block="motor", backend="c")
    assert got == {"file": "out/workbench/motor_pid/motor.fmu", "problems": []}
    path = folder / got["file"]
    assert validate(path) == []
    names = {v.name for v in read_model_description(str(path)).modelVariables}
    assert {"voltage", "angle"} <= names
    with pytest.raises(DiagramError, match="file name"):
        wa.export_fmu_action(folder, "motor_pid.yaml", block="motor", out="../x.fmu")


def test_report_action(folder):
    got = wa.report_action(folder, "motor_pid.yaml", {"time.stop": "0.2", "pid.kp": "12"})
    assert got["file"] == "out/workbench/motor_pid/report/report.html" and got["status"] == "completed"
    html = (folder / got["file"]).read_text()
    assert "motor_pid" in html
