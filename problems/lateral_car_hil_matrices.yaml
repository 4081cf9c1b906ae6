# yaml-language-server: $schema=../schemas/hilo.schema.json
# lateral_car_hil.yaml with the model written as matrices instead of equations: the continuous-time A and B
# of the same linear lateral dynamics, worked out by hand from the RC-car data (Liniger et al. 2015):
#   A = [[0, vx, 0], [0, 0, 1], [0, 0, -(lf^2 Cf + lr^2 Cr)/(vx Iz)]],  B = [[0], [0], [lf Cf / Iz]].
# hilo samples them with the same zero-order hold at dt = 0.015 s; `hilo codegen` gives the same C data.
hilo: 1
name: lateral_car_hil_matrices
description: The lateral single-track car of lateral_car_hil.yaml, as a continuous linear model in matrices.

model:
  time: continuous
  dt: 0.015
  states:
    p_y:   {unit: m, label: lateral position}
    psi:   {unit: rad, label: heading, min: -0.1, max: 0.1}
    omega: {unit: rad/s, label: yaw rate}
  inputs:
    delta: {unit: rad, label: steering angle, min: -0.1, max: 0.1}
  linear:
    A: [[0, 1.5, 0], [0, 0, 1], [0, 0, -31.47083932853717]]
    B: [[0], [0], [619.8489208633092]]
  x0: {p_y: 0.3, psi: 0, omega: 0}

controller:
  type: lmpc
  horizon: 20
  Q: [10, 1, 0.01]
  R: 1
  P: dare

simulation:
  steps: 200
