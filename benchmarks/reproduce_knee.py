"""Reproduce the knee-prosthesis paper (seed 002) with the three knee diagrams.

Runs ``diagrams/knee_torques.yaml`` (forward solution, Fig. 2), ``knee_inverse.yaml``
(inverse solution, Fig. 3) and ``knee_pd.yaml`` (PD tracking, Fig. 7; with the delayed
linear torque interpolation and with a zero-order hold) over Winter's whole recording,
and writes into the output folder:

- ``summary.md``: every reproduced number beside the paper's, with the difference explained;
- ``fig2_torques.png``, ``fig3_angles.png``, ``fig7_tracking.png``;
- each run's ``results.csv``/``results.npz``/``meta.json`` in a sub-folder.

    SIMWIRE_DATA_PATH=../shared/data/winter python -m benchmarks.reproduce_knee -o out/reproduce/knee

The PD design rows (Ko, Kt, H(z), eq. 33) come from ``simwire.analysis``; ``report/`` holds
the knee_pd diagram's report with the reproduction table, the design table, its root locus
and its step response.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import control as ct
import numpy as np

import simwire
from simwire.datafile import resolve_data_file
from simwire.errors import DiagramError

ROOT = Path(__file__).resolve().parents[1]
DIAGRAMS = ROOT / "diagrams"
DATA_FILE = "winter_knee_prosthesis_inputs.csv"
T = 1 / 69.9
PAPER_MAE = 0.0192          # printed "0.0192 deg"


# ----------------------------------------------------------------------------- data, runs
def load_winter() -> dict:
    """Winter's knee-prosthesis columns as arrays (found along ``SIMWIRE_DATA_PATH``)."""
    path = resolve_data_file(DATA_FILE, None)
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    data = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "event"}
    data["event"] = [r["event"] for r in rows]
    return data


def swing_mask(data) -> np.ndarray:
    """Frames from each toe-off (TOR) up to, not including, the next heel contact (HCR)."""
    mask, state = np.zeros(len(data["event"]), bool), False
    for i, event in enumerate(data["event"]):
        state = {"TOR": True, "HCR": False}.get(event, state)
        mask[i] = state
    return mask


def run_all(out: Path) -> dict:
    """Run the diagrams full length; results by label."""
    runs = {"torques": ("knee_torques", {}), "inverse": ("knee_inverse", {}),
            "pd": ("knee_pd", {}), "pd_zoh": ("knee_pd", {"F": 0})}
    return {label: simwire.simulate(DIAGRAMS / f"{name}.yaml", set=sets or None, out_dir=out / label)
            for label, (name, sets) in runs.items()}


def frames(result, name) -> np.ndarray:
    """A recorded signal at Winter's 106 frames."""
    every = int(round(T / float(result.meta["step"])))
    return result[name][::every]


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# ----------------------------------------------------------------------------- numbers
def parameter_numbers() -> dict:
    """The block's parameter combinations against the printed coefficients."""
    from simwire.testing import make_block
    p = make_block("plant.leg_2link").p
    return {"b": p.m2 * p.l1 * p.a2, "M2": p.m2 * p.a2, "D22": p.I2 + p.m2 * p.a2**2,
            "D11": p.I1 + p.m1 * p.a1**2 + p.m2 * p.l1**2, "M1": p.m1 * p.a1 + p.m2 * p.l1,
            "M1_014": p.m1 * 0.14 + p.m2 * p.l1, "l1": p.l1, "a1": p.a1, "a2": p.a2}


def forward_numbers(res, data) -> dict:
    swing = swing_mask(data)
    out = {}
    for key, rec, col in [("knee", "rec.knee_torque", "leg_knee_moment_Nm"),
                          ("hip", "rec.hip_torque", "thigh_hip_moment_Nm")]:
        diff = frames(res, rec) - data[col]
        out[key] = {"swing": rms(diff[swing]), "stance": rms(diff[~swing]),
                    "winter_swing": rms(data[col][swing]), "max_swing": float(np.max(np.abs(diff[swing])))}
    return out


