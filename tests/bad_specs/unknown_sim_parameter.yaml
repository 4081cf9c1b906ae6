hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}}
  parameters: {lam: 0.4}
  equations: 'dx/dt = -lam*x'
simulation:
  parameters: {lamda: 0.5}
