# yaml-language-server: $schema=../schemas/hilo.schema.json
# The HILO-MPC paper's learned MPC (its spring-damper example): an NMPC teacher (horizon 15, set point x0 = 1
# with u = 2 at rest, terminal weight from the discrete Riccati equation) is run once from (12.5, 0) for 10 s
# (666 samples); a 3 x 10 ReLU network learns its law u(x0, x1) and then controls the spring-damper from
# (10, 0) for 666 steps, compared with the teacher from the same start.
#   hilo run problems/smd_learned_mpc.yaml
hilo: 1
name: smd_learned_mpc_random
description: The spring-damper's NMPC law learned from 60 closed loops from random starts in a box.

model:
  dt: 0.015
  states:
    x0: {label: position}
    x1: {label: velocity}
  inputs:
    u: {label: force, min: -20, max: 15}
  equations: |
    dx0/dt = x1
    dx1/dt = u - 2*x0 - 0.8*x1
  x0: {x0: 10, x1: 0}
  discretization: {method: rk4}

learned:
  law:
    type: ann
    inputs: [x0, x1]
    outputs: [u]
    layers: [10, 10, 10]
    activation: relu
    optimizer: lbfgs
    batch_size: null
    scaling: minmax
    epochs: 2000
    patience: 100
    restarts: 4
    teacher:
      controller:
        type: nmpc
        horizon: 15
        stage_cost:
          - {vars: [x0, x1], ref: [1, 0], weight: [100, 100]}
          - {var: u, ref: 2, weight: 10}
        terminal_cost:
          - {vars: [x0, x1], ref: [1, 0], weight: dare}   # HILO-MPC's P: [[8358.1, 1161.7], [1161.7, 2022.9]]
      samples: {random: 60, box: {x0: [-5, 15], x1: [-10, 10]}, steps: 200, seed: 1}

controller:
  type: learned
  law: law
  compare: true

simulation:
  steps: 666
