name: exo_cascade
description: >
  The thesis's cascade PID (Sec. 3.4.3.3, Figs. 3.34-3.36, gains of Table 4.1 found by
  PSO) on the disturbed exoskeleton of exo_pid_disturbed.yaml: per joint a position
  loop, a velocity loop and an acceleration loop in series, each a PID shared by the
  three joints (3 loops x Kp, Ki, Kd = the thesis's 9 gains):
    velocity command     w_c = vel_ref + pos_pid(pos_ref - q)
    acceleration command a_c = acc_ref + vel_pid(w_c - qdot)
    motor voltage        V   = acc_pid(a_c - qddot)
  The trajectory's velocity and acceleration feed forward into the inner loops.  Gains:
  block parameters pos_pid.kp/.ki/.kd (Kp1, Ki1, Kd1), vel_pid.* (Kp2, Ki2, Kd2) and
  acc_pid.* (Kp3, Ki3, Kd3); a tuner sets them with --set or a batch on those names.
  Fitness (eq. 3.88, appendix G): the sum over the joints of the mean absolute values
  of rec.pos_error, rec.vel_error and rec.acc_error over the samples (recorded here:
  those, the references and the actual position, velocity and acceleration; fewer
  recorded signals make a batched run faster).
  Solver and step: the loop is linear (motors, PIDs, sums) with time-only inputs (the
  trajectory, the arm's torque along it, the held disturbance), so solver expm steps it
  exactly at any h.  With the Table 4.1 gains the acceleration loop has a pole near
  -2400 rad/s, which RK4 would follow only with h < 1.2 ms (500,000 steps for 600 s).
  h then only sets the samples the fitness averages: h = 0.05 s (12,000 steps) ranks
  25 random gain sets like h = 0.005 s with Spearman 0.97 (h = 0.02 s: 0.994, h = 0.1 s:
  0.81), at a fraction of the cost; change it with --set h=...  The mean over samples
  also holds gain-independent terms: the acceleration error jumps by T/Jm at t = 0
  (gravity acts before any current flows, 10.7 rad/s^2 on joint 2) and at t_dist
  (20 and 10 rad/s^2), each sample counting 1/N.
time: {stop: tf, step: h, solver: expm}
parameters:
  tf: 600                        # appendix D: tf = 600 s
  h: 0.05                        # step (change it with --set h=..., see below)
  Kp1: 30.5720                   # Table 4.1: position loop
  Ki1: 0.4875
  Kd1: 0.0979
  Kp2: 27.4306                   # velocity loop
  Ki2: 0.3887
  Kd2: 0
  Kp3: 4.5126                    # acceleration loop
  Ki3: 1.7286
  Kd3: 0
  N: 100                         # derivative filters kd*s/(1 + s/N): Simulink's PID default
  Jm: 0.1                        # Table 3.4 motor (every joint); gear ratio 1 (none given)
  Bm: 1e-4
  Km: 0.633
  Kb: 0.633
  Ra: 0.3
  La: 12e-3
  T_upper: 2                     # N m on the upper arm (joint 2), thesis Sec. 4.3
  T_fore: 1                      # N m on the forearm (joint 3)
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
  # (blocks in signal-flow order: the width inference visits them in file order)
  pos_pid: {type: control.pid, kp: Kp1, ki: Ki1, kd: Kd1, N: N}
  vel_cmd: {type: math.sum, signs: "++"}       # w_c = vel_ref + pos_pid
  vel_loop: {type: math.sum, signs: "+-"}      # w_c - qdot
  vel_pid: {type: control.pid, kp: Kp2, ki: Ki2, kd: Kd2, N: N}
  acc_cmd: {type: math.sum, signs: "++"}       # a_c = acc_ref + vel_pid
  acc_loop: {type: math.sum, signs: "+-"}      # a_c - qddot
  acc_pid: {type: control.pid, kp: Kp3, ki: Ki3, kd: Kd3, N: N}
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
  - traj.vel -> [arm.qdot, vel_err.in1, vel_cmd.in1, rec.vel_ref]
  - traj.acc -> [arm.qddot, acc_err.in1, acc_cmd.in1, rec.acc_ref]
  - arm.torque -> load.in1
  - dist.out -> dist_hold.in
  - dist_hold.out -> load.in2
  - load.out -> [loads.in, acc_in.in3]
  - loads.out1 -> m1.load
  - loads.out2 -> m2.load
  - loads.out3 -> m3.load
  - pos_err.out -> [pos_pid.in, rec.pos_error]
  - pos_pid.out -> vel_cmd.in2
  - vel_cmd.out -> vel_loop.in1
  - vel_loop.out -> vel_pid.in
  - vel_pid.out -> acc_cmd.in2
  - acc_cmd.out -> acc_loop.in1
  - acc_loop.out -> acc_pid.in
  - acc_pid.out -> volts.in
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
  - speed.out -> [vel_err.in2, vel_loop.in2, acc_in.in2, rec.vel]
  - current.out -> acc_in.in1
  - acc_in.out -> accel.in
  - accel.out -> [acc_err.in2, acc_loop.in2, rec.acc]
  - vel_err.out -> rec.vel_error
  - acc_err.out -> rec.acc_error
