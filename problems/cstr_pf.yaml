# yaml-language-server: $schema=../schemas/hilo.schema.json
# HILO-MPC's estimator example on the Schaffner-Zeitz CSTR: an exothermic reaction whose concentration x1 is
# not measured, only the temperature x2 (noise variance 1e-4). The particle filter (50 particles, HILO-MPC's
# settings) starts from the guess (0.4, 0.1) (the truth starts at (0.5, 0)) and has to find x1 from x2 alone.
# No controller: the input is held at -0.002.
#   hilo run problems/cstr_pf.yaml
hilo: 1
name: cstr_pf
description: The particle filter (50 particles) estimates the unmeasured concentration of a CSTR from its noisy temperature.

model:
  dt: 0.1
  states:
    x1: {label: concentration (dimensionless)}
    x2: {label: temperature (dimensionless)}
  inputs:
    u: {label: cooling}
  parameters:
    a1: {value: 0.2674}
    a2: {value: 1.815}
    b1: {value: 1.05e14}
    b2: {value: 4.92e13}
    g: {value: 1.5476}
    E: {value: 34.2583}
  equations: |
    dx1/dt = -a1*x1 + b1*exp(-E/(1 + x2))*(1 - x1)
    dx2/dt = -a2*x2 + b2*exp(-E/(1 + x2))*(1 - x1) + g*u
  outputs:
    y: {expr: x2, label: measured temperature}
  x0: {x1: 0.5, x2: 0}
  discretization: {method: rk4}

estimator:
  type: pf
  x0: {x1: 0.4, x2: 0.1}
  P0: [0.005, 0.005]
  Q: [1.0e-4, 1.0e-7]   # the particles' process noise (HILO-MPC's; the plant has none)
  R: 1.0e-4
  particles: 50

simulation:
  steps: 200
  inputs: {u: -0.002}
  noise: {measurement: {y: 0.01}, seed: 0}
