"""The Discontinuities library (simwire.blocks.discontinuities): values against
independent expectations (closed forms for the static maps, literal sequences worked out
by hand from Simulink's documented behaviour, and plain loops applying each documented
rule step by step to the recorded input of a run), the compile errors, batches, both
engines, and the shipped example (diagrams/examples/discontinuities.yaml) against a
hand-written RK4 loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import simwire
from simwire.cbuild import find_compiler
from simwire.compiler import Batch, compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError
from simwire.testing import batched, make_block, out

from conftest import DIAGRAMS, assert_same_results, load_text, rk4_step, run_both_engines

STATIC = ["math.quantizer", "math.coulomb_friction"]
DISCRETE = ["discontinuity.relay", "discontinuity.rate_limiter", "discontinuity.backlash",
            "discontinuity.hit_crossing"]
EXAMPLE = DIAGRAMS / "examples" / "discontinuities.yaml"
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def run_batch(diagram, values):
    """The Python master's run of ``diagram`` over a 3-member batch of ``values``."""
    return compile_model(diagram, engine="python", batch=Batch(size=3, values=values)).run()


def drive(blk, inputs, times=None, port=0):
    """The block's own outputs and updates at hits ``0, 1, ...`` (times ``0.1 k`` unless
    given), as the master calls them: the output from the input and the state, then the
    update from the same; output ``port`` (its index), ``(hits, rows, width)``."""
    u = [np.atleast_2d(np.asarray(v, dtype=float)) for v in inputs]
    x = np.array(np.broadcast_to(blk.initial_state(blk.p, 1), (max(r.shape[0] for r in u), blk.n_states)))
    ys = []
    for k, uk in enumerate(u):
        t = 0.1 * k if times is None else times[k]
        ys.append(np.asarray(blk.outputs(t, x, [uk], blk.p)[port], dtype=float))
        x = blk.update(t, x, [uk], blk.p)
    return np.array(ys)


# ----------------------------------------------------------------------------- generic
@pytest.mark.parametrize("type_name", STATIC + DISCRETE)
def test_unknown_parameter_is_refused_and_named(type_name):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, {"no_such_key": 1})
    assert "no_such_key" in str(info.value) and type_name in str(info.value)


@pytest.mark.parametrize("type_name", STATIC + DISCRETE)
def test_documented_and_direct_feedthrough(type_name):
    blk = make_block(type_name)
    assert type(blk).summary() and all(p.doc for p in blk.params)
    assert blk.kind == ("static" if type_name in STATIC else "discrete")
    assert (blk.n_states == 0) == (type_name in STATIC)
    assert all(ins == {"in"} for ins in blk.feeds().values())
    assert blk.output_names() == {"discontinuity.relay": ["out", "time", "count"],
                                  "discontinuity.hit_crossing": ["out", "time", "count"]}.get(type_name, ["out"])
    if type_name in DISCRETE:   # the master step unless told (as linear.memory)
        assert blk.p.sample_time is None and blk.p.offset == 0


@pytest.mark.parametrize("type_name, values, name, words", [
    ("math.quantizer", {"interval": 0.0}, "interval", "positive"),
    ("math.quantizer", {"interval": [0.5, -1.0]}, "interval", "positive"),
    ("discontinuity.relay", {"switch_on": 0.2, "switch_off": 0.3}, "switch_off", "above switch_on"),
    ("discontinuity.rate_limiter", {"rising": 1.0, "falling": 2.0}, "falling", "above rising"),
    ("discontinuity.backlash", {"width": -0.1}, "width", "negative"),
    ("discontinuity.hit_crossing", {"no_crossing": float("inf")}, "no_crossing", "finite"),
    ("discontinuity.relay", {"no_crossing": float("-inf")}, "no_crossing", "finite"),
])
def test_inconsistent_parameters_are_compile_errors_naming_block_and_parameter(type_name, values, name, words):
    with pytest.raises(DiagramError) as info:
        make_block(type_name, values, name="gear")
    text = str(info.value)
    assert "gear" in text and f"'{name}'" in text and words in text and type_name in text


@pytest.mark.parametrize("type_name, key", [("discontinuity.relay", "switch_off"),
                                            ("discontinuity.rate_limiter", "falling"),
                                            ("math.quantizer", "interval")])
def test_a_batch_member_breaking_a_rule_is_refused_too(type_name, key):
    blk = make_block(type_name, name="m")
    bad = {"switch_off": [-1.0, 0.6, 0.0], "falling": [-1.0, 1.5, 0.0], "interval": [0.1, 0.0, 1.0]}[key]
    with pytest.raises(DiagramError) as info:
        batched(blk, **{key: bad})
    assert f"'{key}'" in str(info.value) and "m" in str(info.value)


def test_vector_parameters_must_fit_the_input_width():
    with pytest.raises(DiagramError) as info:
        make_block("discontinuity.relay", {"switch_on": [1.0, 2.0]}, in_widths={"in": 3})
    assert "width mismatch" in str(info.value) and "3 wide" in str(info.value)


def test_a_direction_outside_the_choices_is_refused():
    with pytest.raises(DiagramError) as info:
        make_block("discontinuity.hit_crossing", {"direction": "up"})
    assert "direction" in str(info.value) and "rising" in str(info.value)


