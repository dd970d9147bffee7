# Tuning spec for diagrams/motor_pid.yaml: the thesis's DC motor (Table 3.4) under a
# filtered PID, tuned by the thesis's PSO (Table 3.5 defaults: 25 particles, 625
# iterations, c1 = 1, c2 = 2, inertia 0.5) for the mean absolute error of the unit-step
# response over the whole 5 s run (the thesis's per-signal fitness term, eq. 3.88).
# Used by benchmarks/tune.py until diagrams/exo_cascade.yaml exists.
description: DC-motor PID (motor_pid) tuned by PSO for the mean absolute step-tracking error
parameters:
  pid.kp: [0, 50]
  pid.ki: [0, 100]
  pid.kd: [0, 2]
optimizer: pso
options: {seed: 1}
cost:
  type: mean_abs
  signals: [rec.reference - rec.angle]
