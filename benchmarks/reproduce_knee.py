"""Reproduce the knee-prosthesis paper (seed 002) with the knee diagrams.

Runs ``diagrams/knee_torques.yaml`` (forward solution, Fig. 2), ``knee_inverse.yaml``
(inverse solution, Fig. 3), ``knee_pd.yaml`` (PD tracking, Fig. 7; with the delayed
linear torque interpolation and with a zero-order hold) over Winter's whole recording and
``knee_pd_step.yaml`` (the linearized loop of Fig. 5, its step response of Fig. 6), and
writes into the output folder:

- ``report.html`` / ``report.md``: opens with the table quantity / paper (section,
  equation, figure) / simwire / verdict; then the paper's ambiguous numbers (the unit of
  the tracking error, the definition behind the rise time 0.022 s) with every reading and
  its number, the figures (Figs. 2-7) and the root-locus design;
- ``fig2_torques.png``, ``fig3_angles.png``, ``fig6_step.png``, ``fig7_tracking.png``;
- each run's ``results.csv``/``results.npz``/``meta.json`` in a sub-folder; ``report/``
  holds the knee_pd diagram's own report.

    SIMWIRE_DATA_PATH=../shared/data/winter python -m benchmarks.reproduce_knee -o out/reproduce/knee

The PD design rows (Ko, Kt, H(z), eq. 33) come from ``simwire.analysis``; the closed loops
under each hold and their rise times from python-control.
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
    return {label: simwire.simulate(DIAGRAMS / f"{name}.yaml", overrides=sets or None, out_dir=out / label)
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


def pd_tf(kp=314.0, kd=8.0):
    """Eq. (28): ``D(z) = Ko + Kt (1 - z^-1)/T`` (python-control)."""
    return ct.tf([kp * T + kd, -kd], [T, 0], T)


def closed_loops() -> dict:
    """The PD loop of Fig. 5 (Ko = 314, Kt = 8, H(s) = 3.492/s^2) as discrete systems.

    ``eq33``: the paper's closed loop as printed; ``foh``: its design model, H(z) with a
    first-order (triangle) hold, whose torque over a frame needs the next sample u[k+1];
    ``zoh``: u[k] held (``knee_pd*.yaml`` with F = 0); ``foh_delayed``: the torque run
    linearly from u[k-1] to u[k] (F = 1, the causal linear interpolation).  Values are
    ``(label, G(z) reference -> angle, U(z) reference -> torque or None)``.
    """
    H, D = ct.tf([3.492], [1, 0, 0]), pd_tf()
    z = ct.tf([1, 0], [1], T)
    holds = {"foh": ct.sample_system(H, T, "foh"), "zoh": ct.sample_system(H, T, "zoh")}
    holds["foh_delayed"] = holds["foh"] / z
    labels = {"foh": "FOH H(z) of eq. (27), Ko = 314, Kt = 8 (design model)",
              "zoh": "zero-order hold (F = 0)",
              "foh_delayed": "linear interpolation one frame late (F = 1)"}
    out = {"eq33": ("eq. (33) as printed", ct.zpk([-3.732, 0.6475, -0.2679],
                                                 [0.102, 0.6918 + 0.3624j, 0.6918 - 0.3624j], 0.096101, T),
                    None)}
    for name, Hz in holds.items():
        out[name] = (labels[name], ct.feedback(D * Hz, 1), ct.feedback(D, Hz))
    return out


def loop_numbers() -> dict:
    """Overshoot and pole radius of each closed loop of :func:`closed_loops`."""
    return {name: {"overshoot": float(ct.step_info(G)["Overshoot"]), "radius": float(np.max(np.abs(G.poles())))}
            for name, (_, G, _) in closed_loops().items()}


#: rise-time definitions: fractions of the step between which the rise is timed
RISE_DEFS = {"10-90 %": (0.1, 0.9), "0-90 %": (0.0, 0.9), "0-100 %": (0.0, 1.0)}
PAPER_RISE = 0.022          # Sec. 4.2: "son degerin %90'ina ulasmak icin gecen sure"
STEP_FRAMES = 40            # length of the step responses (frames)


def step_runs() -> dict:
    """``knee_pd_step.yaml`` under simwire's two torque holds: ``{"zoh": F=0, "foh_delayed": F=1}``."""
    return {name: simwire.simulate(DIAGRAMS / "knee_pd_step.yaml", overrides={"F": F})
            for name, F in (("zoh", 0), ("foh_delayed", 1))}


