"""C of the Kim & Oh leg blocks (``blocks/leg.py``) for the native engine.

Expected values: the Python master on the same compiled diagram.  Each block's C is its
numpy arithmetic operation for operation, so the engines agree to rounding (libm's and
numpy's sin/cos may differ in the last bit); the bound is 1e-12 relative to the signal's
size, as in ``test_native_linear.py``.  Every block is run in both angle conventions, with
its optional hip-acceleration inputs open and connected, unbatched and on a sweep of its
physical parameters (and initial values), for each fixed-step solver.
"""

from __future__ import annotations

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.compiler import Batch, compile
from simwire.diagram import load_diagram

from conftest import assert_same_results as assert_same, load_text as write, member_spread
from conftest import run_both_engines as both

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

SOLVERS = ["rk4", "heun", "euler"]
CONVENTIONS = ["paper", "winter"]


def hip_lines(block, hip):
    """Connections of the hip accelerations (none: the optional inputs stay open)."""
    return f"  - hax.out -> {block}.hip_ax\n  - hay.out -> {block}.hip_ay\n" if hip else ""


def leg_text(template, block, conv, hip, **values):
    """``template`` in convention ``conv``, the hip accelerations into ``block`` when ``hip``."""
    return template.format(conv=conv, hip=hip_lines(block, hip), hip_sources=HIP_SOURCES if hip else "",
                           **values)


def every_case(test):
    """``test`` for each solver, both conventions, hip inputs open and connected."""
    for name, values in (("hip", [False, True]), ("conv", CONVENTIONS), ("solver", SOLVERS)):
        test = pytest.mark.parametrize(name, values)(test)
    return test


def check(tmp_path, text, sweep, solver, spread):
    """Python vs native, unbatched and on ``sweep``; the sweep must move ``spread``."""
    d = write(tmp_path, text)
    for batch in (None, sweep):
        py, nat = both(d, batch=batch, solver=solver, run={"record_every": 2, "states": True})
        assert_same(py, nat)
        assert np.all(np.isfinite(nat[spread]))
    assert member_spread(nat, spread) > 1e-4


# winter angles are the paper's + pi/2: the initial values of both give the same motion
def offset(convention):
    return 0.5 * np.pi if convention == "winter" else 0.0


HIP_SOURCES = """
  hax:  {type: source.sine, amplitude: 2.5, frequency: 1.7, phase: 0.4, bias: 0.3}
  hay:  {type: source.sine, amplitude: 1.5, frequency: 2.3, phase: -0.2, bias: -0.2}
"""

# ---------------------------------------------------------------------- plant.leg_2link
LEG = """
name: leg
time: {{stop: 0.6, step: 1e-3, solver: rk4}}
blocks:
  uh:   {{type: source.sine, amplitude: 6.0, frequency: 1.3, phase: 0.2, bias: 1.0}}
  uk:   {{type: source.step, time: 0.2, initial: -1.5, final: 2.0}}
{hip_sources}
  leg:  {{type: plant.leg_2link, convention: {conv}, thigh0: {th0}, leg0: {lg0}, thigh_rate0: 0.8, leg_rate0: -1.2}}
  rec:  {{type: sink.recorder}}
connect:
  - uh.out -> leg.hip_torque
  - uk.out -> leg.knee_torque
{hip}  - leg.thigh_angle -> rec.thigh
  - leg.leg_angle -> rec.leg
  - leg.thigh_rate -> rec.thigh_rate
  - leg.leg_rate -> rec.leg_rate
  - leg.knee_angle -> rec.knee
  - leg.knee_rate -> rec.knee_rate
"""

LEG_SWEEP = Batch(size=3, values={
    "leg.m1": [5.67, 4.0, 7.5], "leg.m2": [3.46, 2.5, 4.2], "leg.I1": [0.0583, 0.04, 0.09],
    "leg.I2": [0.057, 0.03, 0.08], "leg.a1": [0.1359, 0.12, 0.16], "leg.a2": [0.2575, 0.2, 0.3],
    "leg.l1": [0.314, 0.28, 0.36], "leg.g": [9.8, 9.81, 1.62], "leg.leg_rate0": [-1.2, 0.0, 2.0],
    "uh.amplitude": [6.0, 3.0, 9.0]})


@every_case
def test_leg_2link_equals_python(tmp_path, solver, conv, hip):
    o = offset(conv)
    text = leg_text(LEG, "leg", conv, hip, th0=0.3 + o, lg0=-0.1 + o)
    check(tmp_path, text, LEG_SWEEP, solver, "rec.knee")


# ---------------------------------------------------------------------- dynamics.leg_2link_inverse
# angles, rates and accelerations of a sinusoidal motion (consistent or not, the block
# does not care; these are)
INVERSE = """
name: inverse
time: {{stop: 0.5, step: 2e-3, solver: rk4}}
blocks:
  th1:  {{type: source.sine, amplitude: 0.5, frequency: 1.1, phase: 0.3, bias: {b1}}}
  w1:   {{type: source.sine, amplitude: 3.46, frequency: 1.1, phase: 1.8708}}
  al1:  {{type: source.sine, amplitude: -23.9, frequency: 1.1, phase: 0.3}}
  th2:  {{type: source.sine, amplitude: 0.9, frequency: 1.4, phase: -0.6, bias: {b2}}}
  w2:   {{type: source.sine, amplitude: 7.92, frequency: 1.4, phase: 0.9708}}
  al2:  {{type: source.sine, amplitude: -69.6, frequency: 1.4, phase: -0.6}}
{hip_sources}
  inv:  {{type: dynamics.leg_2link_inverse, convention: {conv}}}
  rec:  {{type: sink.recorder}}
connect:
  - th1.out -> inv.thigh_angle
  - w1.out -> inv.thigh_rate
  - al1.out -> inv.thigh_acc
  - th2.out -> inv.leg_angle
  - w2.out -> inv.leg_rate
  - al2.out -> inv.leg_acc
{hip}  - inv.hip_torque -> rec.hip_torque
  - inv.knee_torque -> rec.knee_torque
"""

