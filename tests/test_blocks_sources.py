"""Source blocks (simwire.blocks.sources): values against independent expectations.

Grid-time tests decide the expected value with exact rational arithmetic
(``fractions.Fraction``) and feed the block the float time ``t0 + k*h`` the master uses.
Table tests write their own small CSV files (no data is committed) and compare against
``np.interp`` and ``scipy.interpolate``.
"""

import math
import os
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline, interp1d

from simwire.errors import BlockRuntimeError, DiagramError
from simwire.testing import batched as batch, make_block, out

from conftest import write_csv

SOURCE_TYPES = ["source.constant", "source.step", "source.ramp", "source.sine",
                "source.pulse", "source.table", "source.cubic"]


def value(blk, t, port=0):
    return out(blk, t, None, [])[port]


# ----------------------------------------------------------------------------- table fixtures
TIMES = [0.0, 0.5, 1.0, 2.0, 2.5, 4.0]
ANGLE_DEG = [0.0, 30.0, 45.0, -10.0, 5.0, 90.0]
FORCE = [1.0, 2.0, 0.0, 4.0, 3.0, -1.0]


@pytest.fixture
def gait_csv(tmp_path):
    rows = [[t, "HCR" if i == 2 else "", a, f] for i, (t, a, f) in enumerate(zip(TIMES, ANGLE_DEG, FORCE))]
    return write_csv(tmp_path / "gait.csv", ["time", "event", "knee_deg", "force_N"], rows)


def table(csv_path, **params):
    values = {"file": csv_path.name, "columns": {"knee": "knee_deg", "force": "force_N"}, **params}
    return make_block("source.table", values, base_dir=csv_path.parent)


def minimal_params(type_name, tmp_path):
    if type_name == "source.table":
        path = write_csv(tmp_path / "m.csv", ["time", "a"], [[0, 1], [1, 2]])
        return {"file": str(path), "columns": ["a"]}
    return {"source.constant": {"value": 1}, "source.cubic": {"q0": [0], "qf": [1], "tf": 1}}.get(type_name, {})


# ----------------------------------------------------------------------------- generic
@pytest.mark.parametrize("type_name", SOURCE_TYPES)
def test_unknown_parameter_is_named(type_name, tmp_path):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, {**minimal_params(type_name, tmp_path), "frequencyy": 2})
    assert "frequencyy" in str(info.value)
    assert type_name in str(info.value)


@pytest.mark.parametrize("type_name", SOURCE_TYPES)
def test_sources_have_no_inputs_and_documented_params(type_name, tmp_path):
    blk = make_block(type_name, minimal_params(type_name, tmp_path))
    assert blk.input_names() == []
    assert type(blk).summary()
    assert all(p.doc for p in blk.params)
    for name in blk.output_names():
        assert value(blk, 0.25, blk.output_names().index(name)).shape == (1, blk.out_widths[name])


# ----------------------------------------------------------------------------- constant, step, ramp, sine
def test_constant_vector():
    blk = make_block("source.constant", {"value": "[1, 2*pi, -3]"})
    assert blk.out_widths == {"out": 3}
    np.testing.assert_allclose(value(blk, 7.0), [[1, 2 * math.pi, -3]])


def test_constant_rejects_matrix():
    with pytest.raises(DiagramError, match="vector"):
        make_block("source.constant", {"value": [[1, 2], [3, 4]]})


def test_step_before_at_after():
    blk = make_block("source.step", {"time": 0.5, "initial": -1, "final": [2, 3]})
    assert blk.out_widths == {"out": 2}
    assert value(blk, 0.4999).tolist() == [[-1, -1]]
    assert value(blk, 0.5).tolist() == [[2, 3]]
    assert value(blk, 10.0).tolist() == [[2, 3]]


@pytest.mark.parametrize("den", [699, 100, 3, 1000])
def test_step_on_grid_times(den):
    # the step time equals grid time k*h exactly in rational arithmetic
    h = Fraction(1, den)
    for k in range(1, 400, 7):
        blk = make_block("source.step", {"time": float(k * h)})
        assert value(blk, k * float(h))[0, 0] == 1.0, k
        assert value(blk, (k - 1) * float(h))[0, 0] == 0.0, k


