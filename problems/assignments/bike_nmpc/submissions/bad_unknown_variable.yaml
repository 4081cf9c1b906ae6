# 'speed' is no variable of the model (it is v)
controller:
  stage_cost:
    - {var: speed, ref: 2, weight: 10}
