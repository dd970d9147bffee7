"""Shared helpers: write a diagram given as a dict, compile and run it."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
DIAGRAMS = REPO / "diagrams"

# Generated code (native loops, arm derivations, regressors) goes to a cache private to this
# test session, inherited by every subprocess: a stale cache can never hide a change.
_PRIVATE_CACHE = tempfile.mkdtemp(prefix="simwire-test-cache-")
os.environ["SIMWIRE_CACHE"] = _PRIVATE_CACHE


def pytest_unconfigure(config):
    import shutil
    shutil.rmtree(_PRIVATE_CACHE, ignore_errors=True)


def write_diagram(folder: Path, spec: dict, name: str = "d.yaml") -> Path:
    path = Path(folder) / name
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def compile_spec(folder, spec, batch=None, overrides=None, **options):
    from simwire.compiler import compile
    from simwire.diagram import load_diagram
    return compile(load_diagram(write_diagram(folder, spec), overrides=overrides), batch=batch, **options)


def run_spec(folder, spec, batch=None, overrides=None, out_dir=None, **options):
    return compile_spec(folder, spec, batch, overrides, **options).run(out_dir=out_dir)


# ----------------------------------------------------------------------------- diagram problems
def write_text_diagram(folder, text, name="d.yaml") -> Path:
    """``text`` (dedented) written as ``folder/name`` (its folders made as needed)."""
    import textwrap
    path = Path(folder) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def line_of(path, marker, nth=1, exact=False) -> int:
    """1-based line of the ``nth`` line of ``path`` containing ``marker`` (or being it)."""
    hits = [i for i, line in enumerate(Path(path).read_text().splitlines(), 1)
            if (line.strip() == marker.strip() if exact else marker in line)]
    assert len(hits) >= nth, f"marker {marker!r} not in {path}"
    return hits[nth - 1]


def diagram_problems(path, overrides=None, **compile_kw):
    """Every problem found loading and compiling ``path`` (which must fail)."""
    from simwire.compiler import compile as compile_model
    from simwire.diagram import load_diagram
    from simwire.errors import DiagramError
    with pytest.raises(DiagramError) as info:
        compile_model(load_diagram(path, overrides), **compile_kw)
    assert info.value.problems
    return info.value.problems


def one(found, *words):
    """The single problem whose message holds all ``words``."""
    hits = [p for p in found if all(w in p.message for w in words)]
    assert len(hits) == 1, f"expected one problem with {words}, got:\n" + "\n".join(map(str, found))
    return hits[0]


def simwire_cli(*args, cwd=REPO, env=None):
    """The ``simwire`` command (the venv's, else ``python -m simwire.cli``) run with ``args``."""
    exe = REPO / ".venv" / "bin" / "simwire"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "simwire.cli"]
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=120)


# ----------------------------------------------------------------------------- Winter's data
GAIT_FILE = "winter_knee_prosthesis_inputs.csv"


def gait_folder() -> Path | None:
    """The first ``SIMWIRE_DATA_PATH`` folder holding Winter's gait tables, or None."""
    for folder in os.environ.get("SIMWIRE_DATA_PATH", "").split(os.pathsep):
        if folder and (Path(folder) / GAIT_FILE).is_file():
            return Path(folder)
    return None


def missing_gait_reason() -> str:
    """The one line saying what is missing, where it was looked for and how to provide it."""
    searched = os.environ.get("SIMWIRE_DATA_PATH") or "(unset)"
    return (f"needs Winter's gait data ({GAIT_FILE}), not found along SIMWIRE_DATA_PATH={searched}; "
            f"README.md, Gait data, says where to get it (make test adds ../shared/data/winter)")


def pytest_configure(config):
    config.addinivalue_line("markers", "winter: needs Winter's gait tables along SIMWIRE_DATA_PATH")


