name: exo_pid
description: >
  The exoskeleton thesis's trial-and-error PID position control (Sec. 3.4.3.2, Figs.
  3.31-3.32, results Figs. 4.10-4.12): one Table 3.4 DC motor per joint (eq. 3.85),
  each under the same PID (Kp = 9.5059, Ki = 55.3120, Kd = 0.4084), following the
  appendix D cubic trajectory to the target theta = (30, 0, 60) deg in tf = 600 s.  As in
  the thesis the arm enters as the load torque T_d of eq. (3.82): its inverse dynamics
  (appendix E's dynNS, here derived from exo_arm.yaml) along the reference trajectory,
  fed to each motor's load input.  Appendix D works in the DH joint variables:
  q1 = 90 deg - theta1, q2 = -90 deg + theta2, q3 = -theta3, so the joints move from
  (90, -90, 0) to (60, -90, -60) deg; every signal here is in those variables (rad).
  Recorders: reference/actual position, velocity and acceleration per joint and the
  tracking errors e = reference - actual (pos_error, vel_error, acc_error), whose mean
  absolute values summed over the joints are the fitness of eq. (3.88).
time: {stop: tf, step: h, solver: expm}
parameters:
  tf: 600                        # appendix D: tf = 600 s
  # the loop is linear with time-only inputs: solver expm steps it exactly at any h (RK4
  # would need h < 0.027 s for the derivative filter's pole at -N); h only sets the
  # samples (and the zoh below), so change it with --set h=...
  h: 0.05
  Kp: 9.5059
  Ki: 55.3120
  Kd: 0.4084
  N: 100                         # derivative filter kd*s/(1 + s/N): Simulink's PID default
  Jm: 0.1                        # Table 3.4 motor (every joint); gear ratio 1 (none given)
  Bm: 1e-4
  Km: 0.633
  Kb: 0.633
  Ra: 0.3
  La: 12e-3
  T_upper: 0                     # disturbance torques (exo_pid_disturbed.yaml: 2 and 1 N m)
  T_fore: 0
  t_dist: 300
blocks:
  traj:   {type: source.cubic, q0: [pi/2, -pi/2, 0], qf: [pi/2 - deg(30), -pi/2 + deg(0), -deg(60)], tf: tf}
  arm:    {type: dynamics.serial_inverse, model: models/exo_arm.yaml}
  # external torques on the upper arm (joint 2) and forearm (joint 3), steps at t_dist,
  # added to the arm's load torque T_d of each motor
  dist:   {type: source.step, time: t_dist, initial: [0, 0, 0], final: [0, T_upper, T_fore]}
  # held over each step: the disturbance then switches exactly at t_dist (the solver
  # would otherwise see its new value at the end of the step before and smear it)
  dist_hold: {type: linear.zoh, sample_time: h}
  load:   {type: math.sum, signs: "++"}
  pos_err: {type: math.sum, signs: "+-"}
  vel_err: {type: math.sum, signs: "+-"}
  acc_err: {type: math.sum, signs: "+-"}
  pid:    {type: control.pid, kp: Kp, ki: Ki, kd: Kd, N: N}
  volts:  {type: math.demux, n: 3}
  loads:  {type: math.demux, n: 3}
  m1:     {type: motor.dc, Jm: Jm, Bm: Bm, Km: Km, Kb: Kb, Ra: Ra, La: La, theta0: pi/2}
  m2:     {type: motor.dc, Jm: Jm, Bm: Bm, Km: Km, Kb: Kb, Ra: Ra, La: La, theta0: -pi/2}
  m3:     {type: motor.dc, Jm: Jm, Bm: Bm, Km: Km, Kb: Kb, Ra: Ra, La: La, theta0: 0}
  angle:  {type: math.mux, n: 3}
  speed:  {type: math.mux, n: 3}
  current: {type: math.mux, n: 3}
  # joint acceleration from eq. (3.82) with n = 1: (Km i - Bm w - T_d) / Jm, an ideal
  # acceleration sensor (the motor's own equation on [current, speed, load])
  acc_in: {type: math.mux, n: 3}
  accel:  {type: math.gain, k: "[[Km/Jm, 0, 0, -Bm/Jm, 0, 0, -1/Jm, 0, 0],
                                 [0, Km/Jm, 0, 0, -Bm/Jm, 0, 0, -1/Jm, 0],
                                 [0, 0, Km/Jm, 0, 0, -Bm/Jm, 0, 0, -1/Jm]]"}
  rec:    {type: sink.recorder}
connect:
  - traj.pos -> [arm.q, pos_err.in1, rec.pos_ref]
  - traj.vel -> [arm.qdot, vel_err.in1, rec.vel_ref]
  - traj.acc -> [arm.qddot, acc_err.in1, rec.acc_ref]
  - arm.torque -> [load.in1, rec.arm_torque]
  - dist.out -> dist_hold.in
  - dist_hold.out -> [load.in2, rec.disturbance]
  - load.out -> [loads.in, acc_in.in3, rec.load]
  - loads.out1 -> m1.load
  - loads.out2 -> m2.load
  - loads.out3 -> m3.load
  - pos_err.out -> [pid.in, rec.pos_error]
  - pid.out -> [volts.in, rec.voltage]
  - volts.out1 -> m1.voltage
  - volts.out2 -> m2.voltage
  - volts.out3 -> m3.voltage
  - m1.angle -> angle.in1
  - m2.angle -> angle.in2
  - m3.angle -> angle.in3
  - m1.speed -> speed.in1
  - m2.speed -> speed.in2
  - m3.speed -> speed.in3
  - m1.current -> current.in1
  - m2.current -> current.in2
  - m3.current -> current.in3
  - angle.out -> [pos_err.in2, rec.pos]
  - speed.out -> [vel_err.in2, acc_in.in2, rec.vel]
  - current.out -> acc_in.in1
  - acc_in.out -> accel.in
  - accel.out -> [acc_err.in2, rec.acc]
  - vel_err.out -> rec.vel_error
  - acc_err.out -> rec.acc_error
