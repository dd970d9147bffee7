"""simwire.robotics on the exoskeleton of seed 001 against independent references.

References: the thesis's own closed-form forward kinematics (eq. 3.12), a product of
elementary homogeneous transforms, and a numeric recursive Newton-Euler implementation
(tests/exo_reference.py, written from the thesis's numbers, not from exo_arm.yaml).
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import exo_reference as ref
from conftest import DIAGRAMS, run_spec

from simwire.errors import DiagramError
from simwire.robotics import load_arm, load_spec, parse_spec
from simwire.robotics import cache as robot_cache
from simwire.testing import make_block, out

MODEL = DIAGRAMS / "models" / "exo_arm.yaml"
POSES_DEG = [(0, 0, 0), (20, 70, 55), (80, 65, 55), (37, 93, 27)]


@pytest.fixture(scope="module")
def arm():
    return load_arm(MODEL)


@pytest.fixture(scope="module")
def states():
    rng = np.random.default_rng(4)
    return rng.uniform(-np.pi, np.pi, (20, 3)), rng.uniform(-3, 3, (20, 3)), rng.uniform(-10, 10, (20, 3))


# ----------------------------------------------------------------------------- kinematics
def test_fk_zero_pose_hangs_down(arm):
    """At q = 0 the arm hangs along -z0: (d3, d2, -(k + a2 + a3)) = (19.8, 70, -635) mm."""
    np.testing.assert_allclose(arm.end_effector([0, 0, 0])[0] * 1000, [19.8, 70.0, -635.0], atol=1e-12)


@pytest.mark.parametrize("pose", POSES_DEG)
def test_fk_test_poses_against_transform_product_and_eq_3_12(arm, pose):
    q = np.radians(pose)
    mine = arm.end_effector(q)[0] * 1000
    print(f"pose {pose} deg: end effector {np.round(mine, 4)} mm")
    np.testing.assert_allclose(mine, ref.end_effector_mm(q), atol=1e-9)
    np.testing.assert_allclose(mine, ref.thesis_eq_3_12_mm(q), atol=1e-9)


def test_fk_measured_positions(arm):
    """The numbers this model gives (mm), checked to 0.1 um (the figures give none)."""
    expected = {(20, 70, 55): (-364.4423, -254.1171, -252.3511),
                (80, 65, 55): (40.8186, -425.8434, -289.0989),
                (37, 93, 27): (-408.6170, -348.0548, -66.7471)}
    for pose, xyz in expected.items():
        np.testing.assert_allclose(arm.end_effector(np.radians(pose))[0] * 1000, xyz, atol=1e-4)


def test_all_frames_and_batch(arm):
    q = np.radians(np.array(POSES_DEG, dtype=float))
    T = arm.frames(q)
    assert T.shape == (4, 4, 4, 4)
    for b in range(4):
        for i, Tref in enumerate(ref.frames(q[b])):
            np.testing.assert_allclose(T[b, i], Tref, atol=1e-12)


def test_jacobian_against_finite_differences(arm, states):
    q = states[0][:5]
    J = arm.jacobian(q)
    eps = 1e-6
    for b in range(5):
        for j in range(3):
            dq = np.zeros(3)
            dq[j] = eps
            dp = (ref.frames(q[b] + dq)[-1][:3, 3] - ref.frames(q[b] - dq)[-1][:3, 3]) / (2 * eps)
            np.testing.assert_allclose(J[b, :3, j], dp, atol=1e-8)
            np.testing.assert_allclose(J[b, 3:, j], ref.frames(q[b])[j][:3, 2], atol=1e-12)


# ----------------------------------------------------------------------------- dynamics
def test_mass_matrix_symmetric_positive_definite(arm, states):
    M = arm.mass(states[0])
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), atol=1e-15)
    assert np.linalg.eigvalsh(M).min() > 1e-5          # kg m^2: the smallest is ~1.2e-4
    for b in range(5):
        np.testing.assert_allclose(M[b], ref.mass_matrix(states[0][b]), atol=1e-13)


def test_christoffel_coriolis_makes_mdot_minus_2c_skew(arm, states):
    q, qd, _ = states
    eps = 1e-6
    Mdot = (arm.mass(q + eps * qd) - arm.mass(q - eps * qd)) / (2 * eps)
    Nmat = Mdot - 2 * arm.coriolis(q, qd)
    scale = np.abs(Mdot).max()
    assert np.abs(Nmat + np.swapaxes(Nmat, 1, 2)).max() < 1e-7 * scale
    assert np.abs(np.einsum("bi,bij,bj->b", qd, Nmat, qd)).max() < 1e-7 * scale


def test_inverse_dynamics_equals_newton_euler(arm, states):
    q, qd, qdd = states
    expected = np.array([ref.rnea(*s) for s in zip(q, qd, qdd)])
    np.testing.assert_allclose(arm.inverse(q, qd, qdd), expected, rtol=0, atol=1e-9)
    # the Lagrange terms give the same torques
    lagrange = (np.einsum("bij,bj->bi", arm.mass(q), qdd) + np.einsum("bij,bj->bi", arm.coriolis(q, qd), qd)
                + arm.gravity_torque(q))
    np.testing.assert_allclose(lagrange, expected, rtol=0, atol=1e-9)
    # one member through the scalar code path
    np.testing.assert_allclose(arm.inverse(q[3], qd[3], qdd[3])[0], expected[3], atol=1e-12)


def test_gravity_vector_argument(arm, states):
    q = states[0][:4]
    g = (1.0, -2.0, -9.0)
    expected = np.array([ref.rnea(s, np.zeros(3), np.zeros(3), g=g) for s in q])
    np.testing.assert_allclose(arm.gravity_torque(q, g), expected, atol=1e-12)
    assert np.abs(arm.gravity_torque(q)[:, 0]).max() < 1e-15   # joint 1 turns about vertical z0


def test_forward_inverts_inverse(arm, states):
    q, qd, qdd = states
    tau = arm.inverse(q, qd, qdd)
    np.testing.assert_allclose(arm.forward(q, qd, tau), qdd, atol=1e-8)


def test_energy_functions_against_velocity_recursion(arm, states):
    q, qd, _ = states
    e = arm.kinetic(q, qd) + arm.potential(q)
    np.testing.assert_allclose(e, [ref.energy(a, b) for a, b in zip(q, qd)], atol=1e-12)


# ----------------------------------------------------------------------------- energy in a run
def _free_arm(stop):
    return {"time": {"stop": stop, "step": 1e-4, "solver": "rk4"},
            "blocks": {"zero": {"type": "source.constant", "value": [0, 0, 0]},
                       "arm": {"type": "plant.serial_arm", "model": str(MODEL),
                               "q0": [0.3, -1.2, 0.8], "qdot0": [1.0, -0.5, 2.0]},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["zero.out -> arm.torque", "arm.q -> rec.q", "arm.qdot -> rec.qd"]}


def _drift(result):
    q, qd = result["rec.q"], result["rec.qd"]
    energies = np.array([ref.energy(a, b) for a, b in zip(q[::100], qd[::100])])
    return np.abs(energies - energies[0]).max() / abs(energies[0])


def test_energy_conserved_short(tmp_path):
    """No torque, no friction: RK4 at h = 1e-4 keeps the total energy (0.3 s here)."""
    drift = _drift(run_spec(tmp_path, _free_arm(0.3)))
    print(f"relative energy drift over 0.3 s: {drift:.2e}")
    assert drift < 1e-8


@pytest.mark.slow
def test_energy_conserved_5s(tmp_path):
    drift = _drift(run_spec(tmp_path, _free_arm(5.0)))
    print(f"relative energy drift over 5 s: {drift:.2e}")
    assert drift < 1e-6


# ----------------------------------------------------------------------------- blocks
def test_serial_inverse_block_with_friction_and_gravity(states):
    blk = make_block("dynamics.serial_inverse", {"model": str(MODEL), "friction": [0.1, 0.2, 0.3],
                                                 "gravity": [0, 0, -1.62]},
                     {"q": 3, "qdot": 3, "qddot": 3})
    q, qd, qdd = (s[:1] for s in states)
    tau = out(blk, 0.0, None, [q, qd, qdd])[0]
    expected = ref.rnea(q[0], qd[0], qdd[0], g=(0, 0, -1.62)) + np.array([0.1, 0.2, 0.3]) * qd[0]
    np.testing.assert_allclose(tau[0], expected, atol=1e-12)


def test_serial_fk_block_units_and_joints():
    blk = make_block("kinematics.serial_fk", {"model": str(MODEL), "unit": "mm"}, {"q": 3})
    q = np.radians([[20, 70, 55]])
    position, joints, rotation = out(blk, 0.0, None, [q])
    frames = ref.frames(q[0])
    np.testing.assert_allclose(position[0], frames[-1][:3, 3] * 1000, atol=1e-9)
    np.testing.assert_allclose(joints[0].reshape(4, 3), [T[:3, 3] * 1000 for T in frames], atol=1e-9)
    np.testing.assert_allclose(rotation[0].reshape(3, 3), frames[-1][:3, :3], atol=1e-12)
    assert blk.port("position", "out").unit == "mm"


def test_arm_motors_derivatives_reflect_rotor_inertia(states):
    """(M + n^2 Jm) qdd = n Km i - C qd - G - (b + n^2 Bm) qd - load; La di = V - Ra i - Kb n qd."""
    n, Jm, Bm, Km, Kb, Ra, La, b = np.array([50.0, 80, 30]), 2e-5, 1e-6, 0.05, 0.05, 1.2, 1e-3, 0.01
    blk = make_block("plant.serial_arm_motors",
                     {"model": str(MODEL), "n": n.tolist(), "Jm": Jm, "Bm": Bm, "Km": Km, "Kb": Kb,
                      "Ra": Ra, "La": La, "friction": b}, {"voltage": 3, "load": 3})
    q, qd, _ = (s[2:3] for s in states)
    i, volt, load = np.array([[0.5, -1.0, 2.0]]), np.array([[3.0, -2.0, 1.0]]), np.array([[0.1, 0.2, -0.3]])
    dx = blk.derivatives(0.0, np.hstack([q, qd, i]), [volt, load], blk.p)[0]
    M = ref.mass_matrix(q[0]) + np.diag(n**2 * Jm)
    bias = ref.rnea(q[0], qd[0], np.zeros(3))
    qdd = np.linalg.solve(M, n * Km * i[0] - bias - (b + n**2 * Bm) * qd[0] - load[0])
    np.testing.assert_allclose(dx[:3], qd[0], atol=0)
    np.testing.assert_allclose(dx[3:6], qdd, rtol=1e-10)
    np.testing.assert_allclose(dx[6:], (volt[0] - Ra * i[0] - Kb * n * qd[0]) / La, rtol=1e-12)


def test_computed_torque_drives_plant_along_trajectory(tmp_path):
    """The inverse-dynamics torques along a cubic, fed to the forward plant, reproduce it."""
    q0, qf = [0.2, -1.0, 0.3], [1.0, 0.5, -0.7]
    spec = {"time": {"stop": 2.0, "step": 1e-3},
            "blocks": {"traj": {"type": "source.cubic", "q0": q0, "qf": qf, "tf": 2.0},
                       "inv": {"type": "dynamics.serial_inverse", "model": str(MODEL), "friction": 0.05},
                       "arm": {"type": "plant.serial_arm", "model": str(MODEL), "q0": q0, "friction": 0.05},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["traj.pos -> [inv.q, rec.ref]", "traj.vel -> inv.qdot", "traj.acc -> inv.qddot",
                        "inv.torque -> arm.torque", "arm.q -> rec.q", "arm.qddot -> rec.qdd",
                        "traj.acc -> rec.acc"]}
    res = run_spec(tmp_path, spec)
    assert np.abs(res["rec.q"] - res["rec.ref"]).max() < 1e-6
    np.testing.assert_allclose(res["rec.q"][-1], qf, atol=1e-6)
    assert np.abs(res["rec.qdd"][1:-1] - res["rec.acc"][1:-1]).max() < 1e-4


# ----------------------------------------------------------------------------- model files and cache
PENDULUM = {"name": "pendulum", "gravity": [0, -9.81, 0],
            "frames": [{"joint": "revolute", "alpha": 0, "a": 0, "d": 0, "theta": 0,
                        "mass": 2.0, "com": [0.5, 0, 0], "inertia": [0.01, 0.02, 0.03]}]}


def test_pendulum_against_textbook(tmp_path):
    """One link about z0 with gravity along -y0: M = Izz + m l^2, G = m g l cos(q)."""
    path = tmp_path / "pendulum.yaml"
    path.write_text(yaml.safe_dump(PENDULUM))
    from simwire.robotics import SerialArm
    arm = SerialArm.from_spec(load_spec(path), folder=tmp_path / "cache")
    q = np.array([[0.3], [1.1]])
    np.testing.assert_allclose(arm.mass(q)[:, 0, 0], 0.03 + 2.0 * 0.25, atol=1e-15)
    np.testing.assert_allclose(arm.gravity_torque(q)[:, 0], 2.0 * 9.81 * 0.5 * np.cos(q[:, 0]), atol=1e-12)
    np.testing.assert_allclose(arm.coriolis(q, np.ones((2, 1))), 0.0, atol=1e-15)


def test_cache_is_keyed_written_and_verified(tmp_path):
    spec = parse_spec(PENDULUM)
    from simwire.robotics import SerialArm
    from simwire.robotics import arm as arm_module
    folder = tmp_path / "cache"
    arm_module._LOADED.clear()
    first = SerialArm.from_spec(spec, folder)
    files = list(folder.glob("arm_*.py"))
    assert len(files) == 1 and first.derive_time > 0
    arm_module._LOADED.clear()
    second = SerialArm.from_spec(spec, folder)
    assert second.derive_time == 0                       # loaded, not derived
    # an edited file no longer matches its recorded hash: it is ignored and rewritten
    text = files[0].read_text()
    files[0].write_text(text.replace("def mass(", "def mass_edited(", 1))
    key = files[0].stem[len("arm_"):]
    assert robot_cache.read(key, folder) is None
    arm_module._LOADED.clear()
    third = SerialArm.from_spec(spec, folder)
    assert third.derive_time > 0 and files[0].read_text() == text
    np.testing.assert_allclose(third.mass([[0.2]]), second.mass([[0.2]]))
    # another parameter value is another key
    other = parse_spec({**PENDULUM, "frames": [{**PENDULUM["frames"][0], "mass": 3.0}]})
    assert other.key() != spec.key()


def test_model_file_errors_name_the_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("frames:\n  - {joint: hinge, alpha: 0}\n  - {joint: revolute, mass: -1, colour: red}\n"
                    "  - {joint: fixed, inertia: [1, 2]}\n")
    with pytest.raises(DiagramError) as err:
        load_spec(path)
    text = str(err.value)
    for needle in ("bad.yaml:2", "hinge", "bad.yaml:3", "colour", "mass must not be negative",
                   "bad.yaml:4", "inertia must be"):
        assert needle in text


def test_block_reports_missing_model_and_bad_widths(tmp_path):
    with pytest.raises(DiagramError, match="not found"):
        make_block("dynamics.serial_inverse", {"model": "no_such_arm.yaml"}, base_dir=tmp_path)
    with pytest.raises(DiagramError, match="expects width 3"):
        make_block("kinematics.serial_fk", {"model": str(MODEL)}, {"q": 2})
    with pytest.raises(DiagramError, match="one for every joint or 3"):
        make_block("plant.serial_arm", {"model": str(MODEL), "q0": [1, 2]}, {"torque": 3})
