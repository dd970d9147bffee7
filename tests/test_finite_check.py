"""The per-step non-finite check of both engines (a plain sum, then an exact confirmation).

A NaN or inf anywhere makes the sum non-finite, so nothing is missed (tests/test_faults.py
checks the attribution); these tests cover the other direction: finite values whose sum
overflows to inf are confirmed finite and the run goes on.
"""

from __future__ import annotations

import numpy as np
import pytest

from simwire.errors import NonFiniteError

from conftest import run_spec

BIG = 1e308  # two of these overflow a float64 sum; each alone is finite


def _spec(x0, value, step=0.01, stop=0.05):
    return {
        "name": "big",
        "time": {"stop": stop, "step": step},
        "blocks": {
            "c": {"type": "source.constant", "value": list(value)},
            "x": {"type": "linear.integrator", "x0": list(x0)},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["c.out -> x.in", "x.out -> rec.x", "c.out -> rec.c"],
    }


ENGINES = [("python", True), ("python", False), ("native", True), ("native", False)]


@pytest.mark.parametrize("engine, fuse", ENGINES)
def test_finite_values_whose_sum_overflows_are_not_an_error(tmp_path, engine, fuse):
    # the recorded row [x, x, c, c] and the state [x, x] both sum past the float range
    spec = _spec([BIG, BIG], [1e300, 1e300])
    result = run_spec(tmp_path, spec, engine=engine, fuse=fuse)
    x = np.asarray(result["rec.x"])
    assert x.shape[0] == 6 and np.isfinite(x).all()
    with np.errstate(over="ignore"):  # the check's sum did overflow: the confirmation ran
        assert np.isinf(np.add.reduce(x[-1]))
    np.testing.assert_allclose(x[-1], BIG)


@pytest.mark.parametrize("engine, fuse", ENGINES)
def test_a_state_that_really_overflows_is_still_caught(tmp_path, engine, fuse):
    # x = 1.7e308 + t * 1e306 passes the float range (1.797e308) at t = 10 s
    spec = _spec([1.7 * BIG], [1e306], step=1.0, stop=20.0)
    with pytest.raises(NonFiniteError) as info:
        run_spec(tmp_path, spec, engine=engine, fuse=fuse)
    assert info.value.block == "x"
    assert info.value.time == pytest.approx(10.0)
