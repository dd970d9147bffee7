"""The run's event list (simwire.events): ``result.meta["events"]`` of the blocks that
declare events (discontinuity.hit_crossing, discontinuity.relay), in both engines,
against the crossing times of a sine worked out in closed form."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from simwire import events as events_module
from simwire.cbuild import find_compiler
from simwire.compiler import Batch, compile as compile_model

from conftest import load_text

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
ENGINES = ["python", pytest.param("native", marks=needs_cc)]

H = 1e-3
W = 2 * math.pi * 1.5     # rad/s: a zero crossing every 1/3 s

SINE = """\
name: events
time: {stop: 2.0, step: 0.001}
blocks:
  s:   {type: source.sine, frequency: %r, phase: %r}
  hc:  {type: discontinuity.hit_crossing%s}
  rl:  {type: discontinuity.relay, switch_on: 0.5, switch_off: -0.5}
  rec: {type: sink.recorder}
connect:
  - s.out -> [hc.in, rl.in, rec.u]
""" % (W, 0.3, "%s")


def zero_crossings(w, phase, stop):
    """``sin(w t + phase) = 0`` for ``0 < t <= stop``: ``t = (n pi - phase) / w``."""
    n = math.floor(phase / math.pi) + 1
    out = []
    while (n * math.pi - phase) / w <= stop:
        out.append((n * math.pi - phase) / w)
        n += 1
    return out


def relay_switches(w, phase, stop, on=0.5, off=-0.5):
    """The relay (starting off) switches on where the sine rises through ``on`` and off
    where it falls through ``off``: ``w t + phase = asin(on) + 2 pi n`` and
    ``pi - asin(off) + 2 pi n``, taken alternately from the first on."""
    ups = [(math.asin(on) + 2 * math.pi * n - phase) / w for n in range(-2, 10)]
    downs = [(math.pi - math.asin(off) + 2 * math.pi * n - phase) / w for n in range(-2, 10)]
    times, state = [], 0
    for t, kind in sorted([(t, 1) for t in ups] + [(t, 0) for t in downs]):
        if 0 < t <= stop and kind != state:
            times.append(t)
            state = kind
    return times


def tolerance(w, amplitude=1.0, level=0.0):
    """The located time's bound ``(h^2/8) max|u''| / min|u'|`` over the hit interval at a
    crossing of ``level`` (module doc of simwire.blocks.discontinuities), with margin."""
    s = abs(level) / amplitude
    # within one step of the crossing: |sin| <= s + w h, |cos| >= sqrt(1 - s^2) - w h
    u2 = amplitude * w ** 2 * min(1.0, s + w * H)
    u1 = amplitude * w * (math.sqrt(1 - s ** 2) - w * H)
    return 1.1 * H ** 2 / 8 * u2 / u1 + 1e-12


def listed(result, block):
    return [e for e in result.meta["events"] if e["block"] == block]


@pytest.mark.parametrize("engine", ENGINES)
def test_crossings_and_switches_of_a_sine_in_closed_form(tmp_path, engine):
    model = compile_model(load_text(tmp_path, SINE % ""), engine=engine)
    assert model.engine == engine
    out = tmp_path / "out"
    result = model.run(out_dir=out)
    events = result.meta["events"]
    assert [e["time"] for e in events] == sorted(e["time"] for e in events)   # time order
    assert all(set(e) == {"block", "kind", "member", "time"} and e["member"] == 0 for e in events)
    crossings = listed(result, "hc")
    expected = zero_crossings(W, 0.3, 2.0)
    assert len(crossings) == len(expected) == 6
    assert {e["kind"] for e in crossings} == {"crossing"}
    np.testing.assert_allclose([e["time"] for e in crossings], expected, rtol=0, atol=tolerance(W))
    switches = listed(result, "rl")
    expected = relay_switches(W, 0.3, 2.0)
    assert len(switches) == len(expected) == 6 and {e["kind"] for e in switches} == {"switch"}
    np.testing.assert_allclose([e["time"] for e in switches], expected, rtol=0,
                               atol=tolerance(W, level=0.5))
    # the event outputs are no result signals, no columns on disk; meta.json lists them
    assert result.names == ["rec.u"]
    header = (out / "results.csv").read_text().splitlines()[0]
    assert header == "time,rec.u"
    with np.load(out / "results.npz") as data:
        assert not any("events" in key for key in data.files)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["events"] == events and "signals" in meta and list(meta["signals"]) == ["rec.u"]
    assert "events_missed" not in meta and "events_capped" not in meta
    # the model's own list of recorded signals is as before (the stepping API's outputs)
    assert [r[0] for r in model.recorded] == ["rec.u"]
    assert list(model.outputs(model.start())) == ["rec.u"]


@pytest.mark.parametrize("engine", ENGINES)
def test_the_model_is_not_changed_while_a_run_records_events(tmp_path, engine, monkeypatch):
    """The hidden event columns are the run's, not the model's: seen from inside the run
    (its monitor), the model's recorded list and stepping outputs are its own."""
    monkeypatch.setattr("simwire.results.MONITOR_S", 0.0)
    model = compile_model(load_text(tmp_path, SINE % ""), engine=engine)
    own = list(model.recorded)
    seen = []
    result = model.run(monitor=lambda partial: seen.append([r[0] for r in model.recorded]))
    assert seen and all(names == ["rec.u"] for names in seen)
    assert model.recorded == own and len(listed(result, "hc")) == 6


