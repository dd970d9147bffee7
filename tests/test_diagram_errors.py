"""Bad diagrams: every problem is reported with its text and location.

Each test writes a small YAML diagram to ``tmp_path`` and checks the error text and where
it points: file, line (found from a marker in the text, so the tests say which line they
mean), block and port.  Through the Python API (``load_diagram`` + ``compile``, catching
``DiagramError`` and reading ``.problems``) and, for some, through ``simwire check``:
exit code 2, the message on stderr, no traceback.
"""

import os
from pathlib import Path

import pytest

from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram

from conftest import diagram_problems, line_of, one, simwire_cli
from conftest import write_text_diagram as write

REPO = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- helpers
def problems(path, overrides=None):
    """Every problem found loading and compiling ``path``."""
    return diagram_problems(path, overrides)


def at(problem, path, line, block=None, port=None):
    where = problem.where
    assert where.file == str(path), str(problem)
    assert where.line == line, str(problem)
    assert where.block == block, str(problem)
    assert where.port == port, str(problem)
    # and the printed form names file:line first
    assert str(problem).startswith(f"{path}:{line}: ")


def simwire(*args, env=None):
    return simwire_cli(*args, env=env)


def cli_error(*args, env=None) -> str:
    proc = simwire(*args, env=env)
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("simwire: error: ")
    return proc.stderr


GOOD = """\
name: good
time:
  stop: 1
  step: 0.1
blocks:
  c:
    type: source.constant
    value: 2
  g:
    type: math.gain
    k: 3
  rec:
    type: sink.recorder
connect:
  - c.out -> g.in
  - g.out -> rec.y
"""


def test_the_good_diagram_is_good(tmp_path):
    model = compile_model(load_diagram(write(tmp_path, GOOD)))
    assert list(model.run(quiet=True)["rec.y"]) == [6.0] * 11


# ----------------------------------------------------------------------------- YAML
def test_yaml_syntax_error_has_line_and_column(tmp_path):
    path = write(tmp_path, GOOD.replace("    value: 2", "    value: [1, 2"))
    p = one(problems(path), "YAML syntax error")
    # the flow sequence opened on the value line is still open where the next key starts
    assert p.where.line == line_of(path, "  g:")
    assert "column 4" in p.message
    assert f"started at line {line_of(path, 'value: [1, 2')}" in p.message
    at(p, path, line_of(path, "  g:"))


def test_yaml_syntax_error_bad_indentation(tmp_path):
    path = write(tmp_path, GOOD.replace("    k: 3", "   k: 3"))
    p = one(problems(path), "YAML syntax error")
    assert p.where.line == line_of(path, "   k: 3")
    assert "column" in p.message


def test_yaml_syntax_error_through_the_cli(tmp_path):
    path = write(tmp_path, GOOD.replace("  stop: 1", "  stop: 1: 2"))
    err = cli_error("check", path)
    assert f"{path}:{line_of(path, 'stop: 1: 2')}: YAML syntax error, column" in err
    assert "mapping values are not allowed here" in err


def test_yaml_value_that_pyyaml_cannot_construct(tmp_path):
    # a timestamp with month 13: PyYAML raises ValueError; we report it with its line
    path = write(tmp_path, GOOD.replace("name: good", "name: 2001-13-01"))
    p = one(problems(path), "cannot read the value")
    assert "month must be in 1..12" in p.message
    at(p, path, 1)


def test_unsafe_yaml_tags_are_refused(tmp_path):
    path = write(tmp_path, GOOD.replace("value: 2", "value: !!python/object/apply:os.system [ls]"))
    p = one(problems(path), "could not determine a constructor")
    at(p, path, line_of(path, "value: !!python"))


def test_empty_file(tmp_path):
    path = write(tmp_path, "")
    at(one(problems(path), "is empty"), path, 1)


