# yaml-language-server: $schema=../schemas/hilo.schema.json
# A minimum-time problem: the sampling intervals are decision variables and the cost is their sum.
hilo: 1
name: min_time_double_integrator
description: >
  Move a mass 2 m to rest at the origin as fast as possible with |u| <= 0.5 m/s^2. The optimum is bang-bang
  with a switch half way, T = 2*sqrt(2/0.5) = 4 s; the controller finds it by optimizing the 20 intervals of
  its horizon, and the closed loop runs each step for the first optimized interval. With a fixed number of
  intervals the closed loop approaches the origin ever more finely (each step covers 1/20 of the remaining
  time); at every step the elapsed time plus the predicted horizon_time stays 4 s.

model:
  time: continuous
  dt: 0.2
  states:
    pos: {unit: m, label: position}
    vel: {unit: m/s, label: velocity}
  inputs:
    u: {unit: m/s^2, label: acceleration, min: -0.5, max: 0.5}
  equations: |
    dpos/dt = vel
    dvel/dt = u
  x0: {pos: 2, vel: 0}
  discretization: {method: rk4}

controller:
  type: nmpc
  horizon: 20
  free_dt: {min: 0.0001, max: 1.0}
  stage_cost:
    # the total time, plus a small term that makes the optimal intervals unique (equal where they can be):
    # bang-bang with equal intervals reaches the origin in the minimum time, so it does not move the optimum
    - {expr: "dt + 0.05*dt^2"}
  terminal_constraints:
    - "pos == 0"
    - "vel == 0"

simulation:
  steps: 40
