# the same balance between Q and R at ten times the scale of both, written as a diagonal matrix
controller:
  Q: [[100, 0, 0, 0], [0, 100, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
  R: 10