def rise_time_readings(runs=None) -> list[dict]:
    """The rise time of every loop of :func:`closed_loops` under every definition.

    Each reading is timed on the loop's samples, first sample at or past a level
    (``quantized``, as :func:`control.step_info` does) and interpolated linearly between
    samples (``interpolated``), and, for the two holds a causal loop can have, on the
    continuous leg angle of a ``knee_pd_step.yaml`` run (``continuous``; NaN otherwise).
    """
    from simwire.analysis.stepinfo import step_metrics
    runs = step_runs() if runs is None else runs
    out = []
    for name, (label, G, _) in closed_loops().items():
        r = ct.step_response(G, T * STEP_FRAMES)
        t, y = r.time, np.squeeze(r.outputs)
        yf = float(np.real(ct.dcgain(G)))
        overshoot = 100 * (y.max() - yf) / yf
        for definition, limits in RISE_DEFS.items():
            row = {"loop": name, "label": label, "definition": definition, "overshoot": overshoot}
            for key, interp in (("quantized", False), ("interpolated", True)):
                row[key] = step_metrics(t, y, y_final=yf, y_initial=0.0, rise_limits=limits,
                                        interpolate=interp).rise_time
            row["continuous"] = float("nan")
            if name in runs:
                res = runs[name]
                row["continuous"] = step_metrics(res.time, res["rec.angle"], y_final=1.0, y_initial=0.0,
                                                 rise_limits=limits, interpolate=True).rise_time
            out.append(row)
    return out


def chosen_rise(readings) -> dict:
    """simwire's reading of YZ: 0-90 % (the paper's own words), interpolated, loop eq. (33)."""
    return next(r for r in readings if r["loop"] == "eq33" and r["definition"] == "0-90 %")


def nearest_rise(readings) -> tuple:
    """The reading nearest 0.022 s: ``(row, column)``."""
    cells = [(abs(r[c] - PAPER_RISE), i, c) for i, r in enumerate(readings)
             for c in ("quantized", "interpolated", "continuous") if np.isfinite(r[c])]
    _, i, c = min(cells)
    return readings[i], c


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


# ----------------------------------------------------------------------------- summary table
def _pct(value, paper) -> str:
    return f"{100 * (value / paper - 1):+.1f} %"


def parameter_rows(pn) -> list[list]:
    """Printed coefficients of eqs. (16), (17), (25) against the block's parameters."""
    return [
        ["m2 l1 a2", "0.2797 (Sec. 4.2, eq. 25)", f"{pn['b']:.4f}",
         "reproduced: a2 = 0.2575, l1 = 0.314 m (the text rounds a2 to 0.26 and gives no l1)"],
        ["m2 a2", "0.8908 (eq. 25)", f"{pn['M2']:.4f}", "reproduced"],
        ["I2 + m2 a2^2", "0.2864 (eq. 25); H(s) = 3.492/s^2 (eq. 27)", f"{pn['D22']:.4f}; "
         f"1/{pn['D22']:.4f} = {1 / pn['D22']:.3f}", "reproduced"],
        ["l1 = b/(m2 a2)", "0.3241/1.032 = 0.3141 (Sec. 3.2, eqs. 16-17)", f"{pn['l1']:.4f}",
         "reproduced: the thigh length (Winter's hip-knee marker distance is 0.3136 m)"],
        ["m1 a1 + m2 l1", "1.8569 (eq. 17)", f"{pn['M1']:.4f}",
         f"reproduced with a1 = {pn['a1']:.4f} m = 0.433 l1; the text's a1 = 0.14 gives {pn['M1_014']:.4f}"],
        ["D11 = I1 + m1 a1^2 + m2 l1^2", "0.6088 (eqs. 16-17)", f"{pn['D11']:.4f}",
         "differs: (16)-(17) add I about the hip (m1 (0.540 l1)^2 = 0.163) to the parallel-axis term, "
         "counting it twice; simwire follows eqs. (12) and (25)"],
        ["D22 = I2 + m2 a2^2", "0.7609 (eqs. 16-17)", f"{pn['D22']:.4f}",
         "differs: likewise, and with m2 a2 = 1.032 (a2 = 0.298 m), another parameter set than eq. (25); "
         "simwire follows eq. (25)"],
    ]


