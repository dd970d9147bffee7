"""The floor-free PSO study of the exoskeleton cascade (benchmarks/exo_pso_study.py, issue 13 item 3).

Expected values come from outside simwire's cost code: the tests' own numpy formula of
eq. (3.88) and of its floor-free variant, the analytic jump T/Jm of the acceleration at a
torque step, and the thesis's Table 4.1.  The system tests run the diagram shortened to
20 s with the disturbance at 10 s (400 steps instead of 12,000).
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from simwire.diagram import find_diagram, load_diagram
from simwire.errors import DiagramError
from simwire.report import ReportSection
from simwire.tune import EvaluationSetup, SwarmEvaluator, load_spec, term_value
from simwire.tune.spec import CostTerm, Signal

from conftest import REPO

SPEC = REPO / "benchmarks" / "tune_specs" / "exo_cascade_floorfree.yaml"
SHORT = {"tf": 20, "t_dist": 10}
TABLE_4_1 = np.array([30.5720, 0.4875, 0.0979, 27.4306, 0.3887, 0.0, 4.5126, 1.7286, 0.0])

needs_exo = pytest.mark.skipif(not find_diagram("exo_cascade").is_file(), reason="exo_cascade.yaml not there")


# ----------------------------------------------------------------------------- cost option
def fake_result(time, e):
    """A stand-in result: ``signal('rec.e')`` returns ``e`` (n, batch, width)."""
    return SimpleNamespace(time=np.asarray(time, float), signal=lambda name: e)


def test_excluded_samples_do_not_count_and_the_others_do():
    t = np.arange(11) * 0.1                         # 0, 0.1, ..., 1.0
    rng = np.random.default_rng(5)
    e = rng.normal(size=(11, 2, 3))
    term = CostTerm("mean_abs", (Signal("rec.e", "rec.e"),), exclude=(0.0, 0.5))
    keep = [k for k in range(11) if k not in (0, 5)]
    expected = np.abs(e[keep]).mean(axis=0).sum(axis=-1)
    assert np.allclose(term_value(fake_result(t, e), term), expected, rtol=1e-14, atol=0)
    changed = e.copy()
    changed[[0, 5]] += 1e3                          # what the term claims to leave out
    assert np.array_equal(term_value(fake_result(t, changed), term), term_value(fake_result(t, e), term))
    changed[6] += 1.0                               # a sample it keeps
    assert not np.allclose(term_value(fake_result(t, changed), term), expected)


def test_an_off_grid_time_excludes_the_next_sample():
    t = np.arange(11) * 0.1
    e = np.ones((11, 1, 1))
    e[4] = 100.0                                    # first sample at or after t = 0.35
    term = CostTerm("mean_abs", (Signal("rec.e", "rec.e"),), exclude=(0.35,))
    assert term_value(fake_result(t, e), term)[0] == pytest.approx(1.0, abs=1e-15)


def test_spec_reads_exclude_and_label_and_rejects_bad_ones():
    spec = load_spec(SPEC)
    assert [t.label for t in spec.cost] == ["position", "velocity", "acceleration"]
    assert [t.exclude for t in spec.cost] == [(), (), (0.0, 300.0)]
    # the excluded times are the diagram's t = 0 and t_dist
    assert spec.cost[2].exclude[1] == float(load_diagram("exo_cascade").parameters["t_dist"])
    # and the bounds and PSO are the thesis spec's, so only the fitness differs
    thesis = load_spec(REPO / "benchmarks" / "tune_specs" / "exo_cascade.yaml")
    def bounds(s):
        return [(q.key, q.low, q.high) for q in s.parameters]
    assert bounds(spec) == bounds(thesis) and spec.options == thesis.options
    head = "parameters: {pid.kp: [0, 1]}\ncost: {type: iae, signals: [rec.e], exclude: "
    with pytest.raises(DiagramError, match="exclude: expected a list"):
        load_spec(head + "3}\n", text=True)
    with pytest.raises(DiagramError, match="exclude time"):
        load_spec(head + "[abc]}\n", text=True)


def test_profiles_polish_and_flat_iteration_on_analytic_functions():
    from benchmarks.exo_pso_study import flat_from, polish, profiles
    centre = np.array([0.3, 2.0, -1.0])
    low, high = np.array([0.0, 0.0, -1.0]), np.array([1.0, 4.0, 1.0])
    calls = []

    def bowl(X):                                    # minimum at centre (the last one on a bound)
        calls.append(len(X))
        return np.sum((X - centre) ** 2, axis=1)

    xs, cs = profiles(bowl, np.array([0.5, 1.0, 0.0]), low, high, 11)
    assert calls == [11, 11, 11]                    # one batch per parameter
    assert np.allclose(xs[:, [0, -1]], np.c_[low, high])
    assert np.allclose(xs[np.arange(3), cs.argmin(axis=1)], [0.3, 2.0, -1.0])
    # the polish walks from a corner to the bowl's centre (grid spacing 0.1 / 0.4 / 0.2, then finer)
    calls.clear()
    x0 = np.array([1.0, 4.0, 1.0])
    x, cost, evals = polish(bowl, x0, float(np.sum((x0 - centre) ** 2)), low, high, 11, 3)
    assert np.allclose(x, centre, atol=1e-12) and cost == pytest.approx(0.0, abs=1e-20)
    assert evals == sum(calls) and set(calls) == {11}
    # history of a best cost: within 0.1 % of the final value from the 4th entry on
    assert flat_from([10.0, 2.0, 1.01, 1.0009, 1.0005, 1.0]) == 4
    assert flat_from([1.0, 1.0]) == 1


# ----------------------------------------------------------------------------- system
@pytest.fixture(scope="module")
def short():
    """The floor-free spec on the shortened diagram, an evaluator and a full run of a few gain sets."""
    from benchmarks.exo_pso_study import study_spec
    spec, params = study_spec(SHORT)
    assert spec.cost[2].exclude == (0.0, 10.0)
    # the shipped spec's t_dist = 300 s lies outside the shortened run: refused, naming it
    with pytest.raises(DiagramError, match="exclude time 300 s lies outside"):
        SwarmEvaluator(EvaluationSetup.create("exo_cascade", replace(load_spec(SPEC), overrides=SHORT)))
    ev = SwarmEvaluator(EvaluationSetup.create("exo_cascade", spec))
    low = np.array([p.low for p in spec.parameters])
    high = np.array([p.high for p in spec.parameters])
    X = np.vstack([TABLE_4_1, low + (high - low) * np.random.default_rng(2).random((5, 9))])
    res = ev.simulate(X, full=True)
    return SimpleNamespace(spec=spec, params=params, ev=ev, X=X, res=res, low=low, high=high)


def own_fitnesses(res, t_dist):
    """Eq. (3.88) and the floor-free fitness written out here: (eq388, free, jump samples)."""
    t = res.time
    k_d = int(np.nonzero(np.isclose(t, t_dist, rtol=0, atol=1e-9))[0][0])
    mean = {k: np.abs(res.signal(f"rec.{k}_ref") - res.signal(f"rec.{k}")).mean(axis=0).sum(axis=-1)
            for k in ("pos", "vel", "acc")}
    acc = np.abs(res.signal("rec.acc_ref") - res.signal("rec.acc"))
    rest = np.delete(acc, [0, k_d], axis=0).mean(axis=0).sum(axis=-1)
    return mean["pos"] + mean["vel"] + mean["acc"], mean["pos"] + mean["vel"] + rest, k_d


@needs_exo
def test_floor_free_cost_is_eq_3_88_without_the_two_gain_independent_samples(short):
    res, p = short.res, short.params
    eq388, free, k_d = own_fitnesses(res, SHORT["t_dist"])
    assert np.allclose(short.ev(short.X), free, rtol=1e-12, atol=0)
    acc_err = res.signal("rec.acc_ref") - res.signal("rec.acc")
    # t = 0: the same for every gain set (a function of the initial motor states)
    assert np.ptp(acc_err[0], axis=0).max() == 0.0
    # t_dist: the error jumps by T/Jm on the disturbed joints in that very sample
    jm = float(p["Jm"])
    jump = acc_err[k_d] - acc_err[k_d - 1]
    assert np.allclose(jump, [0.0, float(p["T_upper"]) / jm, float(p["T_fore"]) / jm], rtol=0, atol=1e-6)
    # the two samples are ~all of eq. (3.88) with the Table 4.1 gains (member 0)
    removed = (np.abs(acc_err[0]).sum(-1) + np.abs(acc_err[k_d]).sum(-1)) / len(res.time)
    assert removed[0] / eq388[0] > 0.9
    assert np.all(free < eq388 - 0.9 * removed)


@needs_exo
def test_floor_free_cost_tells_gains_apart_where_eq_3_88_hardly_does(short):
    eq388, free, _k = own_fitnesses(short.res, SHORT["t_dist"])
    assert eq388.max() / eq388.min() < 1.2         # the floor dominates every gain set
    assert free.max() / free.min() > 3.0


@needs_exo
def test_quick_pso_beats_table_4_1_and_the_section_reports_it(short, tmp_path):
    import json
    from benchmarks.exo_pso_study import pso_section
    section = pso_section(tmp_path, True, overrides=SHORT)
    assert isinstance(section, ReportSection) and len(section.figures) == 5
    gains = section.tables[2]
    assert [row[2] for row in gains.rows] == [f"{v:.4f}" for v in TABLE_4_1]
    data = json.loads((tmp_path / "pso_study.json").read_text())
    best = np.array(list(data["best"].values()))
    hist = np.array(data["history"]["best_cost"])
    assert len(hist) == 4 and np.all(np.diff(hist) <= 0)
    assert data["best_cost"] == pytest.approx(data["best_cost_rerun"], rel=1e-12)
    _eq, free, _k = own_fitnesses(short.res, SHORT["t_dist"])
    assert data["table_4_1_cost"] == pytest.approx(free[0], rel=1e-12)    # member 0: Table 4.1
    assert data["best_cost"] < free[0]                                    # even a 6 x 4 PSO beats it
    pol = data["polished"]                  # the polish never loses, and its cost is its own
    assert pol["cost"] <= data["best_cost"] and pol["cost"] == pytest.approx(pol["cost_rerun"], rel=1e-12)
    assert np.all((best >= short.low) & (best <= short.high))
    # the gains flagged at a bound are the ones on a bound
    low, high = [p.low for p in load_spec(SPEC).parameters], [p.high for p in load_spec(SPEC).parameters]
    on = {n for n, b, lo, hi in zip(data["best"], best, low, high) if b in (lo, hi)}
    assert {a["gain"] for a in data["at_bounds"]} == on
    assert json.loads((tmp_path / "pso_floorfree.json").read_text())["iterations"] == 4
    import matplotlib.pyplot as plt
    plt.close("all")
