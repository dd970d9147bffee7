name: knee_torques
description: >
  Forward solution of the knee-prosthesis paper (seed 002, Sec. 3.1, Fig. 2): hip and
  knee torques of the Kim & Oh two-link leg (eqs. 10-14) computed from Winter's
  Appendix A kinematics -- thigh and leg segment angles, rates and accelerations (A.3)
  and the hip (greater trochanter) marker accelerations (A.2) -- recorded beside
  Winter's own joint moments (A.5).  Both act on the named segment, counter-clockwise
  positive: knee_torque vs leg_knee_moment_Nm (on the leg, > 0 extends the knee),
  hip_torque vs thigh_hip_moment_Nm (on the thigh from the pelvis).  They agree in swing
  (t < 0.386 s and 0.987 <= t < 1.373 s); in stance Winter's moments carry the ground
  reaction, which the model lacks.  One step per frame (69.9 frames/s, the tabulated
  times are rounded to 3 decimals, so rows are placed at i/69.9).  The data file is
  found along SIMWIRE_DATA_PATH (../shared/data/winter).
time: {stop: 105/69.9, step: 1/69.9}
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
      knee_moment: leg_knee_moment_Nm
      hip_moment: thigh_hip_moment_Nm
    units: {thigh: deg->rad, leg: deg->rad}
  # Winter's A.3 angles (counter-clockwise from +X) are the paper's + 90 deg
  leg: {type: dynamics.leg_2link_inverse, convention: winter}
  rec: {type: sink.recorder}
connect:
  - gait.thigh -> leg.thigh_angle
  - gait.thigh_rate -> leg.thigh_rate
  - gait.thigh_acc -> leg.thigh_acc
  - gait.leg -> leg.leg_angle
  - gait.leg_rate -> leg.leg_rate
  - gait.leg_acc -> leg.leg_acc
  - gait.hip_ax -> leg.hip_ax
  - gait.hip_ay -> leg.hip_ay
  - leg.hip_torque -> rec.hip_torque
  - leg.knee_torque -> rec.knee_torque
  - gait.hip_moment -> rec.winter_hip
  - gait.knee_moment -> rec.winter_knee
