"""Commented starting specs for ``wncs init KIND -o SPEC``: the paper's pendulum (the packaged
default spec), a generic continuous state-space plant and a transfer function. Every key is
documented in docs/specs.md (generated from ``spec.schema``)."""

from __future__ import annotations

from pathlib import Path

STATE_SPACE = """\
# A generic continuous state-space plant (keys: docs/specs.md). Edit A, B, C and the names.
# Example: a DC-motor position servo, x = [angle, speed, current], input voltage.
name: my_plant
description: DC-motor position servo over a wireless network
plant:
  type: state_space
  domain: continuous              # continuous (sampled by ZOH) or discrete
  h: 0.01                         # sample time [s]
  L: 1                            # constant input delay [samples]
  states: [angle, speed, current]
  inputs: [voltage]
  outputs: [angle]                # measured outputs = rows of C
  tracked: [angle]                # tracked outputs = rows of C_track (as many as inputs)
  units: {angle: rad, speed: rad/s, current: A, voltage: V}   # deg, mm are converted from rad, m
  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
  B: [[0], [0], [2]]
  C: [[1, 0, 0]]
  C_track: [[1, 0, 0]]
  nodes: [[angle]]                # outputs per network node; node 0 holds the actuator
  u_min: -24                      # actuator saturation [V] (optional)
  u_max: 24
  # u_rate: 1.0                   # max |u[k] - u[k-1]| per sample (optional)
design:
  d_m: 1                          # smallest loop delay [samples] (>= L)
  d_M_range: [2, 20]              # search range of the largest certified delay
  lqr: {Q: [100, 1, 1], R: 0.01}  # J1 (8): diagonal weights
  integral: {Omega: 1, Theta: 1}  # J2 (9)
  kalman: {input_noise: 1, V: [0.0001]}
network:
  nodes:                          # one per plant.nodes entry, same order
    - name: motor
      model: {preset: wifi-5ghz}
simulation:
  duration: 10.0
  controllers: [A, C]
  reference: {type: step, amplitude: 1.0, start_s: 1.0}   # step, ramp, trapezoid, sine, csv
  noise: [0.001]                  # uniform +- per output (display units)
  diverge: [20]                   # a run diverges beyond |y| (display units)
"""

TRANSFER_FUNCTION = """\
# A single-input single-output transfer function (keys: docs/specs.md), realized in
# controllable canonical form (states x1..xn, C = num). Example: G(s) = 2 / (s^2 + 3 s + 2).
name: my_tf
description: Second-order SISO plant given as a transfer function
plant:
  type: transfer_function
  domain: continuous              # continuous (s) or discrete (z)
  h: 0.01                         # sample time [s]
  L: 1                            # constant input delay [samples]
  num: [2]                        # numerator, highest power first (strictly proper)
  den: [1, 3, 2]                  # denominator, highest power first
  outputs: [y]
  inputs: [u]
design:
  d_m: 1
  d_M_range: [2, 30]
  lqr: {Q: [1, 1], R: 0.1}
  integral: {Omega: 1, Theta: 1}
  kalman: {input_noise: 1, V: [0.0001]}
network:
  nodes:
    - name: node0
      model: {preset: wifi-5ghz}
simulation:
  duration: 10.0
  controllers: [A, C]
  reference: {type: step, amplitude: 1.0, start_s: 1.0}
"""

#: ``wncs init`` kinds
KINDS = ("pendulum", "state_space", "transfer_function")


def template(kind: str) -> str:
    """The commented starting spec of ``kind`` (one of KINDS)."""
    from ..errors import InputError

    if kind == "pendulum":
        from .loader import default_spec_path

        return Path(default_spec_path()).read_text()
    if kind == "state_space":
        return STATE_SPACE
    if kind == "transfer_function":
        return TRANSFER_FUNCTION
    raise InputError(f"unknown kind {kind!r}; expected one of {', '.join(KINDS)}")