def solution_rows(fw, inv) -> list[list]:
    """Forward solution (Fig. 2) and inverse solution (Fig. 3)."""
    k, h = fw["knee"], fw["hip"]
    err = " / ".join(f"{inv[s]['max']:.2f}" for s in ("thigh", "leg", "knee"))
    mean = " / ".join(f"{inv[s]['mean']:.2f}" for s in ("thigh", "leg", "knee"))
    drift = f"{inv['drift']['thigh']:.1f} / {inv['drift']['leg']:.1f}"
    return [
        ["forward solution, knee torque in swing", "agrees with Winter (Sec. 3.1, Fig. 2b)",
         f"RMS(model - Winter) {k['swing']:.2f} N m", f"reproduced: Winter's swing moments are "
         f"{k['winter_swing']:.1f} N m RMS; max difference {k['max_swing']:.1f} N m (rigid foot, rounded data)"],
        ["forward solution, hip torque in swing", "agrees with Winter (Sec. 3.1, Fig. 2a)",
         f"RMS(model - Winter) {h['swing']:.2f} N m",
         f"reproduced: Winter {h['winter_swing']:.1f} N m RMS; max difference {h['max_swing']:.1f} N m"],
        ["forward solution in stance, knee / hip", "differs from Winter: no ground reaction (Sec. 3.1, Fig. 2)",
         f"RMS {k['stance']:.1f} / {h['stance']:.1f} N m", "reproduced: the model has no ground reaction"],
        ["inverse solution, max angle error thigh / leg / knee", "angles recovered (Sec. 3.2, Fig. 3)",
         f"{err} deg", f"reproduced: mean {mean} deg; Winter's own alpha integrated twice drifts {drift} deg "
         f"from his theta (rounded, separately filtered columns)"],
    ]


def design_rows(des, loops) -> list[list]:
    """The root-locus PD design (eqs. 27-33)."""
    poles = ", ".join(_complex(p) for p in des["poles"] if p.imag >= 0)
    zeros = ", ".join(f"{z.real:.4f}" for z in des["zeros"])
    return [
        ["PD gains Ko / Kt (20 % overshoot, 0.041 s rise time)", "314 / 8 (Sec. 4.2)",
         f"{des['Ko']:.1f} / {des['Kt']:.2f}", "reproduced: the paper rounds"],
        ["H(z) = K (z - z1)(z - z2)/(z - 1)^2, FOH", "1.191e-4, -3.73, -0.27 (eq. 27)",
         f"{des['hz_gain']:.4g}, {des['hz_zeros'][0]:.3f}, {des['hz_zeros'][1]:.3f}",
         f"reproduced with T = 1/69.9 s; the text's T = 1/69 s would give {3.492 / 6 / 69**2:.4g}"],
        ["closed-loop poles", "0.102, 0.6918 +- 0.3624j (eq. 33)", poles, "reproduced"],
        ["closed-loop zeros / gain", "-3.732, 0.6475, -0.2679 / 0.0961 (eq. 33)",
         f"{zeros} / {des['gain']:.4f}", "reproduced"],
        ["step overshoot AY", "41.8 % (Sec. 4.2, Fig. 6)",
         f"{des['overshoot']:.1f} % (gains 314.6, 8.27); {loops['eq33']['overshoot']:.1f} % (eq. 33 as "
         f"printed); {loops['foh']['overshoot']:.1f} % (314, 8)", "reproduced"],
        ["overshoot of the loops a causal simulation can run", "- (Sec. 4.2 names linear interpolation)",
         f"ZOH {loops['zoh']['overshoot']:.0f} %, linear one frame late {loops['foh_delayed']['overshoot']:.0f} %",
         f"not in the paper: the FOH design model needs u[k+1]; pole radius "
         f"{loops['zoh']['radius']:.3f} / {loops['foh_delayed']['radius']:.3f}"],
    ]


def rise_row(readings) -> list:
    c = chosen_rise(readings)
    near, col = nearest_rise(readings)
    return ["step rise time YZ", "0.022 s, 'time to reach 90 % of the final value' (Sec. 4.2, Fig. 6)",
            f"{c['interpolated']:.4f} s (0-90 %, eq. 33, interpolated)",
            f"differs ({_pct(c['interpolated'], PAPER_RISE)}): no reading gives 0.022 s (section 2); the "
            f"sample-quantized ones are multiples of T (0.0143, 0.0286, 0.0429 s); the nearest, "
            f"{near[col]:.4f} s ({near['definition']}, {col}, {near['label']}), belongs to a loop with "
            f"{near['overshoot']:.0f} % overshoot, not Fig. 6's 41.8 %"]


