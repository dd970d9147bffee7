"""A third-party block library found through the ``simwire.blocks`` entry-point group.

The example package (``tests/plugin_example``, the code README.md's "Writing a block"
walks through) is made importable as an installed distribution: a ``dist-info`` folder
with its ``entry_points.txt`` on the path of a fresh interpreter, which is what
``pip install`` leaves behind.  The checks run in that subprocess, so this test
process's registry (which the registry-wide contract tests walk) never sees the block.
Expected values: the analytic step response of the leaky integrator.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

DIAGRAM = """\
name: plugin_lag
time: {stop: 2.0, step: 0.01}
blocks:
  u:   {type: source.step, time: 0, initial: 0, final: 1}
  lag: {type: example.leaky_integrator, tau: 0.5, gain: 3}
  rec: {type: sink.recorder}
connect:
  - u.out -> lag.in
  - lag.out -> rec.y
"""

SCRIPT = """\
import json, sys
import numpy as np
from simwire.compiler import Batch, compile
from simwire.diagram import load_diagram
d = load_diagram(sys.argv[1])
single = compile(d).run()
batch = compile(d, batch=Batch(size=2, values={"lag.tau": [0.5, 0.25]})).run()
print(json.dumps({"t": single.time.tolist(), "y": single.signal("rec.y")[:, 0, 0].tolist(),
                  "y_batch": batch.signal("rec.y")[:, :, 0].tolist(), "engine": single.meta["engine"]}))
"""


def _installed(tmp_path) -> dict:
    """An environment in which the example package is installed (as pip would leave it)."""
    site = tmp_path / "site"
    site.mkdir()
    shutil.copy(HERE / "plugin_example" / "simwire_example_blocks.py", site)
    info = site / "simwire_example_blocks-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: simwire-example-blocks\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[simwire.blocks]\nexample = simwire_example_blocks\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def test_a_block_from_an_entry_point_runs_in_a_diagram(tmp_path):
    env = _installed(tmp_path)
    diagram = tmp_path / "d.yaml"
    diagram.write_text(DIAGRAM)
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(diagram)], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    t = np.array(out["t"])
    # RK4 at h = tau / 50 on a first-order lag: ~1e-9 relative to the exact response
    np.testing.assert_allclose(out["y"], 3 * 0.5 * (1 - np.exp(-t / 0.5)), atol=1e-7)
    yb = np.array(out["y_batch"])
    np.testing.assert_allclose(yb[:, 1], 3 * 0.25 * (1 - np.exp(-t / 0.25)), atol=1e-7)
    # no C for the plug-in: the Python master runs it, and says why
    assert out["engine"] == "python"


def test_the_plugin_is_listed_and_checked_like_a_built_in(tmp_path):
    env = _installed(tmp_path)
    listed = subprocess.run([sys.executable, "-m", "simwire.cli", "blocks", "example.leaky_integrator"],
                            env=env, capture_output=True, text=True, timeout=300)
    assert listed.returncode == 0, listed.stderr
    assert "tau" in listed.stdout and "time constant" in listed.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text(DIAGRAM.replace("tau: 0.5", "tau: -1").replace("gain: 3", "gian: 3"))
    check = subprocess.run([sys.executable, "-m", "simwire.cli", "run", str(bad), "-q",
                            "-o", str(tmp_path / "out")], env=env, capture_output=True, text=True, timeout=300)
    # unknown keys are errors for a plug-in as for a built-in: exit 2, file:line, no traceback
    assert check.returncode == 2 and "Traceback" not in check.stderr
    assert "gian" in check.stderr and "bad.yaml:5" in check.stderr
