"""Edges of the diagram format: the time grid, unconnected blocks, names, collected problems.

- The horizon ``time.stop - time.start`` must be an integer multiple of ``time.step`` (and
  not shorter than one step): otherwise the run would silently stop early.  The error
  proposes stops and steps that fit; the tests check them with exact fractions.
- A step count no run can take is one short error with the count.
- Blocks with nothing connected compile with warnings (``model.warnings``, Python
  ``SimwireWarning``, and ``simwire: warning:`` lines from the CLI), never errors.
- A diagram name that is not found gets "did you mean" among the shipped diagrams.
- Problems of blocks, connections and sub-diagram exposures come together, without
  follow-up problems about connections that a reported problem already explains.
"""

import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import simwire
from simwire.compiler import compile as compile_model
from simwire.diagram import load_diagram
from simwire.errors import DiagramError, SimwireWarning

from conftest import diagram_problems, line_of, one, shipped_diagram_files, shipped_diagrams, simwire_cli
from conftest import write_text_diagram as write
from fmu_fixtures import fmus  # noqa: F401 - pytest fixture

REPO = Path(__file__).resolve().parents[1]
DIAGRAMS = REPO / "diagrams"


# ----------------------------------------------------------------------------- helpers
def problems(path, overrides=None):
    return diagram_problems(path, overrides, warn=False)


def compiled(path, overrides=None):
    return compile_model(load_diagram(path, overrides), warn=False)


def proposals(message, key):
    """The values proposed as ``key = a or b`` in a message, as exact fractions."""
    advice = message.split("; use ", 1)[1]
    match = re.search(rf"{re.escape(key)} = (.+?)(?:, which|, or |$)", advice)
    assert match, message
    return [Fraction(text.strip()) for text in match.group(1).split(" or ")]


CHAIN = """\
time:
  stop: STOP
  step: STEP
blocks:
  ref:
    type: source.step
  g:
    type: math.gain
    k: 2
  rec:
    type: sink.recorder
connect:
  - ref.out -> g.in
  - g.out -> rec.y
"""


def chain(folder, stop, step):
    return write(folder, CHAIN.replace("STOP", str(stop)).replace("STEP", str(step)))


# ----------------------------------------------------------------------------- the horizon
def test_horizon_not_a_multiple_of_the_step_is_an_error(tmp_path):
    path = chain(tmp_path, 1, 0.3)
    (p,) = problems(path)
    assert p.message.startswith("time.stop - time.start = 1 s is not an integer multiple of the step "
                                "h = 0.3 s")
    assert "the run would end at t = 0.9 s" in p.message
    assert p.where.file == str(path) and p.where.line == line_of(path, "step: 0.3")
    assert str(p).startswith(f"{path}:{line_of(path, 'step: 0.3')}: time.stop")


def test_proposed_steps_divide_the_horizon_and_are_the_nearest(tmp_path):
    (p,) = problems(chain(tmp_path, 1, 0.3))
    steps = proposals(p.message, "time.step")
    # 1/0.3 = 3.33 steps: the divisors of 1 s nearest to 0.3 s are 1/4 and 1/3
    assert sorted(steps) == [Fraction(1, 4), Fraction(1, 3)]
    assert "time.step = 0.25 or 1/3" in p.message
    for step in steps:
        assert (Fraction(1) / step).denominator == 1


def test_proposed_stops_are_multiples_of_the_step_around_the_stop(tmp_path):
    (p,) = problems(chain(tmp_path, 1, 0.3))
    stops = proposals(p.message, "time.stop")
    assert stops == [Fraction(9, 10), Fraction(12, 10)]
    assert all((s / Fraction(3, 10)).denominator == 1 for s in stops)


@pytest.mark.parametrize("key", ["time.step", "time.stop"])
def test_following_a_proposal_compiles_and_ends_at_the_stop(tmp_path, key):
    path = chain(tmp_path, 1, 0.3)
    (p,) = problems(path)
    for value in proposals(p.message, key):
        text = f"{value.numerator}/{value.denominator}"
        model = compiled(path, {key: text})
        stop = value if key == "time.stop" else Fraction(1)
        step = value if key == "time.step" else Fraction(3, 10)
        assert model.n_steps == stop / step