def test_diagram_that_is_not_a_mapping(tmp_path):
    path = write(tmp_path, "- a\n- b\n")
    p = one(problems(path), "must be a mapping")
    assert "got a list" in p.message
    at(p, path, 1)


def test_missing_diagram_file(tmp_path):
    p = one(problems(tmp_path / "nope.yaml"), "diagram file not found")
    assert p.where.file == str(tmp_path / "nope.yaml")
    err = cli_error("check", tmp_path / "nope.yaml")
    assert "diagram file not found" in err


def test_duplicate_keys_are_reported(tmp_path):
    path = write(tmp_path, GOOD.replace("    k: 3", "    k: 3\n    k: 4")
                 .replace("  step: 0.1", "  step: 0.1\n  step: 0.2"))
    found = problems(path)
    at(one(found, "parameter 'k' given twice"), path, line_of(path, "k: 4"), "g")
    at(one(found, "key 'step' appears twice"), path, line_of(path, "step: 0.2"))


def test_yaml_merge_keys_are_not_duplicates(tmp_path):
    path = write(tmp_path, GOOD.replace("  g:\n    type: math.gain\n    k: 3",
                                        "  g: &gain\n    type: math.gain\n    k: 3\n"
                                        "  g2:\n    <<: *gain\n    k: 5")
                 .replace("  - g.out -> rec.y", "  - g.out -> [rec.y, g2.in]\n  - g2.out -> rec.z"))
    result = compile_model(load_diagram(path)).run(quiet=True)
    assert result["rec.z"][0] == 30.0


# ----------------------------------------------------------------------------- blocks
def test_unknown_block_type_with_did_you_mean(tmp_path):
    path = write(tmp_path, GOOD.replace("type: math.gain", "type: math.gian"))
    p = one(problems(path), "unknown block type 'math.gian'")
    assert "did you mean math.gain" in p.message
    at(p, path, line_of(path, "  g:"), "g")


def test_unknown_block_type_without_close_match_points_to_the_list(tmp_path):
    path = write(tmp_path, GOOD.replace("type: math.gain", "type: zzzzzz"))
    p = one(problems(path), "unknown block type 'zzzzzz'")
    assert "simwire blocks" in p.message


def test_unknown_block_type_through_the_cli(tmp_path):
    path = write(tmp_path, GOOD.replace("type: math.gain", "type: math.gian"))
    err = cli_error("check", path)
    assert f"{path}:{line_of(path, '  g:')}: block 'g': unknown block type 'math.gian'" in err
    assert "did you mean math.gain" in err


def test_unknown_parameter_names_the_key_and_its_line(tmp_path):
    path = write(tmp_path, GOOD.replace("    k: 3", "    k: 3\n    gain: 4"))
    p = one(problems(path), "unknown parameter 'gain'")
    assert "math.gain" in p.message and "known: k" in p.message
    at(p, path, line_of(path, "gain: 4"), "g")


def test_missing_required_parameter(tmp_path):
    path = write(tmp_path, GOOD.replace("    value: 2\n", ""))
    p = one(problems(path), "missing required parameter 'value'")
    assert "source.constant" in p.message
    at(p, path, line_of(path, "  c:"), "c")


def test_bad_expression_in_a_parameter(tmp_path):
    path = write(tmp_path, GOOD.replace("k: 3", "k: 3*/2"))
    p = one(problems(path), "parameter 'k'")
    assert "bad expression '3*/2'" in p.message and "syntax error" in p.message
    at(p, path, line_of(path, "k: 3*/2"), "g")


def test_unknown_name_in_an_expression(tmp_path):
    path = write(tmp_path, GOOD.replace("k: 3", "k: 2*kp").replace("name: good", "name: good\nparameters:\n  Kp: 2"))
    p = one(problems(path), "unknown name 'kp'")
    assert "did you mean Kp?" in p.message
    at(p, path, line_of(path, "k: 2*kp"), "g")


