# more acceleration and fewer steps: both are fixed by the assignment
model:
  inputs:
    a: {unit: m/s^2, label: acceleration, min: -5, max: 5}
controller:
  horizon: 20
simulation:
  steps: 40
