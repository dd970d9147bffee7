name: tank_outlet
description: >
  A tank filled at a stepped rate drains through an outlet whose flow is a nonlinear
  function of the level, measured at a few levels and interpolated by a 1-D lookup table
  (math.lookup1d, linear): level' = (inflow - outflow(level)) / area.  The level settles
  where the outflow equals the inflow (0.875 m for 0.6 m^3/s).
time: {stop: 6.0, step: 1e-3, solver: rk4}
parameters:
  area: 0.5         # tank cross-section, m^2
blocks:
  inflow: {type: source.step, time: 0.5, initial: 0.2, final: 0.6}
  outlet: {type: math.lookup1d, breakpoints: [0.0, 0.25, 0.5, 1.0, 2.0],
           table: [0.0, 0.3, 0.45, 0.65, 0.9], interpolation: linear, extrapolation: linear}
  net:    {type: math.sum, signs: "+-"}
  fill:   {type: math.gain, k: 1 / area}
  tank:   {type: linear.integrator, x0: 0.1}
  rec:    {type: sink.recorder}
connect:
  - inflow.out -> [net.in1, rec.inflow]
  - tank.out -> [outlet.in, rec.level]
  - outlet.out -> [net.in2, rec.outflow]
  - net.out -> fill.in
  - fill.out -> tank.in
