"""The command line: run/check/blocks/--version, output files and their conventions."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from simwire.cli import main
from simwire.results import Result

from conftest import REPO, write_diagram


def simwire(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "simwire.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


def _spec():
    return {
        "name": "vec",
        "time": {"stop": 1.0, "step": 0.1},
        "blocks": {
            "c": {"type": "source.constant", "value": [1, 2]},
            "g": {"type": "math.gain", "k": 3},
            "x": {"type": "linear.integrator"},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["c.out -> g.in", "g.out -> [x.in, rec.g]", "x.out -> rec.x"],
    }


def test_version():
    proc = simwire("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("simwire ")


def test_run_writes_the_documented_files(tmp_path):
    path = write_diagram(tmp_path, _spec())
    out = tmp_path / "out"
    proc = simwire("run", path, "-o", out, "-q")
    assert proc.returncode == 0, proc.stderr
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header == ["time", "rec.g[0]", "rec.g[1]", "rec.x[0]", "rec.x[1]"]
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    t = np.arange(11) * 0.1
    np.testing.assert_allclose(table[:, 0], t, atol=1e-15)
    np.testing.assert_allclose(table[:, 3], 3 * t, atol=1e-12)   # integral of 3*1
    np.testing.assert_allclose(table[:, 4], 6 * t, atol=1e-12)   # integral of 3*2
    npz = np.load(out / "results.npz")
    np.testing.assert_array_equal(npz["rec.x[1]"], table[:, 4])
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "completed" and meta["solver"] == "rk4" and meta["step"] == 0.1
    assert len(meta["diagram_hash"]) == 64 and "numpy" in meta["versions"]
    back = Result.read(out)
    np.testing.assert_array_equal(back.signal("rec.x")[:, 0, :], table[:, 3:5])
    assert "rec.x(end)" in proc.stdout


def test_set_and_sweep_columns(tmp_path):
    path = write_diagram(tmp_path, _spec())
    out = tmp_path / "sw"
    proc = simwire("run", path, "-o", out, "-q", "--set", "time.stop=0.5", "--sweep", "g.k=[1, 2, 4]")
    assert proc.returncode == 0, proc.stderr
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["time", "rec.g[0]@0", "rec.g[1]@0", "rec.g[0]@1"]
    npz = np.load(out / "results.npz")
    assert npz["time"][-1] == pytest.approx(0.5)
    for member, k in enumerate([1, 2, 4]):
        np.testing.assert_allclose(npz[f"rec.x[1]@{member}"], 2 * k * npz["time"], atol=1e-12)


def test_sets_file_is_one_member_per_row(tmp_path):
    path = write_diagram(tmp_path, _spec())
    sets = tmp_path / "sets.csv"
    sets.write_text("g.k\n1\n-2\n")
    out = tmp_path / "sets"
    proc = simwire("run", path, "-o", out, "-q", "--sets", sets)
    assert proc.returncode == 0, proc.stderr
    npz = np.load(out / "results.npz")
    np.testing.assert_allclose(npz["rec.g[0]@1"], -2.0)


def test_check_and_default_out_dir(tmp_path):
    path = write_diagram(tmp_path, _spec())
    proc = simwire("check", path)
    assert proc.returncode == 0 and "ok" in proc.stdout and "2 continuous states" in proc.stdout
    proc = simwire("run", path, "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "vec" / "results.csv").is_file()


def test_shipped_diagram_by_name(tmp_path):
    proc = simwire("check", "motor_pid", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr


def test_blocks_lists_every_type_with_its_declarations():
    from simwire.block import registry
    proc, everything = simwire("blocks"), simwire("blocks", "--all")
    assert proc.returncode == everything.returncode == 0
    internal = {name for name, cls in registry().items() if cls.internal}
    assert internal == {"fmu.export_input"}
    for name, cls in registry().items():
        if not name.startswith("test."):
            # types simwire makes itself (inside exported FMUs) only with --all
            assert (name in proc.stdout) == (name not in internal), name
            assert name in everything.stdout and cls.summary() in everything.stdout
    one = simwire("blocks", "control.pid")
    for word in ("kp", "ki", "kd", "N", "rad/s", "default"):
        assert word in one.stdout
    assert "Internal" in simwire("blocks", "fmu.export_input").stdout  # named, it is shown


@pytest.mark.parametrize("args, text", [
    (("run", "no_such.yaml"), "not found"),
    (("run", "motor_pid", "--set", "pid.kq=3"), "kq"),
    (("run", "motor_pid", "--sweep", "pid.kp=1:2"), "start:step:stop"),
    (("blocks", "control.pdi"), "did you mean"),
])
def test_bad_input_exits_2_without_traceback(tmp_path, args, text):
    proc = simwire(*args, cwd=tmp_path)
    assert proc.returncode == 2
    assert text in proc.stderr and "Traceback" not in proc.stderr


def test_plot_written(tmp_path):
    path = write_diagram(tmp_path, _spec())
    out = tmp_path / "p"
    proc = simwire("run", path, "-o", out, "-q", "--plot")
    assert proc.returncode == 0, proc.stderr
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_vector_sweep_and_grid(tmp_path):
    from simwire.compiler import compile
    from simwire.diagram import load_diagram
    from simwire.sweep import parse_sweeps
    path = write_diagram(tmp_path, _spec())
    batch = parse_sweeps(["c.value=[[1, 2], [3, 4]]", "g.k=linspace(1, 3, 3)"])
    assert batch.size == 6 and batch.labels[0] == "c.value=[1, 2], g.k=1"
    result = compile(load_diagram(path), batch=batch).run()
    final = result.signal("rec.x")[-1]          # (batch, width) at t = 1
    expected = [[k * v for v in vec] for vec in ([1, 2], [3, 4]) for k in (1, 2, 3)]
    np.testing.assert_allclose(final, expected, atol=1e-12)


def test_a_recording_too_large_for_memory_is_refused_before_running(tmp_path, monkeypatch, capsys):
    # 0.05 s at h = 1e-4: 501 rows x 3 members x 23 columns x 8 bytes = 0.26 MB > 0.1 MB
    monkeypatch.setenv("SIMWIRE_MAX_RECORD_GB", str(0.1 / 1024))
    args = ["run", "bldc_adaptive", "--set", "time.stop=0.05", "--monte-carlo", "plant.p=normal(1, 0.2)x3",
            "-q", "-o", str(tmp_path)]
    assert main(args) == 2
    err = capsys.readouterr().err
    rows, width = 501, 11 * 2 + 1  # eleven 2-wide signals and h_hat
    assert f"recording {rows} rows x 3 members x {width} columns needs 0.3 MB" in err
    # 0.1 MB holds 189 rows of 552 bytes: one at t0 and 188 more, so every ceil(500 / 188) = 3 steps
    assert "record every 3 steps (--every N" in err and "Traceback" not in err
    assert main(args + ["--every", "3"]) == 0
