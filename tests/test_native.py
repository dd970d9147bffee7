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

from conftest import run_both_engines as both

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


def test_auto_chooses_native_only_when_every_block_has_c():
    assert compile(bldc()).engine == "native"
    assert compile(load_diagram(find_diagram("motor_pid"))).engine == "native"  # test_native_linear.py
    exo = compile(load_diagram(find_diagram("exo_pid")))
    assert exo.engine == "python" and "block 'traj' (source.cubic) has no C implementation" in exo.engine_reason
    with pytest.raises(DiagramError, match="engine 'native' is not possible.*has no C"):
        compile(load_diagram(find_diagram("exo_pid")), engine="native")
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
