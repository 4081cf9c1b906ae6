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
  stage_cost: [{var: x, ref: 1}]
  solver:
    name: ipopt
    options: {max_itr: 50}
