"""The exoskeleton's PSO tuning with a fitness that can tell gains apart (issue 13, item 3).

The thesis (seed 001) tunes the cascade's 9 gains by PSO for eq. (3.88): the mean over
the samples of the joints' absolute position, velocity and acceleration tracking errors.
On ``diagrams/exo_cascade.yaml`` ~99 % of that fitness sits in two acceleration samples
that no gain can change:

- ``t = 0``: gravity acts before any current flows, so the acceleration error is
  ``T_d/Jm`` (10.7 rad/s^2 on joint 2).  The joint acceleration is a function of the
  motor states alone (``(Km i - Bm w - T_d)/Jm``), which start the same for every gain.
- ``t = t_dist`` (300 s): the 2 N m / 1 N m disturbance steps change the acceleration by
  ``T/Jm`` = 20 and 10 rad/s^2 in the very sample they act; the current, and so the
  loop, can only answer from the next sample on.

The study (:func:`run_study`) tunes for eq. (3.88) with exactly those two acceleration
samples left out (``benchmarks/tune_specs/exo_cascade_floorfree.yaml``, cost term
``exclude``), by the thesis's PSO (Table 3.5: 25 particles x 625 iterations) in batched
native runs (one simulation of the swarm per iteration), polishes the PSO's best by a
batched coordinate search (:func:`polish`) and draws the fitness along each gain through
the result (:func:`profiles`: does a bound or the search hold a gain?).
:func:`pso_section` reports it: the floor's share of eq. (3.88) and the spread of both
fitnesses over random gains, convergence (best and mean cost per iteration), the gains
beside Table 4.1 and the bounds, the tracking errors of the three gain sets and their
metrics::

    python -m benchmarks.exo_pso_study -o out/reproduce/exo_pso [--quick]

``benchmarks/reproduce_exo.py`` includes :func:`pso_section` in the thesis report.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simwire.report import ReportSection, Table

ROOT = Path(__file__).resolve().parents[1]
DIAGRAM = "exo_cascade"
SPEC = ROOT / "benchmarks" / "tune_specs" / "exo_cascade_floorfree.yaml"
#: Table 4.1 (the thesis's PSO result) in the spec's order Kp1 Ki1 Kd1 Kp2 Ki2 Kd2 Kp3 Ki3 Kd3
GAIN_NAMES = ("Kp1", "Ki1", "Kd1", "Kp2", "Ki2", "Kd2", "Kp3", "Ki3", "Kd3")
TABLE_4_1 = np.array([30.5720, 0.4875, 0.0979, 27.4306, 0.3887, 0.0, 4.5126, 1.7286, 0.0])
KINDS = ("pos", "vel", "acc")
FULL = {"particles": 25, "iterations": 625}       # Table 3.5
QUICK = {"particles": 6, "iterations": 4}         # for tests: a few seconds
RANDOM_SETS = 25                                  # random gain sets for the spread of the fitnesses
FLAT_RTOL = 1e-3      # "flat": the best cost stays within 0.1 % of the final best from here on
SETTLE_FRACTION = 1e-3  # acceleration settling band: 0.1 % of the disturbance's jump T/Jm
PROFILE_POINTS = {"full": 25, "quick": 6}   # values per gain in the 1-D profiles through the best
POLISH_SWEEPS = {"full": 4, "quick": 1}     # coordinate-search sweeps after the PSO
MEMBERS = ("Table 4.1", "PSO best", "polished")   # the gain sets compared (batch members 0, 1, 2)
BOUND_RTOL = 1e-6


# ----------------------------------------------------------------------------- numbers
def jump_samples(time, t_dist) -> np.ndarray:
    """Indices of the two samples where the acceleration error jumps: ``t = t0`` and the
    first sample at or after ``t_dist`` (where the held disturbance step first acts)."""
    time = np.asarray(time, float)
    k = int(np.searchsorted(time, t_dist - 1e-9 * max(1.0, abs(t_dist)), side="left"))
    return np.array([0, k])


def fitness_parts(result, t_dist) -> dict:
    """Eq. (3.88), its gain-independent floor and the floor-free fitness of every member.

    Computed from the recorded errors directly (not through :mod:`simwire.tune`).

    Returns
    -------
    dict of ndarray (batch,)
        ``pos``, ``vel``, ``acc``: the three means over all ``N`` samples (eq. 3.88 is
        their sum, ``eq388``); ``floor``: the two jump samples of ``|acc error|`` over
        ``N``; ``acc_free``: the mean of ``|acc error|`` over the other ``N - 2`` samples;
        ``free = pos + vel + acc_free`` (what the study minimizes).
    """
    n = len(result.time)
    out = {k: np.abs(result.signal(f"rec.{k}_error")).mean(axis=0).sum(axis=-1) for k in KINDS}
    acc = np.abs(result.signal("rec.acc_error"))
    jumps = jump_samples(result.time, t_dist)
    keep = np.ones(n, bool)
    keep[jumps] = False
    out["eq388"] = out["pos"] + out["vel"] + out["acc"]
    out["floor"] = acc[jumps].sum(axis=(0, 2)) / n
    out["acc_free"] = acc[keep].mean(axis=0).sum(axis=-1)
    out["free"] = out["pos"] + out["vel"] + out["acc_free"]
    return out


def tracking_metrics(result, member, t_dist, jumps_per_joint) -> dict:
    """Per-joint tracking metrics of one batch member (arrays of 3).

    ``iae_pos`` (rad s, trapezoidal), ``max_pos`` (deg), ``max_vel`` (rad/s), ``peak_acc``
    (rad/s^2, after the disturbance, leaving out the jump sample itself), ``iae_acc``
    (rad/s, the integral of ``|acc error|`` after that sample) and ``settle`` (s after
    ``t_dist`` until ``|acc error|`` stays within 0.1 % of the joint's jump ``T/Jm``, to
    the resolution of one sample; NaN for a joint without a disturbance).
    """
    from scipy.integrate import trapezoid
    t = result.time
    e = {k: result.signal(f"rec.{k}_error")[:, member, :] for k in KINDS}
    k_d = jump_samples(t, t_dist)[1]
    after = np.abs(e["acc"][k_d + 1:])
    settle = np.full(3, np.nan)
    for j, jump in enumerate(jumps_per_joint):
        if jump > 0:
            outside = np.nonzero(after[:, j] > SETTLE_FRACTION * jump)[0]
            settle[j] = (t[k_d + 1 + outside[-1]] - t_dist) if outside.size else 0.0
    return {"iae_pos": trapezoid(np.abs(e["pos"]), t, axis=0),
            "max_pos": np.degrees(np.abs(e["pos"]).max(axis=0)),
            "max_vel": np.abs(e["vel"]).max(axis=0),
            "peak_acc": after.max(axis=0),
            "iae_acc": trapezoid(after, t[k_d + 1:], axis=0),
            "settle": settle}


def flat_from(history, rtol=FLAT_RTOL) -> int:
    """First iteration (1-based) from which the best cost stays within ``rtol`` of the final best."""
    history = np.asarray(history, float)
    final = history[-1]
    outside = np.nonzero(history > final * (1 + rtol) + 1e-300)[0]
    return int(outside[-1] + 2) if outside.size else 1


@dataclass
class StudyResult:
    """The floor-free PSO tuning, its polish and what the report shows of them."""

    tune: object                      # simwire.tune.TuneResult of the PSO (JSON, history)
    mean_ok: np.ndarray               # mean cost of the members not penalized, per iteration
    penalized: np.ndarray             # members penalized (failed or non-finite), per iteration
    polished_x: np.ndarray            # the PSO best after the coordinate search
    polished_cost: float
    polish_evals: int
    polish_time: float
    tracking: object                  # full Result of [Table 4.1, PSO best, polished]
    parts: dict                       # fitness_parts of those three
    metrics: list                     # tracking_metrics of those three
    random_parts: dict                # fitness_parts of RANDOM_SETS random gain sets
    t_dist: float
    jumps: np.ndarray                 # T/Jm per joint (rad/s^2)
    profile_x: np.ndarray = None      # (9, points): each gain's values, the others at the best
    profile_cost: np.ndarray = None   # (9, points): the floor-free fitness there

    @property
    def flat_iteration(self) -> int:
        return flat_from(self.tune.opt.history_cost)


def study_spec(overrides=None, **options):
    """The floor-free spec; with ``overrides`` (e.g. a shorter ``tf``/``t_dist`` for tests)
    applied to the diagram, the excluded times follow the overridden ``t_dist``.

    Returns
    -------
    (TuneSpec, dict)
        The spec and the diagram's parameters (after the overrides).
    """
    from dataclasses import replace
    from simwire.diagram import load_diagram
    from simwire.tune import load_spec
    spec = load_spec(SPEC).with_optimizer(None, **options)
    params = load_diagram(DIAGRAM, overrides=overrides or None).parameters
    t0, t_dist = 0.0, float(params["t_dist"])
    cost = tuple(replace(term, exclude=(t0, t_dist)) if term.exclude else term for term in spec.cost)
    if not overrides and cost != spec.cost:
        raise RuntimeError(f"{SPEC.name} excludes {[t.exclude for t in spec.cost]}, but {DIAGRAM} has "
                           f"t_dist = {t_dist:g}: update the spec")
    return replace(spec, cost=cost, overrides=dict(overrides or {})), params


def run_study(iterations=None, particles=None, seed=None, quick=False, overrides=None) -> StudyResult:
    """Run the floor-free PSO tuning of exo_cascade and the comparison runs.

    Parameters
    ----------
    iterations, particles : int, optional
        PSO size (default Table 3.5's 625 x 25; ``quick``: 4 x 6).
    seed : int, optional
        Overrides the spec's seed (1).
    quick : bool
        Reduced size for tests.
    overrides : dict, optional
        Diagram overrides (tests shorten ``tf`` and ``t_dist``).

    Returns
    -------
    StudyResult
    """
    from simwire.tune import EvaluationSetup, SwarmEvaluator, TuneResult, cost_breakdown, run_optimizer

    size = QUICK if quick else FULL
    spec, params = study_spec(overrides, iterations=iterations or size["iterations"],
                              particles=particles or size["particles"], seed=seed)
    t_dist, jm = float(params["t_dist"]), float(params["Jm"])
    jumps = np.array([0.0, float(params["T_upper"]) / jm, float(params["T_fore"]) / jm])
    local = SwarmEvaluator(EvaluationSetup.create(DIAGRAM, spec))
    if not np.allclose(local.initial, TABLE_4_1):
        raise RuntimeError(f"{DIAGRAM} no longer holds the Table 4.1 gains: {local.initial}")
    means, penalized = [], []

    def evaluate(X):
        costs = local(X)
        ok = costs < spec.penalty
        means.append(float(costs[ok].mean()) if ok.any() else float("nan"))
        penalized.append(int((~ok).sum()))
        return costs

    started = time.perf_counter()
    opt = run_optimizer(spec, evaluate)
    wall = time.perf_counter() - started
    low = np.array([p.low for p in spec.parameters])
    high = np.array([p.high for p in spec.parameters])
    mode = "quick" if quick else "full"
    started = time.perf_counter()
    x_pol, c_pol, n_pol = polish(local, opt.x, opt.cost, low, high, PROFILE_POINTS[mode], POLISH_SWEEPS[mode])
    polish_time = time.perf_counter() - started
    tracking = local.simulate(np.vstack([local.initial, opt.x, x_pol]), full=True)
    with np.errstate(all="ignore"):
        terms = {k: v[:2] for k, v in cost_breakdown(tracking, spec.cost).items()}
    total = np.sum(list(terms.values()), axis=0)
    tr = TuneResult(DIAGRAM, spec, spec.names, opt, local.initial, float(total[0]), float(total[1]), wall,
                    breakdown=terms)
    parts = fitness_parts(tracking, t_dist)
    metrics = [tracking_metrics(tracking, b, t_dist, jumps) for b in range(len(MEMBERS))]
    # the spread of both fitnesses over random gains inside the bounds (own generator:
    # the PSO's stream stays that of the spec's seed)
    n_random = spec.options["particles"] if quick else RANDOM_SETS
    X = low + (high - low) * np.random.default_rng(0).random((n_random, len(low)))
    with np.errstate(all="ignore"):
        random_parts = fitness_parts(local.simulate(X), t_dist)
    px, pc = profiles(local, x_pol, low, high, PROFILE_POINTS[mode])
    return StudyResult(tr, np.array(means), np.array(penalized), x_pol, float(c_pol), n_pol, polish_time,
                       tracking, parts, metrics, random_parts, t_dist, jumps, px, pc)


def polish(evaluate, x, cost, low, high, points, sweeps):
    """Batched coordinate search from ``x``: per parameter a grid from bound to bound, then a
    finer one around the best value, each grid one batch; sweeps end when one gains < 0.01 %.

    What an engineer does when a swarm has collapsed: it checks that no single gain
    can do better, and moves there when one can.

    Returns
    -------
    (ndarray, float, int)
        The best point, its cost and the number of members evaluated.
    """
    x, cost, evals = np.array(x, float), float(cost), 0
    for _sweep in range(int(sweeps)):
        start = cost
        for j in range(len(x)):
            step = (high[j] - low[j]) / (points - 1)
            for fine in (False, True):
                X = np.tile(x, (points, 1))
                X[:, j] = (np.linspace(max(low[j], x[j] - step), min(high[j], x[j] + step), points) if fine
                           else np.linspace(low[j], high[j], points))
                costs = np.asarray(evaluate(X), float)
                evals += points
                k = int(np.argmin(np.where(np.isfinite(costs), costs, np.inf)))
                if costs[k] < cost:
                    x, cost = X[k].copy(), float(costs[k])
        if cost >= start * (1 - 1e-4):
            break
    return x, cost, evals


def profiles(evaluate, best, low, high, points):
    """The cost along each parameter through ``best`` (the others held): one batch per parameter.

    Shows whether a tuned value on a bound is held there by the cost (monotone towards
    the bound) or by the search (a lower cost inside).

    Returns
    -------
    (ndarray, ndarray)
        Values and costs, each ``(d, points)``; the values include both bounds.
    """
    d = len(best)
    xs, costs = np.empty((d, points)), np.empty((d, points))
    for j in range(d):
        X = np.tile(np.asarray(best, float), (points, 1))
        X[:, j] = xs[j] = np.linspace(low[j], high[j], points)
        costs[j] = evaluate(X)
    return xs, costs


def at_bounds(study, x=None) -> list:
    """``(index, name, side)`` of every gain of ``x`` (default: the PSO's best) on a search bound."""
    x = study.tune.opt.x if x is None else x
    found = []
    for j, (p, v) in enumerate(zip(study.tune.spec.parameters, x)):
        for side, b in (("lower", p.low), ("upper", p.high)):
            if abs(v - b) <= BOUND_RTOL * max(abs(b), p.high - p.low):
                found.append((j, GAIN_NAMES[j], side))
    return found


def summary(study) -> dict:
    """The study's numbers as plain JSON data."""
    tr, opt = study.tune, study.tune.opt
    rp = study.random_parts
    finite = np.isfinite(rp["free"]) & np.isfinite(rp["eq388"])
    return {
        "spec": str(SPEC.relative_to(ROOT)), "particles": tr.spec.options["particles"],
        "iterations": opt.iterations, "simulations": int(opt.evaluations), "wall_time_s": tr.wall_time,
        "best_cost": float(opt.cost), "best_cost_rerun": tr.best_check, "table_4_1_cost": tr.initial_cost,
        "best": dict(zip(GAIN_NAMES, map(float, opt.x))), "table_4_1": dict(zip(GAIN_NAMES, map(float, TABLE_4_1))),
        "at_bounds": [{"gain": n, "bound": s} for _j, n, s in at_bounds(study)],
        "flat_from_iteration": study.flat_iteration,
        "polished": {"gains": dict(zip(GAIN_NAMES, map(float, study.polished_x))), "cost": study.polished_cost,
                     "cost_rerun": float(study.parts["free"][2]), "simulations": study.polish_evals,
                     "wall_time_s": study.polish_time,
                     "at_bounds": [{"gain": n, "bound": s} for _j, n, s in at_bounds(study, study.polished_x)]},
        "history": {"best_cost": opt.history_cost.tolist(), "mean_cost_not_penalized": study.mean_ok.tolist(),
                    "penalized": study.penalized.tolist()},
        "members": list(MEMBERS),
        "fitness_parts": {k: [float(v) for v in vals] for k, vals in study.parts.items()},
        "random_gain_sets": {"count": int(len(rp["free"])), "finite": int(finite.sum()),
                             **{k: [float(v) for v in vals] for k, vals in rp.items()}},
        "metrics": [{k: [float(v) for v in m[k]] for k in m} for m in study.metrics],
        "profiles_through_polished": {n: {"values": study.profile_x[j].tolist(),
                                          "cost": study.profile_cost[j].tolist()}
                                      for j, n in enumerate(GAIN_NAMES)},
    }


def write_json(study, out) -> tuple:
    """``pso_floorfree.json`` (the run, :meth:`TuneResult.write_json`) and ``pso_study.json``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run = study.tune.write_json(out / "pso_floorfree.json")
    path = out / "pso_study.json"
    path.write_text(json.dumps(summary(study), indent=1, allow_nan=True) + "\n", encoding="utf-8")
    return run, path


# ----------------------------------------------------------------------------- tables
def _g(value, digits=4) -> str:
    return "-" if not np.isfinite(value) else f"{float(value):.{digits}g}"


def floor_table(study) -> Table:
    p, rp = study.parts, study.random_parts
    finite = np.isfinite(rp["free"]) & np.isfinite(rp["eq388"]) & (rp["free"] < 1e6)
    f, ff, fl = rp["eq388"][finite], rp["free"][finite], rp["floor"][finite]
    members = range(len(MEMBERS))
    rows = [
        ["eq. (3.88)", *(_g(p["eq388"][b], 6) for b in members),
         f"{_g(f.min())} .. {_g(f.max())} (max/min {f.max() / f.min():.3f})"],
        ["floor: |acc error| at t = 0 and t = t_dist, / N", *(_g(p["floor"][b], 8) for b in members),
         f"{_g(fl.min(), 8)} .. {_g(fl.max(), 8)} (max/min {fl.max() / fl.min():.6f})"],
        ["floor's share of eq. (3.88)", *(f"{100 * p['floor'][b] / p['eq388'][b]:.2f} %" for b in members),
         f"{100 * (fl / f).min():.2f} .. {100 * (fl / f).max():.2f} %"],
        ["floor-free fitness (minimized)", *(_g(p["free"][b], 6) for b in members),
         f"{_g(ff.min())} .. {_g(ff.max())} (max/min {ff.max() / ff.min():.1f})"],
        ["  position / velocity part", *(f"{_g(p['pos'][b])} / {_g(p['vel'][b])}" for b in members), "-"],
        ["  acceleration part (N - 2 samples)", *(_g(p["acc_free"][b]) for b in members), "-"],
    ]
    return Table(["quantity", *(f"{m} gains" for m in MEMBERS),
                  f"{int(finite.sum())} random gain sets in the bounds"],
                 rows, "Eq. (3.88), its gain-independent floor and the floor-free fitness")


def gains_table(study) -> Table:
    pso = {j: side for j, _n, side in at_bounds(study)}
    pol = {j: side for j, _n, side in at_bounds(study, study.polished_x)}
    rows = []
    for j, (p, x, y) in enumerate(zip(study.tune.spec.parameters, study.tune.opt.x, study.polished_x)):
        rows.append([f"{GAIN_NAMES[j]} ({p.key})", f"[{p.low:g}, {p.high:g}]", f"{TABLE_4_1[j]:.4f}",
                     f"{x:.4f}" + (f" (at the {pso[j]} bound)" if j in pso else ""),
                     f"{y:.4f}" + (f" (at the {pol[j]} bound)" if j in pol else "")])
    return Table(["gain", "bounds", "thesis (Table 4.1)", "PSO best, floor-free fitness", "polished"], rows,
                 "Gains tuned for the floor-free fitness beside Table 4.1")


def metrics_table(study) -> Table:
    rows = []
    for key, what in (("iae_pos", "IAE of the position error [rad s]"),
                      ("max_pos", "max |position error| [deg]"),
                      ("max_vel", "max |velocity error| [rad/s]"),
                      ("peak_acc", "peak |acceleration error| after the disturbance (jump sample left out) "
                                   "[rad/s^2]"),
                      ("iae_acc", "IAE of the acceleration error after the disturbance (jump sample left out) "
                                  "[rad/s]"),
                      ("settle", "acceleration error back within 0.1 % of T/Jm after t_dist [s, one sample = h]")):
        for j in range(3):
            vals = [m[key][j] for m in study.metrics]
            if not any(np.isfinite(vals)):
                continue
            a, c = vals[0], vals[-1]
            ratio = f"{c / a:.3g}" if np.isfinite(a) and np.isfinite(c) and a > 0 else "-"
            rows.append([what, f"joint {j + 1}", *(f"{v:.3g}" for v in vals), ratio])
    return Table(["metric", "joint", *(f"{m} gains" for m in MEMBERS), "polished / Table 4.1"], rows,
                 "Tracking of the disturbed cascade with the three gain sets")


def profile_minima(study) -> list:
    """Per gain: ``(value at the profile's minimum, that cost / the polished cost - 1)``."""
    out = []
    for xs, cs in zip(study.profile_x, study.profile_cost):
        k = int(np.argmin(np.where(np.isfinite(cs), cs, np.inf)))
        out.append((float(xs[k]), float(cs[k] / study.polished_cost - 1)))
    return out


def profile_table(study) -> Table:
    rows = []
    for j, ((xk, rel), x, p) in enumerate(zip(profile_minima(study), study.polished_x, study.tune.spec.parameters)):
        where = "on the bound" if min(abs(xk - p.low), abs(xk - p.high)) <= BOUND_RTOL * (p.high - p.low) else "inside"
        on = min(abs(x - p.low), abs(x - p.high)) <= BOUND_RTOL * (p.high - p.low)
        verdict = ("lower elsewhere on the grid" if rel < -1e-6 else
                   "falls all the way to the bound: the bound binds" if on else "a minimum inside the bounds")
        rows.append([GAIN_NAMES[j], f"{x:.4f}", f"{xk:.4f} ({where})", f"{100 * rel:+.3f} %", verdict])
    return Table(["gain", "polished", "minimum of the profile", "its cost vs the polished", "reading"], rows,
                 f"Floor-free fitness along each gain through the polished gains ({study.profile_x.shape[1]} "
                 "values from bound to bound, the other gains held)")


def run_table(study) -> Table:
    tr, opt = study.tune, study.tune.opt
    n_it, n_p = opt.iterations, tr.spec.options["particles"]
    rows = [["PSO size", f"{n_p} particles x {n_it} iterations",
             "Table 3.5's size" if (n_p, n_it) == (25, 625) else "reduced (quick)"],
            ["PSO simulations / wall time", f"{opt.evaluations} / {tr.wall_time:.1f} s",
             f"{1e3 * tr.wall_time / max(1, opt.evaluations):.2f} ms per simulation, one batched native run "
             "of the swarm per iteration"],
            ["PSO best floor-free fitness (re-simulated)", f"{_g(opt.cost, 6)} ({_g(tr.best_check, 6)})",
             f"Table 4.1: {_g(tr.initial_cost, 6)}, {tr.initial_cost / opt.cost:.1f} x the PSO best"],
            ["flat from iteration", str(study.flat_iteration),
             f"the best cost stays within {100 * FLAT_RTOL:g} % of the final best from there on"],
            ["penalized members (unstable or failed)", str(int(study.penalized.sum())),
             "left out of the mean cost in the convergence plot"],
            ["polish (batched coordinate search)", f"{study.polish_evals} simulations / {study.polish_time:.1f} s",
             f"floor-free fitness {_g(study.polished_cost, 6)} (re-simulated {_g(study.parts['free'][2], 6)}), "
             f"{100 * (study.polished_cost / opt.cost - 1):+.1f} % against the PSO best"]]
    return Table(["quantity", "value", "note"], rows, "The floor-free PSO run (seed "
                 f"{tr.spec.options['seed']}, {SPEC.name}) and its polish")


# ----------------------------------------------------------------------------- figures
def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def convergence_figure(study):
    """Best cost and the mean cost of the swarm (members not penalized) per iteration."""
    plt = _pyplot()
    opt = study.tune.opt
    it = np.arange(1, opt.iterations + 1)
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    ax.semilogy(it, opt.history_cost, lw=1.8, label="best cost")
    ax.semilogy(it, study.mean_ok, lw=0.8, alpha=0.7, label="mean cost of the swarm")
    ax.axhline(study.tune.initial_cost, color="k", lw=0.8, ls=":", label="Table 4.1 gains")
    ax.axhline(study.polished_cost, color="C3", lw=0.8, ls="-.", label="PSO best polished")
    ax.axvline(study.flat_iteration, color="0.5", lw=0.8, ls="--",
               label=f"flat (within {100 * FLAT_RTOL:g} %) from iteration {study.flat_iteration}")
    if opt.iterations > 50:
        ax.set_xscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("floor-free fitness")
    ax.set_title("PSO on eq. (3.88) without the two jump samples")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    return fig


def error_figure(study):
    """|position|, |velocity| and |acceleration| error of each joint, both gain sets (log scale)."""
    plt = _pyplot()
    res = study.tracking
    t = res.time
    units = {"pos": "rad", "vel": "rad/s", "acc": "rad/s^2"}
    fig, axes = plt.subplots(3, 3, sharex=True, figsize=(11, 7.5))
    for r, kind in enumerate(KINDS):
        e = np.abs(res.signal(f"rec.{kind}_error"))
        for j in range(3):
            ax = axes[r, j]
            ax.semilogy(t, np.maximum(e[:, 0, j], 1e-14), "k-", lw=0.9, label="Table 4.1 gains")
            ax.semilogy(t, np.maximum(e[:, 1, j], 1e-14), "C0-", lw=0.6, alpha=0.6, label="PSO best")
            ax.semilogy(t, np.maximum(e[:, 2, j], 1e-14), "C3-", lw=0.9, alpha=0.8, label="polished")
            ax.set_title(f"|{kind} error|, joint {j + 1} [{units[kind]}]", fontsize=9)
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("Tracking errors of the disturbed cascade (diagrams/exo_cascade.yaml)")
    fig.tight_layout()
    return fig


def profile_figure(study):
    """The floor-free fitness along each gain through the polished gains (the profiles)."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 3, figsize=(10, 7.5))
    opt = study.tune.opt
    for j, ax in enumerate(axes.flat):
        p = study.tune.spec.parameters[j]
        ax.semilogy(study.profile_x[j], study.profile_cost[j], "C0.-", lw=1.0, ms=4)
        ax.semilogy([opt.x[j]], [opt.cost], "C0s", ms=5, label="PSO best (other gains differ)")
        ax.semilogy([study.polished_x[j]], [study.polished_cost], "C3o", ms=6, label="polished")
        # a gain of 0 can leave the loop unstable (costs ~1e100): keep the axis on the rest
        finite = study.profile_cost[j][np.isfinite(study.profile_cost[j])]
        if finite.size and finite.max() > 1e4 * study.polished_cost:
            ax.set_ylim(0.5 * min(finite.min(), opt.cost), 1e4 * study.polished_cost)
        ax.axvline(TABLE_4_1[j], color="k", lw=0.8, ls=":", label="Table 4.1")
        for b in (p.low, p.high):
            ax.axvline(b, color="0.6", lw=0.7, ls="--")
        ax.set_title(GAIN_NAMES[j], fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    fig.suptitle("Floor-free fitness along each gain, the other gains at the polished values", fontsize=10)
    fig.tight_layout()
    return fig


def disturbance_figure(study, before=0.2, after=1.5):
    """Velocity and acceleration errors of joints 2 and 3 around the disturbance steps."""
    plt = _pyplot()
    res = study.tracking
    t = res.time
    sel = (t >= study.t_dist - before) & (t <= study.t_dist + after)
    fig, axes = plt.subplots(2, 2, sharex=True, figsize=(10, 5.5))
    for r, kind in enumerate(("vel", "acc")):
        e = res.signal(f"rec.{kind}_error")
        for c, j in enumerate((1, 2)):
            ax = axes[r, c]
            ax.plot(t[sel], e[sel, 0, j], "k.-", lw=0.9, ms=3, label="Table 4.1 gains")
            ax.plot(t[sel], e[sel, 1, j], "C0.-", lw=0.6, ms=2, alpha=0.6, label="PSO best")
            ax.plot(t[sel], e[sel, 2, j], "C3.-", lw=0.9, ms=3, label="polished")
            ax.set_title(f"{kind} error, joint {j + 1}", fontsize=9)
            ax.grid(True, alpha=0.3)
    # the acceleration axes on the loop's answer: the jump sample itself (T/Jm) is off the scale
    k_d = jump_samples(t, study.t_dist)[1]
    answer = np.abs(res.signal("rec.acc_error")[k_d + 1:][t[k_d + 1:] <= study.t_dist + after])
    for c, j in enumerate((1, 2)):
        top = 1.3 * float(answer[:, :, j].max()) or 1.0
        axes[1, c].set_ylim(-top, top)
    axes[0, 0].legend(fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Around the disturbance at t = {study.t_dist:g} s (acceleration axes clipped: the jump "
                 f"sample is T/Jm = {study.jumps[1]:g} / {study.jumps[2]:g} rad/s^2 for every gain set)", fontsize=10)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- section
TEXT = """\
Eq. (3.88) is kept as the literal reproduction (the thesis's PSO tuning).  This section tunes the
same 9 gains, with the same PSO (Table 3.5: c1 = 1, c2 = 2, inertia 0.5, seed 1) and the
same bounds, for the fitness an engineer would use: **eq. (3.88) without its
gain-independent floor.**

*How the floor is separated.*  Eq. (3.88) averages |error| over the N = {n} samples.  Two
acceleration samples are the same for every gain: at t = 0 the acceleration is
(Km i - Bm w - T_d)/Jm of the initial motor states (i = w = 0 for every gain), so its error
is gravity's T_d/Jm ({g2:.3g} rad/s^2 on joint 2); at t_dist = {t_dist:g} s the disturbance
steps change it by T/Jm = {j2:g} and {j3:g} rad/s^2 in the sample they act, before the
current can answer.  The floor-free fitness leaves out exactly those two acceleration
samples (`exclude: [0, {t_dist:g}]` in `benchmarks/tune_specs/exo_cascade_floorfree.yaml`;
the acceleration mean is then over N - 2 samples, position and velocity keep all N).
The samples right after each jump stay in: how fast the loop recovers is what the gains
decide.  With the Table 4.1 gains the floor is {share41:.1f} % of eq. (3.88); over
{nrand} random gain sets inside the bounds eq. (3.88) varies by a factor of only
{spread_f:.3f}, the floor-free fitness by {spread_ff:.0f} (first table).

*The PSO.*  {n_p} particles x {n_it} iterations ({sims} batched native simulations) took
{wall:.0f} s.  The best cost is flat (within {flat_tol:g} % of the final best) from
iteration {flat} on{cut}; {collapse}  Its best floor-free fitness is {best:.4g}, {ratio:.1f} x
below the Table 4.1 gains' {t41:.4g}.  {bounds_text}

*Polish.*  A collapsed swarm proves nothing about the optimum, so the PSO's best is
polished by a batched coordinate search (per gain a grid of {n_grid} values from bound to
bound, then a finer one around the best value, each grid one batched run; {polish_evals}
simulations, {polish_time:.0f} s): floor-free fitness {polished:.4g}, {polish_gain}.
{polish_bounds}  The profiles through the polished gains (the fitness along each gain
from bound to bound, the others held) show which bounds bind: {profile_text}

*Tracking* (last table): against Table 4.1 the polished gains cut the position error's
IAE on joints 2 and 3 by {iae_cut:.0f} x and the peak acceleration error after the
disturbance by {acc_cut:.0f} x; eq. (3.88) itself moves by only {eq_move:+.2f} %.

*What this means.*  Eq. (3.88) has no term that costs gain, and this model has an ideal
acceleration sensor, no voltage limit and no noise, so faster loops track better: a gain
the fitness pushes onto an upper bound says that the optimum lies beyond the bounds
(arbitrary: the thesis gives none), not that its value is tuned.  A design for hardware
needs an effort term or the motor's voltage limit in the cost (the thesis gives neither).
Table 4.1 is not the optimum of eq. (3.88) on this model either (the thesis's PSO ran on
its own model, and appendix G's code computes a variant of eq. 3.88).  The whole run
(history, every gain per iteration) is in `pso_floorfree.json`, the study's numbers
(polish and profiles included) in `pso_study.json`.
"""


def _bounds_text(study, x, who) -> str:
    hits = at_bounds(study, x)
    if not hits:
        return f"No gain of the {who} is on a search bound."
    listed = ", ".join(f"{n} ({s})" for _j, n, s in hits)
    return f"{len(hits)} of 9 gains of the {who} are on a search bound: {listed}."


def section_text(study) -> str:
    tr, opt, rp = study.tune, study.tune.opt, study.random_parts
    ok = np.isfinite(rp["free"]) & np.isfinite(rp["eq388"]) & (rp["free"] < 1e6)
    flat = study.flat_iteration
    cut = (", so the later iterations add nothing; the thesis's 625 are run in full all the same"
           if opt.iterations == 625 else f"; this is a reduced run of {opt.iterations} iterations")
    near = np.nonzero(study.mean_ok > opt.history_cost * 1.01)[0]
    collapsed = int(near[-1] + 2) if near.size else 1
    collapse = (f"the swarm has collapsed onto its best (mean cost within 1 % of the best) from iteration "
                f"{collapsed} on and explores nothing after that." if collapsed <= opt.iterations else
                "the swarm has not collapsed onto its best (mean cost more than 1 % above it).")
    rel = study.polished_cost / opt.cost - 1
    polish_gain = (f"{100 * -rel:.1f} % below the PSO's best" if rel < -1e-4 else
                   "no better than the PSO's best: it is a minimum along every gain")
    minima = profile_minima(study)
    binding = [GAIN_NAMES[j] for j, _n, _s in at_bounds(study, study.polished_x) if minima[j][1] >= -1e-6]
    inside = [GAIN_NAMES[j] for j in range(len(minima)) if GAIN_NAMES[j] not in binding and minima[j][1] >= -1e-6]
    lower = [f"{GAIN_NAMES[j]} ({100 * r:+.2f} % at {x:.4g})" for j, (x, r) in enumerate(minima) if r < -1e-6]
    bits = []
    if binding:
        bits.append(f"the fitness falls all the way to the bound along {', '.join(binding)}")
    if inside:
        bits.append(f"it has a minimum inside the bounds along {', '.join(inside)}")
    if lower:
        bits.append(f"it is still lower elsewhere on the grid along {', '.join(lower)} (the polish stopped)")
    profile_text = "; ".join(bits) + "."
    m41, mpol = study.metrics[0], study.metrics[-1]
    res = study.tracking
    g2 = abs(float(res.signal("rec.acc_error")[0, 0, 1]))
    return TEXT.format(n=len(res.time), g2=g2, t_dist=study.t_dist, j2=study.jumps[1], j3=study.jumps[2],
                       share41=100 * study.parts["floor"][0] / study.parts["eq388"][0], nrand=int(ok.sum()),
                       spread_f=rp["eq388"][ok].max() / rp["eq388"][ok].min(),
                       spread_ff=rp["free"][ok].max() / rp["free"][ok].min(),
                       n_p=tr.spec.options["particles"], n_it=opt.iterations, sims=opt.evaluations,
                       wall=tr.wall_time, flat_tol=100 * FLAT_RTOL, flat=flat, cut=cut, collapse=collapse,
                       best=opt.cost, ratio=tr.initial_cost / opt.cost, t41=tr.initial_cost,
                       bounds_text=_bounds_text(study, opt.x, "PSO's best"),
                       n_grid=study.profile_x.shape[1], polish_evals=study.polish_evals,
                       polish_time=study.polish_time, polished=study.polished_cost, polish_gain=polish_gain,
                       polish_bounds=_bounds_text(study, study.polished_x, "polished gains"),
                       profile_text=profile_text,
                       iae_cut=float(np.min(m41["iae_pos"][1:] / mpol["iae_pos"][1:])),
                       acc_cut=float(np.min(m41["peak_acc"][1:] / mpol["peak_acc"][1:])),
                       eq_move=100 * (study.parts["eq388"][2] / study.parts["eq388"][0] - 1))


def pso_section(out: Path, quick: bool, *, title="PSO study: eq. (3.88) without its gain-independent floor",
                study: StudyResult | None = None, overrides=None) -> ReportSection:
    """Run the floor-free PSO study and return its report section.

    Parameters
    ----------
    out : Path
        Folder for ``pso_floorfree.json`` and ``pso_study.json``.
    quick : bool
        Reduced PSO (6 particles x 4 iterations, a few seconds) instead of Table 3.5's 25 x 625.
    title : str
        The section's title.
    study : StudyResult, optional
        A study already run (:func:`run_study`) instead of running one.
    overrides : dict, optional
        Diagram overrides for :func:`run_study` (tests shorten the run).

    Returns
    -------
    simwire.report.ReportSection
    """
    from simwire.tune.report import gains_figure
    study = study if study is not None else run_study(quick=quick, overrides=overrides)
    write_json(study, out)
    tr = study.tune
    low = [p.low for p in tr.spec.parameters]
    high = [p.high for p in tr.spec.parameters]
    figures = [(convergence_figure(study), "Best and mean cost of the swarm per iteration (floor-free fitness)"),
               (gains_figure(list(GAIN_NAMES), tr.opt, low, high),
                "Best gains per iteration; dashed: the search bounds"),
               (error_figure(study), "Tracking errors of the three joints: Table 4.1 gains (black), PSO best "
                                     "(blue), polished (red)"),
               (disturbance_figure(study), "Recovery from the disturbance steps (joints 2 and 3)"),
               (profile_figure(study), "Floor-free fitness along each gain through the polished gains")]
    return ReportSection(title, section_text(study),
                         tables=[floor_table(study), run_table(study), gains_table(study), profile_table(study),
                                 metrics_table(study)],
                         figures=figures)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", default="out/reproduce/exo_pso", help="output folder")
    parser.add_argument("--quick", action="store_true", help="6 particles x 4 iterations")
    args = parser.parse_args(argv)
    from simwire.report import write_report
    out = Path(args.out)
    started = time.perf_counter()
    study = run_study(quick=args.quick)
    section = pso_section(out, args.quick, study=study)
    html_path, _md = write_report("Exoskeleton cascade (seed 001): PSO on the floor-free fitness", [section], out)
    _pyplot().close("all")
    s = summary(study)
    print(f"wrote {html_path}: {s['particles']} x {s['iterations']} in {s['wall_time_s']:.1f} s, best "
          f"{s['best_cost']:.6g} (Table 4.1 {s['table_4_1_cost']:.6g}), flat from iteration "
          f"{s['flat_from_iteration']}, at bounds: {[b['gain'] + ' ' + b['bound'] for b in s['at_bounds']]}; "
          f"total {time.perf_counter() - started:.1f} s")
    print("PSO gains: " + ", ".join(f"{k} {v:.4f}" for k, v in s["best"].items()))
    pol = s["polished"]
    print(f"polished ({pol['simulations']} simulations, {pol['wall_time_s']:.1f} s): cost {pol['cost']:.6g}, "
          f"at bounds {[b['gain'] + ' ' + b['bound'] for b in pol['at_bounds']]}; gains: "
          + ", ".join(f"{k} {v:.4f}" for k, v in pol["gains"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