def test_step_longer_than_the_horizon_is_an_error(tmp_path):
    (p,) = problems(chain(tmp_path, 0.5, 2))
    assert "time.step = 2 s is longer than the horizon time.stop - time.start = 0.5 s" in p.message
    assert proposals(p.message, "time.step") == [Fraction(1, 2)]
    assert proposals(p.message, "time.stop") == [Fraction(2)]


def test_the_issues_cases_exit_2_through_the_cli(tmp_path):
    path = chain(tmp_path, 5, 0.1)
    for sets, words in ((["time.step=0.3", "time.stop=1"], "the run would end at t = 0.9 s"),
                        (["time.step=2", "time.stop=0.5"], "is longer than the horizon")):
        proc = simwire_cli("check", path, *[a for s in sets for a in ("--set", s)])
        assert proc.returncode == 2, proc.stderr + proc.stdout
        assert "Traceback" not in proc.stderr
        # both keys come from --set: located at the time: line, and said so
        assert proc.stderr.startswith(f"simwire: error: {path}:{line_of(path, 'time:')}: ")
        assert words in proc.stderr and "time.stop and time.step from --set" in proc.stderr


def test_proposed_steps_also_divide_the_sample_times(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1.5, step: 1/699}
        parameters: {T: 1/69.9}
        blocks:
          ref: {type: source.step}
          z: {type: linear.zoh, sample_time: T}
          rec: {type: sink.recorder}
        connect:
          - ref.out -> z.in
          - z.out -> rec.y
        """)
    (p,) = problems(path)
    assert "which divides the horizon and every sample time" in p.message
    for step in proposals(p.message, "time.step"):
        assert (Fraction(3, 2) / step).denominator == 1           # the horizon
        assert (Fraction(10, 699) / step).denominator == 1        # T = 1/69.9 = 10/699
    h = Fraction(1, 699)
    for stop in proposals(p.message, "time.stop"):
        assert (stop / h).denominator == 1 and abs(stop - Fraction(3, 2)) < h


def test_exact_rational_horizon_compiles(tmp_path):
    # 105 frames at 69.9 frames/s in steps of a tenth of a frame: exactly 1050 steps
    assert compiled(chain(tmp_path, "105/69.9", "1/699")).n_steps == 1050


def test_yaml_float_noise_is_within_the_tolerance(tmp_path):
    assert 3 * 0.1 == 0.30000000000000004                     # what Python writes into YAML
    assert compiled(chain(tmp_path, 3 * 0.1, 0.1)).n_steps == 3


def test_float_expressions_on_the_grid_compile(tmp_path):
    assert compiled(chain(tmp_path, "2*pi", "pi/50")).n_steps == 100


def test_float_expressions_off_the_grid_propose_steps_that_fit(tmp_path):
    path = chain(tmp_path, "2*pi", 0.3)
    (p,) = problems(path)
    for step in proposals(p.message, "time.step"):
        n = 2 * math.pi / float(step)
        assert abs(n - round(n)) < 1e-9 and abs(float(step) - 0.3) < 0.3 / round(n)
        assert compiled(path, {"time.step": float(step)}).n_steps == round(n)


def test_zero_horizon_is_one_sample(tmp_path):
    # exo_fk evaluates kinematics at t = 0 only: stop = start is not "step > horizon"
    assert compiled(chain(tmp_path, 0, 1)).n_steps == 0


# ----------------------------------------------------------------------------- step counts
def test_a_tiny_step_is_one_short_error_with_the_count(tmp_path):
    (p,) = problems(chain(tmp_path, 5, "1e-300"))
    assert "gives 5e+300 steps" in p.message and "more than the 1e+12" in p.message
    assert len(str(p)) < 300, str(p)


def test_a_tiny_step_with_sample_times_is_still_one_short_error(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 1e-300}
        blocks:
          ref: {type: source.step}
          z: {type: linear.zoh, sample_time: 1/69.9}
          rec: {type: sink.recorder}
        connect:
          - ref.out -> z.in
          - z.out -> rec.y
        """)
    (p,) = problems(path)
    assert "gives 1e+300 steps" in p.message


def test_just_over_the_step_limit(tmp_path):
    (p,) = problems(chain(tmp_path, 10, "1e-12"))
    assert "gives 1e+13 steps" in p.message


