"""simwire linearize / rlocus / design: printed numbers, files and exit codes."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from simwire.cli import main

from conftest import REPO

PAPER = ["design", "pd", "--plant", "3.492/s^2", "--dt", "1/69.9", "--hold", "foh",
         "--overshoot", "20", "--rise-time", "0.041"]


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def row(out, key):
    """The value column of a printed table row."""
    line = next(l for l in out.splitlines() if l.strip().startswith(key))
    return line.strip()[len(key):].strip()


def test_design_pd_prints_the_paper_numbers(capsys):
    code, out, err = run(capsys, *PAPER)
    assert code == 0, err
    assert float(row(out, "Ko (kp)")) == pytest.approx(314.6, abs=0.5)
    assert float(row(out, "Kt (kd)").split()[0]) == pytest.approx(8.27, abs=0.05)
    assert float(row(out, "zeta")) == pytest.approx(0.456, abs=1e-3)
    assert float(row(out, "closed-loop gain")) == pytest.approx(0.0961, abs=1e-4)
    assert row(out, "closed-loop poles") == "0.102, 0.6918-0.3624j, 0.6918+0.3624j"
    assert row(out, "closed-loop zeros") == "-3.732, -0.2679, 0.6475"
    assert float(row(out, "step overshoot").split()[0]) == pytest.approx(41.8, abs=0.3)
    assert row(out, "desired pole z") == "0.691798 +- 0.362406j"


def test_design_writes_json_and_figures(capsys, tmp_path):
    code, out, err = run(capsys, *PAPER, "-o", tmp_path / "d")
    assert code == 0, err
    doc = json.loads((tmp_path / "d" / "design.json").read_text())
    assert doc["gains"]["Ko"] == pytest.approx(314.6, abs=0.5)
    assert doc["closed_loop"]["gain"] == pytest.approx(0.0961, abs=1e-4)
    assert doc["spec"]["formulas"] == "paper" and doc["dt"] == pytest.approx(1 / 69.9)
    for name in ("rlocus.png", "step.png"):
        assert (tmp_path / "d" / name).stat().st_size > 10_000


def test_design_standard_formulas_and_pid(capsys):
    code, out, _ = run(capsys, *PAPER, "--formulas", "standard")
    assert code == 0 and float(row(out, "Ko (kp)")) == pytest.approx(314.86, abs=0.05)
    code, out, _ = run(capsys, "design", "pid", "--plant", "1/(s*(s+2))", "--overshoot", "10",
                       "--rise-time", "0.5", "--formulas", "standard")
    assert code == 0
    assert {"kp", "ki", "kd"} <= {l.split()[0] for l in out.splitlines() if l.strip()}


def test_linearize_motor_pid(capsys, tmp_path):
    out_file = tmp_path / "lin.json"
    code, out, err = run(capsys, "linearize", "motor_pid", "--input", "motor.voltage",
                         "--output", "motor.angle", "-o", out_file)
    assert code == 0, err
    # Km / (Jm La) = 527.5, den s^3 + (Ra/La + Bm/Jm) s^2 + ((Bm Ra + Km Kb)/(Jm La)) s
    assert "num: 527.5" in out
    assert "den: 1 s^3 + 25.001 s^2 + 333.933 s" in out
    assert "DC gain: inf" in out
    doc = json.loads(out_file.read_text())
    ch = doc["channels"][0]
    assert ch["input"] == "motor.voltage" and ch["output"] == "motor.angle"
    np.testing.assert_allclose(ch["den"], [1, 0.3 / 12e-3 + 1e-4 / 0.1, (1e-4 * 0.3 + 0.633**2) / (0.1 * 12e-3), 0],
                               rtol=1e-6, atol=1e-6)
    assert len(doc["A"]) == 5


def test_rlocus_prints_gains_and_writes_png(capsys, tmp_path):
    png = tmp_path / "rl.png"
    code, out, err = run(capsys, "rlocus", "--plant", "3.492/s^2", "--dt", "1/69.9", "--hold", "foh",
                         "--controller", "(z-0.647532)/z", "--gain", "892.565", "-o", png)
    assert code == 0, err
    line = next(l for l in out.splitlines() if l.strip().startswith("892.565"))
    poles = [complex(p.replace(" ", "")) for p in line.split(None, 1)[1].split(",")]
    np.testing.assert_allclose(sorted(p.real for p in poles), [0.102, 0.6918, 0.6918], atol=5e-4)
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("args, message", [
    (["design", "pd", "--plant", "3.492/s^", "--overshoot", "20", "--rise-time", "0.04"], "bad transfer function"),
    (["design", "pd", "--plant", "__import__('os')", "--overshoot", "20", "--rise-time", "0.04"], "not allowed"),
    (["design", "pd", "--plant", "1/s^2", "--overshoot", "150", "--rise-time", "0.04"], "overshoot"),
    (["design", "pd", "--plant", "1/s^2", "--dt", "abc", "--overshoot", "20", "--rise-time", "0.04"], "abc"),
    (["rlocus", "--plant", "z/(z-1)"], "sample time"),
    (["rlocus", "--plant", "1/s", "--controller", "(z+1)/z"], "sample time"),
    (["linearize", "motor_pid", "--input", "motor.volts", "--output", "motor.angle"], "no port"),
    (["linearize", "nothere.yaml", "--input", "a.b", "--output", "c.d"], "nothere"),
])
def test_bad_input_exits_2_without_traceback(capsys, args, message):
    code, out, err = run(capsys, *args)
    assert code == 2
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize("args", [["design", "pd", "--plant", "1/s^2"], ["linearize", "motor_pid"],
                                  ["rlocus"], ["design", "pdd", "--plant", "1/s"]])
def test_missing_arguments_exit_2(capsys, args):
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "required" in err or "invalid choice" in err


def test_help_teaches_with_examples():
    proc = subprocess.run([sys.executable, "-m", "simwire.cli", "design", "--help"], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0
    assert "examples:" in proc.stdout and "--rise-time 0.041" in proc.stdout
    assert re.search(r"Ko \+ Kt \(1 - z\^-1\)/T", proc.stdout)
    for command in ("linearize", "rlocus"):
        text = subprocess.run([sys.executable, "-m", "simwire.cli", command, "--help"], capture_output=True,
                              text=True, cwd=REPO).stdout
        assert "examples:" in text and f"simwire {command}" in text
