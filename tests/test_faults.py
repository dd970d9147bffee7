"""Fault handling: a failing block stops the run, names block and time, and keeps results."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from simwire.errors import BlockRuntimeError, NonFiniteError

from conftest import REPO, run_spec, write_diagram


def _spec(mode, recorded=True):
    connect = ["u.out -> f.in", "f.out -> x.in", "x.out -> rec.x"]
    if recorded:
        connect.append("f.out -> rec.f")
    return {
        "name": "fault",
        "time": {"stop": 5.0, "step": 0.01},
        "blocks": {
            "u": {"type": "source.constant", "value": 1.0},
            "f": {"type": "test.fault", "time": 2.5, "mode": mode},
            "x": {"type": "linear.integrator"},
            "rec": {"type": "sink.recorder"},
        },
        "connect": connect,
    }


@pytest.mark.parametrize("mode, recorded", [("raise", True), ("nan", True), ("nan", False)])
def test_fault_names_block_and_time_and_keeps_results(tmp_path, mode, recorded):
    out = tmp_path / "out"
    with pytest.raises(BlockRuntimeError) as info:
        run_spec(tmp_path, _spec(mode, recorded), out_dir=out)
    err = info.value
    assert err.block == "f"
    assert err.time == pytest.approx(2.5)
    assert "block 'f'" in str(err) and "t = 2.5" in str(err)
    if mode == "nan":
        assert isinstance(err, NonFiniteError)
    # every step before the fault is on disk, as CSV and as npz, and in the attached result
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    expected_t = np.arange(250) * 0.01
    np.testing.assert_allclose(table[:, 0], expected_t, atol=1e-12)
    np.testing.assert_allclose(table[:, 1], expected_t, atol=1e-9)  # x = integral of 1
    npz = np.load(out / "results.npz")
    np.testing.assert_allclose(npz["rec.x"], expected_t, atol=1e-9)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "failed" and "block 'f'" in meta["reason"]
    assert len(err.result.time) == 250


def test_cli_failed_run_exits_1_without_traceback(tmp_path):
    # built-in blocks only (the CLI runs in a fresh process): 1 / 0 from t = 2.5 on
    spec = _spec("nan")
    spec["blocks"]["d"] = {"type": "source.step", "time": 2.5, "initial": 1, "final": 0}
    spec["blocks"]["f"] = {"type": "math.product", "ops": "*/"}
    spec["connect"] = ["u.out -> f.in1", "d.out -> f.in2", "f.out -> x.in", "x.out -> rec.x"]
    path = write_diagram(tmp_path, spec)
    proc = subprocess.run([sys.executable, "-m", "simwire.cli", "run", str(path), "-o", str(tmp_path / "o"),
                           "-q"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert "block 'f'" in proc.stderr and "t = 2.5" in proc.stderr
    assert "250 samples" in proc.stderr
