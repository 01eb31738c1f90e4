# Three coupled tanks, two pumps (two inputs), levels h1, h2 tracked; node 0 (with the pumps)
# carries h1 and h3, node 1 carries h2, each on its own link.
name: three_tanks
description: Two-input plant, one node carrying two outputs
plant:
  type: state_space
  domain: continuous
  h: 0.05
  L: 1
  states: [h1, h2, h3]
  inputs: [q1, q2]
  outputs: [h1, h2, h3]
  tracked: [h1, h2]
  units: {h1: m, h2: m, h3: m, q1: m3/s, q2: m3/s}
  nodes: [[h1, h3], [h2]]
  A: [[-0.5, 0.1, 0], [0.1, -0.4, 0.1], [0, 0.1, -0.3]]
  B: [[1, 0], [0, 1], [0.2, 0.2]]
  C: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
  C_track: [[1, 0, 0], [0, 1, 0]]
  u_min: [-2, -2]                 # reversible pumps [m3/s]
  u_max: [2, 2]
design:
  d_m: 1
  d_M_range: [2, 20]
  lqr: {Q: [10, 10, 1], R: [1, 1]}
  integral: {Omega: [1, 1], Theta: [1, 1]}
  kalman: {input_noise: 1, V: [0.001, 0.001, 0.001]}
network:
  nodes:
    - name: pumps_h1_h3
      model: {preset: wifi-5ghz}
    - name: h2
      model: {preset: wifi-5ghz}
  seed: 0
simulation:
  duration: 20.0
  controllers: [A, C]
  predictors: persistence
  reference:
    - {type: step, amplitude: 0.5, start_s: 1.0}
    - {type: sine, amplitude: 0.2, period_s: 10, start_s: 2.0}
  noise: [0.002, 0.002, 0.002]
  diverge: [5, 5, 5]
