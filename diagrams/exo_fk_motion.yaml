name: exo_fk_motion
description: >
  The end effector's path in frame 0 (mm) while the exoskeleton moves from the zero pose
  to each test pose of Figs. 4.1, 4.3 and 4.5 (thesis Sec. 4.1, Figs. 4.2, 4.4, 4.6: Px,
  Py, Pz over time).  The angles are Table 3.2's theta_i, as appendix A's fwd_kin takes
  them, moved along appendix D's cubic (zero end velocities).  The thesis does not give
  the motion's duration or profile (its figures show Px, Py, Pz from the zero-pose values
  to the target's); here tf = 10 s, so only the end values are comparable numbers.
time: {stop: tf, step: tf/500}
parameters:
  tf: 10
blocks:
  move1: {type: source.cubic, q0: [0, 0, 0], qf: "deg([20, 70, 55])", tf: tf}     # Fig. 4.1
  move2: {type: source.cubic, q0: [0, 0, 0], qf: "deg([80, 65, 55])", tf: tf}     # Fig. 4.3
  move3: {type: source.cubic, q0: [0, 0, 0], qf: "deg([37, 93, 27])", tf: tf}     # Fig. 4.5
  fk1:   {type: kinematics.serial_fk, model: models/exo_arm.yaml, unit: mm}
  fk2:   {type: kinematics.serial_fk, model: models/exo_arm.yaml, unit: mm}
  fk3:   {type: kinematics.serial_fk, model: models/exo_arm.yaml, unit: mm}
  rec:   {type: sink.recorder}
connect:
  - move1.pos -> [fk1.q, rec.theta_20_70_55]
  - move2.pos -> [fk2.q, rec.theta_80_65_55]
  - move3.pos -> [fk3.q, rec.theta_37_93_27]
  - fk1.position -> rec.p_20_70_55
  - fk2.position -> rec.p_80_65_55
  - fk3.position -> rec.p_37_93_27
