"""``simwire linearize``, ``simwire rlocus`` and ``simwire design``: analysis on the command line.

:func:`add_commands` adds the three subcommands to the ``simwire`` parser; the work is
done by :mod:`simwire.analysis`.  Bad input raises :class:`DiagramError` (exit 2).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from .errors import DiagramError

LINEARIZE_EPILOG = """\
The input opens the loop there: the signal entering the port is replaced by its value at
the operating point plus the perturbation (use --closed to add the perturbation instead).
An output is an output port, or an input port (the signal arriving at it, e.g. rec.angle).
The operating point is the initial state at t = start; --at T simulates up to T first.

examples:
  simwire linearize motor_pid --input motor.voltage --output motor.angle
  simwire linearize motor_pid --input pid.out --output motor.angle --output motor.speed
  simwire linearize diagrams/knee_pd.yaml --input knee.torque --output knee.leg_angle --at 0.5 -o lin.json
  simwire linearize motor_pid --input motor.voltage --output motor.angle --set motor.Jm=0.2
"""

RLOCUS_EPILOG = """\
The locus is of 1 + k C(.) P(.) = 0 for k >= 0.  A plant in s with --dt is discretized
with --hold (zoh, foh, tustin, matched) and the controller is then an expression in z.

examples:
  simwire rlocus --plant "1/(s*(s+2))" -o rlocus.png
  simwire rlocus --plant "3.492/s^2" --dt 1/69.9 --hold foh --controller "(z-0.6475)/z" --gain 892.6 -o rl.png
  simwire rlocus --plant "1.191e-4*(z+3.73)*(z+0.27)/(z-1)^2" --dt 1/69.9 --gain 892
"""

DESIGN_EPILOG = """\
The desired dominant pole comes from the percent overshoot and the rise time; the
controller's zero from the angle condition and its gain from the magnitude condition.
--formulas paper uses the knee-prosthesis paper's eqs. (29)-(32); standard uses
zeta = -ln(OS)/sqrt(pi^2 + ln^2 OS) and the rise-time model of --rise (default nise:
wn tr = 1.768 zeta^3 - 0.417 zeta^2 + 1.039 zeta + 1).  With --dt the plant is
discretized with --hold and the controller is discrete: PD  Ko + Kt (1 - z^-1)/T
(eq. 28), PID  kp + ki T z/(z-1) + kd (1 - z^-1)/T.

examples:
  simwire design pd --plant "3.492/s^2" --dt 1/69.9 --hold foh --overshoot 20 --rise-time 0.041
  simwire design pd --plant "3.492/s^2" --dt 1/69.9 --hold foh --overshoot 20 --rise-time 0.041 -o out/knee_pd
  simwire design pid --plant "1/(s*(s+2))" --overshoot 10 --rise-time 0.5 --formulas standard
