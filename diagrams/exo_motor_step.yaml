name: exo_motor_step
description: >
  Open-loop step response of the exoskeleton thesis's DC motor (Sec. 3.4.3.1, Table 3.4,
  eqs. 3.81-3.85): a 1 V armature step at t = 0, no load.  The motor appears twice: as the
  motor.dc block and as the block diagram of Fig. 3.29 built from elementary blocks,
  1/(La s + Ra) -> Km -> 1/(Jm s + Bm) -> 1/s with the back EMF Kb w fed back to the
  armature sum and the load torque T_d/n subtracted from the motor torque, so that a
  drawing of this file shows Fig. 3.29 and the two must give the same speed, current and
  angle.  Eq. 3.85: theta/V = Km / (s ((Jm s + Bm)(La s + Ra) + Km Kb)); the speed settles
  at Km / (Bm Ra + Km Kb) rad/s per volt.
time: {stop: 1, step: 1e-3, solver: rk4}   # poles -12.5 +- 13.3j rad/s: settled by 0.5 s
parameters:
  V: 1                           # step height (V)
  Jm: 0.1                        # Table 3.4
  Bm: 1e-4
  Km: 0.633
  Kb: 0.633
  Ra: 0.3
  La: 12e-3
  Td: 0                          # load torque (N m, motor side: T_d/n)
blocks:
  volts:  {type: source.step, time: 0, initial: 0, final: V}
  load:   {type: source.constant, value: Td}
  motor:  {type: motor.dc, Jm: Jm, Bm: Bm, Km: Km, Kb: Kb, Ra: Ra, La: La}
  # Fig. 3.29, block by block
  va:     {type: math.sum, signs: "+-"}                 # V - Kb w
  arm_circuit: {type: linear.tf, num: [1], den: [La, Ra]}   # I(s) = (V - E) / (La s + Ra)
  km:     {type: math.gain, k: Km}                      # T_m = Km i
  tsum:   {type: math.sum, signs: "+-"}                 # T_m - T_d/n
  rotor:  {type: linear.tf, num: [1], den: [Jm, Bm]}    # w = (T_m - T_d/n) / (Jm s + Bm)
  shaft:  {type: linear.integrator}                     # theta = w / s
  kb:     {type: math.gain, k: Kb}                      # back EMF E = Kb w
  rec:    {type: sink.recorder}
connect:
  - volts.out -> [motor.voltage, va.in1, rec.voltage]
  - load.out -> [motor.load, tsum.in2]
  - motor.speed -> rec.speed
  - motor.current -> rec.current
  - motor.angle -> rec.angle
  - va.out -> arm_circuit.in
  - arm_circuit.out -> [km.in, rec.current_fig329]
  - km.out -> tsum.in1
  - tsum.out -> rotor.in
  - rotor.out -> [shaft.in, kb.in, rec.speed_fig329]
  - kb.out -> va.in2
  - shaft.out -> rec.angle_fig329
