"""Reproduce seed 000 Sec. 3 (BLDC-driven planar arm, adaptive task-space control).

    python -m benchmarks.reproduce_bldc -o out/reproduce/bldc [--step 1e-4] [--stop 30]

Runs ``diagrams/bldc_adaptive.yaml`` with the paper's gains, with large adaptation gains
(Gamma_d = 1e4, Gamma_m = 10, Gamma_a = 1e3), at h = 1e-3 for the step-size check and at
h = 2e-3 (expected to diverge), and writes ``summary.md`` (paper vs reproduced), figures
like the paper's Figs. 2-6 (task paths, x and y errors, phase voltages of both joints)
and the Lyapunov function (54).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from simwire.blocks.bldc import lyapunov_trace  # noqa: E402
from simwire.compiler import compile  # noqa: E402
from simwire.diagram import find_diagram, load_diagram  # noqa: E402
from simwire.errors import BlockRuntimeError  # noqa: E402

HIGH_GAINS = {"ctrl.Gamma_d": [1e4], "ctrl.Gamma_m": [10], "ctrl.Gamma_a": [1e3]}


def run(step, stop, extra=None, every_s=1e-3):
    """One run; returns (result, wall time) or (partial result, wall) when it diverges."""
    overrides = {"time.step": step, "time.stop": stop, **(extra or {})}
    model = compile(load_diagram(find_diagram("bldc_adaptive"), overrides=overrides))
    start = time.perf_counter()
    try:
        result = model.run(record_every=max(1, int(round(every_s / step))), states=True)
    except BlockRuntimeError as exc:
        result = exc.result
    return result, time.perf_counter() - start


def metrics(result, gammas=(1.0, 1.0, 1.0)) -> dict:
    """The numbers compared with the paper (compute only)."""
    e = result["rec.e"]
    out = {"completed": result.completed, "t_end": float(result.time[-1]),
           "e0": float(np.linalg.norm(e[0])), "e_end": float(np.linalg.norm(e[-1])),
           "Va_max": np.abs(result["rec.Va"]).max(0), "Vb_max": np.abs(result["rec.Vb"]).max(0)}
    if result.completed:
        V = lyapunov_trace(result["rec.q"], e, result["rec.r"], result["rec.eta"], result["rec.Ib"],
                           result["ctrl.x"], gammas=gammas)
        out["V"] = V
        out["V_max_increase"] = float(np.max(np.diff(V))) if len(V) > 1 else 0.0
    return out


def figures(result, out: Path, tag="paper gains"):
    t = result.time
    xd, x, e = result["rec.xd"], result["rec.x"], result["rec.e"]
    fig, ax = plt.subplots(figsize=(5, 4.5))
    ax.plot(xd[:, 0], xd[:, 1], "k--", label="x_d")
    ax.plot(x[:, 0], x[:, 1], "C0", label="x")
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"Fig. 2: task-space paths ({tag})")
    ax.legend()
    fig.savefig(out / "fig2_paths.png", dpi=120)
    for k, name in ((0, "fig3_x_error"), (1, "fig4_y_error")):
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.plot(t, e[:, k])
        ax.set(xlabel="t [s]", ylabel=f"e_{'xy'[k]} [m]", title=f"Fig. {3 + k}: {'xy'[k]} error ({tag})")
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=120)
    for j in (0, 1):
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.plot(t, result["rec.Va"][:, j], label="Va")
        ax.plot(t, result["rec.Vb"][:, j], label="Vb")
        ax.set(xlabel="t [s]", ylabel="V", title=f"Fig. {5 + j}: phase voltages, joint {j + 1} ({tag})")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / f"fig{5 + j}_voltages_joint{j + 1}.png", dpi=120)
    plt.close("all")


def lyapunov_figure(t, V, out: Path):
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.semilogy(t, V)
    ax.set(xlabel="t [s]", ylabel="V (54)", title="Lyapunov function along the run")
    fig.tight_layout()
    fig.savefig(out / "lyapunov.png", dpi=120)
    plt.close(fig)


def monte_carlo(step, stop, n, out: Path, seed=1):
    """``n`` plants with ``p`` scaled by normal(1, 0.2) per entry, one batched run;
    envelope figure and table rows (compute and plot kept apart in montecarlo.py)."""
    from simwire.montecarlo import envelope_table, format_table, monte_carlo_batch, plot_envelope
    d = load_diagram(find_diagram("bldc_adaptive"), overrides={"time.step": step, "time.stop": stop})
    batch = monte_carlo_batch([f"plant.p=normal(1, 0.2)x{n}"], d, seed=seed)
    model = compile(d, batch=batch)
    start = time.perf_counter()
    try:
        res = model.run(record_every=max(1, int(round(1e-2 / step))))
    except BlockRuntimeError as exc:
        res = exc.result
    wall = time.perf_counter() - start
    e_norm = np.linalg.norm(res["rec.e"], axis=2)
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    plot_envelope(axes[0], res.time, e_norm, "||e|| median", "C0")
    axes[0].set_ylabel("||e|| [m]")
    for j, c in ((0, "C1"), (1, "C2")):
        plot_envelope(axes[1], res.time, res["rec.Va"][:, :, j], f"Va joint {j + 1}", c)
        plot_envelope(axes[2], res.time, res["rec.Vb"][:, :, j], f"Vb joint {j + 1}", c)
    axes[1].set_ylabel("Va [V]")
    axes[2].set_ylabel("Vb [V]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{n} plants, p x normal(1, 0.2): min..max (light), p5..p95 (dark), median")
    fig.tight_layout()
    fig.savefig(out / "monte_carlo.png", dpi=120)
    plt.close(fig)
    table = format_table(envelope_table(res, ["rec.Va", "rec.Vb"]), "max |V| per member over the run")
    e_end = e_norm[-1]
    return {"completed": res.completed, "wall": wall, "engine": res.meta["engine"], "n": n,
            "e_end": (float(e_end.min()), float(np.median(e_end)), float(e_end.max())),
            "bounded": int(np.sum(e_end < 3e-3)), "table": table}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default="out/reproduce/bldc")
    ap.add_argument("--step", type=float, default=1e-4)
    ap.add_argument("--stop", type=float, default=30.0)
    ap.add_argument("--plants", type=int, default=200, help="Monte Carlo batch size (0: skip)")
    args = ap.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    paper, w1 = run(args.step, args.stop)
    mp = metrics(paper)
    figures(paper, out)
    lyapunov_figure(paper.time, mp["V"], out)
    high, w2 = run(args.step, args.stop, HIGH_GAINS)
    mh = metrics(high, gammas=(1e4, 10.0, 1e3))
    coarse, w3 = run(1e-3, args.stop)
    mc = metrics(coarse)
    div, w4 = run(2e-3, min(args.stop, 1.0))
    md = {"completed": div.completed, "t_end": float(div.time[-1]) if len(div.time) else 0.0}
    mcarlo = monte_carlo(args.step, args.stop, args.plants, out) if args.plants else None
    rows = [
        ("||e(0)|| [m]", "~9.9e-3 (q(0) = (0, pi/2), x_d(0) = (0.12, 0.12))", f"{mp['e0']:.4e}"),
        (f"||e({args.stop:g} s)|| [m], paper gains", "small (Figs. 3-4: converging)", f"{mp['e_end']:.4e}"),
        ("max |Va| joint 1, 2 [V]", "within practical limits (Figs. 5-6)", ", ".join(f"{v:.4f}" for v in mp["Va_max"])),
        ("max |Vb| joint 1, 2 [V]", "within practical limits (Figs. 5-6)", ", ".join(f"{v:.4f}" for v in mp["Vb_max"])),
        ("largest increase of V (54) per sample", "V non-increasing (64)", f"{mp['V_max_increase']:.3e}"),
        (f"||e({args.stop:g} s)||, Gamma_d=1e4, Gamma_m=10, Gamma_a=1e3", "(not in the paper)", f"{mh['e_end']:.4e}"),
        (f"||e({args.stop:g} s)||, h = 1e-3", "(not in the paper)", f"{mc['e_end']:.4e}"),
        ("h = 2e-3", "(not in the paper)", "diverged at t = %.4g s" % md["t_end"] if not md["completed"] else "completed"),
    ]
    lines = ["# Seed 000: adaptive task-space control of a BLDC-driven planar arm", "",
             f"RK4, h = {args.step:g} s, {args.stop:g} s; KB = 0.5 V s/rad (not given in the paper); "
             "(75) with its parenthesis restored; V_m(2,1) = +p3 s2 qdot1; xdd_d in the M J^-1 term of (32).",
             "", "| quantity | paper | reproduced |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    lines += ["", "The paper gives no numbers, only Figs. 2-6; the figures here are the comparison. "
              "h = 2e-3 diverges because the joint-2 phase-a current pole R/La = 0.5587/0.36e-3 = 1552 1/s "
              "puts h*lambda = 3.1 outside RK4's real-axis stability limit 2.785 (h < 1.79e-3).",
              "", f"wall times: paper gains {w1:.1f} s, high gains {w2:.1f} s, h = 1e-3 {w3:.1f} s, "
              f"h = 2e-3 {w4:.1f} s (engine: {paper.meta['engine']})"]
    if mcarlo:
        lo, med, hi = mcarlo["e_end"]
        lines += ["", f"## Monte Carlo: {mcarlo['n']} plants, p scaled by normal(1, 0.2) per entry", "",
                  f"One batched run ({mcarlo['engine']} engine, {mcarlo['wall']:.1f} s"
                  f"{'' if mcarlo['completed'] else ', stopped by a diverging member'}). "
                  f"||e({args.stop:g} s)|| over the plants: min {lo:.3e}, median {med:.3e}, max {hi:.3e} m; "
                  f"{mcarlo['bounded']} of {mcarlo['n']} below the nominal bound 3e-3 m. "
                  "Envelopes: monte_carlo.png.", "", mcarlo["table"]]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:   # Ctrl-C (SimulationInterrupted is one): a line, no traceback
        print(f"reproduce_bldc: {exc or 'interrupted'}", file=sys.stderr)
        sys.exit(130)
