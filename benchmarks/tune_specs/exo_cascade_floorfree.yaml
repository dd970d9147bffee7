# Tuning spec for diagrams/exo_cascade.yaml: eq. (3.88) WITHOUT its gain-independent floor
# (issue 13, item 3; the study is benchmarks/exo_pso_study.py).
#
# Eq. (3.88) as the thesis tunes it (tune_specs/exo_cascade.yaml) is the mean over the
# 12,001 samples of |position| + |velocity| + |acceleration| tracking errors of the three
# joints.  Two acceleration samples hold ~99 % of it with the Table 4.1 gains: at t = 0
# (gravity acts before any current flows: the error is T_d/Jm, 10.7 rad/s^2 on joint 2,
# the same for every gain, since the acceleration is a function of the motor states alone)
# and at t_dist = 300 s (the 2 N m / 1 N m steps change the acceleration by T/Jm = 20 and
# 10 rad/s^2 in the very sample they act; the loop can only answer in the next one).
# This spec is eq. (3.88) with exactly those two acceleration samples left out
# (`exclude`: the first sample at or after each time); the position and velocity terms,
# which do not jump, keep every sample.  The acceleration term is then the mean over the
# other 11,999 samples; what is left is the loop's recovery from the two jumps and its
# tracking between them, which the gains do change.
#
# Bounds, optimizer and seed as tune_specs/exo_cascade.yaml (Table 3.5's PSO), so the
# two runs differ in the fitness alone.
description: Cascade PID of the exoskeleton (exo_cascade), 9 gains, PSO on eq. (3.88) without the two jump samples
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
  - {type: mean_abs, label: position, signals: [rec.pos_error]}
  - {type: mean_abs, label: velocity, signals: [rec.vel_error]}
  # t = 0 and t_dist = 300 s of diagrams/exo_cascade.yaml
  - {type: mean_abs, label: acceleration, signals: [rec.acc_error], exclude: [0, 300]}
