"""Simulink's remaining sources and sinks (simwire.blocks.signals) against independent
expectations: closed forms in numpy, ``scipy.signal.chirp``, ``np.interp``, numpy's
random generator seeded as the blocks document, and ``scipy.signal.lsim`` for the
shipped example diagram (diagrams/examples/signals.yaml).
"""

from __future__ import annotations

import warnings
from fractions import Fraction

import numpy as np
import pytest
from scipy import signal

from simwire.block import registry
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError, SimwireWarning
from simwire.testing import batched as batch, make_block, out

from conftest import DIAGRAMS, load_text, run_both_engines

NEW_TYPES = ["source.clock", "source.chirp", "source.repeating_sequence", "source.piecewise_linear",
             "source.random", "sink.terminator"]
MINIMAL = {"source.piecewise_linear": {"times": [0, 1], "values": [0, 1]},
           "source.random": {"sample_time": 0.1}}
EXAMPLE = DIAGRAMS / "examples" / "signals.yaml"


def value(blk, t, x=None):
    return out(blk, t, x, [])[0]


# ----------------------------------------------------------------------------- contract
@pytest.mark.parametrize("type_name", NEW_TYPES)
def test_unknown_parameter_is_refused_by_name(type_name):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, {**MINIMAL.get(type_name, {}), "frequencyy": 2})
    assert "unknown parameter 'frequencyy'" in str(info.value) and type_name in str(info.value)


@pytest.mark.parametrize("type_name", NEW_TYPES)
def test_parameters_and_ports_are_documented(type_name):
    cls = registry()[type_name]
    assert cls.summary() and "Simulink" in cls.summary()
    assert all(prm.doc for prm in cls.params), [prm.name for prm in cls.params if not prm.doc]
    assert all(port.doc for port in cls.inputs + cls.output_ports)


# ----------------------------------------------------------------------------- clock
def test_clock_is_the_time():
    blk = make_block("source.clock")
    for t in [0.0, 1e-3, 0.1 + 0.2, 12345.678]:
        y = value(blk, t)
        assert y.shape == (1, 1) and y[0, 0] == t
    assert blk.port("out", "out").unit == "s"


# ----------------------------------------------------------------------------- chirp
def test_chirp_is_scipys_linear_chirp_as_a_sine():
    f0, f1, T, A, phase, bias = 0.5, 7.0, 3.0, 1.7, 0.4, -0.25
    blk = make_block("source.chirp", {"f0": f0, "f1": f1, "target_time": T, "amplitude": A,
                                      "phase": phase, "bias": bias})
    t = np.linspace(0.0, 5.0, 1001)   # past the target time too: the sweep goes on
    got = np.array([value(blk, float(ti))[0, 0] for ti in t])
    # scipy's chirp is cos(2 pi (f0 t + (f1 - f0) t^2 / (2 T)) + phi); sin(a) = cos(a - 90 deg)
    expected = bias + A * signal.chirp(t, f0, T, f1, method="linear", phi=np.degrees(phase) - 90.0)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-11)


def test_chirp_instantaneous_frequency_reaches_f1_at_the_target_time():
    f0, f1, T = 1.0, 11.0, 2.0
    blk = make_block("source.chirp", {"f0": f0, "f1": f1, "target_time": T})
    # zero crossings of sin(phi): phi = k pi, so the half-period near t is 1/(2 f(t))
    t = np.linspace(T - 0.05, T + 0.05, 100001)
    y = np.concatenate([value(blk, float(ti))[0] for ti in t])
    crossings = t[1:][np.diff(np.sign(y)) != 0]
    half_periods = np.diff(crossings)
    mid = 0.5 * (crossings[1:] + crossings[:-1])
    f_measured = np.interp(T, mid, 0.5 / half_periods)
    assert abs(f_measured - f1) < 1e-3 * f1


def test_chirp_vector_and_batched_members():
    blk = make_block("source.chirp", {"f0": [1.0, 2.0], "f1": 5.0, "target_time": 1.0, "amplitude": [1.0, 0.5]})
    t = 0.37
    y = value(blk, t)
    phi = 2 * np.pi * (np.array([1.0, 2.0]) * t + (5.0 - np.array([1.0, 2.0])) * t**2 / 2.0)
    np.testing.assert_allclose(y[0], np.array([1.0, 0.5]) * np.sin(phi), atol=1e-14)
    blk = batch(make_block("source.chirp", {"f0": 1.0, "f1": 5.0, "target_time": 1.0}, batch=3),
                target_time=[1.0, 2.0, 0.5], f1=[5.0, 3.0, 9.0])
    y = value(blk, t)
    assert y.shape == (3, 1)
    for b, (T, f1) in enumerate([(1.0, 5.0), (2.0, 3.0), (0.5, 9.0)]):
        assert abs(y[b, 0] - np.sin(2 * np.pi * (t + (f1 - 1.0) * t**2 / (2 * T)))) < 1e-14


