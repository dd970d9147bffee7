name: exo_pid_fmu
description: >
  exo_pid.yaml with the three DC-motor joints replaced by their exported FMUs (native C
  back end, `make fmus`: simwire export-fmu diagrams/exo_pid.yaml --block mJ --backend c
  --set time.solver=rk4 --set time.step=0.005 -o fmus/build/exo_mJ.fmu, J = 1, 2, 3),
  each integrating its motor with RK4 inside doStep.  The step is 0.005 s, not 0.05 s:
  exchanging at 0.05 s delays the feedback by one communication step, which with the
  PID's derivative gain kd*N = 40.8 V/rad makes the co-simulated loop unstable (it
  diverges near t = 158 s), and the native PID needs h < 0.028 s under RK4 (pole -N).
  Over the first 30 s the joint angles stay within 6.3e-3 rad of exo_pid.yaml (expm at
  0.05 s).  A run of the full 600 s takes about 2.5 minutes.  exo_pid.yaml:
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
time: {stop: tf, step: 0.005, solver: rk4}
parameters:
  tf: 600                        # appendix D: tf = 600 s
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
  load:   {type: math.sum, signs: "++"}
  pos_err: {type: math.sum, signs: "+-"}
  vel_err: {type: math.sum, signs: "+-"}
  acc_err: {type: math.sum, signs: "+-"}
  pid:    {type: control.pid, kp: Kp, ki: Ki, kd: Kd, N: N}
  volts:  {type: math.demux, n: 3}
  loads:  {type: math.demux, n: 3}
  m1:     {type: fmu, path: ../fmus/build/exo_m1.fmu}
  m2:     {type: fmu, path: ../fmus/build/exo_m2.fmu}
  m3:     {type: fmu, path: ../fmus/build/exo_m3.fmu}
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
  - dist.out -> [load.in2, rec.disturbance]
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
