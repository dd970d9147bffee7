# Robot model (not a diagram): the 3-DOF upper-limb rehabilitation exoskeleton of the
# MSc thesis (seed 001), for kinematics.serial_fk, dynamics.serial_inverse, plant.serial_arm
# and plant.serial_arm_motors (`model: models/exo_arm.yaml`).  Format: simwire.robotics.spec.
#
# Kinematics: Table 3.2 (modified DH, Craig) with the numbers of appendix A.
#   - Appendix A names the link lengths a1..a4 after the row they sit in (a3 = 335.2,
#     a4 = 224.8 mm); Table 3.2 and appendix E call them a_{i-1}: a2 = 335.2 mm (upper
#     arm, row 3) and a3 = 224.8 mm (forearm, row 4).  Same numbers, same rows.
#   - d3: appendix A has d3 = -19.8 mm in the standard DH matrix (row 2 of T23 is
#     -sin(alpha2) d3 = d3 = -19.8 mm); eq. 3.9 prints that entry as "-d3" and appendix E
#     uses d3 = +19.8e-3.  All three describe the same geometry: frame 3's origin sits
#     19.8 mm along -y2.  With the DH matrix written as in eq. 3.1 that is d3 = -19.8 mm.
#   - k: appendix A adds k2 = -75 mm to the z entry of T12 (eq. 3.8 prints -k, k = 75):
#     a translation along z1 before the row's DH transform.
#   - theta2 = 90 deg + q2 (Table 3.2, "q2 = pi/2 + q2" in appendix A); row 4 is the fixed
#     end-effector frame (q4 = 0 in appendix A).
#   At q = 0 the end effector is at (19.8, 70, -635) mm: the arm hangs down along -z0.
#
# Inertial data: appendix E (the SolidWorks values of appendix F), SI units.
#   - Masses m1..m3 = 0.294, 0.284, 0.149 kg on frames 1..3.
#   - Centres of mass: eqs. 3.43, 3.52 and 3.62 place them at [x1, y1, z1], [x2, -y2, z2]
#     and [x3, -y3, z3] in frames 1..3 (the CAD y axis of the arm links points along -y of
#     the DH frames), and appendix E's mass matrix follows that; the com entries below are
#     those DH-frame coordinates.
#   - Inertia: the thesis's model uses the principal moments only (eqs. 3.22, 3.39, 3.48,
#     3.57; appendix E's code never reads the products), so do these.  Appendix E also
#     lists products Ixy, Ixz, Iyz = 1.85e-5, 8.4e-5, 8.0e-5 (link 1), 4.3e-5, 4.3e-7, 0
#     (link 2), 4.7e-6, 0, 0 (link 3); to include them, give six values
#     [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] (the y flip of links 2 and 3 flips the sign of
#     their Ixy and Iyz).
# Gravity: appendix E's G1 = 0 and the signs of G2, G3 are those of g along -z0.
name: exo_arm
description: 3-DOF upper-limb rehabilitation exoskeleton (thesis Table 3.2, appendices A and E)
gravity: [0, 0, -9.81]
frames:
  - name: joint1              # theta1 about the vertical z0 (shoulder)
    joint: revolute
    alpha: 0
    a: 0
    d: 0
    theta: 0
    mass: 0.294
    com: [0.02360367, 0.05568153, 0.01915990]
    inertia: [0.0003357, 0.000257, 0.000254]
  - name: joint2              # theta2: upper arm (shoulder flexion)
    joint: revolute
    alpha: -pi/2
    a: 0
    d: 70e-3
    theta: deg(90)
    k: -75e-3
    mass: 0.284
    com: [0.16009659, -0.01885291, 0.00005020]
    inertia: [0.000031, 0.00308, 0.0031]
  - name: joint3              # theta3: forearm (elbow flexion)
    joint: revolute
    alpha: -pi/2
    a: 335.2e-3
    d: -19.8e-3
    theta: 0
    mass: 0.149
    com: [0.09429, -0.00036729, 0.0]
    inertia: [0.0000124, 0.00059, 0.00058]
  - name: end_effector        # fixed frame at the end of the forearm
    joint: fixed
    alpha: 0
    a: 224.8e-3
    d: 0
    theta: 0
