name: motor_pid_fmu
description: >
  motor_pid.yaml with the DC motor replaced by its exported FMU (native C back end,
  `make fmus`: simwire export-fmu diagrams/motor_pid.yaml --block motor --backend c
  -o fmus/build/motor.fmu).  The FMU integrates the motor with the same RK4 at the same
  step inside each doStep; what differs from the native diagram is co-simulation: the
  voltage is held over each communication step and the PID sees the angle of the last
  communication point.  That equals motor_pid.yaml with a zero-order hold on both
  exchanged signals to rounding (1e-13), and motor_pid.yaml itself within 0.03 rad
  during the derivative kick, 1e-3 rad after 1 s (tests/test_fmu_export_system.py).
time: {stop: 5, step: 1e-4, solver: rk4}
parameters:
  Kp: 9.5059
  Ki: 55.3120
  Kd: 0.4084
blocks:
  ref:    {type: source.step, time: 0, initial: 0, final: 1}
  err:    {type: math.sum, signs: "+-"}
  pid:    {type: control.pid, kp: Kp, ki: Ki, kd: Kd, N: 1000}
  motor:  {type: fmu, path: ../fmus/build/motor.fmu}
  noload: {type: source.constant, value: 0}      # the FMU's load input must be driven
  rec:    {type: sink.recorder}
connect:
  - ref.out -> [err.in1, rec.reference]
  - err.out -> pid.in
  - pid.out -> [motor.voltage, rec.voltage]
  - noload.out -> motor.load
  - motor.angle -> [err.in2, rec.angle]
  - motor.current -> rec.current