def test_step_batched_equals_member_runs():
    times, initials, finals = [0.2, 0.6], [0.0, -1.0], [[1.0], [2.0]]
    blk = batch(make_block("source.step", {}, batch=2), time=times, initial=initials, final=finals)
    for t in [0.0, 0.2, 0.4, 0.6, 1.0]:
        y = value(blk, t)
        assert y.shape == (2, 1)
        for i in range(2):
            single = make_block("source.step", {"time": times[i], "initial": initials[i], "final": finals[i]})
            assert y[i, 0] == value(single, t)[0, 0]
    # the documented shape of a batched scalar works as well
    blk.p.final = np.array([[1.0], [2.0]])
    assert value(blk, 5.0).tolist() == [[1.0], [2.0]]


def test_ramp():
    blk = make_block("source.ramp", {"slope": [2, -1], "start": 1.5, "initial": 0.5})
    for t in [0.0, 1.5, 2.0, 4.25]:
        expected = [0.5 + s * max(0.0, t - 1.5) for s in (2, -1)]
        np.testing.assert_allclose(value(blk, t), [expected])


def test_sine_formula_and_vector_amplitude():
    blk = make_block("source.sine", {"amplitude": [1, 2, 3], "frequency": "2*pi*5",
                                     "phase": "pi/4", "bias": 0.5})
    assert blk.out_widths == {"out": 3}
    for t in np.linspace(0, 1, 17):
        expected = [0.5 + a * math.sin(2 * math.pi * 5 * t + math.pi / 4) for a in (1, 2, 3)]
        np.testing.assert_allclose(value(blk, t)[0], expected, atol=1e-14)


def test_sine_batched_frequency():
    freqs = [[1.0], [3.0], [10.0]]
    blk = batch(make_block("source.sine", {"amplitude": 2}, batch=3), frequency=freqs)
    y = value(blk, 0.3)
    np.testing.assert_allclose(y[:, 0], [2 * math.sin(f[0] * 0.3) for f in freqs])


def test_vector_lengths_must_agree():
    with pytest.raises(DiagramError, match="lengths disagree"):
        make_block("source.sine", {"amplitude": [1, 2], "bias": [0, 0, 0]})
    blk = make_block("source.sine", {"amplitude": [1, 2]}, batch=2)
    with pytest.raises(DiagramError, match="lengths disagree"):
        batch(blk, bias=[[0, 0, 0], [1, 1, 1]])
    blk = make_block("source.sine", {"amplitude": [1, 2]}, batch=2)
    with pytest.raises(DiagramError, match="give width 3"):
        batch(blk, amplitude=[[0, 0, 0], [1, 1, 1]])


# ----------------------------------------------------------------------------- pulse
@pytest.mark.parametrize("den, steps, high, delay_steps, t0", [
    (1000, 20, 10, 0, Fraction(0)),
    (699, 10, 3, 4, Fraction(0)),        # period 1/69.9 s on a 1/699 s grid
    (100, 7, 2, 3, Fraction(1, 2)),
    (3, 9, 4, 1, Fraction(0)),
    (10, 4, 4, 0, Fraction(0)),           # duty 1
    (10, 5, 0, 0, Fraction(0)),           # duty 0
])
def test_pulse_on_grid_times(den, steps, high, delay_steps, t0):
    h = Fraction(1, den)
    period, delay = steps * h, t0 + delay_steps * h
    blk = make_block("source.pulse", {"amplitude": 2.0, "period": float(period),
                                      "duty": float(Fraction(high, steps)), "delay": float(delay)})
    misclassified = []
    for k in range(3000):
        exact = t0 + k * h                       # exact grid time
        n = (exact - delay) / h                  # whole number of steps since the delay
        expected = 2.0 if n >= 0 and (n % steps) < high else 0.0
        t = float(t0) + k * float(h)             # the master's float grid time
        if value(blk, t)[0, 0] != expected:
            misclassified.append(k)
    assert misclassified == []


def test_pulse_batched_equals_member_runs():
    periods, duties = [0.5, 0.2], [0.5, 0.25]
    blk = batch(make_block("source.pulse", {"amplitude": [1, 3]}, batch=2), period=periods, duty=duties)
    for t in np.arange(0, 2, 0.05):
        y = value(blk, float(t))
        for i in range(2):
            single = make_block("source.pulse", {"amplitude": [1, 3], "period": periods[i], "duty": duties[i]})
            np.testing.assert_array_equal(y[i], value(single, float(t))[0])


