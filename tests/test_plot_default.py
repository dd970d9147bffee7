"""The default plot (``simwire run ... --plot``): references over what they command, step
metrics against python-control and the analytic second-order step, batch members named by
their parameter values, and recorded units inferred from the signal's consumers."""

from __future__ import annotations

import json

import control as ct
import matplotlib
import numpy as np
import pytest
from scipy.integrate import quad

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import simwire  # noqa: E402
from simwire.analysis.stepinfo import step_index, tracking_metrics  # noqa: E402
from simwire.plotting import decimate, member_style, reference_pairs  # noqa: E402
from simwire.results import Result  # noqa: E402

from conftest import DIAGRAMS, run_spec  # noqa: E402

ZETA, WN = 0.3, 10.0
DT = 1e-4


def second_order(t):
    """Analytic unit-step response of ``wn^2 / (s^2 + 2 zeta wn s + wn^2)``."""
    wd = WN * np.sqrt(1 - ZETA ** 2)
    phi = np.arccos(ZETA)
    return 1 - np.exp(-ZETA * WN * t) * np.sin(wd * t + phi) / np.sqrt(1 - ZETA ** 2)


@pytest.fixture(scope="module")
def step_data():
    t = np.arange(0, 5 + DT / 2, DT)
    return t, second_order(t)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


# ---------------------------------------------------------------- metrics
def test_metrics_equal_step_info_and_the_analytic_overshoot(step_data):
    t, y = step_data
    m = tracking_metrics(t, np.ones_like(t), y)
    info = ct.step_info(y, t, yfinal=y[-1])
    assert m.overshoot == pytest.approx(info["Overshoot"], rel=1e-9)
    assert m.overshoot == pytest.approx(100 * np.exp(-ZETA * np.pi / np.sqrt(1 - ZETA ** 2)), rel=1e-4)
    # step_info takes the first sample past a level; the metrics interpolate between samples
    assert abs(m.rise_time - info["RiseTime"]) <= DT
    assert abs(m.settling_time - info["SettlingTime"]) <= DT
    assert m.step_time == 0 and m.step_size == 1


def test_iae_and_final_error_equal_the_integral_of_the_analytic_response(step_data):
    t, y = step_data
    m = tracking_metrics(t, np.ones_like(t), y)
    wd = WN * np.sqrt(1 - ZETA ** 2)
    crossings = [(k * np.pi - np.arccos(ZETA)) / wd for k in range(1, 20)]
    iae, _ = quad(lambda s: abs(1 - second_order(s)), 0, 5, points=[c for c in crossings if c < 5], limit=200)
    assert m.iae == pytest.approx(iae, rel=1e-6)
    assert m.steady_state_error == pytest.approx(1 - second_order(5.0), abs=1e-12)


def test_a_step_inside_the_record_from_an_offset_is_measured_from_the_step(step_data):
    t, unit = step_data
    t_step, k = 1.0, int(round(1.0 / DT))
    r = np.where(np.arange(len(t)) >= k, 5.0, 2.0)
    y = np.full_like(t, 2.0)
    y[k:] = 2.0 + 2.9 * unit[:len(t) - k]  # a loop that keeps 0.1 of steady-state error
    m = tracking_metrics(t, r, y)
    info = ct.step_info(y[k:] - 2.0, t[k:] - t_step, yfinal=y[-1] - 2.0)
    assert step_index(r) == k and m.step_time == pytest.approx(t_step)
    assert m.overshoot == pytest.approx(info["Overshoot"], rel=1e-9)
    assert abs(m.rise_time - info["RiseTime"]) <= DT
    assert abs(m.settling_time - info["SettlingTime"]) <= DT
    assert m.steady_state_error == pytest.approx(5.0 - y[-1], abs=1e-12)


def test_no_metrics_without_a_step_or_a_steady_state(step_data):
    t, y = step_data
    assert tracking_metrics(t, t, y) is None                       # a ramp is no step
    assert tracking_metrics(t, np.zeros_like(t), 0.1 * np.sin(t)) is None  # regulation only
    slow = 1 - np.exp(-t / 3)  # still rising at the end: its last sample is no steady state
    m = tracking_metrics(t, np.ones_like(t), slow)
    assert m is not None and np.isnan(m.overshoot) and np.isnan(m.settling_time)
    assert m.iae > 0


