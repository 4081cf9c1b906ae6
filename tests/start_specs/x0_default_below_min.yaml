hilo: 1
name: x0_default_below_min
model:
  dt: 0.5
  states:
    T_R: {unit: degC, min: 20, max: 140}
  inputs:
    Q: {min: -10, max: 10}
  equations: |
    dT_R/dt = -0.1*(T_R - 20) + Q
simulation:
  steps: 5
