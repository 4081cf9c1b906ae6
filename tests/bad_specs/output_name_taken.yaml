hilo: 1
name: bad
model:
  time: discrete
  dt: 0.1
  states: {y1: {}, v: {}}
  inputs: {u: {}}
  linear: {A: [[1, 0.1], [0, 1]], B: [[0], [0.1]], C: [[1, 0]]}
