name: thermostat
description: >
  A room warmed by an on/off heater (logic.switch): every 3 minutes (a zero-order hold)
  the thermostat compares the room with the setpoint, and until the next look the heater
  gives its full power if the room was colder (setpoint - T > 0) and nothing otherwise, so
  the temperature cycles about the setpoint.  The room loses heat to the outside at the rate
  (T_outside - T) / tau; a relational block flags when the room is below a comfort limit.
  Time in hours, temperatures in degC.
time: {stop: 3.0, step: 1e-3, solver: rk4}
parameters:
  tau: 0.5          # the room's time constant, h
  power: 40.0       # warming rate of the heater alone, degC/h
blocks:
  setpoint: {type: source.step, time: 1.0, initial: 20.0, final: 22.0}
  outside:  {type: source.constant, value: 5.0}
  full:     {type: source.constant, value: power}
  idle:     {type: source.constant, value: 0.0}
  err:      {type: math.sum, signs: "+-"}
  look:     {type: linear.zoh, sample_time: 0.05}
  heater:   {type: logic.switch, criterion: "u2 > threshold", threshold: 0.0}
  loss:     {type: math.sum, signs: "+-"}
  leak:     {type: math.gain, k: 1 / tau}
  rate:     {type: math.sum, signs: "++"}
  room:     {type: linear.integrator, x0: 15.0}
  comfort:  {type: source.constant, value: 18.0}
  cold:     {type: logic.relational, operator: "<"}
  rec:      {type: sink.recorder}
connect:
  - setpoint.out -> [err.in1, rec.setpoint]
  - room.out -> [err.in2, loss.in2, cold.in1, rec.T]
  - full.out -> heater.in1
  - err.out -> look.in
  - look.out -> heater.in2
  - idle.out -> heater.in3
  - heater.out -> [rate.in2, rec.heater]
  - outside.out -> loss.in1
  - loss.out -> leak.in
  - leak.out -> rate.in1
  - rate.out -> room.in
  - comfort.out -> cold.in2
  - cold.out -> rec.cold
