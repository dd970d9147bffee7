"""FMU import: FMI 2.0/3.0 co-simulation FMUs as ``type: fmu`` blocks.

The FMUs are built here from C (tests/fmu_fixtures.py): a first-order lag whose doStep is
the exact zero-order-hold solution, so every expected value below is a closed-form
formula or a recurrence written in the test, never the block's own output.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from simwire.block import Block, Param, Port
from simwire.compiler import Batch
from simwire.errors import DiagramError, FMUError, SimulationInterrupted, BlockRuntimeError

from conftest import compile_spec, leftovers, run_spec, write_diagram
from fmu_fixtures import calls, fmu_log, fmus  # noqa: F401 - pytest fixtures

H = 0.01


def _spec(fmu_path, blocks=None, connect=None, stop=1.0, step=H, **lag):
    spec_blocks = {"lag": {"type": "fmu", "path": str(fmu_path), **lag}}
    spec_blocks.update(blocks or {})
    return {"name": "fmu_test", "time": {"stop": stop, "step": step}, "blocks": spec_blocks,
            "connect": connect or []}


def _source(value):
    return {"u": {"type": "source.constant", "value": value}, "rec": {"type": "sink.recorder"}}


def _ramp(slope=1.0):
    return {"u": {"type": "source.ramp", "slope": slope}, "rec": {"type": "sink.recorder"}}


WIRED = ["u.out -> lag.u", "lag.y -> rec.y"]


class _InterruptAt(Block):
    """Test block: passes its input through and raises KeyboardInterrupt at ``time``."""

    type_name = "test.interrupt_at"
    inputs = (Port("in", None),)
    output_ports = (Port("out", None),)
    params = (Param("time", 0.5),)

    def outputs(self, t, x, u, p):
        if t >= p.time - 1e-12:
            raise KeyboardInterrupt
        return (u[0],)


# ----------------------------------------------------------------------------- ports
@pytest.mark.parametrize("version", [2, 3])
def test_ports_units_and_feedthrough_come_from_the_model_description(tmp_path, fmus, version):
    model = compile_spec(tmp_path, _spec(fmus.lag(version), _source(1.0), WIRED))
    blk = model.graph.blocks["lag"]
    assert [p.name for p in blk.inputs] == ["u", "hold"]
    outs = ["y", "yd", "steps"] + (["yv"] if version == 3 else [])
    assert blk.output_names() == outs
    assert blk.port("u", "in").unit == "V" and blk.port("y", "out").unit == "rad"
    assert blk.port("u", "in").doc == "input voltage"
    if version == 3:
        assert blk.out_widths["yv"] == 2
    assert blk.input_names() == ["u"]  # hold is left open: it keeps its start value
    assert blk.feeds() == {"y": set(), "yd": {"u"}, "steps": set(), **({"yv": set()} if version == 3 else {})}
    # no dependencies attribute: FMI's default, every output depends on every (wired) input
    nodeps = compile_spec(tmp_path, _spec(fmus.lag(version, deps=False), _source(1.0), ["u.out -> lag.u"]))
    assert all(ins == {"u"} for ins in nodeps.graph.blocks["lag"].feeds().values())


def test_rename_gives_ports_new_names_and_bad_renames_are_reported(tmp_path, fmus):
    spec = _spec(fmus.lag(2), _source(1.0), ["u.out -> lag.voltage", "lag.angle -> rec.angle"],
                 rename={"inputs": {"u": "voltage"}, "outputs": {"y": "angle"}})
    result = run_spec(tmp_path, spec)
    a = np.exp(-H / 1.0)  # defaults K = 1, T = 1, x0 = 0: x_k = 1 - a**k for u = 1
    np.testing.assert_allclose(result["rec.angle"], 1 - a ** np.arange(101), rtol=0, atol=1e-12)
    bad = _spec(fmus.lag(2), _source(1.0), ["u.out -> lag.u"],
                rename={"inputs": {"uu": "v", "hold": "9x"}, "outputs": {"yd": "y"}})
    with pytest.raises(DiagramError) as err:
        compile_spec(tmp_path, bad)
    text = str(err.value)
    assert "no input 'uu'; did you mean u?" in text
    assert "'9x' is not a port name" in text
    assert "outputs 'y' and 'yd' would both be port 'y'" in text


def test_units_reach_the_compiler(tmp_path, fmus):
    spec = _spec(fmus.lag(2), {**_source(1.0), "motor": {"type": "motor.dc"}},
                 ["u.out -> lag.u", "lag.y -> motor.voltage", "motor.angle -> rec.a"])
    with pytest.raises(DiagramError, match=r"unit mismatch: cannot connect lag.y \(rad, \[angle\]\) "
                                           r"to motor.voltage \(V, \[mass\] \* \[length\] \*\* 2 / "
                                           r"\[time\] \*\* 3 / \[current\]\)"):
        compile_spec(tmp_path, spec)


# ----------------------------------------------------------------------------- exact results
@pytest.mark.parametrize("version", [2, 3])
def test_lag_with_constant_input_equals_the_closed_form(tmp_path, fmus, version):
    K, T, x0, c = 2.0, 0.3, 0.5, 1.5
    spec = _spec(fmus.lag(version), _source(c),
                 ["u.out -> lag.u", "lag.y -> rec.y", "lag.steps -> rec.steps"]
                 + (["lag.yv -> rec.yv"] if version == 3 else []),
                 start={"K": K, "T": "0.6/2", "x0": x0})
    result = run_spec(tmp_path, spec)
    t = result.time
    np.testing.assert_allclose(t, np.arange(101) * H, atol=1e-15)
    exact = K * c + (x0 - K * c) * np.exp(-t / T)   # x(t) for u held at c, sampled exactly
    np.testing.assert_allclose(result["rec.y"], exact, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(result["rec.steps"], np.arange(101))
    if version == 3:
        np.testing.assert_allclose(result["rec.yv"], np.column_stack([exact, 2 * exact]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("version", [2, 3])
def test_integrator_of_a_ramp_equals_the_zoh_sum(tmp_path, fmus, version):
    """T = 0 makes the FMU an integrator: y(t_k) = x0 + K h^2 k (k - 1) / 2 for u = t held."""
    spec = _spec(fmus.lag(version), _ramp(), WIRED, start={"K": 3, "T": 0, "x0": -1})
    result = run_spec(tmp_path, spec)
    k = np.arange(101)
    np.testing.assert_allclose(result["rec.y"], -1 + 3 * H * H * k * (k - 1) / 2, rtol=0, atol=1e-12)


@pytest.mark.parametrize("version", [2, 3])
def test_multirate_exchanges_every_step_multiple_steps(tmp_path, fmus, version):
    spec = _spec(fmus.lag(version), _ramp(), WIRED + ["lag.steps -> rec.steps"],
                 start={"K": 1, "T": 0}, step_multiple=5)
    result = run_spec(tmp_path, spec)
    Hc = 5 * H
    j = np.arange(101) // 5   # the last communication point at or before t_k
    # inputs sampled at t_j = j Hc and held for Hc; outputs held between points
    np.testing.assert_allclose(result["rec.y"], Hc * Hc * j * (j - 1) / 2, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(result["rec.steps"], j)


# ----------------------------------------------------------------------------- exchange order
@pytest.mark.parametrize("version", [2, 3])
def test_declared_feedthrough_sees_this_instants_input(tmp_path, fmus, version):
    """yd = x + D u: with the dependency declared the FMU is ordered after its source
    (listed after it in the file) and reads u(t_k).  Without declared dependencies FMI's
    default applies (every output depends on every input), so it reads u(t_k) too (it
    read the u of the last exchange, u(t_{k-1}), when simwire took "undeclared" as "no
    dependency")."""
    connect = ["u.out -> lag.u", "lag.yd -> rec.yd"]
    blocks = _ramp(2.0)
    t = np.arange(101) * H
    for deps in (True, False):  # declared, or FMI's default: both read u(t_k)
        spec = _spec(fmus.lag(version, deps=deps), blocks, connect, start={"K": 0, "D": 1})
        result = run_spec(tmp_path, spec)
        np.testing.assert_allclose(result["rec.yd"], 2 * t, rtol=0, atol=1e-12)


@pytest.mark.parametrize("version", [2, 3])
def test_feedback_loop_without_declared_dependencies_closes_with_one_step_delay(tmp_path, fmus, version):
    """Outputs declared to depend on no input (``dependencies=""``, the ``nofeed``
    variant) close a loop with one communication step of delay.  (This test used the
    ``nodeps`` variant: an output without a ``dependencies`` attribute now depends on
    every input, FMI's default, so that same loop is an algebraic loop, asserted below.)"""
    K, T, D, r = 2.0, 0.2, 0.5, 1.0
    blocks = {"r": {"type": "source.constant", "value": r}, "err": {"type": "math.sum", "signs": "+-"},
              "rec": {"type": "sink.recorder"}}
    connect = ["r.out -> err.in1", "err.out -> lag.u", "lag.yd -> [err.in2, rec.yd]", "err.out -> rec.u"]
    result = run_spec(tmp_path, _spec(fmus.lag(version, feedthrough=False), blocks, connect,
                                      start={"K": K, "T": T, "D": D}))
    # the master's schedule, written out: yd_k from the FMU's state and the u set at the
    # previous exchange, then u_k = r - yd_k, then doStep with u_k held
    a = np.exp(-H / T)
    x, u_prev, yd, u = 0.0, 0.0, [], []
    for _ in range(101):
        yd.append(x + D * u_prev)
        u.append(r - yd[-1])
        x, u_prev = a * x + (1 - a) * K * u[-1], u[-1]
    np.testing.assert_allclose(result["rec.yd"], yd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result["rec.u"], u, rtol=0, atol=1e-12)
    # the same loop through a declared dependency, or through FMI's default one, is an
    # algebraic loop
    for deps in (True, False):
        with pytest.raises(DiagramError, match=r"algebraic loop.*lag\.yd"):
            compile_spec(tmp_path, _spec(fmus.lag(version, deps=deps), blocks, connect))


# ----------------------------------------------------------------------------- start values
def test_start_values_boolean_and_unconnected_inputs(tmp_path, fmus):
    # u left open keeps its start value 2; hold = true freezes the state at x0
    spec = _spec(fmus.lag(2), {"rec": {"type": "sink.recorder"}}, ["lag.y -> rec.y"],
                 start={"u": 2, "x0": 0.25, "T": 0.5})
    t = np.arange(101) * H
    y = run_spec(tmp_path, spec)["rec.y"]
    np.testing.assert_allclose(y, 2 + (0.25 - 2) * np.exp(-t / 0.5), rtol=0, atol=1e-12)
    spec["blocks"]["lag"]["start"]["hold"] = True
    np.testing.assert_allclose(run_spec(tmp_path, spec)["rec.y"], 0.25, rtol=0, atol=0)


@pytest.mark.parametrize("version", [2, 3])
def test_boolean_input_from_a_signal(tmp_path, fmus, version):
    """A boolean input is true where the signal is non-zero (0.3 included)."""
    blocks = {**_source(1.0), "hold": {"type": "source.step", "time": 0.5, "final": 0.3}}
    spec = _spec(fmus.lag(version), blocks, ["u.out -> lag.u", "hold.out -> lag.hold", "lag.y -> rec.y"])
    y = run_spec(tmp_path, spec)["rec.y"]
    t = np.arange(101) * H
    frozen = 1 - np.exp(-0.5)  # the state at t = 0.5, where hold becomes true
    np.testing.assert_allclose(y, np.where(t <= 0.5 + 1e-12, 1 - np.exp(-t), frozen), rtol=0, atol=1e-12)


def test_set_overrides_a_start_value_and_expressions_use_diagram_parameters(tmp_path, fmus):
    spec = _spec(fmus.lag(2), _source(1.0), WIRED, start={"K": "2*g", "T": 0.5})
    spec["parameters"] = {"g": 2}
    t = np.arange(101) * H
    assert np.allclose(run_spec(tmp_path, spec)["rec.y"], 4 * (1 - np.exp(-t / 0.5)), atol=1e-12)
    result = run_spec(tmp_path, spec, overrides={"lag.start.K": "3", "lag.start.x0": "1"})
    np.testing.assert_allclose(result["rec.y"], 3 + (1 - 3) * np.exp(-t / 0.5), rtol=0, atol=1e-12)


def test_bad_start_values_are_reported_with_the_fmu_and_its_variables(tmp_path, fmus):
    spec = _spec(fmus.lag(2), _source(1.0), ["u.out -> lag.u"],
                 start={"Kp": 1, "y": 2, "T": "2*nothing", "hold": "yes"})
    with pytest.raises(DiagramError) as err:
        compile_spec(tmp_path, spec)
    text = str(err.value)
    assert "4 problems" in text
    assert "FMU 'lag2.fmu' has no variable 'Kp'; did you mean K?" in text
    assert "variables that take a start value: u, hold, K, T, D, x0, fail_time, tag" in text
    assert "start value for 'y'" in text and "output variable" in text
    assert "start value for 'T'" in text and "nothing" in text
    assert "start value for 'hold'" in text
    lines = write_diagram(tmp_path, spec).read_text().splitlines()
    kp_line = next(i for i, line in enumerate(lines, 1) if line.strip().startswith("Kp:"))
    assert f"d.yaml:{kp_line}: block 'lag'" in text


# ----------------------------------------------------------------------------- batches
def test_a_batch_runs_one_instance_per_member_with_its_own_inputs_and_starts(tmp_path, fmus, fmu_log):
    spec = _spec(fmus.lag(2), _source(1.0), ["u.out -> lag.u", "lag.y -> rec.y"], start={"T": 0.4})
    batch = Batch(size=3, values={"u.value": [1.0, -2.0, 0.5], "lag.start.K": [1.0, 2.0, 3.0]})
    y = run_spec(tmp_path, spec, batch=batch).signal("rec.y")[:, :, 0]
    t = np.arange(101) * H
    for b, (c, K) in enumerate([(1.0, 1.0), (-2.0, 2.0), (0.5, 3.0)]):
        np.testing.assert_allclose(y[:, b], K * c * (1 - np.exp(-t / 0.4)), rtol=0, atol=1e-12)
    log = calls(fmu_log)
    assert sorted(log) == sorted([(e, f"lag[{b}]") for b in range(3) for e in ("instantiate", "free")])
    assert [e for e, _ in log[:3]] == ["instantiate"] * 3


def test_a_batch_of_a_variable_that_is_not_settable_or_named_wrongly(tmp_path, fmus):
    spec = _spec(fmus.lag(2), _source(1.0), ["u.out -> lag.u"])
    with pytest.raises(DiagramError, match=r"batch parameter 'lag.K'.*vary its start value as lag.start.K"):
        compile_spec(tmp_path, spec, batch=Batch(size=2, values={"lag.K": [1, 2]}))
    with pytest.raises(DiagramError, match=r"batch parameter 'lag.start.steps'.*takes no start value"):
        compile_spec(tmp_path, spec, batch=Batch(size=2, values={"lag.start.steps": [1, 2]}))


def test_once_per_process_fmus_refuse_a_batch(tmp_path, fmus):
    spec = _spec(fmus.lag(2, once_per_process=True), _source(1.0), ["u.out -> lag.u"])
    compile_spec(tmp_path, spec)  # a single run is fine
    with pytest.raises(DiagramError, match=r"instantiated only once per process.*batch of 2"):
        compile_spec(tmp_path, spec, batch=Batch(size=2, values={"u.value": [1, 2]}))


# ----------------------------------------------------------------------------- faulty FMUs
def test_missing_fmu_file(tmp_path):
    with pytest.raises(DiagramError, match=r"block 'lag'.*'path'.*'missing.fmu' not found; searched"):
        compile_spec(tmp_path, _spec("missing.fmu", _source(1.0), ["u.out -> lag.u"]))


def test_fmu_found_along_the_data_path(tmp_path, fmus, monkeypatch):
    monkeypatch.setenv("SIMWIRE_DATA_PATH", str(fmus.lag(2).parent))
    diagram_dir = tmp_path / "elsewhere"
    diagram_dir.mkdir()
    model = compile_spec(diagram_dir, _spec("lag2.fmu", _source(1.0), ["u.out -> lag.u"]))
    assert model.graph.blocks["lag"].p.path == fmus.lag(2).resolve()


def test_archives_that_are_not_fmus(tmp_path, fmus):
    text = tmp_path / "text.fmu"
    text.write_text("not a zip")
    cases = [(text, "is not an FMU: not a zip archive"),
             (fmus.without_model_description(), "no modelDescription.xml"),
             (fmus.other_platform(), r"no binary for this platform \([^)]+\): binaries/\S+/Lag2\.\S+ "
                                     r"is missing; it has binaries for: win64, darwin64")]
    for path, message in cases:
        with pytest.raises(DiagramError, match=rf"block 'lag': FMU '{path.name}' .*{message}"):
            compile_spec(tmp_path, _spec(path, _source(1.0), ["u.out -> lag.u"]))


def test_model_exchange_only_and_invalid_model_descriptions(tmp_path, fmus):
    from fmu_fixtures import model_description_2, write_fmu
    lib = fmus.library(2)
    me = re.sub(r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="Lag2"/>', model_description_2())
    assert "ModelExchange" in me and "CoSimulation" not in me
    broken = model_description_2().replace('causality="input"', 'causality="sideways"', 1)
    # a model-exchange-only FMU is imported as model exchange (tests/test_fmu_me.py); asking
    # for co-simulation names what it has
    for name, xml, message, asked in (
            ("me.fmu", me, "has no co-simulation interface .it has only model exchange", {"interface": "co-simulation"}),
            ("broken.fmu", broken, "modelDescription.xml is not valid", {})):
        path = write_fmu(tmp_path / name, xml, {"binaries/linux64/Lag2.so": lib})
        with pytest.raises(DiagramError, match=message):
            compile_spec(tmp_path, _spec(path, _source(1.0), ["u.out -> lag.u"], **asked))


@pytest.mark.parametrize("kind, message", [
    ("dotdot", r"member 'resources/\.\./\.\./evil.txt' points outside the archive"),
    ("absolute", r"member '/tmp/simwire_evil_absolute.txt' has an absolute path"),
    ("symlink", r"member 'resources/link' is a symbolic link")])
def test_hostile_archives_are_refused_before_anything_is_written(tmp_path, fmus, kind, message, private_tmp):
    path = fmus.malicious(kind)
    with pytest.raises(DiagramError, match=rf"FMU 'evil_{kind}.fmu' is refused as unsafe: {message}"):
        compile_spec(tmp_path, _spec(path, _source(1.0), ["u.out -> lag.u"]))
    assert not leftovers(private_tmp)
    assert not (path.parent.parent / "evil.txt").exists()
    assert not Path("/tmp/simwire_evil_absolute.txt").exists()


def test_extraction_checks_again_and_cleans_up(fmus, private_tmp):
    """An archive swapped for a hostile one after compiling is still refused."""
    from simwire.fmus._fmi_archive import ArchiveError, check_archive, extract
    good = check_archive(fmus.lag(2))
    folder = extract(good)
    assert (folder / "modelDescription.xml").is_file() and not any(p.is_symlink() for p in folder.rglob("*"))
    swapped = type(good)(fmus.malicious("dotdot"), good.names)
    with pytest.raises(ArchiveError, match="points outside"):
        extract(swapped)
    assert list(private_tmp.iterdir()) == [folder]  # the failed extraction left nothing


@pytest.mark.parametrize("version", [2, 3])
def test_dostep_error_names_fmu_function_and_time_and_keeps_results(tmp_path, fmus, fmu_log, private_tmp,
                                                                     version):
    out = tmp_path / "out"
    spec = _spec(fmus.lag(version), _source(1.0), ["u.out -> lag.u", "lag.y -> rec.y"],
                 start={"fail_time": 0.5})
    with pytest.raises(FMUError) as err:
        run_spec(tmp_path, spec, out_dir=out)
    exc = err.value
    assert (exc.fmu, exc.function) == (f"lag{version}.fmu", f"fmi{version}DoStep")
    assert exc.time == pytest.approx(0.5)
    text = str(exc)
    assert text.startswith(f"FMU 'lag{version}.fmu', fmi{version}DoStep(), t = 0.5 s: "
                           f"returned status 3 (error)")
    assert "block 'lag', instance 'lag'" in text
    assert "the FMU logged: [error] simulated failure at t = 0.5" in text
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 0], np.arange(51) * H, atol=1e-12)      # t = 0 ... 0.5
    np.testing.assert_allclose(table[:, 1], 1 - np.exp(-table[:, 0]), rtol=0, atol=1e-12)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "failed" and "DoStep" in meta["reason"]
    assert calls(fmu_log) == [("instantiate", "lag"), ("free", "lag")]
    assert not leftovers(private_tmp)


