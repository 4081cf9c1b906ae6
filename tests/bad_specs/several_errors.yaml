hilo: 1
name: bad
model:
  dt: fast
  states: {x: {unit: 3}}
  equations: 'dx/dt = -x'
  x00: {x: 1}
simulation: {steps: 0}
