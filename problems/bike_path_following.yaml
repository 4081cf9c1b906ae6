# yaml-language-server: $schema=../schemas/hilo.schema.json
# Path following (HILO-MPC paper, "MPC for path following"): the same ellipse as bike_trajectory, written
# in a virtual path variable theta whose speed the controller chooses.
hilo: 1
name: bike_path_following
description: >
  The car follows px = 30 - 14 cos(theta), py = 30 - 16 sin(theta) from a standstill; theta' = u_pf >= 0.1
  and u_pf tracks 1, so the controller decides when to be where on the path. One lap (theta = 2 pi) takes
  about 7.6 s. (With path.end set, the references hold the path's last point from there on.)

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
  x0: {px: 16, py: 30, v: 0, phi: -1.5707963267948966}
  discretization: {method: rk4}

controller:
  type: nmpc
  horizon: 20
  path: {name: theta, start: 0, speed_min: 0.1, speed_max: 2, speed_ref: 1, speed_weight: 1}
  stage_cost:
    - {vars: [px, py], ref: ["30 - 14*cos(theta)", "30 - 16*sin(theta)"], weight: [10, 10]}
    - {vars: [a, delta], weight: [1.0e-3, 1.0e-3]}
  terminal_cost:
    - {vars: [px, py], ref: ["30 - 14*cos(theta)", "30 - 16*sin(theta)"], weight: [10, 10]}

simulation:
  steps: 160
