"""Reproduce the exoskeleton thesis (seed 001): kinematics, torques, PID, cascade and PSO tuning.

Runs ``diagrams/exo_fk.yaml`` (Figs. 4.1-4.6), ``exo_torques.yaml`` (Figs. 4.7-4.9),
``exo_pid.yaml`` (Figs. 4.10-4.12), ``exo_pid_disturbed.yaml`` (Figs. 4.15-4.17),
``exo_cascade.yaml`` with the Table 4.1 gains (Figs. 4.22-4.24) and the PSO tuning of the
cascade (``benchmarks/tune_specs/exo_cascade.yaml``, Table 3.5, Table 4.1, Figs. 4.18-4.21)
and its tuned gains (Figs. 4.22-4.24 again), ``exo_fk_motion.yaml`` (Px, Py, Pz over time,
Figs. 4.2, 4.4, 4.6), ``exo_motor_step.yaml`` and ``motor_pid.yaml`` (the DC motor's step
response, eqs. 3.85-3.87), draws the motor and loop diagrams (Figs. 3.29-3.36) and compares
appendix E's gravity terms with the model.  It writes into the output folder
``report.html`` and ``report.md`` (PNG figures beside it), opening with a table of what is
reproduced, what differs and why, every reproduced number beside the thesis's value,
plus the tuning run's record ``tune.json``::

    python -m benchmarks.reproduce_exo -o out/reproduce/exo            # full tuning, 25 x 625
    python -m benchmarks.reproduce_exo -o out/reproduce/exo --quick    # 25 x 10

``--iterations``/``--particles`` override the tuning's size either way.  The full tuning
takes about 8-14 minutes on the 2-core machine (see ``benchmarks/tune.py``).  The report also
holds the sections of ``benchmarks/exo_appendices.py`` (Table 3.3, appendices B and C) and
``benchmarks/exo_pso_study.py`` (the PSO on the floor-free fitness; ``--quick``: its reduced
size), which write their own records (``pso_*.json``) into the output folder.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import simwire
from simwire.report import ReportFigure, ReportSection, Table, write_report

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
SPEC = ROOT / "benchmarks" / "tune_specs" / "exo_cascade.yaml"
POSES = [(0, 0, 0), (20, 70, 55), (80, 65, 55), (37, 93, 27)]
FK_FIGS = {(0, 0, 0): "start of Figs. 4.2, 4.4, 4.6", (20, 70, 55): "Figs. 4.1-4.2",
           (80, 65, 55): "Figs. 4.3-4.4", (37, 93, 27): "Figs. 4.5-4.6"}
TORQUE_FIGS = {(20, 70, 55): "Fig. 4.7", (80, 65, 55): "Fig. 4.8", (37, 93, 27): "Fig. 4.9"}
PLOT_POINTS = 2000                       # samples per plotted line (the runs have 12,001)
TARGET = (30.0, 0.0, 60.0)              # thesis angles theta (deg), Sec. 3.4.3.2
# Table 4.1 in the spec's order (Kp1 Ki1 Kd1 Kp2 Ki2 Kd2 Kp3 Ki3 Kd3)
TABLE_4_1 = {"pos_pid.kp": ("Kp1", 30.5720), "pos_pid.ki": ("Ki1", 0.4875), "pos_pid.kd": ("Kd1", 0.0979),
             "vel_pid.kp": ("Kp2", 27.4306), "vel_pid.ki": ("Ki2", 0.3887), "vel_pid.kd": ("Kd2", 0.0),
             "acc_pid.kp": ("Kp3", 4.5126), "acc_pid.ki": ("Ki3", 1.7286), "acc_pid.kd": ("Kd3", 0.0)}
KINDS = ("pos", "vel", "acc")


def _label(pose) -> str:
    return "_".join(str(v) for v in pose)


def _f(value, digits=4) -> str:
    return f"{round(float(value), digits) + 0.0:.{digits}f}"      # + 0.0: no "-0.0000"


def _g(value, digits=6) -> str:
    return f"{float(value):.{digits}g}"


# ----------------------------------------------------------------------------- numbers
def eq_3_12_mm(pose_deg) -> np.ndarray:
    """Px, Py, Pz of the thesis's own closed form, eq. (3.12), in mm (its symbols and signs)."""
    a2, a3, d2, d3, k = 335.2, 224.8, 70.0, 19.8, 75.0
    s1, s2, s3 = np.sin(np.radians(pose_deg))
    c1, c2, c3 = np.cos(np.radians(pose_deg))
    return np.array([a3 * (s1 * s3 - c1 * c3 * s2) - d2 * s1 + d3 * c1 * c2 - a2 * c1 * s2,
                     d2 * c1 - a3 * (c1 * s3 + c3 * s1 * s2) + d3 * c2 * s1 - a2 * s1 * s2,
                     -k - a2 * c2 - d3 * s2 - a3 * c2 * c3])


def fk_numbers() -> dict:
    """End-effector position (mm) of each pose from diagrams/exo_fk.yaml."""
    res = simwire.simulate(DIAGRAMS / "exo_fk.yaml")
    return {pose: np.atleast_2d(res[f"rec.p_{_label(pose)}"])[-1] for pose in POSES}


def torque_numbers(res) -> dict:
    """Per pose: torques at t = 0 and t = tf and the largest |torque| per joint (N m)."""
    out = {}
    for pose in POSES[1:]:
        tau = res[f"rec.tau_{_label(pose)}"]
        out[pose] = {"start": tau[0], "end": tau[-1], "max": np.abs(tau).max(axis=0)}
    return out


def thesis_angles(q_rad) -> np.ndarray:
    """Appendix D's DH joint variables (rad) as the thesis's theta (deg)."""
    q = np.degrees(q_rad)
    return np.array([90 - q[0], q[1] + 90, -q[2]])


def appendix_g(res) -> float:
    """Appendix G's fitness as coded: sum over signals of |sum(|ref| - |y|)| / N (DH variables)."""
    total = 0.0
    for kind in KINDS:
        ref, y = res.signal(f"rec.{kind}_ref")[:, 0, :], res.signal(f"rec.{kind}")[:, 0, :]
        total += np.abs(np.mean(np.abs(ref) - np.abs(y), axis=0)).sum()
    return float(total)


