hilo: 1
name: bad
model:
  time: discrete
  dt: 0.1
  states: {x: {}}
  inputs: {u: {}}
  linear: {A: 1, B: 1}
controller: {type: lqr, Q: 'eye(1000000)'}
