hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}}
  inputs: {u: {}}
  equations: 'dx/dt = u'
controller:
  type: nmpc
  stage_cost: [{vars: [], weight: 1}]
