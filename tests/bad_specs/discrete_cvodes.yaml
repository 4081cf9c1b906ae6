hilo: 1
name: bad
model:
  time: discrete
  dt: 0.1
  states: {x: {}}
  equations: 'x(k+1) = 0.5*x'
simulation: {integrator: cvodes}
