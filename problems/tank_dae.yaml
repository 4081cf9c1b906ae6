# yaml-language-server: $schema=../schemas/hilo.schema.json
# A semi-explicit index-1 DAE: the outflow of a tank is an algebraic variable (Torricelli's law).
hilo: 1
name: tank_dae
description: >
  Fill a tank from 0.5 m to 2 m. The outflow q_out = k*sqrt(h) is an algebraic variable, the fill rate
  q_in - q_out is limited by a path constraint, and the inflow tracks its steady-state value k*sqrt(h_ref),
  so at rest the level sits exactly at the reference.

model:
  time: continuous
  dt: 1.0
  states:
    h: {unit: m, label: level, min: 0, max: 2.05}
  algebraic:
    q_out: {unit: m^3/s, label: outflow}
  inputs:
    q_in: {unit: m^3/s, label: inflow, min: 0, max: 0.5}
  parameters:
    area: {value: 1.0, unit: m^2, label: cross-section}
    k: {value: 0.2, unit: m^2.5/s, label: outflow coefficient}
    h_ref: {value: 2.0, unit: m, label: level set point}
  equations: |
    dh/dt = (q_in - q_out)/area
    0 = q_out - k*sqrt(h)
  outputs:
    fill_rate: {expr: "(q_in - q_out)/area", unit: m/s, label: fill rate}
  x0: {h: 0.5}
  z0: {q_out: 0.14}

controller:
  type: nmpc
  horizon: 20
  stage_cost:
    - {var: h, ref: h_ref, weight: 10}
    - {var: q_in, ref: "k*sqrt(h_ref)", weight: 1}
  terminal_cost:
    - {var: h, ref: h_ref, weight: 10}
  constraints:
    - "fill_rate <= 0.25"

simulation:
  steps: 40
