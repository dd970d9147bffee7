"""Populations recorded as statistics while running (``Model.run(statistics=...)``).

The statistics of a run that keeps no traces must equal numpy's statistics of the traces
of the same run (kept in full by a second run), in both engines, over runs long enough
that the rows pass through many windows (the native engine's chunks, the Python
engine's window of :data:`simwire.stat_stream.PYTHON_WINDOW` rows), with members that
fail alone left out from their failure on.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from simwire.compiler import Batch
from simwire.stat_stream import PYTHON_WINDOW
from simwire.stats import StatisticsSpec

from conftest import compile_spec

#: members: a x' = a x plant (the member with 3000 overflows at t ~ 0.68 s) and a sine
GAINS = [-0.01, 0.02, 3000.0, -0.05, 0.001, -0.03]
AMPLITUDES = [1.0, 2.0, 0.5, 3.0, 1.5, 0.25]


def _spec(stop, step):
    return {"name": "pop", "time": {"stop": stop, "step": step},
            "blocks": {"x": {"type": "linear.integrator", "x0": 1.0},
                       "g": {"type": "math.gain", "k": 1.0},
                       "s": {"type": "source.sine", "amplitude": 1.0, "frequency": 0.7},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["x.out -> g.in", "g.out -> x.in", "x.out -> rec.x", "s.out -> rec.s"]}


def _model(tmp_path, engine, stop=700.0, step=0.01):
    batch = Batch(size=len(GAINS), values={"g.k": GAINS, "s.amplitude": AMPLITUDES})
    return compile_spec(tmp_path, _spec(stop, step), batch, engine=engine)


@pytest.mark.parametrize("engine, every", [("python", 3), ("native", 1), ("native", 7)])
def test_statistics_equal_numpy_over_the_traces_of_the_same_run(tmp_path, engine, every):
    stop = 700.0 if engine == "native" else 20.0  # native: 70,000 steps, two chunks
    model = _model(tmp_path, engine, stop)
    full = model.run(record_every=every, failures="alone")
    spec = StatisticsSpec(quantiles=(10.0, 50.0, 90.0), bounds={"rec.s": 1.2})
    stats = model.run(record_every=every, failures="alone", statistics=spec)
    assert len(full.time) > 2 * PYTHON_WINDOW
    np.testing.assert_array_equal(stats.time, full.time)
    assert [f["member"] for f in stats.meta["failures"]] == [2]
    for name in ("rec.x", "rec.s"):
        data = full.signal(name)[:, :, 0]  # NaN from the failure on
        table = stats.statistics.signal(name)
        np.testing.assert_array_equal(table["count"][:, 0], np.isfinite(data).sum(axis=1))
        np.testing.assert_allclose(table["mean"][:, 0], np.nanmean(data, axis=1), rtol=1e-12, atol=1e-300)
        with np.errstate(over="ignore"):  # the failing member nears 1e308 before it fails
            np.testing.assert_allclose(table["std"][:, 0], np.nanstd(data, axis=1), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(table["min"][:, 0], np.nanmin(data, axis=1))
        np.testing.assert_array_equal(table["max"][:, 0], np.nanmax(data, axis=1))
        # one accumulator saw every member: exact quantiles (nanpercentile loops per row
        # in Python: the rows with all members and those without the failed one instead)
        whole = np.isfinite(data).all(axis=1)
        others = np.delete(data, 2, axis=1)
        assert np.isfinite(others).all()
        for q in (10, 50, 90):
            expected = np.where(whole, np.percentile(np.where(whole[:, None], data, 0.0), q, axis=1),
                                np.percentile(others, q, axis=1))
            np.testing.assert_allclose(table[f"p{q}"][:, 0], expected, rtol=1e-12)
    members = stats.statistics.members_summary()
    s = full.signal("rec.s")[:, :, 0]
    np.testing.assert_allclose(members["max_abs"][[0, 1, 3], 1], np.abs(s[:, [0, 1, 3]]).max(axis=0), rtol=1e-12)
    crossing = [full.time[np.argmax(np.abs(s[:, b]) > 1.2)] if (np.abs(s[:, b]) > 1.2).any() else np.nan
                for b in range(len(GAINS))]
    np.testing.assert_array_equal(members["first_cross"][[0, 1, 3, 4, 5], 1],
                                  np.asarray(crossing)[[0, 1, 3, 4, 5]])


def test_a_statistics_run_writes_statistics_not_traces(tmp_path):
    model = _model(tmp_path, "native", stop=5.0)
    out = tmp_path / "out"
    result = model.run(out_dir=out, failures="alone", statistics=StatisticsSpec())
    meta = json.loads((out / "meta.json").read_text())
    assert meta["files"] == ["statistics.npz", "meta.json"] and meta["members_failed"] == 1
    assert meta["statistics"]["quantiles"] == [5.0, 50.0, 95.0]
    assert not (out / "results.npz").exists() and not (out / "results.csv").exists()
    with np.load(out / "statistics.npz") as saved:
        again = type(result.statistics).from_arrays(dict(saved))
    np.testing.assert_array_equal(again.signal("rec.s")["mean"], result.statistics.signal("rec.s")["mean"])
    assert result.batch == len(GAINS) and "over 5 members" in result.summary()


def test_the_window_of_a_statistics_run_stays_small(tmp_path):
    # a long native run keeps one chunk of rows, not the trace
    model = _model(tmp_path, "native", stop=700.0)
    from simwire.stat_stream import StatisticsStream
    seen = []
    real = StatisticsStream.reserve

    def spy(self, first, end):
        seen.append(self.buf.shape[0])
        return real(self, first, end)

    StatisticsStream.reserve = spy
    try:
        model.run(statistics=StatisticsSpec(), failures="alone")
    finally:
        StatisticsStream.reserve = real
    assert len(seen) >= 2 and max(seen) <= 65536 + 1 < model.n_steps


@pytest.mark.slow
def test_the_report_of_a_statistics_run_shows_envelopes_and_failed_members(tmp_path):
    import yaml
    from simwire.report import build_report
    path = tmp_path / "pop.yaml"
    path.write_text(yaml.safe_dump(_spec(5.0, 0.01)))
    batch = Batch(size=len(GAINS), values={"g.k": GAINS, "s.amplitude": AMPLITUDES})
    report = build_report(path, tmp_path / "rep", batch=batch, statistics=StatisticsSpec(), failures="alone")
    text = report.markdown.read_text()
    assert "## Population statistics" in text and "## Failed members" in text
    assert (tmp_path / "rep" / "report-statistics-rec.png").is_file()
    failed_row = next(line for line in text.splitlines() if line.startswith("| 2 |"))
    assert "g.k=3000" in failed_row and "| x |" in failed_row
    mean_end = report.result.statistics.signal("rec.s")["mean"][-1, 0]
    row = next(line for line in text.splitlines() if line.startswith("| rec.s |"))
    assert float(row.split("|")[4]) == pytest.approx(mean_end, rel=1e-9)


@pytest.mark.parametrize("engine", ["python", "native"])
def test_a_model_with_event_blocks_runs_with_traces_and_statistics_in_turn(tmp_path, engine):
    # the event columns are recorded in a traces run only: the two runs are two native loops
    spec = {"name": "hc", "time": {"stop": 2.0, "step": 0.01},
            "blocks": {"s": {"type": "source.sine", "amplitude": 1.0, "frequency": 3.0},
                       "hc": {"type": "discontinuity.hit_crossing"},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["s.out -> hc.in", "s.out -> rec.s", "hc.out -> rec.h"]}
    model = compile_spec(tmp_path, spec, Batch(size=2, values={"s.amplitude": [1.0, 2.0]}), engine=engine)
    first = model.run()
    stats = model.run(statistics=StatisticsSpec())
    again = model.run()
    # one zero crossing of sin(3 t) in (0, 2] per member, at pi/3
    assert [e["time"] for e in first.meta["events"]] == pytest.approx([np.pi / 3] * 2, abs=1e-4)
    assert again.meta["events"] == first.meta["events"] and "events" not in stats.meta
    np.testing.assert_allclose(stats.statistics.signal("rec.s")["mean"][:, 0],
                               first.signal("rec.s")[:, :, 0].mean(axis=1), rtol=1e-12, atol=1e-15)


def test_the_envelope_plot_keeps_the_typical_range_when_a_member_diverges(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    model = _model(tmp_path, "native", stop=5.0)
    result = model.run(statistics=StatisticsSpec(), failures="alone")
    fig = result.plot()
    x_axis, s_axis = fig.axes[:2]
    # rec.x: the member with a = 3000 reaches ~1e307 before it fails; the others stay
    # within exp(0.02 * 5) of 1 -> the axis shows them, and says how far min..max goes
    low, high = x_axis.get_ylim()
    stable = [a for a in GAINS if a < 1]
    lowest, highest = np.exp(min(stable) * 5.0), np.exp(max(stable) * 5.0)
    assert lowest - 0.2 < low <= lowest and highest <= high < highest + 0.2
    assert any("off the axis" in t.get_text() for t in x_axis.texts)
    # rec.s: nothing diverges -> min..max is the axis (amplitudes up to 3)
    assert s_axis.get_ylim()[1] >= 3.0 and not s_axis.texts


@pytest.mark.parametrize("engine", ["python", "native"])
def test_a_monitor_sees_the_rows_while_the_run_goes_and_can_stop_it(tmp_path, engine, monkeypatch):
    from simwire import results
    monkeypatch.setattr(results, "MONITOR_S", 0.0)  # every chance it gets
    # native: rows come a chunk of 65,536 steps at a time, 200,000 steps are 4 chunks
    model = _model(tmp_path, engine, stop=2000.0 if engine == "native" else 20.0)
    seen = []

    def monitor(result):
        seen.append(len(result.time))
        s = result.signal("rec.s")[:, :, 0]
        t = result.time
        ok = [b for b in range(len(GAINS)) if GAINS[b] < 1000]  # the unstable member's rows go NaN
        np.testing.assert_allclose(s[:, ok], np.sin(0.7 * t)[:, None] * np.asarray(AMPLITUDES)[ok], atol=1e-12)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        model.run(monitor=monitor, failures="alone")
    assert seen == sorted(seen) and seen[-1] > seen[0] and info.value.result.meta["status"] == "interrupted"
    assert len(info.value.result.time) >= seen[-1] and len(info.value.result.time) < model.n_steps + 1


def test_a_statistics_folder_reads_back(tmp_path):
    from simwire.results import Result
    model = _model(tmp_path, "native", stop=5.0)
    out = tmp_path / "out"
    ran = model.run(out_dir=out, failures="alone", statistics=StatisticsSpec(quantiles=(25.0, 75.0)))
    back = Result.read(out)
    assert back.names == [] and back.batch == len(GAINS) and back.meta["members_failed"] == 1
    np.testing.assert_array_equal(back.time, ran.time)
    for name in ("rec.x", "rec.s"):
        for stat in ("mean", "p25", "p75", "max"):
            np.testing.assert_array_equal(back.statistics.signal(name)[stat], ran.statistics.signal(name)[stat])
    assert back.units["rec.s"] == ran.units["rec.s"]
