hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}}
  equations: 'dx/dt = -x'
controller:
  type: lqr
  Q: 1