# ----------------------------------------------------------------------------- piecewise linear
def test_piecewise_linear_interpolates_and_holds_the_ends():
    times, values = [0.5, 1.0, 2.5, 4.0], [1.0, -2.0, 3.0, 0.5]
    blk = make_block("source.piecewise_linear", {"times": times, "values": values})
    for t in np.linspace(-1.0, 6.0, 701):
        assert abs(value(blk, float(t))[0, 0] - np.interp(t, times, values)) < 1e-13, t


def test_piecewise_linear_repeated_time_is_a_step():
    blk = make_block("source.piecewise_linear", {"times": [0, 1, 1, 2], "values": [0, 1, 3, 2]})
    assert abs(value(blk, 1 - 1e-6)[0, 0] - (1 - 1e-6)) < 1e-12      # the left branch, towards 1
    assert value(blk, 1.0)[0, 0] == 3.0                              # the step's value from its time on
    assert abs(value(blk, 1.5)[0, 0] - 2.5) < 1e-15
    assert value(blk, 7.0)[0, 0] == 2.0


@pytest.mark.parametrize("den", [3, 7, 30, 69.9])
def test_piecewise_linear_step_on_grid_times(den):
    """Grid times ``k*h`` equal to the step time in exact arithmetic see the new value,
    also those that fall an ulp short of it in floating point."""
    h = Fraction(1) / Fraction(str(den))
    short = 0
    for k in range(1, 200):
        when = float(k * h)
        blk = make_block("source.piecewise_linear", {"times": [0, when, when, when + 1], "values": [0, 0, 1, 1]})
        short += k * float(h) < when
        assert value(blk, k * float(h))[0, 0] == 1.0, k
        assert value(blk, (k - 1) * float(h))[0, 0] == 0.0, k
    assert short  # the tolerance was needed for some k


def test_piecewise_linear_batched_equals_member_blocks():
    members = [([0.0, 0.2, 0.2, 1.0], [0.0, 1.0, -1.0, 2.0]), ([0.1, 0.3, 0.6, 0.9], [1.0, 0.0, 0.5, 0.5]),
               ([0.0, 0.5, 0.7, 0.7], [2.0, 1.0, 0.0, 3.0])]
    blk = batch(make_block("source.piecewise_linear", {"times": members[0][0], "values": members[0][1]}, batch=3),
                times=[m[0] for m in members], values=[m[1] for m in members])
    for t in np.linspace(-0.1, 1.2, 27):
        y = value(blk, float(t))
        assert y.shape == (3, 1)
        for b, (times, values) in enumerate(members):
            single = make_block("source.piecewise_linear", {"times": times, "values": values})
            assert y[b, 0] == value(single, float(t))[0, 0]


def test_piecewise_linear_rows_are_signals_side_by_side():
    """``values`` as rows: one signal per row over the one ``times``, each np.interp."""
    times = [0.5, 1.0, 2.5, 4.0]
    rows = [[1.0, -2.0, 3.0, 0.5], [0.0, 0.0, 1.0, 1.0], [-1.0, 4.0, 2.0, 2.0]]
    blk = make_block("source.piecewise_linear", {"times": times, "values": rows})
    assert blk.out_widths == {"out": 3}
    for t in np.linspace(-1.0, 6.0, 701):
        y = value(blk, float(t))
        assert y.shape == (1, 3)
        for j, values in enumerate(rows):
            assert abs(y[0, j] - np.interp(t, times, values)) < 1e-13, (t, j)


def test_piecewise_linear_rows_step_per_signal():
    blk = make_block("source.piecewise_linear", {"times": [0, 1, 1, 2], "values": [[0, 1, 3, 2], [5, 4, 4, 0]]})
    assert abs(value(blk, 1 - 1e-6)[0, 0] - (1 - 1e-6)) < 1e-12      # the left branch, towards 1
    assert value(blk, 1.0).tolist() == [[3.0, 4.0]]                  # the step's values from its time on
    np.testing.assert_allclose(value(blk, 1.5), [[2.5, 2.0]], rtol=0, atol=1e-15)
    assert value(blk, 7.0).tolist() == [[2.0, 0.0]]