def jump_floor(res, t_dist=300.0) -> float:
    """The acceleration-error samples at t = 0 and t = t_dist alone, as eq. (3.88) counts them.

    At both instants the motor current cannot jump, so the acceleration error there is
    set by the load torque (gravity at t = 0, the disturbance step at t_dist), not by the
    gains: a floor under the fitness.
    """
    e = np.abs(res.signal("rec.acc_error")[:, 0, :])
    picks = [0, int(np.argmin(np.abs(res.time - t_dist)))]
    return float(e[picks].sum() / len(res.time))


def control_numbers(res) -> dict:
    """Eq. (3.88) and its parts, appendix G's variant, final angles, worst position error."""
    parts = {k: float(np.abs(res.signal(f"rec.{k}_error")[:, 0, :]).mean(axis=0).sum()) for k in KINDS}
    out = {"parts": parts, "fitness": sum(parts.values()), "appendix_g": appendix_g(res), "floor": jump_floor(res),
           "final": thesis_angles(res.signal("rec.pos")[-1, 0, :]),
           "max_pos_err_deg": float(np.degrees(np.abs(res.signal("rec.pos_error")).max()))}
    if "rec.disturbance" in res:          # the PID loops record their disturbance input
        d = res.signal("rec.disturbance")[:, 0, :]
        out["disturbance"] = d[-1]
        out["disturbance_time"] = float(res.time[np.argmax(np.abs(d).sum(axis=1) > 0)]) if d.any() else np.nan
    return out


def run_controls() -> dict:
    """The three closed loops, full length."""
    names = {"pid": "exo_pid", "pid_dist": "exo_pid_disturbed", "cascade": "exo_cascade"}
    return {key: simwire.simulate(DIAGRAMS / f"{name}.yaml") for key, name in names.items()}


def run_tuning(iterations, particles):
    """The PSO tuning of the cascade's 9 gains (spec defaults: Table 3.5) and its wall time."""
    from simwire.tune import tune
    return tune("exo_cascade", SPEC, iterations=iterations, particles=particles, quiet=not sys.stderr.isatty())


def fk_motion():
    """Px, Py, Pz (mm) along the moves from the zero pose to each test pose (Figs. 4.2, 4.4, 4.6),
    with eq. (3.12) evaluated on the same angles and the largest difference (mm)."""
    res = simwire.simulate(DIAGRAMS / "exo_fk_motion.yaml", engine="python")   # 500 steps: no C build
    out = {}
    for pose in POSES[1:]:
        theta = res[f"rec.theta_{_label(pose)}"]
        p, thesis = res[f"rec.p_{_label(pose)}"], np.array([eq_3_12_mm(np.degrees(th)) for th in theta])
        out[pose] = {"t": res.time, "p": p, "thesis": thesis, "diff": float(np.abs(p - thesis).max())}
    return out


# Table 3.4 (every joint) and the trial-and-error PID of Sec. 3.4.3.2
MOTOR = {"Jm": 0.1, "Bm": 1e-4, "Km": 0.633, "Kb": 0.633, "Ra": 0.3, "La": 12e-3}
PID = (9.5059, 55.3120, 0.4084)


def motor_tfs():
    """Eq. (3.85) as speed/voltage and current/voltage, and the closed loops of Fig. 3.30
    (unity feedback, K_tp = 1) with eq. (3.87)'s ideal PID and with motor_pid.yaml's filter."""
    import control as ct
    m, s = MOTOR, ct.tf("s")
    den = (m["Jm"] * s + m["Bm"]) * (m["La"] * s + m["Ra"]) + m["Km"] * m["Kb"]
    speed, current = m["Km"] / den, (m["Jm"] * s + m["Bm"]) / den
    kp, ki, kd = PID
    ideal = ct.feedback((kp + ki / s + kd * s) * speed / s, 1)
    filtered = ct.feedback((kp + ki / s + kd * s / (1 + s / 1000.0)) * speed / s, 1)
    return {"speed": speed, "current": current, "ideal": ideal, "filtered": filtered}


def motor_numbers() -> dict:
    """The open-loop 1 V step (exo_motor_step.yaml) and the PID position step (motor_pid.yaml),
    simwire's step metrics beside python-control's on eq. (3.85)-(3.87)."""
    import control as ct
    from simwire.analysis.stepinfo import step_metrics
    tfs = motor_tfs()
    step = simwire.simulate(DIAGRAMS / "exo_motor_step.yaml", engine="python")   # 1000 steps: no C build
    # the loop is linear: expm steps it exactly, 5000 steps instead of RK4's 50,000
    loop = simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides={"time.solver": "expm", "time.step": 1e-3},
                            engine="python")
    t = step.time
    fine = np.arange(0.0, 3.0, 2e-4)        # python-control's own grid would be too coarse for rise times
    w_ref = ct.step_response(tfs["speed"], t).outputs
    i_ref = ct.step_response(tfs["current"], t).outputs
    return {"step": step, "loop": loop, "w_ref": w_ref, "i_ref": i_ref,
            "speed": step_metrics(t, step["rec.speed"], y_final=float(tfs["speed"].dcgain()), y_initial=0.0),
            "speed_ref": ct.step_info(tfs["speed"], T=fine),
            "peak_current": float(step["rec.current"].max()),
            "fig329_diff": max(float(np.abs(step[f"rec.{k}"] - step[f"rec.{k}_fig329"]).max())
                               for k in ("speed", "current", "angle")),
            "ref_diff": float(np.abs(step["rec.speed"] - w_ref).max()),
            "loop_metrics": step_metrics(loop.time, loop["rec.angle"], y_final=1.0, y_initial=0.0),
            "ideal": ct.step_info(tfs["ideal"], T=fine), "filtered": ct.step_info(tfs["filtered"], T=fine),
            "loop_ref": ct.step_response(tfs["filtered"], loop.time).outputs}