def test_sample_time_messages_stay_short_with_huge_denominators(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1e-10, step: 1e-20}
        blocks:
          ref: {type: source.step}
          z: {type: linear.zoh, sample_time: 1/69.9}
          rec: {type: sink.recorder}
        connect:
          - ref.out -> z.in
          - z.out -> rec.y
        """)
    p = one(problems(path), "sample_time")
    assert len(p.message) < 300 and not re.search(r"\d{25}", p.message), p.message


def test_sample_time_wording_matches_the_horizon_wording(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 0.9, step: 0.03}
        blocks:
          ref: {type: source.step}
          z: {type: linear.zoh, sample_time: 0.1}
          rec: {type: sink.recorder}
        connect:
          - ref.out -> z.in
          - z.out -> rec.y
        """)
    (p,) = problems(path)
    assert p.message.startswith("sample_time 0.1 s is not an integer multiple of the step h = 0.03 s")
    assert "use time.step = 0.025, which divides every sample time and offset in the diagram and " \
           "the horizon" in p.message
    # and the proposal does divide both: 0.9 s = 36 steps of 0.025 s, the zoh every 4th step
    model = compiled(path, {"time.step": "0.025"})
    assert model.n_steps == 36 and model.graph.periods["z"] == (4, 0)


# ----------------------------------------------------------------------------- shipped diagrams
@pytest.mark.parametrize("path", shipped_diagrams())
def test_shipped_diagrams_fit_their_grid_and_warn_about_nothing(path, request):
    text = path.read_text()
    if "winter_" in text:
        request.getfixturevalue("winter_dir")  # skips without the gait data
    for fmu in re.findall(r"path:\s*(\S+\.fmu)", text):
        if not (path.parent / fmu).is_file():
            pytest.skip(f"{fmu} not built (make fmus)")
    model = compiled(path)
    d = model.diagram
    assert model.warnings == []
    assert Fraction(model.n_steps) * Fraction(d.time.step) == Fraction(d.time.stop) - Fraction(d.time.start)


# ----------------------------------------------------------------------------- warnings
def motor_pid_without_the_error_wire(folder):
    text = (DIAGRAMS / "motor_pid.yaml").read_text()
    assert "  - err.out -> pid.in\n" in text
    return write(folder, text.replace("  - err.out -> pid.in\n", ""), "motor_pid.yaml")


def test_controller_with_nothing_connected_warns(tmp_path):
    path = motor_pid_without_the_error_wire(tmp_path)
    model = compiled(path)
    assert [(w.where.block, w.where.line) for w in model.warnings] == [
        ("err", line_of(path, "  err:")), ("pid", line_of(path, "  pid:"))]
    pid = model.warnings[1]
    assert pid.message == "no input connected (in, reference, measurement all open) — it will see 0"
    assert str(pid) == (f"{path}:{line_of(path, '  pid:')}: block 'pid': no input connected "
                        f"(in, reference, measurement all open) — it will see 0")
    assert model.warnings[0].message == "output 'out' drives nothing — its result is unused"


def test_the_warned_about_run_is_what_the_warning_says(tmp_path):
    result = compiled(motor_pid_without_the_error_wire(tmp_path), {"time.stop": 0.05}).run(quiet=True)
    assert np.all(result["rec.angle"] == 0) and np.all(result["rec.voltage"] == 0)


def test_python_api_issues_simwire_warnings(tmp_path):
    path = motor_pid_without_the_error_wire(tmp_path)
    with pytest.warns(SimwireWarning) as caught:
        simwire.simulate(path, overrides={"time.stop": 0.001})
    texts = [str(w.message) for w in caught if issubclass(w.category, SimwireWarning)]
    assert any("block 'pid': no input connected" in t for t in texts), texts
    assert any("block 'err': output 'out' drives nothing" in t for t in texts), texts


def test_warn_false_issues_no_python_warning(tmp_path, recwarn):
    model = compile_model(load_diagram(motor_pid_without_the_error_wire(tmp_path)), warn=False)
    assert len(model.warnings) == 2
    assert not [w for w in recwarn if issubclass(w.category, SimwireWarning)]


@pytest.mark.parametrize("command", ["check", "run"])
def test_cli_prints_each_warning_once(tmp_path, command):
    path = motor_pid_without_the_error_wire(tmp_path)
    extra = ["-q", "-o", tmp_path / "out", "--set", "time.stop=0.001"] if command == "run" else []
    proc = simwire_cli(command, path, *extra)
    assert proc.returncode == 0, proc.stderr
    line = (f"simwire: warning: {path}:{line_of(path, '  pid:')}: block 'pid': no input connected "
            f"(in, reference, measurement all open) — it will see 0")
    assert proc.stderr.splitlines().count(line) == 1, proc.stderr
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("simwire: warning:")]
    assert len(warnings) == 2 and "SimwireWarning" not in proc.stderr, proc.stderr


