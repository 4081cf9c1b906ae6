# hilo grade problems/assignments/bike_nmpc/assignment.yaml problems/assignments/bike_nmpc/submissions
# The bounds were set from measured runs (docs/classroom.md#the-example-assignments): the bang-bang base tuning
# settles at 2.0 s with cost 593.5; an input weight of 1 settles at 2.6 s (cost 591.4); weight 3 at 3.4 s
# (594.1), weight 5 at 4.15 s (602.4); weight 1 with a horizon of 3 at 3.9 s (598.7).
assignment:
  name: bike_nmpc
  title: Tune an NMPC for the bike
  spec: ../../bike_setpoint.yaml
  # what a submission may set; the model, its bounds, the start and the simulation are fixed
  open: [controller.horizon, controller.stage_cost, controller.terminal_cost, controller.solver]
  limits: {cpu_s: 60, wall_s: 120, memory_mb: 2048}
  rubric:
    - {criterion: solver_failures, at_most: 0, points: 1}
    - {criterion: max_constraint_violation, at_most: 1.0e-6, points: 1}
    - criterion: settling_time
      var: v
      ref: 2
      within: 0.02
      by: 3.0
      points: 3
      message: the speed should stay within 0.02 m/s of 2 m/s from 3 s on; a heavy input weight or a short horizon makes the controller hesitate
    - criterion: quadratic_cost
      name: cost
      weights: {v: 10, a: 1}
      refs: {v: 2}
      below: 595
      points: 3
      message: the grading cost is sum 10*(v - 2)^2 + a^2 over the run, whatever your own stage cost is
    - {criterion: max_abs, name: no_overshoot, var: v, at_most: 2.02, points: 1}
    - {criterion: tracking_error, name: final_speed, var: v, ref: 2, metric: final, at_most: 1.0e-3, points: 1,
       hidden: true}
