"""Seed 001 (exoskeleton thesis): Table 3.3 and appendices B and C against simwire's model.

- :func:`ik_section`: Table 3.3's inverse-kinematics equations, each row evaluated at the
  thesis's test poses against ``[T(0,1)]^-1 T(0,4)`` of simwire's forward kinematics
  (printed and corrected forms), and ``kinematics.serial_ik`` round trips at those poses.
- :func:`appendix_bc_section`: appendix B's mass-matrix entries ``D_ij`` and appendix C's
  velocity-coupling (Christoffel) coefficients ``c^k_ij``, transcribed here as plain numpy
  (the independent implementation), against the sympy-derived model of
  ``diagrams/models/exo_arm.yaml`` entry by entry at several poses; each entry that
  disagrees is listed with the corrected form that agrees.

Both return :class:`simwire.report.ReportSection`; ``benchmarks/reproduce_exo.py`` puts
them into the exoskeleton report.  ``python -m benchmarks.exo_appendices`` prints them.

Conventions (all from the thesis, as diagrams/models/exo_arm.yaml documents): angles are
Table 3.2's theta_i with theta2 measured from its +90 deg offset (appendix E's q1..q3);
appendix E's constants (d3 = +19.8 mm in formulas written for that sign, centres of mass
``[x_i, y_i, z_i]`` with the y of links 2 and 3 along -y of the DH frames).  Appendix B and
C are evaluated with appendix E's numbers in appendix B's signs (:data:`B_CONST`); the
products of inertia, which appendix E's code never reads and the model leaves out, are zero
in the main comparison and put in (both sides) in a second one.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from simwire.report import ReportSection, Table

REPO = Path(__file__).resolve().parents[1]
MODEL = REPO / "diagrams" / "models" / "exo_arm.yaml"

#: the thesis's test poses (Figs. 4.1, 4.3, 4.5) and the zero pose, theta_i in deg
POSES = [(0.0, 0.0, 0.0), (20.0, 70.0, 55.0), (80.0, 65.0, 55.0), (37.0, 93.0, 27.0)]
#: more poses (deg) for the entry-by-entry comparison: generic angles, every term alive
GENERIC = [(20.0, 70.0, 55.0), (80.0, 65.0, 55.0), (37.0, 93.0, 27.0), (-33.0, 21.0, 118.0),
           (61.0, -47.0, 12.0), (-112.0, 134.0, 77.0)]

# appendix E's constants (SI); products of inertia zero (see the module docstring)
CONST = dict(a2=335.2e-3, a3=224.8e-3, d2=70e-3, d3=19.8e-3, k=75e-3, m1=0.294, m2=0.284, m3=0.149,
             x1=0.02360367, y1=0.05568153, z1=0.01915990, x2=0.16009659, y2=0.01885291, z2=0.00005020,
             x3=0.09429, y3=0.00036729, z3=0.0, Ixx1=0.0003357, Iyy1=0.000257, Izz1=0.000254,
             Ixx2=0.000031, Iyy2=0.00308, Izz2=0.0031, Ixx3=0.0000124, Iyy3=0.00059, Izz3=0.00058,
             Ixy1=0.0, Ixz1=0.0, Iyz1=0.0, Ixy2=0.0, Ixz2=0.0, Iyz2=0.0, Ixy3=0.0, Ixz3=0.0, Iyz3=0.0)


def _vars(q, const=None):
    """Appendix B's symbols at joint angles ``q`` (rad; complex for the complex-step
    derivatives of appendix C): sines, cosines and constants (default :data:`B_CONST`)."""
    q = np.asarray(q)
    v = SimpleNamespace(**(B_CONST if const is None else const))
    v.S1, v.S2, v.S3 = np.sin(q)
    v.C1, v.C2, v.C3 = np.cos(q)
    v.S2t2, v.S2t3 = np.sin(2 * q[1]), np.sin(2 * q[2])
    return v


# ----------------------------------------------------------------------------- Table 3.3
def fk_mm(q_deg):
    """Eq. (3.12)'s rotation and position (mm) at ``q_deg`` (the thesis's closed form)."""
    a2, a3, d2, d3, k = 335.2, 224.8, 70.0, 19.8, 75.0
    s1, s2, s3 = np.sin(np.radians(q_deg))
    c1, c2, c3 = np.cos(np.radians(q_deg))
    R = np.array([[s1 * s3 - c1 * c3 * s2, c3 * s1 + c1 * s2 * s3, -c1 * c2],
                  [-c1 * s3 - c3 * s1 * s2, s1 * s2 * s3 - c1 * c3, -c2 * s1],
                  [-c2 * c3, c2 * s3, s2]])
    P = np.array([a3 * (s1 * s3 - c1 * c3 * s2) - d2 * s1 + d3 * c1 * c2 - a2 * c1 * s2,
                  d2 * c1 - a3 * (c1 * s3 + c3 * s1 * s2) + d3 * c2 * s1 - a2 * s1 * s2,
                  -k - a2 * c2 - d3 * s2 - a3 * c2 * c3])
    return R, P


def table_3_3(T, q_deg):
    """Table 3.3's 16 rows at a pose: ``(row, left, right as printed, right corrected, note)``.

    ``T`` is ``T(0,4)`` (rotation r_ij and position P in mm) from simwire's forward
    kinematics; the left sides are Table 3.3's column "Eşitlikler 1" as printed, the right
    sides its column "Eşitlikler 2" with Table 3.2's signed d3 = -19.8 mm (appendix A).
    The corrected right side is the matching entry of ``T(1,2) T(2,3) T(3,4)``.
    """
    r = T[:3, :3]
    Px, Py, Pz = T[:3, 3]
    s1, s2, s3 = np.sin(np.radians(q_deg))
    c1, c2, c3 = np.cos(np.radians(q_deg))
    a2, a3, d2, d3, k = 335.2, 224.8, 70.0, -19.8, 75.0
    flip = "first two rows of T(1,4) with the opposite sign (as for theta1 + 180 deg)"
    rows = [
        (1, r[0, 0] * c1 + r[1, 0] * s1, c3 * s2, -c3 * s2, flip),
        # printed r21 C(theta2): the left side's r21 C(theta1) is the only one that fits
        (2, r[1, 0] * c1 - r[0, 0] * s1, s3, -s3, flip + "; left side printed r21*C2 for r21*C1"),
        (3, r[2, 0], -c2 * c3, -c2 * c3, ""),
        (4, 0.0, 0.0, 0.0, ""),
        (5, r[0, 1] * c1 + r[1, 1] * s1, -s2 * s3, s2 * s3, flip),
        (6, r[1, 1] * c1 - r[0, 1] * s1, c3, -c3, flip),
        (7, r[2, 1], c2 * s3, c2 * s3, ""),
        (8, 0.0, 0.0, 0.0, ""),
        (9, r[0, 2] * c1 + r[1, 2] * s1, c2, -c2, flip),
        (10, r[1, 2] * c1 - r[0, 2] * s1, 0.0, 0.0, ""),
        (11, r[2, 2], s2, s2, ""),
        (12, 0.0, 0.0, 0.0, ""),
        (13, Px * c1 + Py * s1, d3 * c2 + a2 * s2 + a3 * c2 * s2, -(d3 * c2 + a2 * s2 + a3 * c3 * s2),
         flip + "; and a3 C3 S2 printed as a3 C2 S2"),
        (14, Py * c1 - Px * s1, a3 * s3 - d2, -(a3 * s3 - d2), flip),
        (15, Pz, d3 * s2 - a2 * c2 - k - a3 * c2 * c3, d3 * s2 - a2 * c2 - k - a3 * c2 * c3, ""),
        (16, 1.0, 1.0, 1.0, ""),
    ]
    # the printed row 2 left side as written, for the record (r21 C(theta2) - r11 S(theta1))
    printed_2 = r[1, 0] * c2 - r[0, 0] * s1
    return rows, printed_2


#: appendix B's symbols are those of the DH frames (the model's): d3 = -19.8 mm as in
#: appendix A's matrix, and y2, y3 the centres of mass along y of the DH frames
#: (appendix E's +y2, +y3 measured along -y); the search in the tests finds no other sign
#: choice under which more entries agree
B_CONST = dict(CONST, d3=-19.8e-3, y2=-0.01885291, y3=-0.00036729)


#: appendix E's products of inertia (Ixy, Ixz, Iyz per link) in the DH frames: the y flip
#: of links 2 and 3 flips their Ixy and Iyz (diagrams/models/exo_arm.yaml's comment)
PRODUCTS = {1: (1.85e-5, 8.4e-5, 8.0e-5), 2: (-4.3e-5, 4.3e-7, -0.0), 3: (-4.7e-6, 0.0, -0.0)}
B_CONST_PRODUCTS = dict(B_CONST, **{f"I{ax}{i}": PRODUCTS[i][k] for i in (1, 2, 3)
                                    for k, ax in enumerate(("xy", "xz", "yz"))})


def products_arm():
    """The model of diagrams/models/exo_arm.yaml with :data:`PRODUCTS` added (six-value
    inertia, products as positive integrals as eq. 3.21): derived with sympy (seconds)."""
    from simwire.robotics import SerialArm, parse_spec
    from simwire.yamlio import load_file
    doc = load_file(MODEL)
    frames = [dict(f) for f in doc["frames"]]
    for i in (1, 2, 3):
        frames[i - 1]["inertia"] = list(frames[i - 1]["inertia"]) + list(PRODUCTS[i])
    return SerialArm.from_spec(parse_spec(dict(doc, frames=frames), str(MODEL)))


def _simwire_T04_mm(q_deg):
    from simwire.robotics import load_arm
    T = load_arm(MODEL).frames(np.radians([q_deg]))[0, -1].copy()
    T[:3, 3] *= 1000.0
    return T


def ik_numbers(poses=POSES) -> dict:
    """Table 3.3 rows and IK round trips (``kinematics.serial_ik``) at ``poses``."""
    from simwire.testing import make_block
    out = {"rows": {}, "ik": []}
    for pose in poses:
        T = _simwire_T04_mm(pose)
        out["rows"][pose] = table_3_3(T, pose)
        target = T[:3, 3][None, :]
        # the branch the pose lies on: the sign of row 13's left side (x in frame 1); the
        # flexed test poses are on the default one, the hanging zero pose on the other
        shoulder = "negative" if out["rows"][pose][0][12][1] < 0 else "positive"
        block = make_block("kinematics.serial_ik", {"model": str(MODEL), "unit": "mm", "shoulder": shoulder},
                           {"position": 3})
        q = block.outputs(0.0, None, [target], block.p)[0][0]
        _, back = fk_mm(np.degrees(q))
        out["ik"].append({"pose": pose, "target": target[0], "q": np.degrees(q), "shoulder": shoulder,
                          "fk_err": float(np.abs(back - target[0]).max()),
                          "q_err": float(np.abs(np.degrees(q) - np.asarray(pose)).max())})
    return out


def ik_section() -> ReportSection:
    """Table 3.3 (inverse kinematics) against simwire: rows and IK round trips.

    Returns
    -------
    simwire.report.ReportSection
    """
    return ik_section_from(ik_numbers())


def ik_section_from(n: dict) -> ReportSection:
    """:func:`ik_section` from numbers already computed by :func:`ik_numbers`."""
    poses = [p for p in n["rows"] if p != (0.0, 0.0, 0.0)] or list(n["rows"])
    rows = []
    for number in range(16):
        printed = max(abs(n["rows"][p][0][number][1] - n["rows"][p][0][number][2]) for p in poses)
        fixed = max(abs(n["rows"][p][0][number][1] - n["rows"][p][0][number][3]) for p in poses)
        note = n["rows"][poses[0]][0][number][4]
        lhs = ", ".join(f"{n['rows'][p][0][number][1]:.6g}" for p in poses)
        verdict = ("agrees as printed" if printed < 1e-9 else
                   ("typo: agrees when corrected" if fixed < 1e-9 else "disagrees"))
        rows.append([number + 1, lhs, f"{printed:.1e}", f"{fixed:.1e}", verdict, note])
    t1 = Table(["row", "left side at the test poses (simwire FK; mm for rows 13-15)",
                "max |left - right as printed|", "max |left - right corrected|", "verdict", "correction"],
               rows, "Table 3.3's equations at the three test poses (Figs. 4.1, 4.3, 4.5)")
    ik_rows = [[", ".join(f"{v:g}" for v in r["pose"]), ", ".join(f"{v:.4f}" for v in r["target"]), r["shoulder"],
                ", ".join(f"{v:.10g}" for v in r["q"]), f"{r['q_err']:.1e}", f"{r['fk_err']:.1e}",
                "reproduced" if r["q_err"] < 1e-9 and r["fk_err"] < 1e-9 else "differs"]
               for r in n["ik"]]
    t2 = Table(["thesis angles theta1..3 [deg]", "target (simwire FK) [mm]", "shoulder branch", "kinematics.serial_ik [deg]",
                "max |IK - thesis| [deg]", "max |eq. 3.12(IK) - target| [mm]", "verdict"], ik_rows,
               "kinematics.serial_ik (analytic; elbow: positive) at the zero pose and the thesis's test poses")
    bad = [r[0] for r in rows if r[4] != "agrees as printed"]
    text = ("Table 3.3 equates the entries of [T(0,1)]^-1 T(0,4) with those of T(1,2) T(2,3) T(3,4) and says "
            "rows 13-15 give the inverse kinematics; it has no numbers, so each row is evaluated at the "
            "thesis's test poses with T(0,4) from simwire's forward kinematics.  Rows "
            f"{', '.join(map(str, bad))} do not hold as printed: the right sides of the first two matrix rows "
            "carry the opposite sign of T(1,4) (the table holds for theta1 + 180 deg), row 13 prints a3 C2 S2 "
            "for a3 C3 S2 and row 2's left side r21 C2 for r21 C1; with Table 3.2's signed d3 = -19.8 mm "
            "(appendix A) the third-row equations hold as printed.  `kinematics.serial_ik` solves the "
            "corrected rows 13-15 in closed form (squared sum of 13-15 for theta3, row 14 for theta1, rows 13 "
            "and 15 for theta2) and recovers the thesis's angles.")
    return ReportSection("Table 3.3: inverse kinematics", text, tables=[t1, t2])


# ----------------------------------------------------------------------------- appendix B
def appendix_b(v) -> dict:
    """Appendix B's D_ij as printed, each a list of its terms (sum them for the entry).

    Transcribed term by term from the thesis (``S2t3`` is sin(2 theta3), ``C3**2`` the
    printed (C theta3)^2); nothing is corrected here -- :data:`B_FIXES` holds the
    corrections found.
    """
    S1, S2, S3, C1, C2, C3 = v.S1, v.S2, v.S3, v.C1, v.C2, v.C3
    d2, d3, a2 = v.d2, v.d3, v.a2
    m1, m2, m3 = v.m1, v.m2, v.m3
    x1, y1, x2, y2, z2, x3, y3, z3 = v.x1, v.y1, v.x2, v.y2, v.z2, v.x3, v.y3, v.z3
    D = {}
    D["D11"] = [
        v.Izz1,
        m2 * (d2 * S1 + z2 * S1 + y2 * C1 * C2 + x2 * C1 * S2) ** 2,
        m2 * (d2 * C1 + z2 * C1 - y2 * C2 * S1 - x2 * S1 * S2) ** 2,
        m3 * (d2 * S1 - y3 * (C3 * S1 + C1 * S2 * S3) - x3 * (S1 * S3 - C1 * C3 * S2) + d3 * C1 * C2
              + a2 * C1 * S2 + z3 * C1 * C2) ** 2,
        m3 * (x3 * (C1 * S3 + C3 * S1 * S2) + y3 * (C1 * C3 - S1 * S2 * S3) - d2 * C1 + d3 * C2 * S1
              + a2 * S1 * S2 + z3 * C2 * S1) ** 2,
        C2 * (v.Ixx2 * C2 + v.Ixy2 * S2),
        S2 * (v.Ixy2 * C2 + v.Iyy2 * S2),
        S2 * (v.Izz3 * S2 + v.Ixz3 * C2 * C3 - v.Iyz3 * C2 * S3),
        m1 * (y1 * C1 + x1 * S1) ** 2,
        m1 * (x1 * S1 - y1 * S1) ** 2,
        C2 * C3 * (v.Ixz3 * S2 + v.Ixx3 * C2 * C3 + v.Ixy3 * C2 * S3),
        C2 * S3 * (v.Ixy3 * C2 * C3 - v.Iyz3 * S2 + v.Iyy3 * C2 * S3),
    ]
    common_12 = [
        v.Ixy3 * C2, v.Ixz2 * C2, -v.Iyz2 * S2, v.Iyz3 * C3 * S2, v.Ixz3 * S2 * S3,
        None,                                   # the printed -2 Ixy3 ... term (differs, below)
        v.Ixx3 * C2 * C3 * S3, -v.Iyy3 * C2 * C3 * S3, a2 * d2 * m3 * C2, -d2 * d3 * m3 * S2,
        d2 * m2 * x2 * C2, -d2 * m2 * y2 * S2, -d2 * m3 * z3 * S2, m3 * x3 * y3 * C2,
        m2 * x2 * z2 * C2, -m2 * y2 * z2 * S2, -m3 * x3 ** 2 * C2 * C3 * S3, y3 ** 2 * m3 * C2 * C3 * S3,
        -a2 * m3 * y3 * C2 * C3, d2 * m3 * x3 * C2 * C3, -a2 * m3 * x3 * C2 * S3, -d2 * m3 * y3 * C2 * S3,
        d3 * m3 * y3 * C3 * S2, d3 * m3 * x3 * S2 * S3, m3 * y3 * z3 * C3 * S2, m3 * x3 * z3 * S2 * S3,
        None,                                   # the printed +/-2 m3 x3 y3 C2 C3^2 term (below)
    ]
    D["D12"] = [t for t in common_12]
    D["D12"][5] = -2 * (v.Ixy3 * C2 * C3) ** 2
    D["D12"][-1] = 2 * m3 * x3 * y3 * C2 * C3 ** 2
    D["D21"] = [t for t in common_12]
    D["D21"][5] = -2 * v.Ixy3 * C2 * C3 ** 2
    D["D21"][-1] = -2 * m3 * x3 * y3 * C2 * C3 ** 2
    D["D13"] = [
        v.Izz3 * S2, v.Ixz3 * C2 * C3, -v.Iyz3 * C2 * S3, x3 ** 2 * m3 * S2, y3 ** 2 * m3 * S2,
        d3 * m3 * x3 * C2 * C3, a2 * m3 * x3 * C3 * S2, -d2 * m3 * y3 * C3 * S2, -d3 * m3 * y3 * C2 * S3,
        m3 * x3 * z3 * C2 * C3, -a2 * m3 * y3 * S2 * S3, -d2 * m3 * x3 * S2 * S3, -m3 * y3 * z3 * C2 * S3,
    ]
    D["D31"] = list(D["D13"])          # printed with the same terms (m3 (x3)^2 S2 for x3^2 m3 S2)
    D["D22"] = [
        v.Ixx3, v.Izz2, a2 ** 2 * m3, d3 ** 2 * m3, x2 ** 2 * m2, y2 ** 2 * m2, y3 ** 2 * m3, z3 ** 2 * m3,
        -C3 ** 2 * v.Ixx3, C3 ** 2 * v.Iyy3, -v.Ixy3 * v.S2t3, 2 * d3 * m3 * z3, x3 ** 2 * m3 * C3 ** 2,
        -m3 * y3 ** 2 * C3 ** 2, -m3 * x3 * y3 * v.S2t3, 2 * a2 * m3 * x3 * C3, -2 * a2 * m3 * y3 * S3,
    ]
    D["D23"] = [
        v.Iyz3 * C3, v.Ixz3 * S3, m3 * x3 * y3 * v.S2t2 / 2, y3 ** 2 * m3 * C1 * S2, d3 * m3 * y3 * C3,
        d3 * m3 * x3 * S3, m3 * y3 * z3 * C3, m3 * x3 * y3 * S1, m3 * x3 * z3 * S3,
        -x3 ** 2 * m3 * C3 * S3 * S1, y3 ** 2 * m3 * C3 * S1 * S3, -a2 * m3 * y3 * C3 * S1,
        -a2 * m3 * x3 * S1 * S3, x3 ** 2 * m3 * C1 * C3 ** 2 * S2, -y3 ** 2 * m3 * C1 * C3 ** 2 * S2,
        -d3 * m3 * y3 * C2 ** 2 * C3, -d3 * m3 * x3 * C2 ** 2 * S3, -m3 * y3 * z3 * C2 ** 2 * C3,
        -m3 * x3 * y3 * C2 ** 2 * S1, -2 * m3 * x3 * y3 * C3 ** 2 * S1, -m3 * x3 * z3 * C2 ** 2 * S3,
        2 * m3 * x3 * y3 * C3 ** 2 * S1 * C2 ** 2, -m3 * x3 ** 2 * C2 * C3 * S2 * S3,
        m3 * y3 ** 2 * C2 * C3 * S2 * S3, d3 * m3 * x3 * C1 * C2 * C3, a2 * m3 * x3 * C1 * C3 * S2,
        -a2 * m3 * y3 * C2 * C3 * S2, -d3 * m3 * y3 * C1 * C2 * S3, m3 * x3 * z3 * C1 * C2 * C3,
        -a2 * m3 * x3 * C2 * S2 * S3, -a2 * m3 * y3 * C1 * S2 * S3, -m3 * y3 * z3 * C1 * C2 * S3,
        x3 ** 2 * m3 * C2 ** 2 * C3 * S1 * S3, -m3 * y3 ** 2 * C2 ** 2 * C3 * S1 * S3,
        a2 * m3 * y3 * C2 ** 2 * C3 * S1, a2 * m3 * x3 * C2 ** 2 * S1 * S3, -2 * m3 * x3 * y3 * S2 * C2 * C3 ** 2,
        -d3 * m3 * y3 * C2 * C3 * S1 * S2, -d3 * m3 * x3 * C2 * S1 * S2 * S3, -2 * m3 * x3 * y3 * C1 * C3 * S2 * S3,
        -m3 * y3 * z3 * C2 * C3 * S1 * S2, -m3 * x3 * z3 * C2 * S1 * S2 * S3,
    ]
    D["D32"] = [v.Iyz3 * C3, v.Ixz3 * S3, d3 * m3 * y3 * C3, d3 * m3 * x3 * S3, m3 * y3 * z3 * C3,
                m3 * x3 * z3 * S3]
    D["D33"] = [
        v.Izz3, m3 * x3 ** 2, m3 * y3 ** 2, -m3 * x3 ** 2 * C2 ** 2, m3 * x3 ** 2 * C2 ** 2 * C3 ** 2,
        -m3 * y3 ** 2 * C2 ** 2 * C3 ** 2, -m3 * x3 ** 2 * C2 * S1 * S2, -m3 * x3 * y3 * C1 * C2,
        m3 * x3 ** 2 * C1 * C2 * C3 * S3, -m3 * y3 ** 2 * C1 * C2 * C3 * S3, m3 * x3 ** 2 * C2 * C3 ** 2 * S1 * S2,
        -m3 * y3 ** 2 * C2 * C3 ** 2 * S1 * S2, 2 * m3 * x3 * y3 * C1 * C2 * C3 ** 2,
        -2 * m3 * x3 * y3 * C2 ** 2 * C3 * S3, -2 * m3 * x3 * y3 * C2 * C3 * S1 * S2 * S3,
    ]
    return {k: [np.asarray(t) + 0 * S1 for t in terms] for k, terms in D.items()}

ENTRIES = ["D11", "D12", "D13", "D21", "D22", "D23", "D31", "D32", "D33"]


def _fix_d11(v, t):
    t = list(t)
    t[9] = v.m1 * (v.x1 * v.C1 - v.y1 * v.S1) ** 2
    return t


def _fix_d12(v, t):
    t = list(t)
    t[5] = -2 * v.Ixy3 * v.C2 * v.C3 ** 2
    t[-1] = -t[-1]
    return t


#: the typos found: entry -> (what is wrong as printed, the corrected form, the fix)
B_FIXES = {
    "D11": ("index: the m1 term is printed m1 (x1 S1 - y1 S1)^2",
            "m1 (x1 C1 - y1 S1)^2 (as appendix E's code has it)", _fix_d11),
    "D12": ("sign: the last term is printed + 2 m3 x3 y3 C2 (C3)^2; and - 2 (Ixy3 C2 C3)^2 for "
            "- 2 Ixy3 C2 (C3)^2 (seen with the products of inertia only)",
            "- 2 m3 x3 y3 C2 (C3)^2 and - 2 Ixy3 C2 (C3)^2, as D21 prints them (M is symmetric)", _fix_d12),
    "D23": ("36 of the 42 printed terms do not belong: 22 of them depend on theta1 (the mass matrix "
            "cannot: joint 1 turns about the vertical)",
            "Iyz3 C3 + Ixz3 S3 + d3 m3 y3 C3 + d3 m3 x3 S3 + m3 y3 z3 C3 + m3 x3 z3 S3, i.e. D32",
            lambda v, t: [t[0], t[1], t[4], t[5], t[6], t[8]]),
    "D33": ("12 spurious terms in theta1, theta2, theta3 (the elbow's inertia about its own axis "
            "cannot depend on the pose)", "Izz3 + m3 (x3)^2 + m3 (y3)^2", lambda v, t: t[:3]),
}


def b_matrix(q, corrected=False, const=None) -> np.ndarray:
    """Appendix B's D(q) (3 x 3) as printed, or with :data:`B_FIXES` applied."""
    v = _vars(q, const)
    terms = appendix_b(v)
    out = []
    for name in ENTRIES:
        t = terms[name]
        if corrected and name in B_FIXES:
            t = B_FIXES[name][2](v, t)
        out.append(sum(t))
    return np.array(out).reshape(3, 3)


