hilo: 1
name: u0_outside
model:
  dt: 0.5
  states:
    T_R: {unit: degC, min: 20, max: 140}
  inputs:
    Q: {min: -10, max: 10}
  equations: |
    dT_R/dt = -0.1*(T_R - 20) + Q
  x0: {T_R: 100}
  u0: {Q: -12}
controller:
  type: nmpc
  horizon: 10
  stage_cost:
    - {var: T_R, ref: 100, weight: 1}
  rate_cost:
    - {var: Q, weight: 0.1}
simulation:
  steps: 5
