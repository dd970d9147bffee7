"""Tuning against simulations: batched swarm = single runs, the thesis fitness, distribution."""

from __future__ import annotations

import numpy as np
import pytest

import simwire
from simwire.errors import DiagramError
from simwire.tune import EvaluationSetup, SwarmEvaluator, load_spec, tune

from conftest import write_diagram

STOP = 0.3
MOTOR_SPEC = f"""\
parameters:
  pid.kp: [0, 50]
  pid.ki: [0, 100]
  pid.kd: [0, 2]
options: {{particles: 6, iterations: 4, seed: 11}}
cost: {{type: iae, signals: [rec.reference - rec.angle]}}
set: {{time.stop: {STOP}}}
"""


def spec_file(tmp_path, text, name="tune.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def evaluator(tmp_path, text=MOTOR_SPEC, diagram="motor_pid"):
    return SwarmEvaluator(EvaluationSetup.create(diagram, load_spec(spec_file(tmp_path, text))))


def trapezoid_iae(t, e):
    a = np.abs(e)
    return float(np.sum(0.5 * (a[1:] + a[:-1]) * np.diff(t)))


def test_swarm_of_25_as_one_batch_equals_25_single_runs(tmp_path):
    ev = evaluator(tmp_path)
    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(0, 50, 25), rng.uniform(0, 100, 25), rng.uniform(0, 2, 25)])
    batched = ev(X)
    assert ev.simulations == 25 and ev.failures == 0
    singles = []
    for kp, ki, kd in X:   # plain single runs, IAE by the trapezoidal rule written here
        r = simwire.simulate("motor_pid", overrides={"pid.kp": kp, "pid.ki": ki, "pid.kd": kd, "time.stop": STOP})
        singles.append(trapezoid_iae(r.time, r["rec.reference"] - r["rec.angle"]))
    assert np.max(np.abs(batched - np.array(singles))) < 1e-10
    assert np.ptp(batched) > 0.01     # the members really differ


def test_any_split_of_the_population_gives_identical_costs(tmp_path):
    ev = evaluator(tmp_path)
    X = np.column_stack([np.linspace(1, 40, 9), np.linspace(0, 90, 9), np.linspace(0.1, 1.9, 9)])
    whole = ev(X)
    assert np.array_equal(whole, np.concatenate([ev(X[:4]), ev(X[4:7]), ev(X[7:])]))


def test_failing_and_nonfinite_members_get_the_penalty_alone(tmp_path):
    diagram = write_diagram(tmp_path, {
        "name": "ramp", "time": {"stop": 2, "step": 0.01},
        "blocks": {"one": {"type": "source.constant", "value": 1}, "g": {"type": "math.gain", "k": 1},
                   "int": {"type": "linear.integrator"}, "rec": {"type": "sink.recorder"}},
        "connect": ["one.out -> g.in", "g.out -> int.in", "int.out -> rec.y"]})
    ev = evaluator(tmp_path, "parameters: {g.k: [0, 10]}\ncost: {type: mean_abs, signals: [rec.y]}\npenalty: 777\n",
                   diagram=str(diagram))
    costs = ev(np.array([[1.0], [1e308], [3.0]]))   # k = 1e308 overflows to inf
    t = np.arange(201) * 0.01
    assert costs[1] == 777 and ev.failures == 1
    assert costs[0] == pytest.approx(np.mean(t), rel=1e-12) and costs[2] == pytest.approx(3 * np.mean(t), rel=1e-12)


def test_member_rejected_by_its_block_gets_the_penalty(tmp_path):
    ev = evaluator(tmp_path, MOTOR_SPEC.replace("  pid.kd: [0, 2]\n", "  pid.N: [1, 2000]\n"))
    costs = ev(np.array([[9.5, 55.3, 1000.0], [9.5, 55.3, -5.0], [12.0, 40.0, 500.0]]))  # N < 0 is invalid
    r = simwire.simulate("motor_pid", overrides={"pid.kp": 12.0, "pid.ki": 40.0, "pid.N": 500.0, "time.stop": STOP})
    assert costs[1] == 1e9 and ev.failures == 1
    assert costs[2] == pytest.approx(trapezoid_iae(r.time, r["rec.reference"] - r["rec.angle"]), abs=1e-10)