def pytest_runtest_setup(item):
    # Skipped from this one place (not from each test or fixture), so that pytest's -ra
    # summary folds every data skip of the run into ONE line.
    if gait_folder() is None and ("winter_dir" in item.fixturenames or item.get_closest_marker("winter")):
        pytest.skip(missing_gait_reason())


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    # A test that skips by itself for want of Winter's data (its own reason text) is
    # reported with the same place and reason as the skips above: still one line in -ra.
    report = (yield).get_result()
    if (report.skipped and gait_folder() is None and isinstance(report.longrepr, tuple)
            and "winter" in str(report.longrepr[2]).lower()):
        report.longrepr = (str(Path(__file__)), None, f"Skipped: {missing_gait_reason()}")


@pytest.fixture
def winter_dir():
    """The folder holding Winter's gait tables, found through SIMWIRE_DATA_PATH."""
    folder = gait_folder()
    if folder is None:      # only reached through request.getfixturevalue
        pytest.skip(missing_gait_reason())
    return folder


# ----------------------------------------------------------------------------- shipped FMUs
# The Makefile's `fmus` commands, argument for argument (test_fresh_setup.py checks this).
FMU_EXPORTS = {
    "motor": ("diagrams/motor_pid.yaml", "--block", "motor", "--backend", "c"),
    "knee_pd": ("diagrams/knee_pd.yaml", "--block", "pd", "--backend", "c"),
    **{f"exo_m{j}": ("diagrams/exo_pid.yaml", "--block", f"m{j}", "--backend", "c",
                     "--set", "time.solver=rk4", "--set", "time.step=0.005") for j in (1, 2, 3)},
}


def shipped_diagram_files() -> list:
    """Every shipped diagram file: ``diagrams/*.yaml`` and the block library's examples."""
    return sorted(DIAGRAMS.glob("*.yaml")) + sorted((DIAGRAMS / "examples").glob("*.yaml"))


def shipped_diagrams() -> list:
    """Every shipped diagram file as a test parameter, marked ``winter`` when it reads
    Winter's gait data."""
    return [pytest.param(path, id=str(path.relative_to(DIAGRAMS).with_suffix("")),
                         marks=[pytest.mark.winter] if "winter_" in path.read_text() else [])
            for path in shipped_diagram_files()]


def fmu_overrides(path, shipped_fmu) -> dict:
    """``block.path`` overrides pointing a diagram's ``../fmus/build/X.fmu`` at a built X.fmu."""
    blocks = yaml.safe_load(Path(path).read_text()).get("blocks", {})
    return {f"{name}.path": str(shipped_fmu(Path(b["path"]).stem))
            for name, b in blocks.items() if b.get("type") == "fmu"}


@pytest.fixture(scope="session")
def shipped_fmu(tmp_path_factory):
    """``shipped_fmu(name)``: ``fmus/build/<name>.fmu`` as ``make fmus`` builds it.

    ``make test`` passes the folder it has just built in ``SIMWIRE_TEST_FMUS``; otherwise
    (a bare ``pytest``) the FMU is exported once per session into a private folder, so
    that the tests never depend on, nor overwrite, a possibly stale ``fmus/build``.
    """
    prebuilt = os.environ.get("SIMWIRE_TEST_FMUS")
    built = {}

    def get(name: str) -> Path:
        if prebuilt and (Path(prebuilt) / f"{name}.fmu").is_file():
            return Path(prebuilt) / f"{name}.fmu"
        if name not in built:
            out = tmp_path_factory.mktemp("fmus") / f"{name}.fmu"
            proc = subprocess.run([sys.executable, "-m", "simwire.cli", "export-fmu", *FMU_EXPORTS[name],
                                   "-o", str(out)], cwd=REPO, capture_output=True, text=True, timeout=900)
            if proc.returncode:
                pytest.fail(f"exporting {name}.fmu failed (exit {proc.returncode}):\n{proc.stderr}")
            built[name] = out
        return built[name]
    return get


