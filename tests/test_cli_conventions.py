"""Command-line conventions (issue 14, item 6): ``python -m simwire``, ``-v``/``--log-level``
wired to ``logging``, a closed pipe ends quietly, and ``--sweep`` ranges that read one way
only (``a:step:b`` as in MATLAB, ``linspace(a, b, n)`` for a count)."""

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from simwire import cli
from simwire.errors import DiagramError
from simwire.sweep import parse_sweeps

from fmu_fixtures import fmus  # noqa: F401 - pytest fixture (the test FMUs, built from C)

SCRIPT = Path(sys.executable).with_name("simwire")
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def run(*argv, **kwargs):
    return subprocess.run([sys.executable, "-m", "simwire", *argv], capture_output=True, text=True,
                          env=ENV, timeout=120, **kwargs)


@pytest.fixture(autouse=True)
def _logging_restored():
    """Each test starts, and leaves, the simwire loggers as Python's defaults have them."""
    cli.configure_logging(None)
    yield
    cli.configure_logging(None)


# ----------------------------------------------------------------------------- python -m simwire
@pytest.mark.parametrize("argv, code", [
    (["--version"], 0),
    (["blocks", "control.pid"], 0),
    (["blocks", "control.pdi"], 2),   # unknown type: bad input
    ([], 2),                          # no command: the help, exit 2
    (["run", "motor_pid", "--sweep", "pid.kp=1:0:5"], 2),
])
def test_python_m_simwire_is_the_simwire_command(argv, code):
    module = run(*argv)
    script = subprocess.run([str(SCRIPT), *argv], capture_output=True, text=True, env=ENV, timeout=120)
    assert module.returncode == script.returncode == code
    assert module.stdout == script.stdout and module.stderr == script.stderr
    assert "Traceback" not in module.stderr


# ----------------------------------------------------------------------------- -v / --log-level
def _fmu_message(args):
    """A command that passes one message of each FMU status through the real FMU path."""
    from simwire.fmus._fmi_units import emit_message
    for status, label in ((0, "OK"), (1, "Warning")):
        emit_message((status, label, "logAll", f"an FMU says {label}", False, "m.fmu", "inst1", "m"))
    logging.getLogger("simwire.compiler").debug("a debug record")
    return 0


@pytest.mark.parametrize("argv, shown, hidden", [
    ([], [], ["an FMU says OK", "a debug record"]),  # logging left alone (here: pytest's capture)
    (["-v"], ["an FMU says OK", "an FMU says Warning"], ["a debug record"]),
    (["-vv"], ["an FMU says OK", "a debug record"], []),
    (["--log-level", "warning"], ["an FMU says Warning"], ["an FMU says OK", "a debug record"]),
    (["--log-level", "DEBUG"], ["an FMU says OK", "a debug record"], []),
    (["--log-level", "ERROR"], [], ["an FMU says OK", "an FMU says Warning"]),
])
def test_verbosity_shows_fmu_log_messages_on_stderr(monkeypatch, capsys, argv, shown, hidden):
    monkeypatch.setattr(cli, "cmd_blocks", _fmu_message)
    assert cli.main([*argv, "blocks"]) == 0
    err = capsys.readouterr().err
    for text in shown:
        assert text in err
    for text in hidden:
        assert text not in err
    if argv:  # simwire's own handler and format: logger name, level, message
        assert all(line.startswith("simwire.") for line in err.splitlines()), err


@pytest.mark.parametrize("argv", [["-v", "blocks"], ["blocks", "-v"], ["blocks", "--log-level", "info"]])
def test_verbosity_is_taken_before_or_after_the_command(monkeypatch, capsys, argv):
    monkeypatch.setattr(cli, "cmd_blocks", _fmu_message)
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "simwire.fmu: WARNING: inst1 [Warning] an FMU says Warning\n" in err
    assert ("an FMU says OK" in err) == ("-v" in argv)  # -v: every FMU message; INFO: not OK's DEBUG


def test_verbose_counts_add_up_across_the_command(monkeypatch, capsys):
    monkeypatch.setattr(cli, "cmd_blocks", _fmu_message)
    assert cli.main(["-v", "blocks", "-v"]) == 0
    assert "a debug record" in capsys.readouterr().err


def test_repeated_runs_install_one_handler(monkeypatch, capsys):
    monkeypatch.setattr(cli, "cmd_blocks", _fmu_message)
    for _ in range(3):
        assert cli.main(["-v", "blocks"]) == 0
    assert capsys.readouterr().err.count("an FMU says Warning") == 1 * 3  # once per run, not 1+2+3