# ----------------------------------------------------------------------------- thesis fitness
FITNESS_DIAGRAM = {
    "name": "fitness", "time": {"stop": 2, "step": 1e-3},
    "blocks": {
        "ref": {"type": "source.sine", "amplitude": [0.3, 0.2, 0.1], "frequency": "2*pi"},
        "y": {"type": "source.constant", "value": [0.05, -0.1, 0.0]},
        "vel": {"type": "source.sine", "amplitude": [1, 2, 3], "frequency": "4*pi", "phase": 0.3},
        "acc": {"type": "source.constant", "value": [0.5, -0.25, 2]},
        "rec": {"type": "sink.recorder"}},
    "connect": ["ref.out -> rec.theta_ref", "y.out -> rec.theta", "vel.out -> rec.e_vel", "acc.out -> rec.e_acc"],
}
FITNESS_SPEC = """\
parameters:
  ref.amplitude[1]: [0, 1]
  acc.value[2]: [-3, 3]
cost:
  type: thesis_fitness
  position: [rec.theta_ref - rec.theta]
  velocity: [rec.e_vel]
  acceleration: [rec.e_acc]
"""


def test_thesis_fitness_equals_eq_3_88_computed_directly(tmp_path):
    diagram = write_diagram(tmp_path, FITNESS_DIAGRAM)
    ev = evaluator(tmp_path, FITNESS_SPEC, diagram=str(diagram))
    X = np.array([[0.2, 2.0], [0.7, -1.5]])
    costs = ev(X)
    t = np.arange(2001) * 1e-3
    for b, (a1, c2) in enumerate(X):
        # eq. (3.88): sum over joints of mean |ref - actual| of position, velocity, acceleration
        amp = np.array([0.3, a1, 0.1])
        theta_ref = amp * np.sin(2 * np.pi * t)[:, None]
        theta = np.array([0.05, -0.1, 0.0])
        e_vel = np.array([1, 2, 3]) * np.sin(4 * np.pi * t + 0.3)[:, None]
        e_acc = np.array([0.5, -0.25, c2])
        F = sum(np.mean(np.abs(theta_ref[:, j] - theta[j])) + np.mean(np.abs(e_vel[:, j])) + abs(e_acc[j])
                for j in range(3))
        assert costs[b] == pytest.approx(F, rel=1e-12)
    # and the velocity term against its analytic value 2A/pi over whole periods
    _result, terms = ev.breakdown(X)
    assert terms["velocity"][0] == pytest.approx(2 * (1 + 2 + 3) / np.pi, rel=2e-3)
    assert terms["acceleration"][1] == pytest.approx(0.5 + 0.25 + 1.5, rel=1e-12)


def test_thesis_fitness_with_a_time_window(tmp_path):
    diagram = write_diagram(tmp_path, FITNESS_DIAGRAM)
    spec = FITNESS_SPEC.replace("  acceleration: [rec.e_acc]\n", "  acceleration: [rec.e_acc]\n  window: [0.5, 1.0]\n")
    ev = evaluator(tmp_path, spec, diagram=str(diagram))
    _r, terms = ev.breakdown(np.array([[0.2, 2.0]]))
    t = np.arange(500, 1001) * 1e-3     # samples 0.5 s ... 1.0 s inclusive
    e_vel = np.array([1, 2, 3]) * np.sin(4 * np.pi * t + 0.3)[:, None]
    assert terms["velocity"][0] == pytest.approx(np.abs(e_vel).mean(axis=0).sum(), rel=1e-12)