def run_both_engines(diagram, **kw):
    """``(python result, native result)`` of one diagram compiled for each engine; ``run=``
    holds the keywords of ``run()``."""
    from simwire.compiler import compile as compile_model
    run_kw = kw.pop("run", {})
    py = compile_model(diagram, engine="python", **kw)
    nat = compile_model(diagram, engine="native", **kw)
    assert (py.engine, nat.engine) == ("python", "native")
    return py.run(**run_kw), nat.run(**run_kw)


def load_text(folder, text):
    """``text`` written as ``folder/d.yaml`` (as it is) and loaded."""
    from simwire.diagram import load_diagram
    path = Path(folder) / "d.yaml"
    path.write_text(text)
    return load_diagram(path)


def relative_difference(a, b) -> float:
    """``max |a - b|`` relative to ``max(1, max |a|)``."""
    import numpy as np
    return float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(a))))


def max_rel(py, nat) -> float:
    """The largest :func:`relative_difference` of any recorded signal of two results."""
    return max(relative_difference(py[n], nat[n]) for n in py.names)


def assert_same_results(py, nat, tol=1e-12, finite=False, worst=None, key=None) -> float:
    """Two results (of :func:`run_both_engines`) with the same columns and times, every
    column equal to ``tol`` relative to its size (:func:`relative_difference`).

    ``finite``: the first result's columns must be finite too.  Returns the largest
    relative difference; with a dict ``worst`` and a ``key`` other than None it also keeps
    the largest seen for ``key`` there.
    """
    import numpy as np
    assert py.names == nat.names and np.array_equal(py.time, nat.time)
    largest = 0.0
    for name in py.names:
        a, b = py[name], nat[name]
        assert a.shape == b.shape, name
        if finite:
            assert np.all(np.isfinite(a)), name
        rel = relative_difference(a, b)
        assert rel <= tol, (name, rel)
        largest = max(largest, rel)
    if worst is not None and key is not None:
        worst[key] = max(worst.get(key, 0.0), largest)
    return largest


def rk4_step(f, t, x, h):
    """One classical Runge-Kutta step of ``x' = f(t, x)`` from ``(t, x)``: the hand-written
    reference loops of the system tests step their plants with it."""
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def ramp_spec(stop=1.0, k=3.0, h=0.001, mux=False):
    """x = integral of k: rec.x(t) = k t and rec.g = k exactly (an independent expectation);
    with ``mux`` also rec.v = [x, g]."""
    blocks = {"c": {"type": "source.constant", "value": 1.0}, "g": {"type": "math.gain", "k": k},
              "x": {"type": "linear.integrator"}, "rec": {"type": "sink.recorder"}}
    connect = ["c.out -> g.in", "g.out -> [x.in, rec.g]", "x.out -> rec.x"]
    if mux:
        blocks["m"] = {"type": "math.mux"}
        connect = ["c.out -> g.in", "g.out -> [x.in, rec.g, m.in2]", "x.out -> [rec.x, m.in1]",
                   "m.out -> rec.v"]
    return {"name": "ramp", "time": {"stop": stop, "step": h}, "blocks": blocks, "connect": connect}


def pd_loop_spec(stop, h, ref, record_ref=False):
    """A closed loop of exportable blocks: a saturated discrete PD (sampled every 4 h) on
    the plant 4/(s^2+2s), the reference block ``ref`` (recorded as ``rec.ref`` with
    ``record_ref``)."""
    return {"name": "loop", "time": {"stop": stop, "step": h},
            "blocks": {"ref": ref,
                       "ctrl": {"type": "control.pd_discrete", "kp": 8.0, "kd": 0.4, "sample_time": 4 * h},
                       "sat": {"type": "math.saturation", "lower": -3, "upper": 3},
                       "plant": {"type": "linear.tf", "num": [4], "den": [1, 2, 0]},
                       "gain": {"type": "math.gain", "k": 1.0},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["ref.out -> [ctrl.reference, rec.ref]" if record_ref else "ref.out -> ctrl.reference",
                        "ctrl.out -> sat.in", "sat.out -> [plant.in, rec.u]", "plant.out -> [gain.in, rec.y]",
                        "gain.out -> ctrl.measurement"]}


def write_csv(path, header, rows):
    """A CSV file at ``path``: the ``header`` line, then one line per row (``str`` of each
    cell, so floats keep their shortest exact form).  Returns ``path``."""
    lines = [",".join(header)] + [",".join(str(c) for c in r) for r in rows]
    Path(path).write_text("\n".join(lines) + "\n")
    return path


def wait_for(condition, what="the condition", timeout=60.0):
    """Poll ``condition`` until it holds (no fixed sleeps: as fast as the machine allows);
    fail the test after ``timeout`` seconds."""
    import time
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.02)


