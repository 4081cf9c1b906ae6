# yaml-language-server: $schema=../schemas/hilo.schema.json
# The leader of HILO-MPC's robot example: a unicycle driven by the known inputs u1 = 2 + 0.1 sin t (speed)
# and u2 = 0.5 + sin t (turn rate) for 30 s. It has no controller: `hilo run problems/robot_leader.yaml`
# simulates it, and its trajectory.csv is the recording that robot_gp_reference.yaml learns its reference
# from (data/robot_leader.csv). robot_gp_cooperative.yaml simulates it itself and learns from the leader's
# measured positions.
hilo: 1
name: robot_leader
description: A unicycle on a fixed input schedule, the reference the follower robots learn.

model:
  dt: 0.01
  states:
    x1: {unit: m, label: x position}
    x2: {unit: m, label: y position}
    x3: {unit: rad, label: heading}
  equations: |
    dx1/dt = u1*cos(x3)
    dx2/dt = u1*sin(x3)
    dx3/dt = u2
    u1 = 2 + 0.1*sin(t)
    u2 = 0.5 + sin(t)
  x0: {x1: 1, x2: 1, x3: 0}
  discretization: {method: rk4}

simulation:
  steps: 3000