def test_piecewise_linear_one_row_is_the_plain_form():
    times, values = [0.0, 0.2, 0.2, 1.0], [0.0, 1.0, -1.0, 2.0]
    plain = make_block("source.piecewise_linear", {"times": times, "values": values})
    one = make_block("source.piecewise_linear", {"times": times, "values": [values]})
    assert one.out_widths == plain.out_widths == {"out": 1}
    c_one, c_plain = one.native(one.p, 1), plain.native(plain.p, 1)
    assert c_one.outputs == c_plain.outputs and np.array_equal(c_one.params, c_plain.params)
    for t in np.linspace(-0.1, 1.2, 27):
        assert value(one, float(t)).tolist() == value(plain, float(t)).tolist()


def test_piecewise_linear_batched_rows_equal_member_blocks():
    members = [([0.0, 0.2, 0.2, 1.0], [[0.0, 1.0, -1.0, 2.0], [1.0, 1.0, 0.0, 0.0]]),
               ([0.1, 0.3, 0.6, 0.9], [[1.0, 0.0, 0.5, 0.5], [2.0, 3.0, 4.0, 5.0]])]
    blk = batch(make_block("source.piecewise_linear", {"times": members[0][0], "values": members[0][1]}, batch=2),
                times=[m[0] for m in members], values=[m[1] for m in members])
    for t in np.linspace(-0.1, 1.2, 27):
        y = value(blk, float(t))
        assert y.shape == (2, 2)
        for b, (times, values) in enumerate(members):
            single = make_block("source.piecewise_linear", {"times": times, "values": values})
            assert y[b].tolist() == value(single, float(t))[0].tolist()


def test_piecewise_linear_batched_rows_must_keep_the_width():
    blk = make_block("source.piecewise_linear", {"times": [0, 1], "values": [[0, 1], [1, 0]]}, batch=2)
    with pytest.raises(DiagramError, match="batched values give 3 signals"):
        batch(blk, values=[[[0, 1], [1, 0], [2, 2]], [[0, 1], [1, 0], [2, 2]]])


ROWS_RUN = """\
name: rows
time: {stop: 0.3, step: 1.0e-3}
blocks:
  pw:  {type: source.piecewise_linear, times: [0.01, 0.05, 0.1005, 0.1005, 0.2],
        values: [[0.5, 1.0, -0.5, 2.0, 0.0], [0.0, 1.0, 1.0, 3.0, -1.0]]}
  rs:  {type: source.repeating_sequence, times: [0.0, 0.02, 0.02, 0.0705],
        values: [[0.0, 1.0, -0.5, 0.3], [1.0, 0.0, 2.0, 2.0], [0.0, 0.0, 1.0, -1.0]]}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - pw.out -> [i.in, rec.pw]
  - rs.out -> rec.rs
  - i.out -> rec.i
"""