# ----------------------------------------------------------------------------- appendix C
#: appendix C's 27 coefficients as printed: (k, i, j) -> ((a, b, n), (c, d, m)) for
#: c^k_ij = dD_ab/dq_n - 1/2 dD_cd/dq_m (indices from 1, as the thesis writes them)
C_PRINTED = {
    (1, 1, 1): ((1, 1, 1), (1, 1, 1)), (1, 1, 2): ((1, 2, 1), (1, 2, 1)), (1, 1, 3): ((1, 3, 1), (1, 3, 1)),
    (1, 2, 1): ((1, 1, 2), (2, 1, 1)), (1, 2, 2): ((1, 2, 2), (2, 2, 1)), (1, 2, 3): ((1, 3, 2), (2, 3, 1)),
    (1, 3, 1): ((1, 1, 3), (3, 1, 1)), (1, 3, 2): ((1, 2, 3), (3, 2, 1)), (1, 3, 3): ((1, 3, 3), (3, 3, 1)),
    (2, 1, 1): ((2, 1, 1), (1, 1, 2)), (2, 1, 2): ((2, 2, 1), (1, 2, 2)), (2, 1, 3): ((2, 3, 1), (1, 3, 2)),
    (2, 2, 1): ((2, 1, 2), (2, 1, 2)), (2, 2, 2): ((2, 2, 2), (2, 2, 2)), (2, 2, 3): ((2, 3, 2), (2, 3, 2)),
    (2, 3, 1): ((2, 1, 3), (3, 1, 2)), (2, 3, 2): ((2, 2, 3), (3, 2, 2)), (2, 3, 3): ((2, 3, 3), (3, 3, 2)),
    (3, 1, 1): ((3, 1, 1), (1, 1, 3)), (3, 1, 2): ((3, 2, 1), (1, 2, 3)), (3, 1, 3): ((3, 3, 1), (1, 3, 3)),
    (3, 2, 1): ((3, 1, 2), (2, 1, 3)), (3, 2, 2): ((3, 2, 2), (2, 2, 3)), (3, 2, 3): ((3, 3, 2), (2, 3, 3)),
    (3, 3, 1): ((3, 1, 3), (3, 1, 3)), (3, 3, 2): ((3, 2, 3), (3, 2, 3)), (3, 3, 3): ((3, 3, 3), (3, 3, 3)),
}


