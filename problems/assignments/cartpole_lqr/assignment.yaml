# hilo grade problems/assignments/cartpole_lqr/assignment.yaml problems/assignments/cartpole_lqr/submissions
# The bounds were set from measured runs (docs/classroom.md#the-example-assignments): the base weights
# (Q = [10, 10, 1, 1], R = 0.1) are upright by 2.72 s and centred by 2.12 s but need 20.6 N; R = 1 needs 12.2 N,
# upright by 3.62 s, centred by 4.26 s, cost 719.3, |p| up to 0.98 m; R = 10 is never within 0.01 rad by 5 s;
# Q = [1, 1, 1, 1], R = 1 is upright only at 4.94 s and goes 1.19 m off centre.
assignment:
  name: cartpole_lqr
  title: Design an LQR for the cart-pole
  spec: ../../lqr_cartpole.yaml
  open: [controller.Q, controller.R]
  limits: {cpu_s: 30, wall_s: 60, memory_mb: 2048}
  rubric:
    - criterion: max_abs
      name: force
      var: F
      at_most: 15
      points: 2
      message: the motor gives at most 15 N; weigh the force more (R) or the states less (Q)
    - {criterion: settling_time, name: upright, var: theta, ref: 3.141592653589793, within: 0.01, by: 4.0, points: 3}
    - {criterion: settling_time, name: centred, var: p, ref: 0, within: 0.02, by: 4.5, points: 2}
    - criterion: quadratic_cost
      name: cost
      weights: {p: 10, theta: 10, dp: 1, dtheta: 1, F: 0.1}
      refs: {theta: 3.141592653589793}
      below: 800
      points: 2
    - {criterion: max_abs, name: on_the_track, var: p, at_most: 1.0, points: 1, hidden: true}
