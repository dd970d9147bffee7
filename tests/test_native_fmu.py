"""FMUs inside the native loop (issue 11, item 3): the generated C calls the FMU's own
get/set/doStep functions.

Expected values: the Python master driving the same FMUs through fmpy (tests/fmu_fixtures.py
builds them from C); both engines make the same FMI calls with the same values, so
results agree to the last bit, and a failing status gives the same error (FMU, function,
time, the FMU's log) with the same rows kept.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.compiler import Batch
from simwire.errors import DiagramError, FMUError
from simwire.fmus.isolated import isolate_fmus

from conftest import compile_spec
from fmu_fixtures import calls, fmu_log, fmus  # noqa: F401 - pytest fixtures

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")

H = 0.01


def loop_spec(path, version, **lag):
    """A PI loop around the lag, a boolean hold from a step, every output recorded.

    The lag must declare that no output depends on an input (``feedthrough=False``): the
    loop through y is then no algebraic loop.  (These tests used the ``nodeps`` variant;
    an output without declared dependencies now depends on every input, FMI's default,
    which makes this loop an algebraic loop.)"""
    outputs = ["y", "yd", "steps"] + (["yv"] if version == 3 else [])
    return {"name": "fmu_loop", "time": {"stop": 1.0, "step": H, "solver": "rk4"},
            "blocks": {"lag": {"type": "fmu", "path": str(path), **lag},
                       "r": {"type": "source.sine", "amplitude": 1.0, "frequency": 1.5},
                       "err": {"type": "math.sum", "signs": "+-"},
                       "pi": {"type": "control.pid", "kp": 2.0, "ki": 3.0, "u_min": -4, "u_max": 4},
                       "hold": {"type": "source.step", "time": 0.6, "final": 0.3},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["r.out -> err.in1", "err.out -> pi.in", "pi.out -> [lag.u, rec.u]",
                        "hold.out -> lag.hold", "lag.y -> err.in2"]
            + [f"lag.{name} -> rec.{name}" for name in outputs]}


def both(tmp_path, spec, batch=None):
    models = [compile_spec(tmp_path, spec, batch=batch, engine=e) for e in ("python", "auto")]
    assert models[1].engine == "native", models[1].engine_reason
    return models


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("multiple", [1, 3])
def test_an_fmu_loop_runs_natively_to_the_last_bit(tmp_path, fmus, version, multiple):
    spec = loop_spec(fmus.lag(version, feedthrough=False), version, start={"T": 0.2, "D": 0.5}, step_multiple=multiple)
    batch = Batch(size=3, values={"lag.start.K": [0.5, 1.0, 2.0], "pi.kp": [1.0, 2.0, 4.0]})
    for b in (None, batch):
        py, nat = (m.run() for m in both(tmp_path, spec, b))
        assert py.names == nat.names and nat.meta["engine"] == "native"
        for name in py.names:
            np.testing.assert_array_equal(py[name], nat[name], err_msg=name)
    y = nat["rec.y"]
    assert np.ptp(nat["rec.steps"]) > 10 and np.max(np.abs(y[-1, 0] - y[-1, 2])) > 1e-3


@pytest.mark.parametrize("version", [2, 3])
def test_a_failing_dostep_stops_the_native_loop_with_the_same_error(tmp_path, fmus, fmu_log, version):
    spec = loop_spec(fmus.lag(version, feedthrough=False), version)
    batch = Batch(size=3, values={"lag.start.fail_time": [-1, 0.3, -1]})
    errors = []
    for model in both(tmp_path, spec, batch):
        with pytest.raises(FMUError) as info:
            model.run()
        errors.append(info.value)
    py, nat = errors
    assert (str(nat), nat.fmu, nat.function, nat.time) == (str(py), py.fmu, py.function, py.time)
    assert nat.function == f"fmi{version}DoStep" and "instance 'lag[1]'" in str(nat)
    assert "simulated failure" in str(nat)
    for name in py.result.names:
        np.testing.assert_array_equal(py.result[name], nat.result[name])
    assert nat.result.signal("rec.y").shape == (31, 3, 1)  # t = 0 ... 0.3, every member
    assert nat.result.meta["engine"] == "native" and nat.result.meta["status"] == "failed"
    assert Counter(e for e, _ in calls(fmu_log)) == {"instantiate": 6, "free": 6}


def test_isolated_fmus_run_on_the_python_master_and_say_why(tmp_path, fmus):
    spec = loop_spec(fmus.lag(2, feedthrough=False), 2)
    model = isolate_fmus(compile_spec(tmp_path, spec))
    assert model.engine == "python" and "block 'lag' (fmu) runs isolated in a worker process" in model.engine_reason
    with pytest.raises(DiagramError, match="engine 'native' is not possible: block 'lag' .fmu. runs isolated"):
        isolate_fmus(compile_spec(tmp_path, spec, engine="native"))