# ----------------------------------------------------------------------------- quantizer
def test_quantizer_is_q_times_round_half_away_from_zero():
    q = 0.5
    u = [0.25, -0.25, 0.75, -0.75, 0.2, -0.74, 1.0, 0.0, 3.1]
    blk = make_block("math.quantizer", {"interval": q}, in_widths={"in": len(u)})
    # by hand: halves go away from zero (Simulink's round), not to the even neighbour
    expected = [0.5, -0.5, 1.0, -1.0, 0.0, -0.5, 1.0, 0.0, 3.0]
    np.testing.assert_array_equal(out(blk, 0.0, None, [u])[0][0], expected)
    assert not np.array_equal(q * np.round(np.array(u) / q), expected)   # numpy's round differs


def test_quantizer_closed_form_on_a_grid_and_the_largest_double_below_a_half():
    u = np.linspace(-3.0, 3.0, 601)
    q = 0.3
    blk = make_block("math.quantizer", {"interval": q}, in_widths={"in": u.size})
    y = out(blk, 0.0, None, [u])[0][0]
    ratio = u / q
    expected = [q * math.copysign(math.floor(abs(r) + 0.5), r) for r in ratio]
    np.testing.assert_array_equal(y, expected)
    assert np.all(np.abs(y - u) <= q / 2 + 1e-12) and len(np.unique(y)) == 21
    # floor(v + 0.5) would give 1 here: the half test is exact
    assert out(make_block("math.quantizer", {"interval": 1.0}), 0.0, None, [[0.49999999999999994]])[0][0, 0] == 0.0


def test_quantizer_interval_per_element_and_per_member():
    blk = make_block("math.quantizer", {"interval": [0.1, 1.0]}, in_widths={"in": 2})
    np.testing.assert_allclose(out(blk, 0.0, None, [[0.237, 2.6]])[0], [[0.2, 3.0]], rtol=1e-15)
    batched(blk, interval=[[0.1, 1.0], [0.5, 2.0], [1.0, 0.25]])
    np.testing.assert_allclose(out(blk, 0.0, None, [[0.237, 2.6]])[0],
                               [[0.2, 3.0], [0.0, 2.0], [0.0, 2.5]], rtol=1e-15)


# ----------------------------------------------------------------------------- friction
def test_coulomb_friction_closed_form_and_zero_at_zero():
    u = np.array([-2.0, -0.5, -1e-300, 0.0, 1e-300, 0.5, 2.0])
    blk = make_block("math.coulomb_friction", {"offset": 0.3, "gain": 2.0}, in_widths={"in": u.size})
    expected = [-(0.3 + 4.0), -(0.3 + 1.0), -0.3, 0.0, 0.3, 0.3 + 1.0, 0.3 + 4.0]
    np.testing.assert_allclose(out(blk, 0.0, None, [u])[0][0], expected, rtol=1e-15, atol=0)
    assert out(blk, 0.0, None, [[np.nan] * u.size])[0].dtype == float


def test_coulomb_friction_per_member():
    blk = batched(make_block("math.coulomb_friction", {"offset": [1.0, 0.0]}, in_widths={"in": 2}),
                  gain=[0.0, 1.0, 3.0])
    np.testing.assert_allclose(out(blk, 0.0, None, [[-2.0, 1.5]])[0],
                               [[-1.0, 0.0], [-3.0, 1.5], [-7.0, 4.5]], rtol=1e-15)


# ----------------------------------------------------------------------------- relay
def relay_by_hand(u, on, off, high, low):
    """Simulink's Relay: on once u >= on, off once u <= off, else as before; starts off."""
    state, ys = False, []
    for v in u:
        state = True if v >= on else (False if v <= off else state)
        ys.append(high if state else low)
    return np.array(ys)


def test_relay_a_literal_sequence():
    blk = make_block("discontinuity.relay", {"switch_on": 0.5, "switch_off": -0.5, "on_value": 3.0, "off_value": -1.0})
    u = [0.0, 0.4, 0.5, 0.0, -0.49, -0.5, 0.2, 0.49, 0.7, -2.0]
    # starts off; on at 0.5 (>=), stays on down to -0.49, off at -0.5 (<=), stays off up to 0.49
    expected = [-1, -1, 3, 3, 3, -1, -1, -1, 3, -1]
    np.testing.assert_array_equal(drive(blk, [[v] for v in u])[:, 0, 0], expected)


def test_relay_with_equal_points_switches_on_at_the_point():
    blk = make_block("discontinuity.relay", {"switch_on": 0.0, "switch_off": 0.0})
    np.testing.assert_array_equal(drive(blk, [[-1.0], [0.0], [-1e-9], [0.0], [1.0]])[:, 0, 0], [0, 1, 0, 1, 1])


RELAY_RUN = """\
name: relay
time: {stop: 1.0, step: 0.01, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: [1.0, 0.7], frequency: [9.0, 23.0], phase: 0.3}
  b:   {type: discontinuity.relay, switch_on: 0.4, switch_off: [-0.2, 0.1], on_value: 2.0, off_value: [-1.0, 0.5]%s}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> [i.in, rec.y]
  - i.out -> rec.i
"""