INVERSE_SWEEP = Batch(size=3, values={
    "inv.m1": [5.67, 4.0, 7.5], "inv.m2": [3.46, 2.5, 4.2], "inv.I1": [0.0583, 0.04, 0.09],
    "inv.I2": [0.057, 0.03, 0.08], "inv.a1": [0.1359, 0.12, 0.16], "inv.a2": [0.2575, 0.2, 0.3],
    "inv.l1": [0.314, 0.28, 0.36], "inv.g": [9.8, 9.81, 1.62], "th1.frequency": [1.1, 0.9, 1.5]})


@every_case
def test_leg_2link_inverse_equals_python(tmp_path, solver, conv, hip):
    o = offset(conv)
    text = leg_text(INVERSE, "inv", conv, hip, b1=0.2 + o, b2=-0.3 + o)
    check(tmp_path, text, INVERSE_SWEEP, solver, "rec.hip_torque")


# ---------------------------------------------------------------------- plant.knee_swing
KNEE = """
name: knee
time: {{stop: 0.6, step: 1e-3, solver: rk4}}
blocks:
  uk:   {{type: source.sine, amplitude: 4.0, frequency: 0.9, phase: 0.5, bias: -0.5}}
  th1:  {{type: source.sine, amplitude: 0.5, frequency: 1.1, phase: 0.3, bias: {b1}}}
  w1:   {{type: source.sine, amplitude: 3.46, frequency: 1.1, phase: 1.8708}}
  al1:  {{type: source.sine, amplitude: -23.9, frequency: 1.1, phase: 0.3}}
{hip_sources}
  knee: {{type: plant.knee_swing, convention: {conv}, leg0: {lg0}, leg_rate0: 0.7}}
  rec:  {{type: sink.recorder}}
connect:
  - uk.out -> knee.torque
  - th1.out -> knee.thigh_angle
  - w1.out -> knee.thigh_rate
  - al1.out -> knee.thigh_acc
{hip}  - knee.leg_angle -> rec.leg
  - knee.leg_rate -> rec.leg_rate
  - knee.knee_angle -> rec.knee
  - knee.knee_rate -> rec.knee_rate
"""

KNEE_SWEEP = Batch(size=3, values={
    "knee.m2": [3.46, 2.5, 4.2], "knee.I2": [0.057, 0.03, 0.08], "knee.a2": [0.2575, 0.2, 0.3],
    "knee.l1": [0.314, 0.28, 0.36], "knee.g": [9.8, 9.81, 1.62], "knee.leg0": [0.0, 0.4, -0.3],
    "uk.amplitude": [4.0, 1.0, 8.0]})


@every_case
def test_knee_swing_equals_python(tmp_path, solver, conv, hip):
    o = offset(conv)
    sweep = KNEE_SWEEP
    if conv == "winter":  # the swept initial leg angle in Winter's convention
        sweep = Batch(size=3, values={**KNEE_SWEEP.values, "knee.leg0": [o, 0.4 + o, -0.3 + o]})
    text = leg_text(KNEE, "knee", conv, hip, b1=0.2 + o, lg0=-0.1 + o)
    check(tmp_path, text, sweep, solver, "rec.leg")


# ---------------------------------------------------------------------- all three chained
def test_conventions_give_the_same_motion_natively(tmp_path):
    """The C applies the convention's offset: winter angles are the paper's + pi/2."""
    runs = {}
    for conv in CONVENTIONS:
        o = offset(conv)
        text = leg_text(LEG, "leg", conv, True, th0=0.3 + o, lg0=-0.1 + o)
        runs[conv] = compile(write(tmp_path, text), engine="native").run()
    a, b = runs["paper"], runs["winter"]
    for name in ("rec.thigh", "rec.leg"):
        assert np.allclose(a[name] + 0.5 * np.pi, b[name], rtol=0, atol=1e-12)
    for name in ("rec.knee", "rec.thigh_rate", "rec.knee_rate"):
        assert np.allclose(a[name], b[name], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- shipped diagrams
@pytest.mark.winter
@pytest.mark.parametrize("name", ["knee_torques", "knee_inverse"])
def test_shipped_knee_diagrams_equal_python(name):
    """Winter's tables (source.table) through the leg blocks: natively as on the master,
    and on a sweep of the leg's parameters."""
    from simwire.diagram import find_diagram
    d = load_diagram(find_diagram(name))
    block = "leg" if name == "knee_torques" else "torques"
    sweep = Batch(size=2, values={f"{block}.m2": [3.46, 3.0], f"{block}.a2": [0.2575, 0.3]})
    for batch in (None, sweep):
        py, nat = both(d, batch=batch)
        assert_same(py, nat)
    assert member_spread(nat, "rec.knee_torque") > 1e-3
