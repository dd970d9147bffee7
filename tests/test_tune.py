"""PSO (thesis eqs. 3.79-3.80, Table 3.5), the DE alternative and tuning specs."""

from __future__ import annotations

import numpy as np
import pytest

from simwire.errors import DiagramError
from simwire.tune import PSO, differential_evolution, load_spec
from simwire.tune.spec import PSO_DEFAULTS


def sphere(X):
    return np.sum(X ** 2, axis=1)


def rosenbrock(X):
    return np.sum(100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1.0 - X[:, :-1]) ** 2, axis=1)


# ----------------------------------------------------------------------------- PSO
def test_defaults_are_the_thesis_table_3_5():
    assert PSO_DEFAULTS["particles"] == 25 and PSO_DEFAULTS["iterations"] == 625
    assert (PSO_DEFAULTS["c1"], PSO_DEFAULTS["c2"], PSO_DEFAULTS["inertia"]) == (1.0, 2.0, 0.5)
    pso = PSO([0.0], [1.0])
    assert (pso.n, pso.iterations, pso.c1, pso.c2, pso.inertia) == (25, 625, 1.0, 2.0, 0.5)


@pytest.mark.parametrize("d", [2, 5, 9])
def test_sphere_converges_with_the_thesis_parameters(d):
    result = PSO(-5 * np.ones(d), 5 * np.ones(d), seed=1).minimize(sphere)
    assert result.cost < 1e-20                      # analytic minimum 0 at the origin
    assert np.max(np.abs(result.x)) < 1e-10
    assert result.evaluations == 25 * 625 and result.iterations == 625
    assert np.all(np.diff(result.history_cost) <= 0)  # the best never gets worse


@pytest.mark.parametrize("d, tol", [(2, 1e-6), (3, 0.05)])
def test_rosenbrock_converges(d, tol):
    result = PSO(-2 * np.ones(d), 2 * np.ones(d), seed=0).minimize(rosenbrock)
    assert np.max(np.abs(result.x - 1.0)) < tol     # analytic minimum at (1, ..., 1)
    assert result.cost < 1e-3


def test_one_update_matches_eqs_3_79_and_3_80_with_fixed_random_numbers():
    rng = np.random.default_rng(42)
    n, d = 6, 4
    low, high = -100 * np.ones(d), 100 * np.ones(d)   # wide: no bound is touched
    x, v = rng.uniform(-1, 1, (n, d)), rng.uniform(-1, 1, (n, d))
    pbest, gbest = rng.uniform(-1, 1, (n, d)), rng.uniform(-1, 1, d)
    r1, r2 = rng.random((n, d)), rng.random((n, d))
    pso = PSO(low, high, particles=n)
    pso.x, pso.v, pso.pbest, pso.gbest = x.copy(), v.copy(), pbest.copy(), gbest.copy()
    pso.move(r1, r2)
    w, c1, c2 = 0.5, 1.0, 2.0
    expected_v = np.empty((n, d))
    for i in range(n):          # eq. (3.79) written out per particle and dimension
        for j in range(d):
            expected_v[i, j] = (w * v[i, j] + c1 * r1[i, j] * (pbest[i, j] - x[i, j])
                                + c2 * r2[i, j] * (gbest[j] - x[i, j]))
    assert np.allclose(pso.v, expected_v, rtol=0, atol=1e-15)
    assert np.allclose(pso.x, x + expected_v, rtol=0, atol=1e-15)   # eq. (3.80)


def test_a_full_iteration_follows_the_documented_random_stream():
    """Seeded draws in the documented order: X0, V0, then r1, r2 per iteration."""
    low, high = np.array([-3.0, 0.0]), np.array([3.0, 10.0])
    seen = []

    def f(X):
        seen.append(X.copy())
        return (X[:, 0] - 1) ** 2 + (X[:, 1] - 4) ** 2

    PSO(low, high, particles=5, iterations=2, seed=7).minimize(f)
    rng = np.random.default_rng(7)
    span = high - low
    x0 = low + span * rng.random((5, 2))
    v0 = span * (2 * rng.random((5, 2)) - 1)
    cost = (x0[:, 0] - 1) ** 2 + (x0[:, 1] - 4) ** 2
    gbest = x0[np.argmin(cost)]
    r1, r2 = rng.random((5, 2)), rng.random((5, 2))
    x1 = np.clip(x0 + 0.5 * v0 + 1.0 * r1 * (x0 - x0) + 2.0 * r2 * (gbest - x0), low, high)
    assert np.array_equal(seen[0], x0)
    assert np.allclose(seen[1], x1, rtol=0, atol=1e-14)


def test_bounds_clip_positions_and_stop_that_velocity():
    pso = PSO([0.0, 0.0], [1.0, 1.0], particles=1)
    pso.x, pso.v = np.array([[0.9, 0.5]]), np.array([[0.4, 0.1]])
    pso.pbest, pso.gbest = pso.x.copy(), pso.x[0].copy()
    pso.move(np.zeros((1, 2)), np.zeros((1, 2)))      # only inertia: v = 0.5 * [0.4, 0.1]
    assert np.allclose(pso.x, [[1.0, 0.55]]) and np.allclose(pso.v, [[0.0, 0.05]])