@pytest.mark.parametrize("text, words", [
    (MOTOR_SPEC.replace("rec.reference - rec.angle", "rec.reference - rec.angel"), "'rec.angel' is not recorded"),
    (MOTOR_SPEC.replace("pid.kd", "pd.kd"), "no block 'pd'"),
    (MOTOR_SPEC.replace("pid.kd", "pid.kx"), "has no parameter 'kx'"),
    (MOTOR_SPEC.replace("pid.kd", "pid.kd[2]"), "index 2 is outside"),
])
def test_spec_against_diagram_errors_name_the_spec_line(tmp_path, text, words):
    path = spec_file(tmp_path, text)
    line = next(i for i, l in enumerate(text.splitlines(), 1) if ("rec.angel" in l or "pd.kd" in l
                                                                  or "pid.kx" in l or "kd[2]" in l))
    with pytest.raises(DiagramError) as info:
        SwarmEvaluator(EvaluationSetup.create("motor_pid", load_spec(path)))
    assert f"{path}:{line}" in str(info.value) and words in str(info.value)


# ----------------------------------------------------------------------------- distribution
@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    return tune("motor_pid", load_spec(spec_file(folder, MOTOR_SPEC))), folder


def test_in_process_run_is_consistent(in_process):
    result, _ = in_process
    assert result.opt.evaluations == 24 and result.opt.iterations == 4
    assert result.best_check == pytest.approx(result.opt.cost, abs=1e-12)   # best re-simulated alone
    assert result.opt.cost < result.initial_cost                          # better than the diagram's gains


def test_dask_local_cluster_gives_the_same_best_gains(in_process):
    distributed = pytest.importorskip("distributed")
    result, folder = in_process
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, host="127.0.0.1",
                                  protocol="tcp", dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        remote = tune("motor_pid", load_spec(spec_file(folder, MOTOR_SPEC)), client=client)
        assert len(client.nthreads()) == 2
    assert np.array_equal(remote.opt.x, result.opt.x)
    assert np.array_equal(remote.opt.history_cost, result.opt.history_cost)


def test_local_processes_give_the_same_best_gains(in_process):
    result, folder = in_process
    split = tune("motor_pid", load_spec(spec_file(folder, MOTOR_SPEC)), workers=2)
    assert np.array_equal(split.opt.x, result.opt.x) and split.workers == 2


def test_unreachable_scheduler_is_a_distributed_error(tmp_path):
    from simwire.tune import DaskEvaluator, DistributedError
    setup = EvaluationSetup.create("motor_pid", load_spec(spec_file(tmp_path, MOTOR_SPEC)))
    with pytest.raises(DistributedError, match="cannot reach the Dask scheduler"):
        DaskEvaluator(setup, scheduler="tcp://127.0.0.1:9", timeout=1)


def test_de_on_the_diagram_evaluates_one_batch_per_generation(tmp_path):
    result = tune("motor_pid", load_spec(spec_file(tmp_path, MOTOR_SPEC)), optimizer="de", iterations=3, particles=6)
    assert result.spec.optimizer == "de" and result.opt.evaluations == 18
    assert result.best_check == pytest.approx(result.opt.cost, abs=1e-12)


# ----------------------------------------------------------------------------- reuse
def test_reuse_between_runs_changes_no_cost(tmp_path):
    """Recording only the cost's signals, re-batching the compiled graph and memoizing
    time-only blocks give bit-identical costs to fresh compiles of the full diagram."""
    from simwire.tune.reuse import time_only_blocks
    spec = load_spec(spec_file(tmp_path, MOTOR_SPEC))
    setup = EvaluationSetup.create("motor_pid", spec)
    fast, plain = SwarmEvaluator(setup), SwarmEvaluator(setup, reuse=False)
    rng = np.random.default_rng(8)
    for size in (7, 3, 7, 1):      # the compiled graph is re-batched to other sizes too
        X = np.column_stack([rng.uniform(0, 50, size), rng.uniform(0, 100, size), rng.uniform(0, 2, size)])
        assert np.array_equal(fast(X), plain(X))
    model = fast.model(X)
    assert [name for name, *_ in model.recorded] == ["rec.reference", "rec.angle"]   # not voltage, current
    assert time_only_blocks(fast._graph) == {"ref"}            # the step source; never the tuned PID
    if model.engine == "python":
        assert len(fast.cache.memos["ref"]) > 0
    else:  # motor_pid's blocks have C: the native loop evaluates the source itself
        assert model.engine == "native" and not fast.cache.memos.get("ref")
