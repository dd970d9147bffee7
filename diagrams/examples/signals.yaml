name: chirp_response
description: >
  A frequency-response measurement in the time domain: a linear chirp (source.chirp,
  0.1 Hz at t = 0 to 3 Hz at 20 s, unit amplitude) excites a lightly damped second-order
  plant H(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2) with its resonance at 1 Hz; the output's
  envelope traces |H(j 2 pi f)| as the frequency sweeps (its peak near 1 Hz stays below
  the steady-state 1/(2 zeta) = 5: the sweep is fast next to the plant's 1/(zeta wn) =
  1.6 s time constant).  A clock records the time base, and the plant's rate ends in a
  terminator (it is computed but not wanted).
time: {stop: 20, step: 2e-3, solver: rk4}
parameters:
  wn: 2 * pi          # natural frequency, rad/s (1 Hz)
  zeta: 0.1
blocks:
  chirp: {type: source.chirp, amplitude: 1.0, f0: 0.1, f1: 3.0, target_time: 20}
  plant: {type: linear.ss, A: [[0, 1], [-wn**2, -2 * zeta * wn]], B: [[0], [wn**2]], C: [[1, 0], [0, 1]], D: [[0], [0]]}
  split: {type: math.demux, widths: [1, 1]}
  clock: {type: source.clock}
  end:   {type: sink.terminator}
  rec:   {type: sink.recorder}
connect:
  - chirp.out -> [plant.in, rec.u]
  - plant.out -> split.in
  - split.out1 -> rec.y
  - split.out2 -> end.in
  - clock.out -> rec.t