def test_bad_diagram_parameter(tmp_path):
    path = write(tmp_path, GOOD.replace("name: good", "name: good\nparameters:\n  K: 1/0\n  K2: 2*K")
                 .replace("k: 3", "k: K2"))
    found = problems(path)
    at(one(found, "parameter 'K'", "division by zero"), path, line_of(path, "K: 1/0"))
    # what follows from K (K2, then g.k) is not reported again
    assert len(found) == 1, found


def test_block_without_type(tmp_path):
    path = write(tmp_path, GOOD.replace("    type: math.gain\n", ""))
    at(one(problems(path), "block has no 'type'"), path, line_of(path, "  g:"), "g")


def test_bad_block_name(tmp_path):
    path = write(tmp_path, GOOD.replace("  g:", "  2g:"))
    p = one(problems(path), "block name '2g' must be a letter or _")
    at(p, path, line_of(path, "  2g:"))


# ----------------------------------------------------------------------------- wiring
def test_unknown_output_port_lists_the_ports(tmp_path):
    path = write(tmp_path, GOOD.replace("g.out -> rec.y", "g.outt -> rec.y"))
    p = one(problems(path), "unknown output port 'outt'")
    assert "of math.gain" in p.message and "(outputs: out)" in p.message
    assert "did you mean out?" in p.message
    at(p, path, line_of(path, "g.outt"), "g", "outt")


def test_unknown_input_port_lists_the_ports(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.01}
        blocks:
          v:
            type: source.step
          motor:
            type: motor.dc
          rec:
            type: sink.recorder
        connect:
          - v.out -> motor.volts
          - motor.angle -> rec.angle
        """)
    found = problems(path)
    p = one(found, "unknown input port 'volts'")
    assert "(inputs: voltage, load)" in p.message and "did you mean voltage" in p.message
    at(p, path, line_of(path, "motor.volts"), "motor", "volts")


def test_unknown_block_in_a_connection(tmp_path):
    path = write(tmp_path, GOOD.replace("c.out -> g.in", "cc.out -> g.in"))
    p = one(problems(path), "unknown block 'cc' in connection")
    assert "did you mean c" in p.message
    at(p, path, line_of(path, "cc.out"), "cc")


def test_input_driven_twice_names_both_lines(tmp_path):
    path = write(tmp_path, GOOD + "  - c.out -> rec.c\n  - c.out -> g.in\n")
    first, second = line_of(path, "c.out -> g.in"), line_of(path, "c.out -> g.in", 2)
    p = one(problems(path), "driven twice")
    assert f"(line {first})" in p.message and f"(line {second})" in p.message
    assert "by c.out" in p.message
    at(p, path, second, "g", "in")


def test_undriven_input(tmp_path):
    path = write(tmp_path, GOOD.replace("  - c.out -> g.in\n", ""))
    p = one(problems(path), "input 'in' is not connected")
    at(p, path, line_of(path, "  g:"), "g", "in")


def test_several_outputs_need_a_port_name(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.01}
        blocks:
          v: {type: source.step}
          motor: {type: motor.dc}
          rec: {type: sink.recorder}
        connect:
          - v -> motor.voltage
          - motor -> rec.angle
        """)
    p = one(problems(path), "'motor' has 4 outputs")
    assert "angle, speed, current, torque" in p.message and "motor.PORT" in p.message
    at(p, path, line_of(path, "motor -> rec"), "motor")


# ----------------------------------------------------------------------------- widths
def test_width_mismatch_matrix_gain(tmp_path):
    path = write(tmp_path, GOOD.replace("value: 2", "value: [1, 2]")
                 .replace("k: 3", "k: [[1, 2, 3], [4, 5, 6]]"))
    p = one(problems(path), "width mismatch")
    assert "2x3 matrix" in p.message and "must be 3 wide" in p.message and "2 wide" in p.message
    at(p, path, line_of(path, "c.out -> g.in"), "g", "in")