@pytest.mark.parametrize("version", [2, 3])
def test_the_failing_batch_member_is_named_with_its_own_log(tmp_path, fmus, fmu_log, version):
    spec = _spec(fmus.lag(version), _source(1.0), ["u.out -> lag.u", "lag.y -> rec.y"])
    batch = Batch(size=3, values={"lag.start.fail_time": [-1, 0.3, -1]})
    with pytest.raises(FMUError) as err:
        run_spec(tmp_path, spec, batch=batch)
    text = str(err.value)
    assert f"fmi{version}DoStep(), t = 0.3 s" in text and "instance 'lag[1]'" in text
    assert text.count("simulated failure") == 1
    assert err.value.result.signal("rec.y").shape == (31, 3, 1)  # t = 0 ... 0.3 for every member
    assert Counter(e for e, _ in calls(fmu_log)) == {"instantiate": 3, "free": 3}


def test_cli_reports_fmu_errors_without_traceback(tmp_path, fmus, capsys):
    from simwire.cli import main
    spec = _spec(fmus.lag(2), _source(1.0), ["u.out -> lag.u", "lag.y -> rec.y"], start={"fail_time": 0.2})
    path = write_diagram(tmp_path, spec)
    assert main(["run", str(path), "-o", str(tmp_path / "o"), "-q"]) == 1
    err = capsys.readouterr().err
    assert "fmi2DoStep(), t = 0.2 s" in err and "Traceback" not in err
    spec["blocks"]["lag"]["path"] = str(fmus.other_platform())
    assert main(["check", str(write_diagram(tmp_path, spec))]) == 2
    assert "no binary for this platform" in capsys.readouterr().err


