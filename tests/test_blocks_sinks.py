"""The sinks the master handles itself: ``sink.stop`` (a normal early end, both engines
alike) and ``sink.to_file`` (its signals in a file of their own)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from simwire.compiler import Batch, compile as compile_model
from simwire.errors import DiagramError

from conftest import load_text, run_both_engines, simwire_cli

H = 0.01
#: x = integral of the rate r (x = r t); the stop fires once x >= 0.5, at t = 0.5 / r
STOP = """\
name: stopper
time: {stop: 2.0, step: 0.01, solver: heun}
blocks:
  r:    {type: source.constant, value: 1.0}
  x:    {type: linear.integrator}
  th:   {type: source.constant, value: 0.5}
  lvl:  {type: logic.relational, operator: ">="}
  stop: {type: sink.stop}
  rec:  {type: sink.recorder}
connect:
  - r.out -> x.in
  - x.out -> [lvl.in1, rec.x]
  - th.out -> lvl.in2
  - lvl.out -> stop.in
"""


def _first_step_at_or_after(level, rate):
    """The first grid step whose x = rate * k h (as the solver computes it, to rounding)
    reaches ``level``: found by counting, independently of simwire."""
    k = 0
    while rate * k * H < level - 1e-12:
        k += 1
    return k


@pytest.mark.parametrize("engine", ["python", "native"])
def test_stop_ends_the_run_normally_at_the_first_nonzero_step(tmp_path, engine):
    model = compile_model(load_text(tmp_path, STOP), engine=engine)
    result = model.run()
    k = _first_step_at_or_after(0.5, 1.0)
    assert result.meta["status"] == "terminated" and not result.completed
    assert result.meta["terminated_by"]["block"] == "stop"
    assert result.meta["terminated_by"]["time"] == pytest.approx(k * H, abs=1e-12)
    # the stopping step is recorded: the results end there
    assert len(result.time) == k + 1 and result.time[-1] == pytest.approx(k * H)
    np.testing.assert_allclose(result["rec.x"], np.arange(k + 1) * H, atol=1e-12)


def test_a_batch_stops_with_its_first_member_in_both_engines(tmp_path):
    rates = [0.5, 2.0, 1.0]   # member 1 reaches 0.5 first (t = 0.25 s)
    py, nat = run_both_engines(load_text(tmp_path, STOP), batch=Batch(size=3, values={"r.value": rates}))
    k = _first_step_at_or_after(0.5, max(rates))
    for result in (py, nat):
        assert result.meta["terminated_by"]["instance"] == "stop[1]"
        assert len(result.time) == k + 1
        np.testing.assert_allclose(result["rec.x"], np.outer(np.arange(k + 1) * H, rates), atol=1e-12)
    assert py.meta["steps_done"] == nat.meta["steps_done"] and py.meta["t_end"] == nat.meta["t_end"]


@pytest.mark.parametrize("engine", ["python", "native"])
def test_stop_between_recorded_rows_keeps_the_rows_before(tmp_path, engine):
    # every 4th step recorded: the stop at k = 50 is no recorded step (50 % 4 = 2)
    result = compile_model(load_text(tmp_path, STOP), engine=engine).run(record_every=4)
    k = _first_step_at_or_after(0.5, 1.0)
    assert result.time[-1] == pytest.approx((k // 4) * 4 * H)
    assert result.meta["terminated_by"]["time"] == pytest.approx(k * H)


def test_the_cli_exits_0_with_a_note_when_a_stop_block_ends_the_run(tmp_path):
    path = tmp_path / "stop.yaml"
    path.write_text(STOP)
    proc = simwire_cli("run", path, "-q", "-o", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    assert "the run ended early: sink.stop 'stop': its input became nonzero at t = 0.5 s" in proc.stderr
    meta = json.loads((tmp_path / "out" / "meta.json").read_text())
    assert meta["status"] == "terminated" and meta["terminated_by"]["time"] == pytest.approx(0.5)


def test_advance_stops_where_run_stops(tmp_path):
    """The stepping API ends at the step whose stop input became nonzero, as run() does:
    advance raises run's SimulationTerminated there, the state complete at that step
    (its k, t, X and recorded signal those of run's last row), and refuses to step on."""
    from simwire.errors import SimulationTerminated
    model = compile_model(load_text(tmp_path, STOP), engine="python")
    k = _first_step_at_or_after(0.5, 1.0)          # x = t reaches 0.5 at k = 50
    ran = model.run()
    state = model.advance(model.start(), k - 1)   # one step short: no stop yet
    assert state.k == k - 1 and state.signal("x.out")[0, 0] < 0.5
    with pytest.raises(SimulationTerminated) as info:
        model.advance(state, 10)                   # stops after the first of the ten
    assert (info.value.block, info.value.instance) == ("stop", "stop")
    assert info.value.time == pytest.approx(k * H, abs=1e-12) == ran.meta["terminated_by"]["time"]
    assert state.k == k and state.t == pytest.approx(k * H, abs=1e-12)
    assert state.signal("x.out")[0, 0] == ran["rec.x"][-1] == pytest.approx(0.5, abs=1e-12)
    with pytest.raises(SimulationTerminated):      # the run ended here: no step beyond
        model.advance(state, 1)
    assert state.k == k
    model.advance(state, 0)                        # no step: nothing to refuse
    # advance_to stops at the same step; stops="ignore" steps through
    other = model.start()
    with pytest.raises(SimulationTerminated):
        model.advance_to(other, 1.0)
    assert other.k == k
    model.advance(other, 5, stops="ignore")
    assert other.k == k + 5 and other.signal("x.out")[0, 0] == pytest.approx((k + 5) * H, abs=1e-12)
    with pytest.raises(ValueError, match="stops must be"):
        model.advance(other, 1, stops="no")


def test_advance_stops_a_batch_at_its_first_member(tmp_path):
    from simwire.errors import SimulationTerminated
    rates = [0.5, 2.0, 1.0]   # member 1 reaches 0.5 first, at t = 0.25 s
    model = compile_model(load_text(tmp_path, STOP), batch=Batch(size=3, values={"r.value": rates}),
                          engine="python")
    state = model.start()
    with pytest.raises(SimulationTerminated) as info:
        model.advance(state, 200)
    k = _first_step_at_or_after(0.5, 2.0)
    assert info.value.instance == "stop[1]" and state.k == k


TO_FILE = """\
name: logger
time: {{stop: 0.05, step: 0.01}}
blocks:
  s:   {{type: source.ramp, slope: [2.0, -1.0]}}
  log: {{type: sink.to_file, file: {file}}}
  rec: {{type: sink.recorder}}
connect:
  - s.out -> [log.y, rec.y]
"""


@pytest.mark.parametrize("engine", ["python", "native"])
def test_to_file_writes_its_signals_with_time(tmp_path, engine):
    model = compile_model(load_text(tmp_path, TO_FILE.format(file="ramp.csv")), engine=engine)
    out = tmp_path / "out"
    result = model.run(out_dir=out)
    table = np.loadtxt(out / "ramp.csv", delimiter=",", skiprows=1)
    header = (out / "ramp.csv").read_text().splitlines()[0]
    assert header == "time,log.y[0],log.y[1]"
    t = np.arange(6) * 0.01
    np.testing.assert_allclose(table, np.column_stack([t, 2.0 * t, -1.0 * t]), atol=1e-15)
    assert "ramp.csv" in json.loads((out / "meta.json").read_text())["files"]
    assert result["log.y"].shape == (6, 2)          # also among the run's results


def test_to_file_npz_and_no_folder(tmp_path):
    model = compile_model(load_text(tmp_path, TO_FILE.format(file="ramp.npz")))
    model.run()                                     # no output folder: no file anywhere
    assert not list(tmp_path.rglob("ramp.npz"))
    model.run(out_dir=tmp_path / "out")
    with np.load(tmp_path / "out" / "ramp.npz") as data:
        np.testing.assert_allclose(data["log.y[1]"], -np.arange(6) * 0.01, atol=1e-15)


@pytest.mark.parametrize("name", ["../up.csv", "sub/ramp.csv", "ramp.txt", "/tmp/ramp.csv"])
def test_to_file_writes_only_into_the_run_folder(tmp_path, name):
    diagram = load_text(tmp_path, TO_FILE.format(file=repr(name)))
    with pytest.raises(DiagramError, match="file must be a file name ending in .csv or .npz"):
        compile_model(diagram)


def test_sinks_are_not_exported(tmp_path):
    path = tmp_path / "stop.yaml"
    path.write_text(STOP)
    proc = simwire_cli("export-fmu", path, "--block", "stop", "-o", tmp_path / "s.fmu")
    assert proc.returncode == 2 and "is a sink.stop; recorders, to-file and stop sinks are not exported" in proc.stderr
