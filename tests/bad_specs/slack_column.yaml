hilo: 1
name: bad
model:
  dt: 0.1
  states: {x: {}}
  inputs: {max_slack: {}}
  equations: 'dx/dt = max_slack'
