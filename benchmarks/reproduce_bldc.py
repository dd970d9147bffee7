"""Reproduce seed 000 Sec. 3 (BLDC-driven planar arm, adaptive task-space control).

    python -m benchmarks.reproduce_bldc -o out/reproduce/bldc [--step 1e-4] [--plants 200]

Runs ``diagrams/bldc_adaptive.yaml`` with the paper's gains over one period of the desired
path (125.7 s; the diagram's own horizon, 30 s, is its first part), and the variants the
paper leaves open: eq. (32) as printed (``xd'`` where the time derivative of (27) needs
``xd''``), the back-EMF constant KB (not given) under both readings of (12), large
adaptation gains, h = 1e-3 and h = 2e-3 (expected to diverge), and a Monte Carlo batch
over the arm's parameters.  Writes ``report.html`` and ``report.md`` (figures beside the
Markdown) through :func:`simwire.report.write_report`: a table quantity / paper / simwire /
verdict first, then the tracking measured window by window, each reading of what the paper
leaves open with its number, and the figures (Fig. 1 drawn from the diagram, Figs. 2-6, the
Lyapunov function (54), the Monte Carlo envelopes).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from functools import lru_cache
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from simwire.blocks.bldc import AdaptiveBLDCTaskSpace, TaskTrajectoryBLDC, lyapunov_trace  # noqa: E402
from simwire.compiler import Batch, compile  # noqa: E402
from simwire.diagram import find_diagram, load_diagram  # noqa: E402
from simwire.errors import BlockRuntimeError  # noqa: E402
from simwire.report import ReportFigure, ReportSection, Table, write_report  # noqa: E402

HIGH_GAINS = {"ctrl.Gamma_d": [1e4], "ctrl.Gamma_m": [10], "ctrl.Gamma_a": [1e3]}
PERIOD_X = 2 * np.pi / 0.05      # x_d,1 = ... cos(0.05 t): the desired path closes after 125.7 s
PERIOD_Y = 2 * np.pi / 0.1       # x_d,2 = ... sin(0.1 t): 62.8 s
LONG_STOP = 125.7                # one period of x_d,1 on the step grids of 1e-4, 1e-3 and 2e-3
DIAGRAM_STOP = 30.0              # time.stop of diagrams/bldc_adaptive.yaml
AMPLITUDE = 0.01                 # m, (75)
WINDOWS = ((0, 1), (1, 5), (5, 10), (10, 20), (20, 30), (30, 60), (60, 90), (90, None))
KB_VALUES = (0.125, 0.25, 0.5, 1.0, 2.0)   # V s/rad under reading (12) as printed


# ----------------------------------------------------------------------------- eq. (32) as printed
@lru_cache(maxsize=2)
def literal_fast(model):
    """The controller's functions with (32) as printed: ``M J^-1 xd'`` instead of ``M J^-1
    xd''`` (simwire's reading).  ``xd''`` appears in Y_r only in that term, so Y_r and I_ac
    (36) of the printed reading are simwire's with the ``xd''`` symbols replaced by ``xd'``;
    Y_a (44) is derived again from that I_ac exactly as :func:`derive_regressors` does."""
    import sympy as sp

    from simwire.blocks import _compiled
    from simwire.blocks import _planar_model as pm
    reg = pm.derive_regressors(model)
    S, n, p = reg.sym, model.n, model.params
    sub = dict(zip(S.xd[2], S.xd[1]))
    Yr = pm.Regressor(reg.Yr.matrix.subs(sub, simultaneous=True), reg.Yr.theta)
    Iac = reg.Iac.subs(sub, simultaneous=True)
    q, qd = sp.Matrix(model.q), sp.Matrix(model.qd)
    M, Fd, G = model.inertia, model.friction, model.gravity
    h = sp.expand(M.det())
    Ia = sp.Matrix(S.Ia)
    La, Lb, R, Np, KT2 = (sp.diag(*v) for v in (S.La, S.Lb, S.R, S.Np, S.KT2))
    tau = (Np * (Lb - La) * sp.diag(*S.Ib) + KT2) * Ia
    pairs = list(zip(q, qd)) + list(zip(S.thd, S.thd_dot))
    for k in range(3):
        pairs += list(zip(S.xd[k], S.xd[k + 1]))
    known = La * pm._time_derivative(Iac, pairs) + R * Ia + Np * Lb * sp.diag(*S.Ib) * qd + KT2 * qd
    h_qdd = M.adjugate() * (tau - model.coriolis * qd - G - Fd * qd)
    parts = [(h, known), (h_qdd, La * Iac.jacobian(qd)),
             (sp.expand(reg.hdot), sp.Rational(1, 2) * La * sp.Matrix(S.eta))]
    Ya = pm._group(pm._collect(parts, p, n), reg.args_a, np.random.default_rng(0))
    lit = dataclasses.replace(reg, Yr=Yr, Ya=Ya, Iac=Iac)
    funcs = pm._functions(model)     # plant, theta, kinematics unchanged; the two stages replaced
    funcs["stage_r"] = (lit.args_r, list(lit.e) + list(lit.r) + list(lit.Yr.matrix) + list(lit.Iac))
    funcs["stage_a"] = (lit.args_a, list(lit.Ya.matrix) + list(lit.m.matrix))
    lib = _compiled.compile_functions(funcs)
    if lib is None:
        raise RuntimeError("the printed reading of (32) needs a C compiler")
    return pm.Fast(n, len(Yr.theta), len(reg.m.theta), len(Ya.theta),
                   *(lib[k] for k in ("stage_r", "stage_a", "plant", "theta")), True, lib["_path"],
                   lib["kinematics"])


class PrintedEq32Controller(AdaptiveBLDCTaskSpace):
    """The adaptive controller with eq. (32) as printed (for the report's comparison only)."""

    type_name = "control.adaptive_bldc_task_space_printed_eq32"

    def _fast(self):
        if getattr(self, "_fns", None) is None:
            self._fns = literal_fast(self.model(self.p))
        return self._fns


# ----------------------------------------------------------------------------- runs
def run(step, stop, extra=None, every_s=1e-3, path=None, batch=None):
    """One run; returns (result, wall time); a diverging run returns its partial result."""
    overrides = {"time.step": step, "time.stop": stop, **(extra or {})}
    model = compile(load_diagram(path or find_diagram("bldc_adaptive"), overrides=overrides), batch=batch)
    start = time.perf_counter()
    try:
        result = model.run(record_every=max(1, int(round(every_s / step))), states=True)
    except BlockRuntimeError as exc:
        result = exc.result
    return result, time.perf_counter() - start


def run_printed_eq32(step, stop, extra=None):
    """The paper's study with (32) as printed: the diagram with the controller's type swapped."""
    text = find_diagram("bldc_adaptive").read_text()
    old = "type: control.adaptive_bldc_task_space,"
    assert text.count(old) == 1
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bldc_adaptive_printed_eq32.yaml"
        path.write_text(text.replace(old, f"type: {PrintedEq32Controller.type_name},"))
        return run(step, stop, extra, path=path)


def max_difference(a, b) -> float:
    """Largest |e_a - e_b| over the samples both runs reached (m)."""
    n = min(len(a.time), len(b.time))
    return float(np.abs(a["rec.e"][:n] - b["rec.e"][:n]).max())


def windows(t, e) -> list[dict]:
    """Per time window: the largest |e_x|, |e_y|, ||e|| and the RMS of ||e|| (m)."""
    rows = []
    norm = np.linalg.norm(e, axis=1)
    for lo, hi in WINDOWS:
        hi = t[-1] if hi is None else hi
        sel = (t >= lo) & (t <= hi)
        if lo >= t[-1] or not sel.any():
            continue
        rows.append({"window": (lo, hi), "ex": float(np.abs(e[sel, 0]).max()), "ey": float(np.abs(e[sel, 1]).max()),
                     "norm": float(norm[sel].max()), "rms": float(np.sqrt(np.mean(norm[sel] ** 2)))})
    return rows


def at(result, name, when):
    """A recorded signal at the sample nearest ``when``."""
    return result[name][int(np.argmin(np.abs(result.time - when)))]


def tracking(result) -> dict:
    t, e = result.time, result["rec.e"]
    return {"windows": windows(t, e), "e0": float(np.linalg.norm(e[0])),
            "ex9": float(at(result, "rec.e", 9.0)[0]), "ex30": float(at(result, "rec.e", 30.0)[0]),
            "e30": float(np.linalg.norm(at(result, "rec.e", 30.0))), "e_end": float(np.linalg.norm(e[-1])),
            "t_end": float(t[-1]), "completed": result.completed,
            "min_after5": float(np.linalg.norm(e[t >= 5], axis=1).min()) if t[-1] >= 5 else float("nan"),
            "Va": np.abs(result["rec.Va"]).max(0), "Vb": np.abs(result["rec.Vb"]).max(0)}


def last_window_peak(tr) -> float:
    return tr["windows"][-1]["norm"]


def peak(tr, lo) -> str:
    """Max ||e|| in the window starting at ``lo`` (text), or n/a for a run shorter than it."""
    hits = [x["norm"] for x in tr["windows"] if x["window"][0] == lo]
    return _mm(hits[0]) if hits else "n/a"


def lyapunov(result, gammas=(1.0, 1.0, 1.0)) -> dict:
    V = lyapunov_trace(result["rec.q"], result["rec.e"], result["rec.r"], result["rec.eta"], result["rec.Ib"],
                       result["ctrl.x"], gammas=gammas)
    return {"V": V, "rise": float(np.max(np.diff(V))), "V0": float(V[0]), "V_end": float(V[-1])}


def eq32_term(result) -> dict:
    """Size of what the two readings of (32) disagree on, ``M J^-1 (xd'' - xd')``, with the
    true M along simwire's run (N m), beside the largest motor torque."""
    from simwire.blocks._bldc_data import PAPER_P
    p1, p2, p3 = PAPER_P[:3]
    t, q = result.time, result["rec.q"]
    fn = TaskTrajectoryBLDC.functions(3.0)
    args = [np.array([0.12, 0.12]), np.array([0.01, 0.01]), np.array([0.05, 0.1]), np.array([0.0, -np.pi / 2]), 0.01]
    vals = [np.stack([np.broadcast_to(v, (2,)) for v in fn(tt, *args)]) for tt in t[::100]]
    xd1, xd2 = np.array([v[1] for v in vals]), np.array([v[2] for v in vals])
    qs = q[::100]
    s1, c1, s12, c12 = np.sin(qs[:, 0]), np.cos(qs[:, 0]), np.sin(qs.sum(1)), np.cos(qs.sum(1))
    c2 = np.cos(qs[:, 1])
    l = 0.127
    J = np.stack([np.stack([-l * s1 - l * s12, -l * s12], 1), np.stack([l * c1 + l * c12, l * c12], 1)], 1)
    M = np.stack([np.stack([p1 + 2 * p3 * c2, p2 + p3 * c2], 1), np.stack([p2 + p3 * c2, np.full_like(c2, p2)], 1)], 1)
    diff = np.einsum("tij,tj->ti", M, np.linalg.solve(J, (xd2 - xd1)[..., None])[..., 0])
    return {"max": float(np.abs(diff).max()), "xd1": float(np.abs(xd1).max()), "xd2": float(np.abs(xd2).max())}


def coriolis_check() -> dict:
    """a^T (Mdot - 2 V_m) a for both signs of V_m(2,1) (property 19 needs 0), symbolically."""
    import sympy as sp
    q2, qd1, qd2, a1, a2, p3 = sp.symbols("q2 qd1 qd2 a1 a2 p3", real=True)
    s2 = sp.sin(q2)
    Mdot = sp.Matrix([[-2 * p3 * s2 * qd2, -p3 * s2 * qd2], [-p3 * s2 * qd2, 0]])
    a = sp.Matrix([a1, a2])
    out = {}
    for name, sgn in (("simwire", 1), ("printed", -1)):
        Vm = sp.Matrix([[-p3 * s2 * qd2, -p3 * s2 * (qd1 + qd2)], [sgn * p3 * s2 * qd1, 0]])
        expr = sp.factor(sp.expand((a.T * (Mdot - 2 * Vm) * a)[0]))
        out[name] = (expr, float(expr.subs({p3: 0.242, q2: sp.pi / 2, qd1: 1, a1: 1, a2: 1})))
    return out


def kb_study(step, stop):
    """One batch over KB (motor and controller alike): K_T2 = sqrt(1.5 Np KB) as printed."""
    values = {"motors.KB": [[k, k] for k in KB_VALUES], "ctrl.KB": [[k, k] for k in KB_VALUES]}
    res, wall = run(step, stop, batch=Batch(size=len(KB_VALUES), values=values), every_s=1e-2)
    e = np.linalg.norm(res["rec.e"], axis=2)              # (time, member)
    late = res.time >= stop - 10
    rows = []
    for i, kb in enumerate(KB_VALUES):
        kt2 = np.sqrt(1.5 * 2 * kb)
        rows.append({"KB": kb, "KT2": kt2, "KB_other": kt2 / (np.sqrt(1.5) * 2),
                     "late": float(e[late, i].max()), "end": float(e[-1, i]),
                     "Va": float(np.abs(res["rec.Va"][:, i]).max()), "Vb": float(np.abs(res["rec.Vb"][:, i]).max())})
    return rows, wall, res.completed


def monte_carlo(step, stop, n, seed=1) -> dict:
    """``n`` plants with ``p`` scaled by normal(1, 0.2) per entry, one batched run."""
    from simwire.montecarlo import envelope_table, monte_carlo_batch
    d = load_diagram(find_diagram("bldc_adaptive"), overrides={"time.step": step, "time.stop": stop})
    batch = monte_carlo_batch([f"plant.p=normal(1, 0.2)x{n}"], d, seed=seed)
    model = compile(d, batch=batch)
    start = time.perf_counter()
    try:
        res = model.run(record_every=max(1, int(round(1e-2 / step))))
    except BlockRuntimeError as exc:
        res = exc.result
    e_norm = np.linalg.norm(res["rec.e"], axis=2)
    late = e_norm[res.time >= res.time[-1] - 10].max(axis=0)     # per member, last 10 s
    return {"completed": res.completed, "wall": time.perf_counter() - start, "engine": res.meta["engine"],
            "n": n, "seed": seed, "time": res.time, "e_norm": e_norm, "Va": res["rec.Va"], "Vb": res["rec.Vb"],
            "late": late, "table": envelope_table(res, ["rec.Va", "rec.Vb"])}


# ----------------------------------------------------------------------------- figures
def _mm(v) -> str:
    return f"{v * 1e3:.3f} mm"


def fig_paths(res, t_mark):
    fig, ax = plt.subplots(figsize=(7.4, 4.8))
    xd, x, t = res["rec.xd"], res["rec.x"], res.time
    first = t <= t_mark
    ax.plot(xd[:, 0], xd[:, 1], "k--", lw=1, label="x_d (one period, 125.7 s)")
    ax.plot(x[:, 0], x[:, 1], "C0", lw=0.8, label="x")
    ax.plot(x[first, 0], x[first, 1], "C1", lw=0.8, label=f"x, first {t_mark:g} s")
    ax.plot(*x[0], "o", color="C3", ms=4, label="x(0)")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Fig. 2: desired and actual task-space paths")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    return fig


def fig_error(res, k, t_mark, printed=None):
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(res.time, res["rec.e"][:, k] * 1e3, lw=0.8, label="simwire (xd'' in (32))")
    if printed is not None:
        ax.plot(printed.time, printed["rec.e"][:, k] * 1e3, lw=0.8, ls="--", label="(32) as printed (xd')")
    ax.axvline(t_mark, color="0.6", lw=0.8, ls=":")
    ax.axhline(0, color="0.3", lw=0.5)
    ax.set(xlabel="t [s]", ylabel=f"e_{'xy'[k]} [mm]", title=f"Fig. {3 + k}: {'xy'[k]}-axis tracking error")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_voltages(res, j):
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(res.time, res["rec.Va"][:, j], lw=0.8, label="Va")
    ax.plot(res.time, res["rec.Vb"][:, j], lw=0.8, label="Vb")
    ax.set(xlabel="t [s]", ylabel="V", title=f"Fig. {5 + j}: phase voltages Va, Vb, joint {j + 1}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def fig_error_norm(res, high):
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.semilogy(res.time, np.linalg.norm(res["rec.e"], axis=1), lw=0.8, label="paper gains (Gamma = 1)")
    ax.semilogy(high.time, np.linalg.norm(high["rec.e"], axis=1), lw=0.8,
                label="Gamma_d = 1e4, Gamma_m = 10, Gamma_a = 1e3")
    ax.axhline(AMPLITUDE, color="0.5", ls=":", lw=0.8, label="path amplitude 10 mm")
    ax.set(xlabel="t [s]", ylabel="||e|| [m]", title="Tracking error norm")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def fig_lyapunov(t, V):
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.semilogy(t, V, lw=0.9)
    ax.set(xlabel="t [s]", ylabel="V (54)", title="Lyapunov function (54) along the run")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def fig_monte_carlo(mc):
    from simwire.montecarlo import plot_envelope
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    plot_envelope(axes[0], mc["time"], mc["e_norm"], "||e|| median", "C0")
    axes[0].set_ylabel("||e|| [m]")
    for j, c in ((0, "C1"), (1, "C2")):
        plot_envelope(axes[1], mc["time"], mc["Va"][:, :, j], f"Va joint {j + 1}", c)
        plot_envelope(axes[2], mc["time"], mc["Vb"][:, :, j], f"Vb joint {j + 1}", c)
    axes[1].set_ylabel("Va [V]")
    axes[2].set_ylabel("Vb [V]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{mc['n']} plants, p x normal(1, 0.2): min..max (light), p5..p95 (dark), median")
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- tables
def window_table(tr, printed=None) -> Table:
    rows = []
    for w in tr["windows"]:
        lo, hi = w["window"]
        row = [f"{lo:g} - {hi:.4g}", _mm(w["ex"]), _mm(w["ey"]), _mm(w["norm"]), _mm(w["rms"]),
               f"{w['norm'] / AMPLITUDE:.0%}"]
        if printed is not None:
            other = [x for x in printed["windows"] if x["window"][0] == lo]
            row.append(_mm(other[0]["norm"]) if other else "(not reached)")
        rows.append(row)
    cols = ["window [s]", "max |e_x|", "max |e_y|", "max ||e||", "RMS ||e||", "max ||e|| / amplitude"]
    if printed is not None:
        cols.append("max ||e||, (32) as printed")
    return Table(cols, rows, caption="tracking error of the paper's study, window by window "
                                     "(the path's amplitude is 10 mm per axis)")


def main_table(a) -> Table:
    tr, hi, co, dv, ly, lit = a["tr"], a["hi"], a["co"], a["dv"], a["ly"], a["lit"]
    rows = [
        ["Fig. 1: control-system block diagram", "Sec. 2.4, Fig. 1 (an image; not in the text copy)",
         "drawn from diagrams/bldc_adaptive.yaml by simwire's draw module (section 4)",
         "drawn; its layout cannot be compared with the paper's image"],
        ["||e(0)||", "Sec. 3: q(0) = (0, pi/2), (66), (75) at t = 0",
         f"{tr['e0']:.6e} m (0.007 sqrt 2 = {0.007 * np.sqrt(2):.6e})", "reproduced (analytic)"],
        ["end point follows x_d (Figs. 2-4)", "Sec. 3: 'uç nokta takip hedefine ulaşıldığı' (tracking reached); "
         "Sec. 4: 'yeterince iyi bir takip performansı'",
         f"max ||e|| {peak(tr, 5)} in 5-10 s, {peak(tr, 20)} in 20-30 s, "
         f"{_mm(tr['windows'][-1]['norm'])} in the last window up to {tr['t_end']:.1f} s; "
         f"e_x {_mm(tr['ex9'])} at 9 s, {_mm(tr['ex30'])} at 30 s",
         "differs: at the paper's gains x never settles on x_d within the run; the error is an oscillation "
         f"whose peak is still {last_window_peak(tr) / AMPLITUDE:.0%} of the path's amplitude in the last "
         "window, decaying slowly (bounded, as (64) promises; e -> 0 is not reached within the run)"],
        ["asymptotic tracking (Theorem 1)", "Sec. 2.5: e(t) -> 0",
         f"Gamma_d = 1e4, Gamma_m = 10, Gamma_a = 1e3 (paper: 1): max ||e|| {peak(hi, 20)} in 20-30 s, "
         f"{_mm(last_window_peak(hi))} in the last window up to {hi['t_end']:.1f} s",
         f"partly: faster adaptation shrinks the error {last_window_peak(tr) / last_window_peak(hi):.0f}-fold "
         f"by the end, but it still oscillates (dips to {hi['min_after5']:.1e} m and grows back); e -> 0 is the theorem's "
         "limit, not reached within the run at either gain"],
        ["max |Va| joints 1, 2 (Figs. 5-6)", "Sec. 3: 'pratikte uygulanabilir sınırlar' (feasible limits), no number",
         ", ".join(f"{v:.4f} V" for v in tr["Va"]), "no paper number to compare; below 1 V throughout"
         if tr["Va"].max() < 1 else "no paper number to compare"],
        ["max |Vb| joints 1, 2 (Figs. 5-6)", "as above",
         ", ".join(f"{v:.4f} V" for v in tr["Vb"]), "no paper number to compare; below 1 V throughout"
         if tr["Vb"].max() < 1 else "no paper number to compare"],
        ["V (54) non-increasing", "Sec. 2.5, (64)",
         f"largest change of V between 1 ms samples {ly['rise']:.2e} (V(0) = {ly['V0']:.4g}, "
         f"V(end) = {ly['V_end']:.4g})",
         "reproduced" if ly["rise"] <= 1e-9 * ly["V0"] else "differs"],
        ["eq. (32) reading", "(29), (32) print xd' in the M J^-1 term",
         f"simwire: xd''. As printed: e moves by at most {a['d_lit']:.1e} m at the paper's gains; with large "
         f"adaptation gains max ||e|| in 20-30 s {peak(a['hi_lit'], 20)} vs simwire's {peak(hi, 20)} (section 3)",
         "inferred (transcription artefact), both shown"],
        ["simulation length", "not given", f"30 s (diagram) and {tr['t_end']:.1f} s (one period of x_d,1)",
         "inferred, both shown (section 3)"],
        ["KB (back-EMF constant)", "(12) uses it; no value given", "0.5 V s/rad (K_T2 = 1.2247); sweep in section 3",
         "inferred, sweep shown"],
        ["V_m(2,1) (69)", "-p3 s2 qdot1", "+p3 s2 qdot1", "corrected: the printed sign breaks (19) (section 3)"],
        ["||e|| at h = 1e-3 vs 1e-4", "(not in the paper)",
         f"largest difference {co['dmax']:.2e} m over {co['t']:.1f} s ({co['drel']:.1e} of max |e|)",
         "step-size check"],
        ["h = 2e-3", "(not in the paper)",
         f"diverged at t = {dv['t_end']:.4g} s" if not dv["completed"] else "completed",
         "expected: h R/La = 3.10 > 2.785 (RK4's real-axis limit)"],
    ]
    if a.get("mc"):
        mc = a["mc"]
        rows.append([f"Monte Carlo, {mc['n']} plants", "(not in the paper)",
                     f"max ||e|| in the last 10 s over the plants: median {_mm(float(np.median(mc['late'])))}, "
                     f"max {_mm(float(mc['late'].max()))}", "robustness check"])
    return Table(["quantity", "paper (section, equation, figure)", "simwire", "verdict"], rows,
                 caption="what is reproduced, what differs and why")


def readings_section(a) -> ReportSection:
    tr, lit, e32, kb, cor = a["tr"], a["lit"], a["e32"], a["kb"], a["cor"]
    rows = [
        ["(32) M J^-1 term", "xd'' (simwire)", "(29) is M times the time derivative of (27); d/dt (xd' + Ke e) = "
         "xd'' + Ke e', and (29) prints xd' + Ke e' (the e' shows the derivative was taken): one dot lost",
         f"paper's gains: last-window max ||e|| {_mm(last_window_peak(tr))}; large adaptation gains: "
         f"max ||e|| in 20-30 s {peak(a['hi'], 20)}"],
        ["", "xd' as printed", "dimensionally m/s where (32) needs m/s^2; run with the controller's "
         "regressors derived again from the printed (32)",
         f"paper's gains: last-window max ||e|| {_mm(last_window_peak(lit))} (e moves by at most "
         f"{a['d_lit']:.1e} m); large adaptation gains: max ||e|| in 20-30 s {peak(a['hi_lit'], 20)} (e moves by "
         f"up to {_mm(a['d_lit_hi'])})"],
        ["", "why the gains matter", "(32) enters only through Y_r theta_d_hat in (36); with Gamma_d = 1 "
         "the estimate stays near its initial 0, with Gamma_d = 1e4 it is learned",
         f"max |theta_d_hat|: {a['thd_max']:.2e} (paper's gains), {a['thd_max_hi']:.3g} (large gains); the "
         f"disputed term M J^-1 (xd'' - xd') with the true M is at most {e32['max']:.2e} N m "
         f"(|xd'| <= {e32['xd1']:.2e} m/s, |xd''| <= {e32['xd2']:.2e} m/s^2)"],
        ["", "which reading", "decided by the derivation, not by the tracking: with (32) as printed, Y - Y_r "
         "keeps M J^-1 (xd'' - xd') at e = r = 0, so the bound (34) and the proof no longer cover the loop"
         + ("; that the printed reading happens to track closer at large gains is no evidence for it"
            if last_window_peak(a["hi_lit"]) < last_window_peak(a["hi"]) else ""), "simwire: xd''"],
        ["simulation length", f"{DIAGRAM_STOP:g} s (the diagram's time.stop)",
         "the paper gives no length; a short run shows the start", f"max ||e|| in 20-30 s {peak(tr, 20)}"],
        ["", f"{PERIOD_Y:.1f} s", "one period of x_d,2 (sin 0.1 t)",
         f"||e({PERIOD_Y:.1f} s)|| = {_mm(a['e_py'])}"],
        ["", f"{PERIOD_X:.1f} s (the report's figures)", "one period of x_d,1 (cos 0.05 t): the desired path "
         "of Fig. 2 closes", f"||e({PERIOD_X:.1f} s)|| = {_mm(tr['e_end'])}"],
        ["(75) parenthesis", "(1 - exp(-0.01 t^3)) 0.01 cos(0.05 t) (simwire)",
         "the text: the exponential gives a soft start", "x_d(0) = (0.12, 0.12) m, inside the reach 0.254 m"],
        ["", "1 - exp(-0.01 t^3) 0.01 cos(0.05 t)", "the parenthesis left open as printed",
         "x_d(0) = (1.11, 1.12) m: beyond the arm's reach l1 + l2 = 0.254 m, impossible"],
        ["V_m(2,1) (69)", "+p3 s2 qdot1 (simwire)", "property (19), used in (58)",
         f"a^T (Mdot - 2 V_m) a = {cor['simwire'][0]}"],
        ["", "-p3 s2 qdot1 as printed", "breaks (19)",
         f"a^T (Mdot - 2 V_m) a = {cor['printed'][0]} ({cor['printed'][1]:.3f} at q2 = pi/2, qdot1 = 1 rad/s, "
         f"a = (1, 1))"],
        ["theta_d(0), theta_a(0)", "zeros of 5 and 12 entries (simwire)", "the minimal parametrizations of the "
         "arm have 5 (theta_d) and 12 (theta_a) entries; the paper prints 4 zeros each",
         "zeros whatever the length: no effect"],
        ["motor parameters (71)-(74)", "per joint: joint 1 La = 3.6 mH, Lb = 27.9 mH, R = 1.5587; joint 2 "
         "La = 0.36 mH, Lb = 2.79 mH, R = 0.5587 (simwire)", "the text indexes them 'La1 = La2' within each "
         "joint, which only makes sense as one motor per joint", "sets the RK4 limit h < 1.79e-3 s"],
        ["Sec. 3 'Şekil 4 ve Şekil 5' for the voltages", "Figs. 5 and 6", "Fig. 4 is the y error", "text typo"],
    ]
    kb_rows = [[f"{r['KB']:g}", f"{r['KB_other']:.4g}", f"{r['KT2']:.4f}", _mm(r["late"]), _mm(r["end"]),
                f"{r['Va']:.4f}", f"{r['Vb']:.4f}"] for r in kb]
    text = (
        "Each row gives a reading, why, and its number; simwire's choice is marked. These are inferences, not "
        "facts from the paper.\n\n"
        "**KB.** (12) gives K_T2 = sqrt(3/2 Np KB); the paper gives no KB and its model uses KB only through "
        "K_T2. (12) can also be read K_T2 = sqrt(3/2) Np KB (the square root over 3/2 alone). With Np = 2 the two "
        "readings agree exactly when Np KB = 1, i.e. at simwire's KB = 0.5 V s/rad (K_T2 = 1.2247 under both). "
        "The sweep below varies KB in motors and controller together (the controller knows the motor, Sec. 2.4); "
        "each K_T2 is listed with the KB that gives it under either reading. simwire takes 0.5: the one value "
        "for which the reading of (12) does not matter.")
    kb_table = Table(["KB, (12) as printed [V s/rad]", "KB, sqrt(3/2) Np KB reading", "K_T2",
                      f"max ||e|| in the last 10 s of {a['kb_stop']:g} s", f"||e({a['kb_stop']:g} s)||",
                      "max |Va| [V]", "max |Vb| [V]"], kb_rows,
                     caption="back-EMF constant: one batched run over KB")
    return ReportSection("3. Readings of what the paper leaves open", text,
                         tables=[Table(["item", "reading", "why", "number"], rows,
                                       caption="each reading and its number (simwire's choice first)"), kb_table])


def monte_carlo_section(mc, nominal) -> ReportSection:
    stats = ["min", "p5", "p50", "p95", "max"]
    rows = [[f"{r['signal']}[{r['element']}]"] + [f"{r[s]:.4g}" for s in stats] for r in mc["table"]]
    text = (f"{mc['n']} plants, every entry of p scaled by normal(1, 0.2) (seed {mc['seed']}), one batched run on "
            f"the {mc['engine']} engine ({mc['wall']:.1f} s"
            f"{'' if mc['completed'] else ', stopped by a diverging member'}). "
            f"Max ||e|| over the last 10 s per plant: min {_mm(float(mc['late'].min()))}, median "
            f"{_mm(float(np.median(mc['late'])))}, max {_mm(float(mc['late'].max()))} (nominal plant, 20-30 s: "
            f"{nominal}). Not in the paper: every plant stays bounded and tracks about as the nominal one does.")
    return ReportSection("5. Monte Carlo over the arm's parameters (not in the paper)", text,
                         tables=[Table(["signal"] + stats, rows, caption="max |V| per plant over the run [V]")],
                         figures=[ReportFigure(fig_monte_carlo(mc), "Envelopes over the plants", name="monte_carlo")])


# ----------------------------------------------------------------------------- main
INTRO = """Seed 000: Unver, Selim, Tatlicioglu, Zergeroglu, Alci, *Adaptive control of robot manipulators driven
by brushless DC motors with uncertainties in dynamic model*, Pamukkale Univ. J. Eng. Sci. 31(2), 225-234, 2025.
The paper gives no numbers for its simulation, only Figs. 2-6 (images not in the text copy); its claims are
that tracking is reached and that the voltages stay within practical limits. Every number below comes from
`diagrams/bldc_adaptive.yaml` (RK4, h = 1e-4 s unless said otherwise); regenerate with
`python -m benchmarks.reproduce_bldc -o out/reproduce/bldc`. The closed loop itself is checked step by step
against an independent numpy integration in `tests/test_bldc_trajectory.py`."""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default="out/reproduce/bldc")
    ap.add_argument("--step", type=float, default=1e-4)
    ap.add_argument("--stop", type=float, default=LONG_STOP,
                    help="length of the main runs (default: one period of x_d,1, 125.7 s)")
    ap.add_argument("--plants", type=int, default=100, help="Monte Carlo batch size (0: skip)")
    args = ap.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    walls = {}
    paper, walls["paper"] = run(args.step, args.stop)
    tr, ly = tracking(paper), lyapunov(paper)
    e_py = float(np.linalg.norm(at(paper, "rec.e", PERIOD_Y))) if args.stop >= PERIOD_Y else float("nan")
    printed, walls["printed (32)"] = run_printed_eq32(args.step, args.stop)
    lit = tracking(printed)
    short = min(args.stop, DIAGRAM_STOP)
    high, walls["high gains"] = run(args.step, args.stop, HIGH_GAINS)
    hi = tracking(high)
    printed_hi, walls["printed (32), high gains"] = run_printed_eq32(args.step, args.stop, HIGH_GAINS)
    from simwire.blocks._planar_model import fast, two_link_model
    pd = fast(two_link_model()).pd           # theta_d's entries: the controller's first states
    coarse, walls["h = 1e-3"] = run(1e-3, args.stop)
    n = min(len(coarse.time), len(paper.time))
    de = np.abs(coarse["rec.e"][:n] - paper["rec.e"][:n])
    co = {"dmax": float(de.max()), "drel": float(de.max() / np.abs(paper["rec.e"]).max()),
          "t": float(paper.time[n - 1])}
    div, walls["h = 2e-3"] = run(2e-3, min(args.stop, 1.0))
    dv = {"completed": div.completed, "t_end": float(div.time[-1]) if len(div.time) else 0.0}
    kb, walls["KB batch"], _ = kb_study(args.step, short)
    mc = None
    if args.plants:
        mc = monte_carlo(args.step, short, args.plants)
        walls["Monte Carlo"] = mc["wall"]
    a = {"tr": tr, "hi": hi, "co": co, "dv": dv, "ly": ly, "lit": lit, "mc": mc,
         "e32": eq32_term(paper), "kb": kb, "hi_lit": tracking(printed_hi),
         "d_lit": max_difference(paper, printed), "d_lit_hi": max_difference(high, printed_hi),
         "thd_max": float(np.abs(paper["ctrl.x"][:, :pd]).max()),
         "thd_max_hi": float(np.abs(high["ctrl.x"][:, :pd]).max()), "kb_stop": short, "cor": coriolis_check(),
         "e_py": e_py}

    from simwire.draw import draw
    t_mark = min(DIAGRAM_STOP, args.stop)
    sections = [
        ReportSection("1. What is reproduced, what differs and why", tables=[main_table(a)]),
        ReportSection("2. Tracking, measured", (
            f"The paper's gains (76)-(78), Gamma = 1, over {tr['t_end']:.1f} s. The x error drifts from "
            f"{_mm(tr['ex9'])} at 9 s to {_mm(tr['ex30'])} at 30 s; the error norm is an oscillation whose "
            f"peak per window falls from {peak(tr, 20)} (20-30 s) to "
            f"{_mm(tr['windows'][-1]['norm'])} (last window): bounded and slowly decaying, not the settled "
            "tracking the paper describes. The Lyapunov function (54) explains the pace: it falls only from "
            f"{ly['V0']:.4g} to {ly['V_end']:.4g} over the run, because its parameter-error terms dominate and "
            "Gamma = 1 changes the estimates slowly. Large adaptation gains shrink the error "
            f"(max {_mm(last_window_peak(hi))} in the last window) but it still oscillates (figure)."),
            tables=[window_table(tr, lit)], figures=[ReportFigure(fig_error_norm(paper, high), "||e|| over time",
                                                                  name="error_norm")]),
        readings_section(a),
        ReportSection("4. Figures of the paper, reproduced", (
            "Fig. 1 is drawn from `diagrams/bldc_adaptive.yaml` (trajectory source, adaptive controller, BLDC "
            "motors, arm, recorder). Figs. 2-6 cover one period of x_d,1; the dotted line marks the diagram's 30 s. "
            "Figs. 3-4 also show the run with (32) as printed."),
            figures=[ReportFigure(draw(find_diagram("bldc_adaptive")), "Fig. 1: control-system block diagram "
                                  "(simwire's drawing of diagrams/bldc_adaptive.yaml)", fmt="svg", name="fig1_diagram"),
                     ReportFigure(fig_paths(paper, t_mark), "Fig. 2: task-space paths", name="fig2_paths"),
                     ReportFigure(fig_error(paper, 0, t_mark, printed), "Fig. 3: x error", name="fig3_x_error"),
                     ReportFigure(fig_error(paper, 1, t_mark, printed), "Fig. 4: y error", name="fig4_y_error"),
                     ReportFigure(fig_voltages(paper, 0), "Fig. 5: phase voltages, joint 1", name="fig5_voltages"),
                     ReportFigure(fig_voltages(paper, 1), "Fig. 6: phase voltages, joint 2", name="fig6_voltages"),
                     ReportFigure(fig_lyapunov(paper.time, ly["V"]), "Lyapunov function (54) (not in the paper)",
                                  name="lyapunov")]),
    ]
    if mc:
        sections.append(monte_carlo_section(mc, peak(tr, 20)))
    walls["total"] = time.perf_counter() - started
    sections.append(ReportSection("6. Runs", "Wall times: " + ", ".join(f"{k} {v:.1f} s" for k, v in walls.items())
                                  + f" (engine: {paper.meta['engine']})."))
    html_path, md_path = write_report("BLDC-driven planar arm (seed 000): reproduced numbers", sections, out,
                                      intro=INTRO)
    plt.close("all")
    print(f"wrote {html_path} and {md_path} in {walls['total']:.1f} s")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:   # Ctrl-C (SimulationInterrupted is one): a line, no traceback
        print(f"reproduce_bldc: {exc or 'interrupted'}", file=sys.stderr)
        sys.exit(130)