@pytest.mark.parametrize("every", [1, 4])
def test_relay_run_against_the_rule_at_each_hit_and_held_in_between(tmp_path, every):
    """The rule applied at hits (every master step, or every 4th from step 2) to the input
    recorded there; in between, and within the solver's stages, the output held: the
    integrator downstream then adds exactly ``h * y_k`` per step."""
    extra = "" if every == 1 else ", sample_time: 0.04, offset: 0.02"
    result = simwire.simulate(load_text(tmp_path, RELAY_RUN % extra))
    u, y, integral, h = result["rec.u"], result["rec.y"], result["rec.i"], 0.01
    for e, (off, low) in enumerate([(-0.2, -1.0), (0.1, 0.5)]):
        hits = np.arange(len(u)) if every == 1 else np.arange(2, len(u), every)
        expected = relay_by_hand(u[hits, e], 0.4, off, 2.0, low)
        np.testing.assert_array_equal(y[hits, e], expected)
        if every > 1:   # held: before the first hit the first step's output (off), then the last hit's
            held = np.concatenate([[low, low], np.repeat(expected, every)])[:len(u)]
            np.testing.assert_array_equal(y[:, e], held)
        assert set(expected) == {2.0, low}        # it did switch both ways
        np.testing.assert_allclose(np.diff(integral[:, e]), h * y[:-1, e], rtol=0, atol=1e-13)


def test_relay_batch_members_follow_their_own_points(tmp_path):
    d = load_text(tmp_path, RELAY_RUN % "")
    ons = [0.4, 0.15, 0.8]
    result = run_batch(d, {"b.switch_on": ons})
    for m, on in enumerate(ons):
        for e, (off, low) in enumerate([(-0.2, -1.0), (0.1, 0.5)]):
            u = result.signal("rec.u")[:, m, e]
            np.testing.assert_array_equal(result.signal("rec.y")[:, m, e], relay_by_hand(u, on, off, 2.0, low))
    assert np.ptp(result.signal("rec.y")[:, :, 0], axis=1).max() > 0     # the members differ


# ----------------------------------------------------------------------------- rate limiter
def rate_limited_by_hand(t, u, rising, falling, initial=None):
    """Simulink's Rate Limiter against the previous output: rate = (u - y_prev) / dt."""
    ys = []
    for k in range(len(u)):
        if k == 0:
            y = u[0] if initial is None else initial
        else:
            dt = t[k] - t[k - 1]
            rate = (u[k] - ys[-1]) / dt
            y = ys[-1] + rising * dt if rate > rising else (ys[-1] + falling * dt if rate < falling else u[k])
        ys.append(y)
    return np.array(ys)


def test_rate_limiter_a_literal_sequence():
    blk = make_block("discontinuity.rate_limiter", {"rising": 2.0, "falling": -5.0})
    # hits 0.1 s apart: rises at most 0.2, falls at most 0.5 per hit
    u = [1.0, 2.0, 1.3, 1.35, 0.0, 0.0, 0.2]
    expected = [1.0, 1.2, 1.3, 1.35, 0.85, 0.35, 0.2]
    np.testing.assert_allclose(drive(blk, [[v] for v in u])[:, 0, 0], expected, rtol=0, atol=1e-15)


def test_rate_limiter_starts_at_initial_when_given():
    blk = make_block("discontinuity.rate_limiter", {"rising": 1.0, "falling": -1.0, "initial": 0.5})
    np.testing.assert_allclose(drive(blk, [[3.0], [3.0], [3.0], [0.0]])[:, 0, 0], [0.5, 0.6, 0.7, 0.6], atol=1e-15)


RATE_RUN = """\
name: rate
time: {stop: 1.0, step: 0.005, solver: heun}
blocks:
  s:   {type: source.sine, amplitude: [1.0, 2.0], frequency: [7.0, 13.0], bias: [0.5, 0.0]}
  b:   {type: discontinuity.rate_limiter, rising: [3.0, 10.0], falling: [-1.5, -10.0]%s}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> [i.in, rec.y]
  - i.out -> rec.i
"""


@pytest.mark.parametrize("extra, initial, every", [("", None, 1), (", initial: [-1.0, 2.0]", [-1.0, 2.0], 1),
                                                   (", sample_time: 0.02, initial: 0.0", [0.0, 0.0], 4)])
