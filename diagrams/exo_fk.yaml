name: exo_fk
description: >
  End-effector position of the exoskeleton (thesis Sec. 3.3.1, Table 3.2, eq. 3.12) at
  the zero pose and at the three test poses of Figs. 4.1-4.6, in mm in frame 0 (Fig. 3.16's
  O_0).  The angles are Table 3.2's theta_i (theta2 measured from the +90 deg offset), as
  appendix A's fwd_kin(q1, q2, q3) takes them.  `simwire run diagrams/exo_fk.yaml` prints
  the four positions.
time: {stop: 0, step: 1}
blocks:
  zero:   {type: source.constant, value: [0, 0, 0]}
  pose1:  {type: source.constant, value: "deg([20, 70, 55])"}     # Figs. 4.1-4.2
  pose2:  {type: source.constant, value: "deg([80, 65, 55])"}     # Figs. 4.3-4.4
  pose3:  {type: source.constant, value: "deg([37, 93, 27])"}     # Figs. 4.5-4.6
  fk0:    {type: kinematics.serial_fk, model: models/exo_arm.yaml, unit: mm}
  fk1:    {type: kinematics.serial_fk, model: models/exo_arm.yaml, unit: mm}
  fk2:    {type: kinematics.serial_fk, model: models/exo_arm.yaml, unit: mm}
  fk3:    {type: kinematics.serial_fk, model: models/exo_arm.yaml, unit: mm}
  rec:    {type: sink.recorder}
connect:
  - zero.out -> fk0.q
  - pose1.out -> fk1.q
  - pose2.out -> fk2.q
  - pose3.out -> fk3.q
  - fk0.position -> rec.p_0_0_0
  - fk1.position -> rec.p_20_70_55
  - fk2.position -> rec.p_80_65_55
  - fk3.position -> rec.p_37_93_27