# ---------------------------------------------------------------- which signal is a reference
def test_references_pair_with_what_they_command():
    names = ["rec.pos_ref", "rec.pos", "rec.pos_error", "rec.xd", "rec.x", "rec.e", "rec.speed"]
    units = {"rec.xd": "m", "rec.x": "m", "rec.e": "m"}
    widths = dict.fromkeys(names, 3)
    assert reference_pairs(names, units, widths) == {"rec.pos_ref": ["rec.pos"], "rec.xd": ["rec.x"]}
    names = ["rec.reference", "rec.voltage", "rec.angle", "rec.angle_error", "rec.current"]
    units = {"rec.reference": "rad", "rec.voltage": "V", "rec.angle": "rad", "rec.angle_error": "rad",
             "rec.current": "A"}
    assert reference_pairs(names, units, dict.fromkeys(names, 1)) == {"rec.reference": ["rec.angle"]}


# ---------------------------------------------------------------- recorded units
def test_recorded_voltage_takes_the_unit_of_the_motor_input_it_drives(tmp_path):
    result = simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides={"time.stop": 0.01}, out_dir=tmp_path)
    assert result.units["rec.voltage"] == "V"
    assert result.units["rec.reference"] == "rad"  # compared with motor.angle in the error sum
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["signals"]["rec.voltage"]["unit"] == "V"
    assert Result.read(tmp_path).units["rec.voltage"] == "V"


def test_consumers_that_disagree_leave_the_unit_unknown(tmp_path):
    motor = {"type": "motor.dc", "Jm": 0.1, "Bm": 1e-4, "Km": 0.633, "Kb": 0.633, "Ra": 0.3, "La": 12e-3}
    spec = {"name": "u", "time": {"stop": 0.001, "step": 1e-4},
            "blocks": {"u": {"type": "source.step", "final": 1}, "m": motor,
                       "rec": {"type": "sink.recorder"}},
            "connect": ["u.out -> [m.voltage, rec.agreed]", "m.angle -> rec.angle"]}
    assert run_spec(tmp_path, spec).units["rec.agreed"] == "V"
    spec["connect"] = ["u.out -> [m.voltage, m.load, rec.mixed]", "m.angle -> rec.angle"]  # V, N*m
    assert run_spec(tmp_path, spec).units["rec.mixed"] is None


# ---------------------------------------------------------------- the motor_pid plot
@pytest.fixture(scope="module")
def motor_pid():
    return simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides={"time.stop": 2})


def _axis(fig, name):
    found = [ax for ax in fig.axes if ax.get_ylabel().split(" [")[0] == name]
    assert len(found) == 1, [ax.get_ylabel() for ax in fig.axes]
    return found[0]


def test_motor_pid_plot_draws_the_reference_dashed_over_the_angle(motor_pid):
    fig = motor_pid.plot()
    angle = _axis(fig, "rec.angle")
    assert not [ax for ax in fig.axes if ax.get_ylabel().startswith("rec.reference")]
    dashed = [line for line in angle.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 1
    x, y = dashed[0].get_data()
    assert x[0] == motor_pid.time[0] and x[-1] == motor_pid.time[-1]
    assert np.array_equal(y, np.interp(x, motor_pid.time, motor_pid["rec.reference"]))
    assert _axis(fig, "rec.voltage").get_ylabel() == "rec.voltage [V]"


def test_motor_pid_plot_shows_the_step_metrics_of_step_info(motor_pid):
    fig = motor_pid.plot()
    y, t = motor_pid["rec.angle"], motor_pid.time
    info = ct.step_info(y, t, yfinal=y[-1])
    texts = [txt.get_text() for txt in _axis(fig, "rec.angle").texts]
    assert len(texts) == 1
    assert f"overshoot   {info['Overshoot']:.3g} %" in texts[0]
    iae = np.trapezoid(np.abs(motor_pid["rec.reference"] - y), t)
    assert f"IAE         {iae:.3g} rad·s" in texts[0]
    assert not _axis(fig, "rec.current").texts


def test_explicit_overlay_and_none(motor_pid):
    fig = motor_pid.plot(overlay={"rec.reference": "rec.current"})
    assert [ln.get_linestyle() for ln in _axis(fig, "rec.current").get_lines()].count("--") == 1
    assert "--" not in [ln.get_linestyle() for ln in _axis(fig, "rec.angle").get_lines()]
    fig = motor_pid.plot(overlay=False)
    assert _axis(fig, "rec.reference") is not None


# ---------------------------------------------------------------- batches
def _sweep(*specs):
    return simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides={"time.stop": 0.05}, sweep=list(specs))