def appendix_e_gravity(q, d3=19.8e-3) -> np.ndarray:
    """Appendix E's G1, G2, G3 (N m) exactly as printed, with its own constants (d3 = +19.8 mm,
    y2, y3 positive: its CAD frames), at DH joint variables ``q`` (rad)."""
    g, a2, m2, m3 = 9.81, 335.2e-3, 0.284, 0.149
    x2, y2, x3, y3 = 0.16009659, 0.01885291, 0.09429, 0.00036729
    c2, s2, c3, s3 = np.cos(q[1]), np.sin(q[1]), np.cos(q[2]), np.sin(q[2])
    return np.array([0.0,
                     -g * (m2 * (y2 * c2 - x2 * s2) - m3 * (a2 * s2 - d3 * c2 + x3 * c3 * s2 + y3 * s2 * s3)),
                     -g * m3 * (y3 * c2 * c3 - x3 * c2 * s3)])


# DH joint variables (deg) where appendix E's gravity is compared: the start of appendix D,
# the ends of the three test trajectories (q = 90 - theta1, -90 + theta2, -theta3) and two
# poses with cos(q2) far from 0, where d3 enters G2
GRAVITY_POSES = [(90, -90, 0), (70, -20, -55), (10, -25, -55), (53, 3, -27), (0, 0, 0), (30, 45, 60)]


def gravity_numbers() -> list:
    """Per pose: appendix E's G (its d3 = +19.8 mm), the model's G (exo_arm.yaml: d3 = -19.8 mm
    in appendix A's matrix) and appendix E's formula with d3 = -19.8 mm put in (a wrong mix)."""
    from simwire.robotics import load_arm
    arm = load_arm(DIAGRAMS / "models" / "exo_arm.yaml")
    rows = []
    for pose in GRAVITY_POSES:
        q = np.radians(pose)
        rows.append({"pose": pose, "app_e": appendix_e_gravity(q), "model": arm.gravity_torque(q)[0],
                     "mixed": appendix_e_gravity(q, d3=-19.8e-3)})
    return rows


# ----------------------------------------------------------------------------- tables
def fk_table(fk) -> Table:
    rows = []
    for pose in POSES:
        p, thesis = fk[pose], eq_3_12_mm(pose)
        rows.append([f"({pose[0]}, {pose[1]}, {pose[2]})", _f(p[0]), _f(p[1]), _f(p[2]),
                     f"figure only ({FK_FIGS[pose]})",
                     ", ".join(_f(v) for v in thesis),
                     f"max |diagram - eq. 3.12| = {np.abs(p - thesis).max():.1e} mm"])
    return Table(["pose theta1, theta2, theta3 [deg]", "Px [mm]", "Py [mm]", "Pz [mm]", "thesis",
                  "thesis eq. (3.12) evaluated [mm]", "difference explained"], rows,
                 "End-effector position in frame 0 (diagrams/exo_fk.yaml)")


def torque_table(tq) -> Table:
    rows = []
    for pose, v in tq.items():
        for j in range(3):
            rows.append([f"({pose[0]}, {pose[1]}, {pose[2]})", f"joint {j + 1}", _f(v["start"][j]),
                         _f(v["end"][j]), _f(v["max"][j]), f"figure only ({TORQUE_FIGS[pose]})"])
    return Table(["pose [deg]", "joint", "torque at t = 0 [N m]", "torque at t = 600 s [N m]",
                  "max |torque| [N m]", "thesis"], rows,
                 "Inverse dynamics along the appendix D cubic trajectories (diagrams/exo_torques.yaml)")


def _angles(a) -> str:
    return ", ".join(f"{v:.4f}" for v in a)


def control_table(c) -> Table:
    p, d, k = c["pid"], c["pid_dist"], c["cascade"]
    ratio = {kind: d["parts"][kind] / p["parts"][kind] for kind in KINDS}
    rows = [
        ["PID: final angles [deg]", "reaches (30, 0, 60) (Fig. 4.10, figure only)", _angles(p["final"]),
         f"max |final - target| = {np.abs(p['final'] - TARGET).max():.1e} deg"],
        ["PID: fitness eq. (3.88)", "figure only (Figs. 4.10-4.12: 'tracks')", _g(p["fitness"]),
         "the thesis prints no fitness for the trial-and-error PID"],
        ["PID: position / velocity / acceleration parts", "figure only",
         " / ".join(_g(p["parts"][kk]) for kk in KINDS), _share(p)],
        ["PID disturbed: final angles [deg]", "position still tracks (Fig. 4.15)", _angles(d["final"]),
         f"max position error {d['max_pos_err_deg']:.3f} deg (just after the steps at t = 300 s)"],
        ["PID disturbed: fitness eq. (3.88)", "figure only", _g(d["fitness"]),
         f"{d['fitness'] / p['fitness']:.2f} x the undisturbed PID"],
        ["PID disturbed: position / velocity / acceleration parts", "velocity and acceleration degrade "
         "(Figs. 4.16-4.17)", " / ".join(_g(d["parts"][kk]) for kk in KINDS),
         f"x {ratio['pos']:.2f} / {ratio['vel']:.2f} / {ratio['acc']:.2f} against no disturbance: the thesis's "
         f"finding (timing of the 2 / 1 N m steps not given; here t = 300 s)"],
        ["cascade (Table 4.1), disturbed: final angles [deg]", "reaches (30, 0, 60) (Fig. 4.22)",
         _angles(k["final"]), f"max |final - target| = {np.abs(k['final'] - TARGET).max():.1e} deg"],
        ["cascade (Table 4.1), disturbed: fitness eq. (3.88)", "figure only (Fig. 4.18)", _g(k["fitness"]),
         f"{k['fitness'] / d['fitness']:.3f} x the disturbed PID: the cascade is better, as in the thesis"],
        ["cascade: position / velocity / acceleration parts", "figure only (Figs. 4.22-4.24)",
         " / ".join(_g(k["parts"][kk]) for kk in KINDS), _share(k)],
        ["acceleration samples at t = 0 and 300 s alone: PID / PID disturbed / cascade", "-",
         " / ".join(_g(c[key]["floor"]) for key in ("pid", "pid_dist", "cascade")),
         f"{_pct(p)} / {_pct(d)} / {_pct(k)} of each fitness: two of the 12,001 samples, set by the load "
         "torque (the current cannot jump), not by the gains"],
        ["appendix G's fitness as coded: PID / PID disturbed / cascade", "-",
         " / ".join(_g(c[key]["appendix_g"]) for key in ("pid", "pid_dist", "cascade")),
         "|sum(|ref| - |y|)| / N per signal (DH variables): signed errors cancel, so it is smaller than "
         "eq. (3.88) and is not a tracking error; this report uses eq. (3.88)"],
    ]
    return Table(["quantity", "thesis", "reproduced", "difference explained"], rows,
                 "Closed loops to theta = (30, 0, 60) deg in 600 s (h = 0.05 s, solver expm)")


