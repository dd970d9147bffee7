name: expr_pendulum
description: >
  Simulink-style expression blocks, no Python code: a damped pendulum written as a
  continuous.expr ODE, swung up from hanging nearly straight down to 60 degrees by a
  math.expr control law (Fcn block): gravity compensation plus a PD on the angle error
  limited smoothly to +-tau_max by tanh.
time: {stop: 4, step: 1e-3, solver: rk4}
parameters:
  m: 1.0        # kg
  l: 0.5        # m
  g: 9.81       # m/s^2
  b: 0.05       # N m s/rad, viscous friction at the pivot
blocks:
  law:  {type: math.expr, inputs: [theta, omega],
         params: {kp: 12.0, kd: 2.0, ref: deg(60), mgl: m*g*l, tau_max: 6.0},
         outputs: {torque: "mgl*sin(theta) + tau_max*tanh((kp*(ref - theta) - kd*omega)/tau_max)"}}
  pend: {type: continuous.expr, inputs: [torque],
         params: {J: m*l**2, mgl: m*g*l, b: b},
         states: {theta: 0.1, omega: 0.0},
         derivatives: {theta: omega, omega: "(torque - b*omega - mgl*sin(theta))/J"},
         outputs: {theta: theta, omega: omega}}
  rec:  {type: sink.recorder}
connect:
  - law.torque -> [pend.torque, rec.torque]
  - pend.theta -> [law.theta, rec.theta]
  - pend.omega -> [law.omega, rec.omega]
