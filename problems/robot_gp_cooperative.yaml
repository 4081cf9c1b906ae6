# yaml-language-server: $schema=../schemas/hilo.schema.json
# The paper's cooperative variant of the robot example: a leader robot (robot_leader.yaml) drives the
# reference, which the follower does not know; the follower learns it from the leader's positions and
# heading as its sensors record them: the leader is simulated for 30 s, every 50th sample kept, with noise
# of standard deviation 1 cm (positions) and 0.01 rad (heading). The white kernels fit that noise.
#   hilo run problems/robot_gp_cooperative.yaml
hilo: 1
name: robot_gp_cooperative
description: A follower robot tracks a leader whose path it learned with Gaussian processes from noisy measurements.

model:
  dt: 0.01
  states:
    x1: {unit: m, label: x position}
    x2: {unit: m, label: y position}
    x3: {unit: rad, label: heading}
  inputs:
    u1: {unit: m/s, label: speed}
    u2: {unit: rad/s, label: turn rate}
  equations: |
    dx1/dt = u1*cos(x3)
    dx2/dt = u1*sin(x3)
    dx3/dt = u2
  x0: {x1: 1, x2: 1, x3: 0}
  discretization: {method: rk4}

learned:
  leader:
    type: gp
    inputs: [t]
    outputs: [x1, x2, x3]
    generate:
      model: robot_leader.yaml
      steps: 3001
      every: 50
      noise: {x1: 0.01, x2: 0.01, x3: 0.01}
      seed: 3
    kernel:
      x1: "constant * periodic(period=10, period_min=5, period_max=20) + white"
      x2: "constant * periodic(period=10, period_min=5, period_max=20) + white"
      x3: "constant * periodic(period=10, period_min=1, period_max=30) + linear + white"
    restarts: 20

controller:
  type: nmpc
  horizon: 50
  stage_cost:
    - {vars: [x1, x2, x3], ref: ["leader(t)[0]", "leader(t)[1]", "leader(t)[2]"], weight: [10, 10, 10]}
    - {vars: [u1, u2], weight: [1.0e-3, 1.0e-3]}
  terminal_cost:
    - {vars: [x1, x2, x3], ref: ["leader(t)[0]", "leader(t)[1]", "leader(t)[2]"], weight: [10, 10, 10]}

simulation:
  steps: 2000
