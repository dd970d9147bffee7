# Tuning spec for diagrams/exo_cascade.yaml: the thesis's cascade PID (position,
# velocity and acceleration loops, 3 x Kp/Ki/Kd = 9 gains, Sec. 3.4.3.3) on the disturbed
# exoskeleton, tuned by the thesis's PSO (Table 3.5: 25 particles, 625 iterations,
# c1 = 1, c2 = 2, inertia 0.5 = the defaults) for the thesis fitness (eq. 3.88, appendix
# G): the sum over the three joints of the mean absolute position, velocity and
# acceleration tracking errors.
#
# The thesis does not give the search bounds.  These contain its Table 4.1 result
# (Kp 30.57 / 27.43 / 4.51, Ki 0.49 / 0.39 / 1.73, Kd 0.098 / 0 / 0) with room on
# either side; Kd2 = Kd3 = 0 there suggests a lower bound of 0, as here.
description: Cascade PID of the exoskeleton (exo_cascade), 9 gains, PSO on the thesis fitness
parameters:
  pos_pid.kp: [0, 50]      # Kp1
  pos_pid.ki: [0, 5]       # Ki1
  pos_pid.kd: [0, 1]       # Kd1
  vel_pid.kp: [0, 50]      # Kp2
  vel_pid.ki: [0, 5]       # Ki2
  vel_pid.kd: [0, 1]       # Kd2
  acc_pid.kp: [0, 50]      # Kp3
  acc_pid.ki: [0, 5]       # Ki3
  acc_pid.kd: [0, 1]       # Kd3
optimizer: pso
options: {seed: 1}
cost:
  type: thesis_fitness
  position: [rec.pos_error]
  velocity: [rec.vel_error]
  acceleration: [rec.acc_error]