def test_rate_limiter_run_against_the_rule(tmp_path, extra, initial, every):
    result = simwire.simulate(load_text(tmp_path, RATE_RUN % extra))
    t, u, y = result.time, result["rec.u"], result["rec.y"]
    hits = np.arange(0, len(t), every)
    for e, (rising, falling) in enumerate([(3.0, -1.5), (10.0, -10.0)]):
        expected = rate_limited_by_hand(t[hits], u[hits, e], rising, falling,
                                        None if initial is None else initial[e])
        np.testing.assert_allclose(y[hits, e], expected, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(y[:, e], np.repeat(y[hits, e], every)[:len(t)])   # held between hits
        slopes = np.diff(y[hits, e]) / np.diff(t[hits])
        assert slopes.max() <= rising * (1 + 1e-9) and slopes.min() >= falling * (1 + 1e-9)
        assert np.isclose(slopes.max(), rising) or np.isclose(slopes.min(), falling)   # it did limit
    if initial is None:
        np.testing.assert_array_equal(y[0], u[0])


# ----------------------------------------------------------------------------- backlash
def backlash_by_hand(u, width, initial):
    """Simulink's Backlash: the input drives a side of the deadband about the output."""
    y, ys = initial, []
    for v in u:
        if v - width / 2 > y:
            y = v - width / 2
        elif v + width / 2 < y:
            y = v + width / 2
        ys.append(y)
    return np.array(ys)


def test_backlash_a_literal_sequence():
    blk = make_block("discontinuity.backlash", {"width": 1.0, "initial": 0.0})
    u = [0.0, 0.3, 0.8, 1.0, 0.6, 0.2, -0.6, -0.6, 0.0]
    expected = [0.0, 0.0, 0.3, 0.5, 0.5, 0.5, -0.1, -0.1, -0.1]
    np.testing.assert_allclose(drive(blk, [[v] for v in u])[:, 0, 0], expected, rtol=0, atol=1e-15)


def test_backlash_of_width_zero_is_the_input_and_initial_outside_engages_at_once():
    blk = make_block("discontinuity.backlash", {"width": [0.0, 0.4], "initial": [0.0, 2.0]}, in_widths={"in": 2})
    y = drive(blk, [[0.7, 0.7], [-0.3, 0.5], [0.1, 0.85]])
    np.testing.assert_allclose(y[:, 0, :], [[0.7, 0.9], [-0.3, 0.7], [0.1, 0.7]], rtol=0, atol=1e-15)


BACKLASH_RUN = """\
name: backlash
time: {stop: 1.0, step: 0.01, solver: euler}
blocks:
  s:   {type: source.sine, amplitude: [1.0, 0.5], frequency: [6.0, 20.0], bias: [0.0, 0.2]}
  b:   {type: discontinuity.backlash, width: [0.5, 0.3], initial: [0.2, -0.4]}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> [i.in, rec.y]
  - i.out -> rec.i
"""


def test_backlash_run_against_the_rule_per_member(tmp_path):
    widths = [[0.5, 0.3], [0.0, 1.0], [1.2, 0.05]]
    result = run_batch(load_text(tmp_path, BACKLASH_RUN), {"b.width": widths})
    for m in range(3):
        for e, initial in enumerate([0.2, -0.4]):
            u, y = result.signal("rec.u")[:, m, e], result.signal("rec.y")[:, m, e]
            np.testing.assert_allclose(y, backlash_by_hand(u, widths[m][e], initial), rtol=0, atol=1e-12)
    y = result.signal("rec.y")[:, 0, 0]
    assert np.any(np.diff(y) == 0.0) and np.any(np.diff(y) != 0.0)   # both disengaged and driven


# ----------------------------------------------------------------------------- hit crossing
def crossings_by_hand(u, level, direction):
    ys = [0.0]
    for a, b in zip(u[:-1], u[1:]):
        up, down = a < level <= b, a > level >= b
        ys.append(float({"either": up or down, "rising": up, "falling": down}[direction]))
    return np.array(ys)


@pytest.mark.parametrize("direction, expected", [("either", [0, 1, 1, 0, 1, 0, 0, 1, 0]),
                                                 ("rising", [0, 0, 1, 0, 0, 0, 0, 1, 0]),
                                                 ("falling", [0, 1, 0, 0, 1, 0, 0, 0, 0])])
def test_hit_crossing_a_literal_sequence(direction, expected):
    blk = make_block("discontinuity.hit_crossing", {"level": 1.0, "direction": direction})
    # nothing at the first hit; 2.0 -> 0.5 falls through the level; reaching it from below
    # counts (0.5 -> 1.0), leaving it does not (1.0 -> 2.0)
    u = [2.0, 0.5, 1.0, 2.0, 0.0, 0.5, 0.5, 3.0, 1.5]
    np.testing.assert_array_equal(drive(blk, [[v] for v in u])[:, 0, 0], expected)


@pytest.mark.parametrize("direction", ["either", "rising", "falling"])
def test_hit_crossing_run_against_the_rule(tmp_path, direction):
    text = RELAY_RUN.replace("discontinuity.relay, switch_on: 0.4, switch_off: [-0.2, 0.1], on_value: 2.0, "
                             "off_value: [-1.0, 0.5]%s",
                             f"discontinuity.hit_crossing, level: [0.25, -0.1], direction: {direction}")
    result = simwire.simulate(load_text(tmp_path, text))
    u, y = result["rec.u"], result["rec.y"]
    for e, level in enumerate([0.25, -0.1]):
        expected = crossings_by_hand(u[:, e], level, direction)
        np.testing.assert_array_equal(y[:, e], expected)
        assert expected.sum() >= (3 if direction == "either" else 1)


# ----------------------------------------------------------------------------- event times
def located_by_hand(t0, u0, t1, u1, level):
    """The issue's formula: the crossing of ``level`` on the line through the two hits."""
    return t0 + (level - u0) / (u1 - u0) * (t1 - t0)


def interpolation_bound(A, w, t0, t1, phase=0.0):
    """The documented bound ``(h^2/8) max|u''| / min|u'|`` over ``[t0, t1]`` for
    ``u = A sin(w t + phase)`` (u' and u'' on a grid with both ends)."""
    tt = np.linspace(t0, t1, 2001)
    d1 = np.abs(A * w * np.cos(w * tt + phase))
    d2 = np.abs(A * w * w * np.sin(w * tt + phase))
    return (t1 - t0) ** 2 / 8 * d2.max() / d1.min()


@pytest.mark.parametrize("direction, times, counts", [
    ("either", [-5, 1 / 15, 0.2, 0.2, 0.35, 0.35, 0.35, 0.62, 0.62], [0, 1, 2, 2, 3, 3, 3, 4, 4]),
    ("rising", [-5, -5, 0.2, 0.2, 0.2, 0.2, 0.2, 0.62, 0.62], [0, 0, 1, 1, 1, 1, 1, 2, 2]),
    ("falling", [-5, 1 / 15, 1 / 15, 1 / 15, 0.35, 0.35, 0.35, 0.35, 0.35], [0, 1, 1, 1, 2, 2, 2, 2, 2])])
def test_hit_crossing_time_and_count_a_literal_sequence(direction, times, counts):
    """Hits 0.1 s apart, level 1: 2.0 -> 0.5 crosses at 2/3 of the way (t = 1/15), 0.5 ->
    1.0 reaches it at the hit (t = 0.2 exactly), 2.0 -> 0.0 at half way (0.35), 0.5 -> 3.0
    at a fifth (0.62); held in between, no_crossing (-5 here) before the first."""
    blk = make_block("discontinuity.hit_crossing", {"level": 1.0, "direction": direction, "no_crossing": -5.0})
    u = [2.0, 0.5, 1.0, 2.0, 0.0, 0.5, 0.5, 3.0, 1.5]
    t = drive(blk, [[v] for v in u], port=1)[:, 0, 0]
    np.testing.assert_allclose(t, times, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(drive(blk, [[v] for v in u], port=2)[:, 0, 0], counts)
    if direction != "falling":
        assert t[2] == 0.2          # the input reached the level at the hit: that hit's time, exactly
    # the count counts the hits the out port marks
    np.testing.assert_array_equal(np.cumsum(drive(blk, [[v] for v in u])[:, 0, 0]), counts)


def test_hit_crossing_leaving_the_level_is_no_crossing_and_divides_by_nothing():
    blk = make_block("discontinuity.hit_crossing", {"level": [1.0, 0.0]}, in_widths={"in": 2})
    # element 0 sits on the level (reached at hit 1), leaves it upward and comes back down
    # through it; element 1 stays at 0 = its level from the start: never a crossing
    u = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.5, 0.0], [0.5, 0.0]]
    times = drive(blk, u, port=1)[:, 0, :]
    np.testing.assert_allclose(times[:, 0], [-1.0, 0.1, 0.1, 0.1, 0.35], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(times[:, 1], -1.0)
    np.testing.assert_array_equal(drive(blk, u, port=2)[:, 0, :], [[0, 0], [1, 0], [1, 0], [1, 0], [2, 0]])
    assert np.all(np.isfinite(times))


RAMP_CROSSING = """\
name: ramp_crossing
time: {stop: 0.5, step: 0.01, solver: rk4}
blocks:
  s:   {type: source.ramp, slope: [2.0, -3.0], initial: [-0.3, 0.7]}
  b:   {type: discontinuity.hit_crossing, level: [0.25, -0.0137]%s}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> rec.hit
  - b.time -> rec.time
  - b.count -> rec.count
"""


@pytest.mark.parametrize("every", [1, 3])
def test_hit_crossing_time_of_a_ramp_is_exact(tmp_path, every):
    """A linear input between the hits: the located time is the crossing time itself
    (to rounding), though it lies between grid points, also with hits every 3rd step."""
    extra = "" if every == 1 else ", sample_time: 0.03, offset: 0.01"
    result = simwire.simulate(load_text(tmp_path, RAMP_CROSSING % extra))
    t, located, count = result.time, result["rec.time"], result["rec.count"]
    for e, (slope, initial, level) in enumerate([(2.0, -0.3, 0.25), (-3.0, 0.7, -0.0137)]):
        exact = (level - initial) / slope                        # 0.275 and 0.23790
        k = int(np.argmax(t >= exact))
        assert abs(t[k] - exact) > 1e-3 and abs(t[k - 1] - exact) > 1e-3   # between grid points
        seen = count[:, e] > 0
        np.testing.assert_array_equal(located[~seen, e], -1.0)
        np.testing.assert_allclose(located[seen, e], exact, rtol=0, atol=1e-12)
        assert count[-1, e] == 1 and result["rec.hit"][:, e].sum() == every   # out held over a hit's steps
        first = int(np.argmax(seen))           # seen at the first hit at or after the crossing
        assert exact <= t[first] < exact + every * 0.01 + 1e-12
        assert first < k + every


SINE_CROSSING = """\
name: sine_crossing
time: {stop: 3.0, step: 0.02, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: [1.0, 0.8], frequency: [7.0, 4.0]}
  b:   {type: discontinuity.hit_crossing, level: [0.3, -0.5], direction: %s}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> rec.hit
  - b.time -> rec.time
  - b.count -> rec.count
"""


@pytest.mark.parametrize("direction", ["either", "rising", "falling"])
def test_hit_crossing_time_of_a_sine_within_the_documented_bound(tmp_path, direction):
    """u = A sin(w t): rising crossings of L at (arcsin(L/A) + 2 pi n) / w, falling ones at
    (pi - arcsin(L/A) + 2 pi n) / w; each located within (h^2/8) max|u''| / min|u'| over its
    interval, far closer than the step; only the direction watched, each counted once."""
    result = simwire.simulate(load_text(tmp_path, SINE_CROSSING % direction))
    t, hit, located, count = result.time, result["rec.hit"], result["rec.time"], result["rec.count"]
    for e, (A, w, L) in enumerate([(1.0, 7.0, 0.3), (0.8, 4.0, -0.5)]):
        base = math.asin(L / A) / w
        n = np.arange(-1, 5)
        rising = base + 2 * math.pi * n / w
        falling = (math.pi - math.asin(L / A)) / w + 2 * math.pi * n / w
        analytic = {"either": np.concatenate([rising, falling]), "rising": rising, "falling": falling}[direction]
        analytic = np.sort(analytic[(analytic > t[0]) & (analytic <= t[-1])])
        rows = np.flatnonzero(hit[:, e])
        assert len(rows) == len(analytic) == count[-1, e] >= (4 if direction == "either" else 2)
        np.testing.assert_array_equal(count[:, e], np.cumsum(hit[:, e]))
        errors, bounds = [], []
        for row, exact in zip(rows, analytic):
            assert t[row - 1] < exact <= t[row]               # the hit closing its interval
            bound = interpolation_bound(A, w, t[row - 1], t[row])
            errors.append(abs(located[row, e] - exact))
            bounds.append(bound)
            assert errors[-1] <= bound, (row, errors[-1], bound)
            np.testing.assert_array_equal(located[row:, e][:np.argmax(np.append(hit[row + 1:, e], 1)) + 1],
                                          located[row, e])  # held until the next crossing
        assert max(errors) < 0.01 * 0.02                       # far inside the step
        assert max(np.array(errors) / np.array(bounds)) > 0.05  # and the bound is no loose one
        if direction != "falling" and base > 0:
            # the first crossing: arcsin(level/A)/w
            assert abs(located[rows[0], e] - base) <= bounds[0]
        # the direction: the input rises (falls) through each reported crossing
        slopes = np.sign(result["rec.u"][rows, e] - result["rec.u"][rows - 1, e])
        assert set(slopes) <= {"either": {1.0, -1.0}, "rising": {1.0}, "falling": {-1.0}}[direction]


def test_hit_crossing_time_error_falls_with_h_squared(tmp_path):
    """The crossing at 0.11 s of sin(5 t) sits at 1/3, 2/3, 1/3 of its interval for
    h = 0.015, 0.0075, 0.00375 (so that f (1 - f) is alike): the error falls by about 4
    per halving, as |u''/2u'| f (1 - f) h^2 (the next order, odd in f - 1/2, takes a few
    per cent off or on per halving: 16 over two, where f is the same), within the
    documented bound each time."""
    w, tc = 5.0, 0.11
    level = math.sin(w * tc)
    exact = math.asin(level) / w
    text = ("name: h2\ntime: {stop: 0.24, step: 0.03, solver: rk4}\nblocks:\n"
            f"  s:   {{type: source.sine, frequency: {w}}}\n"
            f"  b:   {{type: discontinuity.hit_crossing, level: {level!r}}}\n"
            "  rec: {type: sink.recorder}\nconnect:\n  - s.out -> b.in\n  - b.time -> rec.time\n")
    errors = []
    for h in (0.015, 0.0075, 0.00375):
        result = simwire.simulate(load_text(tmp_path, text.replace("step: 0.03", f"step: {h}")))
        located = result["rec.time"][-1]
        k = int(np.argmax(result.time >= exact))
        f = (exact - result.time[k - 1]) / h
        assert abs(f * (1 - f) - 2 / 9) < 1e-6
        leading = w * math.tan(w * exact) / 2 * f * (1 - f) * h * h   # |u''/(2u')| f (1-f) h^2
        assert abs(located - exact) <= interpolation_bound(1.0, w, result.time[k - 1], result.time[k])
        assert located > exact                                # u concave: the chord reaches it late
        np.testing.assert_allclose(located - exact, leading, rtol=0.05)
        errors.append(located - exact)
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.05)
    np.testing.assert_allclose(errors[0] / errors[2], 16.0, rtol=0.03)


