name: bldc_adaptive
description: >
  Seed 000 (Unver et al. 2025): adaptive task-space backstepping control of a planar
  2-DOF arm driven by two BLDC motors (Sec. 3).  KB = 0.5 V s/rad (not given in the
  paper); eq. (75) with its parenthesis restored; V_m(2,1) = +p3 s2 qdot1.  RK4 is stable
  for h < 1.79e-3 s (joint-2 phase-a current pole R/La ~ 1552 1/s): h = 1e-3 still gives
  the same errors, 2e-3 diverges.
time: {stop: 30, step: 1e-4, solver: rk4}
blocks:
  traj:   {type: source.task_trajectory_bldc}
  ctrl:   {type: control.adaptive_bldc_task_space, Kr: [4, 3], Ke: [3, 2], ka: 1,
           theta_d0: [0, 0, 0, 0, 0], theta_m0: [1, 1], theta_a0: [0]}
  motors: {type: motor.bldc, La: [3.6e-3, 0.36e-3], Lb: [27.9e-3, 2.79e-3],
           R: [1.5587, 0.5587], Np: [2, 2], KB: [0.5, 0.5]}
  plant:  {type: plant.planar_2link, p: [3.473, 0.193, 0.242, 5.3, 1.1], l1: 0.127, l2: 0.127,
           q0: [0, pi/2], qdot0: [0, 0]}
  rec:    {type: sink.recorder}
connect:
  - traj.xd -> [ctrl.xd, rec.xd]
  - traj.xd_dot -> ctrl.xd_dot
  - traj.xd_ddot -> ctrl.xd_ddot
  - traj.xd_dddot -> ctrl.xd_dddot
  - plant.q -> [ctrl.q, rec.q]
  - plant.qdot -> [ctrl.qdot, motors.speed, rec.qdot]
  - plant.x -> rec.x
  - motors.Ia -> [ctrl.Ia, rec.Ia]
  - motors.Ib -> [ctrl.Ib, rec.Ib]
  - motors.torque -> plant.torque
  - ctrl.Va -> [motors.Va, rec.Va]
  - ctrl.Vb -> [motors.Vb, rec.Vb]
  - ctrl.e -> rec.e
  - ctrl.r -> rec.r
  - ctrl.eta -> rec.eta
  - ctrl.h_hat -> rec.h_hat
