hilo: 1
name: bad
model:
  time: discrete
  dt: 0.1
  states: {x: {}, v: {}}
  inputs: {a: {}}
  linear:
    A: {file: no_such_matrix.csv}
    B: [[0], [0.1]]