def test_a_few_members_get_a_legend_of_their_values():
    result = _sweep("pid.kp=[5, 10, 15]")
    fig = result.plot(metrics=False)
    assert len(fig.legends) == 1
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["pid.kp=5", "pid.kp=10", "pid.kp=15"]


def test_a_grid_labels_members_with_both_values():
    result = _sweep("pid.kp=[5, 10]", "pid.kd=[0.1, 0.4]")
    labels = [t.get_text() for t in result.plot(metrics=False).legends[0].get_texts()]
    assert labels == ["pid.kp=5, pid.kd=0.1", "pid.kp=5, pid.kd=0.4",
                      "pid.kp=10, pid.kd=0.1", "pid.kp=10, pid.kd=0.4"]


def test_the_members_legend_carries_their_step_metrics():
    result = simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides={"time.stop": 3},
                              sweep=["pid.kp=[6, 12]", "pid.kd=[0.4]"])
    legend = result.plot().legends[0]
    title = legend.get_title().get_text()
    assert title.startswith("step metrics of rec.angle") and "pid.kp, pid.kd" in title
    t = result.time
    for k, (text, kp) in enumerate(zip([x.get_text() for x in legend.get_texts()], [6, 12])):
        y = result["rec.angle"][:, k]
        info = ct.step_info(y, t, yfinal=y[-1])
        iae = np.trapezoid(np.abs(result["rec.reference"][:, k] - y), t)
        cells = text.split()
        assert cells[:3] == [f"{kp},", "0.4", f"{info['Overshoot']:.3g}"] and cells[-1] == f"{iae:.3g}"


def test_many_members_get_a_colorbar_of_the_swept_parameter():
    result = _sweep("pid.kp=linspace(1, 20, 12)")
    fig = result.plot()
    bars = [ax for ax in fig.axes if ax.get_ylabel() == "pid.kp"]
    assert len(bars) == 1 and not fig.legends
    assert bars[0].get_ylim() == pytest.approx((1, 20))
    # each member's angle is drawn in the color of its gain: viridis over kp = 1 ... 20
    kp = np.linspace(1, 20, 12)
    want = [matplotlib.colormaps["viridis"]((v - 1) / 19) for v in kp]
    angle = _axis(fig, "rec.angle")
    solid = [ln for ln in angle.get_lines() if ln.get_linestyle() == "-"]
    got = [matplotlib.colors.to_rgba(ln.get_color()) for ln in solid]
    assert len(got) == 12
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_a_coarse_second_parameter_is_told_by_line_style():
    values = {"a.k": [float(v) for v in range(12)] * 2, "b.k": [0.0] * 12 + [1.0] * 12}
    style = member_style(values, 24)
    assert not style.legend and style.color_param == "a.k"
    assert style.linestyles[0] != style.linestyles[12]
    assert [label for _, label in style.style_entries] == ["b.k=0", "b.k=1"]


def test_decimation_keeps_a_one_sample_spike():
    t = np.linspace(0, 1, 50001)
    y = np.zeros_like(t)
    y[12345] = 420.0
    td, yd = decimate(t, y)
    assert len(td) < 5000 and yd.max() == 420.0 and td[0] == 0 and td[-1] == 1


def test_plotting_only_the_angle_still_draws_its_reference(motor_pid):
    fig = motor_pid.plot(names=["rec.angle"])
    assert len(fig.axes) == 1
    assert [ln.get_linestyle() for ln in fig.axes[0].get_lines()] == ["-", "--"]


def test_a_signal_constant_to_rounding_is_drawn_flat():
    t = np.linspace(0, 1, 101)
    result = Result(t, {"rec.y": (-1.0738167 + 1e-12 * t)[:, None, None]})
    low, high = result.plot().axes[0].get_ylim()
    assert (low, high) == pytest.approx((-1.0738167 * 1.05, -1.0738167 * 0.95))
