"""The block contract's cases of simwire.blocks.delays (collected by test_native_contract).

The discrete integrator runs trapezoidal with limits and a pulse on its reset input (the
pulse's edges lie between grid points); the transport delay's delays are no multiples
of its sample time (20.5, 10 and 35.3 samples), so the interpolation runs, and its
buffer (36 samples of a 3-wide signal) is recorded as a discrete state.
"""

from __future__ import annotations

from contract_cases import case, header, math_case

INTEGRATOR = header("discrete_integrator") + """\
  s:   {type: source.sine, amplitude: [1.0, 0.6, 0.8], frequency: [6.0, 11.0, 4.0], phase: [0.1, 0.2, 0.3], bias: [0.1, -0.3, 0.5]}
  r:   {type: source.pulse, amplitude: 1.0, period: 0.07, duty: 0.3, delay: 0.0105}
  b:   {type: linear.discrete_integrator, sample_time: 2e-3, method: trapezoidal, gain: [1.0, 2.0, -0.5],
        x0: 0.02, lower: -0.05, upper: 0.03}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> b.in
  - r.out -> [b.reset, rec.reset]
  - b.out -> [i.in, rec.out]
  - i.out -> rec.i
"""

# the delay input sweeps 0.5 to 30.5 samples and is clipped to max_delay (0 to 25 samples)
VARIABLE = header("variable_transport_delay") + """\
  s:   {type: source.sine, amplitude: [1.0, 0.6, 0.8], frequency: [6.0, 11.0, 4.0], phase: [0.1, 0.2, 0.3], bias: [0.1, -0.3, 0.5]}
  d:   {type: source.sine, amplitude: 0.015, frequency: 9.0, bias: 0.0155}
  b:   {type: linear.variable_transport_delay, max_delay: 0.025, sample_time: 1e-3, initial: [0.2, -0.1, 0.3]}
  i:   {type: linear.integrator}
  rec: {type: sink.recorder}
connect:
  - s.out -> b.in
  - d.out -> [b.delay, rec.delay]
  - b.out -> [i.in, rec.out]
  - i.out -> rec.i
"""

FAMILY = {"delays and calculus": {
    "linear.discrete_integrator": case(INTEGRATOR, "rec.out", b__gain=[[1.0, 2.0, -0.5], [0.5, 0.5, 0.5], [3.0, -1.0, 1.0]],
                                       b__x0=[0.02, 0.0, -0.01], b__lower=[-0.05, -0.01, -1.0],
                                       b__upper=[[0.03, 0.01, 0.02], [0.05, 0.05, 0.05], [1.0, 0.02, 0.0]]),
    "linear.derivative": math_case("{type: linear.derivative, tau: [0.01, 0.02, 0.005], x0: 0.1}",
                                   b__tau=[[0.01, 0.02, 0.005], [0.004, 0.004, 0.004], [0.05, 0.01, 0.002]],
                                   b__x0=[[0.1, 0.1, 0.1], [0.0, 0.0, 0.0], [0.2, -0.3, 0.5]]),
    "linear.transport_delay": math_case("{type: linear.transport_delay, delay: 0.0205, sample_time: 1e-3, "
                                        "initial: [0.2, -0.1, 0.3]}",
                                        b__delay=[0.0205, 0.01, 0.0353],
                                        b__initial=[[0.2, -0.1, 0.3], [0.0, 0.0, 0.0], [1.0, 2.0, -1.0]]),
    "linear.variable_transport_delay": case(VARIABLE, "rec.out", b__max_delay=[0.025, 0.0125, 0.0305],
                                            b__initial=[[0.2, -0.1, 0.3], [0.0, 0.0, 0.0], [1.0, 2.0, -1.0]]),
}}