def test_width_mismatch_between_sum_inputs(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.1}
        blocks:
          a:
            type: source.constant
            value: [1, 2]
          b:
            type: source.constant
            value: [1, 2, 3]
          s:
            type: math.sum
          rec:
            type: sink.recorder
        connect:
          - a.out -> s.in1
          - b.out -> s.in2
          - s.out -> rec.y
        """)
    p = one(problems(path), "width mismatch")
    assert "in1=2" in p.message and "in2=3" in p.message
    at(p, path, line_of(path, "  s:"), "s")


# ----------------------------------------------------------------------------- loops
LOOP = """\
time:
  stop: 0.3
  step: 0.1
blocks:
  ref:
    type: source.step
  sum:
    type: math.sum
    signs: "+-"
  gain:
    type: math.gain
    k: 2
  rec:
    type: sink.recorder
connect:
  - ref.out -> sum.in1
  - sum.out -> gain.in
  - gain.out -> sum.in2
  - gain.out -> rec.y
"""


def test_algebraic_loop_cycle_text(tmp_path):
    path = write(tmp_path, LOOP)
    p = one(problems(path), "algebraic loop")
    # starts at the output of the block written first and follows the signal
    assert "algebraic loop: sum.out -> gain.in -> gain.out -> sum.in2, " \
           "and sum.in2 feeds sum.out at the same instant" in p.message
    lines = f"{line_of(path, 'sum.out -> gain.in')}, {line_of(path, 'gain.out -> sum.in2')}"
    assert f"(connections on lines {lines})" in p.message
    assert "linear.unit_delay" in p.message and "linear.memory" in p.message
    at(p, path, line_of(path, "  sum:"), "sum")


def test_algebraic_loop_text_follows_the_file_order(tmp_path):
    # the same loop with the gain written first starts at the gain
    text = LOOP.replace("  sum:\n    type: math.sum\n    signs: \"+-\"\n", "") \
               .replace("  rec:", "  sum:\n    type: math.sum\n    signs: \"+-\"\n  rec:")
    path = write(tmp_path, text)
    p = one(problems(path), "algebraic loop")
    assert "algebraic loop: gain.out -> sum.in2 -> sum.out -> gain.in, and gain.in feeds gain.out" \
        in p.message
    at(p, path, line_of(path, "  gain:"), "gain")


def test_algebraic_loop_through_the_cli(tmp_path):
    err = cli_error("check", write(tmp_path, LOOP))
    assert "algebraic loop: sum.out -> gain.in -> gain.out -> sum.in2" in err


@pytest.mark.parametrize("breaker", ["{type: linear.unit_delay, sample_time: 0.1}",
                                     "{type: linear.memory}"])
def test_loop_broken_by_a_delay_compiles_and_runs(tmp_path, breaker):
    text = LOOP.replace("  rec:", f"  d: {breaker}\n  rec:") \
               .replace("gain.out -> sum.in2", "gain.out -> d.in\n  - d.out -> sum.in2")
    model = compile_model(load_diagram(write(tmp_path, text)))
    # y_k = 2 * (1 - y_{k-1}), y_{-1} = 0
    assert list(model.run(quiet=True)["rec.y"]) == [2.0, -2.0, 6.0, -10.0]


def test_loop_through_an_integrator_compiles(tmp_path):
    text = LOOP.replace("  rec:", "  i: {type: linear.integrator}\n  rec:") \
               .replace("gain.out -> sum.in2", "gain.out -> i.in\n  - i.out -> sum.in2")
    assert compile_model(load_diagram(write(tmp_path, text))).graph.order


# ----------------------------------------------------------------------------- data, time
def test_missing_data_file_mentions_simwire_data_path(tmp_path, monkeypatch):
    monkeypatch.delenv("SIMWIRE_DATA_PATH", raising=False)
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.1}
        blocks:
          tab:
            type: source.table
            file: no_such_file.csv
            columns: [x]
          rec:
            type: sink.recorder
        connect:
          - tab.x -> rec.x
        """)
    p = one(problems(path), "data file 'no_such_file.csv' not found")
    assert "SIMWIRE_DATA_PATH" in p.message and str(tmp_path) in p.message
    at(p, path, line_of(path, "file: no_such_file.csv"), "tab")