def inverse_numbers(res, data) -> dict:
    err = {seg: np.degrees(frames(res, f"rec.{seg}")) - data[f"{seg}_theta_deg"] for seg in ("thigh", "leg")}
    err["knee"] = err["thigh"] - err["leg"]
    out = {k: {"max": float(np.max(np.abs(v))), "mean": float(np.mean(np.abs(v)))} for k, v in err.items()}
    out["drift"] = alpha_drift(data)
    return out


def alpha_drift(data) -> dict:
    """Max |theta - double integral of Winter's alpha| (deg): the data's own inconsistency."""
    out = {}
    for seg in ("thigh", "leg"):
        al, th = data[f"{seg}_alpha_radps2"], np.radians(data[f"{seg}_theta_deg"])
        w, x = data[f"{seg}_omega_radps"][0], [th[0]]
        for k in range(len(al) - 1):        # exact for alpha linear between frames
            x.append(x[-1] + T * w + T * T / 6 * (2 * al[k] + al[k + 1]))
            w += T * (al[k] + al[k + 1]) / 2
        out[seg] = float(np.max(np.abs(np.degrees(np.array(x) - th))))
    return out


def pd_numbers(res) -> dict:
    err = frames(res, "rec.knee") - frames(res, "rec.knee_ref")
    torque = res["rec.torque"]
    return {"mae": float(np.mean(np.abs(err))), "max": float(np.max(np.abs(err))),
            "torque": (float(torque.min()), float(torque.max()))}


def loop_numbers() -> dict:
    """Closed loops of eq. (28)'s PD (314, 8) with H(s) = 3.492/s^2 under each hold (python-control)."""
    H = ct.tf([3.492], [1, 0, 0])
    D = ct.tf([314 * T + 8, -8], [T, 0], T)
    z = ct.tf([1, 0], [1], T)
    holds = {"foh": ct.sample_system(H, T, "foh"), "zoh": ct.sample_system(H, T, "zoh")}
    holds["foh_delayed"] = holds["foh"] / z
    out = {}
    for name, Hz in holds.items():
        G = ct.feedback(D * Hz, 1)
        out[name] = {"overshoot": float(ct.step_info(G)["Overshoot"]),
                     "radius": float(np.max(np.abs(G.poles())))}
    return out


def paper_design():
    """The paper's PD design: 20 % overshoot, 0.041 s rise time, FOH at T = 1/69.9 s."""
    from simwire.analysis.design import design
    return design("3.492/s^2", "pd", overshoot=20, rise_time=0.041, dt="1/69.9", hold="foh")


def design_numbers():
    """The numbers of :func:`paper_design` that the summary compares with the paper."""
    d = paper_design()
    num = np.asarray(d.plant.num[0][0], float)
    return {"Ko": d.gains["Ko"], "Kt": d.gains["Kt"], "hz_gain": num[0],
            "hz_zeros": np.sort(np.roots(num).real), "poles": d.poles, "zeros": d.zeros,
            "gain": d.gain, "overshoot": d.step.overshoot if d.step else float("nan")}


# ----------------------------------------------------------------------------- summary
def parameter_rows(pn) -> list[tuple]:
    """Printed coefficients of eqs. (16), (17), (25) against the block's parameters."""
    return [
        ("m2 l1 a2, eq. (25)", "0.2797", f"{pn['b']:.4f}",
         "a2 = 0.2575, l1 = 0.314 m (the text rounds a2 to 0.26)"),
        ("m2 a2, eq. (25)", "0.8908", f"{pn['M2']:.4f}", "same"),
        ("I2 + m2 a2^2, eq. (25)", "0.2864", f"{pn['D22']:.4f}",
         "H(s) = 1/0.2864 s^-2 = 3.492/s^2, eq. (27)"),
        ("l1 = b/(m2 a2), eqs. (16)-(17)", "0.3241/1.032 = 0.3141", f"{pn['l1']:.4f}",
         "the thigh length: Winter's hip-knee marker distance is 0.3136 m"),
        ("m1 a1 + m2 l1, eq. (17)", "1.8569", f"{pn['M1']:.4f}",
         f"a1 = {pn['a1']:.4f} m = 0.433 l1; the text's a1 = 0.14 gives {pn['M1_014']:.4f}"),
        ("D11 = I1 + m1 a1^2 + m2 l1^2, eqs. (16)-(17)", "0.6088", f"{pn['D11']:.4f}",
         "(16)-(17) add I about the hip (m1 (0.540 l1)^2 = 0.163) to the parallel-axis "
         "term: counted twice"),
        ("D22 = I2 + m2 a2^2, eqs. (16)-(17)", "0.7609", f"{pn['D22']:.4f}",
         "likewise, with m2 a2 = 1.032 (a2 = 0.298 m): another parameter set than eq. (25); "
         "the block follows eq. (25)"),
    ]


