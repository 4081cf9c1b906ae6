# A discrete first-order model, T_{k+1} = 0.9 T_k + Q with Q >= -10: from x0 = (150 + 5e-5)/0.9 the largest
# cooling leaves T_1 = 140 + 5e-5, past the bound by less than 1e-6 of its size (test_explanations.py).
hilo: 1
name: edge_above_max
model:
  time: discrete
  dt: 0.5
  states:
    T_R: {unit: degC, min: 20, max: 140}
  inputs:
    Q: {min: -10, max: 10}
  linear:
    A: [[0.9]]
    B: [[1.0]]
  x0: {T_R: 166.66672222222222}
controller:
  type: nmpc
  horizon: 10
  solver: {name: ipopt}  # the status below is IPOPT's
  stage_cost:
    - {var: T_R, ref: 100, weight: 1}
    - {var: Q, weight: 0.01}
simulation:
  steps: 3
  x0_outside_bounds: allow