def test_missing_data_file_through_the_cli(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.1}
        blocks:
          tab: {type: source.table, file: no_such_file.csv, columns: [x]}
          rec: {type: sink.recorder}
        connect:
          - tab.x -> rec.x
        """)
    env = {k: v for k, v in os.environ.items() if k != "SIMWIRE_DATA_PATH"}
    err = cli_error("check", path, env=env)
    assert "no_such_file.csv" in err and "SIMWIRE_DATA_PATH" in err


def test_sample_time_not_a_multiple_of_the_step_proposes_a_step(tmp_path):
    path = write(tmp_path, """\
        time:
          stop: 0.9
          step: 0.03
        blocks:
          ref:
            type: source.step
          z:
            type: linear.zoh
            sample_time: 0.1
          rec:
            type: sink.recorder
        connect:
          - ref.out -> z.in
          - z.out -> rec.y
        """)
    p = one(problems(path), "sample_time 0.1 s is not an integer multiple of the step h = 0.03 s")
    assert "use time.step = 0.025" in p.message
    at(p, path, line_of(path, "sample_time: 0.1"), "z")


def test_proposed_step_divides_every_sample_time(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.04}
        blocks:
          ref: {type: source.step}
          z1: {type: linear.zoh, sample_time: 0.1}
          z2: {type: linear.zoh, sample_time: 0.15}
          rec: {type: sink.recorder}
        connect:
          - ref.out -> [z1.in, z2.in]
          - z1.out -> rec.a
          - z2.out -> rec.b
        """)
    found = problems(path)
    assert len(found) == 2
    # gcd(0.1, 0.15) = 0.05, and the largest divisor of it not above 0.04 is 0.025
    assert all("use time.step = 0.025, which divides every sample time" in p.message for p in found)
    # and the proposal works
    model = compile_model(load_diagram(path, {"time.step": "0.025"}))
    assert model.n_steps == 40


