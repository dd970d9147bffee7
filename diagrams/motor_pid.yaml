name: motor_pid
description: >
  Position control of the exoskeleton thesis's DC motor (Table 3.4) in unity feedback
  with its trial-and-error PID (Kp = 9.5059, Ki = 55.3120, Kd = 0.4084, eqs. 3.85-3.87),
  following a unit step.  The derivative term is filtered, kd*s/(1 + s/N) with N = 1000
  rad/s, so that the loop is realizable; the thesis's ideal PID overshoots 53.2 %, this
  one 53.7 %.
time: {stop: 5, step: 1e-4, solver: rk4}
parameters:
  Kp: 9.5059
  Ki: 55.3120
  Kd: 0.4084
blocks:
  ref:   {type: source.step, time: 0, initial: 0, final: 1}
  err:   {type: math.sum, signs: "+-"}
  pid:   {type: control.pid, kp: Kp, ki: Ki, kd: Kd, N: 1000}
  motor: {type: motor.dc, Jm: 0.1, Bm: 1e-4, Km: 0.633, Kb: 0.633, Ra: 0.3, La: 12e-3}
  rec:   {type: sink.recorder}
connect:
  - ref.out -> [err.in1, rec.reference]
  - err.out -> pid.in
  - pid.out -> [motor.voltage, rec.voltage]
  - motor.angle -> [err.in2, rec.angle]
  - motor.current -> rec.current
