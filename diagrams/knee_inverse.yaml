name: knee_inverse
description: >
  Inverse solution of the knee-prosthesis paper (seed 002, Sec. 3.2, Fig. 3): the
  Kim & Oh two-link leg (plant.leg_2link, eqs. 10-14) integrated from Winter's first
  frame with the torques of the forward solution (dynamics.leg_2link_inverse on Winter's
  A.3 kinematics and A.2 hip accelerations, as in knee_torques.yaml), its thigh, leg and
  knee angles recorded beside Winter's.  The paper hands ode45 the 106 torque samples;
  here the torques are evaluated from the linearly interpolated kinematics at every
  RK4 stage (10 steps per frame).  The residual error is the recording's own: Winter's
  accelerations, integrated twice, do not return his angles exactly.
time: {stop: 105/69.9, step: 1/699}
parameters:
  # Winter's frame 1 (TOR): A.3 segment angles (deg, counter-clockwise from +X) and rates
  thigh0: {data: winter_knee_prosthesis_inputs.csv, column: thigh_theta_deg, row: 1}
  leg0: {data: winter_knee_prosthesis_inputs.csv, column: leg_theta_deg, row: 1}
  thigh_rate0: {data: winter_knee_prosthesis_inputs.csv, column: thigh_omega_radps, row: 1}
  leg_rate0: {data: winter_knee_prosthesis_inputs.csv, column: leg_omega_radps, row: 1}
blocks:
  gait:
    type: source.table
    file: winter_knee_prosthesis_inputs.csv
    sample_rate: 69.9
    columns:
      thigh: thigh_theta_deg
      thigh_rate: thigh_omega_radps
      thigh_acc: thigh_alpha_radps2
      leg: leg_theta_deg
      leg_rate: leg_omega_radps
      leg_acc: leg_alpha_radps2
      hip_ax: hip_ax_mps2
      hip_ay: hip_ay_mps2
      knee: knee_theta_deg
    units: {thigh: deg->rad, leg: deg->rad, knee: deg->rad}
  torques: {type: dynamics.leg_2link_inverse, convention: winter}
  leg:
    type: plant.leg_2link
    convention: winter
    thigh0: deg(thigh0)
    leg0: deg(leg0)
    thigh_rate0: thigh_rate0
    leg_rate0: leg_rate0
  # Winter's knee flexion from the A.3 lines (the model's knee), thigh - leg
  knee_ref: {type: math.sum, signs: "+-"}
  rec: {type: sink.recorder}
connect:
  - gait.thigh -> [torques.thigh_angle, knee_ref.in1, rec.winter_thigh]
  - gait.thigh_rate -> torques.thigh_rate
  - gait.thigh_acc -> torques.thigh_acc
  - gait.leg -> [torques.leg_angle, knee_ref.in2, rec.winter_leg]
  - gait.leg_rate -> torques.leg_rate
  - gait.leg_acc -> torques.leg_acc
  - gait.hip_ax -> [torques.hip_ax, leg.hip_ax]
  - gait.hip_ay -> [torques.hip_ay, leg.hip_ay]
  - torques.hip_torque -> [leg.hip_torque, rec.hip_torque]
  - torques.knee_torque -> [leg.knee_torque, rec.knee_torque]
  - leg.thigh_angle -> rec.thigh
  - leg.leg_angle -> rec.leg
  - leg.knee_angle -> rec.knee
  - knee_ref.out -> rec.winter_knee
  - gait.knee -> rec.winter_knee_A4
