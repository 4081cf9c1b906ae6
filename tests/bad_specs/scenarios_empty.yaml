hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}, v: {}}
  inputs: {a: {min: -1, max: 1}}
  parameters: {k: 1.0}
  equations: |
    dx/dt = v
    dv/dt = k*a
controller:
  type: nmpc
  stage_cost: [{var: x}]
  scenarios:
    parameters: {}
