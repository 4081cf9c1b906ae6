hilo: 1
name: x0_above_max
model:
  dt: 0.5
  time_unit: min
  states:
    T_R: {unit: degC, min: 20, max: 140}
  inputs:
    Q: {min: -10, max: 10}
  equations: |
    dT_R/dt = -0.1*(T_R - 20) + Q
  x0: {T_R: 150}
controller:
  type: nmpc
  horizon: 10
  stage_cost:
    - {var: T_R, ref: 100, weight: 1}
    - {var: Q, weight: 0.01}
simulation:
  steps: 5
