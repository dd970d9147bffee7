"""Reproduce the exoskeleton thesis (seed 001): kinematics, torques, PID, cascade and PSO tuning.

Runs ``diagrams/exo_fk.yaml`` (Figs. 4.1-4.6), ``exo_torques.yaml`` (Figs. 4.7-4.9),
``exo_pid.yaml`` (Figs. 4.10-4.12), ``exo_pid_disturbed.yaml`` (Figs. 4.15-4.17),
``exo_cascade.yaml`` with the Table 4.1 gains (Figs. 4.22-4.24) and the PSO tuning of the
cascade (``benchmarks/tune_specs/exo_cascade.yaml``, Table 3.5, Table 4.1, Figs. 4.18-4.21),
and writes into the output folder ``report.html`` and ``report.md`` (PNG figures beside
it) with every reproduced number beside the thesis's value and the difference explained,
plus the tuning run's record ``tune.json``::

    python -m benchmarks.reproduce_exo -o out/reproduce/exo            # full tuning, 25 x 625
    python -m benchmarks.reproduce_exo -o out/reproduce/exo --quick    # 25 x 10

``--iterations``/``--particles`` override the tuning's size either way.  The full tuning
takes about 8-14 minutes on the 2-core machine (see ``benchmarks/tune.py``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import simwire
from simwire.report import ReportSection, Table, write_report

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
    return {"parts": parts, "fitness": sum(parts.values()), "appendix_g": appendix_g(res), "floor": jump_floor(res),
            "final": thesis_angles(res.signal("rec.pos")[-1, 0, :]),
            "max_pos_err_deg": float(np.degrees(np.abs(res.signal("rec.pos_error")).max()))}


def run_controls() -> dict:
    """The three closed loops, full length."""
    names = {"pid": "exo_pid", "pid_dist": "exo_pid_disturbed", "cascade": "exo_cascade"}
    return {key: simwire.simulate(DIAGRAMS / f"{name}.yaml") for key, name in names.items()}


def run_tuning(iterations, particles):
    """The PSO tuning of the cascade's 9 gains (spec defaults: Table 3.5) and its wall time."""
    from simwire.tune import tune
    return tune("exo_cascade", SPEC, iterations=iterations, particles=particles, quiet=not sys.stderr.isatty())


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
- **Dynamics.**  The thesis derived M, C and G by hand (appendix E), and its appendices
  disagree in places (the sign of d3, which a is which); here they are derived from the DH
  table and the appendix E inertial data (`diagrams/models/exo_arm.yaml`, every choice
  documented there), with the principal moments only, as the thesis's model uses.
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
  gains at the bounds.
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
    return ReportSection("5. Differences explained",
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


# ----------------------------------------------------------------------------- sections
def kinematics_section(fk) -> ReportSection:
    return ReportSection("1. Forward kinematics (Sec. 4.1)",
                         "End-effector position in mm at the zero pose and the three test poses; angles "
                         "are Table 3.2's theta_i, as appendix A's `fwd_kin` takes them.",
                         tables=[fk_table(fk)])


def torque_section(res) -> ReportSection:
    return ReportSection("2. Joint torques along the cubic trajectory (Sec. 4.2)",
                         "Appendix D moves the DH joint variables from (90, -90, 0) deg to "
                         "(90 - theta1, -90 + theta2, -theta3) in 600 s; torques are in those variables.",
                         tables=[torque_table(torque_numbers(res))],
                         figures=[(plot_torques(res), "Joint torques along the trajectories (Figs. 4.7-4.9)")])


def control_section(runs, nums) -> ReportSection:
    figs = [(plot_tracking(runs["pid"], "PID, no disturbance"), "PID tracking (Figs. 4.10-4.12)"),
            (plot_tracking(runs["pid_dist"], "PID, 2 N m / 1 N m disturbances at t = 300 s"),
             "Disturbed PID tracking (Figs. 4.15-4.17)"),
            (plot_tracking(runs["cascade"], "Cascade PID, Table 4.1 gains, disturbed"),
             "Cascade tracking (Figs. 4.22-4.24)")]
    return ReportSection("3. PID, disturbed PID and cascade (Sec. 4.3)",
                         "Fitness eq. (3.88): the sum over the joints of the mean absolute position "
                         "(rad), velocity (rad/s) and acceleration (rad/s^2) tracking errors.  Final "
                         "angles in the thesis's theta (deg); target (30, 0, 60).",
                         tables=[control_table(nums)], figures=figs)


def tuning_section(tr, tuned, table41, iterations, particles) -> ReportSection:
    from simwire.tune.report import convergence_figure, gains_figure
    low = [p.low for p in tr.spec.parameters]
    high = [p.high for p in tr.spec.parameters]
    figs = [(convergence_figure(tr.opt, "PSO convergence, eq. (3.88)"), "Best fitness per iteration (Fig. 4.18)"),
            (gains_figure(tr.names, tr.opt, low, high), "Best gains per iteration (Figs. 4.19-4.21)")]
    return ReportSection("4. PSO tuning of the cascade (Sec. 3.4.3.3, Table 4.1)",
                         "The thesis's PSO (c1 = 1, c2 = 2, inertia 0.5) on the disturbed cascade; the "
                         "whole run (history, every gain per iteration) is in `tune.json`.",
                         tables=[tuning_table(tr, tuned, table41, iterations, particles), gains_table(tr)], figures=figs)


def tuned_numbers(tr) -> dict:
    """The best gains re-simulated: :func:`control_numbers` of that run."""
    return control_numbers(simwire.simulate(DIAGRAMS / "exo_cascade.yaml", set=tr.best))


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
    parser.add_argument("--quick", action="store_true", help="reduced tuning: 25 particles x 10 iterations")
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
    tuned = tuned_numbers(tr)
    tr.write_json(out / "tune.json")
    sections = [kinematics_section(fk_numbers()),
                torque_section(simwire.simulate(DIAGRAMS / "exo_torques.yaml")),
                control_section(runs, nums),
                tuning_section(tr, tuned, nums["cascade"]["appendix_g"], iterations, particles),
                differences_section(nums)]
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
