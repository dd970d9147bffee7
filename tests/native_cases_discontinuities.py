"""The block contract's cases of the Discontinuities library (blocks/discontinuities.py),
collected by tests/test_native_contract.py.

The static maps read the contract's sine (math_case); the discrete ones too, where an
integrator downstream reads their held output at every solver stage, and the relay sits
in a bang-bang loop around a lag, whose stages read the held decision.  The rate limiter
and the hit-crossing detector run on a sample time of their own with an offset (held
between hits), the relay and the backlash at every master step.  The relay's and the
hit-crossing detector's ``time`` outputs (the switching instants located between hits)
are recorded, so the 1e-12 comparison covers them, and their sweeps move them.
"""

from __future__ import annotations

from contract_cases import case, header, math_case

RELAY_LOOP = header("relay_loop") + """\
  ref: {type: source.sine, amplitude: 1.0, frequency: 9.0, phase: 0.2, bias: 0.3}
  err: {type: math.sum, signs: "+-"}
  b:   {type: discontinuity.relay, switch_on: 0.1, switch_off: -0.1, on_value: 2.0, off_value: -1.0}
  p:   {type: linear.tf, num: [5.0], den: [1.0, 5.0]}
  rec: {type: sink.recorder}
connect:
  - ref.out -> err.in1
  - err.out -> [b.in, rec.err]
  - b.out -> [p.in, rec.u]
  - b.time -> rec.ts
  - p.out -> [err.in2, rec.y]
"""

DISCONTINUITIES = {
    # the interval of each element and member (halves of u/q are rounded away from zero)
    "math.quantizer": math_case("{type: math.quantizer, interval: [0.3, 0.2, 0.5]}",
                                b__interval=[[0.3, 0.2, 0.5], [0.1, 0.1, 0.1], [0.7, 0.05, 0.25]]),
    "math.coulomb_friction": math_case("{type: math.coulomb_friction, offset: [0.5, 0.2, 1.0], gain: 2.0}",
                                       b__offset=[[0.5, 0.2, 1.0], [0.0, 0.0, 0.0], [1.5, 0.3, 0.1]],
                                       b__gain=[2.0, 0.5, -1.0]),
    # the sweep moves the switch times (rec.ts, the relay's time output)
    "discontinuity.relay": case(RELAY_LOOP, "rec.ts", b__switch_on=[0.1, 0.3, 0.0], b__switch_off=[-0.1, -0.4, 0.0],
                                b__on_value=[2.0, 3.0, 1.5], b__off_value=[-1.0, 0.0, -2.0]),
    "discontinuity.rate_limiter": math_case("{type: discontinuity.rate_limiter, sample_time: 2e-3, offset: 1e-3, "
                                            "rising: [2.0, 3.0, 1.0], falling: -2.0, initial: [0.0, 0.1, 0.2]}",
                                            b__rising=[[2.0, 3.0, 1.0], [5.0, 1.0, 0.5], [10.0, 20.0, 4.0]],
                                            b__falling=[-2.0, -0.5, -6.0],
                                            b__initial=[[0.0, 0.1, 0.2], [0.5, -0.5, 1.0], [0.0, 0.0, 0.0]]),
    "discontinuity.backlash": math_case("{type: discontinuity.backlash, width: [0.4, 0.2, 0.6], "
                                        "initial: [0.0, 0.1, -0.2]}",
                                        b__width=[[0.4, 0.2, 0.6], [0.0, 0.5, 0.1], [1.0, 0.05, 0.3]],
                                        b__initial=[[0.0, 0.1, -0.2], [0.3, 0.0, 0.0], [-0.5, -0.2, 1.0]]),
    # all three outputs recorded; the sweep moves the located crossing times (rec.time)
    "discontinuity.hit_crossing": math_case("{type: discontinuity.hit_crossing, sample_time: 3e-3, offset: 2e-3, "
                                            "level: [0.5, 0.0, 1.0]}", outputs=("out", "count", "time"),
                                            b__level=[[0.5, 0.0, 1.0], [0.8, 0.2, 1.2], [0.3, -0.2, 0.9]],
                                            b__no_crossing=[-1.0, -2.0, 0.5]),
}

FAMILY = {"discontinuities": DISCONTINUITIES}
