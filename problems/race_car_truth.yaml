# yaml-language-server: $schema=../schemas/hilo.schema.json
# The race car of the HILO-MPC paper's learning example, as hilo ships it: a kinematic single-track car that
# follows the ellipse px = 30 - 14 cos(theta), py = 30 - 16 sin(theta) around an obstacle. This file is the
# truth: aerodynamic drag and rolling resistance slow the car, and tyre slip at speed takes yaw rate away
# (understeer). It is the plant of race_car_learned_drag.yaml and race_car_nominal.yaml, and run on its own
# it is the NMPC that knows the drag exactly: the reference the learned model is measured against.
hilo: 1
name: race_car_truth
description: NMPC with the true drag and understeer (the reference for race_car_learned_drag).

model:
  dt: 0.1
  states:
    px:  {unit: m, label: x position}
    py:  {unit: m, label: y position}
    v:   {unit: m/s, label: speed}
    phi: {unit: rad, label: heading}
  inputs:
    a:     {unit: m/s^2, label: acceleration, min: -10, max: 10}
    delta: {unit: rad, label: steering angle, min: -0.6, max: 0.6}
  parameters:
    lr: {value: 1.4, unit: m, label: rear axle to centre of mass}
    lf: {value: 1.8, unit: m, label: front axle to centre of mass}
    cd: {value: 0.02, unit: 1/m, label: aerodynamic drag}
    cr: {value: 0.5, unit: m/s^2, label: rolling resistance}
    vc: {value: 8, unit: m/s, label: characteristic speed of understeer}
  equations: |
    dpx/dt = v*cos(phi + beta)
    dpy/dt = v*sin(phi + beta)
    dv/dt = a - cd*v*abs(v) - cr*tanh(2*v)
    dphi/dt = v/lr*sin(beta)/(1 + (v/vc)^2)
    beta = arctan(lr/(lr + lf)*tan(delta))
  x0: {px: 15, py: 30, v: 0, phi: 0}
  discretization: {method: rk4}

controller:
  type: nmpc
  horizon: 20
  path: {name: theta, start: 0, speed_min: 0.2, speed_max: 1, speed_ref: 1, speed_weight: 1}
  stage_cost:
    - {vars: [px, py], ref: ["30 - 14*cos(theta)", "30 - 16*sin(theta)"], weight: [10, 10]}
    - {vars: [a, delta], weight: [1.0e-3, 1.0e-3]}
  terminal_cost:
    - {vars: [px, py], ref: ["30 - 14*cos(theta)", "30 - 16*sin(theta)"], weight: [10, 10]}
  constraints:
    - {expr: "(px - 30)^2 + (py - 15)^2 >= 4", soft: {weight: 1000, linear_weight: 1000}}

simulation:
  steps: 300
  on_solver_failure: continue
