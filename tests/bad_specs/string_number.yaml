hilo: 1
name: bad
model:
  dt: "0.05"
  states: {x: {}}
  equations: 'dx/dt = -x'
