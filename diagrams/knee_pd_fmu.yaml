name: knee_pd_fmu
description: >
  knee_pd.yaml with the discrete PD controller replaced by its exported FMU (native C
  back end, `make fmus`: simwire export-fmu diagrams/knee_pd.yaml --block pd --backend c
  -o fmus/build/knee_pd.fmu).  The PD is discrete at T = 10 master steps and the FMU
  is exchanged at every master step, so this diagram reproduces knee_pd.yaml to
  rounding (tests/test_fmu_export_system.py).  knee_pd.yaml:
  PD-controlled knee of the knee-prosthesis paper (seed 002, Sec. 4.3, Fig. 7): the
  discrete PD of eq. (28) (Ko = 314, Kt = 8, T = 1/69.9 s, backward difference) drives
  the knee torque of plant.knee_swing (eqs. 20-25, the leg with the thigh following
  Winter's recording) so that the knee follows Winter's A.4 knee angle.  The PD acts on
  the leg angle, the plant's output of H(s) = 3.492/s^2: its reference is
  thigh - knee_ref (A.4 knee flexion), so the error is knee - knee_ref.
  Timing as the paper's loop: at each frame the PD samples the knee angle and the
  target; ode45 gets the torques by linear interpolation, which a causal loop can only
  do one frame late: over [t_k, t_k+1] the torque runs linearly from u_k-1 to u_k
  (F = 1).  With --set F=0 the torque u_k is held over [t_k, t_k+1] instead
  (zero-order hold, no extra delay).  The leg starts on the target with the target's
  rate (Winter's frame 1).
time: {stop: 105/69.9, step: 1/699}
parameters:
  T: 1/69.9
  F: 1            # 1: delayed linear interpolation of the torque (paper); 0: zero-order hold
  # Winter's frame 1 (TOR): A.3 thigh angle (deg, counter-clockwise from +X), A.4 knee
  # flexion (deg) and their rates (rad/s)
  thigh0: {data: winter_knee_prosthesis_inputs.csv, column: thigh_theta_deg, row: 1}
  knee0: {data: winter_knee_prosthesis_inputs.csv, column: knee_theta_deg, row: 1}
  thigh_rate0: {data: winter_knee_prosthesis_inputs.csv, column: thigh_omega_radps, row: 1}
  knee_rate0: {data: winter_knee_prosthesis_inputs.csv, column: knee_omega_radps, row: 1}
blocks:
  gait:
    type: source.table
    file: winter_knee_prosthesis_inputs.csv
    sample_rate: 69.9
    columns:
      thigh: thigh_theta_deg
      thigh_rate: thigh_omega_radps
      thigh_acc: thigh_alpha_radps2
      hip_ax: hip_ax_mps2
      hip_ay: hip_ay_mps2
      knee: knee_theta_deg
    units: {thigh: deg->rad, knee: deg->rad}
  target: {type: math.sum, signs: "+-"}        # leg angle = thigh - knee flexion
  pd: {type: fmu, path: ../fmus/build/knee_pd.fmu}   # control.pd_discrete kp 314, kd 8, T
  no_error: {type: source.constant, value: 0}          # the FMU's 'in' input must be driven
  # torque(t) = u[k-1] + s (u[k] - u[k-1]),  s = 1 - F + F (t - t_k)/T
  clock: {type: source.ramp, slope: 1}
  t_k: {type: linear.zoh, sample_time: T}
  since: {type: math.sum, signs: "+-"}
  slope: {type: math.gain, k: F/T}
  base: {type: source.constant, value: 1 - F}
  s: {type: math.sum, signs: "++"}
  previous: {type: linear.unit_delay, sample_time: T}
  jump: {type: math.sum, signs: "+-"}
  ramp: {type: math.product, ops: "**"}
  torque: {type: math.sum, signs: "++"}
  knee:
    type: plant.knee_swing
    convention: winter
    leg0: deg(thigh0 - knee0)
    leg_rate0: thigh_rate0 - knee_rate0
  rec: {type: sink.recorder}
connect:
  - gait.thigh -> [target.in1, knee.thigh_angle]
  - gait.knee -> [target.in2, rec.knee_ref]
  - gait.thigh_rate -> knee.thigh_rate
  - gait.thigh_acc -> knee.thigh_acc
  - gait.hip_ax -> knee.hip_ax
  - gait.hip_ay -> knee.hip_ay
  - target.out -> pd.reference
  - no_error.out -> pd.in
  - knee.leg_angle -> pd.measurement
  - clock.out -> [t_k.in, since.in1]
  - t_k.out -> since.in2
  - since.out -> slope.in
  - slope.out -> s.in1
  - base.out -> s.in2
  - pd.out -> [previous.in, jump.in1, rec.pd]
  - previous.out -> [jump.in2, torque.in1]
  - s.out -> ramp.in1
  - jump.out -> ramp.in2
  - ramp.out -> torque.in2
  - torque.out -> [knee.torque, rec.torque]
  - knee.knee_angle -> rec.knee
