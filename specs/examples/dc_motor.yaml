# A DC-motor position servo (armature-controlled): 3 states, 1 input (voltage), the shaft angle
# measured by one network node that also holds the actuator; h = 10 ms.
# x = [angle, speed, current]; J = 0.01 kg m^2, b = 0.1 N m s, K = 0.01 N m/A, R = 1 ohm,
# L = 0.5 H:  angle' = speed, speed' = (-b speed + K i) / J, i' = (-K speed - R i + v) / L.
name: dc_motor
description: DC-motor position servo, one measured output (angle), one network node
plant:
  type: state_space
  domain: continuous
  h: 0.01                         # sample time [s]
  L: 1                            # constant input delay [samples]
  states: [angle, speed, current]
  inputs: [voltage]
  outputs: [angle]
  tracked: [angle]
  units: {angle: rad, speed: rad/s, current: A, voltage: V}
  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
  B: [[0], [0], [2]]
  C: [[1, 0, 0]]
  C_track: [[1, 0, 0]]
  u_min: -24                      # supply voltage [V]
  u_max: 24
design:
  d_m: 1
  d_M_range: [2, 20]
  lqr: {Q: [100, 1, 1], R: 0.01}
  integral: {Omega: 1, Theta: 1}
  kalman: {input_noise: 1, V: [0.0001]}
network:
  nodes:
    - name: motor                 # encoder + drive on one node
      model: {preset: wifi-5ghz}
  seed: 0
simulation:
  duration: 10.0
  controllers: [A, C]
  predictors: persistence
  reference: {type: trapezoid, amplitude: 1.0, start_s: 1.0, ramp_s: 1.0, hold_s: 3.0}
  noise: [0.001]                  # encoder quantization, +-1 mrad
  diverge: [20]                   # |angle| > 20 rad: runaway
