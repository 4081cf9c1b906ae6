hilo: 1
name: bad_rate
model:
  time: discrete
  dt: 0.1
  states: {x1: {}, x2: {}}
  inputs: {u1: {min: -1, max: 1}, u2: {}}
  linear:
    A: [[1.0, 0.1], [0.0, 1.0]]
    B: [[0.0, 0.0], [0.1, 0.05]]
controller:
  type: lmpc
  rate_bounds:
    - {var: u1, max: 0.2, soft: {weight: 0, linear_weight: 10}}
  solver: {name: daqp}
