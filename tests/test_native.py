"""The native engine (runner/native.py): generated C of the whole step loop.

Expected values: the Python master on the same compiled diagram (the same arithmetic
operation for operation, so the two agree to rounding), for every solver, a batch of
perturbed plants, decimated recording and recorded states; the Python master's failure
time, block and kept rows for a run that diverges.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from simwire.cli import main
from simwire.compiler import Batch, compile
from simwire.diagram import find_diagram, load_diagram
from simwire.errors import DiagramError, NonFiniteError

from simwire.block import Block, Port

from conftest import run_both_engines as both, write_diagram

P = [3.473, 0.193, 0.242, 5.3, 1.1]


def bldc(stop=0.05, step=1e-4, **over):
    return load_diagram(find_diagram("bldc_adaptive"), overrides={"time.stop": stop, "time.step": step, **over})


def perturbed(n, seed=1):
    """Batched parameters of every block type with C: plant, motors, controller, trajectory."""
    rng = np.random.default_rng(seed)
    scale = lambda v: [list(np.array(v) * rng.normal(1, 0.1, len(v))) for _ in range(n)]  # noqa: E731
    return Batch(size=n, values={"plant.p": scale(P), "motors.R": scale([1.5587, 0.5587]),
                                 "ctrl.Kr": scale([4.0, 3.0]), "traj.amplitude": scale([0.01, 0.01])})


@pytest.mark.parametrize("solver", ["rk4", "heun", "euler"])
def test_native_equals_python_for_every_solver_and_a_batch(solver):
    py, nat = both(bldc(0.08, 5e-5), batch=perturbed(3), solver=solver,
                   run={"record_every": 7, "states": True})
    assert py.names == nat.names and np.array_equal(py.time, nat.time)
    for name in py.names:
        a, b = py[name], nat[name]
        assert a.shape == b.shape
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(a))), name
    # the members really differ (the batch parameters reached the C)
    q = nat["rec.q"]
    assert np.max(np.abs(q[-1, 0] - q[-1, 1])) > 1e-6


class NoC(Block):
    """Test block without C: a gain written in numpy only."""

    type_name = "test.no_c"
    inputs = (Port("in", None),)
    output_ports = (Port("out", None),)

    def outputs(self, t, x, u, p):
        return (2.0 * u[0],)


def test_a_block_without_c_is_named_and_auto_falls_back(tmp_path):
    spec = {"name": "no_c", "time": {"stop": 0.01, "step": 1e-3},
            "blocks": {"s": {"type": "source.sine"}, "g": {"type": "test.no_c"},
                       "i": {"type": "linear.integrator"}, "rec": {"type": "sink.recorder"}},
            "connect": ["s.out -> g.in", "g.out -> i.in", "i.out -> rec.y"]}
    path = write_diagram(tmp_path, spec)
    auto = compile(load_diagram(path))
    assert auto.engine == "python" and "block 'g' (test.no_c) has no C implementation" in auto.engine_reason
    with pytest.raises(DiagramError, match="engine 'native' is not possible: block 'g' .test.no_c. has no C"):
        compile(load_diagram(path), engine="native")
    assert main(["run", str(path), "--engine", "native", "-o", str(tmp_path / "out")]) == 2
    with pytest.raises(DiagramError, match="solver 'expm'"):
        compile(bldc(), engine="native", solver="expm")


def test_divergence_is_reported_like_the_python_master():
    """h = 2e-3 is beyond RK4's stability limit on the joint-2 current pole."""
    errors = []
    for engine in ("python", "native"):
        with pytest.raises(NonFiniteError) as info:
            compile(bldc(1.0, 2e-3), engine=engine).run()
        errors.append(info.value)
    py, nat = errors
    assert (nat.block, nat.time) == (py.block, py.time) and nat.block
    assert nat.result.time.shape == py.result.time.shape and len(nat.result.time) > 3
    # rounding differences grow with the divergence; they stay small up to the failure
    assert np.allclose(nat.result["rec.e"], py.result["rec.e"], rtol=1e-6, atol=0)
    assert nat.result.meta["status"] == "failed" and nat.result.meta["engine"] == "native"