def _pct(c) -> str:
    return f"{100 * c['floor'] / c['fitness']:.1f} %"


def _share(c) -> str:
    return f"acceleration = {100 * c['parts']['acc'] / c['fitness']:.1f} % of the fitness"


def tuning_table(tr, tuned, table41, iterations, particles) -> Table:
    opt, bd, floor = tr.opt, tr.breakdown, tuned["floor"]
    rows = [
        ["PSO size", "25 particles x 625 iterations (Table 3.5)", f"{particles} x {iterations}",
         "the full thesis size" if (particles, iterations) == (25, 625) else "reduced (--quick or options)"],
        ["simulations / wall time", "not given", f"{opt.evaluations} / {tr.wall_time:.1f} s",
         f"{1e3 * tr.wall_time / max(1, opt.evaluations):.1f} ms per simulation; each iteration is one "
         "batched simulation of the swarm (this machine, 2 shared cores)"],
        ["fitness of the Table 4.1 gains (this model)", "figure only (Fig. 4.18)", _g(tr.initial_cost),
         "the thesis prints no fitness value"],
        ["best fitness found", "figure only (Fig. 4.18)", _g(opt.cost),
         f"{100 * (opt.cost / tr.initial_cost - 1):+.2f} % against the Table 4.1 gains on this model; above "
         f"the gain-independent floor {_g(floor)} (section 3): Table 4.1 by "
         f"{100 * (tr.initial_cost / floor - 1):.2f} %, the best by {100 * (opt.cost / floor - 1):.2f} %"],
        ["best: position / velocity / acceleration parts", "-",
         " / ".join(_g(bd[k][1]) for k in ("position", "velocity", "acceleration")),
         f"Table 4.1: {' / '.join(_g(bd[k][0]) for k in ('position', 'velocity', 'acceleration'))}; "
         "the acceleration part dominates both"],
        ["appendix G's fitness: Table 4.1 / best", "-", f"{_g(table41)} / {_g(tuned['appendix_g'])}",
         "the coded variant (not minimized here)"],
        ["best, disturbed: final angles [deg]", "reaches (30, 0, 60) (Fig. 4.22)", _angles(tuned["final"]), "-"],
    ]
    return Table(["quantity", "thesis", "reproduced", "difference explained"], rows,
                 "PSO tuning of the cascade (benchmarks/tune_specs/exo_cascade.yaml, seed "
                 f"{tr.spec.options['seed']})")


def gains_table(tr) -> Table:
    rows = []
    for p, v in zip(tr.spec.parameters, tr.opt.x):
        name, thesis = TABLE_4_1[p.key]
        at_bound = " (at the bound)" if min(abs(v - p.low), abs(v - p.high)) < 1e-9 * max(1, p.high) else ""
        rows.append([f"{name} ({p.key})", f"[{_g(p.low)}, {_g(p.high)}]", _f(thesis), _f(v) + at_bound,
                     _f(v - thesis)])
    return Table(["gain", "bounds (ours)", "thesis (Table 4.1)", "tuned", "tuned - thesis"], rows,
                 "Tuned gains beside Table 4.1")


DIFFERENCES = """\
Why the numbers differ from the thesis (or cannot be compared):

- **Figures only.**  The thesis gives its kinematics, torques and tracking as figures
  (Figs. 4.1-4.24) without numbers, so those rows compare with what the figures show
  ("figure only"); the one exact comparison is eq. (3.12), the thesis's own closed form,
  which the diagram matches to rounding.
- **Dynamics.**  The thesis derived M, C and G by hand (appendix E).  Its appendices write
  the same geometry in two notations: appendix A puts d3 = -19.8 mm into the DH matrix,
  appendix E uses d3 = +19.8 mm in formulas written for that sign, and appendix A numbers the
  link lengths a3, a4 where Table 3.2 and appendix E say a2, a3 (section 6 shows appendix E's
  gravity terms equal the model's).  Here M, C and G are derived from the DH table and the
  appendix E inertial data (`diagrams/models/exo_arm.yaml`, every choice documented there),
  with the principal moments only, as the thesis's model uses.
  The torques therefore match the thesis's model only as far as its hand derivation is
  right; the test suite checks them against an independent Newton-Euler implementation.
- **Loop details the thesis leaves out**: the timing of the 2 N m / 1 N m disturbances
  (here steps at t = 300 s), Simulink's solver and step (here exact `expm` steps sampled
  every 0.05 s), the derivative filter (N = 100, Simulink's default) and a gear ratio
  (none: n = 1).  Each changes the fitness values.
- **The acceleration term dominates eq. (3.88).**  It is {acc_low:.1f} % (PID) to
  {acc_high:.1f} % (cascade, Table 4.1) of the fitness; the two acceleration samples at
  t = 0 (gravity acts before any current flows: T/Jm) and t = 300 s (the disturbance
  steps) alone are {floor:.0f} % of the cascade's fitness, and no gain changes them.  The
  position and velocity terms barely steer the search: the fitness landscape is flat in
  many directions, so PSO can end far from Table 4.1 at nearly the same fitness, with
  gains at the bounds.  Section 5b takes those samples out of the fitness and tunes again.
- **Appendix G's code defect.**  The MATLAB fitness computes |sum(|ref| - |y|)| / N per
  signal, not mean |ref - y| (eq. 3.88): signed differences cancel and y = -ref scores
  zero.  The thesis's PSO minimized that coded variant on its own model; this tuning
  minimizes eq. (3.88), so Table 4.1 need not be its optimum here.
- **Bounds.**  The thesis gives no search bounds; ours (the spec's [0, 50], [0, 5], [0, 1])
  contain Table 4.1.  A gain at a bound means the optimum of eq. (3.88) on this model lies
  outside them.
"""


