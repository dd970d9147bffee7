"""The Python API's conventions (issue 14, item 6).

One name for overrides (``overrides=``, as :func:`simwire.load`; ``set=`` deprecated),
``simulate`` on a path or a loaded diagram with the run options, unknown keywords
refused, ``Result.to_pandas()`` with pandas optional, ``simwire.Model`` and
``simwire.Result`` at the top level without making ``import simwire`` dearer.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import types
import warnings

import numpy as np
import pytest

import simwire
from simwire.diagram import Diagram

from conftest import DIAGRAMS, REPO, ramp_spec, write_diagram

H = 0.001


def _ramp(folder, k=3.0, stop=0.01):
    """rec.g = k and rec.x = k t exactly (integral of a constant); rec.v = [x, g]."""
    return write_diagram(folder, ramp_spec(stop=stop, k=k, h=H, mux=True))


def _assert_ramp(result, k):
    t = np.arange(11) * H
    np.testing.assert_allclose(result.time, t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(result["rec.g"], k)
    np.testing.assert_allclose(result["rec.x"], k * t, rtol=1e-12, atol=1e-15)


# ----------------------------------------------------------------------------- overrides
def test_simulate_takes_overrides_by_the_name_load_uses(tmp_path):
    result = simwire.simulate(_ramp(tmp_path), overrides={"g.k": 2.0})
    _assert_ramp(result, 2.0)


def test_set_still_works_but_warns_to_use_overrides(tmp_path):
    path = _ramp(tmp_path)
    with pytest.warns(DeprecationWarning, match=r"use overrides=") as caught:
        result = simwire.simulate(path, set={"g.k": 4.0})
    _assert_ramp(result, 4.0)
    deprecations = [w for w in caught if issubclass(w.category, DeprecationWarning)]
    assert deprecations[0].filename == __file__  # points at the caller's line


def test_overrides_and_set_together_are_refused(tmp_path):
    with pytest.raises(TypeError, match=r"both overrides= and set="):
        simwire.simulate(_ramp(tmp_path), overrides={"g.k": 1.0}, set={"g.k": 2.0})


# ----------------------------------------------------------------------------- loaded diagrams
def test_simulate_runs_a_loaded_diagram_and_leaves_it_reusable(tmp_path):
    diagram = simwire.load(_ramp(tmp_path), overrides={"g.k": 5.0})
    assert isinstance(diagram, Diagram)
    first = simwire.simulate(diagram)
    _assert_ramp(first, 5.0)
    again = simwire.simulate(diagram, sweep=["g.k=[1, 2]"])
    np.testing.assert_allclose(again["rec.g"], [[1.0, 2.0]] * 11)
    _assert_ramp(simwire.simulate(diagram), 5.0)  # neither run changed the diagram


def test_overrides_for_an_already_loaded_diagram_are_refused(tmp_path):
    diagram = simwire.load(_ramp(tmp_path))
    with pytest.raises(TypeError, match=r"already loaded.*simwire\.load"):
        simwire.simulate(diagram, overrides={"g.k": 2.0})


def test_simulate_refuses_what_is_neither_a_path_nor_a_diagram():
    with pytest.raises(TypeError, match=r"not int"):
        simwire.simulate(42)


# ----------------------------------------------------------------------------- options
def test_run_options_reach_the_run(tmp_path):
    path = _ramp(tmp_path)
    every = simwire.simulate(path, record_every=5)
    np.testing.assert_allclose(every.time, [0.0, 5 * H, 10 * H], rtol=0, atol=1e-15)
    np.testing.assert_allclose(every["rec.x"], 3.0 * every.time, atol=1e-15)

    with_states = simwire.simulate(path, states=True)
    assert "x.x" in with_states.names and "x.x" not in every.names
    np.testing.assert_allclose(with_states["x.x"], with_states["rec.x"], rtol=0, atol=0)

    simwire.simulate(path, out_dir=tmp_path / "no_csv", csv=False)
    simwire.simulate(path, out_dir=tmp_path / "csv")
    assert not (tmp_path / "no_csv" / "results.csv").exists()
    assert (tmp_path / "no_csv" / "results.npz").is_file()
    assert (tmp_path / "csv" / "results.csv").is_file()


def test_nonfinite_keep_reaches_the_run(tmp_path):
    # x = 1.7e308 + t * 1e306 passes the float range (1.797e308) at t = 10 s
    path = write_diagram(tmp_path, {
        "name": "overflow", "time": {"stop": 12.0, "step": 1.0},
        "blocks": {"c": {"type": "source.constant", "value": 1.0},
                   "g": {"type": "math.gain", "k": 1e306},
                   "x": {"type": "linear.integrator", "x0": 1.7e308},
                   "rec": {"type": "sink.recorder"}},
        "connect": ["c.out -> g.in", "g.out -> x.in", "x.out -> rec.x"],
    })
    with pytest.raises(simwire.NonFiniteError):
        simwire.simulate(path)
    kept = simwire.simulate(path, nonfinite="keep")
    assert len(kept.time) == 13 and kept.completed
    assert np.isfinite(kept["rec.x"][9]) and np.all(np.isinf(kept["rec.x"][10:]))


def test_compile_options_reach_the_compiler(tmp_path):
    result = simwire.simulate(_ramp(tmp_path), solver="euler", engine="python")
    assert (result.meta["solver"], result.meta["engine"]) == ("euler", "python")
    _assert_ramp(result, 3.0)  # Euler is exact for a ramp


@pytest.mark.parametrize("bad", ["bogus", "record_evry", "batch"])
def test_unknown_keywords_are_errors_naming_them(tmp_path, bad):
    with pytest.raises(TypeError, match=rf"unexpected keyword argument\(s\) '{bad}'"):
        simwire.simulate(_ramp(tmp_path), **{bad: 1})


# ----------------------------------------------------------------------------- top level
def test_model_and_result_are_top_level_names(tmp_path):
    from simwire import Model, Result
    from simwire.master import Model as master_model
    from simwire.results import Result as results_result
    assert Model is master_model and Result is results_result
    assert {"Model", "Result"} <= set(simwire.__all__) and {"Model", "Result"} <= set(dir(simwire))
    path = _ramp(tmp_path)
    assert isinstance(simwire.compile_diagram(simwire.load(path)), simwire.Model)
    assert isinstance(simwire.simulate(path), simwire.Result)
    with pytest.raises(AttributeError, match="no attribute 'Modle'"):
        simwire.Modle  # noqa: B018


def test_import_simwire_stays_cheap_and_model_result_import_on_use():
    code = textwrap.dedent("""
        import json, sys
        import simwire
        before = sorted(m for m in ("numpy", "simwire.results", "simwire.master") if m in sys.modules)
        simwire.Result
        after_result = "simwire.results" in sys.modules, "simwire.master" in sys.modules
        simwire.Model
        print(json.dumps({"before": before, "after_result": after_result,
                          "after_model": "simwire.master" in sys.modules}))
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["before"] == [], "import simwire imports these again"
    assert out["after_result"] == [True, False]
    assert out["after_model"] is True


