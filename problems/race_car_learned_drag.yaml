# yaml-language-server: $schema=../schemas/hilo.schema.json
# The HILO-MPC paper's race car with a learned drag (its section "Learning the System Dynamics"): the controller's
# model is the kinematic single-track car with a network in it that is trained on data simulated from the
# truth (race_car_truth.yaml: drag, rolling resistance, understeer), with one command:
#   hilo run problems/race_car_learned_drag.yaml
# race_car_nominal.yaml runs the same controller without the network; race_car_truth.yaml the one that knows
# the drag. docs/learning.md compares the three.
# Real-time iteration runs its steps in 1.8 ms instead of IPOPT's 12 (bench/learning.py):
#   hilo run problems/race_car_learned_drag.yaml --set controller.solver.name=sqpmethod \
#     --set controller.solver.real_time_iteration=true
hilo: 1
name: race_car_learned_drag
description: NMPC on the single-track model plus a network that learned the drag and the understeer.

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
  equations: |
    dpx/dt = v*cos(phi + beta)
    dpy/dt = v*sin(phi + beta)
    dv/dt = a - drag(v, delta)[0]
    dphi/dt = v/lr*sin(beta) - drag(v, delta)[1]
    beta = arctan(lr/(lr + lf)*tan(delta))
  x0: {px: 15, py: 30, v: 0, phi: 0}
  discretization: {method: rk4}

learned:
  drag:
    type: ann
    inputs: [v, delta]
    outputs: [dv_loss, dphi_loss]     # what the single-track model gets wrong, from the truth's data
    layers: [8, 8]
    activation: tanh
    epochs: 400
    batch_size: 64
    patience: 50
    generate:
      model: plant                    # the truth, simulation.plant below
      steps: 3000                     # 300 s of driving at dt = 0.1
      excitation: {signal: steps, hold: 1.0, inputs: {a: [-3, 8], delta: [-0.6, 0.6]}}
      seed: 1
      columns:
        dv_loss: "a - dv_dt"
        dphi_loss: "v/1.4*sin(arctan(1.4/3.2*tan(delta))) - dphi_dt"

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
  plant: {file: race_car_truth.yaml}
