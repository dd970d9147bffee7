"""kinematics.serial_ik (issue 13): the thesis's Table 3.3 inverse kinematics as a block.

Expected values are independent of simwire: the thesis's closed-form forward kinematics
(eq. 3.12) and appendix A's ``fwd_kin`` (its standard DH matrices with its own numbers),
both written out here; simwire's forward kinematics is checked alongside.
"""

from __future__ import annotations

import numpy as np
import pytest

from simwire.errors import BlockRuntimeError, DiagramError
from simwire.robotics import load_arm
from simwire.testing import make_block

from conftest import DIAGRAMS, load_text, run_both_engines

MODEL = DIAGRAMS / "models" / "exo_arm.yaml"
TOL_MM = 1e-9


def eq_3_12(q):
    """Eq. (3.12)'s Px, Py, Pz (mm) for joint angles ``q`` (rad, ``(B, 3)``)."""
    a2, a3, d2, d3, k = 335.2, 224.8, 70.0, 19.8, 75.0
    s1, s2, s3 = np.sin(q).T
    c1, c2, c3 = np.cos(q).T
    return np.stack([a3 * (s1 * s3 - c1 * c3 * s2) - d2 * s1 + d3 * c1 * c2 - a2 * c1 * s2,
                     d2 * c1 - a3 * (c1 * s3 + c3 * s1 * s2) + d3 * c2 * s1 - a2 * s1 * s2,
                     -k - a2 * c2 - d3 * s2 - a3 * c2 * c3], axis=1)


def appendix_a(q):
    """Appendix A's ``fwd_kin(q1, q2, q3)`` (mm): its T01 T12 T23 T34 with its constants."""
    a = [0.0, 0.0, 335.2, 224.8]
    alpha = [0.0, -np.pi / 2, -np.pi / 2, 0.0]
    d = [0.0, 70.0, -19.8, 0.0]
    k2 = -75.0
    out = []
    for q1, q2, q3 in q:
        T = np.eye(4)
        for i, qi in enumerate([q1, np.pi / 2 + q2, q3, 0.0]):
            ca, sa, ct, st = np.cos(alpha[i]), np.sin(alpha[i]), np.cos(qi), np.sin(qi)
            A = np.array([[ct, -st, 0, a[i]], [st * ca, ct * ca, -sa, -sa * d[i]],
                          [st * sa, ct * sa, ca, ca * d[i] + (k2 if i == 1 else 0.0)], [0, 0, 0, 1]])
            T = T @ A
        out.append(T[:3, 3])
    return np.array(out)


def ik(P, **params):
    blk = make_block("kinematics.serial_ik", {"model": str(MODEL), "unit": "mm", **params},
                     {"position": 3}, batch=len(P))
    return blk.outputs(0.0, None, [np.asarray(P, dtype=float)], blk.p)[0]


def poses(rng, n, q2, q3):
    return np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(*q2, n), rng.uniform(*q3, n)])


# the four branches and joint ranges on them: shoulder by the sign of x in frame 1
# (negative for theta2 above ~7 deg), elbow by the sign of theta3 - atan2(-d2, a2) = theta3 + 11.8 deg
BRANCHES = {("negative", "positive"): ((0.2, 2.9), (-0.15, 2.9)),
            ("positive", "positive"): ((-2.9, -0.05), (-0.15, 2.9)),
            ("negative", "negative"): ((0.2, 2.9), (-3.0, -0.3)),
            ("positive", "negative"): ((-2.9, -0.05), (-3.0, -0.3))}


def test_fk_of_ik_is_the_target_and_ik_of_fk_the_pose_on_the_default_branch():
    rng = np.random.default_rng(13)
    q = poses(rng, 300, *BRANCHES[("negative", "positive")])
    target = eq_3_12(q)                         # the thesis's own forward kinematics
    q_ik = ik(target)
    assert np.abs(eq_3_12(q_ik) - target).max() < TOL_MM
    assert np.abs(appendix_a(q_ik) - target).max() < TOL_MM
    assert np.abs(load_arm(MODEL).end_effector(q_ik) * 1000 - target).max() < TOL_MM
    assert np.abs(q_ik - q).max() < 1e-9        # IK(FK(q)) = q on the branch the block selects
    assert np.all((q_ik >= -np.pi) & (q_ik < np.pi))


@pytest.mark.parametrize("shoulder,elbow", list(BRANCHES))
def test_each_branch_recovers_its_poses(shoulder, elbow):
    rng = np.random.default_rng(hash((shoulder, elbow)) % 2**32)
    q = poses(rng, 100, *BRANCHES[(shoulder, elbow)])
    target = appendix_a(q)
    q_ik = ik(target, shoulder=shoulder, elbow=elbow)
    assert np.abs(q_ik - q).max() < 1e-9
    assert np.abs(eq_3_12(q_ik) - target).max() < TOL_MM


def test_the_thesis_test_poses_are_on_the_default_branch():
    q = np.radians([[20, 70, 55], [80, 65, 55], [37, 93, 27]])     # Figs. 4.1, 4.3, 4.5
    assert np.abs(np.degrees(ik(eq_3_12(q))) - np.degrees(q)).max() < 1e-10