# ----------------------------------------------------------------------------- cleanup
@pytest.mark.parametrize("how", ["completed", "other block fails", "ctrl-c"])
def test_instances_and_folders_are_always_freed(tmp_path, fmus, fmu_log, private_tmp, how):
    blocks = _source(1.0)
    connect = ["u.out -> lag.u", "lag.y -> f.in", "f.out -> rec.y"]
    if how == "completed":
        blocks["f"] = {"type": "math.gain", "k": 1.0}
    elif how == "other block fails":
        blocks["f"] = {"type": "test.fault", "time": 0.3}
    else:
        blocks["f"] = {"type": "test.interrupt_at", "time": 0.3}
    lag = fmus.lag(3)
    spec = _spec(lag, blocks, connect)
    batch = Batch(size=2, values={"u.value": [1.0, 2.0]})
    expected = {"completed": None, "other block fails": BlockRuntimeError,
                "ctrl-c": SimulationInterrupted}[how]
    if expected is None:
        run_spec(tmp_path, spec, batch=batch)
    else:
        with pytest.raises(expected):
            run_spec(tmp_path, spec, batch=batch)
    counts = Counter(event for event, _ in calls(fmu_log))
    assert counts == {"instantiate": 2, "free": 2}
    # what is left is the archive's one extraction, which later runs in the process share
    # and which goes when Python exits
    from simwire.fmus import _fmi_archive
    [shared] = _fmi_archive._SHARED.values()
    assert list(private_tmp.iterdir()) == [shared]
    run_spec(tmp_path, _spec(lag, _source(1.0), ["u.out -> lag.u", "lag.y -> rec.y"]))
    assert list(private_tmp.iterdir()) == [shared]
    _fmi_archive._remove_shared()
    assert not list(private_tmp.iterdir())


def test_a_model_runs_twice_with_fresh_instances(tmp_path, fmus, fmu_log):
    model = compile_spec(tmp_path, _spec(fmus.lag(2), _source(1.0), ["u.out -> lag.u", "lag.y -> rec.y"],
                                         instance_name="motor"))
    first, second = model.run(), model.run()
    np.testing.assert_array_equal(first["rec.y"], second["rec.y"])
    assert calls(fmu_log) == [("instantiate", "motor"), ("free", "motor")] * 2


@pytest.mark.parametrize("version", [2, 3])
def test_string_start_values(tmp_path, fmus, version):
    spec = _spec(fmus.lag(version), _source(1.0), ["u.out -> lag.u", "lag.steps -> rec.steps"],
                 start={"tag": "abcd"})
    np.testing.assert_array_equal(run_spec(tmp_path, spec)["rec.steps"], 4 + np.arange(101))
    spec["blocks"]["lag"]["start"]["tag"] = 12
    with pytest.raises(DiagramError, match="'tag' is a string variable; give it text"):
        compile_spec(tmp_path, spec)
