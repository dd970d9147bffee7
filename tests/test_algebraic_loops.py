"""Algebraic loops solved at run time (``options: {algebraic_loops: solve}``).

Every loop here has a closed-form solution written in the test: ``y = u - k y`` gives
``y = u / (1 + k)``, ``y = c - y^2`` its positive root, a saturated loop a clipped line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from simwire.compiler import Batch
from simwire.errors import BlockRuntimeError, DiagramError

from conftest import compile_spec, run_spec
from fmu_fixtures import fmus  # noqa: F401 - pytest fixture

CYCLE = "sum.out -> gain.in -> gain.out -> sum.in2 -> sum.out"


def _feedback(k=3.0, stop=1.0, step=0.1, options=None, source=None):
    """``y = u - k y`` through a sum and a gain (both direct feedthrough)."""
    return {
        "name": "feedback",
        "time": {"stop": stop, "step": step},
        "options": {"algebraic_loops": "solve", **(options or {})},
        "blocks": {
            "ref": source or {"type": "source.sine", "amplitude": 2, "frequency": 3, "bias": 0.5},
            "sum": {"type": "math.sum", "signs": "+-"},
            "gain": {"type": "math.gain", "k": k},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["ref.out -> [sum.in1, rec.u]", "sum.out -> [gain.in, rec.y]", "gain.out -> sum.in2"],
    }


def _quadratic(c_source, options=None, stop=1.0, step=0.1):
    """``y = c - y*y`` (a product squaring the sum's output): ``y = (sqrt(1 + 4c) - 1) / 2``."""
    return {
        "name": "quadratic",
        "time": {"stop": stop, "step": step},
        "options": {"algebraic_loops": "solve", **(options or {})},
        "blocks": {
            "c": c_source,
            "sum": {"type": "math.sum", "signs": "+-"},
            "sq": {"type": "math.product", "ops": "**"},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["c.out -> [sum.in1, rec.c]", "sum.out -> [sq.in1, sq.in2, rec.y]", "sq.out -> sum.in2"],
    }


# ----------------------------------------------------------------------------- solutions
@pytest.mark.parametrize("k", [0.5, 3.0, -0.9])
def test_linear_feedback_is_solved_at_every_step(tmp_path, k):
    result = run_spec(tmp_path, _feedback(k))
    np.testing.assert_allclose(result["rec.y"], result["rec.u"] / (1 + k), rtol=1e-12, atol=1e-14)


def test_meta_records_the_loop_and_its_iterations(tmp_path):
    model = compile_spec(tmp_path, _feedback())
    assert [loop.cycle for loop in model.graph.loops] == [["sum.out", "gain.in", "gain.out", "sum.in2"]]
    model.run(out_dir=tmp_path / "out")
    meta = json.loads((tmp_path / "out" / "meta.json").read_text())
    (loop,) = meta["algebraic_loops"]
    assert loop["cycle"] == ["sum.out", "gain.in", "gain.out", "sum.in2"]
    assert loop["blocks"] == ["sum", "gain"] and loop["tears"] == ["gain.out"]
    assert loop["tol"] == 1e-10 and loop["max_iter"] == 50
    stats = loop["stats"]
    assert stats["solves"] == 11  # one output pass per step, t = 0 ... 1
    assert 1 <= stats["max_iterations"] <= 3 and stats["iterations"] >= stats["solves"]
    # a second run counts its own
    again = model.run()
    assert again.meta["algebraic_loops"][0]["stats"]["solves"] == 11


def test_loop_in_the_solver_stages_follows_the_closed_form(tmp_path):
    """x' = y with y = r - x - k y, i.e. x' = (r - x) / (1 + k): the loop is solved at
    every RK4 stage too (else the integration would be first order)."""
    k, r = 1.5, 2.0
    spec = {
        "name": "stages",
        "time": {"stop": 2.0, "step": 0.01, "solver": "rk4"},
        "options": {"algebraic_loops": "solve"},
        "blocks": {
            "r": {"type": "source.constant", "value": r},
            "sum": {"type": "math.sum", "signs": "+--"},
            "gain": {"type": "math.gain", "k": k},
            "x": {"type": "linear.integrator"},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["r.out -> sum.in1", "x.out -> [sum.in2, rec.x]", "gain.out -> sum.in3",
                    "sum.out -> [gain.in, x.in, rec.y]"],
    }
    result = run_spec(tmp_path, spec)
    t = result.time
    np.testing.assert_allclose(result["rec.x"], r * (1 - np.exp(-t / (1 + k))), rtol=0, atol=1e-9)
    np.testing.assert_allclose(result["rec.y"], (r - result["rec.x"]) / (1 + k), rtol=0, atol=1e-12)


def test_nonlinear_loop_finds_the_known_root(tmp_path):
    spec = _quadratic({"type": "source.sine", "amplitude": 1, "frequency": 2, "bias": 2})
    result = run_spec(tmp_path, spec)
    c = result["rec.c"]
    np.testing.assert_allclose(result["rec.y"], (np.sqrt(1 + 4 * c) - 1) / 2, rtol=1e-12)


def test_saturation_in_the_loop(tmp_path):
    """y = clip(u - y, -1, 1): y = u/2 inside the limits, the limit outside."""
    spec = _feedback(k=1.0, stop=2.0, source={"type": "source.ramp", "slope": 5, "initial": -5})
    spec["blocks"]["sat"] = {"type": "math.saturation", "lower": -1, "upper": 1}
    spec["connect"] = ["ref.out -> [sum.in1, rec.u]", "sum.out -> sat.in", "sat.out -> [gain.in, rec.y]",
                       "gain.out -> sum.in2"]
    result = run_spec(tmp_path, spec)
    u = result["rec.u"]
    assert u.min() < -2 and u.max() > 2  # both limits and the line between are visited
    np.testing.assert_allclose(result["rec.y"], np.clip(u / 2, -1, 1), rtol=1e-12, atol=1e-12)


def test_vector_loop_through_a_matrix_gain(tmp_path):
    """y = u - K y with a 2x2 K: y = (I + K)^-1 u, two unknowns solved together."""
    K = [[1.0, 0.5], [-2.0, 3.0]]
    spec = _feedback(k=K, source={"type": "source.sine", "amplitude": [1, 2], "frequency": [1, 3],
                                  "bias": [0.5, -1]})
    result = run_spec(tmp_path, spec)
    expected = np.linalg.solve(np.eye(2) + np.array(K), result["rec.u"].T).T
    np.testing.assert_allclose(result["rec.y"], expected, rtol=1e-12, atol=1e-14)


def test_two_interlocking_cycles_are_one_loop(tmp_path):
    """y1 = u - a y2 and y2 = y1 - b y2: y1 = u (1 + b) / (1 + a + b), y2 = y1 / (1 + b)."""
    a, b = 2.0, 0.5
    spec = _feedback()
    spec["blocks"] = {"ref": spec["blocks"]["ref"],
                      "s1": {"type": "math.sum", "signs": "+-"}, "s2": {"type": "math.sum", "signs": "+-"},
                      "ga": {"type": "math.gain", "k": a}, "gb": {"type": "math.gain", "k": b},
                      "rec": {"type": "sink.recorder"}}
    spec["connect"] = ["ref.out -> [s1.in1, rec.u]", "s1.out -> [s2.in1, rec.y1]", "s2.out -> [ga.in, gb.in, rec.y2]",
                       "ga.out -> s1.in2", "gb.out -> s2.in2"]
    model = compile_spec(tmp_path, spec)
    (loop,) = model.graph.loops
    # one unknown: s2.out, on both cycles, drives both torn wires
    assert sorted(loop.blocks) == ["ga", "gb", "s1", "s2"] and [src for src, _dsts in loop.tears] == [("s2", "out")]
    result = model.run()
    u = result["rec.u"]
    np.testing.assert_allclose(result["rec.y1"], u * (1 + b) / (1 + a + b), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(result["rec.y2"], u / (1 + a + b), rtol=1e-12, atol=1e-14)


def test_batch_members_solve_with_their_own_gains(tmp_path):
    gains = [0.5, 2.0, 9.0, -0.5]
    result = run_spec(tmp_path, _feedback(), batch=Batch(size=4, values={"gain.k": gains}))
    y, u = result["rec.y"], result["rec.u"]
    assert y.shape == (11, 4)
    u = u if u.ndim == 1 else u[:, 0]  # the source is the same in every member
    for b, k in enumerate(gains):
        np.testing.assert_allclose(y[:, b], u / (1 + k), rtol=1e-12, atol=1e-14)


def test_stepping_api_solves_the_loop(tmp_path):
    model = compile_spec(tmp_path, _feedback(k=4.0))
    state = model.start()
    for _ in range(5):
        np.testing.assert_allclose(state.signal("sum.out"), state.signal("ref.out") / 5, rtol=1e-12)
        model.advance(state)
    # off the grid too (partial steps: the held pass)
    model.advance_partial(state, 0.03)
    assert state.t == pytest.approx(0.53)
    np.testing.assert_allclose(state.signal("sum.out"), state.signal("ref.out") / 5, rtol=1e-12)
    snapshot = state.copy()
    model.advance(model.advance_partial(state, 0.07), 2)
    model.advance(model.advance_partial(snapshot, 0.07), 2)
    np.testing.assert_array_equal(state.signal("sum.out"), snapshot.signal("sum.out"))


# ----------------------------------------------------------------------------- failures
def test_no_solution_stops_the_run_naming_the_loop_and_keeps_the_results(tmp_path):
    """y = c - y^2 has a root while c >= -1/4: c = 0.5 - t loses it after t = 0.75."""
    spec = _quadratic({"type": "source.ramp", "slope": -1}, options={"algebraic_max_iter": 20})
    spec["blocks"]["bias"] = {"type": "source.constant", "value": 0.5}
    spec["blocks"]["csum"] = {"type": "math.sum", "signs": "++"}
    spec["connect"] = ["c.out -> csum.in1", "bias.out -> csum.in2", "csum.out -> [sum.in1, rec.c]",
                       "sum.out -> [sq.in1, sq.in2, rec.y]", "sq.out -> sum.in2"]
    with pytest.raises(BlockRuntimeError) as err:
        run_spec(tmp_path, spec, out_dir=tmp_path / "out")
    text = str(err.value)
    assert "algebraic loop sum.out -> sq.in1 -> sq.out -> sum.in2 -> sum.out not solved" in text
    assert "t = 0.8 s" in text and "after 20 Newton iterations" in text and "residual" in text
    assert err.value.loop.startswith("sum.out") and err.value.iterations == 20
    assert err.value.time == pytest.approx(0.8)
    kept = err.value.result
    np.testing.assert_allclose(kept.time, np.arange(8) * 0.1, atol=1e-12)  # t = 0 ... 0.7
    c = kept["rec.c"]
    np.testing.assert_allclose(kept["rec.y"], (np.sqrt(1 + 4 * c) - 1) / 2, rtol=1e-10, atol=1e-14)
    assert json.loads((tmp_path / "out" / "meta.json").read_text())["status"] == "failed"


def test_max_iter_one_is_not_enough_for_a_linear_loop(tmp_path):
    with pytest.raises(BlockRuntimeError, match=rf"algebraic loop {CYCLE} not solved.*after 1 Newton "
                                                r"iteration \(algebraic_max_iter = 1\)"):
        run_spec(tmp_path, _feedback(options={"algebraic_max_iter": 1, "algebraic_tol": "1e-14"}))


def test_loop_without_any_solution_fails_at_the_first_pass(tmp_path):
    # y = -1 - y^2 has no real root: Newton wanders until the iteration limit
    spec = _quadratic({"type": "source.constant", "value": -1})
    with pytest.raises(BlockRuntimeError, match=r"algebraic loop sum\.out -> sq\.in1 .* not solved") as err:
        run_spec(tmp_path, spec)
    assert err.value.time == 0


def test_default_is_a_compile_error_naming_the_option(tmp_path):
    spec = _feedback()
    del spec["options"]
    with pytest.raises(DiagramError, match=r"algebraic loop: sum\.out -> gain\.in.*"
                                           r"options: \{algebraic_loops: solve\}"):
        compile_spec(tmp_path, spec)
    spec["options"] = {"algebraic_loops": "error"}
    with pytest.raises(DiagramError, match="algebraic_loops: solve"):
        compile_spec(tmp_path, spec)


@pytest.mark.parametrize("key, value, message", [
    ("algebraic_loops", "maybe", "options.algebraic_loops: 'maybe' is not one of error, solve"),
    ("algebraic_tol", -1, "options.algebraic_tol: -1 is not a number > 0"),
    ("algebraic_tol", "tight", "options.algebraic_tol: 'tight' is not a number > 0"),
    ("algebraic_max_iter", 0, "options.algebraic_max_iter: 0 is not a whole number >= 1"),
    ("algebraic_max_iter", 2.5, "options.algebraic_max_iter: 2.5 is not a whole number >= 1"),
])
def test_bad_option_values_are_rejected(tmp_path, key, value, message):
    with pytest.raises(DiagramError, match=message.replace(".", r"\.").replace(">", ".")):
        compile_spec(tmp_path, _feedback(options={key: value}))


def test_engine_falls_back_to_python_naming_the_loop(tmp_path):
    model = compile_spec(tmp_path, _feedback())
    assert model.engine == "python"
    assert f"algebraic loop {CYCLE} is solved by Newton's method" in model.engine_reason
    assert model.meta()["engine_reason"] == model.engine_reason
    with pytest.raises(DiagramError, match=rf"engine 'native' is not possible: algebraic loop {CYCLE}"):
        compile_spec(tmp_path, _feedback(options={"engine": "native"}))
    with pytest.raises(DiagramError, match="engine 'native' is not possible: algebraic loop"):
        compile_spec(tmp_path, _feedback(), engine="native")


def test_a_loop_free_diagram_is_unchanged_by_the_option(tmp_path):
    spec = _feedback()
    spec["connect"][-1] = "ref.out -> gain.in"
    spec["connect"][1] = "sum.out -> rec.y"
    spec["connect"].append("gain.out -> sum.in2")
    model = compile_spec(tmp_path, spec)
    assert model.graph.loops == [] and "algebraic_loops" not in model.meta()


# ----------------------------------------------------------------------------- FMU in the loop
@pytest.mark.parametrize("version", [2, 3])
def test_feedthrough_fmu_in_a_loop(tmp_path, fmus, version):  # noqa: F811 - the fixture
    """u = r - g yd, yd = x + D u (the lag's feedthrough output): at each communication
    point u = (r - g x) / (1 + g D), then doStep with u held."""
    K, T, D, g, r, h = 2.0, 0.2, 0.5, 1.5, 1.0, 0.01
    spec = {
        "name": "fmu_loop",
        "time": {"stop": 0.5, "step": h},
        "options": {"algebraic_loops": "solve"},
        "blocks": {
            "lag": {"type": "fmu", "path": str(fmus.lag(version)), "start": {"K": K, "T": T, "D": D}},
            "r": {"type": "source.constant", "value": r},
            "err": {"type": "math.sum", "signs": "+-"},
            "g": {"type": "math.gain", "k": g},
            "rec": {"type": "sink.recorder"},
        },
        "connect": ["r.out -> err.in1", "err.out -> [lag.u, rec.u]", "lag.yd -> [g.in, rec.yd]",
                    "g.out -> err.in2"],
    }
    model = compile_spec(tmp_path, spec)
    assert model.engine == "python" and "lag.yd" in model.engine_reason
    result = model.run()
    a = np.exp(-h / T)
    x, yd, u = 0.0, [], []
    for _ in range(51):
        u.append((r - g * x) / (1 + g * D))
        yd.append(x + D * u[-1])
        x = a * x + (1 - a) * K * u[-1]
    np.testing.assert_allclose(result["rec.u"], u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result["rec.yd"], yd, rtol=0, atol=1e-12)


def test_nan_from_outside_the_loop_is_reported_by_block_or_kept(tmp_path):
    """A member whose loop input is NaN is not iterated: the run's non-finite check names
    the block, and with nonfinite="keep" the other members run on."""
    from simwire.errors import NonFiniteError
    spec = _feedback(source={"type": "math.product", "ops": "*/"})
    spec["blocks"].update({"num": {"type": "source.constant", "value": 1.0},
                           "den": {"type": "source.constant", "value": 1.0}})
    spec["connect"] += ["num.out -> ref.in1", "den.out -> ref.in2"]
    # member 1 gets ref = 0/0
    batch = Batch(size=3, values={"num.value": [1.0, 0.0, 3.0], "den.value": [1.0, 0.0, 1.0]})
    model = compile_spec(tmp_path, spec, batch=batch)
    with pytest.raises(NonFiniteError, match="block 'ref'"):
        model.run()
    result = model.run(nonfinite="keep")
    y = result["rec.y"]
    np.testing.assert_allclose(y[:, 0], 0.25, rtol=1e-12)
    np.testing.assert_allclose(y[:, 2], 0.75, rtol=1e-12)
    assert np.isnan(y[:, 1]).all()


def test_the_batch_member_without_a_solution_is_named(tmp_path):
    spec = _quadratic({"type": "source.constant", "value": 2})
    with pytest.raises(BlockRuntimeError, match=r"sum\.in2 -> sum\.out not solved \(batch member 1\)"):
        run_spec(tmp_path, spec, batch=Batch(size=3, values={"c.value": [2.0, -1.0, 6.0]}))
