hilo: 1
name: bad
base: &base {min: -1, max: 1}
model:
  dt: 0.1
  states: {x: {<<: *base}}
  equations: 'dx/dt = -x'
