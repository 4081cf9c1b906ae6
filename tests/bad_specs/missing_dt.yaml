hilo: 1
name: bad
model:
  states: {x: {}}
  equations: 'dx/dt = -x'