# ----------------------------------------------------------------------------- to_pandas
def test_to_pandas_without_pandas_says_how_to_install_it(tmp_path, monkeypatch):
    result = simwire.simulate(_ramp(tmp_path))
    monkeypatch.setitem(sys.modules, "pandas", None)  # `import pandas` fails as when missing
    with pytest.raises(ImportError) as info:
        result.to_pandas()
    message = str(info.value)
    assert "pip install pandas" in message and "\n" not in message
    assert info.value.__suppress_context__  # one line, no chained "No module named" traceback


class _FakeIndex:
    def __init__(self, data, name=None):
        self.values, self.name = np.asarray(data), name


class _FakeFrame:
    def __init__(self, data, index=None, columns=None):
        self.values, self.index, self.columns = np.asarray(data), index, list(columns)
        self.attrs = {}


def _fake_pandas(monkeypatch):
    fake = types.ModuleType("pandas")
    fake.Index, fake.DataFrame = _FakeIndex, _FakeFrame
    monkeypatch.setitem(sys.modules, "pandas", fake)


def _csv(path):
    header = path.read_text().splitlines()[0].split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_to_pandas_frame_has_the_csv_columns_time_index_and_units(tmp_path, monkeypatch):
    # simwire's side of the call, checked against the CSV writer's file (pandas is not
    # installed here: the real frame is checked below when it is)
    result = simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides={"time.stop": 0.002},
                              sweep=["pid.kp=[5, 10]"], out_dir=tmp_path / "r")
    header, table = _csv(tmp_path / "r" / "results.csv")
    _fake_pandas(monkeypatch)
    frame = result.to_pandas()
    assert frame.index.name == "time"
    np.testing.assert_array_equal(frame.index.values, table[:, 0])
    assert frame.columns == header[1:]
    assert "rec.voltage@1" in frame.columns
    np.testing.assert_array_equal(frame.values, table[:, 1:])
    assert frame.attrs["units"]["time"] == "s"
    assert frame.attrs["units"]["rec.voltage@1"] == "V" and frame.attrs["units"]["rec.angle@0"] == "rad"
    assert set(frame.attrs["units"]) == set(header)
    assert frame.attrs["batch_values"] == {"pid.kp": [5.0, 10.0]}


