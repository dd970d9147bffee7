"""Out-of-range and absurd option values: every command exits 2 with a message, no traceback.

Also the batch-size guard (a sweep too large for memory is refused before anything is
allocated, naming how many members fit) and the grouped per-member validation (the same
verdict as checking every member in turn, with one check per distinct relevant value).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from simwire.cli import main

from conftest import write_diagram

BIG = "9" * 400                                   # a 400-digit integer
DEEP = "[" * 99 + "1" + "]" * 99                  # a list nested 99 deep
SHORT = ["--set", "time.stop=0.001"]              # valid-path cases must not simulate long
RUN = ["run", "motor_pid", "-q", *SHORT]
LIN = ["linearize", "motor_pid", "--input", "motor.voltage", "--output", "motor.angle"]
RL = ["rlocus", "--plant", "1/(s*(s+2))"]
DES = ["design", "pd", "--plant", "3.492/s^2", "--overshoot", "20", "--rise-time", "0.041"]
EXP = ["export-fmu", "motor_pid", "--block", "motor"]


def cli(capsys, argv):
    """``(exit code, stdout, stderr)`` of ``simwire ARGV`` run in this process."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


# (arguments, a piece of the message on stderr)
BAD = [
    # run: recording stride
    (RUN + ["--every", "0"], "argument --every: expected a positive whole number"),
    (RUN + ["--every", "-5"], "argument --every"),
    (RUN + ["--every", BIG], "argument --every"),
    (RUN + ["--every", "1.5"], "argument --every"),
    (RUN + ["--every", ""], "argument --every"),
    (RUN + ["--every", "nan"], "argument --every"),
    # run: Monte Carlo seed, count and arguments
    (RUN + ["--seed", "-1", "--monte-carlo", "pid.kp=normal(1,0.2)x3"], "argument --seed"),
    (RUN + ["--seed", BIG, "--monte-carlo", "pid.kp=normal(1,0.2)x3"], "argument --seed"),
    (RUN + ["--seed", "abc"], "argument --seed"),
    (RUN + ["--monte-carlo", "pid.kp=normal(1,0.2)x0"], "N must be at least 1"),
    (RUN + ["--monte-carlo", f"pid.kp=normal(1,0.2)x{BIG}"], "at most"),
    (RUN + ["--monte-carlo", "pid.kp=normal(1,inf)x3"], "finite"),
    (RUN + ["--monte-carlo", "pid.kp=uniform(-1e308,1e308)x3"], "finite"),
    (RUN + ["--monte-carlo", f"pid.kp=normal({BIG},1)x3"], "number too large"),
    (RUN + ["--monte-carlo", "pid.kp=normal([1,2],1)x3"], "takes two numbers"),
    (RUN + ["--monte-carlo", "pid.kp=normal(1,-1)x3"], "bad normal arguments"),
    (RUN + ["--monte-carlo", "nonsense"], "expected block.param=normal"),
    # run/check/report: sweeps
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, inf)"], "must be a positive whole number"),
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, 0)"], "must be a positive whole number"),
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, -3)"], "must be a positive whole number"),
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, 2.5)"], "must be a positive whole number"),
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, nan)"], "unknown name 'nan'"),
    (RUN + ["--sweep", f"pid.kp=linspace(1, 2, {BIG})"], "number too large"),
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, 1e308)"], "at most"),
    (RUN + ["--sweep", "pid.kp=linspace(inf, 2, 3)"], "must be finite"),
    (RUN + ["--sweep", "pid.kp=linspace(1e308, -1e308, 3)"], "must be finite"),
    (RUN + ["--sweep", "pid.kp=linspace(1, [1,2], 3)"], "single numbers"),
    (RUN + ["--sweep", "pid.kp="], "no values"),
    (RUN + ["--sweep", "pid.kp=[]"], "non-empty list"),
    (RUN + ["--sweep", "pid.kp=1:2"], "a range needs a step: write 1:STEP:2"),
    (RUN + ["--sweep", "="], "expected block.param=VALUES"),
    (RUN + ["--sweep", "kp=1:2:3"], "expected block.param=VALUES"),
    (RUN + ["--sweep", f"pid.kp=[{DEEP}]"], "nested more than"),
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, 3)", "--sweep", "pid.kp=[4, 5]"], "'pid.kp' is swept twice"),
    (RUN + ["--sweep", "pid.kp=linspace(1, 2, 3)", "--monte-carlo", "pid.kp=normal(1,0.1)x2"],
     "pid.kp: given by two batch options"),
    (["check", "motor_pid", "--sweep", "pid.kp=linspace(1, 2, 1000000000)"], "at most"),
    (["report", "motor_pid", "-q", "--sweep", "pid.kp=linspace(1, 2, 1000000000)"], "at most"),
    # --set: values the expression language or the diagram rejects
    (["run", "motor_pid", "-q", "--set", f"time.stop={BIG}"], "--set time.stop: number too large"),
    (RUN + ["--set", f"pid.kp={BIG}"], "parameter 'kp': number too large"),
    (RUN + ["--set", f"pid.kp={DEEP}"], "parameter 'kp': lists nested more than"),
    (RUN + ["--set", "pid.kp="], "no value"),
    (RUN + ["--set", "=3"], "expected NAME=VALUE"),
    (RUN + ["--set", "pid.kp=.nan"], "NaN"),
    (["run", "motor_pid", "-q", "--set", "time.step=0"], "time.step must be positive"),
    (["run", "motor_pid", "-q", "--set", "time.stop=1e308"], "steps"),
    # file and name arguments
    (["run", "", "-q"], "argument diagram: expected a non-empty value"),
    (RUN + ["-o", ""], "argument -o/--output"),
    (RUN + ["--sets", ""], "argument --sets"),
    (["check", " "], "argument diagram"),
    (["blocks", ""], "argument type"),
    (["blocks", BIG], "unknown block type"),
    (["draw", "motor_pid", "-o", ""], "argument -o/--output"),
    (["draw", ""], "argument diagram"),
    (["report", "motor_pid", "-q", "-o", ""], "argument -o/--output"),
    # linearize
    (LIN + ["--eps", "0"], "argument --eps"),
    (LIN + ["--eps", "-1"], "argument --eps"),
    (LIN + ["--eps", "nan"], "argument --eps"),
    (LIN + ["--eps", "inf"], "argument --eps"),
    (LIN + ["--eps", "1e308"], "argument --eps"),
    (LIN + ["--eps", BIG], "argument --eps"),
    (LIN + ["--at", "nan"], "argument --at"),
    (LIN + ["--at", "inf"], "argument --at"),
    (LIN + ["--at", "1e400"], "argument --at"),
    (LIN + ["--at", "1e308"], "outside the diagram's time span 0 .. 5 s"),
    (LIN + ["--at", "-1"], "outside the diagram's time span"),
    (LIN + ["-o", ""], "argument -o/--output-file"),
    (["linearize", "motor_pid", "--input", "", "--output", "motor.angle"], "argument --input"),
    (["linearize", "motor_pid", "--input", "motor.voltage", "--output", ""], "argument --output"),
    # rlocus and design
    (RL + ["--gain", "-1"], "argument --gain"),
    (RL + ["--gain", "nan"], "argument --gain"),
    (RL + ["--gain", BIG], "argument --gain"),
    (RL + ["--dt", "0"], "argument --dt"),
    (RL + ["--dt", "-1"], "argument --dt"),
    (RL + ["--dt", "nan"], "unknown name 'nan'"),
    (RL + ["--dt", "inf"], "argument --dt"),
    (RL + ["--dt", "1e308"], "argument --dt"),
    (RL + ["--dt", "1e-300"], "argument --dt"),
    (RL + ["--dt", BIG], "number too large"),
    (RL + ["--dt", "[1,2]"], "argument --dt"),
    (RL + ["--dt", ""], "argument --dt"),
    (RL + ["--controller", ""], "argument --controller"),
    (["rlocus", "--plant", ""], "argument --plant"),
    (["rlocus", "--plant", f"{BIG}/s"], "the number 99999999999999999999... is too large"),
    (["rlocus", "--plant", "1e400/s"], "the number inf is too large"),
    (DES + ["--overshoot", "0"], "overshoot must be between 0 and 100"),
    (DES + ["--overshoot", "100"], "overshoot must be between 0 and 100"),
    (DES + ["--overshoot=-5"], "overshoot must be between 0 and 100"),
    (DES + ["--overshoot", "nan"], "argument --overshoot"),
    (DES + ["--overshoot", BIG], "argument --overshoot"),
    (DES + ["--rise-time", "0"], "argument --rise-time"),
    (DES + ["--rise-time", "-1"], "argument --rise-time"),
    (DES + ["--rise-time", "inf"], "argument --rise-time"),
    (DES + ["--dt", "1e308"], "argument --dt"),
    (DES + ["-o", ""], "argument -o/--output"),
    (["design", "pid", "--plant", "3.492/s^2", "--overshoot", "20", "--rise-time", "0.041",
      "--integral-zero", "nan"], "argument --integral-zero"),
    (["design", "pid", "--plant", "3.492/s^2", "--overshoot", "20", "--rise-time", "0.041",
      "--integral-zero", "5"], "integral zero must be negative"),
    # tune (argument checks come before the spec is read)
    (["tune", "motor_pid", "--spec", "x.yaml", "--iterations", "0"], "argument --iterations"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--iterations", BIG], "argument --iterations"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--particles", "0"], "argument --particles"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--particles", "10" * 9], "at most"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--workers", "0"], "argument --workers"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--workers", "100000"], "at most 256"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--seed", "-1"], "argument --seed"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--seed", BIG], "argument --seed"),
    (["tune", "motor_pid", "--spec", ""], "argument --spec"),
    (["tune", "motor_pid", "--spec", "x.yaml", "--scheduler", ""], "argument --scheduler"),
    (["tune", "motor_pid", "--spec", "no_such_spec.yaml"], "tuning spec not found"),
    # export-fmu and validate-fmu
    (EXP + ["-o", ""], "argument -o/--output"),
    (["export-fmu", "motor_pid", "--block", "", "-o", "m.fmu"], "argument --block"),
    (["export-fmu", "motor_pid", "--subsystem", "", "-o", "m.fmu"], "argument --subsystem"),
    (EXP + ["-o", "m.fmu", "--name", ""], "argument --name"),
    (EXP + ["-o", "m.fmu", "--name", "a b"], "argument --name"),
    (EXP + ["-o", "m.fmu", "--name", "1abc"], "argument --name"),
    (EXP + ["-o", "m.fmu", "--name", BIG], "argument --name"),
    (EXP + ["-o", "m.fmu", "--set", f"motor.Jm={BIG}"], "number too large"),
    (["validate-fmu", ""], "argument fmu"),
    (["validate-fmu", "no_such.fmu"], "not found"),
    (["validate-fmu", BIG], "argument fmu"),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[" ".join(a)[:70] for a, _m in BAD])
