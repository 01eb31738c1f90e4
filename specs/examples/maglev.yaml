# Magnetic levitation of a steel ball, linearized at z0 = 0.2 m, i0 = 0.8 A: open-loop unstable
# (pole at +sqrt(2 g / z0) = 9.9 rad/s), one measured output (the gap), one node.
# x = [gap, gap_rate, current]; coil R = 10 ohm, L = 0.5 H.
name: maglev
description: Magnetic levitation (unstable), one measured output
plant:
  type: state_space
  domain: continuous
  h: 0.005
  L: 0
  states: [gap, gap_rate, current]
  inputs: [voltage]
  outputs: [gap]
  tracked: [gap]
  units: {gap: mm, gap_rate: mm/s, current: A, voltage: V}
  A: [[0, 1, 0], [98.1, 0, -24.5], [0, 0, -20]]
  B: [[0], [0], [2]]
  C: [[1, 0, 0]]
  C_track: [[1, 0, 0]]
design:
  d_m: 0
  d_M_range: [1, 15]
  lqr: {Q: [1.0e+4, 10, 0.1], R: 1}
  integral: {Omega: 1, Theta: 1.0e+2}
  kalman: {input_noise: 1, V: [1.0e-8]}
network:
  nodes:
    - name: rig
      model: {preset: wifi-5ghz}
  seed: 0
simulation:
  duration: 6.0
  controllers: [A, C]
  predictors: persistence
  reference: {type: step, amplitude: 1.0, start_s: 1.0}   # lift the ball 1 mm
  noise: [0.01]                   # +-10 um
  diverge: [10]                   # |gap deviation| > 10 mm: the ball hit the magnet or fell
