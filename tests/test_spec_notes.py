"""Notes when a result misses what was asked: a design off its step spec, tuned gains on their bounds.

Expected values come from python-control (``step_info``, ``zeros``) and from the written
``tune.json``, not from the code that writes the notes.
"""

from __future__ import annotations

import json

import control as ct
import numpy as np
import pytest

from simwire.analysis import design
from simwire.cli import main

KNEE = ("3.492/s^2", "pd")
KNEE_SPEC = dict(overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh")
KNEE_ARGS = ["design", "pd", "--plant", "3.492/s^2", "--dt", "1/69.9", "--hold", "foh",
             "--overshoot", "20", "--rise-time", "0.041"]


# ----------------------------------------------------------------------------- design
def test_knee_design_reports_its_overshoot_miss_against_step_info():
    d = design(*KNEE, **KNEE_SPEC)
    info = ct.step_info(d.closed_loop)            # sampled response, as for a discrete loop
    misses = {m.quantity: m for m in d.misses}
    assert set(misses) == {"overshoot", "rise time 10-90 %"}
    over, rise = misses["overshoot"], misses["rise time 10-90 %"]
    assert over.asked == 20 and over.achieved == pytest.approx(info["Overshoot"], rel=1e-9)
    assert info["Overshoot"] > 40                 # the 2x miss of the issue
    assert rise.asked == 0.041 and rise.achieved == pytest.approx(info["RiseTime"], rel=1e-9)
    # the note says by how much, and names the PD's zero, which is a zero of the closed loop
    assert np.min(np.abs(ct.zeros(d.closed_loop) - d.zero)) < 1e-9
    for words in (f"{info['Overshoot']:.4g} % for 20 % asked", f"({info['Overshoot'] / 20:.2f}x)",
                  "the zero the PD adds", f"z = {d.zero:.4g}"):
        assert words in d.note
    exported = d.as_dict()
    assert exported["note"] == d.note
    assert exported["spec_misses"][0]["achieved"] == pytest.approx(info["Overshoot"], rel=1e-9)


def test_continuous_design_with_a_close_zero_misses_and_says_so():
    d = design("1/(s*(s+2))", "pd", overshoot=10, rise_time=0.5, formulas="standard")
    info = ct.step_info(d.closed_loop, T=np.linspace(0, 5, 50001))   # fine grid: little interpolation error
    over = next(m for m in d.misses if m.quantity == "overshoot")
    assert over.achieved == pytest.approx(info["Overshoot"], rel=1e-3) and info["Overshoot"] > 11
    assert "the zero the PD adds at s = " in d.note


def test_design_that_meets_its_spec_has_no_note():
    # the plant's own pole pair nearly passes through the design point: the PD zero lands
    # far to the left (about -99) and the loop is practically second order
    d = design("1/(s*(s+4.2))", "pd", overshoot=10, rise_time=0.5, formulas="standard")
    info = ct.step_info(d.closed_loop, T=np.linspace(0, 5, 50001))
    assert abs(info["Overshoot"] - 10) < 0.5 and abs(info["RiseTime"] - 0.5) < 0.05
    assert d.misses == [] and d.note is None and d.as_dict()["spec_misses"] == []


def test_design_command_prints_the_note(capsys):
    assert main(KNEE_ARGS) == 0
    out = capsys.readouterr().out
    assert "note: the design misses its spec: overshoot 41.79 % for 20 % asked" in out
    assert main(["design", "pd", "--plant", "1/(s*(s+4.2))", "--overshoot", "10", "--rise-time", "0.5",
                 "--formulas", "standard"]) == 0
    assert "note:" not in capsys.readouterr().out


# ----------------------------------------------------------------------------- tune
SPEC = """\
parameters:
  pid.kp: [{kp}]
  pid.ki: [{ki}]
  pid.kd: [{kd}]
options: {{particles: 5, iterations: {iterations}, seed: 2}}
cost: {{type: iae, signals: [rec.reference - rec.angle]}}
set: {{time.stop: 0.2}}
"""


def _tune(tmp_path, capsys, **bounds):
    spec = tmp_path / "tune.yaml"
    spec.write_text(SPEC.format(**bounds))
    assert main(["tune", "motor_pid", "--spec", str(spec), "-o", str(tmp_path / "o"), "-q"]) == 0
    data = json.loads((tmp_path / "o" / "tune.json").read_text())
    on = {}   # the brief's rule, applied to the numbers written: within 1e-6 relative of a bound
    for p in data["parameters"]:
        for side, bound in (("lower", p["low"]), ("upper", p["high"])):
            if abs(p["best"] - bound) <= 1e-6 * max(abs(bound), p["high"] - p["low"]):
                on[p["name"]] = side
    return capsys.readouterr().out, on, data


def test_tune_names_every_gain_left_on_a_bound(tmp_path, capsys):
    # motor_pid wants far more integral and derivative action than these bounds allow
    out, on, data = _tune(tmp_path, capsys, kp="0, 1", ki="0, 1", kd="0, 2", iterations=4)
    assert on == {"pid.ki": "upper", "pid.kd": "upper"}          # from tune.json's numbers
    [note] = [line for line in out.splitlines() if line.startswith("note:")]
    for name, side in on.items():
        assert f"{name} = {data['best'][name]:.6g} (its {side} bound)" in note
    assert "pid.kp" not in note and "widen those bounds" in note
    assert [b["name"] for b in data["at_bounds"]] == ["pid.ki", "pid.kd"]


def test_tune_with_gains_inside_the_bounds_has_no_note(tmp_path, capsys):
    # one iteration: the best of the uniform initial swarm, strictly inside the box
    out, on, _data = _tune(tmp_path, capsys, kp="5, 15", ki="30, 80", kd="0.2, 0.6", iterations=1)
    assert on == {} and "note:" not in out
