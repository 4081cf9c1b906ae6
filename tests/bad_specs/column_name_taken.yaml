hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}, ref_x: {}}
  inputs: {u: {}}
  equations: |
    dx/dt = u
    dref_x/dt = x
