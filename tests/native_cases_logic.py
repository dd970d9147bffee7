"""The block contract's cases of the logic, routing and lookup-table blocks
(blocks/logic.py, blocks/lookup.py), collected by tests/test_native_contract.py.

Where a switch decides, its control is a ramp or a pulse (the same arithmetic in both
engines, so no ulp of a libm function can put the engines on different branches).
Operator names and input counts are no numbers: those sweeps move the sources.
"""

from __future__ import annotations

from contract_cases import NEIGHBOURS, case, header, math_case

RAMP = "{type: source.ramp, slope: [2.0, -1.0, 0.5], start: 0.05, initial: [0.8, 1.5, -1.2]}"
SINE = "{type: source.sine, amplitude: [1.0, 0.6, 0.8], frequency: [6.0, 11.0, 4.0], phase: [0.1, 0.2, 0.3], bias: [0.1, -0.3, 0.5]}"


def _record(blocks: str, connect: str, name: str = "logic") -> str:
    """A diagram of ``blocks`` whose block ``b`` drives an integrator and the recorder."""
    return (header(name) + blocks + "  i:   {type: linear.integrator}\n  rec: {type: sink.recorder}\n"
            + "connect:\n" + connect + "  - b.out -> [i.in, rec.out]\n  - i.out -> rec.i\n")


SWITCH = _record(f"""\
  s:   {SINE}
  r:   {RAMP}
  c:   {{type: source.ramp, slope: [3.0, -2.0, 1.0], initial: [-0.4, 0.3, 0.0]}}
  b:   {{type: logic.switch, criterion: "u2 >= threshold", threshold: [0.0, 0.2, -0.1]}}
""", "  - s.out -> b.in1\n  - c.out -> b.in2\n  - r.out -> b.in3\n")

MULTIPORT = _record(f"""\
  c:   {{type: source.ramp, slope: 12.0, initial: 0.5}}
  s:   {SINE}
  r:   {RAMP}
  k:   {{type: source.constant, value: [-1.0, 2.0, 0.25]}}
  b:   {{type: logic.multiport_switch, n: 3}}
""", "  - c.out -> b.control\n  - s.out -> b.in1\n  - r.out -> b.in2\n  - k.out -> b.in3\n")

LOGICAL = _record("""\
  p1:  {type: source.pulse, amplitude: [1.0, 2.0], period: 0.07, duty: 0.3, delay: 0.01}
  p2:  {type: source.pulse, amplitude: -1.0, period: 0.11, duty: 0.5}
  st:  {type: source.step, time: 0.1505, initial: [0.0, 1.0], final: [1.0, 0.0]}
  b:   {type: logic.logical, operator: XOR, n: 3}
""", "  - p1.out -> b.in1\n  - p2.out -> b.in2\n  - st.out -> b.in3\n")

SQRT = _record("""\
  s:   {type: source.sine, amplitude: [1.0, 0.6, 0.8], frequency: [6.0, 11.0, 4.0], bias: [2.0, 3.0, 1.5]}
  b:   {type: math.sqrt}
""", "  - s.out -> b.in\n")

LOGIC = {
    "logic.switch": case(SWITCH, "rec.out", b__threshold=[[0.0, 0.2, -0.1], [0.5, 0.5, 0.5], [-0.3, 0.1, 0.4]]),
    "logic.multiport_switch": case(MULTIPORT, "rec.out", c__slope=[12.0, 8.0, -5.0]),
    "logic.relational": math_case('{type: logic.relational, operator: "<="}', inputs=("in1", "in2"), **NEIGHBOURS),
    "logic.logical": case(LOGICAL, "rec.out", p1__duty=[0.3, 0.5, 0.8]),
    "math.minmax": math_case("{type: math.minmax, function: max, n: 2}", inputs=("in1", "in2"), **NEIGHBOURS),
    "math.abs": math_case("{type: math.abs}", **NEIGHBOURS),
    "math.sign": math_case("{type: math.sign}", **NEIGHBOURS),
    "math.sqrt": case(SQRT, "rec.out", s__amplitude=[1.0, 0.3, 1.2]),
    "math.function": math_case("{type: math.function, function: sin}", **NEIGHBOURS),
    "math.rounding": math_case("{type: math.rounding, function: round}", **NEIGHBOURS),
    # uint8 saturates the sine's negative half at 0
    "math.saturate_int": math_case("{type: math.saturate_int, dtype: uint8, rounding: nearest}", **NEIGHBOURS),
}

BP = [-1.0, -0.2, 0.5, 1.5]
# a 2 x 3 x 2 grid read by a sine, a ramp and a second ramp that all leave it
T3 = [[[0.0, 1.0], [2.0, -1.0], [0.5, 3.0]], [[1.0, 1.0], [0.0, -2.0], [4.0, 2.0]]]
LOOKUPND = _record(f"""\
  s:   {SINE}
  r:   {RAMP}
  c:   {{type: source.ramp, slope: [3.0, -2.0, 1.0], initial: [-0.4, 0.3, 0.0]}}
  b:   {{type: math.lookupnd, breakpoints: [[-0.5, 1.0], [-1.0, 0.0, 1.5], [-0.2, 0.4]], table: {T3},
        extrapolation: linear}}
""", "  - s.out -> b.in1\n  - r.out -> b.in2\n  - c.out -> b.in3\n", name="lookup")
LOOKUP = {
    # cubic with tangents beyond the ends (the sine leaves the breakpoints on both sides)
    "math.lookup1d": math_case("{type: math.lookup1d, breakpoints: [-1.0, -0.2, 0.5, 1.5], table: [0.5, -1.0, 2.0, 1.0], "
                               "interpolation: cubic, extrapolation: linear}",
                               b__breakpoints=[BP, [-2.0, 0.0, 0.1, 1.0], [-0.5, 0.0, 0.5, 3.0]],
                               b__table=[[0.5, -1.0, 2.0, 1.0], [0.0, 1.0, -1.0, 3.0], [2.0, 2.0, 0.0, -1.0]]),
    # bilinear, continued beyond the grid (the ramp leaves it)
    "math.lookup2d": math_case("{type: math.lookup2d, row_breakpoints: [-1.0, 0.0, 1.5], col_breakpoints: [-1.0, 0.5, 1.0, 2.0], "
                               "table: [[0, 1, 2, 1], [1, -1, 0, 3], [2, 0.5, 1, -2]], extrapolation: linear}",
                               inputs=("in1", "in2"),
                               b__table=[[[0, 1, 2, 1], [1, -1, 0, 3], [2, 0.5, 1, -2]],
                                         [[1, 1, 1, 1], [0, 0, 0, 0], [-1, 2, -3, 4]],
                                         [[0, 0, 2, 2], [3, -1, 0, 1], [2, 5, 1, 0]]],
                               b__row_breakpoints=[[-1.0, 0.0, 1.5], [-2.0, 0.5, 1.0], [-0.5, 0.0, 0.5]]),
    # trilinear, continued beyond the grid in every dimension
    "math.lookupnd": case(LOOKUPND, "rec.out",
                          b__table=[T3, [[[1, 0], [0, 1], [1, 0]], [[0, 1], [1, 0], [2, 2]]],
                                    [[[-1, 2], [3, 0], [1, 1]], [[2, -3], [0, 0], [5, 1]]]]),
}

FAMILY = {"logic and routing": LOGIC, "lookup tables": LOOKUP}