def test_a_bad_log_level_is_one_line_exit_2():
    proc = run("--log-level", "loud", "blocks")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--log-level: expected one of DEBUG, INFO, WARNING, ERROR, CRITICAL, got 'loud'" in proc.stderr


def test_help_teaches_the_new_options():
    top, sweep = run("--help").stdout, run("run", "--help").stdout
    assert "-v, --verbose" in top and "--log-level LEVEL" in top and "simwire.fmu" in top
    flat = " ".join(sweep.split())
    assert "start:step:stop as in MATLAB" in flat and "linspace(start, stop, count)" in flat
    assert "now linspace(a, b, n)" in flat
    assert "-v, --verbose" in sweep  # also after the command


# ----------------------------------------------------------------------------- a closed pipe
@pytest.mark.parametrize("argv", [["blocks"], ["blocks", "-l"], ["--help"], ["blocks", "control.pid"]])
def test_a_pipe_closed_before_any_output_ends_quietly(argv):
    read, write = os.pipe()
    os.close(read)  # the reader is gone before simwire writes: its first write meets EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "simwire", *argv], stdout=write,
                              stderr=subprocess.PIPE, text=True, env=ENV, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # no traceback, no "Exception ignored ... BrokenPipeError"


def test_head_reading_one_line_ends_simwire_quietly():
    """As ``simwire blocks -l | head -1``: output far beyond a pipe's buffer, one line read."""
    proc = subprocess.Popen([sys.executable, "-m", "simwire", "blocks", "-l"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=ENV)
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0, err
    assert first.strip() and "Traceback" not in err and "BrokenPipe" not in err


def test_a_broken_pipe_that_is_not_stdout_is_a_failure(monkeypatch, capsys):
    def broken(args):
        raise BrokenPipeError(32, "Broken pipe")
    monkeypatch.setattr(cli, "cmd_blocks", broken)
    monkeypatch.setattr(cli, "_stdout_closed", lambda: False)
    assert cli.main(["blocks"]) == 1
    assert capsys.readouterr().err == "simwire: error: Broken pipe\n"


# ----------------------------------------------------------------------------- --sweep ranges
def values(text):
    batch = parse_sweeps([f"pid.kp={text}"])
    return np.array([float(v) for v in batch.values["pid.kp"]]), batch


@pytest.mark.parametrize("a, b, n", [(1, 20, 100), (0.5, 2, 7), (-3, 3, 2), (2, 1, 5), (4, 9, 1)])
def test_linspace_is_numpys(a, b, n):
    got, batch = values(f"linspace({a}, {b}, {n})")
    assert batch.size == n
    np.testing.assert_array_equal(got, np.linspace(a, b, n))


@pytest.mark.parametrize("a, step, b", [(1, 0.5, 20), (0, 0.1, 1), (10, -2.5, 0), (-1, 0.25, 1),
                                        (1, 1, 10), (0, 0.1, 0.3)])
def test_colon_is_matlabs_start_step_stop(a, step, b):
    got, batch = values(f"{a}:{step}:{b}")
    want = np.arange(a, b + step / 2, step)  # a, a + step, ... b, as MATLAB's a:step:b
    assert batch.size == len(want)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert got[0] == a and got[-1] == b  # the stop itself, not b plus rounding
    assert batch.labels[-1] == f"pid.kp={b:g}"


def test_expressions_in_ranges():
    got, _ = values("0:1/69.9:10/69.9")
    np.testing.assert_allclose(got, np.arange(11) / 69.9, rtol=1e-14)
    got, _ = values("linspace(1/2, max(2, 3), 3)")
    np.testing.assert_array_equal(got, [0.5, 1.75, 3.0])


def test_lists_and_single_values_are_kept():
    assert [float(v) for v in parse_sweeps(["pid.kp=[1, 2, 5]"]).values["pid.kp"]] == [1, 2, 5]
    assert parse_sweeps(["pid.kp=3"]).size == 1
    grid = parse_sweeps(["pid.kp=linspace(1, 2, 3)", "pid.kd=0.2:0.2:0.6"])
    assert grid.size == 9 and grid.labels[1] == "pid.kp=1, pid.kd=0.4"


@pytest.mark.parametrize("text, says", [
    # the old start:stop:count meaning: refused with what to write for either reading
    ("1:20:100", "'1:20:100' is start:step:stop (MATLAB-style) and the stop 100 is not on its grid "
                 "(1, 21, ...); write 1:20:81 for 5 values up to 81, or linspace(1, 20, 100) for "
                 "100 values from 1 to 20"),
    ("5:15:5", "with start = stop, a single value; write 5 for it, or linspace(5, 15, 5)"),
    ("0:0.3:1", "write 0:0.3:0.9 for 4 values up to 0.9, or linspace(start, stop, count)"),
    ("1:0:5", "the step in '1:0:5' (start:step:stop) must not be zero; for a count write linspace(1, 0, 5)"),
    ("1:-1:5", "the step -1 in '1:-1:5' (start:step:stop) goes away from the stop 5; write 1:1:5 or 5:-1:1"),
    ("5:1:1", "goes away from the stop 1; write 5:-1:1 or 1:1:5"),
    ("1:inf:5", "the step in '1:inf:5' must be a finite number"),
    ("1:[1, 2]:5", "the step in '1:[1, 2]:5' must be a single number"),
    ("1:5", "a range needs a step: write 1:STEP:5 (start:step:stop, MATLAB-style) or linspace(1, 5, COUNT)"),
    ("1:2:3:4", "expected start:step:stop (MATLAB-style), linspace(start, stop, count) or [v1, v2, ...]"),
    ("linspace(1, 2, 0)", "the count in 'linspace(1, 2, 0)' must be a positive whole number (got '0')"),
    ("linspace(1, 2, 2.5)", "must be a positive whole number (got '2.5')"),
    ("linspace(1, 2)", "linspace takes 3 values (start, stop, count), got 2"),
    ("linspace 1, 2, 3", "expected linspace(start, stop, count)"),
])
def test_malformed_ranges_exit_2_naming_the_option_and_what_to_write(capsys, text, says):
    code = cli.main(["check", "motor_pid", "--sweep", f"pid.kp={text}"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(f"simwire: error: --sweep 'pid.kp={text}': ") and says in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_range_is_counted_before_it_is_made(monkeypatch):
    monkeypatch.setenv("SIMWIRE_MAX_BATCH_GB", "1")
    with pytest.raises(DiagramError, match="at most 9,942,053 members fit"):
        parse_sweeps(["pid.kp=0:1e-12:1"])  # 10^12 + 1 values: never made


def test_without_v_a_callers_logging_setup_is_left_alone(monkeypatch, capsys):
    fmu = logging.getLogger("simwire.fmu")
    monkeypatch.setattr(fmu, "level", logging.DEBUG)  # a caller's (or caplog's) own level
    monkeypatch.setattr(cli, "cmd_blocks", _fmu_message)
    assert cli.main(["blocks"]) == 0
    assert fmu.level == logging.DEBUG and cli._HANDLER not in logging.getLogger("simwire").handlers
    assert cli.main(["-vv", "blocks"]) == 0 and fmu.level == logging.DEBUG
    assert cli.main(["--log-level", "error", "blocks"]) == 0 and fmu.level == logging.ERROR
    assert cli.main(["blocks"]) == 0  # the next run without -v: as before the first -v
    assert fmu.level == logging.DEBUG and cli._HANDLER not in logging.getLogger("simwire").handlers


def test_a_real_fmus_message_shows_with_v_only(tmp_path, fmus):
    """End to end: the test lag FMU (logging off) logs an error at t = 0.05 s; ``-v`` shows
    that message as a ``simwire.fmu`` record, without ``-v`` only the run's failure is said."""
    from conftest import write_diagram
    spec = {"name": "fmu_log", "time": {"stop": 0.1, "step": 0.01},
            "blocks": {"u": {"type": "source.constant", "value": 1.0},
                       "lag": {"type": "fmu", "path": str(fmus.lag(2)), "start": {"fail_time": 0.05}},
                       "rec": {"type": "sink.recorder"}},
            "connect": ["u.out -> lag.u", "lag.y -> rec.y"]}
    path = write_diagram(tmp_path, spec)
    quiet = run("run", str(path), "-q", "-o", str(tmp_path / "a"))
    loud = run("-v", "run", str(path), "-q", "-o", str(tmp_path / "b"))
    assert quiet.returncode == loud.returncode == 1  # a failed run, its results kept
    assert "simwire: run failed: FMU 'lag2.fmu', fmi2DoStep()" in quiet.stderr
    assert "simwire.fmu" not in quiet.stderr
    logged = [line for line in loud.stderr.splitlines() if line.startswith("simwire.fmu: ")]
    assert logged == ["simwire.fmu: INFO: lag [error] simulated failure at t = 0.05"], loud.stderr
    assert "Traceback" not in quiet.stderr + loud.stderr