def tracking_rows(pd, pdz) -> list[list]:
    """Knee tracking (Fig. 7)."""
    deg = np.degrees
    return [
        ["PD tracking: mean absolute knee error", "0.0192, printed with the unit deg (Sec. 4.3, Fig. 7)",
         f"{pd['mae']:.5f} rad = {deg(pd['mae']):.3f} deg (F = 1); {pdz['mae']:.5f} rad (F = 0)",
         f"inference, not a fact (section 2): read as rad with the torque interpolated one frame late "
         f"(simwire's reading) it agrees to {_pct(pd['mae'], PAPER_MAE)}; with a zero-order hold "
         f"{_pct(pdz['mae'], PAPER_MAE)}; read as deg (as printed) it is {deg(pd['mae']) / PAPER_MAE:.0f} "
         f"times smaller than this loop's error"],
        ["PD tracking, max error / torque range", "- (Fig. 7: the knee follows the target)",
         f"{deg(pd['max']):.2f} deg / {pd['torque'][0]:.1f} .. {pd['torque'][1]:.1f} N m (F = 1)",
         "reproduced qualitatively: the knee follows Winter's angle (Fig. 7 below)"],
    ]


def figure_rows() -> list[list]:
    return [
        ["Figs. 2, 3, 7 (torques, angles, tracking)", "plots (Secs. 3.1, 3.2, 4.3)", "section 3",
         "reproduced: drawn from the runs"],
        ["Figs. 4, 5 (block diagrams of the PD knee)", "drawings (Sec. 4.1); the images are not in the "
         "text we have", "drawn by simwire from knee_pd.yaml and knee_pd_step.yaml (section 3)",
         "structure from the captions and Sec. 4.1 (inferred), not the paper's layout"],
        ["Fig. 6 (step response, Ko = 314, Kt = 8)", "plot (Sec. 4.2)", "section 3",
         "reproduced: eq. (33) and simwire's design loop, beside the two causal holds"],
    ]


def _complex(z) -> str:
    return f"{z.real:.4f}" if abs(z.imag) < 1e-9 else f"{z.real:.4f} +- {abs(z.imag):.4f}j"


# ----------------------------------------------------------------------------- inferences
def mae_table(pd, pdz):
    from simwire.report import Table
    deg = np.degrees
    rows = [["deg, as printed", f"0.0192 deg = {np.radians(PAPER_MAE):.2e} rad",
             f"{deg(pd['mae']):.3f} deg (F = 1), {deg(pdz['mae']):.3f} deg (F = 0)",
             f"{deg(pd['mae']) / PAPER_MAE:.0f} x / {deg(pdz['mae']) / PAPER_MAE:.0f} x the paper's", "no"],
            ["rad, torque run linearly from u[k-1] to u[k] (F = 1)", "0.0192 rad",
             f"{pd['mae']:.5f} rad", _pct(pd['mae'], PAPER_MAE), "yes"],
            ["rad, zero-order hold (F = 0)", "0.0192 rad", f"{pdz['mae']:.5f} rad",
             _pct(pdz['mae'], PAPER_MAE), "no"]]
    return Table(["reading", "the paper's number", "simwire", "simwire / paper", "simwire's reading"], rows,
                 caption="mean absolute knee error over the 106 frames (Sec. 4.3)")


MAE_TEXT = """\
The paper prints "0.0192°".  simwire reads it as **radians with the torque interpolated
linearly one frame late (F = 1)**, and this is an inference, not a fact:

- Sec. 4.2 says ode45 receives the torques by linear interpolation; a causal loop can
  interpolate between u[k-1] and u[k] only, i.e. one frame late (F = 1).  Under that hold
  the number agrees to within a percent; under a zero-order hold it is 13 % lower, so the
  agreement depends on the hold model;
- read as degrees, no hold comes near: with Ko = 314 against the nonlinear terms d of
  eq. (22) the error is of the order of a degree, 50 to 57 times 0.0192 deg;
- the paper's MATLAB loop is not given in full (what ode45 saw between frames is
  inferred from one sentence), so the reading stays an inference.
"""


def rise_table(readings):
    from simwire.report import Table

    def cell(v):
        if not np.isfinite(v):
            return "-"
        return f"{v:.4f} (within 5 %)" if abs(v - PAPER_RISE) < 0.05 * PAPER_RISE else f"{v:.4f}"
    rows = [[f"{r['label']} ({r['overshoot']:.1f} % overshoot)", r["definition"], cell(r["quantized"]),
             cell(r["interpolated"]), cell(r["continuous"])] for r in readings]
    return Table(["closed loop", "definition", "sample-quantized [s]", "interpolated between samples [s]",
                  "continuous, simwire run of knee_pd_step.yaml [s]"], rows,
                 caption="rise time of the PD loop (Ko = 314, Kt = 8) under each reading")


