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
  path: {name: t, speed_min: 0.1}
  stage_cost: [{var: x, ref: sin(t)}]