def differences_section(nums) -> ReportSection:
    shares = [100 * n["parts"]["acc"] / n["fitness"] for n in nums.values()]
    floor = 100 * nums["cascade"]["floor"] / nums["cascade"]["fitness"]
    return ReportSection("7. Differences explained",
                         DIFFERENCES.format(acc_low=min(shares), acc_high=max(shares), floor=floor))


# ----------------------------------------------------------------------------- figures
def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_torques(res):
    """Joint torques along each trajectory (one panel per pose), like Figs. 4.7-4.9."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7.5))
    for ax, pose in zip(axes, POSES[1:]):
        tau = res[f"rec.tau_{_label(pose)}"]
        for j in range(3):
            ax.plot(res.time, tau[:, j], label=f"joint {j + 1}")
        ax.set_title(f"theta = {pose} deg (thesis {TORQUE_FIGS[pose]})", loc="left", fontsize="medium")
        ax.set_ylabel("torque [N m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def plot_tracking(res, title):
    """Reference and actual position, velocity and acceleration of each joint (DH variables)."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 3, sharex=True, figsize=(11, 7.5))
    every = max(1, len(res.time) // PLOT_POINTS)      # thinned: the report renders each figure twice
    units = {"pos": "rad", "vel": "rad/s", "acc": "rad/s^2"}
    for r, kind in enumerate(KINDS):
        t = res.time[::every]
        ref, y = res.signal(f"rec.{kind}_ref")[::every, 0, :], res.signal(f"rec.{kind}")[::every, 0, :]
        for j in range(3):
            ax = axes[r, j]
            ax.plot(t, ref[:, j], "k-", lw=1.6, label="reference")
            ax.plot(t, y[:, j], "C3--", lw=1.0, label="actual")
            ax.set_title(f"{kind}, joint {j + 1} [{units[kind]}]", fontsize=9)
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_fk_motion(motion):
    """Px, Py, Pz over time, one panel per test pose, like Figs. 4.2, 4.4 and 4.6."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, sharey=True, figsize=(12, 3.6))
    for ax, pose in zip(axes, POSES[1:]):
        m = motion[pose]
        for c, name in enumerate(("Px", "Py", "Pz")):
            ax.plot(m["t"], m["p"][:, c], f"C{c}-", lw=1.8, label=f"{name} simwire")
            ax.plot(m["t"], m["thesis"][:, c], "k--", lw=0.9, label="eq. (3.12)" if c == 2 else None)
        ax.set_title(f"theta = {pose} deg (Fig. {FK_FIGS[pose].split('-')[-1]})", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("end-effector position [mm]")
    axes[0].legend(fontsize="small")
    fig.tight_layout()
    return fig


def plot_disturbance(res):
    """The disturbance torques on the upper arm (joint 2) and forearm (joint 3), Figs. 4.13-4.14."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, sharey=True, figsize=(10, 3.2))
    every = max(1, len(res.time) // PLOT_POINTS)
    d = res.signal("rec.disturbance")[::every, 0, :]
    for ax, j, what, fig_no in zip(axes, (1, 2), ("upper arm (joint 2)", "forearm (joint 3)"), ("4.13", "4.14")):
        ax.plot(res.time[::every], d[:, j], "C3-")
        ax.set_title(f"disturbance on the {what} (Fig. {fig_no})", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("torque [N m]")
    fig.tight_layout()
    return fig


def plot_motor(mn):
    """Open-loop 1 V step (speed and current) and the PID position step, each beside
    python-control's response of the thesis's transfer functions."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    step, loop = mn["step"], mn["loop"]
    axes[0].plot(step.time, step["rec.speed"], "C0-", lw=2.2, label="motor.dc")
    axes[0].plot(step.time, step["rec.speed_fig329"], "C1-", lw=1.2, label="Fig. 3.29 from blocks")
    axes[0].plot(step.time, mn["w_ref"], "k--", lw=1.0, label="eq. (3.85) (python-control)")
    axes[0].set_title("speed after a 1 V step [rad/s]", fontsize=9)
    axes[1].plot(step.time, step["rec.current"], "C0-", lw=2.2, label="motor.dc")
    axes[1].plot(step.time, step["rec.current_fig329"], "C1-", lw=1.2, label="Fig. 3.29 from blocks")
    axes[1].plot(step.time, mn["i_ref"], "k--", lw=1.0, label="python-control")
    axes[1].set_title("current after a 1 V step [A]", fontsize=9)
    every = max(1, len(loop.time) // PLOT_POINTS)
    axes[2].plot(loop.time[::every], loop["rec.angle"][::every], "C0-", lw=2.2, label="motor_pid.yaml")
    axes[2].plot(loop.time[::every], mn["loop_ref"][::every], "k--", lw=1.0, label="eqs. (3.85), (3.87)")
    axes[2].set_title("PID position step (Fig. 3.30) [rad]", fontsize=9)
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    fig.tight_layout()
    return fig


# the shipped diagrams that draw the thesis's motor and loop figures
DRAWINGS = [("exo_motor_step", "Fig. 3.29: the DC motor (eqs. 3.81-3.85), as the motor.dc block and built "
             "from elementary blocks (exo_motor_step.yaml)"),
            ("motor_pid", "Fig. 3.30: the DC motor under PID position control, K_tp = 1 (motor_pid.yaml)"),
            ("exo_pid", "Figs. 3.31-3.33: one PID per joint motor, the arm's inverse dynamics as the load, "
             "disturbance steps on joints 2 and 3 (exo_pid.yaml: zero; exo_pid_disturbed.yaml: 2 and 1 N m)"),
            ("exo_cascade", "Figs. 3.34-3.36: the cascade of position, velocity and acceleration PIDs "
             "(exo_cascade.yaml; Fig. 3.35 is the same with T_upper = T_fore = 0)")]


def drawings() -> list:
    """simwire's drawings of the motor and loop diagrams (inline SVG in the HTML report)."""
    from simwire.draw import draw
    return [ReportFigure(draw(DIAGRAMS / f"{name}.yaml", title=f"{name}.yaml"), caption, fmt="svg", dpi=72,
                         name=f"diagram-{name}")
            for name, caption in DRAWINGS]


# ----------------------------------------------------------------------------- sections
def kinematics_section(fk, motion) -> ReportSection:
    return ReportSection("1. Forward kinematics (Sec. 4.1)",
                         "End-effector position in mm at the zero pose and the three test poses; angles "
                         "are Table 3.2's theta_i, as appendix A's `fwd_kin` takes them.  The figure "
                         "follows Px, Py, Pz from the zero pose to each test pose as Figs. 4.2, 4.4 and "
                         "4.6 do (`diagrams/exo_fk_motion.yaml`, appendix D's cubic over 10 s: the thesis "
                         "gives neither duration nor profile), beside eq. (3.12) on the same angles.",
                         tables=[fk_table(fk)],
                         figures=[(plot_fk_motion(motion), "Px, Py, Pz from the zero pose to the test poses "
                                   "(Figs. 4.2, 4.4, 4.6); dashed: the thesis's eq. (3.12)")])


def torque_section(res) -> ReportSection:
    return ReportSection("2. Joint torques along the cubic trajectory (Sec. 4.2)",
                         "Appendix D moves the DH joint variables from (90, -90, 0) deg to "
                         "(90 - theta1, -90 + theta2, -theta3) in 600 s; torques are in those variables.",
                         tables=[torque_table(torque_numbers(res))],
                         figures=[(plot_torques(res), "Joint torques along the trajectories (Figs. 4.7-4.9)")])


def control_section(runs, nums) -> ReportSection:
    figs = [(plot_tracking(runs["pid"], "PID, no disturbance"), "PID tracking (Figs. 4.10-4.12)"),
            (plot_disturbance(runs["pid_dist"]), "Disturbance inputs of the disturbed loops: 2 N m on the upper "
             "arm, 1 N m on the forearm (Figs. 4.13-4.14; the thesis gives no timing: steps at t = 300 s)"),
            (plot_tracking(runs["pid_dist"], "PID, 2 N m / 1 N m disturbances at t = 300 s"),
             "Disturbed PID tracking (Figs. 4.15-4.17)"),
            (plot_tracking(runs["cascade"], "Cascade PID, Table 4.1 gains, disturbed"),
             "Cascade tracking (Figs. 4.22-4.24)")]
    return ReportSection("4. PID, disturbed PID and cascade (Sec. 4.3)",
                         "Fitness eq. (3.88): the sum over the joints of the mean absolute position "
                         "(rad), velocity (rad/s) and acceleration (rad/s^2) tracking errors.  Final "
                         "angles in the thesis's theta (deg); target (30, 0, 60).",
                         tables=[control_table(nums)], figures=figs)


def tuning_section(tr, tuned, table41, iterations, particles, tuned_run) -> ReportSection:
    from simwire.tune.report import convergence_figure, gains_figure
    low = [p.low for p in tr.spec.parameters]
    high = [p.high for p in tr.spec.parameters]
    figs = [(convergence_figure(tr.opt, "PSO convergence, eq. (3.88)"), "Best fitness per iteration (Fig. 4.18)"),
            (gains_figure(tr.names, tr.opt, low, high), "Best gains per iteration (Figs. 4.19-4.21)"),
            (plot_tracking(tuned_run, f"Cascade PID, gains tuned here ({particles} x {iterations}), disturbed"),
             "Cascade tracking with simwire's PSO-tuned gains (Figs. 4.22-4.24 show Table 4.1's)")]
    return ReportSection("5. PSO tuning of the cascade (Sec. 3.4.3.3, Table 4.1)",
                         "The thesis's PSO (c1 = 1, c2 = 2, inertia 0.5) on the disturbed cascade; the "
                         "whole run (history, every gain per iteration) is in `tune.json`.",
                         tables=[tuning_table(tr, tuned, table41, iterations, particles), gains_table(tr)], figures=figs)


def tuned_run(tr):
    """The disturbed cascade re-simulated with the best gains of the tuning."""
    return simwire.simulate(DIAGRAMS / "exo_cascade.yaml", overrides=tr.best)


def motor_table(mn) -> Table:
    sp, ref, lm = mn["speed"], mn["speed_ref"], mn["loop_metrics"]
    rows = [
        ["motor: steady speed per volt [rad/s]", "eq. (3.85): Km / (Bm Ra + Km Kb), no value printed",
         _g(sp.steady_state), f"python-control on eq. (3.85): {_g(ref['SteadyStateValue'])}"],
        ["motor: speed overshoot / rise 10-90 % / settling 2 %", "not given",
         f"{sp.overshoot:.2f} % / {sp.rise_time:.4f} s / {sp.settling_time:.4f} s",
         f"python-control (0.2 ms grid): {ref['Overshoot']:.2f} % / {ref['RiseTime']:.4f} s / "
         f"{ref['SettlingTime']:.4f} s"],
        ["motor: peak current after 1 V [A]", "not given", _g(mn["peak_current"], 5), "-"],
        ["motor: whole 1 V step, simwire vs eq. (3.85)", "-", f"max |speed diff| = {mn['ref_diff']:.1e} rad/s",
         "RK4 at h = 1 ms against python-control's exact response"],
        ["motor: motor.dc vs Fig. 3.29 from elementary blocks", "Fig. 3.29", f"max diff = {mn['fig329_diff']:.1e}",
         "speed, current and angle: the block is the figure"],
        ["PID position step: overshoot [%]", "not given (eq. 3.86-3.87, Fig. 3.30)",
         f"{lm.overshoot:.2f}", f"python-control, same filter N = 1000: {mn['filtered']['Overshoot']:.2f}; "
         f"eq. (3.87)'s ideal PID: {mn['ideal']['Overshoot']:.2f} (the filter makes the loop realizable)"],
        ["PID position step: rise 10-90 % / settling 2 % [s]", "not given",
         f"{lm.rise_time:.4f} / {lm.settling_time:.4f}",
         f"filtered: {mn['filtered']['RiseTime']:.4f} / {mn['filtered']['SettlingTime']:.4f}; ideal: "
         f"{mn['ideal']['RiseTime']:.4f} / {mn['ideal']['SettlingTime']:.4f}"],
    ]
    return Table(["quantity", "thesis", "reproduced", "difference explained"], rows,
                 "DC motor of Table 3.4: 1 V step without load (exo_motor_step.yaml) and PID position step "
                 "(motor_pid.yaml)")


def motor_section(mn) -> ReportSection:
    return ReportSection("3. DC motor and the control loops (Sec. 3.4.3, Figs. 3.29-3.36)",
                         "The thesis prints the motor's transfer function (eq. 3.85) and Simulink screenshots "
                         "of its loops but no step response; the step metrics below are compared with "
                         "python-control's response of the same transfer functions.  The drawings are "
                         "`simwire draw` of the shipped diagrams that implement each figure.",
                         tables=[motor_table(mn)],
                         figures=[(plot_motor(mn), "DC motor step responses (Table 3.4, eqs. 3.85-3.87)")]
                         + drawings())


def gravity_table(rows) -> Table:
    out = []
    for r in rows:
        out.append([f"q = {r['pose']}", ", ".join(_f(v) for v in r["app_e"][1:]),
                    ", ".join(_f(v) for v in r["model"][1:]), f"{np.abs(r['app_e'] - r['model']).max():.1e}",
                    f"{np.abs(r['mixed'] - r['model']).max():.1e}"])
    return Table(["DH joint variables [deg]", "App. E G2, G3 as printed (d3 = +19.8 mm) [N m]",
                  "model G2, G3 (App. A's matrix, d3 = -19.8 mm) [N m]", "max |App. E - model|",
                  "App. E with d3 = -19.8 mm put in: max |diff|"], out,
                 "Appendix E's gravity terms against the model's (G1 = 0 in both)")


def appendix_section(rows) -> ReportSection:
    worst = max(np.abs(r["app_e"] - r["model"]).max() for r in rows)
    return ReportSection("6. Appendices A and E: one geometry in two sign conventions",
                         "Appendix A's `fwd_kin` puts d3 = -19.8 mm into the standard modified-DH matrix "
                         "(its entry -sin(alpha2) d3 = -19.8 mm), eq. (3.9) prints that entry as -d3 and "
                         "appendix E's `dynNS` uses d3 = +19.8e-3 in formulas written for that sign.  Both "
                         "place frame 3's origin 19.8 mm along -y2: appendix E's gravity terms, as printed "
                         f"and with its own constants, equal the model built from appendix A to {worst:.0e} N m "
                         "at every pose below.  Putting appendix A's d3 = -19.8 mm into appendix E's "
                         "formulas instead would mix the conventions (last column).",
                         tables=[gravity_table(rows)])


def summary_table(fk, motion, mn, gravity, nums, tuned, tr, size, extras) -> Table:
    """The opening table: every figure and table of the thesis's results, what simwire gives
    for it and whether it is reproduced, differs (and why) or cannot be compared."""
    fk_diff = max(np.abs(fk[pose] - eq_3_12_mm(pose)).max() for pose in POSES)
    path_diff = max(m["diff"] for m in motion.values())
    g_diff = max(np.abs(r["app_e"] - r["model"]).max() for r in gravity)
    p, d, k = nums["pid"], nums["pid_dist"], nums["cascade"]
    target = lambda n: f"final angles within {np.abs(n['final'] - TARGET).max():.0e} deg of (30, 0, 60)"
    full = size == (25, 625)
    rows = [
        ["end-effector position at the 3 test poses", "Sec. 4.1, eq. (3.12), Figs. 4.1, 4.3, 4.5 (no numbers)",
         f"max |simwire - eq. 3.12| = {fk_diff:.0e} mm (section 1)", "reproduced: the thesis's own closed form"],
        ["Px, Py, Pz over time", "Figs. 4.2, 4.4, 4.6 (plots only)",
         f"plotted (section 1); along the path max |simwire - eq. 3.12| = {path_diff:.0e} mm",
         "reproduced in shape and end values; duration and profile of the move not given (here the "
         "appendix D cubic over 10 s)"],
        ["joint torques along the appendix D trajectories", "Sec. 4.2, Figs. 4.7-4.9 (plots only)",
         "tabulated and plotted (section 2)", "figure only: no numbers to compare; the tests check them "
         "against an independent Newton-Euler code"],
        ["DC motor transfer function, step response", "Sec. 3.4.3.1, Table 3.4, eq. (3.85), Fig. 3.29",
         f"1 V step: {_g(mn['speed'].steady_state, 5)} rad/s steady, max |simwire - eq. 3.85| = "
         f"{mn['ref_diff']:.0e} rad/s (section 3)", "reproduced; the thesis prints no step response"],
        ["PID position step of one motor", "eqs. (3.86)-(3.87), Fig. 3.30, Kp, Ki, Kd of Sec. 3.4.3.2",
         f"overshoot {mn['loop_metrics'].overshoot:.1f} % (filter N = 1000)",
         f"differs by the derivative filter only: eq. (3.87)'s ideal PID gives {mn['ideal']['Overshoot']:.1f} %"],
        ["motor and loop diagrams", "Figs. 3.29-3.36 (Simulink screenshots)",
         "drawn by simwire from the shipped diagrams (section 3)", "structure reproduced, not Simulink's layout"],
        ["PID tracking", "Figs. 4.10-4.12 (plots only)", f"{target(p)}; fitness {_g(p['fitness'], 4)}",
         "reproduced: tracks, as the thesis shows"],
        ["disturbance inputs", "Figs. 4.13-4.14: 2 N m upper arm, 1 N m forearm",
         f"steps to {_g(d['disturbance'][1], 3)} and {_g(d['disturbance'][2], 3)} N m at t = "
         f"{_g(d['disturbance_time'], 4)} s (section 4)", "magnitudes reproduced; timing not given (here the "
         "middle of the 600 s motion)"],
        ["disturbed PID tracking", "Figs. 4.15-4.17: position tracks, velocity and acceleration degrade",
         f"velocity / acceleration error x {d['parts']['vel'] / p['parts']['vel']:.1f} / "
         f"{d['parts']['acc'] / p['parts']['acc']:.1f}; max position error {d['max_pos_err_deg']:.2f} deg",
         "reproduced qualitatively"],
        ["cascade with Table 4.1's gains, disturbed", "Figs. 4.22-4.24", f"{target(k)}; fitness "
         f"{_g(k['fitness'], 4)} = {k['fitness'] / d['fitness']:.2f} x the disturbed PID's",
         "reproduced: the cascade beats the PID"],
        ["PSO tuning (9 gains)", "Table 3.5, Table 4.1, Figs. 4.18-4.21",
         f"{size[0]} x {size[1]}: best {_g(tr.opt.cost, 4)} vs Table 4.1's {_g(tr.initial_cost, 4)} "
         "(section 5)", ("differs: " if full else "reduced size (--quick or options); ") + "Table 4.1 is not "
         "the optimum of eq. (3.88) on this model, whose value is dominated by gain-independent terms "
         "(section 7); section 5b tunes without them"],
        ["cascade with simwire's tuned gains, disturbed", "Figs. 4.22-4.24 (drawn with Table 4.1's gains)",
         f"{target(tuned)}; fitness {_g(tuned['fitness'], 4)} (section 5)", "tracks as well as Table 4.1's"],
        ["sign of d3 in appendices A and E", "App. A: d3 = -19.8 mm; eq. (3.9): -d3; App. E: d3 = +19.8 mm",
         f"App. E's gravity terms = the model's to {g_diff:.0e} N m at 6 poses (section 6)",
         "consistent: one geometry in two sign conventions"],
    ]
    for quantity, paper, key, simwire_text in (
            ("inverse kinematics", "Table 3.3 (equations only)", "ik",
             "each row evaluated at the test poses; kinematics.serial_ik recovers the poses"),
            ("hand-derived M and C", "appendices B and C", "appendix_bc",
             "every entry against the sympy model at 6 poses")):
        if key in extras:
            rows.append([quantity, paper, f"{simwire_text} (section {extras[key].title.split('.')[0]})",
                         "compared entry by entry: the section says which entries agree as printed and "
                         "which carry typos"])
        else:
            rows.append([quantity, paper, "not in this report", "not reproduced here"])
    return Table(["quantity", "thesis (section, equation, figure)", "simwire", "verdict"], rows,
                 "What is reproduced, what differs and why")


INTRO = """\
Thesis (seed 001): a 3-DOF upper-limb rehabilitation exoskeleton with modified-DH
kinematics (Table 3.2, appendix A), Lagrange dynamics (appendix E), Table 3.4 DC motors,
PID and cascade PID control and PSO tuning.  Every number below comes from the shipped
diagrams (`diagrams/exo_*.yaml`) and `simwire.tune`; regenerate with
`python -m benchmarks.reproduce_exo -o out/reproduce/exo [--quick]`.
"""


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="out/reproduce/exo", help="output folder")
    parser.add_argument("--quick", action="store_true", help="reduced tuning (25 particles x 10 iterations) and PSO study")
    parser.add_argument("--iterations", type=int, help="PSO iterations (default 625, --quick 10)")
    parser.add_argument("--particles", type=int, help="PSO particles (default 25)")
    args = parser.parse_args(argv)
    iterations = args.iterations or (10 if args.quick else 625)
    particles = args.particles or 25
    out = Path(args.out)
    started = time.perf_counter()
    plt = _pyplot()
    runs = run_controls()
    nums = {key: control_numbers(res) for key, res in runs.items()}
    tr = run_tuning(iterations, particles)
    best_run = tuned_run(tr)
    tuned = control_numbers(best_run)
    tr.write_json(out / "tune.json")
    fk, motion, mn, gravity = fk_numbers(), fk_motion(), motor_numbers(), gravity_numbers()
    # sections of the companion modules: Table 3.3 and appendices B, C (exo_appendices.py),
    # the PSO study on the floor-free fitness (exo_pso_study.py)
    from benchmarks import exo_appendices, exo_pso_study
    extras = {"ik": exo_appendices.ik_section(), "appendix_bc": exo_appendices.appendix_bc_section()}
    extras["ik"].title = "1b. " + extras["ik"].title
    extras["appendix_bc"].title = "6b. " + extras["appendix_bc"].title
    sections = [kinematics_section(fk, motion),
                extras["ik"],
                torque_section(simwire.simulate(DIAGRAMS / "exo_torques.yaml")),
                motor_section(mn),
                control_section(runs, nums),
                tuning_section(tr, tuned, nums["cascade"]["appendix_g"], iterations, particles, best_run),
                exo_pso_study.pso_section(out, quick=args.quick,
                                          title="5b. PSO study: eq. (3.88) without its gain-independent floor"),
                appendix_section(gravity),
                extras["appendix_bc"],
                differences_section(nums)]
    summary = ReportSection("0. What is reproduced, what differs and why",
                            "One row per result of the thesis; the sections below hold the numbers and "
                            "figures.", tables=[summary_table(fk, motion, mn, gravity, nums, tuned, tr,
                                                              (particles, iterations), extras)])
    sections.insert(0, summary)
    html_path, md_path = write_report("Exoskeleton arm (seed 001): reproduced numbers", sections, out, intro=INTRO)
    plt.close("all")
    print(f"wrote {html_path} and {md_path}: tuning {particles} x {iterations} in {tr.wall_time:.1f} s, best "
          f"fitness {tr.opt.cost:.6g} (Table 4.1: {tr.initial_cost:.6g}); total {time.perf_counter() - started:.1f} s")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:   # Ctrl-C (SimulationInterrupted is one): a line, no traceback
        print(f"reproduce_exo: {exc or 'interrupted'}", file=sys.stderr)
        sys.exit(130)
