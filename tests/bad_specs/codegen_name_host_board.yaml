hilo: 1
name: bad
model:
  time: discrete
  dt: 0.1
  states: {x: {}}
  inputs: {u: {min: -1, max: 1}}
  linear: {A: 0.9, B: 0.1}
controller: {type: lmpc}
codegen: {name: host_board}
