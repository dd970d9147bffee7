"""``simwire tune``: outputs and exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from simwire.cli import main

SPEC = """\
parameters:
  pid.kp: [0, 50]
  pid.ki: [0, 100]
  pid.kd: [0, 2]
options: {particles: 5, iterations: 3, seed: 2}
cost: {type: iae, signals: [rec.reference - rec.angle]}
set: {time.stop: 0.2}
"""


def write(tmp_path, text, name="tune.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_tune_writes_json_and_report(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["tune", "motor_pid", "--spec", write(tmp_path, SPEC), "-o", str(out), "--quiet"])
    assert code == 0
    data = json.loads((out / "tune.json").read_text())
    assert data["simulations"] == 15 and data["iterations"] == 3 and data["optimizer"] == "pso"
    assert data["best_cost"] == min(data["history"]["best_cost"])
    for p in data["parameters"]:
        assert p["low"] <= p["best"] <= p["high"]
    assert data["initial"] == {"pid.kp": 9.5059, "pid.ki": 55.312, "pid.kd": 0.4084}   # motor_pid.yaml's gains
    report = (out / "report.md").read_text()
    for png in ("report-convergence.png", "report-gains.png"):
        assert png in report and (out / png).stat().st_size > 1000
    assert (out / "report.html").is_file()
    printed = capsys.readouterr().out
    assert "15 simulations" in printed and "pid.kp = " in printed


def test_command_line_overrides_the_spec(tmp_path):
    out = tmp_path / "o"
    code = main(["tune", "motor_pid", "--spec", write(tmp_path, SPEC), "-o", str(out), "-q", "--optimizer", "de",
                 "--particles", "6", "--iterations", "2", "--seed", "9"])
    data = json.loads((out / "tune.json").read_text())
    assert code == 0 and data["optimizer"] == "de" and data["simulations"] == 12
    assert data["options"]["seed"] == 9 and len(data["history"]["best_cost"]) == 2


@pytest.mark.parametrize("text, words", [
    (SPEC + "swarm: 4\n", "tune.yaml:8: unknown key 'swarm'"),
    (SPEC.replace("rec.reference - rec.angle", "rec.nothing"), "tune.yaml:6: cost signal 'rec.nothing' is not recorded"),
    (SPEC.replace("[0, 2]", "[2, 0]"), "tune.yaml:4: parameter 'pid.kd': the lower bound 2 must be below"),
])
def test_bad_specs_exit_2_with_file_and_line(tmp_path, capsys, text, words):
    code = main(["tune", "motor_pid", "--spec", write(tmp_path, text), "-o", str(tmp_path / "o"), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and words in err and "Traceback" not in err
    assert not (tmp_path / "o" / "tune.json").exists()


def test_missing_spec_or_diagram_exit_2(tmp_path, capsys):
    assert main(["tune", "motor_pid", "--spec", str(tmp_path / "none.yaml"), "-q"]) == 2
    assert "tuning spec not found" in capsys.readouterr().err
    assert main(["tune", str(tmp_path / "none.yaml"), "--spec", write(tmp_path, SPEC), "-q"]) == 2


def test_bad_numbers_on_the_command_line_exit_2(tmp_path):
    with pytest.raises(SystemExit) as info:
        main(["tune", "motor_pid", "--spec", write(tmp_path, SPEC), "--particles", "0"])
    assert info.value.code == 2


def test_tuned_gains_beat_the_trial_and_error_pid_on_iae(tmp_path):
    """An independent check of the written gains: re-simulate them with simwire run's API."""
    import simwire
    out = tmp_path / "out"
    spec = SPEC.replace("particles: 5, iterations: 3", "particles: 10, iterations: 15")
    assert main(["tune", "motor_pid", "--spec", write(tmp_path, spec), "-o", str(out), "-q"]) == 0
    best = json.loads((out / "tune.json").read_text())["best"]
    iae = []
    for gains in ({"pid.kp": 9.5059, "pid.ki": 55.312, "pid.kd": 0.4084}, best):
        r = simwire.simulate("motor_pid", overrides={**gains, "time.stop": 0.2})
        e = np.abs(r["rec.reference"] - r["rec.angle"])
        iae.append(float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(r.time))))
    assert iae[1] < 0.6 * iae[0]