@needs_cc
def test_both_engines_list_the_same_events_for_a_batch(tmp_path):
    """Members with their own frequencies and directions; the element index of a wide block."""
    text = SINE % ", direction: rising"
    freqs = [W, 2 * W, 0.5 * W]
    batch = Batch(size=3, values={"s.frequency": freqs})
    results = {e: compile_model(load_text(tmp_path, text), batch=batch, engine=e).run() for e in ("python", "native")}
    py, nat = results["python"], results["native"]
    assert [(e["block"], e["member"], e["kind"]) for e in py.meta["events"]] == \
        [(e["block"], e["member"], e["kind"]) for e in nat.meta["events"]]
    np.testing.assert_allclose([e["time"] for e in py.meta["events"]], [e["time"] for e in nat.meta["events"]],
                               rtol=0, atol=1e-12)
    for b, w in enumerate(freqs):
        rising = [t for t in zero_crossings(w, 0.3, 2.0) if math.cos(w * t + 0.3) > 0]
        got = [e["time"] for e in listed(py, "hc") if e["member"] == b]
        assert len(got) == len(rising) > 0
        np.testing.assert_allclose(got, rising, rtol=0, atol=tolerance(w))
        got = [e["time"] for e in listed(py, "rl") if e["member"] == b]
        expected = relay_switches(w, 0.3, 2.0)
        assert len(got) == len(expected)
        np.testing.assert_allclose(got, expected, rtol=0, atol=tolerance(w, level=0.5))


WIDE = """\
name: wide
time: {stop: 1.0, step: 0.001}
blocks:
  s:   {type: source.sine, frequency: [%r, %r]}
  hc:  {type: discontinuity.hit_crossing, level: [0.0, 0.5]}
  rec: {type: sink.recorder}
connect:
  - s.out -> [hc.in, rec.u]
""" % (W, 2 * W)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_wide_block_names_the_element(tmp_path, engine):
    result = compile_model(load_text(tmp_path, WIDE), engine=engine).run()
    events = result.meta["events"]
    assert all(set(e) == {"block", "kind", "member", "time", "element"} for e in events)
    zero = [t for t in zero_crossings(W, 0.0, 1.0) if t < 1.0 - H]   # sin(3 pi) at t = 1 s: rounding's
    half = sorted((math.asin(0.5) + 2 * math.pi * n) / (2 * W) for n in range(3)) + \
        sorted((math.pi - math.asin(0.5) + 2 * math.pi * n) / (2 * W) for n in range(3))
    half = sorted(t for t in half if 0 < t <= 1.0)
    np.testing.assert_allclose([e["time"] for e in events if e["element"] == 0], zero, rtol=0, atol=tolerance(W))
    np.testing.assert_allclose([e["time"] for e in events if e["element"] == 1], half, rtol=0,
                               atol=tolerance(2 * W, level=0.5))


