name: knee_pd_step
description: >
  The linearized PD knee of the knee-prosthesis paper (seed 002, Sec. 4.1-4.2, Fig. 5,
  eq. 23) and its unit step response (Fig. 6): the discrete PD of eq. (28) (Ko = 314,
  Kt = 8, T = 1/69.9 s, backward difference) drives H(s) = 3.492/s^2 = 1/(I2 + m2 a2^2),
  the knee row with every nonlinear term moved into the disturbance d of eq. (22),
  here zero.  The torque reaches the plant as in knee_pd.yaml: F = 1 runs it linearly
  from u[k-1] to u[k] over [t_k, t_k+1] (the paper's linear interpolation, one frame
  late); --set F=0 holds u[k] (zero-order hold).  The paper's design model, the
  first-order-hold H(z) of eq. (27), needs u[k+1] over that interval and cannot be
  simulated causally.
time: {stop: 40/69.9, step: 1/699}
parameters:
  T: 1/69.9
  F: 1            # 1: delayed linear interpolation of the torque (paper); 0: zero-order hold
blocks:
  step: {type: source.step, time: 0, final: 1}
  pd: {type: control.pd_discrete, kp: 314, kd: 8, sample_time: T}
  # torque(t) = u[k-1] + s (u[k] - u[k-1]),  s = 1 - F + F (t - t_k)/T
  clock: {type: source.ramp, slope: 1}
  t_k: {type: linear.zoh, sample_time: T}
  since: {type: math.sum, signs: "+-"}
  slope: {type: math.gain, k: F/T}
  base: {type: source.constant, value: 1 - F}
  s: {type: math.sum, signs: "++"}
  previous: {type: linear.unit_delay, sample_time: T}
  jump: {type: math.sum, signs: "+-"}
  ramp: {type: math.product, ops: "**"}
  torque: {type: math.sum, signs: "++"}
  d: {type: source.constant, value: 0}         # eq. (22): the nonlinear terms, zero here
  net: {type: math.sum, signs: "+-"}           # u_d - d, eq. (23)
  knee: {type: linear.tf, num: [3.492], den: [1, 0, 0]}
  rec: {type: sink.recorder}
connect:
  - step.out -> [pd.reference, rec.reference]
  - knee.out -> [pd.measurement, rec.angle]
  - clock.out -> [t_k.in, since.in1]
  - t_k.out -> since.in2
  - since.out -> slope.in
  - slope.out -> s.in1
  - base.out -> s.in2
  - pd.out -> [previous.in, jump.in1, rec.pd]
  - previous.out -> [jump.in2, torque.in1]
  - s.out -> ramp.in1
  - jump.out -> ramp.in2
  - ramp.out -> torque.in2
  - torque.out -> [net.in1, rec.torque]
  - d.out -> net.in2
  - net.out -> knee.in