def test_rows_in_a_run_agree_in_both_engines_and_with_interp(tmp_path):
    py, nat = run_both_engines(load_text(tmp_path, ROWS_RUN))
    for name in ("rec.pw", "rec.rs", "rec.i"):
        np.testing.assert_allclose(py.signal(name), nat.signal(name), rtol=0, atol=1e-12)
    pw, rs = nat.signal("rec.pw"), nat.signal("rec.rs")
    assert pw.shape[-1] == 2 and rs.shape[-1] == 3
    t = nat.time
    away = np.abs(t - 0.1005) > 1e-9                       # np.interp has no side at the step
    for j, values in enumerate([[0.5, 1.0, -0.5, 2.0, 0.0], [0.0, 1.0, 1.0, 3.0, -1.0]]):
        expected = np.interp(t, [0.01, 0.05, 0.1005, 0.1005, 0.2], values)
        np.testing.assert_allclose(pw.reshape(len(t), -1)[away, j], expected[away], rtol=0, atol=1e-12)
    s = np.mod(t, 0.0705)
    away = (np.abs(s - 0.02) > 1e-9) & (np.abs(s - 0.0705) > 1e-9) & (s > 1e-9)
    for j, values in enumerate([[0.0, 1.0, -0.5, 0.3], [1.0, 0.0, 2.0, 2.0], [0.0, 0.0, 1.0, -1.0]]):
        expected = np.interp(s, [0.0, 0.02, 0.02, 0.0705], values)
        np.testing.assert_allclose(rs.reshape(len(t), -1)[away, j], expected[away], rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- repeating sequence
def test_repeating_sequence_is_periodic_interp():
    times, values = [0.0, 0.3, 1.0, 2.5], [1.0, -1.0, 2.0, 0.0]
    blk = make_block("source.repeating_sequence", {"times": times, "values": values})
    for t in np.linspace(-3.0, 12.0, 1501):
        expected = np.interp(np.mod(t, 2.5), times, values)
        assert abs(value(blk, float(t))[0, 0] - expected) < 1e-12, t


def test_repeating_sequence_sawtooth_wraps_on_grid_times():
    """Simulink's sawtooth ``times [0 2], values [0 2]``: each period boundary reached on
    the grid (``k*h`` in floating point) starts at 0, not at the period's end value."""
    blk = make_block("source.repeating_sequence", {"times": [0, 0.1], "values": [0, 0.1]})
    h = 0.01
    for k in range(0, 500):
        t = k * h
        expected = float((Fraction(k) / 100) % Fraction(1, 10))
        assert abs(value(blk, t)[0, 0] - expected) < 1e-12, k


def test_repeating_sequence_step_and_batched_period():
    blk = make_block("source.repeating_sequence", {"times": [0, 1, 1, 2], "values": [0, 1, -1, 0]})
    assert value(blk, 3.0)[0, 0] == -1.0 and abs(value(blk, 2.5)[0, 0] - 0.5) < 1e-15
    blk = batch(make_block("source.repeating_sequence", {}, batch=2), times=[[0.0, 1.0], [0.0, 4.0]])
    np.testing.assert_allclose(value(blk, 1.5)[:, 0], [0.5, 1.5 / 4.0], atol=1e-15)


# ----------------------------------------------------------------------------- compile errors
@pytest.mark.parametrize("type_name, params, says", [
    ("source.piecewise_linear", {"times": [0, 2, 1], "values": [0, 1, 2]}, "times must not decrease"),
    ("source.piecewise_linear", {"times": [0, 1, 1, 1], "values": [0, 1, 2, 3]}, "three times"),
    ("source.piecewise_linear", {"times": [0, 1], "values": [0, 1, 2]}, "one value per time"),
    ("source.piecewise_linear", {"times": [0], "values": [0]}, "at least two"),
    ("source.piecewise_linear", {"times": [0, "inf"], "values": [0, 1]}, "finite"),
    ("source.piecewise_linear", {"times": [0, 1], "values": [[0, 1], [0, 1, 2]]}, "values"),
    ("source.piecewise_linear", {"times": [0, 1, 2], "values": [[0, 1], [1, 2]]}, "each row of values has 2"),
    ("source.piecewise_linear", {"times": [0, 1], "values": [[[0, 1]]]}, "a list or a list of rows"),
    ("source.repeating_sequence", {"times": [0, 1], "values": [[0, 1, 2], [1, 2, 3]]}, "one value per time"),
    ("source.repeating_sequence", {"times": [0.5, 1.0], "values": [0, 1]}, "times must start at 0"),
    ("source.repeating_sequence", {"times": [0, 0], "values": [0, 1]}, "period) must be positive"),
    ("source.repeating_sequence", {"times": [0, 1, 0.5], "values": [0, 1, 2]}, "times must not decrease"),
    ("source.chirp", {"target_time": 0}, "target_time must be positive"),
    ("source.chirp", {"f0": [1, 2], "amplitude": [1, 2, 3]}, "lengths disagree"),
    ("source.random", {"sample_time": 0.1, "distribution": "uniform", "minimum": 1, "maximum": 1},
     "maximum must exceed minimum"),
    ("source.random", {"sample_time": 0.1, "variance": -1}, "variance must not be negative"),
    ("source.random", {"sample_time": 0.1, "seed": -2}, "seed must be a non-negative"),
    ("source.random", {"sample_time": 0}, "sample_time must be positive"),
    ("source.random", {"sample_time": 0.1, "distribution": "cauchy"}, "expected one of normal, uniform"),
])
def test_bad_parameters_are_refused(type_name, params, says):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, params)
    assert says in str(info.value)