def test_numeric_method_solves_from_its_guess():
    rng = np.random.default_rng(3)
    guess = np.array([0.3, 1.2, 0.9])
    q = guess + rng.uniform(-0.4, 0.4, (60, 3))
    target = eq_3_12(q)
    q_num = ik(target, method="numeric", q_guess=guess.tolist())
    assert np.abs(eq_3_12(q_num) - target).max() < 1e-6       # the block's tolerance: 1e-9 m
    assert np.abs(q_num - q).max() < 1e-9                       # the solution nearest the guess
    assert np.abs(q_num - ik(target)).max() < 1e-9              # = the closed form's


@pytest.mark.parametrize("target,method,why", [
    ([2000.0, 0.0, 0.0], "analytic", "elbow cannot"),             # beyond a2 + a3 + offsets
    ([0.0, 0.0, -400.0], "analytic", "closer to the shoulder's axis"),
    ([2000.0, 0.0, 0.0], "numeric", "residual above"),
])
def test_unreachable_target_is_a_clear_error(target, method, why):
    with pytest.raises(BlockRuntimeError, match=f"out of reach of exo_arm: .*{why}"):
        ik([target], method=method)


@pytest.mark.parametrize("method", ["analytic", "numeric"])
def test_unreachable_target_stops_both_engines(tmp_path, method):
    text = f"""\
name: ik_far
time: {{stop: 0.01, step: 1e-3}}
blocks:
  x:   {{type: source.ramp, slope: [0, 0, 0], initial: [19.8, 70.0, -635.0]}}
  far: {{type: source.step, time: 0.0045, initial: [0, 0, 0], final: [2000, 0, 0]}}
  s:   {{type: math.sum, signs: "++"}}
  ik:  {{type: kinematics.serial_ik, model: {MODEL}, unit: mm, method: {method}, shoulder: positive}}
  rec: {{type: sink.recorder}}
connect:
  - x.out -> s.in1
  - far.out -> s.in2
  - s.out -> ik.position
  - ik.q -> rec.q
"""
    for engine in ("python", "native"):
        from simwire.compiler import compile as compile_model
        model = compile_model(load_text(tmp_path, text), engine=engine)
        with pytest.raises(BlockRuntimeError, match="out of reach") as info:
            model.run()
        assert info.value.block == "ik" and abs(info.value.time - 0.005) < 1e-12


def test_native_equals_python_for_both_methods(tmp_path):
    text = f"""\
name: ik_both
time: {{stop: 0.05, step: 1e-3}}
blocks:
  s:   {{type: source.sine, amplitude: [0.5, 0.4, 0.6], frequency: [3.0, 5.0, 7.0], bias: [0.3, 1.2, 0.9]}}
  fk:  {{type: kinematics.serial_fk, model: {MODEL}}}
  a:   {{type: kinematics.serial_ik, model: {MODEL}}}
  n:   {{type: kinematics.serial_ik, model: {MODEL}, method: numeric, q_guess: [0.3, 1.2, 0.9]}}
  rec: {{type: sink.recorder}}
connect:
  - s.out -> [fk.q, rec.q]
  - fk.position -> [a.position, n.position]
  - a.q -> rec.a
  - n.q -> rec.n
"""
    py, nat = run_both_engines(load_text(tmp_path, text))
    q = py.signal("rec.q")
    for name in ("rec.a", "rec.n"):
        assert np.abs(py.signal(name) - q).max() < 1e-9
        assert np.abs(nat.signal(name) - py.signal(name)).max() <= 1e-12


def test_analytic_needs_the_thesis_shape_and_auto_falls_back(tmp_path):
    planar = tmp_path / "planar.yaml"
    planar.write_text("name: planar3\nframes:\n"
                      "  - {joint: revolute, alpha: 0, a: 0, d: 0}\n"
                      "  - {joint: revolute, alpha: pi/2, a: 0.1, d: 0}\n"
                      "  - {joint: revolute, alpha: 0, a: 0.3, d: 0}\n"
                      "  - {joint: fixed, alpha: 0, a: 0.25, d: 0}\n")
    with pytest.raises(DiagramError, match="not of the thesis's shape: row 2 needs alpha = -pi/2"):
        make_block("kinematics.serial_ik", {"model": str(planar), "method": "analytic"}, {"position": 3})
    blk = make_block("kinematics.serial_ik", {"model": str(planar), "q_guess": [0.1, 0.5, 0.5]}, {"position": 3})
    assert blk.geo is None                          # auto chose the numeric method
    # independent forward kinematics of that arm (modified DH by hand)
    q = np.array([[0.2, 0.7, 0.6]])
    c1, s1 = np.cos(q[0, 0]), np.sin(q[0, 0])
    reach = 0.1 + 0.3 * np.cos(q[0, 1]) + 0.25 * np.cos(q[0, 1] + q[0, 2])
    height = 0.3 * np.sin(q[0, 1]) + 0.25 * np.sin(q[0, 1] + q[0, 2])
    target = np.array([[reach * c1, reach * s1, height]])
    q_ik = blk.outputs(0.0, None, [target], blk.p)[0]
    assert np.abs(load_arm(planar).end_effector(q_ik) - target).max() < 1e-9
    assert np.abs(load_arm(planar).end_effector(q) - target).max() < 1e-12     # the hand FK is right
