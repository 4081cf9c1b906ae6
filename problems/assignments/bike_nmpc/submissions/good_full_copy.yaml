# a copy of the whole base spec with a longer horizon: fixed keys repeated as they are, are accepted
# The single-track car of the HILO-MPC paper ("Dynamic Model Module"), set-point MPC on the speed.
hilo: 1
name: bike_setpoint_copy
description: >
  Single-track (bicycle) car accelerates from rest to a speed of 2 m/s. The input bounds make the problem
  non-trivial: without them one step of a = 2/dt would reach the set point.

model:
  time: continuous
  dt: 0.05
  states:
    px:  {unit: m, label: x position}
    py:  {unit: m, label: y position}
    v:   {unit: m/s, label: speed}
    phi: {unit: rad, label: heading}
  inputs:
    a:     {unit: m/s^2, label: acceleration, min: -1, max: 1}
    delta: {unit: rad, label: steering angle, min: -0.5, max: 0.5}
  parameters:
    lr: {value: 1.4, unit: m, label: rear axle to centre of mass}
    lf: {value: 1.8, unit: m, label: front axle to centre of mass}
  # HILO-MPC's own equation strings, pasted as they are
  equations: |
    dpx/dt = v(t)*cos(phi(t) + beta)
    dpy/dt = v(t)*sin(phi(t) + beta)
    dv/dt = a(k)
    dphi/dt = v(t)/lr*sin(beta)
    beta = arctan(lr/(lr + lf)*tan(delta(k)))
  x0: {px: 0, py: 0, v: 0, phi: 0}

controller:
  type: nmpc
  horizon: 25
  stage_cost:
    - {var: v, ref: 2, weight: 10}
    # delta never enters the cost otherwise, so any steering would be optimal; a tiny weight makes the
    # solution unique (delta = 0) without moving the trajectory
    - {var: delta, weight: 1.0e-6}
  terminal_cost:
    - {var: v, ref: 2, weight: 10}

simulation:
  steps: 100
