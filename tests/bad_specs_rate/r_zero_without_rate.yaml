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
  R: 0
  P: [1, 1]
  rate_cost:
    - {var: u1, weight: 0.1}
