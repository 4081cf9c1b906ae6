# unit weights: within the force limit, but slow
controller:
  Q: [1, 1, 1, 1]
  R: 1
