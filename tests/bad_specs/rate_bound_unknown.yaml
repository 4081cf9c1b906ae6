hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}, v: {}}
  inputs: {a: {min: -1, max: 1}}
  equations: |
    dx/dt = v
    dv/dt = a
controller:
  type: nmpc
  stage_cost: [{var: x}]
  rate_bounds:
    - {var: b, max: 0.1}
