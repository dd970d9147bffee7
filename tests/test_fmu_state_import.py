"""Snapshots of models holding co-simulation FMUs: the stepping API through FMU state.

``ModelState.copy`` of a model with FMU blocks saves every instance's FMU state
(``fmi2GetFMUstate`` / ``fmi3GetFMUState``); advancing the copy later sets it back
(``fmi2SetFMUstate``), so a continuation repeats to the bit and equals the uninterrupted
run.  The FMUs are the C lag of tests/fmu_fixtures.py (its state a copy of the model's
struct, every state made and freed noted in the call log) and a lag exported by simwire's
own C back end.
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

from simwire.compiler import Batch
from simwire.errors import FMUError, SimwireError

from conftest import compile_spec, write_diagram
from fmu_fixtures import calls, fmu_log, fmus  # noqa: F401 - pytest fixtures

H = 0.01
N = 150


@pytest.fixture(autouse=True)
def _stop_units(monkeypatch):
    """Stop the units of every model a test compiles, also when it fails (else their
    instances, freed later, would write to the next test's call log)."""
    import conftest
    made = []
    compile_ = conftest.compile_spec

    def compile_and_keep(*args, **kwargs):
        made.append(compile_(*args, **kwargs))
        return made[-1]
    monkeypatch.setitem(globals(), "compile_spec", compile_and_keep)
    yield
    for model in made:
        model.stop_units()


def _spec(fmu_path, isolate=False, **lag):
    """A sine into the FMU lag (step_multiple 2: outputs held between its points), and a
    native continuous block after it, so both kinds of state are in the snapshot."""
    return {"name": "fmu_state", "time": {"stop": N * H, "step": H},
            "blocks": {"u": {"type": "source.sine", "amplitude": 1.5, "frequency": 7.0},
                       "lag": {"type": "fmu", "path": str(fmu_path), "step_multiple": 2,
                               "start": {"T": 0.3, "D": 0.5}, "isolate": isolate, **lag},
                       "plant": {"type": "linear.tf", "num": [1.0], "den": [0.2, 1.0]},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["u.out -> lag.u", "lag.y -> plant.in", "lag.yd -> rec.yd",
                        "lag.steps -> rec.steps", "plant.out -> rec.p"]}


def _trajectory(model, state, steps):
    """The recorded signals at the state and after each of ``steps`` single steps."""
    rows = [model.outputs(state)]
    for _ in range(steps):
        rows.append(model.outputs(model.advance(state, 1)))
    return {name: np.stack([row[name] for row in rows]) for name in rows[0]}


def _assert_same(a, b, start=0):
    """``a`` equals ``b`` from row ``start`` of ``b`` on, to the bit."""
    for name in a:
        np.testing.assert_array_equal(a[name], b[name][start:start + len(a[name])], err_msg=name)


def _states(log):
    """(FMU states made, freed) so far, from the fixture's call log."""
    events = [e for e, _name in calls(log)]
    return events.count("getstate"), events.count("freestate")


@pytest.mark.parametrize("version,isolate", [(2, False), (3, False), (2, True)])
def test_snapshot_restore_repeats_the_trajectory_to_the_bit(tmp_path, fmus, fmu_log, version, isolate):
    model = compile_spec(tmp_path, _spec(fmus.lag(version), isolate), engine="python")
    result = model.run()
    whole = _trajectory(model, model.start(), N)
    for name, data in whole.items():  # the uninterrupted stepping is run()'s
        np.testing.assert_array_equal(data, result.signal(name))
    state = model.advance(model.start(), 100)
    snapshot = state.copy()
    ahead = _trajectory(model, state, 50)
    again = _trajectory(model, snapshot, 50)  # the instances set back to step 100 first
    _assert_same(ahead, whole, 100)
    _assert_same(again, whole, 100)
    assert (state.k, snapshot.k) == (150, 150)
    assert len(set(whole["rec.steps"][:, 0, 0])) > 50  # the FMU really stepped
    model.stop_units()
    made, freed = _states(fmu_log)
    assert made >= 1 and made == freed  # every FMU state freed with the units
    with pytest.raises(SimwireError, match="stopped or started again"):
        model.advance(snapshot, 1)


def test_several_snapshots_restored_in_any_order(tmp_path, fmus):
    model = compile_spec(tmp_path, _spec(fmus.lag(2)), engine="python")
    whole = _trajectory(model, model.start(), N)
    state = model.start()
    snaps = {}
    for k in (20, 61, 100):  # 61: between two of the FMU's communication points
        model.advance_to(state, k * H)
        snaps[k] = state.copy()
    model.advance(state, N - 100)
    for k in (61, 20, 100, 20, 61):  # a copy of a snapshot each time: it stays where it is
        _assert_same(_trajectory(model, snaps[k].copy(), N - k), whole, k)
    # interleaved: each state is a trajectory of its own (the units saved and set on each switch)
    a, b, c = snaps[20].copy(), snaps[100].copy(), snaps[20]
    pieces = {id(s): [model.outputs(s)] for s in (a, b, c)}
    for _ in range(25):
        for s in (a, b, c, b):
            pieces[id(s)].append(model.outputs(model.advance(s, 1)))
    for s, k in ((a, 20), (b, 100), (c, 20)):
        rows = pieces[id(s)]
        _assert_same({n: np.stack([r[n] for r in rows]) for n in rows[0]}, whole, k)
    model.restore(state)  # explicit, and the state the units left is still where it was
    np.testing.assert_array_equal(model.outputs(model.advance(state, 0))["rec.p"], whole["rec.p"][N])
    model.stop_units()


def test_a_batch_of_three_restores_every_member(tmp_path, fmus, fmu_log):
    batch = Batch(size=3, values={"lag.start.K": [1.0, -2.0, 3.5]})
    model = compile_spec(tmp_path, _spec(fmus.lag(3)), batch=batch, engine="python")
    whole = _trajectory(model, model.start(), N)
    assert len(set(whole["rec.yd"][-1, :, 0])) == 3  # three members, three trajectories
    state = model.advance(model.start(), 100)
    before = _states(fmu_log)
    snapshot = state.copy()
    assert _states(fmu_log)[0] - before[0] == 3  # one FMU state per member's instance
    _assert_same(_trajectory(model, state, 50), whole, 100)
    _assert_same(_trajectory(model, snapshot, 50), whole, 100)
    model.stop_units()
    assert _states(fmu_log)[0] == _states(fmu_log)[1]


@pytest.mark.parametrize("version", [2, 3])
def test_an_fmu_without_the_capability_cannot_be_snapshot(tmp_path, fmus, version):
    model = compile_spec(tmp_path, _spec(fmus.lag(version, fmu_state=False)), engine="python")
    state = model.advance(model.start(), 10)
    flag = "canGetAndSetFMUstate" if version == 2 else "canGetAndSetFMUState"
    with pytest.raises(FMUError, match=f"block 'lag' cannot be part of a snapshot.*{flag}=\"true\"") as info:
        state.copy()
    assert info.value.function == f"fmi{version}GetFMU{'state' if version == 2 else 'State'}"
    model.advance(state, 5)  # the refused snapshot left the run as it was
    assert state.k == 15
    model.stop_units()


@pytest.mark.parametrize("isolate", [False, True])
def test_discarded_snapshots_free_their_fmu_states(tmp_path, fmus, fmu_log, isolate):
    model = compile_spec(tmp_path, _spec(fmus.lag(2), isolate), engine="python")
    state = model.start()
    snapshot = None
    for _ in range(40):
        snapshot = state.copy()  # the one before it is garbage now
        model.advance(state, 1)
    made, freed = _states(fmu_log)
    assert made == 40 and made - freed <= 2  # isolated: freed with the next request
    snapshot.free()
    snapshot = None
    gc.collect()
    kept = state.copy()  # a request: the worker frees what the parent let go of
    made, freed = _states(fmu_log)
    assert made == 41 and freed == 40
    kept.free()
    with pytest.raises(SimwireError, match="was freed"):
        model.advance(kept, 1)
    model.stop_units()
    assert _states(fmu_log) == (41, 41)
    assert [e for e, _n in calls(fmu_log)].count("instantiate") == 1


def test_an_fmu_exported_by_the_c_back_end(tmp_path):
    from simwire.cbuild import find_compiler
    from simwire.fmus.export import export_fmu
    if find_compiler() is None:
        pytest.skip("no C compiler for the C back end")
    inner = {"name": "inner", "time": {"stop": 1.0, "step": H},
             "blocks": {"src": {"type": "source.constant", "value": 0.0},
                        "lag": {"type": "linear.tf", "num": [2.0], "den": [0.1, 1.0]},
                        "rec": {"type": "sink.recorder"}},
             "connect": ["src.out -> lag.in", "lag.out -> rec.y"]}
    fmu = export_fmu(write_diagram(tmp_path, inner, "inner.yaml"), tmp_path / "clag.fmu",
                     block="lag", backend="c")
    spec = {"name": "outer", "time": {"stop": N * H, "step": H},
            "blocks": {"u": {"type": "source.sine", "amplitude": 1.0, "frequency": 5.0},
                       "clag": {"type": "fmu", "path": str(fmu)},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["u.out -> clag.in", "clag.out -> rec.y"]}
    model = compile_spec(tmp_path, spec, engine="python")
    whole = _trajectory(model, model.start(), N)
    assert np.ptp(whole["rec.y"]) > 0.1
    state = model.advance(model.start(), 100)
    snapshot = state.copy()
    _assert_same(_trajectory(model, state, 50), whole, 100)
    _assert_same(_trajectory(model, snapshot, 50), whole, 100)
    model.stop_units()