@pytest.mark.parametrize("engine", ENGINES)
def test_recording_every_n_steps_counts_the_events_it_cannot_list(tmp_path, engine):
    """Recording every 400 steps (0.4 s) sees one crossing per row at most: a row whose
    count rose by two lists the last one; the other is counted as missed."""
    model = compile_model(load_text(tmp_path, SINE % ""), engine=engine)
    result = model.run(record_every=400)
    expected = zero_crossings(W, 0.3, 2.0)     # 0.28, 0.61, 0.95, 1.28, 1.61, 1.95
    rows = np.arange(0, 2001, 400) * H
    # per recorded row: the crossings since the previous row, the last one listed
    per_row = [[t for t in expected if a < t <= b] for a, b in zip(rows[:-1], rows[1:])]
    want = [ts[-1] for ts in per_row if ts]
    got = [e["time"] for e in listed(result, "hc")]
    np.testing.assert_allclose(got, want, rtol=0, atol=tolerance(W))
    lost = sum(len(ts) - 1 for ts in per_row if ts)
    assert lost > 0
    assert {"block": "hc", "member": 0, "events": lost} in result.meta["events_missed"]


def test_the_list_is_capped_per_member(tmp_path, monkeypatch):
    monkeypatch.setattr(events_module, "MAX_EVENTS", 2)
    result = compile_model(load_text(tmp_path, SINE % ""), engine="python").run()
    expected = zero_crossings(W, 0.3, 2.0)
    crossings = listed(result, "hc")
    np.testing.assert_allclose([e["time"] for e in crossings], expected[:2], rtol=0, atol=tolerance(W))
    assert {"block": "hc", "member": 0, "events": len(expected)} in result.meta["events_capped"]


def test_no_event_blocks_no_events_entry(tmp_path):
    text = SINE.replace("  hc:  {type: discontinuity.hit_crossing%s}\n", "").replace(
        "  rl:  {type: discontinuity.relay, switch_on: 0.5, switch_off: -0.5}\n", "").replace(
        "[hc.in, rl.in, rec.u]", "rec.u")
    result = compile_model(load_text(tmp_path, text), engine="python").run()
    assert "events" not in result.meta


@pytest.mark.parametrize("engine", ENGINES)
def test_events_with_recorded_states_and_a_stop(tmp_path, engine):
    """With states=True (their columns after the hidden ones) the results are unchanged,
    and a run a stop block ends lists the events up to its end."""
    text = (SINE % "").replace("  rec: {type: sink.recorder}\n",
                               "  rec: {type: sink.recorder}\n  th: {type: source.step, time: 1.0}\n"
                               "  stop: {type: sink.stop}\n") + "  - th.out -> stop.in\n"
    model = compile_model(load_text(tmp_path, text), engine=engine)
    result = model.run(states=True)
    assert result.meta["status"] == "terminated"
    assert "rec.u" in result.names and "hc.xd" in result.names
    assert not any("events" in name for name in result.names)
    np.testing.assert_allclose(result["rec.u"], np.sin(W * result.time + 0.3), atol=1e-12)
    # hc.xd's count column (the 4th state) at the end: the crossings before t = 1 s
    expected = [t for t in zero_crossings(W, 0.3, 2.0) if t <= 1.0]
    assert result["hc.xd"][-1][3] == len(listed(result, "hc")) == len(expected)
    np.testing.assert_allclose([e["time"] for e in listed(result, "hc")], expected, rtol=0, atol=tolerance(W))