@pytest.mark.parametrize("params, message", [({"period": 0}, "period"), ({"duty": 1.5}, "duty"),
                                             ({"duty": -0.1}, "duty")])
def test_pulse_checks_parameters(params, message):
    with pytest.raises(DiagramError, match=message):
        make_block("source.pulse", params)


# ----------------------------------------------------------------------------- cubic trajectory
Q0, QF, TF, T0 = np.array([math.pi / 2, -math.pi / 2, 0.0]), np.array([0.0, -1.0, -1.2]), 4.0, 1.0


def test_cubic_key_points():
    blk = make_block("source.cubic", {"q0": Q0.tolist(), "qf": QF.tolist(), "tf": TF, "t0": T0})
    assert blk.out_widths == {"pos": 3, "vel": 3, "acc": 3}
    d = QF - Q0
    pos, vel, acc = out(blk, T0, None, [])
    np.testing.assert_allclose(pos[0], Q0)
    np.testing.assert_allclose(vel[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(acc[0], 6 * d / TF**2)
    pos, vel, acc = out(blk, T0 + TF / 2, None, [])
    np.testing.assert_allclose(pos[0], (Q0 + QF) / 2)     # symmetric about the midpoint
    np.testing.assert_allclose(vel[0], 1.5 * d / TF)      # peak velocity of a cubic
    np.testing.assert_allclose(acc[0], 0.0, atol=1e-15)
    pos, vel, acc = out(blk, T0 + TF, None, [])
    np.testing.assert_allclose(pos[0], QF, atol=1e-15)
    np.testing.assert_allclose(vel[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(acc[0], -6 * d / TF**2)


def test_cubic_holds_outside_the_motion():
    blk = make_block("source.cubic", {"q0": Q0.tolist(), "qf": QF.tolist(), "tf": TF, "t0": T0})
    for t, q in [(0.0, Q0), (T0 - 1e-6, Q0), (T0 + TF + 1e-6, QF), (100.0, QF)]:
        pos, vel, acc = out(blk, t, None, [])
        assert pos[0].tolist() == q.tolist()
        assert np.all(vel == 0) and np.all(acc == 0)


def test_cubic_velocity_and_acceleration_are_derivatives():
    blk = make_block("source.cubic", {"q0": Q0.tolist(), "qf": QF.tolist(), "tf": TF, "t0": T0})
    eps = 1e-5
    for t in np.linspace(T0 + 0.1, T0 + TF - 0.1, 9):
        (p_plus, v_plus, _), (p_minus, v_minus, _) = out(blk, t + eps, None, []), out(blk, t - eps, None, [])
        _, vel, acc = out(blk, t, None, [])
        np.testing.assert_allclose(vel, (p_plus - p_minus) / (2 * eps), rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(acc, (v_plus - v_minus) / (2 * eps), rtol=1e-6, atol=1e-8)


def test_cubic_batched_duration():
    tfs = [2.0, 5.0]
    blk = batch(make_block("source.cubic", {"q0": [0, 1], "qf": [1, 3], "tf": 1}, batch=2), tf=tfs)
    for t in [0.5, 1.5, 3.0, 6.0]:
        pos, vel, acc = out(blk, t, None, [])
        for i, tf in enumerate(tfs):
            single = out(make_block("source.cubic", {"q0": [0, 1], "qf": [1, 3], "tf": tf}), t, None, [])
            for got, want in zip((pos, vel, acc), single):
                np.testing.assert_allclose(got[i], want[0])


@pytest.mark.parametrize("params, message", [
    ({"q0": [0, 1], "qf": [1], "tf": 1}, "q0 has 2 elements but qf has 1"),
    ({"q0": [0], "qf": [1], "tf": 0}, "positive"),
])
def test_cubic_checks_parameters(params, message):
    with pytest.raises(DiagramError, match=message):
        make_block("source.cubic", params)


# ----------------------------------------------------------------------------- table
def test_table_ports_units_and_widths(gait_csv):
    blk = table(gait_csv, units={"knee": "deg->rad"})
    assert blk.output_names() == ["knee", "force"]
    assert blk.out_widths == {"knee": 1, "force": 1}
    assert blk.port("knee", "out").unit == "rad"
    assert blk.port("force", "out").unit is None
    assert blk.canonical_port("knee", "out") == "knee"
    listed = make_block("source.table", {"file": str(gait_csv), "columns": ["force_N", "knee_deg"]})
    assert listed.output_names() == ["force_N", "knee_deg"]


def test_table_linear_with_deg_to_rad(gait_csv):
    blk = table(gait_csv, units={"knee": "deg->rad"}, scale={"force": 2})
    for t in [0.0, 0.25, 0.5, 0.9, 1.7, 2.5, 3.99, 4.0]:
        knee, force = out(blk, t, None, [])
        assert knee[0, 0] == pytest.approx(np.interp(t, TIMES, np.radians(ANGLE_DEG)), abs=1e-14)
        assert force[0, 0] == pytest.approx(2 * np.interp(t, TIMES, FORCE), abs=1e-14)


@pytest.mark.parametrize("mode, kind", [("zoh", "previous"), ("nearest", "nearest"), ("cubic", None)])
def test_table_interpolation_matches_scipy(gait_csv, mode, kind):
    blk = table(gait_csv, interpolation=mode)
    x, y = np.array(TIMES), np.column_stack([ANGLE_DEG, FORCE])
    reference = CubicSpline(x, y, axis=0) if kind is None else interp1d(x, y, kind=kind, axis=0)
    rng = np.random.default_rng(3)
    for t in np.concatenate([rng.uniform(0, 4, 40), TIMES]):
        if mode == "nearest" and np.any(np.isclose(t, (x[1:] + x[:-1]) / 2)):
            continue                         # ties are a convention, not checked here
        got = np.concatenate(out(blk, float(t), None, []), axis=1)[0]
        np.testing.assert_allclose(got, reference(t), rtol=1e-12, atol=1e-12)


def test_table_zoh_on_rounded_grid_times(tmp_path):
    # table times 0, 0.1, 0.2 ... written as text; grid times k*0.1 differ by an ulp
    rows = [[round(k * 0.1, 10), k] for k in range(30)]
    blk = make_block("source.table", {"file": str(write_csv(tmp_path / "z.csv", ["time", "k"], rows)),
                                      "columns": ["k"], "interpolation": "zoh"})
    assert [value(blk, k * 0.1)[0, 0] for k in range(30)] == list(range(30))


def test_table_sample_rate_ignores_time_column(tmp_path):
    rate, offset = 69.9, 0.25
    vals = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0]
    rounded = [round(i / rate, 3) for i in range(len(vals))]           # like Winter's time_s
    path = write_csv(tmp_path / "r.csv", ["time_s", "v"], list(zip(rounded, vals)))
    blk = make_block("source.table", {"file": str(path), "columns": ["v"], "sample_rate": rate,
                                      "t_offset": offset, "time_column": "no_such_column"})
    exact = np.arange(len(vals)) / rate + offset
    for t in np.linspace(offset, exact[-1], 23):
        assert value(blk, float(t))[0, 0] == pytest.approx(np.interp(t, exact, vals), abs=1e-13)
    assert value(blk, float(exact[3]))[0, 0] == pytest.approx(vals[3], abs=1e-12)


def test_table_extrapolation_modes(gait_csv):
    knee = {"columns": ["knee_deg"]}
    hold = table(gait_csv, **knee)
    assert value(hold, -1.0)[0, 0] == ANGLE_DEG[0]
    assert value(hold, 9.0)[0, 0] == ANGLE_DEG[-1]
    periodic = table(gait_csv, extrapolation="periodic", **knee)
    span = TIMES[-1] - TIMES[0]
    for t in [4.75, 5.5, 8.2, -0.5]:
        assert value(periodic, t)[0, 0] == pytest.approx(np.interp(t % span, TIMES, ANGLE_DEG))
    linear = table(gait_csv, extrapolation="linear", interpolation="zoh", **knee)
    slope_end = (ANGLE_DEG[-1] - ANGLE_DEG[-2]) / (TIMES[-1] - TIMES[-2])
    slope_start = (ANGLE_DEG[1] - ANGLE_DEG[0]) / (TIMES[1] - TIMES[0])
    assert value(linear, 5.0)[0, 0] == pytest.approx(ANGLE_DEG[-1] + slope_end * 1.0)
    assert value(linear, -0.5)[0, 0] == pytest.approx(ANGLE_DEG[0] - slope_start * 0.5)


def test_table_extrapolation_error_names_time(gait_csv):
    blk = table(gait_csv, extrapolation="error", columns=["knee_deg"])
    assert value(blk, 4.0)[0, 0] == ANGLE_DEG[-1]           # the last row itself is fine
    with pytest.raises(BlockRuntimeError) as info:
        value(blk, 4.5)
    assert info.value.time == 4.5 and info.value.block == "blk"
    assert "4.5" in str(info.value) and "gait.csv" in str(info.value)


def test_table_missing_column_lists_available(gait_csv):
    with pytest.raises(DiagramError) as info:
        table(gait_csv, columns={"hip": "hip_deg"})
    text = str(info.value)
    assert "'hip_deg'" in text
    for name in ["time", "event", "knee_deg", "force_N"]:
        assert name in text


def test_table_non_numeric_cell_names_file_line_column(tmp_path):
    path = write_csv(tmp_path / "bad.csv", ["time", "a", "label"],
                     [[0, 1, "x"], [1, 2, "y"], [2, "n/a", "z"]])
    with pytest.raises(DiagramError) as info:
        make_block("source.table", {"file": str(path), "columns": ["a"]})
    assert f"{path}:4: column 'a'" in str(info.value)
    assert "'n/a'" in str(info.value)
    # the non-numeric label column is not read, so this works
    ok = make_block("source.table", {"file": str(path), "columns": ["time"], "sample_rate": 1})
    assert value(ok, 1.0)[0, 0] == 1.0


def test_table_times_must_increase(tmp_path):
    path = write_csv(tmp_path / "t.csv", ["time", "a"], [[0, 1], [1, 2], [1, 3]])
    with pytest.raises(DiagramError, match=r"t.csv:4: times must increase"):
        make_block("source.table", {"file": str(path), "columns": ["a"]})


def test_table_missing_file_names_search_path(tmp_path, monkeypatch):
    elsewhere = tmp_path / "data"
    elsewhere.mkdir()
    monkeypatch.setenv("SIMWIRE_DATA_PATH", str(elsewhere))
    with pytest.raises(DiagramError) as info:
        make_block("source.table", {"file": "absent.csv", "columns": ["a"]}, base_dir=tmp_path)
    text = str(info.value)
    assert "absent.csv" in text and str(tmp_path) in text and str(elsewhere) in text
    assert "SIMWIRE_DATA_PATH" in text


def test_table_found_along_data_path(gait_csv, tmp_path, monkeypatch):
    monkeypatch.setenv("SIMWIRE_DATA_PATH", os.pathsep.join([str(tmp_path / "nothing"), str(gait_csv.parent)]))
    blk = make_block("source.table", {"file": "gait.csv", "columns": ["force_N"]}, base_dir=tmp_path / "x")
    assert value(blk, 0.5)[0, 0] == FORCE[1]


@pytest.mark.parametrize("params, message", [
    ({"units": {"hip": "deg->rad"}}, "no output named hip"),
    ({"units": {"knee": "deg->m"}}, "cannot convert"),
    ({"columns": []}, "columns must be"),
    ({"columns": ["knee_deg", "knee_deg"]}, "more than once"),
    ({"sample_rate": -1}, "sample_rate must be positive"),
])
def test_table_parameter_errors(gait_csv, params, message):
    with pytest.raises(DiagramError, match=message):
        table(gait_csv, **params)


def test_table_refuses_batched_parameters(gait_csv):
    blk = make_block("source.table", {"file": str(gait_csv), "columns": ["knee_deg"]}, batch=2)
    with pytest.raises(DiagramError, match="cannot vary across a batch"):
        batch(blk, t_offset=[0.0, 1.0])


def test_table_on_winter_data_if_available():
    folders = [Path(p) for p in os.environ.get("SIMWIRE_DATA_PATH", "").split(os.pathsep) if p]
    if not any((f / "winter_knee_prosthesis_inputs.csv").is_file() for f in folders):
        pytest.skip("Winter's gait data not on SIMWIRE_DATA_PATH")
    blk = make_block("source.table", {"file": "winter_knee_prosthesis_inputs.csv", "sample_rate": 69.9,
                                      "columns": {"knee": "knee_theta_deg"}, "units": "deg->rad"})
    assert value(blk, 0.0)[0, 0] == pytest.approx(math.radians(46.7))      # frame 1 of table A.4
    assert value(blk, 105 / 69.9)[0, 0] == pytest.approx(math.radians(16.9))  # frame 106
