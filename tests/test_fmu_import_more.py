"""FMU import: logging of isolated FMU blocks, model-exchange inputs and warnings.

A  an isolated block's FMU messages reach the parent's terminal and Python logging
   (logger ``simwire.fmu``) as in process; its errors quote the last messages
B  the compiler's open-input warning of a model-exchange FMU block
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from simwire.errors import FMUError

from conftest import compile_spec
from fmu_fixtures import WIRED, constant_source, fmus, lag_spec  # noqa: F401

H = 0.01


def _spec(path, blocks=None, connect=None, stop=1.0, **lag):
    return lag_spec(path, blocks, connect, stop, step=H, name="more", **lag)


def _run(tmp_path, spec):
    return compile_spec(tmp_path, spec, engine="python").run()


# ----------------------------------------------------------------------------- A: isolated logging
@pytest.mark.parametrize("version", [2, 3])
def test_an_isolated_fmus_messages_reach_the_terminal_and_python_logging(tmp_path, fmus, capsys,
                                                                         caplog, version):
    spec = _spec(fmus.conformance(version), constant_source(3.0), WIRED, log=True, isolate=True)
    with caplog.at_level(logging.INFO, logger="simwire.fmu"):
        _run(tmp_path, spec)
    err = capsys.readouterr().err  # printed by the parent (sys.stderr), as in process
    assert "simwire: FMU block 'lag', instance 'lag' [ok] logAll: initialized with u = 3" in err
    records = [r for r in caplog.records if r.name == "simwire.fmu"]
    found = [r for r in records if "initialized with u = 3" in r.getMessage()]
    assert len(found) == 1, [r.getMessage() for r in records]
    record = found[0]
    assert record.levelno == logging.INFO
    assert record.getMessage() == "FMU block 'lag', instance 'lag' [ok] logAll: initialized with u = 3"
    assert (record.fmu_block, record.fmu_instance, record.fmu_status, record.fmu_category) == \
        ("lag", "lag", "ok", "logAll")


def test_an_isolated_fmu_with_logging_off_logs_nothing_in_the_parent(tmp_path, fmus, capsys, caplog):
    spec = _spec(fmus.conformance(2), constant_source(3.0), WIRED, isolate=True)
    with caplog.at_level(logging.DEBUG, logger="simwire.fmu"):
        _run(tmp_path, spec)
    assert "initialized with" not in capsys.readouterr().err
    assert not any("initialized with" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("version", [2, 3])
def test_the_messages_of_an_isolated_batch_name_each_instance(tmp_path, fmus, capsys, caplog, version):
    from simwire.compiler import Batch
    spec = _spec(fmus.conformance(version), constant_source(3.0), WIRED, log=True, isolate=True)
    model = compile_spec(tmp_path, spec, engine="python", batch=Batch(3))
    with caplog.at_level(logging.INFO, logger="simwire.fmu"):
        model.run()
    messages = [r.getMessage() for r in caplog.records
                if r.name == "simwire.fmu" and "initialized with" in r.getMessage()]
    assert len(messages) == 3, messages
    assert len({m.split(" [ok]")[0] for m in messages}) == 3  # three distinct instances


@pytest.mark.parametrize("version", [2, 3])
def test_errors_of_an_isolated_fmu_quote_its_last_messages(tmp_path, fmus, caplog, version):
    spec = _spec(fmus.conformance(version), constant_source(3.0), WIRED, log=True, isolate=True,
                 start={"fail_time": 0.2})
    with caplog.at_level(logging.INFO, logger="simwire.fmu"):
        with pytest.raises(FMUError) as err:
            _run(tmp_path, spec)
    text = str(err.value)
    assert "the FMU logged: [ok] initialized with u = 3; [error] simulated failure at t = 0.2" in text
    # and the failure's message reached the parent's logging before the error
    assert any("simulated failure at t = 0.2" in r.getMessage() and r.levelno == logging.ERROR
               for r in caplog.records if r.name == "simwire.fmu")


def test_errors_of_an_isolated_fmu_quote_its_messages_with_logging_off_too(tmp_path, fmus):
    spec = _spec(fmus.conformance(3), constant_source(3.0), WIRED, isolate=True, start={"fail_time": 0.2})
    with pytest.raises(FMUError) as err:
        _run(tmp_path, spec)
    assert "the FMU logged: [error] simulated failure at t = 0.2" in str(err.value)


# ----------------------------------------------------------------------------- B: ME open inputs
def _me_spec(fmu, connect, start=None, extra=None):
    blocks = {"me": {"type": "fmu", "path": str(fmu), **({"start": start} if start else {})},
              "rec": {"type": "sink.recorder"}, **(extra or {})}
    return {"name": "me_open", "time": {"stop": 1.0, "step": 0.01, "solver": "rk4"},
            "blocks": blocks, "connect": connect}


@pytest.mark.parametrize("version", [2, 3])
def test_a_model_exchange_fmu_with_no_input_connected_keeps_its_start_values(tmp_path, fmus, version):
    """The ME test FMU (y' = -a*y + b*u) has only a real input; the warning says what it
    sees, its start value (not 0), and so it does: u = 1 from its start is the same
    solution as u wired to a constant 1."""
    fmu = fmus.model_exchange(version)
    model = compile_spec(tmp_path, _me_spec(fmu, ["me.y -> rec.y"], start={"u": 1.0}), engine="python")
    (w,) = [w for w in model.warnings if w.where.block == "me"]
    assert w.message == "no input connected (u open) — its inputs keep their start values"
    open_y = model.run(quiet=True)["rec.y"].ravel()
    wired = compile_spec(tmp_path, _me_spec(fmu, ["one.out -> me.u", "me.y -> rec.y"],
                                            extra={"one": {"type": "source.constant", "value": 1.0}}),
                         engine="python")
    assert not [w for w in wired.warnings if w.where.block == "me"]
    wired_y = wired.run(quiet=True)["rec.y"].ravel()
    assert abs(open_y[-1] - (1 - np.exp(-1.0))) < 1e-6  # a = b = 1 from y(0) = 0
    assert np.allclose(open_y, wired_y)


# ----------------------------------------------------------------------------- B: ME integer inputs
def test_a_model_exchange_block_range_checks_integer_inputs_as_co_simulation_does():
    """The ME test FMU has no integer input: the check of :class:`MEExchange` is shown on
    stand-ins of the block and its instances (an Int8 input given 130, then NaN); the error
    is the co-simulation exchange's (_fmi_exchange.range_error), naming port, variable, range,
    block and the instance of the member that got the value."""
    from types import SimpleNamespace as NS

    from simwire.fmus._fmi_me import MEExchange

    var = NS(name="n", type="Int8", valueReference=7)
    block = NS(version=3, label="int.fmu", name="me", input_names=lambda: ["count"],
               input_vars={"count": var}, port=lambda n, d: NS(width=1), out_vars=[], output_ports=[],
               md=NS(numberOfContinuousStates=0, numberOfEventIndicators=0, modelVariables=[var]))
    me = MEExchange(block, folder=None, batch=2, p=None)
    set_calls = []
    me.units = [NS(instance_name=f"me_{b}", set_time=lambda t: None,
                   set=lambda group, ptr: set_calls.append(group.kind)) for b in range(2)]
    me._fill_inputs(0.5, [np.array([[3.2], [-128.4]])])
    me._set(me.units[0], 0, 0.5, np.zeros((2, 0)))
    assert me.in_groups[0].buf[0, 0] == 3 and me.in_groups[0].buf[1, 0] == -128 and set_calls == ["Int8"]
    with pytest.raises(FMUError) as err:
        me._fill_inputs(0.5, [np.array([[1.0], [130.0]])])
    text = str(err.value)
    assert "input port 'count' (variable 'n', Int8) got 130, outside the range of Int8 (-128..127)" in text
    assert "block 'me', instance 'me_1'" in text and err.value.function == "fmi3SetInt8"
    assert err.value.time == 0.5
    with pytest.raises(FMUError, match="got nan"):
        me._fill_inputs(0.5, [np.array([[np.nan]])])
