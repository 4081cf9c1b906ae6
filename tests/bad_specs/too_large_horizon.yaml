hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}, v: {}}
  inputs: {u: {}}
  equations: |
    dx/dt = v
    dv/dt = u
controller: {type: nmpc, horizon: 10000, stage_cost: [{var: x}]}