def test_to_pandas_names_vector_elements_per_member(tmp_path, monkeypatch):
    result = simwire.simulate(_ramp(tmp_path), sweep=["g.k=[1, 2]"])
    _fake_pandas(monkeypatch)
    frame = result.to_pandas()
    assert frame.columns == ["rec.g@0", "rec.g@1", "rec.x@0", "rec.x@1",
                             "rec.v[0]@0", "rec.v[1]@0", "rec.v[0]@1", "rec.v[1]@1"]
    t = np.arange(11) * H
    np.testing.assert_allclose(frame.values[:, frame.columns.index("rec.v[0]@1")], 2 * t, atol=1e-15)
    np.testing.assert_allclose(frame.values[:, frame.columns.index("rec.v[1]@0")], 1.0)


def test_to_pandas_with_real_pandas_reads_like_the_csv(tmp_path):
    pd = pytest.importorskip("pandas")
    result = simwire.simulate(DIAGRAMS / "motor_pid.yaml", overrides={"time.stop": 0.002},
                              sweep=["pid.kp=[5, 10]"], out_dir=tmp_path / "r")
    frame = result.to_pandas()
    # every column is float (a CSV column of zeros written as 0 would read as int64)
    expected = pd.read_csv(tmp_path / "r" / "results.csv", index_col="time", dtype=float)
    pd.testing.assert_frame_equal(frame, expected, check_exact=True)
    assert frame.index.name == "time" and frame.attrs["units"]["rec.voltage@0"] == "V"


def test_linearize_takes_overrides_too_and_set_warns():
    """One name for overrides across the API: linearize as simulate and load."""
    from simwire.analysis import linearize
    new = linearize("motor_pid", ["pid.in"], ["motor.angle"], overrides={"pid.kp": 3.0})
    with pytest.warns(DeprecationWarning, match=r"linearize\(set=...\) is deprecated: use overrides="):
        old = linearize("motor_pid", ["pid.in"], ["motor.angle"], set={"pid.kp": 3.0})
    default = linearize("motor_pid", ["pid.in"], ["motor.angle"])
    np.testing.assert_allclose(new.B, old.B)
    # the override reached the model: the current's input gain (kp + kd N) / La moved with kp
    L = 12e-3  # motor_pid's La
    assert new.B[0, 0] - default.B[0, 0] == pytest.approx((3.0 - 9.5059) / L, rel=1e-6)
    with pytest.raises(TypeError, match="both overrides= and set="):
        linearize("motor_pid", ["pid.in"], ["motor.angle"], overrides={"pid.kp": 3.0}, set={"pid.kp": 4.0})


def test_json_value_makes_strict_json_of_numpy_nan_and_complex():
    import json
    from pathlib import Path

    from simwire.results import json_value
    value = {1: np.array([1.0, np.nan, np.inf]), "c": np.array([1 + 2j]), "k": np.int64(3), "b": np.bool_(True),
             "s": np.array("text"), "p": Path("a/b"), "t": (np.float32(0.5), None), "z": complex(0, -1)}
    text = json.dumps(json_value(value), allow_nan=False)
    assert json.loads(text) == {"1": [1.0, None, None], "c": [[1.0, 2.0]], "k": 3, "b": True, "s": "text",
                                "p": "a/b", "t": [0.5, None], "z": [0.0, -1.0]}