"""


def add_commands(subparsers) -> None:
    """Add ``linearize``, ``rlocus`` and ``design`` to the ``simwire`` subcommands."""
    from .cli import finite_float, fraction, nonnegative_float, positive_float, text_value
    raw = argparse.RawDescriptionHelpFormatter
    lin = subparsers.add_parser(
        "linearize", help="transfer function of a diagram between named ports", formatter_class=raw,
        description="Linearize a diagram numerically between block ports at an operating point; "
                    "print transfer functions, poles, zeros and DC gains.", epilog=LINEARIZE_EPILOG)
    lin.add_argument("diagram", type=text_value,
                     help="diagram YAML file, or the name of a shipped diagram (motor_pid)")
    lin.add_argument("--input", action="append", required=True, type=text_value, metavar="BLOCK.PORT",
                     help="perturbation input (repeatable)")
    lin.add_argument("--output", action="append", required=True, type=text_value, metavar="BLOCK.PORT",
                     help="measured output (repeatable)")
    lin.add_argument("--at", type=finite_float, metavar="T", help="operating-point time in s (simulates up to it)")
    lin.add_argument("--set", action="append", metavar="NAME=VALUE", help="override a value, as for run")
    lin.add_argument("--eps", type=fraction, default=1e-6, help="relative finite-difference step (default 1e-6)")
    lin.add_argument("--closed", action="store_true",
                     help="add the perturbation to the live signal instead of opening the loop")
    lin.add_argument("-o", "--output-file", type=text_value, metavar="FILE.json", help="also write the model as JSON")
    lin.set_defaults(func=cmd_linearize)

    rl = subparsers.add_parser(
        "rlocus", help="root locus of a plant (and controller)", formatter_class=raw,
        description="Root locus of 1 + k C P = 0, continuous or discrete; prints closed-loop poles "
                    "at a few gains and draws the locus with -o.", epilog=RLOCUS_EPILOG)
    _plant_options(rl)
    rl.add_argument("--controller", type=text_value, metavar="EXPR", help="controller C (default 1), in s or z like the plant")
    rl.add_argument("--gain", type=nonnegative_float, metavar="K", help="print and mark the closed-loop poles at this gain")
    rl.add_argument("-o", "--output", type=text_value, metavar="FILE.png", help="write the root-locus figure")
    rl.set_defaults(func=cmd_rlocus)

    ds = subparsers.add_parser(
        "design", help="PD/PID design from overshoot and rise time (root locus)", formatter_class=raw,
        description="Design a PD or PID controller by the angle and magnitude conditions at the "
                    "dominant pole given by overshoot and rise-time specs.", epilog=DESIGN_EPILOG)
    ds.add_argument("kind", choices=("pd", "pid"), help="controller structure")
    _plant_options(ds)
    ds.add_argument("--overshoot", type=finite_float, required=True, metavar="PERCENT", help="percent overshoot, e.g. 20")
    ds.add_argument("--rise-time", type=positive_float, required=True, metavar="S", help="rise time in s, e.g. 0.041")
    ds.add_argument("--formulas", choices=("paper", "standard"), default="paper",
                    help="spec formulas: the paper's eqs. (29)-(32) (default) or the standard ones")
    ds.add_argument("--rise", choices=("paper", "nise", "franklin", "exact", "0-100"),
                    help="rise-time model for wn (default: paper with --formulas paper, nise otherwise)")
    ds.add_argument("--integral-zero", type=finite_float, metavar="RAD_S",
                    help="PID integral zero in the s-plane, negative (default a tenth of the pole's real part)")
    ds.add_argument("-o", "--output", type=text_value, metavar="DIR", help="write DIR/design.json, rlocus.png and step.png")
    ds.set_defaults(func=cmd_design)


def _plant_options(p):
    from .cli import sample_time, text_value
    p.add_argument("--plant", required=True, type=text_value, metavar="EXPR",
                   help='plant transfer function, e.g. "3.492/s^2" or "(s+1)/(s^2+2*s+5)"')
    p.add_argument("--dt", type=sample_time, metavar="T", help="sample time in s (expression allowed: 1/69.9)")
    p.add_argument("--hold", default="zoh", choices=("zoh", "foh", "tustin", "matched"),
                   help="discretization of a plant in s when --dt is given (default zoh)")


# ----------------------------------------------------------------------------- helpers
def _roots(values, digits=6):
    from .analysis.present import roots_text
    return roots_text(values, digits)


def _plant(args):
    from .analysis.discrete import as_plant
    P = as_plant(args.plant, args.dt, args.hold)
    return P, P.dt or None


def _pair(value):
    return [float(np.real(value)), float(np.imag(value))]


def _use_agg():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


# ----------------------------------------------------------------------------- linearize
def cmd_linearize(args) -> int:
    import control as ct
    from .analysis import linearize
    from .cli import _parse_set
    sys = linearize(args.diagram, args.input, args.output, t=args.at, eps=args.eps,
                    overrides=_parse_set(args.set), open_inputs=not args.closed)
    at = f"t = {args.at:g} s" if args.at is not None else "the initial state"
    print(f"{args.diagram}: linearized at {at}: {sys.nstates} states, "
          f"{sys.ninputs} inputs, {sys.noutputs} outputs")
    channels = []
    for j, u in enumerate(sys.input_labels):
        for i, y in enumerate(sys.output_labels):
            channels.append(siso_channel(ct, sys, i, j, u, y))
    for ch in channels:
        print(f"\n  {ch['input']} -> {ch['output']}  (minimal order {len(ch['poles'])})")
        print(f"    num: {_poly(ch['num'])}")
        print(f"    den: {_poly(ch['den'])}")
        print(f"    poles: {_roots(ch['_poles'])}")
        print(f"    zeros: {_roots(ch['_zeros'])}")
        print(f"    DC gain: {ch['dcgain']:.6g}")
    if args.output_file:
        doc = {"diagram": str(args.diagram), "t": args.at, "inputs": sys.input_labels,
               "outputs": sys.output_labels, "states": sys.state_labels,
               "A": sys.A.tolist(), "B": sys.B.tolist(), "C": sys.C.tolist(), "D": sys.D.tolist(),
               "channels": [{k: v for k, v in ch.items() if not k.startswith("_")} for ch in channels]}
        Path(args.output_file).parent.mkdir(parents=True, exist_ok=True)
        Path(args.output_file).write_text(json.dumps(doc, indent=2, default=_json_default))
        print(f"\n  written: {args.output_file}")
    return 0


def siso_channel(ct, sys, i, j, u, y) -> dict:
    """Output ``i`` over input ``j`` of a linearized model ``sys`` as ``simwire linearize``
    reports it: the minimal transfer function (finite-difference noise rounded away),
    normalized to a monic denominator, with poles, zeros and DC gain; ``u``/``y`` name the
    ports.  ``ct`` is the python-control module.  The keys ``_poles``/``_zeros`` hold the
    complex arrays (the others are JSON-able); the workbench shows the same channel."""
    sub = ct.ss(sys.A, sys.B[:, j:j + 1], sys.C[i:i + 1, :], sys.D[i:i + 1, j:j + 1])
    tf = ct.ss2tf(sub) if sys.nstates else ct.tf(sub.D[0, 0], 1)
    tf = ct.minreal(tf, tol=1e-6, verbose=False) if sys.nstates else tf
    num, den = np.trim_zeros(tf.num[0][0], "f"), np.trim_zeros(tf.den[0][0], "f")
    num = _denoise(num, 1e-9)  # finite-difference noise
    den = _denoise(den, 1e-12)
    num, den = num / den[0], den / den[0]
    poles, zeros = np.roots(den), np.roots(num) if num.size > 1 else np.zeros(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        dc = float(num[-1] / den[-1]) if den[-1] != 0 else float("inf")
    return {"input": u.replace(":", "."), "output": y.replace(":", "."), "num": num.tolist(),
            "den": den.tolist(), "poles": [_pair(p) for p in poles], "zeros": [_pair(z) for z in zeros],
            "dcgain": dc, "_poles": poles, "_zeros": zeros}


def _denoise(coeffs, rel):
    """Zero coefficients below ``rel`` times the largest (rounding and differencing noise)."""
    coeffs = np.where(np.abs(coeffs) < rel * np.max(np.abs(coeffs)), 0.0, coeffs)
    return np.trim_zeros(coeffs, "f") if np.any(coeffs) else np.zeros(1)


def _poly(coeffs, var="s"):
    n = len(coeffs) - 1
    terms = []
    for k, c in enumerate(coeffs):
        if c == 0:
            continue
        power = n - k
        term = f"{c:.6g}" + (f" {var}^{power}" if power > 1 else f" {var}" if power == 1 else "")
        terms.append(term)
    return " + ".join(terms).replace("+ -", "- ") or "0"


def _json_default(value):
    if isinstance(value, complex):
        return _pair(value)
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(type(value).__name__)


# ----------------------------------------------------------------------------- rlocus
def cmd_rlocus(args) -> int:
    from .analysis import as_tf, format_zpk, root_locus_map
    P, T = _plant(args)
    C = as_tf(args.controller, dt=T) if args.controller else None
    if C is not None and bool(C.dt) != bool(P.dt):
        raise DiagramError("--controller must be in z when the plant is discrete (--dt), in s otherwise")
    L = C * P if C is not None else P
    data = root_locus_map(L, extra_gains=[args.gain] if args.gain else ())
    print(f"open loop L = {format_zpk(L)}" + (f"   (T = {T:.6g} s)" if T else ""))
    print(f"  poles: {_roots(data.poles)}")
    print(f"  zeros: {_roots(data.zeros)}")
    positive = data.gains[data.gains > 0]
    picks = list(np.unique(np.geomspace(positive[0], positive[-1], 6))) if positive.size else []
    if args.gain is not None:
        picks.append(args.gain)
    print("  gain k -> closed-loop poles:")
    for k in picks:
        print(f"    {k:<12.6g} {_roots(data.at(k))}")
    if args.output:
        plt = _use_agg()
        from .analysis import root_locus_plot
        ax = root_locus_plot(data, gain=args.gain)
        _save(plt, ax.figure, args.output)
        print(f"  written: {args.output}")
    return 0


def _save(plt, fig, path):
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


# ----------------------------------------------------------------------------- design
def cmd_design(args) -> int:
    from .analysis import design
    from .analysis.present import design_rows
    P, T = _plant(args)
    d = design(P, args.kind, overshoot=args.overshoot, rise_time=args.rise_time,
               formulas=args.formulas, rise=args.rise, integral_zero=args.integral_zero)
    rows = design_rows(d)
    width = max(len(k) for k, _ in rows)
    print(f"{args.kind.upper()} design for {args.plant}" +
          (f", {args.hold} at T = {T:.6g} s" if T else ", continuous"))
    for key, value in rows:
        print(f"  {key:<{width}}  {value}")
    if d.note:  # the step misses the spec: say so, by how much and why (Design.misses)
        import textwrap
        print(textwrap.fill(d.note, 100, initial_indent="note: ", subsequent_indent="  "))
    if args.output:
        _write_design(args, d)
    return 0


def _write_design(args, d):
    from .analysis.present import design_section, root_locus_figure, step_figure
    from .report import write_report
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    doc = d.as_dict()
    doc["command"] = {"plant": args.plant, "dt": args.dt, "hold": args.hold}
    (out / "design.json").write_text(json.dumps(doc, indent=2, default=_json_default))
    plt = _use_agg()
    _save(plt, root_locus_figure(d), out / "rlocus.png")
    _save(plt, step_figure(d), out / "step.png")
    text = f"`simwire design {args.kind} --plant \"{args.plant}\"`" + (f", {args.hold} at T = {args.dt}" if args.dt else "")
    write_report(f"{args.kind.upper()} design", [design_section(d, text=text)], out, stem="design")
    print(f"  written: {out / 'design.json'}, rlocus.png, step.png, design.html, design.md")