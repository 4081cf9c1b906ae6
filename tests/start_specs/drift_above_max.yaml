hilo: 1
name: drift_above_max
# The controller's model knows no heat load h; the plant has h = 30, more than the largest cooling (Q >= -10)
# can take away near T_R = 140, so the plant drifts past the bound until the NMPC, its bound hard, has no
# input that brings T_R back below 140 within one step.
model:
  dt: 0.5
  time_unit: min
  states:
    T_R: {unit: degC, min: 20, max: 140}
  inputs:
    Q: {min: -10, max: 10}
  parameters: {h: 0}
  equations: |
    dT_R/dt = -0.1*(T_R - 20) + Q + h
  x0: {T_R: 130}
controller:
  type: nmpc
  horizon: 10
  stage_cost:
    - {var: T_R, ref: 100, weight: 1}
    - {var: Q, weight: 0.01}
simulation:
  steps: 40
  parameters: {h: 30}