def test_one_used_output_of_several_is_enough(tmp_path):
    # motor_pid uses motor.angle and motor.current, not speed and torque: nothing to say
    assert compiled(DIAGRAMS / "motor_pid.yaml").warnings == []


def test_block_with_no_output_used_names_them_all(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 0.1, step: 0.01}
        blocks:
          c: {type: source.constant, value: 1}
          m: {type: motor.dc}
          rec: {type: sink.recorder}
        connect:
          - c.out -> [m.voltage, rec.c]
        """)
    (w,) = compiled(path).warnings
    assert w.where.block == "m" and w.where.line == line_of(path, "  m:")
    assert w.message == ("no output connected (angle, speed, current, torque all drive nothing) — "
                         "its results are unused")


def test_one_connected_optional_input_is_enough_and_empty_recorders_warn(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 0.1, step: 0.01}
        blocks:
          c: {type: source.constant, value: 1}
          pid: {type: control.pid, kp: 2}
          rec: {type: sink.recorder}
          spare: {type: sink.recorder}
        connect:
          - c.out -> pid.measurement
          - pid.out -> rec.u
        """)
    (w,) = compiled(path).warnings
    assert w.where.block == "spare" and w.message == "no input connected — it records nothing"


def test_exposed_ports_count_as_connected(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 0.1, step: 0.01}
        blocks:
          pid: {type: control.pid, kp: 2}
        inputs:
          e: pid.in
        outputs:
          u: pid.out
        """)
    assert compiled(path).warnings == []


# ----------------------------------------------------------------------------- names
def test_unknown_diagram_name_suggests_shipped_ones():
    proc = simwire_cli("run", "motor_pd")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("simwire: error: motor_pd: diagram file not found")
    assert "did you mean motor_pid" in proc.stderr
    shipped = proc.stderr.split("(shipped: ", 1)[1].rstrip().rstrip(")").split(", ")
    assert shipped == sorted(str(p.relative_to(DIAGRAMS).with_suffix("")) for p in shipped_diagram_files())


def test_unknown_diagram_file_suggests_its_neighbours(tmp_path):
    chain(tmp_path, 1, 0.1).rename(tmp_path / "outer.yaml")
    with pytest.raises(DiagramError) as info:
        load_diagram(tmp_path / "outr.yaml")
    assert f"did you mean {tmp_path / 'outer.yaml'}?" in str(info.value)


def test_unknown_name_far_from_everything_gets_the_list_only():
    with pytest.raises(DiagramError) as info:
        load_diagram("xyzzy")
    assert "did you mean" not in str(info.value) and "(shipped: bldc_adaptive, " in str(info.value)


# ----------------------------------------------------------------------------- all at once
SUB = """\
parameters:
  k: 1
blocks:
  g:
    type: math.gain
    k: k
inputs:
  u: g.inn
  v: q.in
outputs:
  y: g.outt
connect: []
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
  rec:
    type: sink.recorder
connect:
  - c.out -> [sub.u, sub.v]
  - sub.y -> rec.y
"""


def test_every_bad_exposure_of_a_sub_diagram_is_reported(tmp_path):
    sub = write(tmp_path, SUB, "sub.yaml")
    found = problems(write(tmp_path, OUTER))
    assert sorted((p.where.file, p.where.line) for p in found) == [
        (str(sub), line_of(sub, "u: g.inn")), (str(sub), line_of(sub, "v: q.in")),
        (str(sub), line_of(sub, "y: g.outt"))], found
    one(found, "unknown input port 'inn'")
    one(found, "exposed input 'v' refers to unknown block 'q'")
    one(found, "unknown output port 'outt'")


def test_bad_parameter_and_bad_connection_are_reported_together(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.5}
        blocks:
          c: {type: source.constant, value: 2}
          g: {type: math.gain, kk: 3}
          h: {type: math.gain, k: 2}
          rec: {type: sink.recorder}
        connect:
          - c.out -> g.in
          - g.out -> rec.g
          - c.outt -> h.in
          - h.out -> rec.h
        """)
    found = problems(path)
    assert len(found) == 2, found
    assert one(found, "unknown parameter 'kk'").where.line == line_of(path, "kk: 3")
    assert one(found, "unknown output port 'outt'").where.line == line_of(path, "c.outt -> h.in")


