hilo: 1
name: bad
model:
  time: discrete
  dt: 0.1
  states: {x: {}, v: {}}
  inputs: {a: {}}
  linear:
    A: [[1, 0.1], [0]]
    B: [[0], [0.1]]