def solution_rows(fw, inv) -> list[tuple]:
    """Forward solution (Fig. 2) and inverse solution (Fig. 3)."""
    k, h = fw["knee"], fw["hip"]
    err = " / ".join(f"{inv[s]['max']:.2f}" for s in ("thigh", "leg", "knee"))
    mean = " / ".join(f"{inv[s]['mean']:.2f}" for s in ("thigh", "leg", "knee"))
    drift = f"{inv['drift']['thigh']:.1f} / {inv['drift']['leg']:.1f}"
    return [
        ("forward solution, knee, swing: RMS(model - Winter)", "agree (Fig. 2b)", f"{k['swing']:.2f} N m",
         f"Winter's swing moments are {k['winter_swing']:.1f} N m RMS; max difference "
         f"{k['max_swing']:.1f} N m (rigid foot, rounded data)"),
        ("forward solution, hip, swing: RMS(model - Winter)", "agree (Fig. 2a)", f"{h['swing']:.2f} N m",
         f"Winter {h['winter_swing']:.1f} N m RMS; max difference {h['max_swing']:.1f} N m"),
        ("forward solution, stance: RMS knee / hip", "differ (no ground reaction)",
         f"{k['stance']:.1f} / {h['stance']:.1f} N m", "as the paper says: the model has no ground reaction"),
        ("inverse solution, max angle error thigh / leg / knee", "match (Fig. 3)", f"{err} deg",
         f"mean {mean} deg; Winter's own alpha integrated twice drifts {drift} deg from his "
         f"theta (rounded, separately filtered columns)"),
    ]


def pd_rows(pd, pdz, loops) -> list[tuple]:
    """Knee tracking (Fig. 7) and the closed loops under each hold."""
    deg = np.degrees
    return [
        ("PD tracking: mean absolute knee error", "0.0192 (printed as deg)",
         f"{pd['mae']:.5f} rad = {deg(pd['mae']):.3f} deg",
         f"{100 * (pd['mae'] / PAPER_MAE - 1):+.1f} % if the paper's number is in rad (its 'deg' "
         f"must be a unit slip: 0.0192 deg is {deg(pd['mae']) / PAPER_MAE:.0f} times less than "
         f"this loop achieves); torque interpolated linearly from u[k-1] to u[k] over each frame"),
        ("PD tracking, zero-order hold (F = 0)", "-", f"{pdz['mae']:.5f} rad = {deg(pdz['mae']):.3f} deg",
         f"u[k] held over [t_k, t_k+1]: less delay, {100 * (pdz['mae'] / PAPER_MAE - 1):+.1f} % "
         f"from 0.0192"),
        ("PD tracking, max error / torque range", "-",
         f"{deg(pd['max']):.2f} deg / {pd['torque'][0]:.1f} .. {pd['torque'][1]:.1f} N m", "F = 1 run"),
        ("closed-loop step overshoot, FOH H(z) (design model)", "41.8 %",
         f"{loops['foh']['overshoot']:.1f} %", "with the rounded gains 314, 8 (41.8 % with 314.6, 8.27)"),
        ("same, ZOH / one-frame-late linear interpolation", "-",
         f"{loops['zoh']['overshoot']:.0f} % / {loops['foh_delayed']['overshoot']:.0f} %",
         f"the loops that can be simulated causally; pole radius {loops['zoh']['radius']:.3f} / "
         f"{loops['foh_delayed']['radius']:.3f}: the FOH model's torque needs u[k+1]"),
    ]


