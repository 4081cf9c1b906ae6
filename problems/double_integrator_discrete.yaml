# yaml-language-server: $schema=../schemas/hilo.schema.json
# A discrete-time linear model given as matrices: a sampled double integrator with a bounded input.
hilo: 1
name: double_integrator_discrete
description: >
  Bring a mass from 2 m back to rest at the origin with |u| <= 0.5 m/s^2; x(k+1) = A x(k) + B u(k) with
  the exact zero-order-hold matrices for dt = 0.1 s.

model:
  time: discrete
  dt: 0.1
  states:
    pos: {unit: m, label: position}
    vel: {unit: m/s, label: velocity}
  inputs:
    u: {unit: m/s^2, label: acceleration, min: -0.5, max: 0.5}
  linear:
    A: [[1, 0.1], [0, 1]]
    B: [[0.005], [0.1]]
  x0: {pos: 2, vel: 0}

controller:
  type: nmpc
  horizon: 30
  stage_cost:
    - {vars: [pos, vel], weight: [1, 0.1]}
    - {var: u, weight: 0.01}
  terminal_cost:
    - {vars: [pos, vel], weight: [[50, 10], [10, 20]]}

simulation:
  steps: 120
