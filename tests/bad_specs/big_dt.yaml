hilo: 1
name: bad
model:
  dt: 1e308
  states: {x: {}}
  inputs: {u: {}}
  equations: 'dx/dt = u'