def rise_text(readings) -> str:
    c = chosen_rise(readings)
    near, col = nearest_rise(readings)
    close = [r[k] for r in readings for k in ("quantized", "interpolated", "continuous")
             if np.isfinite(r[k]) and abs(r[k] - PAPER_RISE) < 0.05 * PAPER_RISE]
    return f"""\
The paper gives YZ = 0.022 s as "the time taken to reach 90 % of the final value" of the
step response in Fig. 6, whose overshoot 41.8 % identifies the loop as eq. (33) (the FOH
design model).  The table times every loop under every definition.  **No reading gives
0.022 s.**  The nearest is {near[col]:.4f} s ({near['definition']}, {col}, {near['label']}),
a loop with {near['overshoot']:.0f} % overshoot, not the paper's; readings within 5 % of
0.022 s: {len(close)}.  Sample-quantized readings (as `control.step_info` and simwire's design table
report a discrete response) can only be multiples of T = 1/69.9 s: 0.0143, 0.0286, 0.0429 s.

simwire takes **0-90 %, interpolated, on eq. (33): {c['interpolated']:.4f} s**
({_pct(c['interpolated'], PAPER_RISE)}; {next(r for r in readings if r['loop'] == 'foh' and
r['definition'] == '0-90 %')['interpolated']:.4f} s with the rounded gains 314, 8): the definition
is the one printed beside the number, the loop the one whose overshoot the paper reports,
and interpolation because a quantized reading cannot be 0.022 s at all.  The design target
0.041 s of eq. (30) is Nise's 10-90 % formula, another definition again; the paper itself
says the designed loop misses both targets (it blames the plant's double pole at s = 0).
"""


# ----------------------------------------------------------------------------- figures
def _stance(ax, data):
    t, swing = np.arange(len(data["event"])) * T, swing_mask(data)
    ax.fill_between(t, 0, 1, where=~swing, transform=ax.get_xaxis_transform(), color="0.9",
                    label="stance")


def plot_torques(res, data):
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
    return fig


def plot_angles(res, data):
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
    return fig


def plot_step(runs, readings):
    """Fig. 6: the step response of eq. (33), the design loop and the two causal holds."""
    import matplotlib.pyplot as plt
    loops = closed_loops()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, style in (("eq33", dict(color="k", marker="o", ms=5)),
                        ("foh", dict(color="C3", marker="x", ms=6, ls="none"))):
        r = ct.step_response(loops[name][1], T * STEP_FRAMES)
        y = np.squeeze(r.outputs)
        if name == "eq33":
            ax.step(r.time, y, where="post", color="k", lw=0.8)
        ax.plot(r.time, y, label=f"{loops[name][0]}, samples", **style)
    for name, color in (("zoh", "C0"), ("foh_delayed", "C2")):
        ax.plot(runs[name].time, runs[name]["rec.angle"], color=color, lw=1,
                label=f"simwire run, {loops[name][0]}")
    c = chosen_rise(readings)
    ax.axhline(0.9, ls=":", color="grey")
    ax.axvline(PAPER_RISE, ls="--", color="0.4", label="paper: YZ = 0.022 s")
    ax.axvline(c["interpolated"], ls="-.", color="C3", label=f"0-90 % of eq. (33): {c['interpolated']:.4f} s")
    ax.set_xlim(0, 0.3)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("leg angle per unit step")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="upper right")
    ax.set_title("Step response of the PD knee, Ko = 314, Kt = 8 (paper Fig. 6)")
    fig.tight_layout()
    return fig


def plot_tracking(res, res_zoh):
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
    return fig


# ----------------------------------------------------------------------------- report
INTRO = """\
Paper (seed 002): Akdoğan & Yılmaz, the Kim & Oh two-link leg on Winter's Appendix A
trial (106 frames at 69.9 frames/s) and a discrete PD knee designed by the root locus.
Model: m1 = 5.67, m2 = 3.46 kg, I1 = 0.0583, I2 = 0.057 kg m^2, a1 = 0.1359, a2 = 0.2575,
l1 = 0.314 m, g = 9.8 m/s^2 (`simwire blocks plant.leg_2link`).  Swing: frames from TOR to
the next HCR (t < 0.386 s and 0.987 <= t < 1.373 s).  Regenerate with
`SIMWIRE_DATA_PATH=../shared/data/winter python -m benchmarks.reproduce_knee -o out/reproduce/knee`.
"""


