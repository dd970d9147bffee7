"""Ctrl-C keeps every step computed so far; the progress bar only shows on a terminal."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time

import numpy as np

from simwire.progress import Progress

from conftest import REPO


def test_ctrl_c_keeps_results(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "simwire.cli", "run", "motor_pid", "-o", str(out), "-q",
                             "--set", "time.stop=1000"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    csv = out / "results.csv"
    deadline = time.time() + 60
    while time.time() < deadline and (not csv.exists() or csv.stat().st_size < 200_000):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "interrupted"
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    n = len(table)
    assert n > 1000
    np.testing.assert_allclose(table[:, 0], np.arange(n) * 1e-4, atol=1e-9)  # no gap, no torn row
    npz = np.load(out / "results.npz")
    np.testing.assert_array_equal(npz["rec.angle"], table[:, 3])


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_on_terminal_only():
    tty, log = _Tty(), io.StringIO()
    for stream in (tty, log):
        bar = Progress(100, stream=stream, label="run", delay=0.0, every=0.0)
        bar.update(50)
        bar.close()
    assert "50.0%" in tty.getvalue() and "[###############" in tty.getvalue()
    assert log.getvalue() == ""
    quiet = _Tty()
    bar = Progress(100, enabled=False, stream=quiet, delay=0.0, every=0.0)
    bar.update(50)
    assert quiet.getvalue() == ""