def test_exact_rational_sample_time_and_step(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 1/699}
        parameters: {T: 1/69.9}
        blocks:
          ref: {type: source.step}
          z: {type: linear.zoh, sample_time: T}
          rec: {type: sink.recorder}
        connect:
          - ref.out -> z.in
          - z.out -> rec.y
        """)
    model = compile_model(load_diagram(path))
    assert model.graph.periods["z"] == (10, 0)


def test_unknown_top_level_key(tmp_path):
    path = write(tmp_path, GOOD + "colour: red\n")
    p = one(problems(path), "unknown top-level key 'colour'")
    assert "known: name, description, time" in p.message
    at(p, path, line_of(path, "colour: red"))


def test_unknown_top_level_key_did_you_mean(tmp_path):
    path = write(tmp_path, GOOD.replace("connect:", "conect:"))
    p = one(problems(path), "unknown top-level key 'conect'")
    assert "did you mean connect?" in p.message


def test_unknown_time_key(tmp_path):
    path = write(tmp_path, GOOD.replace("  step: 0.1", "  step: 0.1\n  stpo: 3"))
    p = one(problems(path), "unknown key 'time.stpo'")
    assert "did you mean stop, step?" in p.message and "known: start, stop, step, solver" in p.message
    at(p, path, line_of(path, "stpo: 3"))


def test_missing_time_stop(tmp_path):
    path = write(tmp_path, GOOD.replace("  stop: 1\n", ""))
    at(one(problems(path), "missing 'time.stop'"), path, line_of(path, "time:"))


def test_missing_time_section(tmp_path):
    path = write(tmp_path, GOOD.replace("time:\n  stop: 1\n  step: 0.1\n", ""))
    p = one(problems(path), "missing 'time' section")
    assert p.where.file == str(path)


@pytest.mark.parametrize("value, words", [("0", "time.step must be positive"),
                                          ("-1", "time.step must be positive"),
                                          ("inf", "expected a finite number"),
                                          ("[1, 2]", "expected one number"),
                                          ("1/0", "division by zero")])
def test_bad_time_step(tmp_path, value, words):
    path = write(tmp_path, GOOD.replace("step: 0.1", f"step: {value}"))
    p = one(problems(path), words)
    assert p.where.line == line_of(path, f"step: {value}")


def test_stop_before_start(tmp_path):
    path = write(tmp_path, GOOD.replace("  stop: 1", "  start: 2\n  stop: 1"))
    at(one(problems(path), "time.stop (1) is before time.start (2)"), path, line_of(path, "stop: 1"))


def test_unknown_solver(tmp_path):
    path = write(tmp_path, GOOD.replace("  step: 0.1", "  step: 0.1\n  solver: rk45"))
    p = one(problems(path), "unknown solver 'rk45'")
    assert "rk4, euler, heun" in p.message
    at(p, path, line_of(path, "solver: rk45"))


# ----------------------------------------------------------------------------- connections
@pytest.mark.parametrize("bad, words", [
    ("c.out => g.in", "a connection must look like 'a.out -> b.in'"),
    ("c.out -> g.in -> rec.q", "write one '->' per connection"),
    ("c..out -> rec.q", "expected 'block.port', got 'c..out'"),
    ("c.out ->", "expected 'block.port', got ''"),
    ("{from: c.out}", "goes nowhere"),
    ("{from: c.out, to: {a: 1}}", "'to' must be one block.port or a list"),
    ("42", "a connection must look like"),
])
def test_bad_connection_syntax(tmp_path, bad, words):
    path = write(tmp_path, GOOD + f"  - {bad}\n")
    p = one(problems(path), words)
    at(p, path, line_of(path, f"- {bad}", exact=True))


def test_connect_must_be_a_list(tmp_path):
    path = write(tmp_path, GOOD.replace("connect:\n  - c.out -> g.in\n  - g.out -> rec.y\n",
                                        "connect: c.out -> g.in\n"))
    p = one(problems(path), "'connect' must be a list")
    at(p, path, line_of(path, "connect:"))


# ----------------------------------------------------------------------------- overrides
def test_set_of_an_unknown_block(tmp_path):
    path = write(tmp_path, GOOD)
    p = one(problems(path, {"gg.k": 2}), "--set gg.k: no block 'gg' in the diagram")
    assert "did you mean g" in p.message and "blocks: c, g, rec" in p.message
    assert p.where.file == str(path) and p.where.line is None


def test_set_of_an_unknown_parameter(tmp_path):
    path = write(tmp_path, GOOD)
    p = one(problems(path, {"g.kk": 2}), "--set g.kk: unknown parameter 'kk' for math.gain")
    assert "known: k" in p.message
    assert p.where.block == "g"


def test_set_of_an_unknown_diagram_parameter(tmp_path):
    path = write(tmp_path, GOOD.replace("name: good", "name: good\nparameters: {K: 1}"))
    p = one(problems(path, {"KK": 2}), "--set KK: no diagram parameter 'KK'")
    assert "did you mean K?" in p.message


def test_set_of_a_bad_value(tmp_path):
    path = write(tmp_path, GOOD)
    p = one(problems(path, {"g.k": "1/0"}), "--set g.k: parameter 'k'", "division by zero")
    assert p.where.block == "g"


def test_set_cannot_change_a_block_type(tmp_path):
    p = one(problems(write(tmp_path, GOOD), {"g.type": "math.sum"}), "type cannot be changed")
    assert p.where.block == "g"


def test_set_through_the_cli(tmp_path):
    path = write(tmp_path, GOOD)
    err = cli_error("check", path, "--set", "gg.k=2", "--set", "g.kk=3", "--set", "time.stpo=1")
    assert "3 problems:" in err             # all listed, not only the first
    assert "--set gg.k: no block 'gg'" in err
    assert "--set g.kk: unknown parameter 'kk'" in err
    assert "--set time.stpo: unknown time key" in err


def test_set_override_works(tmp_path):
    path = write(tmp_path, GOOD)
    result = compile_model(load_diagram(path, {"g.k": "10", "time.stop": "0.2"})).run(quiet=True)
    assert list(result["rec.y"]) == [20.0, 20.0, 20.0]


# ----------------------------------------------------------------------------- sub-diagrams
SUB = """\
parameters:
  k: 1
