# yaml-language-server: $schema=../schemas/hilo.schema.json
# Linear MPC: the continuous double integrator is sampled exactly (zero-order hold) and controlled by a QP
# with the DARE solution as terminal weight, solved by a dual active-set method (DAQP).
hilo: 1
name: lmpc_double_integrator
description: >
  Bring a mass from 2 m to rest at the origin with |u| <= 0.5 m/s^2 and a speed limit |vel| <= 0.6 m/s;
  both bounds are active on the way.

model:
  time: continuous
  dt: 0.1
  states:
    pos: {unit: m, label: position}
    vel: {unit: m/s, label: velocity, min: -0.6, max: 0.6}
  inputs:
    u: {unit: m/s^2, label: acceleration, min: -0.5, max: 0.5}
  linear:
    A: [[0, 1], [0, 0]]
    B: [[0], [1]]
  x0: {pos: 2, vel: 0}

controller:
  type: lmpc
  horizon: 30
  Q: [1, 0.1]
  R: 0.01
  P: dare
  solver: {name: daqp}

simulation:
  steps: 120