def test_velocity_clamp_limits_the_step_to_a_fraction_of_the_range():
    pso = PSO([0.0], [10.0], particles=1, velocity_clamp=0.1)
    pso.x, pso.v = np.array([[5.0]]), np.array([[0.0]])
    pso.pbest, pso.gbest = np.array([[5.0]]), np.array([9.0])
    pso.move(np.zeros((1, 1)), np.ones((1, 1)))       # unclamped: 2 * (9 - 5) = 8
    assert pso.v[0, 0] == pytest.approx(1.0) and pso.x[0, 0] == pytest.approx(6.0)


def test_same_seed_same_run_and_nonfinite_costs_never_win():
    def f(X):
        c = sphere(X)
        c[0] = np.nan                                  # particle 0 always "diverges"
        return c
    a = PSO(-1 * np.ones(3), np.ones(3), particles=8, iterations=30, seed=3).minimize(f)
    b = PSO(-1 * np.ones(3), np.ones(3), particles=8, iterations=30, seed=3).minimize(f)
    assert np.array_equal(a.history_x, b.history_x) and np.isfinite(a.cost)


# ----------------------------------------------------------------------------- DE
@pytest.mark.parametrize("d", [2, 3])
def test_differential_evolution_finds_the_rosenbrock_minimum(d):
    calls = []

    def f(X):
        calls.append(len(X))
        return rosenbrock(X)

    result = differential_evolution(f, -2 * np.ones(d), 2 * np.ones(d), particles=20, iterations=300, seed=1)
    assert np.max(np.abs(result.x - 1.0)) < 1e-6 and result.cost < 1e-10
    assert set(calls) == {20}                         # every generation is one batch of the population
    assert result.evaluations == 20 * len(calls)


# ----------------------------------------------------------------------------- specs
SPEC = """\
parameters:
  pid.kp: [0, 50]
  pid.ki: {low: 0, high: 2*50}
cost: {type: iae, signals: [rec.reference - rec.angle]}
"""


def test_spec_reads_bounds_defaults_and_signals():
    spec = load_spec(SPEC, text=True)
    assert [(p.key, p.low, p.high) for p in spec.parameters] == [("pid.kp", 0, 50), ("pid.ki", 0, 100)]
    assert spec.optimizer == "pso" and spec.options["particles"] == 25 and spec.options["iterations"] == 625
    (term,) = spec.cost
    assert term.kind == "iae" and term.signals[0].plus == "rec.reference" and term.signals[0].minus == "rec.angle"


def test_thesis_fitness_expands_to_mean_abs_terms():
    spec = load_spec("parameters: {c.k: [0, 1]}\n"
                     "cost: {type: thesis_fitness, position: [rec.ep], velocity: [rec.ev], acceleration: [rec.ea]}\n",
                     text=True)
    assert [(t.kind, t.label, t.signals[0].plus) for t in spec.cost] == [
        ("mean_abs", "position", "rec.ep"), ("mean_abs", "velocity", "rec.ev"), ("mean_abs", "acceleration", "rec.ea")]


@pytest.mark.parametrize("text, line, words", [
    ("parameters: {pid.kp: [0, 1]}\ncost: {type: iae, signals: [rec.e]}\nswarm: 3\n", 3, "unknown key 'swarm'"),
    ("parameters:\n  pid.kp: [0, 1]\n  pid.kd: [2, 1]\ncost: {type: iae, signals: [rec.e]}\n", 3,
     "lower bound 2 must be below"),
    ("parameters:\n  pid.kp: [0]\ncost: {type: iae, signals: [rec.e]}\n", 2, "expected bounds [low, high]"),
    ("parameters: {pid.kp: [0, 1]}\ncost: {type: iae, signals: [rec.e]}\noptions:\n  c1: -1\n", 4, "option 'c1'"),
    ("parameters: {pid.kp: [0, 1]}\ncost:\n  type: iae\n  signals: [rec.e]\n  extra: 1\n", 5, "unknown key 'extra'"),
    ("parameters: {pid.kp: [0, 1]}\ncost: {type: iea, signals: [rec.e]}\n", 2, "unknown cost type 'iea'"),
    ("parameters:\n  pid.kp: [0, 1]\n  pid.kp: [0, 2]\ncost: {type: iae, signals: [rec.e]}\n", 3,
     "'pid.kp' is given twice"),
    ("parameters: {pid.kp: [0, inf]}\ncost: {type: iae, signals: [rec.e]}\n", 1, "must be finite"),
    ("parameters: {pid.kp: [0, 1]}\ncost:\n  type: iae\n  signals:\n    - rec.e\n    - not a name\n", 6,
     "not a recorded signal name"),
])
def test_spec_errors_name_file_and_line(tmp_path, text, line, words):
    path = tmp_path / "tune.yaml"
    path.write_text(text)
    with pytest.raises(DiagramError) as info:
        load_spec(path)
    message = str(info.value)
    assert f"{path}:{line}" in message and words in message


def test_optimizer_switch_keeps_shared_options():
    spec = load_spec(SPEC + "options: {particles: 12, c1: 1.5, seed: 4}\n", text=True)
    de = spec.with_optimizer("de", iterations=7)
    assert de.optimizer == "de" and de.options["particles"] == 12 and de.options["seed"] == 4
    assert de.options["iterations"] == 7 and "c1" not in de.options
