hilo: 1
name: bad
model:
  dt: 1.0
  states: {h: {}}
  algebraic: {q: {}}
  inputs: {u: {}}
  equations: |
    dh/dt = u - q
    0 = q - 0.2*sqrt(h)
  x0: {h: 1}
simulation:
  steps: 3
  integrator: cvodes