def test_bad_value_exits_2_with_a_message(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    code, out, err = cli(capsys, argv)
    assert code == 2, (code, err[-500:])
    assert message in err
    assert "Traceback" not in out + err
    assert "internal error" not in err


def test_a_file_that_is_no_fmu_is_refused(capsys, tmp_path):
    text = tmp_path / "notes.fmu"
    text.write_text("not a zip archive")
    code, _out, err = cli(capsys, ["validate-fmu", text])
    assert code == 2 and "is not an FMU" in err and "Traceback" not in err


def test_bad_parameter_sets_file(capsys, tmp_path):
    cases = {"latin1.csv": "pid.kp\n\xe9\n".encode("latin-1"),
             "vector.csv": b"pid.kp\n\"[1,2]\"\n",
             "header.csv": b"kp\n1\n"}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        code, _out, err = cli(capsys, RUN + ["--sets", tmp_path / name])
        assert code == 2, (name, err)
        assert name in err and "Traceback" not in err


def test_huge_values_in_a_diagram_file_are_located(capsys, tmp_path):
    """A 400-digit literal or a 99-deep list in the file: file:line and the parameter."""
    for value, message in ((int(BIG), "number too large"), (eval(DEEP), "nested more than")):
        spec = {"name": "big", "time": {"stop": 0.001, "step": 0.001},
                "blocks": {"g": {"type": "math.gain", "k": value}, "c": {"type": "source.constant", "value": 1},
                           "rec": {"type": "sink.recorder"}},
                "connect": ["c.out -> g.in", "g.out -> rec.y"]}
        path = write_diagram(tmp_path, spec)
        code, _out, err = cli(capsys, ["check", path])
        line = next(i for i, text in enumerate(path.read_text().splitlines(), 1) if "k:" in text)
        assert code == 2
        assert f"{path}:{line}" in err and "parameter 'k'" in err and message in err
        assert "internal error" not in err and "Traceback" not in err


def _entry_point():
    script = Path(sys.executable).with_name("simwire")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "simwire.cli"]


