# a heavy input weight: smooth, but slow to reach 2 m/s
controller:
  horizon: 20
  stage_cost:
    - {var: v, ref: 2, weight: 10}
    - {var: a, weight: 3}
    - {var: delta, weight: 1.0e-6}
  terminal_cost:
    - {var: v, ref: 2, weight: 10}
