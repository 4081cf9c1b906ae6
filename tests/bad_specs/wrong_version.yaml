hilo: 2
name: bad
model:
  dt: 0.1
  states: {x: {}}
  equations: 'dx/dt = -x'
