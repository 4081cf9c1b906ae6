# A terminal constraint the inputs cannot reach: from rest, 10 steps of u <= 0.5 move the mass 0.25 m.
hilo: 1
name: terminal_unreachable
model:
  time: discrete
  dt: 0.1
  states:
    pos: {unit: m}
    vel: {unit: m/s}
  inputs:
    u: {min: -0.5, max: 0.5}
  linear:
    A: [[1, 0.1], [0, 1]]
    B: [[0.005], [0.1]]
  x0: {pos: 0, vel: 0}
controller:
  type: nmpc
  horizon: 10
  solver: {name: ipopt}  # the statuses below are IPOPT's
  stage_cost:
    - {vars: [pos, vel], weight: [1, 0.1]}
    - {var: u, weight: 0.01}
  terminal_constraints:
    - "pos >= 5"
simulation:
  steps: 5
