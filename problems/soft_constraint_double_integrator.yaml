# yaml-language-server: $schema=../schemas/hilo.schema.json
# Soft constraints: a speed limit that the initial state already breaks beyond recovery in one step.
hilo: 1
name: soft_constraint_double_integrator
description: >
  The mass starts at 2 m moving at -0.6 m/s; the speed limit vel >= -0.3 cannot hold at the next step with
  |u| <= 0.5 (the hard problem is infeasible). As a soft constraint its violation is paid for (exactly, by
  the linear weight) and driven to zero as fast as the input allows; the summary reports the slack used.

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
  x0: {pos: 2, vel: -0.6}

controller:
  type: nmpc
  horizon: 30
  stage_cost:
    - {vars: [pos, vel], weight: [1, 0.1]}
    - {var: u, weight: 0.01}
  terminal_cost:
    - {vars: [pos, vel], weight: [[50, 10], [10, 20]]}
  constraints:
    - expr: "vel >= -0.3"
      soft: {weight: 100, linear_weight: 1000, max: 1}

simulation:
  steps: 80
