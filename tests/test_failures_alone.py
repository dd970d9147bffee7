"""Members that fail alone (``Model.run(failures="alone")``), in both engines.

The diagram is x' = a x, x(0) = 1, under RK4: member by member the state is ``R(a h)^k``
with ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``, so an unstable member's overflow step is
known in closed form and the stable members are known exactly.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from simwire.compiler import Batch
from simwire.errors import NonFiniteError

from conftest import compile_spec

H, STOP = 0.01, 1.0
GAINS = [-1.0, 3000.0, -2.0, 3000.0, 0.5]  # members 1 and 3 overflow within the run


def _spec():
    return {"name": "grow", "time": {"stop": STOP, "step": H},
            "blocks": {"x": {"type": "linear.integrator", "x0": 1.0},
                       "g": {"type": "math.gain", "k": 1.0},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["x.out -> g.in", "g.out -> x.in", "x.out -> rec.x"]}


def _batch(gains):
    return Batch(size=len(gains), values={"g.k": list(gains)}, labels=[f"g.k={a:g}" for a in gains])


def _rk4_factor(z):
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def _first_overflow_step(a):
    """The first k whose x_k = R^k or a x_k is no longer finite (float64), by a loop."""
    x, k = 1.0, 0
    with np.errstate(over="ignore"):
        while np.isfinite(x) and np.isfinite(a * x):
            x, k = x * _rk4_factor(a * H), k + 1
    return k


@pytest.mark.parametrize("engine", ["python", "native"])
def test_unstable_members_fail_alone_and_the_others_run_on(tmp_path, engine):
    model = compile_spec(tmp_path, _spec(), _batch(GAINS), engine=engine)
    out = tmp_path / "out"
    result = model.run(out_dir=out, failures="alone")
    assert result.meta["status"] == "completed"
    x = result.signal("rec.x")[:, :, 0]
    k = np.arange(len(result.time))
    for b, a in enumerate(GAINS):
        if a < 1000:  # stable members: exactly RK4's closed form, untouched by the others
            np.testing.assert_allclose(x[:, b], _rk4_factor(a * H) ** k, rtol=1e-12)
    failed = {e["member"]: e for e in result.meta["failures"]}
    assert sorted(failed) == [1, 3] and result.meta["members_failed"] == 2
    first = _first_overflow_step(3000.0)
    for b in (1, 3):
        entry = failed[b]
        assert entry["parameters"] == {"g.k": 3000.0} and entry["label"] == "g.k=3000"
        assert entry["block"] in ("x", "g") and entry["error"] == "NonFiniteError"
        # the overflow is seen in the step that makes it (a x) or at the next row (x)
        assert first - 1 <= round((entry["time"] - 0.0) / H) <= first + 1
        row = round(entry["time"] / H)
        assert np.isfinite(x[:row - 1, b]).all() and np.isnan(x[row + 1:, b]).all()
    saved = json.loads((out / "meta.json").read_text())
    assert [e["member"] for e in saved["failures"]] == [e["member"] for e in result.meta["failures"]]
    assert np.isnan(np.load(out / "results.npz")["rec.x@1"][-1])


@pytest.mark.parametrize("engine", ["python", "native"])
def test_the_two_engines_agree_on_who_failed_and_when(tmp_path, engine):
    runs = {e: compile_spec(tmp_path, _spec(), _batch(GAINS), engine=e).run(failures="alone")
            for e in ("python", "native")}
    py, nat = ([(f["member"], f["time"]) for f in r.meta["failures"]] for r in runs.values())
    assert py == nat


@pytest.mark.parametrize("engine", ["python", "native"])
def test_stop_mode_still_stops_the_batch_at_the_first_failure(tmp_path, engine):
    model = compile_spec(tmp_path, _spec(), _batch(GAINS), engine=engine)
    with pytest.raises(NonFiniteError) as info:
        model.run()
    assert info.value.result.meta["status"] == "failed"
    assert len(info.value.result.time) < int(STOP / H) + 1


@pytest.mark.parametrize("engine", ["python", "native"])
def test_when_every_member_fails_the_run_fails_with_the_first(tmp_path, engine):
    model = compile_spec(tmp_path, _spec(), _batch([3000.0, 4000.0]), engine=engine)
    with pytest.raises(NonFiniteError) as info:
        model.run(failures="alone")
    assert {e["member"] for e in info.value.result.meta["failures"]} == {0, 1}


def test_failures_option_is_checked(tmp_path):
    model = compile_spec(tmp_path, _spec(), _batch(GAINS))
    with pytest.raises(ValueError, match="failures must be"):
        model.run(failures="skip")


def _switch_spec():
    # the control ramps as c*t: members with c = 3 pick a third input of two at t = 1 s
    return {"name": "pick", "time": {"stop": 2.0, "step": 0.1},
            "blocks": {"ramp": {"type": "source.ramp", "slope": 1.0, "initial": 1.0},
                       "a": {"type": "source.constant", "value": 10.0},
                       "b": {"type": "source.constant", "value": 20.0},
                       "sw": {"type": "logic.multiport_switch", "n": 2, "out_of_range": "error"},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["ramp.out -> sw.control",
                        "a.out -> sw.in1", "b.out -> sw.in2", "sw.out -> rec.y"]}


def test_a_block_that_fails_in_one_member_stops_that_member_alone(tmp_path):
    # native engine: a block error is per member (the Python engine steps all members
    # together, so a block that raises there fails the whole batch)
    slopes = [0.5, 2.0, 0.9]  # control 1 + c t exceeds 2 (truncated 3) at t = 1/c when c = 2
    model = compile_spec(tmp_path, _switch_spec(), Batch(size=3, values={"ramp.slope": slopes}), engine="native")
    result = model.run(failures="alone")
    [entry] = result.meta["failures"]
    assert entry["member"] == 1 and entry["block"] == "sw" and entry["error"] == "BlockRuntimeError"
    assert entry["time"] == pytest.approx(1.0)
    y = result.signal("rec.y")[:, :, 0]
    t = result.time
    for b in (0, 2):  # control below 3 all run: in1 while 1 + c t < 2, then in2
        np.testing.assert_array_equal(y[:, b], np.where(np.trunc(1 + slopes[b] * t + 1e-12) >= 2, 20.0, 10.0))
    assert np.isnan(y[t > 1.0 + 1e-9, 1]).all() and np.isfinite(y[t < 1.0 - 1e-9, 1]).all()