def model_dM(arm, q) -> np.ndarray:
    """``dM[n, a, b] = dM_ab/dq_n`` of the sympy model, exactly from its Christoffel
    matrix: with ``C(q, e_n)[a, b] = G_abn``, ``G_abn + G_ban = dM_ab/dq_n``."""
    n = arm.n
    out = np.empty((n, n, n))
    for k in range(n):
        Ck = arm.coriolis([q], np.eye(n)[k][None, :])[0]
        out[k] = Ck + Ck.T
    return out


def b_dM(q, corrected=False) -> np.ndarray:
    """``dD_ab/dq_n`` of appendix B (printed or corrected) by the complex step (exact to
    rounding: appendix B is plain arithmetic and sin, cos)."""
    h = 1e-30
    return np.array([np.imag(b_matrix(np.asarray(q, dtype=complex) + 1j * h * np.eye(3)[n], corrected)) / h
                     for n in range(3)])


def c_coefficients(dM) -> dict:
    """Appendix C's c^k_ij from ``dM`` (``dM[n, a, b]``, 0-based) as printed."""
    return {key: dM[n1 - 1, a - 1, b - 1] - 0.5 * dM[m - 1, c - 1, d - 1]
            for key, ((a, b, n1), (c, d, m)) in C_PRINTED.items()}


