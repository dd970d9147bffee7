name: exo_torques
description: >
  Joint torques of the exoskeleton along the appendix D cubic trajectories to the three
  test poses (thesis Sec. 3.3.2.3, Figs. 4.7-4.9): the inverse dynamics (eq. 3.73,
  appendix E's dynNS, here derived from exo_arm.yaml) fed with the trajectory's position,
  velocity and acceleration.  Appendix D moves the DH joint variables from (90, -90, 0)
  deg to (90 - theta1, -90 + theta2, -theta3) in tf = 600 s, theta being the pose of Figs.
  4.1, 4.3 and 4.5.  Static blocks only: the step just sets the output sampling.
time: {stop: tf, step: 1}
parameters:
  tf: 600
blocks:
  traj1: {type: source.cubic, q0: [pi/2, -pi/2, 0], qf: [pi/2 - deg(20), -pi/2 + deg(70), -deg(55)], tf: tf}
  traj2: {type: source.cubic, q0: [pi/2, -pi/2, 0], qf: [pi/2 - deg(80), -pi/2 + deg(65), -deg(55)], tf: tf}
  traj3: {type: source.cubic, q0: [pi/2, -pi/2, 0], qf: [pi/2 - deg(37), -pi/2 + deg(93), -deg(27)], tf: tf}
  arm1:  {type: dynamics.serial_inverse, model: models/exo_arm.yaml}
  arm2:  {type: dynamics.serial_inverse, model: models/exo_arm.yaml}
  arm3:  {type: dynamics.serial_inverse, model: models/exo_arm.yaml}
  rec:   {type: sink.recorder}
connect:
  - traj1.pos -> [arm1.q, rec.q_20_70_55]
  - traj1.vel -> arm1.qdot
  - traj1.acc -> arm1.qddot
  - traj2.pos -> [arm2.q, rec.q_80_65_55]
  - traj2.vel -> arm2.qdot
  - traj2.acc -> arm2.qddot
  - traj3.pos -> [arm3.q, rec.q_37_93_27]
  - traj3.vel -> arm3.qdot
  - traj3.acc -> arm3.qddot
  - arm1.torque -> rec.tau_20_70_55
  - arm2.torque -> rec.tau_80_65_55
  - arm3.torque -> rec.tau_37_93_27
