"""The block contract's cases of simwire.blocks.signals (collected by test_native_contract).

Switching instants lie between grid points (``h = 1e-3``: 0.0205, 0.1005, ...), where
only the stage at ``t + h/2`` sees them, and on grid points (0.02, 0.05), where the
tolerance of ``reached`` decides.
"""

from __future__ import annotations

from contract_cases import case, header, source_case

# the clock has no parameters: the sweep moves a sine added to it
CLOCK = header("clock") + """\
  b:   {type: source.clock}
  s:   {type: source.sine, amplitude: 1.0, frequency: 6.0}
  sum: {type: math.sum, signs: "+-"}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - b.out -> [sum.in1, rec.t]
  - s.out -> sum.in2
  - sum.out -> [i.in, rec.sum]
  - i.out -> rec.i
"""

# a sink has no output: the sweep moves the sine it ends (and an integrator reads)
TERMINATOR = header("terminator") + """\
  s:   {type: source.sine, amplitude: [1.0, 0.5], frequency: 6.0}
  b:   {type: sink.terminator}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> [b.in, i.in, rec.s]
  - i.out -> rec.i
"""

FAMILY = {"signal sources and sinks": {
    "source.clock": case(CLOCK, "rec.sum", s__amplitude=[1.0, 0.0, -2.0]),
    "source.chirp": source_case("{type: source.chirp, amplitude: [1.0, 0.5], f0: [1.0, 2.0], f1: 20.0, "
                                "target_time: 0.3, phase: 0.1, bias: 0.2}",
                                b__amplitude=[1.0, 0.7, 1.3], b__f0=[[1.0, 2.0], [0.0, 5.0], [3.0, 0.5]],
                                b__f1=[20.0, 8.0, 35.0], b__target_time=[0.3, 0.1, 1.0],
                                b__phase=[0.1, -0.4, 1.0], b__bias=[0.2, 0.0, -0.3]),
    "source.repeating_sequence": source_case(
        "{type: source.repeating_sequence, times: [0.0, 0.02, 0.02, 0.0705], values: [0.0, 1.0, -0.5, 0.3]}",
        b__times=[[0.0, 0.02, 0.02, 0.0705], [0.0, 0.01, 0.03, 0.05], [0.0, 0.0405, 0.0405, 0.1]],
        b__values=[[0.0, 1.0, -0.5, 0.3], [1.0, 2.0, 0.0, 1.0], [-1.0, 0.5, 0.5, 2.0]]),
    # two signals over one time base (values as rows); the repeating sequence keeps one
    "source.piecewise_linear": source_case(
        "{type: source.piecewise_linear, times: [0.01, 0.05, 0.1005, 0.1005, 0.2], "
        "values: [[0.5, 1.0, -0.5, 2.0, 0.0], [0.0, -1.0, 1.0, 1.0, 0.5]]}",
        b__times=[[0.01, 0.05, 0.1005, 0.1005, 0.2], [0.0, 0.02, 0.02, 0.15, 0.25], [0.03, 0.0305, 0.1, 0.2, 0.2]],
        b__values=[[[0.5, 1.0, -0.5, 2.0, 0.0], [0.0, -1.0, 1.0, 1.0, 0.5]],
                   [[0.0, 1.0, 3.0, -1.0, 1.0], [1.0, 1.0, -2.0, 0.0, 0.0]],
                   [[2.0, 1.0, 0.0, 1.0, -2.0], [0.0, 0.5, 0.5, 3.0, 1.0]]]),
    "source.random": source_case("{type: source.random, sample_time: 5e-3, offset: 2e-3, distribution: uniform, "
                                 "minimum: [-1.0, 0.0], maximum: [1.0, 2.0], seed: 3}",
                                 b__minimum=[[-1.0, 0.0], [0.0, 0.5], [-3.0, -1.0]], b__maximum=[1.0, 2.5, 0.0],
                                 b__seed=[3, 4, 11]),
    "sink.terminator": case(TERMINATOR, "rec.s", s__amplitude=[[1.0, 0.5], [0.2, 2.0], [-1.0, 0.0]]),
}}
