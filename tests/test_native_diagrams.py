"""Every shipped diagram runs on the native engine (issue 11, item 4).

Expected values: the Python master on the same diagram (shortened to at most
``STOP`` s of simulated time: the Python engine is the slow one).  Results agree to
1e-12 relative on every recorded signal; the FMU diagrams run their FMUs built as
``make fmus`` builds them.
"""

from __future__ import annotations

import pytest
import yaml

from simwire.cbuild import find_compiler
from simwire.compiler import compile
from simwire.diagram import load_diagram

from conftest import assert_same_results, fmu_overrides, shipped_diagrams

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler (cc or gcc; or set CC)")

STOP = 0.5


@pytest.mark.parametrize("path", shipped_diagrams())
def test_every_shipped_diagram_runs_natively_and_equals_python(path, shipped_fmu):
    spec = yaml.safe_load(path.read_text())
    if "time" not in spec:
        pytest.skip("not a runnable diagram (no time section)")
    overrides = fmu_overrides(path, shipped_fmu)
    time = load_diagram(path, overrides).time
    steps = round((float(time.stop) - float(time.start)) / float(time.step))
    if steps * float(time.step) > STOP:  # a whole number of steps, as the compiler demands
        overrides["time.stop"] = f"{time.start} + {max(1, int(STOP / float(time.step)))} * ({spec['time']['step']})"
    auto = compile(load_diagram(path, overrides))
    assert auto.engine == "native", auto.engine_reason
    assert auto.meta()["engine_reason"].startswith("every block has C")
    py = compile(load_diagram(path, overrides), engine="python").run()
    nat = auto.run()
    assert_same_results(py, nat, tol=1e-12)      # same columns and times; each to 1e-12 relative
    assert nat.meta["engine"] == "native" and nat.meta["status"] == "completed"