def design_rows(des) -> list[tuple]:
    """The root-locus PD design (eqs. 27-33)."""
    poles = ", ".join(_complex(p) for p in des["poles"] if p.imag >= 0)
    zeros = ", ".join(f"{z.real:.4f}" for z in des["zeros"])
    return [
        ("PD design Ko / Kt (20 % overshoot, 0.041 s rise)", "314 / 8",
         f"{des['Ko']:.1f} / {des['Kt']:.2f}", "the paper rounds"),
        ("H(z) = K (z - z1)(z - z2)/(z - 1)^2, FOH, T = 1/69.9 s", "1.191e-4, -3.73, -0.27",
         f"{des['hz_gain']:.4g}, {des['hz_zeros'][0]:.3f}, {des['hz_zeros'][1]:.3f}",
         f"the text's T = 1/69 s gives {3.492 / 6 / 69**2:.4g}: the paper computed with 1/69.9"),
        ("closed-loop poles (eq. 33)", "0.102, 0.6918 +- 0.3624j", poles, "-"),
        ("closed-loop zeros / gain (eq. 33)", "-3.732, 0.6475, -0.2679 / 0.0961",
         f"{zeros} / {des['gain']:.4f}", "-"),
        ("step overshoot of the designed loop", "41.8 %", f"{des['overshoot']:.1f} %", "-"),
    ]


def _complex(z) -> str:
    return f"{z.real:.4f}" if abs(z.imag) < 1e-9 else f"{z.real:.4f} +- {abs(z.imag):.4f}j"


def markdown(rows) -> str:
    lines = ["# Knee prosthesis (seed 002): reproduced numbers", "",
             "Winter's Appendix A trial (106 frames at 69.9 frames/s), the Kim & Oh two-link leg "
             "(m1 = 5.67, m2 = 3.46 kg, I1 = 0.0583, I2 = 0.057 kg m^2, a1 = 0.1359, a2 = 0.2575, "
             "l1 = 0.314 m, g = 9.8 m/s^2; see `simwire blocks plant.leg_2link`).  Swing: frames from "
             "TOR to the next HCR (t < 0.386 s and 0.987 <= t < 1.373 s).", "",
             "| quantity | paper | reproduced | difference explained |", "| --- | --- | --- | --- |"]
    lines += [f"| {q} | {p} | {r} | {d} |" for q, p, r, d in rows]
    lines += ["", "Figures: `fig2_torques.png` (Fig. 2), `fig3_angles.png` (Fig. 3), "
              "`fig7_tracking.png` (Fig. 7).", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- figures
def _stance(ax, data):
    t, swing = np.arange(len(data["event"])) * T, swing_mask(data)
    ax.fill_between(t, 0, 1, where=~swing, transform=ax.get_xaxis_transform(), color="0.9",
                    label="stance")


def plot_torques(res, data, file):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    t = np.arange(106) * T
    for ax, rec, col, title in [(axes[0], "rec.hip_torque", "thigh_hip_moment_Nm", "a) hip (on the thigh)"),
                                (axes[1], "rec.knee_torque", "leg_knee_moment_Nm", "b) knee (on the leg)")]:
        _stance(ax, data)
        ax.plot(t, data[col], "-", color="k", label="Winter (A.5)")
        ax.plot(t, frames(res, rec), "*", ms=4, color="C3", label="Kim & Oh model")
        ax.set_ylabel("torque [N m]")
        ax.set_title(title, loc="left", fontsize="medium")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    axes[1].set_xlabel("time [s]")
    fig.suptitle("Forward solution: joint torques from Winter's kinematics (paper Fig. 2)")
    fig.tight_layout()
    fig.savefig(file, dpi=110)
    plt.close(fig)


def plot_angles(res, data, file):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7.5))
    t = np.arange(106) * T
    knee_w = data["thigh_theta_deg"] - data["leg_theta_deg"]
    for ax, rec, ref, label in [(axes[0], "rec.thigh", data["thigh_theta_deg"], "thigh (A.3) [deg]"),
                                (axes[1], "rec.leg", data["leg_theta_deg"], "leg (A.3) [deg]"),
                                (axes[2], "rec.knee", knee_w, "knee flexion [deg]")]:
        ax.plot(t, ref, "*", ms=4, color="k", label="Winter")
        ax.plot(res.time, np.degrees(res[rec]), "-", color="C0", label="inverse solution")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[2].plot(t, data["knee_theta_deg"], ":", color="0.5", label="Winter A.4 (fibula line)")
    axes[2].legend(loc="upper right", fontsize="small")
    axes[2].set_xlabel("time [s]")
    fig.suptitle("Inverse solution: angles from the forward-solution torques (paper Fig. 3)")
    fig.tight_layout()
    fig.savefig(file, dpi=110)
    plt.close(fig)


