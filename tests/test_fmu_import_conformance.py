"""FMU import against the FMI standard (issue 12, import side).

The FMUs are built here from C (tests/fmu_fixtures.py, the *conformance* variant of the
lag): expected values are closed-form formulas of the lag, FMPy's own simulation of the
same FMU (``fmpy.simulate_fmu``, the reference for what an importer does when an FMU asks
to terminate), or the limits of the C integer types (``numpy.iinfo``).

A  an FMU asking to terminate ends the run normally, its last sample kept
B  archives with byte-identical duplicate members are accepted, differing ones refused
C  ``log: true`` / ``--fmu-log``: loggingOn, messages on the terminal and in ``simwire.fmu``
D  inputs set in initialization mode; undeclared dependencies mean "all inputs"
E  integer inputs out of their type's range, start values out of min/max
F  messages for scheduled-execution-only and sources-only FMUs
"""

from __future__ import annotations

import json
import logging
from collections import Counter

import numpy as np
import pytest

from simwire.cbuild import find_compiler
from simwire.compiler import Batch
from simwire.errors import DiagramError, FMUError

from conftest import compile_spec, leftovers, run_spec, write_diagram
from fmu_fixtures import (calls, conformance_description, fmu_log, fmus, model_description_3,  # noqa: F401
                          platform_dir, write_fmu, WIRED, constant_source, lag_spec)

H = 0.01
native = pytest.mark.skipif(find_compiler() is None, reason="no C compiler for the native engine")
ENGINES = ["python", pytest.param("native", marks=native)]


def _spec(path, blocks=None, connect=None, stop=1.0, **lag):
    return lag_spec(path, blocks, connect, stop, step=H, name="conformance", **lag)


#: also in a worker process (``isolate: true``, on the Python master)
WITH_ISOLATED = [*ENGINES, "isolated"]


def _run(tmp_path, spec, engine, **kw):
    if engine == "isolated":
        spec = {**spec, "blocks": {**spec["blocks"], "lag": {**spec["blocks"]["lag"], "isolate": True}}}
        engine = "python"
    model = compile_spec(tmp_path, spec, engine=engine, batch=kw.pop("batch", None))
    if engine == "native":
        assert model.engine == "native", model.engine_reason
    return model.run(**kw)


# ----------------------------------------------------------------------------- A: termination
def _fmpy_reference(path, terminate_time, interval):
    """FMPy's simulation of the same FMU with u = 1: where it stops and its last y."""
    import fmpy
    result = fmpy.simulate_fmu(str(path), stop_time=1.0, output_interval=interval, output=["y"],
                               start_values={"terminate_time": terminate_time, "u": 1.0})
    return float(result["time"][-1]), float(result["y"][-1]), len(result)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("engine", WITH_ISOLATED)
@pytest.mark.parametrize("multiple", [1, 3])
def test_an_fmu_asking_to_terminate_ends_the_run_normally_with_its_last_sample(
        tmp_path, fmus, fmu_log, version, engine, multiple):
    path = fmus.conformance(version)
    out = tmp_path / "out"
    spec = _spec(path, constant_source(1.0), WIRED, start={"terminate_time": 0.5}, step_multiple=multiple)
    result = _run(tmp_path, spec, engine, out_dir=out)
    # the doStep from the first communication point at or after 0.5 asks; it reaches one
    # communication step H = multiple * h later, and the run ends there with that sample
    step_from = np.ceil(0.5 / (multiple * H) - 1e-9) * multiple * H
    end = step_from + multiple * H
    t = np.arange(round(end / H) + 1) * H
    np.testing.assert_allclose(result.time, t, rtol=0, atol=1e-12)
    # the lag with u = 1 held, K = T = 1, sampled at its communication points (held between)
    held = np.floor(t / (multiple * H) + 1e-9) * multiple * H
    np.testing.assert_allclose(result["rec.y"], 1 - np.exp(-held), rtol=0, atol=1e-12)
    # a normal end: fmiTerminate, then freed (a failed instance is only freed)
    assert calls(fmu_log, terminate=True) == [("instantiate", "lag"), ("terminate", "lag"), ("free", "lag")]
    # FMPy, the reference importer, stops at the same time with the same last value
    t_fmpy, y_fmpy, _ = _fmpy_reference(path, 0.5, multiple * H)
    assert result.time[-1] == pytest.approx(t_fmpy, abs=1e-9)
    assert result["rec.y"][-1] == pytest.approx(y_fmpy, abs=1e-12)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "terminated" and meta["t_end"] == pytest.approx(end, abs=1e-12)
    ended = meta["terminated_by"]
    assert (ended["block"], ended["instance"]) == ("lag", "lag")
    assert ended["time"] == pytest.approx(end, abs=1e-12)
    assert ended["step_from"] == pytest.approx(step_from, abs=1e-12)
    assert "asked to end the simulation" in meta["reason"] and "SIGTERM" not in meta["reason"]
    table = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert table.shape[0] == len(t)  # every sample, the last one included, on disk too


