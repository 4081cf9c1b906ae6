# the cart-pole has four states: Q needs four weights
controller:
  Q: [10, 10, 1]
  R: 1
