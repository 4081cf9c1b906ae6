# the grading cost, but a horizon of 3 steps (0.15 s) sees too little of the way to 2 m/s
controller:
  horizon: 3
  stage_cost:
    - {var: v, ref: 2, weight: 10}
    - {var: a, weight: 1}
    - {var: delta, weight: 1.0e-6}
  terminal_cost:
    - {var: v, ref: 2, weight: 10}
