# yaml-language-server: $schema=../schemas/hilo.schema.json
# Trajectory tracking (HILO-MPC paper, "MPC for trajectory-tracking"): the single-track car follows an
# ellipse given as functions of time.
hilo: 1
name: bike_trajectory
description: >
  The car tracks px = 30 - 14 cos(t), py = 30 - 16 sin(t): a lap of the ellipse in 2 pi seconds at up to
  16 m/s. It starts on the curve with the right speed and heading; the references are expressions of time.

model:
  time: continuous
  dt: 0.05
  states:
    px:  {unit: m, label: x position}
    py:  {unit: m, label: y position}
    v:   {unit: m/s, label: speed}
    phi: {unit: rad, label: heading}
  inputs:
    a:     {unit: m/s^2, label: acceleration, min: -10, max: 10}
    delta: {unit: rad, label: steering angle, min: -0.6, max: 0.6}
  parameters: {lr: 1.4, lf: 1.8}
  equations: |
    dpx/dt = v*cos(phi + beta)
    dpy/dt = v*sin(phi + beta)
    dv/dt = a
    dphi/dt = v/lr*sin(beta)
    beta = arctan(lr/(lr + lf)*tan(delta))
  x0: {px: 16, py: 30, v: 16, phi: -1.5707963267948966}
  discretization: {method: rk4}

controller:
  type: nmpc
  horizon: 20
  stage_cost:
    - {vars: [px, py], ref: ["30 - 14*cos(t)", "30 - 16*sin(t)"], weight: [10, 10]}
    - {vars: [a, delta], weight: [1.0e-3, 1.0e-3]}
  terminal_cost:
    - {vars: [px, py], ref: ["30 - 14*cos(t)", "30 - 16*sin(t)"], weight: [10, 10]}

simulation:
  steps: 126
