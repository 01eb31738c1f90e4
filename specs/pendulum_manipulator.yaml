# The paper's system: an inverted pendulum on the first joint of a 6-DOF manipulator, controlled
# over WiFi (wncs-gru-rtt-paper, Section V, eq. (31)-(35), Table 1). This is wncs's default spec.
name: pendulum_manipulator
description: Pendulum on manipulator, two-DOF servo over a wireless network (paper, Section V)

plant:
  type: pendulum_manipulator      # A, B of eq. (33)-(34); x = [alpha, alpha_dot, theta, theta_dot]
  h: 0.005                        # sample time [s] (5 ms)
  L: 5                            # constant TCP/IP input delay to the in-house controller [samples]
  outputs: [theta, alpha]         # measured outputs in node order: Sensor1 = theta, Sensor2 = alpha
  tracked: [theta]                # the servo tracks the first joint angle
  inputs: [u]                     # the joint angle command of (31) [rad]
  nodes: [[theta], [alpha]]       # Sensor1 (with the actuator) carries theta, Sensor2 alpha
  units: {alpha: deg, theta: deg, alpha_dot: deg/s, theta_dot: deg/s, u: deg}  # model in rad
  params:
    m1: 0.224       # pendulum mass [kg] (Table 1)
    # Table 1 prints l1 = 0.594 m as the "distance from O2 to the centre of gravity", but eq. (35)
    # is reproduced only with l1 = 0.297 m: the factor m1 l1 / (J1 + m1 l1^2) of (33)-(34) must
    # be 2.524 (from (35): Ad[1,2] = 3.5527), and with m1 = 0.224, J1 = 6.6e-3 that quadratic in
    # l1 has roots 0.297 and 0.099 (no value of m1 or J1 alone fits with l1 = 0.594). 0.594 m is
    # the rod's length; its centre of gravity is at its middle, 0.297 m (J1 = m1 (0.594)^2 / 12
    # = 6.59e-3 agrees with Table 1's 6.6e-3 for a uniform rod). See tests/test_plant.py.
    l1: 0.297       # distance from O2 to the centre of gravity [m]
    # Table 1 prints J1 = 6.6e-3 (two significant digits). With exactly 6.6e-3 two entries of (35)
    # come out 3.5528 instead of the printed 3.5527 (Ad[1,2] and Bd[1]); every J1 in
    # [6.6005e-3, 6.6010e-3] reproduces all of (35), so we take the middle of that interval.
    J1: 6.6008e-3   # moment of inertia about the centre of gravity [kg m^2]
    D: 0.0          # viscous friction [kg m^2 / s]
    L0: 0.850       # distance between origins O1 and O2 [m]
    a1: 35.18       # joint model (31), identified [1/s]
    a2: 361.7       # [1/s^2]
    b1: 361.7       # [1/s^2]
    # Standard gravity. With g = 9.81 the plant (35) still rounds right, but the printed
    # F1 = C (Ad + Bd F0 - I)^-1 of the printed F0 is reproduced only with g = 9.80665.
    g: 9.80665      # [m/s^2]

design:
  d_m: 5                          # smallest loop delay [samples]: the constant input delay L
  d_M_range: [6, 45]              # search range for the largest certified loop delay d_M
  lqr:                            # J1 (8): nominal F0 and the starting point of the LMI search
    Q: [10, 1, 10, 1]             # diagonal
    R: 1000
  integral:                       # J2 (9): nominal G on zeta[k+1] = zeta[k] + F1 Bd v[k]
    Omega: 1
    Theta: 2.5e5                  # gives G = -0.0020 with the paper's F0, as printed in V-B
  kalman:                         # (16): W = input_noise * Bd Bd' + W, V measurement covariance
    input_noise: 1000             # these reproduce the paper's K to 2e-4 (tests/test_kalman.py)
    V: [1, 1]                     # theta, alpha
  G_bracket: [-0.05, 0.05]
  criterion: wirtinger
  solver:
    name: IPM                     # wncs_design.lmi.ipm; Clarabel, then SCS, when it fails
    fallback: CLARABEL

network:
  nodes:
    - name: sensor1               # controller <-> notebook PC (theta), RTT1
      model: {preset: wifi-5ghz}
    - name: sensor2               # controller <-> Raspberry Pi (alpha), RTT2
      model: {preset: wifi-5ghz}
  correlated: true                # both links congest together (Section II-A)
  rtt1_doubled: true              # Section V-D: RTT1 counted twice on the Sensor1 path
  seed: 0

requirements:
  min_d_M: 17                     # the paper's certified d_M
  max_rho: 1.0                    # rho(Phi(d_M)) must stay inside the unit circle

deployment:
  law: T                          # timestamped commands at a fixed lag (beyond the paper): its
  t_rtt_max: 20                   # running loop is certified for rtt1 <= 21, rtt2 <= 20 samples
                                  # (100 ms; 50 also certifies, less robust: runtime/lawt.py)
  kalman: margin                  # K of (16) for (beta W, V) maximising law T's certified input
                                  # margin (design/kalman_margin.py); spec: the (W, V) filter

simulation:
  duration: 60.0
  controllers: [A, B, C]
  reference: {type: trapezoid, amplitude: 5.0, start_s: 1.0, ramp_s: 2.0, hold_s: 8.0}  # deg, V-D
  noise: [0, 1.0]                 # uniform +-1 deg on alpha (Sensor2), none on theta
  diverge: [null, 30]             # |alpha| > 30 deg: the pendulum has fallen
