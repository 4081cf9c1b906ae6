# yaml-language-server: $schema=../schemas/hilo.schema.json
# HILO-MPC's robot example: a unicycle tracks a reference that Gaussian processes learned over time from a
# recording of another robot (data/robot_leader.csv: robot_leader.yaml's trajectory, 30 s at dt = 0.01, of
# which every 50th sample is used). One GP per coordinate: a periodic kernel for the positions, periodic
# plus linear for the heading, whose turn rate 0.5 + sin t makes it grow by pi every 2 pi seconds.
#   hilo run problems/robot_gp_reference.yaml
hilo: 1
name: robot_gp_reference
description: A unicycle follows a reference learned by Gaussian processes from a recorded trajectory.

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
  reference:
    type: gp
    inputs: [t]
    outputs: [x1, x2, x3]
    data: {file: data/robot_leader.csv, every: 50}
    kernel:
      x1: "constant * periodic(period=10, period_min=5, period_max=20) + white"
      x2: "constant * periodic(period=10, period_min=5, period_max=20) + white"
      x3: "constant * periodic(period=10, period_min=1, period_max=30) + linear + white"
    restarts: 20

controller:
  type: nmpc
  horizon: 50
  stage_cost:
    - {vars: [x1, x2, x3], ref: ["reference(t)[0]", "reference(t)[1]", "reference(t)[2]"], weight: [10, 10, 10]}
    - {vars: [u1, u2], weight: [1.0e-3, 1.0e-3]}
  terminal_cost:
    - {vars: [x1, x2, x3], ref: ["reference(t)[0]", "reference(t)[1]", "reference(t)[2]"], weight: [10, 10, 10]}

simulation:
  steps: 2000