def c_vector(dM, qd) -> np.ndarray:
    """Appendix C's C_k = sum_ij c^k_ij qd_i qd_j (its "karşılıklı elemanlar çarpılıp toplanarak")."""
    c = c_coefficients(dM)
    return np.array([sum(c[(k, i, j)] * qd[i - 1] * qd[j - 1] for i in (1, 2, 3) for j in (1, 2, 3))
                     for k in (1, 2, 3)])


def bc_numbers(poses=GENERIC, seed=7, products=True) -> dict:
    """Appendix B and C against the model at ``poses`` (deg) with random joint rates;
    ``products``: also appendix B with the products of inertia against
    :func:`products_arm` (keys ``M_products``, ``B_products``, ``B_products_fixed``)."""
    from simwire.robotics import load_arm
    arm = load_arm(MODEL)
    if products:
        parm = products_arm()
        out_p = {"M_products": [parm.mass([np.radians(p)])[0] for p in poses],
                 "B_products": [b_matrix(np.radians(p), const=B_CONST_PRODUCTS).real for p in poses],
                 "B_products_fixed": [b_matrix(np.radians(p), True, B_CONST_PRODUCTS).real for p in poses]}
    rng = np.random.default_rng(seed)
    out = {"poses": [], "M": [], "B": [], "B_fixed": [], "dM": [], "dB": [], "dB_fixed": [], "qd": [], "Cqd": [], "Gamma": []}
    for pose in poses:
        q = np.radians(pose)
        qd = rng.uniform(-2.0, 2.0, 3)
        out["poses"].append(pose)
        out["qd"].append(qd)
        out["M"].append(arm.mass([q])[0])
        out["B"].append(b_matrix(q).real)
        out["B_fixed"].append(b_matrix(q, corrected=True).real)
        out["dM"].append(model_dM(arm, q))
        out["dB"].append(b_dM(q))
        out["dB_fixed"].append(b_dM(q, corrected=True))
        out["Cqd"].append(arm.coriolis([q], [qd])[0] @ qd)
        # G[k, i, j] = coefficient of qd_j in C[k, i]: C(q, e_j)[k, i]
        out["Gamma"].append(np.stack([arm.coriolis([q], np.eye(3)[j][None, :])[0] for j in range(3)], axis=2))
    if products:
        out.update(out_p)
    return out


