hilo: 1
name: bad
model:
  time: discrete
  dt: 0.1
  states: {x: {}, v: {}}
  inputs: {a: {min: -1, max: 1}}
  linear: {A: [[1, 0.1], [0, 1]], B: [[0.005], [0.1]]}
controller:
  type: lmpc
  Q: [1, 0.1]
  solver: {name: daqp, options: {daqp: {eps_prox: 1e-6}}}