def member_spread(result, name) -> float:
    """How much batch members differ at the end (the sweep reached the C)."""
    import numpy as np
    v = result[name]
    return float(np.max(np.abs(v[-1, 0] - v[-1, -1])))


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """Temporary folders of this process (FMU extraction) go here, so a test can see that
    they are removed."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    # archives this process extracted before live elsewhere: extract them anew in here
    from simwire.fmus import _fmi_archive
    monkeypatch.setattr(_fmi_archive, "_SHARED", {})
    return folder


def leftovers(folder) -> list:
    """What is in ``folder`` (a :func:`private_tmp`) besides the FMU extractions the
    process shares between runs (removed when Python exits): what a run left behind."""
    from simwire.fmus import _fmi_archive
    shared = set(_fmi_archive._SHARED.values())
    return [p for p in Path(folder).iterdir() if p not in shared]


# ----------------------------------------------------------------------------- test blocks
import numpy as _np

from simwire.block import Block, CoSimBlock, Param, Port


class FaultAt(Block):
    """Test block: passes its input through, then raises or outputs NaN from ``time`` on."""

    type_name = "test.fault"
    inputs = (Port("in", None),)
    output_ports = (Port("out", None),)
    params = (Param("time", 1.0), Param("mode", "raise", kind="choice", choices=("raise", "nan")))

    def outputs(self, t, x, u, p):
        if t >= p.time - 1e-12:
            if p.mode == "raise":
                raise ZeroDivisionError("simulated failure")
            return (_np.full_like(_np.asarray(u[0], float), _np.nan),)
        return (u[0],)

    def native(self, p, batch):
        """The same in C: the failure through the error channel, at the call's time."""
        from simwire.errors import BlockRuntimeError
        from simwire.native import NativeCode
        w = self.out_widths["out"]
        fail = "return 1;" if p.mode == "raise" else f"for (int i = 0; i < {w}; ++i) y[0][i] = NAN; return 0;"
        body = (f"  if (t >= P[0] - 1e-12) {{ {fail} }}\n"
                f"  for (int i = 0; i < {w}; ++i) y[0][i] = u[0][{'i' if self.in_widths['in'] == w else '0'}];")

        def error(member, code, t):
            return BlockRuntimeError("ZeroDivisionError: simulated failure", block=self.name, time=t)
        return NativeCode(body, params=_np.array([[float(p.time)]]), error=error)


class HeldUnit(CoSimBlock):
    """Base of test co-simulation units: one input, one output held between exchanges
    (``y0`` at the start), ``calls`` logging start and stop.  Subclasses give a
    ``type_name``, their own ``calls = []`` and ``update``."""

    inputs = (Port("in"),)
    output_ports = (Port("out"),)
    params = CoSimBlock.params + (Param("y0", 0.0),)
    calls: list = []

    def start(self, t0, step, batch, p):
        self.step, self.y = step, _np.full((batch, 1), p.y0)
        self.calls.append(("start", t0, step))

    def outputs(self, t, x, u, p):
        return (self.y.copy(),)

    def stop(self):
        self.calls.append(("stop",))