@pytest.mark.parametrize("argv, message", [
    (["run", "motor_pid", "--every", "0"], "argument --every"),
    (["run", "motor_pid", "--sweep", "pid.kp=linspace(1, 2, inf)"], "positive whole number"),
    (["run", "motor_pid", "--seed", "-1", "--monte-carlo", "pid.kp=normal(1,0.2)x3"], "argument --seed"),
    (["run", "motor_pid", "--set", f"time.stop={BIG}"], "number too large"),
    (["run", "motor_pid", "--sweep", "pid.kp=linspace(1, 2, 1000000000)"], "members fit"),
])
def test_real_entry_point_prints_no_traceback(tmp_path, argv, message):
    proc = subprocess.run(_entry_point() + argv, capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr[-800:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("simwire") and "error: " in last and message in last
    assert "Traceback" not in proc.stdout + proc.stderr


# ----------------------------------------------------------------------------- properties
ABSURD_TEXT = st.one_of(
    st.integers(max_value=0).map(str),
    st.integers(min_value=2**128).map(str),
    st.sampled_from(["", " ", "nan", "inf", "-inf", "1e400", "abc", "0x10", "1_0e", BIG, "1.5"]),
    st.floats().map(repr),   # never a whole number as text: '5.0', '1e+300', 'nan'
)


@settings(max_examples=60, deadline=None)
@given(value=ABSURD_TEXT, flag=st.sampled_from(["--every", "--seed", "--workers", "--iterations",
                                                "--particles"]))
def test_counts_refuse_absurd_values(value, flag):
    if flag == "--seed" and value.strip().lstrip("-").isdigit() and int(value) == 0:
        return  # 0 is a valid seed
    argv = (["run", "motor_pid", "-q", flag, value] if flag in ("--every", "--seed")
            else ["tune", "motor_pid", "--spec", "x.yaml", flag, value])
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(count=st.one_of(st.integers(max_value=0), st.integers(min_value=10**10),
                       st.floats().filter(lambda x: not (np.isfinite(x) and x == int(x) and x >= 1))),
       start=st.floats(allow_nan=False, width=32))
def test_sweep_counts_refuse_absurd_values(capsys, count, start):
    text = f"pid.kp=linspace({start!r}, 2, {count!r})"
    with mock.patch.dict(os.environ, {"SIMWIRE_MAX_BATCH_GB": "1"}):  # 10^10 members never fit
        code, out, err = cli(capsys, RUN + ["--sweep", text])
    assert code == 2, err
    assert "--sweep" in err and "Traceback" not in out + err


# ----------------------------------------------------------------------------- batch-size guard
def test_a_billion_member_sweep_is_refused_without_allocating(monkeypatch):
    from simwire.errors import DiagramError
    from simwire.sweep import parse_sweeps
    monkeypatch.setenv("SIMWIRE_MAX_BATCH_GB", "1")
    tracemalloc.start()
    started = time.perf_counter()
    with pytest.raises(DiagramError) as info:
        parse_sweeps(["pid.kp=linspace(1, 2, 1000000000)"])
    elapsed = time.perf_counter() - started
    _now, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert elapsed < 2.0
    assert peak < 1 * 2**20  # a linspace of 10^9 floats would be 7.45 GiB
    # 1 GiB over 108 bytes a member (100 of bookkeeping + 8 for one swept value):
    # 1073741824 // 108 = 9942053
    assert "1,000,000,000 batch members" in str(info.value)
    assert "at most 9,942,053 members fit" in str(info.value)


def test_a_grid_is_counted_before_it_is_made(monkeypatch):
    from simwire.errors import DiagramError
    from simwire.sweep import parse_sweeps
    monkeypatch.setenv("SIMWIRE_MAX_BATCH_GB", "1")
    tracemalloc.start()
    with pytest.raises(DiagramError, match="10,000,000,000 batch members"):
        parse_sweeps(["pid.kp=linspace(1, 2, 100000)", "pid.kd=linspace(1, 2, 100000)"])
    _now, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 1 * 2**20


def test_the_graph_guard_names_a_size_that_fits(monkeypatch):
    """Refused with the diagram's sizes; the member count it names compiles."""
    import re
    from simwire.compiler import compile_graph
    from simwire.diagram import load_diagram
    from simwire.errors import DiagramError
    from simwire.sweep import parse_sweeps
    monkeypatch.setenv("SIMWIRE_MAX_BATCH_GB", str(4 / 1024))   # 4 MiB
    diagram = load_diagram("motor_pid", overrides={"time.stop": 0.001})
    with pytest.raises(DiagramError) as info:
        compile_graph(diagram, parse_sweeps(["pid.kp=linspace(1, 2, 30000)"]))   # 30000 x 108 B passes the sweep's check
    message = str(info.value)
    assert "members of motor_pid" in message
    fit = int(re.search(r"at most ([\d,]+) members fit", message).group(1).replace(",", ""))
    per = int(re.search(r"\((\d+) bytes each ", message).group(1))
    assert fit == 4 * 2**20 // per and fit < 30000
    graph = compile_graph(diagram, parse_sweeps([f"pid.kp=linspace(1, 2, {fit})"]))
    assert graph.batch.size == fit
    with pytest.raises(DiagramError, match="at most"):
        compile_graph(diagram, parse_sweeps([f"pid.kp=linspace(1, 2, {fit + 1})"]))


def test_a_bad_memory_limit_variable_is_reported(capsys, monkeypatch):
    monkeypatch.setenv("SIMWIRE_MAX_BATCH_GB", "lots")
    code, _out, err = cli(capsys, RUN + ["--sweep", "pid.kp=linspace(1, 2, 3)"])
    assert code == 2 and "SIMWIRE_MAX_BATCH_GB='lots'" in err


# ----------------------------------------------------------------------------- grouped validation
def _reference(blk, size):
    """The per-member loop the grouped check replaces: first failing member and message."""
    from simwire.errors import DiagramError
    from simwire.fusion import member_values
    for b in range(size):
        try:
            blk.validate(member_values(blk, b))
        except DiagramError as exc:
            return b, str(exc)
    return None


def _grouped(blk, size):
    from simwire.compiler import first_bad_member
    found = first_bad_member(blk, size)
    return None if found is None else (found[0], str(found[1]))


def _saturation(lower, upper):
    from simwire.block import block_class
    blk = block_class("math.saturation")("sat", {})
    blk.set_batched("lower", list(lower))
    blk.set_batched("upper", list(upper))
    return blk


def test_grouped_check_agrees_with_the_member_loop_on_random_members():
    rng = np.random.default_rng(7)
    for trial in range(40):
        size = int(rng.integers(1, 60))
        # few distinct values, so that groups hold several members; some lower > upper
        lower = rng.integers(-3, 3, size).astype(float)
        upper = rng.integers(-3, 3, size).astype(float) + (3 if trial % 4 == 0 else 0)
        blk = _saturation(lower, upper)
        assert _grouped(blk, size) == _reference(blk, size), trial


class _Reads:
    """A check whose reads depend on the values: ``b`` is looked at only where ``a > 0``."""

    @staticmethod
    def make(a, b, through_vars=False):
        from simwire.block import Block, Param

        class Probe(Block):
            params = (Param("a", 0.0), Param("b", 0.0))

            def validate(self, p):
                values = vars(p) if through_vars else None
                a = values["a"] if through_vars else p.a
                if a > 0 and (values["b"] if through_vars else p.b) >= 1:
                    raise self.error(f"b must be below 1 where a > 0, got {p.b}")

        blk = Probe("probe", {})
        blk.set_batched("a", list(a))
        blk.set_batched("b", list(b))
        return blk


@pytest.mark.parametrize("through_vars", [False, True])
def test_grouped_check_follows_value_dependent_reads(through_vars):
    rng = np.random.default_rng(11)
    for trial in range(40):
        size = int(rng.integers(2, 50))
        a = rng.choice([-1.0, 1.0], size, p=[0.8, 0.2])
        b = rng.choice([0.0, 2.0], size)
        blk = _Reads.make(a, b, through_vars)
        assert _grouped(blk, size) == _reference(blk, size), trial


def test_a_sweep_of_an_unchecked_value_runs_the_check_once(monkeypatch):
    """pid.kp is not read by control.pid's checks: 10^4 members, one check call; a 3-value
    motor.Jm axis of the same grid: three calls (one per distinct value)."""
    from simwire.compiler import compile_graph, first_bad_member
    from simwire.diagram import load_diagram
    from simwire.sweep import parse_sweeps
    diagram = load_diagram("motor_pid", overrides={"time.stop": 0.001})
    graph = compile_graph(diagram, parse_sweeps(["pid.kp=linspace(1, 2, 3334)", "motor.Jm=[0.1, 0.2, 0.3]"]))
    calls = {}
    for name in ("pid", "motor"):
        blk = graph.blocks[name]
        original = blk.validate
        monkeypatch.setattr(blk, "validate", lambda p, original=original, name=name: (
            calls.__setitem__(name, calls.get(name, 0) + 1), original(p))[1])
        assert first_bad_member(blk, graph.batch.size) is None
    assert graph.batch.size == 10002
    assert calls == {"pid": 1, "motor": 3}


@pytest.mark.parametrize("every", [0, -5, 1.5, True, "2"])
def test_run_refuses_a_bad_record_stride_from_python_too(every):
    from simwire.compiler import compile as compile_model
    from simwire.diagram import load_diagram
    from simwire.errors import DiagramError
    model = compile_model(load_diagram("motor_pid", overrides={"time.stop": 0.001}))
    with pytest.raises(DiagramError, match="record_every must be a whole number of steps >= 1"):
        model.run(record_every=every)