def test_file_problems_come_with_block_connection_and_horizon_problems(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.3}
        colour: red
        blocks:
          c: {type: source.constant, value: 2}
          g: {type: math.gain, kk: 3}
          h: {type: math.gain, k: 2}
          s: {type: math.sum}
          rec: {type: sink.recorder}
        connect:
          - c.out -> [g.in, s.in1]
          - c.outt -> h.in
          - h.out -> rec.h
          - s.out -> rec.s
          - g.out => rec.g
        """)
    found = problems(path)
    expected = [("unknown top-level key 'colour'", "colour: red"),
                ("unknown parameter 'kk'", "kk: 3"),
                ("unknown output port 'outt'", "c.outt -> h.in"),
                ("input 'in2' is not connected", "  s:"),          # independent: reported
                ("a connection must look like", "g.out => rec.g"),
                ("is not an integer multiple of the step h = 0.3 s", "time:")]
    for words, marker in expected:
        assert one(found, words).where.line == line_of(path, marker)
    assert len(found) == len(expected), found   # and no "h.in is not connected"


def test_misspelt_input_port_does_not_also_report_the_input_open(tmp_path):
    path = write(tmp_path, CHAIN.replace("STOP", "1").replace("STEP", "0.5")
                 .replace("ref.out -> g.in", "ref.out -> g.inn"))
    (p,) = problems(path)
    assert "unknown input port 'inn'" in p.message and "did you mean in?" in p.message


def test_input_fed_by_a_missing_sub_diagram_output_is_not_also_open(tmp_path):
    write(tmp_path, SUB.replace("y: g.outt", "y: g.out").replace("  u: g.inn\n  v: q.in\n",
                                                                 "  u: g.in\n"), "sub.yaml")
    path = write(tmp_path, OUTER.replace("c.out -> [sub.u, sub.v]", "c.out -> sub.u")
                 .replace("sub.y -> rec.y", "sub.z -> g2.in\n  - g2.out -> rec.y")
                 .replace("  rec:\n", "  g2:\n    type: math.gain\n  rec:\n"))
    (p,) = problems(path)
    assert "sub-diagram 'sub' has no output 'z'" in p.message


def test_connection_to_a_block_that_failed_is_skipped_but_others_are_checked(tmp_path):
    path = write(tmp_path, """\
        time: {stop: 1, step: 0.5}
        blocks:
          c: {type: source.constant, value: 2}
          g: {type: math.gian}
          h: {type: math.gain}
          rec: {type: sink.recorder}
        connect:
          - c.out -> g.in
          - g.out -> h.in
          - c.out -> g.nothing
          - h.out -> rec.h
          - c.out -> rec.c
          - c.out -> rec.c
        """)
    found = problems(path)
    assert len(found) == 2, found
    one(found, "unknown block type 'math.gian'")
    assert one(found, "driven twice").where.line == line_of(path, "c.out -> rec.c", 2)


@pytest.mark.parametrize("bad, words", [("ref.out => g.in", "a connection must look like"),
                                        ("ref.out x -> g.in", "expected 'block.port'")])
def test_connection_that_does_not_parse_does_not_also_report_its_input_open(tmp_path, bad, words):
    path = write(tmp_path, CHAIN.replace("STOP", "1").replace("STEP", "0.5").replace("ref.out -> g.in", bad))
    (p,) = problems(path)
    assert words in p.message and p.where.line == line_of(path, bad)


def test_fmu_with_no_input_connected_keeps_its_start_values(tmp_path, fmus):  # noqa: F811
    path = write(tmp_path, f"""\
        time: {{stop: 0.1, step: 0.01}}
        blocks:
          lag: {{type: fmu, path: {fmus.lag(2)}, start: {{x0: 2, T: 0.5}}}}
          rec: {{type: sink.recorder}}
        connect:
          - lag.y -> rec.y
        """)
    model = compiled(path)
    (w,) = model.warnings
    assert w.where.block == "lag"
    assert w.message == "no input connected (u, hold all open) — its inputs keep their start values"
    # and so it does: u keeps its start 0, so the lag decays freely, x = x0 exp(-t/T)
    result = model.run(quiet=True)
    assert np.allclose(result["rec.y"].ravel(), 2.0 * np.exp(-result.time / 0.5))
