name: bang_bang_oven
description: >
  An oven held at a setpoint by an on/off heater (discontinuity.relay, Simulink's Relay):
  every 36 s (sample_time 0.01 h) the relay looks at setpoint - T, switches the heater on
  once the oven is 0.5 degC or more too cold and off once it is 0.5 degC or more too warm,
  and otherwise keeps its last decision, so the temperature cycles about the setpoint.
  The setpoint steps from 20 to 60 degC at 0.2 h; a rate limiter
  (discontinuity.rate_limiter) turns the step into a ramp of at most 40 degC/h so the oven
  is asked for no faster warming than it can give.  The oven loses heat to the outside
  at the rate (T_outside - T) / tau.  Time in hours, temperatures in degC.
time: {stop: 2.0, step: 1e-3, solver: rk4}
parameters:
  tau: 0.5          # the oven's time constant, h
  power: 200.0      # warming rate of the heater alone, degC/h
  ramp: 40.0        # largest setpoint change, degC/h
blocks:
  target:   {type: source.step, time: 0.2, initial: 20.0, final: 60.0}
  setpoint: {type: discontinuity.rate_limiter, rising: ramp, falling: -ramp}
  err:      {type: math.sum, signs: "+-"}
  heater:   {type: discontinuity.relay, sample_time: 0.01, switch_on: 0.5, switch_off: -0.5,
             on_value: power, off_value: 0.0}
  outside:  {type: source.constant, value: 15.0}
  loss:     {type: math.sum, signs: "+-"}
  leak:     {type: math.gain, k: 1 / tau}
  rate:     {type: math.sum, signs: "++"}
  oven:     {type: linear.integrator, x0: 15.0}
  rec:      {type: sink.recorder}
connect:
  - target.out -> setpoint.in
  - setpoint.out -> [err.in1, rec.setpoint]
  - oven.out -> [err.in2, loss.in2, rec.T]
  - err.out -> heater.in
  - heater.out -> [rate.in2, rec.heater]
  - outside.out -> loss.in1
  - loss.out -> leak.in
  - leak.out -> rate.in1
  - rate.out -> oven.in
