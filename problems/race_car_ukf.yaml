# yaml-language-server: $schema=../schemas/hilo.schema.json
# The HILO-MPC paper's race car (its section "Learning the System Dynamics") with the paper's unscented Kalman
# filter: race_car_learned_drag.yaml (NMPC on the single-track model plus a network that learned the drag, on
# the truth race_car_truth.yaml, round a soft obstacle), but the controller no longer sees the true state.
# All four states are measured (position, speed and heading, as in the paper) with seeded Gaussian noise of
# a real RTK-GNSS/INS sensor: 1 cm, 0.01 m/s, 0.01 rad (0.6 deg). The UKF (alpha 1, beta 0, kappa 1, the
# paper's guess x0 and P0) assumes exactly that noise (R = 1e-4 = 0.01^2), and the NMPC acts on its estimate.
# It keeps a 5 cm safety margin round the obstacle for the estimate's error. docs/estimation.md has the numbers.
#   hilo run problems/race_car_ukf.yaml
hilo: 1
name: race_car_ukf
description: The race car with a learned drag, driven on the UKF's estimate from noisy position, speed and heading.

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
    ox: {value: 30, unit: m, label: obstacle centre x}
    oy: {value: 15, unit: m, label: obstacle centre y}
    r_obs: {value: 2, unit: m, label: obstacle radius}
    margin: {value: 0.05, unit: m, label: safety margin for the estimate's error (its largest is 3.2 cm over 5 seeds)}
  equations: |
    dpx/dt = v*cos(phi + beta)
    dpy/dt = v*sin(phi + beta)
    dv/dt = a - drag(v, delta)[0]
    dphi/dt = v/lr*sin(beta) - drag(v, delta)[1]
    beta = arctan(lr/(lr + lf)*tan(delta))
  outputs:                            # what the sensors give: every state, as in HILO-MPC's example
    y_px:  {expr: px, unit: m, label: measured x position}
    y_py:  {expr: py, unit: m, label: measured y position}
    y_v:   {expr: v, unit: m/s, label: measured speed}
    y_phi: {expr: phi, unit: rad, label: measured heading}
  x0: {px: 15, py: 30, v: 0, phi: 0}
  discretization: {method: rk4}

learned:                              # race_car_learned_drag.yaml's network, trained on the same generated data
  drag:
    type: ann
    inputs: [v, delta]
    outputs: [dv_loss, dphi_loss]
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

estimator:
  type: ukf
  alpha: 1                            # the paper's sigma points (Julier's)
  beta: 0
  kappa: 1
  measurements: [y_px, y_py, y_v, y_phi]
  # x0: the guess is the plant's x0 (model.x0), as in the paper
  P0: [0.01, 0.01, 0.02, 0.01]        # px, py, v, phi: the paper's P0
  Q: [1.0e-7, 1.0e-7, 1.0e-5, 1.0e-6] # the plant has no process noise: this covers the learned model's one-step
                                      # error on the truth (RMS 1.8e-4 m, 1.7e-3 m/s, 6.4e-4 rad), about 2x in std
  R: 1.0e-4                           # the paper's R, here equal to the injected noise's variance (0.01^2)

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
    - {expr: "(px - ox)^2 + (py - oy)^2 >= (r_obs + margin)^2", soft: {weight: 1000, linear_weight: 1000}}

simulation:
  steps: 300
  on_solver_failure: continue
  plant: {file: race_car_truth.yaml}
  noise: {measurement: {y_px: 0.01, y_py: 0.01, y_v: 0.01, y_phi: 0.01}, seed: 0}   # standard deviations
