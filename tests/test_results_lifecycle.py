"""The life of a result folder: one run's consistent set of files, however the run ends.

Two writers into one folder, stale files of an earlier run, batch members' parameter
values, bad output paths, a full disk, SIGTERM, a killed process, numpy's warnings, the
CSV's number format and when a batch writes CSV at all.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import threading
import warnings

import numpy as np
import pytest

from simwire.cli import main
from simwire.errors import NonFiniteError, SimulationInterrupted
from simwire.results import (CSV_AUTO_COLUMNS, OutputBusyError, OutputLock, Result, ResultStream,
                             format_rows)

from conftest import REPO, compile_spec, ramp_spec, wait_for, write_diagram

H = 0.001


def _spec(stop=1.0, k=3.0):
    return ramp_spec(stop=stop, k=k, h=H)


def _cli(*args, cwd=REPO, **kw):
    return subprocess.Popen([sys.executable, "-m", "simwire.cli", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)




def _csv_rows(path, at_least):
    return lambda: path.is_file() and path.stat().st_size > 0 and \
        path.read_bytes().count(b"\n") > at_least


def _meta(folder):
    return json.loads((folder / "meta.json").read_text())


def _table(folder):
    return np.loadtxt(folder / "results.csv", delimiter=",", skiprows=1, ndmin=2)


# ----------------------------------------------------------------------------- one writer per folder
def test_a_second_run_into_a_busy_folder_is_refused_and_the_first_keeps_its_set(tmp_path):
    out = tmp_path / "c"
    first = _cli("run", "motor_pid", "--set", "pid.kp=5", "--set", "time.stop=1000", "-o", out, "-q")
    wait_for(_csv_rows(out / "results.csv", 5000), "the first run's rows")
    second = subprocess.run([sys.executable, "-m", "simwire.cli", "run", "motor_pid", "--set", "pid.kp=20",
                             "--set", "time.stop=10", "-o", str(out), "-q"],
                            cwd=REPO, capture_output=True, text=True)
    first.send_signal(signal.SIGINT)
    first.communicate(timeout=60)
    assert second.returncode == 2, second.stderr
    assert f"output folder {out} is in use" in second.stderr and f"PID {first.pid}" in second.stderr
    assert "Traceback" not in second.stderr
    meta = _meta(out)
    assert meta["overrides"]["pid.kp"] == "5" and meta["status"] == "interrupted"
    table = _table(out)
    npz = np.load(out / "results.npz")
    np.testing.assert_array_equal(npz["time"], table[:, 0])   # CSV and npz of the same run
    np.testing.assert_array_equal(npz["rec.angle"], table[:, 3])


def test_the_lock_is_reentrant_in_a_thread_and_exclusive_across_threads(tmp_path):
    out = tmp_path / "o"
    errors = []

    def other():
        try:
            OutputLock(out).acquire()
        except OutputBusyError as exc:
            errors.append(str(exc))

    with OutputLock(out), OutputLock(out):  # the CLI holds it around model.run, which holds it too
        worker = threading.Thread(target=other)
        worker.start()
        worker.join()
    assert len(errors) == 1 and f"PID {os.getpid()}" in errors[0]
    with OutputLock(out):  # released: free again
        pass


def test_a_new_run_removes_every_file_of_the_earlier_one(tmp_path):
    out = tmp_path / "o"
    path = write_diagram(tmp_path, _spec(stop=0.01))
    assert main(["run", str(path), "-o", str(out), "-q", "--plot"]) == 0
    assert (out / "plot.png").is_file() and "plot.png" in _meta(out)["files"]
    (out / ".results.npz.tmp-99999").write_bytes(b"torn")   # left by a killed run
    assert main(["run", str(path), "-o", str(out), "-q", "--no-csv", "--set", "g.k=5"]) == 0
    left = sorted(p.name for p in out.iterdir())
    assert left == [".simwire.lock", "meta.json", "results.npz"]
    assert _meta(out)["files"] == ["results.npz", "meta.json"]
    np.testing.assert_allclose(Result.read(out)["rec.g"], 5.0)


# ----------------------------------------------------------------------------- batch members
def test_sweep_members_are_in_meta_npz_and_read_back(tmp_path):
    path = write_diagram(tmp_path, _spec(stop=0.1))
    out = tmp_path / "sw"
    assert main(["run", str(path), "-o", str(out), "-q", "--sweep", "g.k=[1, 2, 4]",
                 "--sweep", "c.value=[1, -1]"]) == 0
    ks, cs = [1, 1, 2, 2, 4, 4], [1, -1, 1, -1, 1, -1]   # the grid, c varying fastest
    meta = _meta(out)
    assert meta["members"] == {"g.k": ks, "c.value": cs}
    assert len(meta["member_labels"]) == 6
    npz = np.load(out / "results.npz")
    np.testing.assert_array_equal(npz["member:g.k"], ks)
    back = Result.read(out)
    assert back.batch_values == {"g.k": ks, "c.value": cs}
    # each member's recorded ramp is k * c * t: the values say which column is which
    for m, (k, c) in enumerate(zip(ks, cs)):
        np.testing.assert_allclose(npz[f"rec.x@{m}"], k * c * npz["time"], atol=1e-12)


def test_parameter_set_rows_are_the_members(tmp_path):
    path = write_diagram(tmp_path, _spec(stop=0.01))
    sets = tmp_path / "sets.csv"
    sets.write_text("g.k\n7\n-2\n")
    out = tmp_path / "sets"
    assert main(["run", str(path), "-o", str(out), "-q", "--sets", str(sets)]) == 0
    assert Result.read(out).batch_values == {"g.k": [7.0, -2.0]}
    np.testing.assert_allclose(np.load(out / "results.npz")["rec.g@1"], -2.0)


def test_monte_carlo_records_a_drawn_seed_that_repeats_the_run(tmp_path):
    path = write_diagram(tmp_path, _spec(stop=0.01, k=2.0))
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", str(path), "-o", str(a), "-q", "--monte-carlo", "g.k=normal(1, 0.1)x5"]) == 0
    info = _meta(a)["monte_carlo"]
    seed = info["seed"]
    assert isinstance(seed, int) and seed >= 0
    assert info["distributions"]["g.k"] == {"distribution": "normal", "parameters": [1.0, 0.1],
                                            "applied": "multiplied", "spec": "g.k=normal(1, 0.1)x5"}
    # the members are the documented draw: nominal 2 times numpy's normal(1, 0.1) of that seed
    expected = 2.0 * np.random.default_rng(seed).normal(1.0, 0.1, 5)
    np.testing.assert_allclose(Result.read(a).batch_values["g.k"], expected, rtol=1e-15)
    assert main(["run", str(path), "-o", str(b), "-q", "--monte-carlo", "g.k=normal(1, 0.1)x5",
                 "--seed", str(seed)]) == 0
    np.testing.assert_array_equal(np.load(a / "results.npz")["rec.x@4"], np.load(b / "results.npz")["rec.x@4"])
    assert _meta(b)["monte_carlo"]["seed"] == seed


# ----------------------------------------------------------------------------- bad output paths
@pytest.mark.parametrize("where, reason", [("file", "it is a file, not a folder"),
                                           ("file/sub", "Not a directory")])
def test_an_output_path_that_cannot_be_a_folder_exits_2_before_running(tmp_path, where, reason):
    (tmp_path / "file").write_text("not a folder")
    path = write_diagram(tmp_path, _spec(stop=0.01))
    proc = subprocess.run([sys.executable, "-m", "simwire.cli", "run", str(path), "-o", str(tmp_path / where),
                           "-q"], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 2
    assert str(tmp_path / where) in proc.stderr and reason in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""   # nothing ran
    assert (tmp_path / "file").read_text() == "not a folder"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_exits_2_naming_it(tmp_path, capsys):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        assert main(["run", str(write_diagram(tmp_path, _spec(stop=0.01))), "-o", str(out), "-q"]) == 2
    finally:
        out.chmod(0o755)
    err = capsys.readouterr().err
    assert str(out) in err and "Permission denied" in err


def test_a_read_only_mount_exits_2_before_running(tmp_path, monkeypatch, capsys):
    # root ignores permissions: a file system that refuses new files, as a read-only mount does
    import simwire.results as results

    def refuse(*_a, **_k):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(results.tempfile, "mkstemp", refuse)
    out = tmp_path / "mnt"
    assert main(["run", str(write_diagram(tmp_path, _spec(stop=0.01))), "-o", str(out), "-q"]) == 2
    captured = capsys.readouterr()
    assert f"output folder {out}: cannot write there: Read-only file system" in captured.err
    assert captured.out == "" and not (out / "results.csv").exists()


def test_plot_path_that_is_a_folder_exits_2_before_running(tmp_path, capsys):
    out = tmp_path / "o"
    (out / "plot.png").mkdir(parents=True)
    assert main(["run", str(write_diagram(tmp_path, _spec(stop=0.01))), "-o", str(out), "-q", "--plot"]) == 2
    assert f"{out / 'plot.png'}: it is a folder" in capsys.readouterr().err
    assert not (out / "results.csv").exists()   # refused before the run


@pytest.mark.parametrize("command", [["draw", "motor_pid", "-o"],
                                     ["rlocus", "--plant", "1/s^2", "--dt", "0.1", "-o"]])
def test_other_commands_report_an_unwritable_output_without_traceback(tmp_path, command):
    (tmp_path / "file").write_text("")
    target = tmp_path / "file" / "x.png"
    proc = subprocess.run([sys.executable, "-m", "simwire.cli", *command, str(target)], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and str(tmp_path / "file") in proc.stderr
    assert "exists" in proc.stderr or "Not a directory" in proc.stderr


def test_a_full_disk_mid_run_keeps_complete_rows_and_says_why(tmp_path, monkeypatch, capsys):
    writes = []  # the "disk" takes the header and the first chunk, then half the second
    real = ResultStream._write_bytes

    def full_disk(self, data):
        writes.append(len(data))
        if len(writes) <= 2:
            return real(self, data)
        real(self, data[:len(data) // 2])  # a short write, as a filling disk does, then ENOSPC
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(ResultStream, "_write_bytes", full_disk)
    out = tmp_path / "o"
    # the Python master streams every 2048 rows (the native engine per chunk of C steps)
    argv = ["run", str(write_diagram(tmp_path, _spec(stop=10.0))), "-o", str(out), "-q", "--engine", "python"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err
    text = (out / "results.csv").read_text()
    assert text.endswith("\n")   # cut back to the last complete row
    table = _table(out)
    assert len(table) == 2048 and all(len(line.split(",")) == 3 for line in text.splitlines())
    np.testing.assert_allclose(table[:, 0], np.arange(2048) * H, atol=1e-12)
    np.testing.assert_allclose(table[:, 2], 3 * table[:, 0], atol=1e-9)
    meta = _meta(out)
    assert meta["status"] == "failed" and "No space left on device" in meta["reason"]
    assert "results.csv keeps the 2048 complete rows" in meta["reason"]
    assert meta["steps_done"] < 10_000                # the run stopped there
    assert meta["files"] == ["results.csv", "results.npz", "meta.json"]
    (out / "results.npz").unlink()   # as if it had not fitted either: read back from the CSV
    back = Result.read(out)
    np.testing.assert_array_equal(back["rec.x"], table[:, 2])


# ----------------------------------------------------------------------------- signals
def test_sigterm_writes_meta_and_npz_and_exits_143(tmp_path):
    out = tmp_path / "o"
    proc = _cli("run", "motor_pid", "-o", out, "-q", "--set", "time.stop=1000")
    wait_for(_csv_rows(out / "results.csv", 5000), "rows in results.csv")
    proc.send_signal(signal.SIGTERM)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "terminated by SIGTERM" in stderr and "Traceback" not in stderr
    meta = _meta(out)
    assert meta["status"] == "terminated" and "SIGTERM" in meta["reason"]
    table = _table(out)
    np.testing.assert_allclose(table[:, 0], np.arange(len(table)) * 1e-4, atol=1e-9)  # no gap, no torn row
    npz = np.load(out / "results.npz")
    np.testing.assert_array_equal(npz["rec.angle"], table[:, 3])


def test_sigterm_handler_is_installed_for_the_run_only(tmp_path):
    # the Python master: the native engine could finish all 10^6 steps before the signal
    model = compile_spec(tmp_path, _spec(stop=1000.0), engine="python")
    out = tmp_path / "o"
    seen = []
    previous = signal.signal(signal.SIGTERM, lambda *a: seen.append("caller's handler"))
    try:
        mine = signal.getsignal(signal.SIGTERM)
        killer = threading.Thread(target=lambda: (wait_for(_csv_rows(out / "results.csv", 3000), "rows"),
                                                  os.kill(os.getpid(), signal.SIGTERM)))
        killer.start()
        with pytest.raises(SimulationInterrupted) as info:
            model.run(out_dir=out)
        killer.join()
        assert signal.getsignal(signal.SIGTERM) is mine and seen == []   # restored, not called
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert info.value.result.meta["status"] == "terminated"
    assert _meta(out)["status"] == "terminated" and len(info.value.result.time) >= 3000


def test_a_run_in_another_thread_leaves_signals_alone(tmp_path):
    model = compile_spec(tmp_path, _spec(stop=0.01))
    before = signal.getsignal(signal.SIGTERM)
    results = []
    worker = threading.Thread(target=lambda: results.append(model.run()))
    worker.start()
    worker.join()
    assert results and results[0].completed and signal.getsignal(signal.SIGTERM) is before


def test_a_killed_npz_only_run_leaves_a_readable_checkpoint(tmp_path):
    out = tmp_path / "o"
    path = write_diagram(tmp_path, _spec(stop=2000.0))
    proc = _cli("run", path, "-o", out, "-q", "--sweep", f"g.k=linspace(1, {CSV_AUTO_COLUMNS + 6}, {CSV_AUTO_COLUMNS + 6})",
                env={**os.environ, "SIMWIRE_CHECKPOINT_S": "0"})
    wait_for(lambda: (out / "meta.json").is_file(), "a checkpoint")
    proc.kill()   # SIGKILL: no handler runs, only what is on disk counts
    proc.communicate(timeout=60)
    meta = _meta(out)
    assert meta["status"] == "running" and meta["files"] == ["results.npz", "meta.json"]
    back = Result.read(out)
    n = len(back.time)
    assert n >= meta["rows_recorded"] >= 2048   # the npz is renamed into place before meta.json
    np.testing.assert_allclose(back.time, np.arange(n) * H, atol=1e-9)
    np.testing.assert_allclose(back["rec.x"][:, 9], 10.0 * back.time, atol=1e-9)  # member 9 has k = 10
    assert back.batch_values["g.k"][9] == 10.0


# ----------------------------------------------------------------------------- numbers
def test_nonfinite_values_raise_no_numpy_warnings(tmp_path):
    spec = _spec(stop=5.0)
    spec["blocks"]["d"] = {"type": "source.step", "time": 2.5, "initial": 1, "final": 0}
    spec["blocks"]["f"] = {"type": "math.product", "ops": "*/"}
    spec["connect"] = ["c.out -> f.in1", "d.out -> f.in2", "f.out -> [x.in, g.in]", "x.out -> rec.x",
                       "g.out -> rec.g"]
    model = compile_spec(tmp_path, spec)
    before = np.geterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(NonFiniteError) as info:
            model.run()
    assert info.value.block == "f" and info.value.time == pytest.approx(2.5)
    assert [w for w in caught if issubclass(w.category, RuntimeWarning)] == []
    assert np.geterr() == before


def test_csv_numbers_are_the_shortest_round_trip_text():
    values = np.array([[2e-4, 0.1 + 0.2, -0.0, 1.0, -3.0, 1e-300, 1e22, np.nan, np.inf]])
    line = format_rows(values).strip().split(",")
    # the literals a C or Python reader prints for these doubles (repr, IEEE 754 shortest)
    assert line == ["0.0002", "0.30000000000000004", "0", "1", "-3", "1e-300", "1e+22", "nan", "inf"]
    rng = np.random.default_rng(0)
    table = rng.normal(size=(200, 7)) * 10.0 ** rng.integers(-300, 300, size=(200, 7))
    back = np.loadtxt(format_rows(table).splitlines(), delimiter=",")
    np.testing.assert_array_equal(back, table)   # bit-exact: every value reads back the same


def test_csv_written_up_to_the_column_limit_then_only_on_request(tmp_path):
    fits = ResultStream([("rec.y", 2, None)], CSV_AUTO_COLUMNS // 2, 1, tmp_path / "a")
    over = ResultStream([("rec.y", 1, None)], CSV_AUTO_COLUMNS + 1, 1, tmp_path / "b")
    forced = ResultStream([("rec.y", 1, None)], CSV_AUTO_COLUMNS + 1, 1, tmp_path / "c", csv=True)
    for s in (fits, over, forced):
        s.close({"status": "completed"})
    assert [(tmp_path / d / "results.csv").is_file() for d in "abc"] == [True, False, True]
    path = write_diagram(tmp_path, _spec(stop=0.01))
    out = tmp_path / "cli"
    assert main(["run", str(path), "-o", str(out), "-q", "--sweep", "g.k=linspace(1, 2, 40)"]) == 0  # 80 columns
    assert not (out / "results.csv").exists() and (out / "results.npz").is_file()
    assert main(["run", str(path), "-o", str(out), "-q", "--sweep", "g.k=linspace(1, 2, 40)", "--csv"]) == 0
    assert _table(out).shape == (11, 81)