@pytest.mark.parametrize("engine", WITH_ISOLATED)
def test_a_discard_without_a_termination_request_is_still_an_error(tmp_path, fmus, fmu_log, engine):
    spec = _spec(fmus.conformance(2), constant_source(1.0), WIRED, start={"discard_time": 0.3})
    with pytest.raises(FMUError) as err:
        _run(tmp_path, spec, engine)
    assert str(err.value).startswith("FMU 'conf2.fmu', fmi2DoStep(), t = 0.3 s: returned status 2 (discard)")
    assert len(err.value.result.time) == 31  # t = 0 ... 0.3
    assert calls(fmu_log, terminate=True) == [("instantiate", "lag"), ("free", "lag")]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("engine", ENGINES)
def test_a_request_in_the_last_step_still_says_terminated(tmp_path, fmus, version, engine):
    spec = _spec(fmus.conformance(version), constant_source(1.0), WIRED, start={"terminate_time": 0.99})
    result = _run(tmp_path, spec, engine)
    assert len(result.time) == 101 and result.meta["status"] == "terminated"
    assert result.meta["terminated_by"]["time"] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("engine", WITH_ISOLATED)
def test_in_a_batch_the_first_member_to_ask_ends_every_member(tmp_path, fmus, version, engine):
    spec = _spec(fmus.conformance(version), constant_source(1.0), WIRED)
    batch = Batch(size=3, values={"lag.start.terminate_time": [-1, 0.3, 0.6]})
    result = _run(tmp_path, spec, engine, batch=batch)
    assert result.signal("rec.y").shape == (32, 3, 1)  # t = 0 ... 0.31
    assert result.meta["terminated_by"]["instance"] == "lag[1]"
    np.testing.assert_allclose(result.signal("rec.y")[-1, :, 0], 1 - np.exp(-0.31), rtol=0, atol=1e-12)


def test_an_isolated_fmu_asking_to_terminate_ends_the_run_the_same_way(tmp_path, fmus):
    spec = _spec(fmus.conformance(3), constant_source(1.0), WIRED, start={"terminate_time": 0.5})
    inline = run_spec(tmp_path, spec)
    spec["blocks"]["lag"]["isolate"] = True
    isolated = run_spec(tmp_path, spec)
    np.testing.assert_array_equal(inline["rec.y"], isolated["rec.y"])
    assert isolated.meta["status"] == "terminated"
    assert isolated.meta["terminated_by"] == inline.meta["terminated_by"]
    spec["blocks"]["lag"]["start"]["terminate_time"] = 0.99  # the request in the last step
    assert run_spec(tmp_path, spec).meta["terminated_by"]["block"] == "lag"


def test_cli_run_exits_0_when_an_fmu_terminates(tmp_path, fmus, capsys):
    from simwire.cli import main
    spec = _spec(fmus.conformance(2), constant_source(1.0), WIRED, start={"terminate_time": 0.2})
    out = tmp_path / "o"
    assert main(["run", str(write_diagram(tmp_path, spec)), "-o", str(out), "-q"]) == 0
    err = capsys.readouterr().err
    assert "the run ended early" in err and "block 'lag'" in err and "Traceback" not in err
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "terminated" and meta["terminated_by"]["block"] == "lag"
    assert meta["t_end"] == pytest.approx(0.21, abs=1e-12)


# ----------------------------------------------------------------------------- B: duplicates
def test_byte_identical_duplicate_members_are_accepted(tmp_path, fmus, private_tmp):
    from simwire.fmus._fmi_archive import check_archive, extract, remove
    path = fmus.with_members("dup_same.fmu", [("extra/notes.txt", b"same bytes"),
                                              ("extra/notes.txt", b"same bytes"),
                                              ("resources/table.txt", b"1 2 3"),
                                              ("resources/table.txt", b"1 2 3")])
    archive = check_archive(path)
    assert archive.names.count("extra/notes.txt") == 1
    folder = extract(archive)
    try:
        assert (folder / "extra" / "notes.txt").read_bytes() == b"same bytes"
        assert (folder / "resources" / "table.txt").read_bytes() == b"1 2 3"
    finally:
        remove(folder)
    result = run_spec(tmp_path, _spec(path, constant_source(1.0), WIRED))
    np.testing.assert_allclose(result["rec.y"], 1 - np.exp(-result.time), rtol=0, atol=1e-12)
    assert not leftovers(private_tmp)