blocks:
  g:
    type: math.gain
    k: k
inputs:
  u: g.in
outputs:
  y: g.out
"""

OUTER = """\
time: {stop: 1, step: 0.5}
blocks:
  c:
    type: source.constant
    value: 2
  sub:
    type: diagram
    file: sub.yaml
    k: 3
  rec:
    type: sink.recorder
connect:
  - c.out -> sub.u
  - sub.y -> rec.y
"""


def test_sub_diagram_unknown_exposed_port(tmp_path):
    write(tmp_path, SUB, "sub.yaml")
    path = write(tmp_path, OUTER.replace("sub.y -> rec.y", "sub.z -> rec.y"))
    p = one(problems(path), "sub-diagram 'sub' has no output 'z'")
    assert "exposed outputs: y" in p.message
    at(p, path, line_of(path, "sub.z -> rec.y"), "sub", "z")


def test_sub_diagram_exposes_an_unknown_inner_port(tmp_path):
    sub = write(tmp_path, SUB.replace("y: g.out", "y: g.outt"), "sub.yaml")
    path = write(tmp_path, OUTER)
    p = one(problems(path), "unknown output port 'outt'")
    # reported where it is written: the sub-diagram's outputs line
    at(p, sub, line_of(sub, "y: g.outt"), "sub/g", "outt")
    assert f"used at {path}:{line_of(path, 'sub.y -> rec.y')}" in p.message


def test_sub_diagram_exposes_an_unknown_inner_block(tmp_path):
    sub = write(tmp_path, SUB.replace("u: g.in", "u: q.in"), "sub.yaml")
    path = write(tmp_path, OUTER)
    found = problems(path)
    p = one(found, "exposed input 'u' refers to unknown block 'q'")
    at(p, sub, line_of(sub, "u: q.in"))
    assert len(found) == 1, found     # and no follow-up "sub has no input 'u'"


def test_sub_diagram_file_missing(tmp_path):
    path = write(tmp_path, OUTER)
    found = problems(path)
    p = one(found, "sub-diagram file", "not found")
    assert str(tmp_path / "sub.yaml") in p.message
    at(p, path, line_of(path, "  sub:"), "sub")
    assert len(found) == 1, found     # no follow-up problems about its ports


def test_sub_diagram_file_missing_through_the_cli(tmp_path):
    err = cli_error("check", write(tmp_path, OUTER))
    assert "sub-diagram file" in err and "not found" in err


def test_sub_diagram_including_itself(tmp_path):
    path = write(tmp_path, OUTER.replace("file: sub.yaml", "file: d.yaml"))
    p = one(problems(path), "sub-diagram includes itself")
    assert "(d.yaml -> d.yaml)" in p.message
    at(p, path, line_of(path, "  sub:"), "sub")


def test_sub_diagrams_including_each_other(tmp_path):
    write(tmp_path, SUB.replace("blocks:", "blocks:\n  back:\n    type: diagram\n    file: d.yaml"),
          "sub.yaml")
    path = write(tmp_path, OUTER)
    p = one(problems(path), "sub-diagram includes itself")
    assert "(d.yaml -> sub.yaml -> d.yaml)" in p.message
    assert p.where.file == str(tmp_path / "sub.yaml") and p.where.block == "sub/back"


def test_sub_diagram_unknown_parameter(tmp_path):
    write(tmp_path, SUB, "sub.yaml")
    path = write(tmp_path, OUTER.replace("    k: 3", "    kk: 3"))
    p = one(problems(path), "sub-diagram sub.yaml has no parameter 'kk'")
    assert "did you mean k?" in p.message and "its parameters: k" in p.message
    at(p, path, line_of(path, "kk: 3"), "sub")


def test_sub_diagram_block_without_file(tmp_path):
    path = write(tmp_path, OUTER.replace("    file: sub.yaml\n", ""))
    at(one(problems(path), "needs 'file'"), path, line_of(path, "  sub:"), "sub")


def test_problem_inside_a_sub_diagram_names_its_file(tmp_path):
    sub = write(tmp_path, SUB.replace("    k: k", "    k: k\n    gain: 2"), "sub.yaml")
    p = one(problems(write(tmp_path, OUTER)), "unknown parameter 'gain'")
    at(p, sub, line_of(sub, "gain: 2"), "sub/g")


# ----------------------------------------------------------------------------- together
def test_three_problems_are_reported_together(tmp_path):
    path = write(tmp_path, """\
        time:
          stop: 0.9
          step: 0.03
        blocks:
          ref:
            type: source.step
          g:
            type: math.gain
            k: 2
            gian: 3
          s:
            type: math.sum
          z:
            type: linear.zoh
            sample_time: 0.1
          rec:
            type: sink.recorder
        connect:
          - ref.out -> [z.in, s.in1, g.in]
          - z.out -> rec.z
          - g.out -> rec.g
          - s.out -> rec.s
        """)
    found = problems(path)
    assert len(found) == 3, found
    at(one(found, "unknown parameter 'gian'"), path, line_of(path, "gian: 3"), "g")
    at(one(found, "input 'in2' is not connected"), path, line_of(path, "  s:"), "s", "in2")
    at(one(found, "sample_time 0.1 s is not an integer multiple"), path,
       line_of(path, "sample_time"), "z")


def test_problems_of_different_stages_are_reported_together(tmp_path):
    path = write(tmp_path, """\
        time:
          stop: 0.9
          step: 0.03
        colour: red
        blocks:
          ref:
            type: source.step
          g:
            type: math.gian
          h:
            type: math.gain
            k: 1/0
          rec:
            type: sink.recorder
        connect:
          - ref.out -> h.in
          - h.out -> rec.h
          - g.out => rec.g
        """)
    found = problems(path)
    at(one(found, "unknown top-level key 'colour'"), path, line_of(path, "colour"))
    at(one(found, "unknown block type 'math.gian'"), path, line_of(path, "  g:"), "g")
    at(one(found, "division by zero"), path, line_of(path, "k: 1/0"), "h")
    at(one(found, "a connection must look like"), path, line_of(path, "g.out => rec.g"))
    assert len(found) == 4, found


def test_three_problems_through_the_cli(tmp_path):
    path = write(tmp_path, """\
        time:
          stop: 1
          step: 0.1
        blocks:
          c:
            type: source.constant
            value: 1
          g:
            type: math.gain
            k: 2
            kk: 1
          s:
            type: math.sum
          rec:
            type: sink.recorder
        connect:
          - c.out -> [s.in1, g.in]
          - s.out -> rec.s
          - c.out -> s.in3
        """)
    err = cli_error("check", path)
    assert "3 problems:" in err
    assert f"{path}:{line_of(path, 'kk: 1')}: block 'g': unknown parameter 'kk'" in err
    assert f"{path}:{line_of(path, '  s:')}: block 's', port 'in2': input 'in2' is not connected" in err
    assert f"{path}:{line_of(path, 's.in3')}: block 's', port 'in3': unknown input port 'in3'" in err