def test_hit_crossing_count_tells_the_crossings_a_sparse_record_missed(tmp_path):
    """Recorded every 5th step: ``out`` is 1 only at the recorded hits that saw a crossing,
    so most crossings are not in the record, but ``count`` (and ``time``) still are."""
    d = load_text(tmp_path, SINE_CROSSING % "either")
    full = compile_model(d).run()
    sparse = compile_model(d).run(record_every=5)
    np.testing.assert_array_equal(sparse.time, full.time[::5])
    for name in ("rec.count", "rec.time"):
        np.testing.assert_array_equal(sparse[name], full[name][::5])
    missed = sparse["rec.count"][-1] - sparse["rec.hit"].sum(axis=0)
    assert np.all(missed > 0)
    jumps = np.diff(sparse["rec.count"], axis=0)
    assert jumps.max() >= 1 and np.all(jumps >= 0)


def test_relay_switch_times_a_literal_sequence():
    blk = make_block("discontinuity.relay", {"switch_on": 0.5, "switch_off": -0.5, "on_value": 3.0, "off_value": -1.0})
    u = [0.0, 0.4, 0.5, 0.0, -0.49, -0.5, 0.2, 0.49, 0.7, -2.0]
    # on at 0.5 reached at hit 2 (0.2), off at -0.5 reached at hit 5 (0.5), on through 0.5
    # between 0.49 and 0.7 (0.7 + 0.1 * 0.01/0.21), off through -0.5 between 0.7 and -2
    expected = [-1, -1, 0.2, 0.2, 0.2, 0.5, 0.5, 0.5, 0.7 + 0.1 * 0.01 / 0.21, 0.8 + 0.1 * 1.2 / 2.7]
    times = drive(blk, [[v] for v in u], port=1)[:, 0, 0]
    np.testing.assert_allclose(times, expected, rtol=0, atol=1e-15)
    assert times[2] == 0.2 and times[5] == 0.5
    np.testing.assert_allclose(times[8:], [located_by_hand(0.7, 0.49, 0.8, 0.7, 0.5),
                                           located_by_hand(0.8, 0.7, 0.9, -2.0, -0.5)], rtol=0, atol=1e-15)