def test_compile_error_names_block_and_parameter(tmp_path):
    text = """\
name: bad
time: {stop: 0.1, step: 0.01}
blocks:
  profile: {type: source.piecewise_linear, times: [0, 0.5, 0.2], values: [0, 1, 2]}
  rec: {type: sink.recorder}
connect:
  - profile.out -> rec.p
"""
    with pytest.raises(DiagramError) as info:
        compile_model(load_text(tmp_path, text))
    message = str(info.value)
    assert "profile" in message and "times" in message and "0.2 s follows 0.5 s" in message


def test_batched_times_are_checked_per_member(tmp_path):
    blk = make_block("source.piecewise_linear", {"times": [0, 1], "values": [0, 1]}, batch=2)
    with pytest.raises(DiagramError, match="times must not decrease"):
        batch(blk, times=[[0, 1], [1, 0]])


# ----------------------------------------------------------------------------- random
def _stream(seed, member, n, width, draw):
    """Samples 0 .. n-1 of one member as the docstring of source.random says (n <= 4096)."""
    rng = np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(member, 0)))
    return (rng.standard_normal if draw == "normal" else rng.random)((4096, width))[:n]


def _samples(blk, n):
    return np.stack([value(blk, 0.0, np.array([[float(k)]])) for k in range(n)], axis=1)  # (B, n, w)


def test_uniform_random_is_the_documented_sequence():
    blk = make_block("source.random", {"sample_time": 0.01, "distribution": "uniform",
                                       "minimum": [-1.0, 2.0], "maximum": [3.0, 2.5], "seed": 17})
    got = _samples(blk, 50)[0]
    v = _stream(17, 0, 50, 2, "uniform")
    np.testing.assert_array_equal(got, np.array([-1.0, 2.0]) + np.array([4.0, 0.5]) * v)


def test_normal_random_is_the_documented_sequence_and_crosses_chunks():
    blk = make_block("source.random", {"sample_time": 0.01, "mean": 0.5, "variance": 4.0, "seed": 5})
    got = _samples(blk, 20)[0, :, 0]
    np.testing.assert_array_equal(got, 0.5 + 2.0 * _stream(5, 0, 20, 1, "normal")[:, 0])
    # sample 4096 + 3 is row 3 of the member's second chunk
    second = np.random.default_rng(np.random.SeedSequence(entropy=5, spawn_key=(0, 1))).standard_normal((4096, 1))
    assert value(blk, 0.0, np.array([[4099.0]]))[0, 0] == 0.5 + 2.0 * second[3, 0]


@pytest.mark.parametrize("distribution, params, mean, var", [
    ("normal", {"mean": -1.5, "variance": 0.25}, -1.5, 0.25),
    ("uniform", {"minimum": 2.0, "maximum": 5.0}, 3.5, 9.0 / 12.0),
])
def test_random_statistics(distribution, params, mean, var):
    n = 4096
    blk = make_block("source.random", {"sample_time": 0.01, "distribution": distribution, "seed": 99, **params})
    z = _samples(blk, n)[0, :, 0]
    # 5 standard errors of the mean and of the variance (normal: 2 var^2 / n; uniform: 0.8 var^2 / n)
    assert abs(z.mean() - mean) < 5 * np.sqrt(var / n)
    assert abs(z.var() - var) < 5 * np.sqrt(2 * var**2 / n)
    if distribution == "uniform":
        assert z.min() >= 2.0 and z.max() < 5.0


def test_random_members_and_seeds():
    base = {"sample_time": 0.01, "distribution": "uniform", "seed": 8}
    own = _samples(make_block("source.random", base, batch=3), 30)
    assert own.shape == (3, 30, 1)
    for b in range(3):
        np.testing.assert_array_equal(own[b], -1.0 + 2.0 * _stream(8, b, 30, 1, "uniform"))
    common = _samples(make_block("source.random", {**base, "per_member": False}, batch=3), 30)
    assert np.array_equal(common[0], common[2]) and np.array_equal(common[0], own[0])
    seeded = _samples(batch(make_block("source.random", base, batch=2), seed=[8, 21]), 30)
    np.testing.assert_array_equal(seeded[1], -1.0 + 2.0 * _stream(21, 0, 30, 1, "uniform"))
    np.testing.assert_array_equal(seeded[0], own[0])


RANDOM_RUN = """\
name: random
time: {stop: 0.2, step: 1e-3, solver: rk4}
blocks:
  b:   {type: source.random, sample_time: 4e-3, mean: [0.0, 1.0], variance: [1.0, 0.01], seed: 12}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - b.out -> [i.in, rec.r]
  - i.out -> rec.i
"""