def test_options_engine_and_unknown_options_are_checked(tmp_path):
    text = find_diagram("bldc_adaptive").read_text()
    for bad, message in (("options: {engine: turbo}", "options.engine: 'turbo' is not one of auto, python, native"),
                         ("options: {engin: native}", "unknown key 'options.engin'; did you mean engine?")):
        f = tmp_path / "d.yaml"
        f.write_text(text + bad + "\n")
        with pytest.raises(DiagramError) as info:
            load_diagram(f)
        assert message in str(info.value) and f"d.yaml:{text.count(chr(10)) + 1}" in str(info.value)
    f.write_text(text + "options: {engine: python}\n")
    assert compile(load_diagram(f, overrides={"time.stop": 0.01})).engine == "python"


def test_cli_engine_flag_is_recorded(tmp_path):
    for engine in ("python", "native"):
        out = tmp_path / engine
        assert main(["run", "bldc_adaptive", "--set", "time.stop=0.01", "--engine", engine, "-o", str(out), "-q"]) == 0
        assert json.loads((out / "meta.json").read_text())["engine"] == engine
    a = np.loadtxt(tmp_path / "python" / "results.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(tmp_path / "native" / "results.csv", delimiter=",", skiprows=1)
    assert a.shape == b.shape and np.allclose(a, b, rtol=1e-12, atol=1e-15)


def test_blocks_shared_by_a_batch_run_once_and_change_nothing():
    """exo_pid's trajectory and inverse dynamics are the same in every member: a batch
    computes them once per chunk; each member equals its run alone to the last bit."""
    over = {"time.stop": 0.5}
    kps = [20.0, 50.0, 80.0]
    model = compile(load_diagram(find_diagram("exo_pid"), over), batch=Batch(size=3, values={"pid.kp": kps}))
    batch = model.run()
    # the C the loop ran computes the member-independent blocks once (a times table):
    # the trajectory and the inverse dynamics it alone feeds
    emitter = model.native_emitter()
    assert {"traj", "arm"} <= set(emitter.shared_blocks())
    emitter.loop_source()
    assert emitter.time_rows > 0
    for b, kp in enumerate(kps):
        alone = compile(load_diagram(find_diagram("exo_pid"), {**over, "pid.kp": kp})).run()
        for name in alone.names:
            np.testing.assert_array_equal(batch[name][:, b], alone[name], err_msg=name)


def test_build_time_is_reported_apart_from_the_loop():
    model = compile(load_diagram(find_diagram("motor_pid"), {"time.stop": 0.05}))
    first, second = model.run().meta, model.run().meta
    for meta in (first, second):
        assert meta["engine"] == "native"
        assert meta["build_time_s"] + meta["loop_time_s"] == pytest.approx(meta["wall_time_s"])
    assert first["build_time_s"] > 0 and second["build_time_s"] < first["build_time_s"]


def test_without_a_compiler_auto_runs_python_and_says_why_once(tmp_path, monkeypatch, capsys):
    import simwire.cbuild as cbuild
    monkeypatch.setattr(cbuild.shutil, "which", lambda name: None)
    model = compile(load_diagram(find_diagram("motor_pid"), {"time.stop": 0.01}))
    assert model.engine == "python" and "no C compiler (cc or gcc; or set CC)" in model.engine_reason
    with pytest.raises(DiagramError, match="engine 'native' is not possible: no C compiler"):
        compile(load_diagram(find_diagram("motor_pid")), engine="native")
    assert main(["run", "motor_pid", "--set", "time.stop=0.01", "-q", "-o", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert err.count("running on the Python engine: no C compiler") == 1
    assert json.loads((tmp_path / "o" / "meta.json").read_text())["engine"] == "python"
