"""Tuning the exoskeleton's cascade PID (diagrams/exo_cascade.yaml), on a shortened run."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import simwire
from simwire.diagram import find_diagram
from simwire.tune import EvaluationSetup, SwarmEvaluator, load_spec

from conftest import REPO

SPEC = REPO / "benchmarks" / "tune_specs" / "exo_cascade.yaml"
SHORT = {"tf": 20, "t_dist": 10}      # 400 steps instead of 12,000; disturbance halfway
# Table 4.1 of the thesis (the PSO result), in the spec's order Kp1 Ki1 Kd1 Kp2 ... Kd3
TABLE_4_1 = [30.5720, 0.4875, 0.0979, 27.4306, 0.3887, 0.0, 4.5126, 1.7286, 0.0]

pytestmark = pytest.mark.skipif(not find_diagram("exo_cascade").is_file(), reason="exo_cascade.yaml not there")


@pytest.fixture(scope="module")
def evaluator():
    spec = replace(load_spec(SPEC), overrides=SHORT)
    return SwarmEvaluator(EvaluationSetup.create("exo_cascade", spec))


def eq_3_88(result):
    """Sum over the joints of mean |ref - actual| of position, velocity and acceleration."""
    total = 0.0
    for ref, actual in (("rec.pos_ref", "rec.pos"), ("rec.vel_ref", "rec.vel"), ("rec.acc_ref", "rec.acc")):
        e = result.signal(ref)[:, 0, :] - result.signal(actual)[:, 0, :]
        total += np.mean(np.abs(e), axis=0).sum()
    return total


def test_spec_tunes_the_nine_gains_of_table_4_1(evaluator):
    assert evaluator.spec.options["particles"] == 25 and evaluator.spec.options["iterations"] == 625
    assert len(evaluator.spec.parameters) == 9
    assert np.allclose(evaluator.initial, TABLE_4_1, rtol=0, atol=1e-12)   # the diagram's gains


def test_swarm_of_25_as_one_batch_equals_25_single_runs(evaluator):
    spec = evaluator.spec
    low = np.array([p.low for p in spec.parameters])
    high = np.array([p.high for p in spec.parameters])
    X = low + (high - low) * np.random.default_rng(3).random((25, 9))
    batched = evaluator(X)
    singles = []
    for row in X:
        gains = {p.key: float(v) for p, v in zip(spec.parameters, row)}
        singles.append(eq_3_88(simwire.simulate("exo_cascade", overrides={**gains, **SHORT})))
    assert np.max(np.abs(batched - np.array(singles))) < 1e-10
    assert np.ptp(batched) > 1e-4 and evaluator.failures == 0


def test_pso_tuned_cascade_beats_the_disturbed_trial_and_error_pid():
    """Sec. 4.3: under the same 2 N m / 1 N m disturbance the PSO cascade scores lower
    (eq. 3.88, computed here from the recorders) than the trial-and-error PID."""
    from simwire.tune import tune
    spec = replace(load_spec(SPEC), overrides=SHORT)
    found = tune("exo_cascade", spec, iterations=4, particles=6, seed=1)
    gains = dict(zip(found.names, map(float, found.opt.x)))
    cascade = eq_3_88(simwire.simulate("exo_cascade", overrides={**gains, **SHORT}))
    pid = simwire.simulate("exo_pid_disturbed", overrides=SHORT)
    pid_fitness = sum(np.abs(pid.signal(f"rec.{k}_error")[:, 0, :]).mean(axis=0).sum()
                      for k in ("pos", "vel", "acc"))
    assert cascade == pytest.approx(found.opt.cost, rel=1e-9)
    assert cascade < pid_fitness