def test_random_in_a_run_holds_the_samples_in_both_engines(tmp_path):
    from simwire.compiler import Batch
    d = load_text(tmp_path, RANDOM_RUN)
    py, nat = run_both_engines(d, batch=Batch(size=2, values={"b.variance": [[1.0, 0.01], [4.0, 9.0]]}))
    r = nat.signal("rec.r")                                 # (time, member, element)
    k = np.round(nat.time / 1e-3).astype(int) // 4          # the hit at j * 4e-3 takes sample j
    for b, var in enumerate([[1.0, 0.01], [4.0, 9.0]]):
        z = _stream(12, b, int(k.max()) + 1, 2, "normal")
        np.testing.assert_allclose(r[:, b, :], np.array([0.0, 1.0]) + np.sqrt(var) * z[k], rtol=0, atol=1e-15)
    np.testing.assert_allclose(py.signal("rec.i"), nat.signal("rec.i"), rtol=0, atol=1e-12)


def test_source_noise_is_simulinks_band_limited_white_noise():
    """Band-Limited White Noise: sqrt(power / Ts) * N(0, 1), held over Ts -- source.noise."""
    blk = make_block("source.noise", {"sample_time": 0.02, "power": 0.5, "seed": 4})
    z = np.random.default_rng(np.random.SeedSequence(entropy=4, spawn_key=(0, 0))).standard_normal((4096, 1))
    got = _samples(blk, 10)[0, :, 0]
    np.testing.assert_array_equal(got, np.sqrt(0.5 / 0.02) * z[:10, 0])
    assert "source.bandlimited_noise" not in registry()


# ----------------------------------------------------------------------------- terminator
UNUSED = """\
name: unused
time: {stop: 0.01, step: 1e-3}
blocks:
  s:   {type: source.sine}
  c:   {type: source.constant, value: [1.0, 2.0, 3.0]}
  rec: {type: sink.recorder}
%s
connect:
  - c.out -> rec.c
%s
"""


def test_terminator_silences_the_unused_output_warning(tmp_path):
    open_ = load_text(tmp_path, UNUSED % ("", ""))
    with pytest.warns(SimwireWarning, match="'out' drives nothing"):
        compile_model(open_)
    ended = load_text(tmp_path, UNUSED % ("  end: {type: sink.terminator}\n  end2: {type: sink.terminator}",
                                          "  - s.out -> end.in\n  - c.out -> end2.in"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = compile_model(ended)          # any width: the 3-wide constant too
    assert model.warnings == []
    result = model.run()
    assert result.names == ["rec.c"] and np.all(result["rec.c"] == [1.0, 2.0, 3.0])


def test_open_terminator_is_warned_about(tmp_path):
    # as Simulink's unconnected-input diagnostic: a warning, not an error
    d = load_text(tmp_path, UNUSED % ("  end: {type: sink.terminator}", "  - s.out -> rec.s"))
    with pytest.warns(SimwireWarning, match="in open"):
        compile_model(d)


# ----------------------------------------------------------------------------- the example
def test_example_chirp_response_matches_lsim():
    d = load_diagram(EXAMPLE)
    with warnings.catch_warnings():
        warnings.simplefilter("error")        # every output is used or terminated
        result = compile_model(d).run()
    t = result.time
    np.testing.assert_array_equal(result["rec.t"], t)
    u = signal.chirp(t, 0.1, 20.0, 3.0, method="linear", phi=-90.0)
    np.testing.assert_allclose(result["rec.u"], u, rtol=0, atol=1e-11)
    wn, zeta = 2 * np.pi, 0.1
    plant = signal.lti([wn**2], [1.0, 2 * zeta * wn, wn**2])
    # lsim holds the input linear between samples: finer samples make that error negligible
    fine = np.linspace(0.0, 20.0, 20 * 20000 + 1)
    _, y, _ = signal.lsim(plant, signal.chirp(fine, 0.1, 20.0, 3.0, method="linear", phi=-90.0), fine)
    expected = np.interp(t, fine, y)
    assert np.max(np.abs(result["rec.y"] - expected)) < 1e-5 * np.max(np.abs(expected))
    # a frequency response: the envelope peaks as the sweep passes the resonance (1 Hz),
    # a little later (the plant's build-up lags a sweep of 0.145 Hz/s)
    f_inst = 0.1 + (3.0 - 0.1) * t / 20.0
    assert 1.0 < f_inst[np.argmax(np.abs(result["rec.y"]))] < 1.3
    assert np.max(np.abs(result["rec.y"])) > 3.0
