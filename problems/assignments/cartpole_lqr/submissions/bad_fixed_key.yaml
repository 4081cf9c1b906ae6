# a lighter pendulum and a shorter run would make it easier: both are fixed
model:
  parameters:
    m: 0.1
controller:
  Q: [10, 10, 1, 1]
  R: 1
simulation:
  steps: 100