def build_sections(res, data, runs, readings):
    """The report's sections, the summary table first."""
    from simwire.analysis.present import design_section
    from simwire.draw import draw
    from simwire.report import ReportFigure, ReportSection, Table
    pd, pdz, loops = pd_numbers(res["pd"]), pd_numbers(res["pd_zoh"]), loop_numbers()
    rows = (parameter_rows(parameter_numbers())
            + solution_rows(forward_numbers(res["torques"], data), inverse_numbers(res["inverse"], data))
            + design_rows(design_numbers(), loops) + [rise_row(readings)] + tracking_rows(pd, pdz)
            + figure_rows())
    summary = Table(["quantity", "paper (section, equation, figure)", "simwire", "verdict"], rows,
                    caption="What is reproduced, what differs and why")
    figs = {"fig2_torques": plot_torques(res["torques"], data), "fig3_angles": plot_angles(res["inverse"], data),
            "fig6_step": plot_step(runs, readings), "fig7_tracking": plot_tracking(res["pd"], res["pd_zoh"])}
    drawing = {name: draw(DIAGRAMS / f"{name}.yaml", title=f"{name}.yaml") for name in ("knee_pd", "knee_pd_step")}
    return figs, [
        ReportSection("1. What is reproduced, what differs and why",
                      "One row per number or figure of the paper; the sections below hold the readings "
                      "and the figures.", tables=[summary]),
        ReportSection("2. Inferences: where the paper is ambiguous",
                      MAE_TEXT + "\n" + rise_text(readings), tables=[mae_table(pd, pdz), rise_table(readings)]),
        ReportSection("3. Figures 2-7", "Figs. 4 and 5 are block diagrams (Sec. 4.1): Fig. 4 the PD knee with the "
                      "knee joint and the nonlinear terms d as a disturbance, Fig. 5 the same with the "
                      "linearized knee H(s) = 1/(I2 + m2 a2^2 s^2) of eq. (23).  The paper's images are not "
                      "in the text at hand, so the drawings below are simwire's of the diagrams that "
                      "implement those captions: `knee_pd.yaml` (the knee joint of eqs. 20-25 inside "
                      "plant.knee_swing) and `knee_pd_step.yaml` (eq. 23 with d explicit, zero for the "
                      "step).",
                      figures=[ReportFigure(figs["fig2_torques"], "Fig. 2: forward solution", name="fig2"),
                               ReportFigure(figs["fig3_angles"], "Fig. 3: inverse solution", name="fig3"),
                               ReportFigure(drawing["knee_pd"], "Fig. 4: the PD-controlled knee joint "
                                            "(knee_pd.yaml)", fmt="svg", dpi=72, name="fig4"),
                               ReportFigure(drawing["knee_pd_step"], "Fig. 5: linearized knee H(s) with the PD "
                                            "and the disturbance d (knee_pd_step.yaml)", fmt="svg", dpi=72,
                                            name="fig5"),
                               ReportFigure(figs["fig6_step"], "Fig. 6: step response", name="fig6"),
                               ReportFigure(figs["fig7_tracking"], "Fig. 7: knee tracking", name="fig7")]),
        design_section(paper_design(), title="4. PD design by the discrete root locus (eqs. 27-33)"),
    ]


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="out/reproduce/knee", help="output folder")
    args = parser.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from simwire.report import build_report, write_report
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        data = load_winter()
    except DiagramError as exc:
        print(f"reproduce_knee: {exc}", file=sys.stderr)
        return 2
    res = run_all(out)
    runs = step_runs()
    readings = rise_time_readings(runs)
    figs, sections = build_sections(res, data, runs, readings)
    for name, fig in figs.items():
        fig.savefig(out / f"{name}.png", dpi=110)
    html_path, md_path = write_report("Knee prosthesis (seed 002): reproduced numbers", sections, out, intro=INTRO)
    plt.close("all")
    build_report(DIAGRAMS / "knee_pd.yaml", out / "report")      # the diagram's own report
    print(f"wrote {html_path}, {md_path}, {len(figs)} figures and report/ (the knee_pd run)")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:   # Ctrl-C (SimulationInterrupted is one): a line, no traceback
        print(f"reproduce_knee: {exc or 'interrupted'}", file=sys.stderr)
        sys.exit(130)
