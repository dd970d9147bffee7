name: dead_time_loop
description: >
  The classic dead-time loop: a first-order plant G(s) = K/(T s + 1) whose input arrives
  L seconds late (an actuator or transport dead time, linear.transport_delay sampled
  every master step) under PI control tuned by the SIMC rules for tau_c = L
  (kp = T/(K (tau_c + L)) = 0.5, ki = kp/T = 0.5 1/s).  The reference steps from 0 to 1
  at t = 1 s; nothing reaches the plant before t = 1 + L, the output then rises to the
  set point with a small overshoot (integral action: no steady-state error).  A
  filtered derivative (linear.derivative) records the rate of the output, and a
  discrete-time integrator (trapezoidal, sampled every 0.05 s) the integral of the
  error (the IAE of a loop that does not overshoot much).
time: {stop: 20, step: 1e-2, solver: rk4}
parameters:
  K: 2.0        # plant gain
  T: 1.0        # plant time constant, s
  L: 0.5        # dead time, s (50 steps)
blocks:
  ref:   {type: source.step, time: 1.0, initial: 0.0, final: 1.0}
  pi:    {type: control.pid, kp: 0.5, ki: 0.5}
  dead:  {type: linear.transport_delay, delay: L, sample_time: 1e-2}
  plant: {type: linear.tf, num: [K], den: [T, 1.0]}
  rate:  {type: linear.derivative, tau: 0.05}
  err:   {type: math.sum, signs: "+-"}
  iae:   {type: linear.discrete_integrator, sample_time: 0.05, method: trapezoidal}
  rec:   {type: sink.recorder}
connect:
  - ref.out -> [pi.reference, err.in1, rec.r]
  - pi.out -> [dead.in, rec.u]
  - dead.out -> [plant.in, rec.u_delayed]
  - plant.out -> [pi.measurement, err.in2, rate.in, rec.y]
  - rate.out -> rec.y_rate
  - err.out -> iae.in
  - iae.out -> rec.error_integral
