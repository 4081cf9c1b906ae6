# the base's state weights with a force weight ten times larger: within 15 N, upright by 3.6 s
controller:
  Q: [10, 10, 1, 1]
  R: 1
