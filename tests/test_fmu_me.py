"""FMU import, model exchange (FMI 2.0 and 3.0): the FMU's states integrated by simwire.

The FMU (tests/fmu_fixtures.py, ``FMUFactory.model_exchange``) is the linear ODE
``y' = -a*y + b*u, w' = y`` with a state event (``crossed`` follows ``y > level``) and a
time event (at ``t_event`` y jumps by ``jump``), so every expected value is a formula.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simwire.compiler import Batch
from simwire.errors import DiagramError

from conftest import compile_spec
from fmu_fixtures import calls, fmu_log, fmus  # noqa: F401 - pytest fixtures

VERSIONS = [2, 3]


def _spec(fmu, stop=1.0, step=0.1, solver="rk4", start=None, extra=None, connect=(), **block):
    blocks = {"u": {"type": "source.step", "time": 0.0, "final": 1.0},
              "me": {"type": "fmu", "path": str(fmu), **({"start": start} if start else {}), **block},
              "rec": {"type": "sink.recorder"}, **(extra or {})}
    return {"name": "me_test", "time": {"stop": stop, "step": step, "solver": solver},
            "blocks": blocks,
            "connect": ["u.out -> me.u", "me.y -> rec.y", "me.w -> rec.w", "me.crossed -> rec.crossed",
                        "me.jumped -> rec.jumped", *connect]}


def _run(tmp_path, fmu, **kw):
    model = compile_spec(tmp_path, _spec(fmu, **kw))
    return model, model.run()


def _exact(t, a=1.0, b=1.0):
    """y and w of the ODE for u = 1 from t = 0, y(0) = w(0) = 0."""
    y = b / a * (1 - np.exp(-a * t))
    return y, b / a * (t - (1 - np.exp(-a * t)) / a)


def _col(result, name, member=0):
    return result.signal(name)[:, member, 0]


# ----------------------------------------------------------------------------- solution
@pytest.mark.parametrize("version", VERSIONS)
def test_a_step_response_matches_the_analytic_solution(tmp_path, fmus, version):
    model, res = _run(tmp_path, fmus.model_exchange(version), step=0.01)
    blk = model.graph.blocks["me"]
    assert blk.kind == "continuous" and blk.interface == "model-exchange" and blk.n_states == 2
    y, w = _exact(np.asarray(res.time))
    np.testing.assert_allclose(_col(res, "rec.y"), y, atol=1e-9)
    np.testing.assert_allclose(_col(res, "rec.w"), w, atol=1e-9)


@pytest.mark.parametrize("solver, order", [("euler", 1), ("heun", 2), ("rk4", 4)])
def test_the_error_shrinks_with_the_order_of_the_solver(tmp_path, fmus, solver, order):
    errors = []
    for h in (0.1, 0.05):
        _model, res = _run(tmp_path, fmus.model_exchange(2), step=h, solver=solver)
        errors.append(abs(_col(res, "rec.y")[-1] - _exact(1.0)[0]))
    assert math.log2(errors[0] / errors[1]) == pytest.approx(order, abs=0.25)


@pytest.mark.parametrize("version", VERSIONS)
def test_it_agrees_with_the_same_ode_as_a_native_state_space_block(tmp_path, fmus, version):
    a, b = 2.0, 3.0
    ss = {"ss": {"type": "linear.ss", "A": [[-a, 0.0], [1.0, 0.0]], "B": [[b], [0.0]],
                 "C": [[1.0, 0.0], [0.0, 1.0]]}}
    spec = _spec(fmus.model_exchange(version), step=0.05, start={"a": a, "b": b}, extra=ss,
                 connect=["u.out -> ss.in", "ss.out -> rec.ss"])
    spec["blocks"]["u"] = {"type": "source.step", "time": 0.5, "final": 1.0}  # a step on the grid
    res = compile_spec(tmp_path, spec, fuse=False).run()
    native = res.signal("rec.ss")[:, 0, :]
    np.testing.assert_allclose(_col(res, "rec.y"), native[:, 0], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(_col(res, "rec.w"), native[:, 1], rtol=1e-13, atol=1e-15)
    assert np.max(native[:, 0]) > 0.5  # the step did arrive


# ----------------------------------------------------------------------------- interface
def test_the_interface_is_chosen_and_a_missing_one_is_a_clear_error(tmp_path, fmus):
    both = fmus.model_exchange(2, cosim=True)
    default = compile_spec(tmp_path, _spec(both)).graph.blocks["me"]
    assert default.interface == "co-simulation" and default.kind == "cosim"  # the default
    chosen = compile_spec(tmp_path, _spec(both, interface="model-exchange")).graph.blocks["me"]
    assert chosen.interface == "model-exchange" and chosen.kind == "continuous"
    only_me = compile_spec(tmp_path, _spec(fmus.model_exchange(3))).graph.blocks["me"]
    assert only_me.interface == "model-exchange"  # the only one it has
    with pytest.raises(DiagramError) as info:
        compile_spec(tmp_path, _spec(fmus.model_exchange(2), interface="co-simulation"))
    text = str(info.value)
    assert "block 'me'" in text and "decay2.fmu" in text and "has no co-simulation interface" in text
    assert "(it has only model exchange); use interface: model-exchange" in text
    lag = {"name": "cs", "time": {"stop": 1.0, "step": 0.1}, "connect": [],
           "blocks": {"lag": {"type": "fmu", "path": str(fmus.lag(2)), "interface": "model-exchange"}}}
    with pytest.raises(DiagramError, match=r"has no model-exchange interface \(it has only co-simulation\); use interface: co-sim"):
        compile_spec(tmp_path, lag)
    with pytest.raises(DiagramError, match="expected one of co-simulation, model-exchange"):
        compile_spec(tmp_path, _spec(both, interface="me"))


def test_engine_auto_runs_python_and_names_the_block(tmp_path, fmus):
    model = compile_spec(tmp_path, _spec(fmus.model_exchange(2)))
    assert model.engine == "python"
    assert "block 'me' (fmu) is a model-exchange FMU" in model.engine_reason
    with pytest.raises(DiagramError, match="engine 'native' is not possible: block 'me'"):
        compile_spec(tmp_path, _spec(fmus.model_exchange(2)), engine="native")


# ----------------------------------------------------------------------------- batch
@pytest.mark.parametrize("version", VERSIONS)
def test_a_batch_runs_one_instance_per_member_with_its_own_parameters(tmp_path, fmus, fmu_log, version):
    a = [0.5, 1.0, 4.0]
    batch = Batch(size=3, values={"me.start.a": a})
    model = compile_spec(tmp_path, _spec(fmus.model_exchange(version), step=0.01), batch=batch)
    res = model.run()
    y = res.signal("rec.y")[:, :, 0]
    for b, ab in enumerate(a):
        np.testing.assert_allclose(y[:, b], _exact(np.asarray(res.time), a=ab)[0], atol=1e-8)
    made = [name for event, name in calls(fmu_log) if event == "instantiate"]
    assert made == ["me[0]", "me[1]", "me[2]"]


# ----------------------------------------------------------------------------- events
@pytest.mark.parametrize("version", VERSIONS)
def test_a_time_event_takes_effect_at_the_end_of_its_step(tmp_path, fmus, version):
    model, res = _run(tmp_path, fmus.model_exchange(version), start={"t_event": 0.25, "jump": 1.0})
    t, y, jumped = np.asarray(res.time), _col(res, "rec.y"), _col(res, "rec.jumped")
    assert list(jumped) == [0, 0, 0] + [1] * 8  # the event at 0.25 lands at t = 0.3
    before = _exact(t)[0]
    np.testing.assert_allclose(y[:3], before[:3], atol=1e-6)
    assert y[3] == pytest.approx(before[3] + 1.0, abs=1e-6)  # the step to 0.3 ran before it
    after = 1.0 + (before[3] + 1.0 - 1.0) * np.exp(-(t[3:] - t[3]))
    np.testing.assert_allclose(y[3:], after, atol=1e-6)
    assert [(round(te, 12), b, why) for te, b, why in model.graph.blocks["me"].events] == [(0.3, 0, "time")]


def test_a_time_event_on_the_grid_takes_effect_at_its_own_time(tmp_path, fmus):
    _model, res = _run(tmp_path, fmus.model_exchange(2), start={"t_event": 0.5, "jump": 1.0})
    assert list(_col(res, "rec.jumped")) == [0] * 5 + [1] * 6


@pytest.mark.parametrize("version", VERSIONS)
def test_a_state_event_takes_effect_at_the_end_of_the_step_that_crosses(tmp_path, fmus, version):
    model, res = _run(tmp_path, fmus.model_exchange(version))  # y crosses 0.5 at ln 2 = 0.693
    assert list(_col(res, "rec.crossed")) == [0] * 7 + [1] * 4
    events = model.graph.blocks["me"].events
    assert len(events) == 1 and events[0][0] == pytest.approx(0.7) and events[0][2] == "state"
    np.testing.assert_allclose(_col(res, "rec.y"), _exact(np.asarray(res.time))[0], atol=1e-6)


def test_every_step_completes_and_a_second_run_starts_afresh(tmp_path, fmus, fmu_log):
    model = compile_spec(tmp_path, _spec(fmus.model_exchange(2), start={"t_event": 0.25, "jump": 1.0}))
    first = model.run()
    assert [e for e, _n in calls(fmu_log)].count("completed") == 10  # one per step
    second = model.run()
    np.testing.assert_array_equal(_col(first, "rec.y"), _col(second, "rec.y"))
    assert [e for e, _n in calls(fmu_log)].count("reset") == 1
    blk = model.graph.blocks["me"]
    blk.stop()
    assert [e for e, _n in calls(fmu_log)][-1] == "free"


def test_isolate_and_step_multiple_are_refused_for_model_exchange(tmp_path, fmus):
    with pytest.raises(DiagramError, match="model-exchange FMU cannot run in a worker process"):
        compile_spec(tmp_path, _spec(fmus.model_exchange(2), isolate=True))
    with pytest.raises(DiagramError, match="step_multiple: a model-exchange FMU has no communication step"):
        compile_spec(tmp_path, _spec(fmus.model_exchange(2), step_multiple=2))
    from simwire.fmus.isolated import isolate_fmus
    with pytest.raises(DiagramError, match="--isolate-fmus: FMU 'decay2.fmu' is used through model exchange"):
        isolate_fmus(compile_spec(tmp_path, _spec(fmus.model_exchange(2))))


@pytest.mark.parametrize("version", VERSIONS)
def test_in_a_feedback_loop_its_outputs_are_evaluated_at_every_stage(tmp_path, fmus, version):
    # u = 1 - k*y: the FMU's output feeds its own input, so the stages evaluate it too;
    # the same loop around a native state-space block gives the same trajectory
    a, k = 1.0, 3.0
    extra = {"e": {"type": "math.sum", "signs": "+-"}, "g": {"type": "math.gain", "k": k},
             "ss": {"type": "linear.ss", "A": [[-a, 0.0], [1.0, 0.0]], "B": [[1.0], [0.0]],
                    "C": [[1.0, 0.0]]},
             "e2": {"type": "math.sum", "signs": "+-"}, "g2": {"type": "math.gain", "k": k}}
    spec = _spec(fmus.model_exchange(version), step=0.05, extra=extra,
                 connect=["me.y -> g.in", "g.out -> e.in2", "u.out -> e2.in1", "ss.out -> g2.in",
                          "g2.out -> e2.in2", "e2.out -> ss.in", "ss.out -> rec.ss"])
    spec["connect"][0] = "e.out -> me.u"
    spec["connect"].append("u.out -> e.in1")
    res = compile_spec(tmp_path, spec, fuse=False).run()
    t, y = np.asarray(res.time), _col(res, "rec.y")
    np.testing.assert_allclose(y, (1 - np.exp(-(a + k) * t)) / (a + k), atol=1e-5)  # rk4, h*(a+k) = 0.2
    np.testing.assert_allclose(y, _col(res, "rec.ss"), rtol=1e-13, atol=1e-15)


def test_a_run_starting_later_initializes_there(tmp_path, fmus):
    spec = _spec(fmus.model_exchange(2), start={"t_event": 1.25, "jump": 1.0})
    spec["time"].update(start=1.0, stop=2.0)
    spec["blocks"]["u"]["time"] = 1.0
    model = compile_spec(tmp_path, spec)
    res = model.run()
    t = np.asarray(res.time)
    assert list(_col(res, "rec.jumped")) == [0, 0, 0] + [1] * 8  # the event at 1.25 lands at 1.3
    np.testing.assert_allclose(_col(res, "rec.y")[:3], _exact(t[:3] - 1.0)[0], atol=1e-6)


def test_a_failing_fmi_call_names_the_fmu_the_function_and_the_time(tmp_path, fmus):
    import re

    from fmu_fixtures import model_description_2, platform_dir, write_fmu

    from simwire.errors import FMUError
    # the lag's library declared as model exchange: its event functions are stubs that fail
    xml = re.sub(r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="Lag2"/>', model_description_2())
    lib = fmus.library(2)
    path = write_fmu(tmp_path / "lag_me.fmu", xml, {f"binaries/{platform_dir(2)}/{lib.name}": lib})
    spec = {"name": "bad", "time": {"stop": 0.5, "step": 0.1}, "connect": ["me.y -> rec.y"],
            "blocks": {"me": {"type": "fmu", "path": str(path)}, "rec": {"type": "sink.recorder"}}}
    with pytest.raises(FMUError) as info:
        compile_spec(tmp_path, spec).run()
    text = str(info.value)
    assert "lag_me.fmu" in text and "fmi2NewDiscreteStates" in text and "status 3" in text
    assert "block 'me'" in text and info.value.time == 0.0
