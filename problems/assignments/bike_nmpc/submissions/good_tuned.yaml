# the grading cost as the stage cost, and a little steering weight to keep delta at 0
controller:
  horizon: 20
  stage_cost:
    - {var: v, ref: 2, weight: 10}
    - {var: a, weight: 1}
    - {var: delta, weight: 1.0e-6}
  terminal_cost:
    - {var: v, ref: 2, weight: 10}