def _rel(a, b):
    """Largest difference relative to the largest |b| (absolute where b is all zero)."""
    scale = float(np.max(np.abs(b)))
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) / (scale if scale > 1e-15 else 1.0)


def appendix_bc_section() -> ReportSection:
    """Appendices B (mass matrix) and C (velocity coupling) against the sympy model.

    Returns
    -------
    simwire.report.ReportSection
    """
    return appendix_bc_section_from(bc_numbers())


def appendix_bc_section_from(n: dict) -> ReportSection:
    """:func:`appendix_bc_section` from numbers already computed by :func:`bc_numbers`."""
    rows = []
    for k, name in enumerate(ENTRIES):
        i, j = divmod(k, 3)
        model = [M[i, j] for M in n["M"]]
        printed = _rel([B[i, j] for B in n["B"]], model)
        fixed = _rel([B[i, j] for B in n["B_fixed"]], model)
        if name in B_FIXES:
            what, form, _ = B_FIXES[name]
            verdict = "typo: agrees when corrected" if fixed < 1e-12 else "disagrees"
        else:
            what, form, verdict = "", "", "agrees as printed" if printed < 1e-12 else "disagrees"
        if "M_products" in n:
            model_p = [M[i, j] for M in n["M_products"]]
            with_p = (f"{_rel([B[i, j] for B in n['B_products']], model_p):.1e} / "
                      f"{_rel([B[i, j] for B in n['B_products_fixed']], model_p):.1e}")
        else:
            with_p = "not computed"
        rows.append([name, f"{model[0]:.6e}", f"{n['B'][0][i, j]:.6e}", f"{printed:.1e}", f"{fixed:.1e}",
                     with_p, verdict, what, form])
    t1 = Table(["entry", f"model at {n['poses'][0]} deg", "appendix B as printed", "max rel. diff. (printed)",
                "max rel. diff. (corrected)", "with the products of inertia: printed / corrected",
                "verdict", "what is wrong", "corrected form"], rows,
               f"Appendix B's D_ij against the sympy model's M(q) at {len(n['poses'])} poses")
    crow = []
    for k in range(3):
        model = [c[k] for c in n["Cqd"]]
        on_model = _rel([c_vector(d, qd)[k] for d, qd in zip(n["dM"], n["qd"])], model)
        on_b = _rel([c_vector(d, qd)[k] for d, qd in zip(n["dB"], n["qd"])], model)
        on_fixed = _rel([c_vector(d, qd)[k] for d, qd in zip(n["dB_fixed"], n["qd"])], model)
        crow.append([f"C{k + 1}", f"{model[0]:.6e}", f"{on_model:.1e}", f"{on_b:.1e}", f"{on_fixed:.1e}",
                     "agrees" if on_model < 1e-12 and on_fixed < 1e-12 else "disagrees"])
    t2 = Table(["C_k", "model (C(q, qd) qd)_k at the first pose", "appendix C's c^k_ij on the model's dM",
                "on appendix B as printed", "on appendix B corrected", "verdict (appendix C's formulas)"],
               crow, "Appendix C's 27 coefficients c^k_ij = dD_kj/dq_i - 1/2 dD_ij/dq_k, summed into "
                     "C_k = sum c^k_ij qd_i qd_j, against the model's Coriolis/centrifugal torques "
                     "(max relative difference over the poses, random rates)")
    grow = []
    for k in (1, 2, 3):
        for i in (1, 2, 3):
            for j in range(i, 4):
                model = [G[k - 1, i - 1, j - 1] for G in n["Gamma"]]
                sym = lambda dms: [0.5 * (c_coefficients(d)[(k, i, j)] + c_coefficients(d)[(k, j, i)])
                                   for d in dms]
                on_model, on_b, on_fixed = (_rel(sym(n[key]), model) for key in ("dM", "dB", "dB_fixed"))
                label = f"c^{k}_{i}{j}" if i == j else f"(c^{k}_{i}{j} + c^{k}_{j}{i})/2"
                grow.append([label, f"{model[0]:.6e}", f"{on_model:.1e}",
                             f"{on_b:.1e}", f"{on_fixed:.1e}",
                             "agrees" if on_model < 1e-12 and on_fixed < 1e-12 else "disagrees"])
    t3 = Table(["coefficient", "model Christoffel symbol G_kij at the first pose", "appendix C on the model's dM",
                "on appendix B as printed", "on appendix B corrected", "verdict"], grow,
               "Appendix C's coefficients (symmetrized in i, j: only that part enters C_k) against the "
               "model's Christoffel symbols G_kij = dC_ki/dqd_j, max relative difference over the poses "
               "(a coefficient that is zero in the model shows the absolute difference)")
    text = ("Appendix B's nine mass-matrix entries and appendix C's velocity-coupling coefficients are "
            "transcribed in `benchmarks/exo_appendices.py` as plain numpy (the independent implementation) "
            "and compared with the sympy-derived model (`diagrams/models/exo_arm.yaml`) at the poses "
            f"{', '.join(str(p) for p in n['poses'])} deg.  Appendix B writes the DH frames' signs: "
            "d3 = -19.8 mm (appendix A's matrix) and the centres of mass' y along the DH frames' y (the "
            "model's com), unlike appendix E's code (d3 = +19.8 mm, y2 and y3 measured along -y); under "
            "any other sign choice fewer entries agree.  Five entries agree as printed (to rounding); D11 "
            "and D12 have one typo each; D23 and D33 carry terms that depend on theta1 (impossible: joint 1 "
            "turns about the vertical, so nothing in M depends on it) and agree only once those are struck "
            "out -- their corrected forms follow from M's symmetry (D23 = D32) and from a least-squares "
            "fit of the printed terms to the model's entry (coefficients 1 or 0).  Appendix C's 27 "
            "coefficient formulas are those of the textbook (no typo): on the model's dM they give its "
            "Coriolis torques exactly, on appendix B as printed they carry B's errors, on B corrected they "
            "agree.  The products of inertia, which appendix E's code and the shipped model leave out, are "
            "zero in the main comparison; the column 'with the products' puts appendix E's values into "
            "appendix B and into a model derived with them: the corrected entries agree there too, and "
            "D12's second typo shows.  Not checked: terms in z3 (z3 = 0); appendix C's closed forms C1, C2, C3 (several "
            "hundred terms, not transcribed) -- they too contain theta1 terms, which the true C cannot.")
    return ReportSection("Appendices B and C: mass matrix and velocity coupling, entry by entry", text,
                         tables=[t1, t2, t3])


if __name__ == "__main__":
    from simwire.report import markdown_table
    for s in (ik_section(), appendix_bc_section()):
        print(f"## {s.title}\n\n{s.text}\n")
        for t in s.tables:
            print(markdown_table(t), "\n")
