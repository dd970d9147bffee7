"""Ctrl-C keeps every step computed so far; the progress bar only shows on a terminal."""

from __future__ import annotations

import io
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from simwire.progress import Progress

from conftest import REPO


ROWS = 2000          # data rows on disk before Ctrl-C: well past the first streamed chunk
TIMEOUT = 300        # s; generous, the machine may be loaded, the wait ends as soon as it can


def _csv_rows(path) -> int:
    """Complete data rows written so far (newlines after the header's)."""
    try:
        return max(0, path.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def _wait_for_rows(proc, csv, rows):
    """Wait until ``csv`` holds ``rows`` complete rows; fail if the run ends or stalls first."""
    deadline = time.monotonic() + TIMEOUT
    while _csv_rows(csv) < rows:
        if proc.poll() is not None:
            pytest.fail(f"the run ended (exit {proc.returncode}) before it was interrupted:\n"
                        f"{proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"{csv} had {_csv_rows(csv)} rows after {TIMEOUT} s, {rows} expected")
        time.sleep(0.05)


def test_ctrl_c_keeps_results(tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "simwire.cli", "run", "motor_pid", "-o", str(out), "-q",
                             "--set", "time.stop=1000"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    csv = out / "results.csv"
    _wait_for_rows(proc, csv, ROWS)
    proc.send_signal(signal.SIGINT)
    _stdout, stderr = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "interrupted"
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    n = len(table)
    assert n >= ROWS                        # every row written before the interrupt is kept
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