@pytest.mark.parametrize("member", ["extra/notes.txt", "resources/table.txt", "modelDescription.xml"])
def test_duplicate_members_that_differ_are_refused(tmp_path, fmus, member):
    path = fmus.with_members(f"dup_{member.replace('/', '_')}.fmu", [(member, b"one"), (member, b"two")])
    with pytest.raises(DiagramError, match=rf"refused as unsafe: member '{member}' appears .* "
                                           rf"with different contents"):
        compile_spec(tmp_path, _spec(path, constant_source(1.0), WIRED))


def test_a_duplicate_swapped_in_after_the_check_is_refused_when_extracting(fmus, private_tmp):
    from simwire.fmus._fmi_archive import ArchiveError, check_archive, extract
    same = fmus.with_members("dup_ok.fmu", [("extra/a.txt", b"x"), ("extra/a.txt", b"x")])
    checked = check_archive(same)
    differ = fmus.with_members("dup_bad.fmu", [("extra/a.txt", b"x"), ("extra/a.txt", b"y")])
    with pytest.raises(ArchiveError, match="different contents"):
        extract(type(checked)(differ, checked.names))
    assert not leftovers(private_tmp)


# ----------------------------------------------------------------------------- C: logging
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("engine", ENGINES)
def test_log_true_instantiates_with_logging_and_shows_the_messages(tmp_path, fmus, capsys, caplog,
                                                                    version, engine):
    spec = _spec(fmus.conformance(version), constant_source(3.0), WIRED, log=True)
    with caplog.at_level(logging.INFO, logger="simwire.fmu"):
        _run(tmp_path, spec, engine)
    err = capsys.readouterr().err
    assert "simwire: FMU block 'lag', instance 'lag' [ok] logAll: initialized with u = 3" in err
    records = [r for r in caplog.records if r.name == "simwire.fmu"]
    assert any("initialized with u = 3" in r.getMessage() and "instance 'lag'" in r.getMessage()
               and r.levelno == logging.INFO for r in records)
    # logging off (the default): the FMU is told so and logs nothing but errors
    caplog.clear()
    del spec["blocks"]["lag"]["log"]
    with caplog.at_level(logging.DEBUG, logger="simwire.fmu"):
        _run(tmp_path, spec, engine)
    assert "initialized with" not in capsys.readouterr().err
    assert not any("initialized with" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("engine", ENGINES)
def test_errors_quote_the_last_messages_also_those_logged_with_logging_on(tmp_path, fmus, engine):
    spec = _spec(fmus.conformance(3), constant_source(3.0), WIRED, log=True, start={"fail_time": 0.2})
    with pytest.raises(FMUError) as err:
        _run(tmp_path, spec, engine)
    text = str(err.value)
    assert "the FMU logged: [ok] initialized with u = 3; [error] simulated failure at t = 0.2" in text


def test_cli_fmu_log_turns_logging_on_for_every_fmu(tmp_path, fmus, capsys):
    from simwire.cli import main
    spec = _spec(fmus.conformance(2), {**constant_source(2.0), "lag2": {"type": "fmu", "path": str(fmus.conformance(3))}},
                 WIRED + ["u.out -> lag2.u", "lag2.y -> rec.y2"])
    path = write_diagram(tmp_path, spec)
    assert main(["run", str(path), "-o", str(tmp_path / "o"), "-q"]) == 0
    assert "initialized with" not in capsys.readouterr().err
    assert main(["run", str(path), "-o", str(tmp_path / "o"), "-q", "--fmu-log"]) == 0
    err = capsys.readouterr().err
    assert "FMU block 'lag', instance 'lag' [ok] logAll: initialized with u = 2" in err
    assert "FMU block 'lag2', instance 'lag2' [ok] logAll: initialized with u = 2" in err


# ----------------------------------------------------------------------------- D: initialization
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("deps", [True, False])
@pytest.mark.parametrize("engine", WITH_ISOLATED)
def test_connected_inputs_are_set_before_initialization_ends(tmp_path, fmus, version, deps, engine):
    """x0_from_u starts the lag at its steady state K*u for the u it has when it leaves
    initialization mode: with u = 3 set then, y = K*u = 6 from t0 on (u's start value 0
    would give y(t0) = 0 and a rise towards 6)."""
    spec = _spec(fmus.conformance(version, deps=deps), constant_source(3.0), WIRED,
                 start={"K": 2, "x0_from_u": 1})
    result = _run(tmp_path, spec, engine)
    np.testing.assert_allclose(result["rec.y"], 6.0, rtol=0, atol=1e-12)


def _conformance_nofeed(fmus, version):
    """The conformance variant declaring that no output depends on an input (as the lag's
    ``nofeed``): every connected input is then a late one, set after the output pass."""
    xml = conformance_description(version)
    old = '<Unknown index="4" dependencies="1"/>' if version == 2 else '<Output valueReference="3" dependencies="0"/>'
    assert old in xml
    xml = xml.replace(old, old.replace('"1"' if version == 2 else '"0"', '""'))
    lib = fmus.library(version)
    return write_fmu(fmus.folder / f"conf{version}_nofeed.fmu", xml,
                     {f"binaries/{platform_dir(version)}/{lib.name}": lib})


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("engine", WITH_ISOLATED)
def test_inputs_no_output_depends_on_are_set_before_initialization_ends(tmp_path, fmus, capsys,
                                                                         version, engine):
    """An input no output depends on (its producer may come after the FMU in the output
    pass) is set to its t0 value before exitInitializationMode too: the t0 outputs are
    read in initialization mode, which is left just before the first doStep.  x0_from_u:
    the lag starts at K*u(t0) = 2*3 and stays there (u's start value 0 would give a rise
    towards 6 from 0); the FMU logs the u it initialized with.  In a batch, each member
    with its own K."""
    # n (n_out depends on it) is an early input: set at the lag's turn, n_out = n from t0 on
    wired = WIRED + ["u.out -> lag.n", "lag.n_out -> rec.n"]
    model = compile_spec(tmp_path, _spec(_conformance_nofeed(fmus, version), constant_source(3.0), wired,
                                         start={"K": 2, "x0_from_u": 1}))
    assert model.graph.blocks["lag"].feeds()["y"] == set()
    assert model.graph.blocks["lag"].feeds()["n_out"] == {"n"}
    spec = _spec(_conformance_nofeed(fmus, version), constant_source(3.0), wired, log=True,
                 start={"K": 2, "x0_from_u": 1})
    result = _run(tmp_path, spec, engine)
    assert "logAll: initialized with u = 3" in capsys.readouterr().err
    # from t0 + H on (the t0 sample is what the lag reports in initialization mode)
    np.testing.assert_allclose(result["rec.y"][1:], 6.0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(result["rec.n"], 3.0)
    batch = Batch(size=3, values={"lag.start.K": [1.0, 2.0, -1.5]})
    y = _run(tmp_path, spec, engine, batch=batch).signal("rec.y")
    np.testing.assert_allclose(y[1:, :, 0], np.broadcast_to([3.0, 6.0, -4.5], y[1:, :, 0].shape),
                               rtol=0, atol=1e-12)


def test_outputs_without_declared_dependencies_depend_on_every_input(tmp_path, fmus):
    model = compile_spec(tmp_path, _spec(fmus.conformance(3, deps=False), constant_source(1.0),
                                         WIRED + ["u.out -> lag.n"]))
    feeds = model.graph.blocks["lag"].feeds()
    assert feeds == {name: {"u", "n"} for name in ("y", "yd", "steps", "yv", "n_out")}
    declared = compile_spec(tmp_path, _spec(fmus.conformance(3), constant_source(1.0), WIRED + ["u.out -> lag.n"]))
    assert declared.graph.blocks["lag"].feeds() == {"y": set(), "yd": {"u"}, "steps": set(), "yv": set(),
                                                    "n_out": {"n"}}


# ----------------------------------------------------------------------------- E: integer ranges
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("engine", ENGINES)
def test_integer_inputs_at_the_limits_of_their_type_pass(tmp_path, fmus, version, engine):
    info = np.iinfo(np.int8 if version == 3 else np.int32)
    for value in (info.min, info.max):
        spec = _spec(fmus.conformance(version), {**constant_source(float(value), "n"), "u": {"type": "source.constant",
                                                                                     "value": 0.0}},
                     ["u.out -> lag.u", "n.out -> lag.n", "lag.n_out -> rec.n"])
        np.testing.assert_array_equal(_run(tmp_path, spec, engine)["rec.n"], float(value))


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("engine", WITH_ISOLATED)
def test_an_integer_input_out_of_range_is_an_error_not_a_wrap(tmp_path, fmus, version, engine):
    info = np.iinfo(np.int8 if version == 3 else np.int32)
    slope = 500.0 if version == 3 else 1e10  # crosses the largest value between two steps
    first_bad = next(k for k in range(101) if np.rint(slope * k * H) > info.max)
    spec = _spec(fmus.conformance(version),
                 {"n": {"type": "source.ramp", "slope": slope}, "u": {"type": "source.constant", "value": 0.0},
                  "rec": {"type": "sink.recorder"}},
                 ["u.out -> lag.u", "n.out -> lag.n", "lag.n_out -> rec.n"])
    with pytest.raises(FMUError) as err:
        _run(tmp_path, spec, engine)
    text = str(err.value)
    kind = "Int8" if version == 3 else "Integer"
    assert f"t = {first_bad * H:.10g} s" in text
    assert f"input port 'n' (variable 'n', {kind}) got {slope * first_bad * H:.17g}" in text
    assert f"({info.min}..{info.max})" in text and "block 'lag'" in text
    kept = err.value.result["rec.n"]
    np.testing.assert_array_equal(kept, np.rint(slope * np.arange(first_bad) * H))  # no wrapped value


def test_start_values_outside_the_declared_min_max_are_refused(tmp_path, fmus):
    spec = _spec(fmus.conformance(2), constant_source(1.0), WIRED, start={"K": 7})
    with pytest.raises(DiagramError) as err:
        compile_spec(tmp_path, spec)
    text = str(err.value)
    assert "start value for 'K'" in text and "FMU variable 'K' (Real) has min/max [-5, 5]" in text
    assert "7" in text and "d.yaml:" in text
    with pytest.raises(DiagramError, match=r"--set lag.start.K: .*\[-5, 5\].*6"):
        compile_spec(tmp_path, _spec(fmus.conformance(3), constant_source(1.0), WIRED), overrides={"lag.start.K": "6"})
    with pytest.raises(DiagramError, match=r"batch member 1: .*\[-5, 5\]"):
        compile_spec(tmp_path, _spec(fmus.conformance(3), constant_source(1.0), WIRED),
                     batch=Batch(size=2, values={"lag.start.K": [1.0, -9.0]}))
    # inside the range: accepted, and the lag's gain is that K
    result = run_spec(tmp_path, _spec(fmus.conformance(2), constant_source(1.0), WIRED, start={"K": -5}))
    np.testing.assert_allclose(result["rec.y"], -5 * (1 - np.exp(-result.time)), rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- F: messages
def test_a_scheduled_execution_only_fmu_is_described_as_such(tmp_path, fmus):
    xml = model_description_3().replace(
        '<CoSimulation modelIdentifier="Lag3" canHandleVariableCommunicationStepSize="true"/>',
        '<ScheduledExecution modelIdentifier="Lag3"/>')
    lib = fmus.library(3)
    path = write_fmu(tmp_path / "scheduled.fmu", xml, {f"binaries/{platform_dir(3)}/{lib.name}": lib})
    with pytest.raises(DiagramError) as err:
        compile_spec(tmp_path, _spec(path, constant_source(1.0), WIRED))
    text = str(err.value)
    assert "has no co-simulation interface (it has only scheduled execution)" in text
    assert "model exchange" not in text
    me = model_description_3().replace(
        '<CoSimulation modelIdentifier="Lag3" canHandleVariableCommunicationStepSize="true"/>',
        '<ModelExchange modelIdentifier="Lag3"/>')
    path = write_fmu(tmp_path / "me.fmu", me, {f"binaries/{platform_dir(3)}/{lib.name}": lib})
    # a model-exchange-only FMU is imported as model exchange (tests/test_fmu_me.py) unless
    # co-simulation is asked for
    with pytest.raises(DiagramError, match=r"no co-simulation interface \(it has only model exchange\)"):
        compile_spec(tmp_path, _spec(path, constant_source(1.0), WIRED, interface="co-simulation"))


def test_the_hint_for_a_sources_only_fmu_names_what_fmpy_has(tmp_path):
    import fmpy.build
    path = write_fmu(tmp_path / "sources.fmu", conformance_description(2), {"sources/lag.c": b"/* C */"})
    with pytest.raises(DiagramError) as err:
        compile_spec(tmp_path, _spec(path, constant_source(1.0), WIRED))
    text = str(err.value)
    assert "it ships C sources" in text and "fmpy compile sources.fmu" in text
    assert "fmpy.build.build_platform_binary" in text and "compile_platform_binary" not in text
    assert callable(fmpy.build.build_platform_binary)  # the named function exists in FMPy
    assert not hasattr(__import__("fmpy.util").util, "compile_platform_binary")