def test_relay_on_at_its_first_hit_reports_that_hit_and_no_crossing_is_its_own():
    blk = make_block("discontinuity.relay", {"no_crossing": [7.0, 0.0]}, in_widths={"in": 2})
    times = drive(blk, [[1.0, 0.0], [0.0, 0.0], [-1.0, 0.1]], times=[0.3, 0.4, 0.5], port=1)[:, 0, :]
    # element 0 on at once (no hit before to interpolate from): 0.3, then off through -0.5
    # between 0 and -1; element 1 never switches
    np.testing.assert_allclose(times[:, 0], [0.3, 0.3, 0.45], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(times[:, 1], 0.0)
    batched(blk, no_crossing=[[7.0, 0.0], [-2.0, -3.0], [1.0, 2.0]])
    np.testing.assert_array_equal(drive(blk, [[[0.0, 0.0]] * 3], port=1)[0], [[7.0, 0.0], [-2.0, -3.0], [1.0, 2.0]])


RELAY_SINE = """\
name: relay_sine
time: {stop: 2.0, step: 0.01, solver: rk4}
blocks:
  s:   {type: source.sine, amplitude: [1.0, 0.7], frequency: [9.0, 23.0]}
  b:   {type: discontinuity.relay, switch_on: 0.4, switch_off: [-0.2, 0.1], on_value: 2.0, off_value: -1.0%s}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, rec.u]
  - b.out -> rec.y
  - b.time -> rec.time
"""


@pytest.mark.parametrize("every", [1, 4])
def test_relay_switch_times_of_a_sine_against_the_analytic_ones(tmp_path, every):
    """u = A sin(w t) from 0 (off): on as u rises through switch_on, at
    (arcsin(on/A) + 2 pi n)/w, off as it falls through switch_off, at
    (pi - arcsin(off/A) + 2 pi n)/w, alternately; each within the documented bound for the
    hit interval (the step, or 4 steps)."""
    extra = "" if every == 1 else ", sample_time: 0.04"
    result = simwire.simulate(load_text(tmp_path, RELAY_SINE % extra))
    t, y, located = result.time, result["rec.y"], result["rec.time"]
    h = 0.01 * every
    for e, (A, w, off) in enumerate([(1.0, 9.0, -0.2), (0.7, 23.0, 0.1)]):
        n = np.arange(0, 10)
        ons = (math.asin(0.4 / A) + 2 * math.pi * n) / w
        offs = (math.pi - math.asin(off / A) + 2 * math.pi * n) / w
        analytic = np.ravel(np.column_stack([ons, offs]))       # on, off, on, ...: it starts off
        analytic = analytic[analytic <= t[-1] - h]
        rows = np.flatnonzero(np.diff(y[:, e]) != 0) + 1          # the rows where the output switched
        assert len(rows) == len(analytic) >= 6
        np.testing.assert_array_equal(located[:rows[0], e], -1.0)
        for j, (row, exact) in enumerate(zip(rows, analytic)):
            assert t[row] - h < exact <= t[row]
            assert abs(located[row, e] - exact) <= interpolation_bound(A, w, t[row] - h, t[row])
            end = rows[j + 1] if j + 1 < len(rows) else len(t)
            np.testing.assert_array_equal(located[row:end, e], located[row, e])   # held
        # far better than the hit times themselves (the switch seen at the step after it)
        assert np.mean(np.abs(located[rows, e] - analytic)) < 0.2 * np.mean(t[rows] - analytic)


# ----------------------------------------------------------------------------- both engines
@needs_cc
@pytest.mark.parametrize("text, batch", [(RELAY_RUN % ", sample_time: 0.04, offset: 0.02",
                                          {"b.on_value": [2.0, 1.0, 4.0]}),
                                         (RATE_RUN % "", {"b.falling": [-1.5, -0.2, -9.0]}),
                                         (BACKLASH_RUN, {"b.initial": [0.2, -1.0, 1.0]}),
                                         (SINE_CROSSING % "either",
                                          {"b.level": [[0.3, -0.5], [0.0, 0.2], [-0.4, 0.6]]}),
                                         (SINE_CROSSING % "falling", {"b.no_crossing": [-1.0, -7.0, 3.0]}),
                                         (RAMP_CROSSING % ", sample_time: 0.03, offset: 0.01",
                                          {"b.level": [[0.25, -0.0137], [0.1, 0.3], [0.5, -0.5]]}),
                                         (RELAY_SINE % "", {"b.switch_on": [0.4, 0.2, 0.6]}),
                                         (RELAY_SINE % ", sample_time: 0.04", {"b.no_crossing": [-1.0, -3.0, 9.0]})])
def test_engines_agree_on_the_runs_above(tmp_path, text, batch):
    py, nat = run_both_engines(load_text(tmp_path, text), batch=Batch(size=3, values=batch), run={"states": True})
    assert nat.meta["engine"] == "native"
    assert_same_results(py, nat, tol=1e-12)
    if "rec.time" in py.names:        # the located times are recorded by both, and differ
        times = nat.signal("rec.time")    # between the members and over the run
        assert np.ptp(times, axis=1).max() > 1e-6 and np.ptp(times[:, 0, 0]) > 1e-3


# a pulse lands exactly on the switching points, the level and a half of the interval
EXACT = """\
name: exact
time: {stop: 0.5, step: 0.01, solver: rk4}
blocks:
  p:   {type: source.pulse, amplitude: [1.0, 1.0], period: 0.1, duty: 0.5, delay: 0.02}
  k:   {type: math.gain, k: 0.25}
  q:   {type: math.quantizer, interval: 0.5}
  r:   {type: discontinuity.relay, switch_on: 1.0, switch_off: 0.0, on_value: 2.0, off_value: -1.0}
  c:   {type: discontinuity.hit_crossing, level: [0.0, 1.0]}
  bl:  {type: discontinuity.backlash, width: 2.0, initial: -1.0}
  sum: {type: math.sum, signs: "++++"}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - p.out -> [k.in, r.in, c.in, bl.in, rec.p]
  - k.out -> q.in
  - q.out -> [sum.in1, rec.q]
  - r.out -> [sum.in2, rec.r]
  - c.out -> [sum.in3, rec.c]
  - bl.out -> [sum.in4, rec.bl]
  - sum.out -> i.in
  - i.out -> rec.i
"""


def test_inputs_exactly_at_the_points_take_the_documented_side(tmp_path):
    result = simwire.simulate(load_text(tmp_path, EXACT))
    high = result["rec.p"] == 1.0
    assert high.any() and (~high).any() and set(np.unique(result["rec.p"])) == {0.0, 1.0}
    np.testing.assert_array_equal(result["rec.q"], np.where(high, 0.5, 0.0))       # 0.25 / 0.5 rounds up
    np.testing.assert_array_equal(result["rec.r"], np.where(high, 2.0, -1.0))      # on at 1, off at 0
    edges = np.vstack([np.zeros((1, 2), bool), high[1:] != high[:-1]])
    np.testing.assert_array_equal(result["rec.c"][:, 0], (edges & ~high)[:, 0])   # level 0: falls onto it
    np.testing.assert_array_equal(result["rec.c"][:, 1], (edges & high)[:, 1])    # level 1: rises onto it
    # the deadband [y - 1, y + 1]: 0 touches its lower side from y = -1 (no push), 1 pushes it
    # to y = 0, where 0 and 1 both touch its sides and push no more
    pushed = np.cumsum(high[:, 0]) > 0
    np.testing.assert_array_equal(result["rec.bl"], np.where(pushed, 0.0, -1.0)[:, None] * np.ones((1, 2)))


@needs_cc
def test_engines_agree_exactly_at_the_points(tmp_path):
    py, nat = run_both_engines(load_text(tmp_path, EXACT), run={"states": True})
    assert nat.meta["engine"] == "native"
    assert_same_results(py, nat, tol=1e-12)


# ----------------------------------------------------------------------------- the example
def oven_by_hand(stop=2.0, h=1e-3, tau=0.5, power=200.0, ambient=15.0, rise=40.0, every=10):
    """diagrams/examples/discontinuities.yaml as a plain RK4 loop: the setpoint's step from
    20 to 60 degC at 0.2 h, rate-limited to rise degC/h (and starting at the first value);
    a relay that looks at ``setpoint - T`` every ``every`` steps, on at +0.5, off at -0.5
    degC, and holds its heater power until the next look."""
    def target(t):
        return 60.0 if t >= 0.2 - 1e-12 * max(1.0, t) else 20.0

    n = round(stop / h)
    T, on, sp, Ts, sps, heat = 15.0, False, None, [], [], []
    for k in range(n + 1):
        t = k * h
        if k == 0:
            sp = target(t)
        else:
            dt = t - (k - 1) * h
            rate = (target(t) - sp) / dt
            sp = sp + rise * dt if rate > rise else (sp - rise * dt if rate < -rise else target(t))
        if k % every == 0:
            err = sp - T
            on = True if err >= 0.5 else (False if err <= -0.5 else on)
            heater = power if on else 0.0
        Ts.append(T)
        sps.append(sp)
        heat.append(heater)
        if k == n:
            break
        T = rk4_step(lambda _t, T: (ambient - T) * (1 / tau) + heater, k * h, T, h)  # the held decision
    return np.array(sps), np.array(Ts), np.array(heat)


def test_example_against_a_hand_written_loop():
    result = simwire.simulate(EXAMPLE)
    sp, T, heater = oven_by_hand()
    np.testing.assert_allclose(result["rec.setpoint"], sp, rtol=0, atol=1e-9)
    np.testing.assert_allclose(result["rec.T"], T, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(result["rec.heater"], heater)
    t = result.time
    # the setpoint ramps at 40 degC/h from 0.2 h to 1.2 h; the oven follows it within the
    # relay's band plus what one look's hold lets it drift, and cycles about 60 degC after
    ramp = (t > 0.25) & (t < 1.15)
    np.testing.assert_allclose(np.diff(sp)[ramp[1:]], 40.0 * 1e-3, rtol=1e-9)
    late = t > 1.4
    assert set(np.unique(heater[late])) == {0.0, 200.0}
    assert 57.0 < T[late].min() < 60.0 < T[late].max() < 63.0


@needs_cc
def test_example_runs_natively_alike():
    py, nat = run_both_engines(load_diagram(EXAMPLE))
    assert_same_results(py, nat, tol=1e-12)