def plot_tracking(res, res_zoh, file):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 6), gridspec_kw={"height_ratios": [2, 1]})
    t = np.arange(106) * T
    ref = np.degrees(frames(res, "rec.knee_ref"))
    axes[0].plot(t, ref, "-", color="k", label="target (Winter A.4)")
    axes[0].plot(t, np.degrees(frames(res, "rec.knee")), "*", ms=4, color="C3", label="PD knee")
    axes[0].set_ylabel("knee flexion [deg]")
    for r, label in [(res, "linear interpolation, one frame late (F = 1)"),
                     (res_zoh, "zero-order hold (F = 0)")]:
        axes[1].plot(t, np.degrees(frames(r, "rec.knee")) - ref, label=label)
    axes[1].set_ylabel("error [deg]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    fig.suptitle("PD knee (Ko = 314, Kt = 8) following Winter's knee angle (paper Fig. 7)")
    fig.tight_layout()
    fig.savefig(file, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="out/reproduce/knee", help="output folder")
    args = parser.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        data = load_winter()
    except DiagramError as exc:
        print(f"reproduce_knee: {exc}", file=sys.stderr)
        return 2
    res = run_all(out)
    rows = (parameter_rows(parameter_numbers())
            + solution_rows(forward_numbers(res["torques"], data), inverse_numbers(res["inverse"], data))
            + pd_rows(pd_numbers(res["pd"]), pd_numbers(res["pd_zoh"]), loop_numbers())
            + design_rows(design_numbers()))
    (out / "summary.md").write_text(markdown(rows))
    plot_torques(res["torques"], data, out / "fig2_torques.png")
    plot_angles(res["inverse"], data, out / "fig3_angles.png")
    plot_tracking(res["pd"], res["pd_zoh"], out / "fig7_tracking.png")
    write_full_report(out, rows)
    print(f"wrote {out / 'summary.md'}, 3 figures and report/report.html (+ .md)")
    return 0


def write_full_report(out: Path, rows) -> None:
    """``out/report``: the knee_pd diagram's report with the reproduction table and the design."""
    from simwire.analysis.present import design_section
    from simwire.report import ReportSection, Table, build_report
    table = Table(["quantity", "paper", "reproduced", "difference explained"], [list(r) for r in rows],
                  caption="every reproduced number beside the paper's")
    sections = [ReportSection("Reproduction of the paper", tables=[table],
                              text="Figures 2, 3 and 7 are `../fig2_torques.png`, `../fig3_angles.png` "
                                   "and `../fig7_tracking.png`."),
                design_section(paper_design(), title="PD design by the discrete root locus (eqs. 27-33)")]
    build_report(DIAGRAMS / "knee_pd.yaml", out / "report", analyses=sections)


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:   # Ctrl-C (SimulationInterrupted is one): a line, no traceback
        print(f"reproduce_knee: {exc or 'interrupted'}", file=sys.stderr)
        sys.exit(130)
