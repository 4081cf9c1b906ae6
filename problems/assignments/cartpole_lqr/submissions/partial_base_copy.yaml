# the whole base spec, weights unchanged: fast enough, but over the force limit
# LQR on a nonlinear model: hilo linearizes the cart-pole about its upright equilibrium, samples it with a
# zero-order hold and solves the discrete Riccati equation; the nonlinear plant runs the loop.
hilo: 1
name: lqr_cartpole_copy
description: >
  A pendulum on a cart starts 0.3 rad from upright and 0.5 m off centre; u = -K (x - x_ref) with K from the
  discrete algebraic Riccati equation of the linearization at x_ref (theta = pi is upright) balances it and
  brings the cart back.

model:
  time: continuous
  dt: 0.02
  states:
    p:     {unit: m, label: cart position}
    theta: {unit: rad, label: pendulum angle (0 hangs down)}
    dp:    {unit: m/s, label: cart speed}
    dtheta: {unit: rad/s, label: pendulum rate}
  inputs:
    F: {unit: N, label: force on the cart}
  parameters:
    M: {value: 1.0, unit: kg, label: cart mass}
    m: {value: 0.2, unit: kg, label: pendulum mass}
    l: {value: 0.5, unit: m, label: pendulum length}
    g: {value: 9.81, unit: m/s^2}
  equations: |
    den = M + m*sin(theta)^2
    dp/dt = dp
    dtheta/dt = dtheta
    ddp/dt = (F + m*sin(theta)*(l*dtheta^2 + g*cos(theta)))/den
    ddtheta/dt = (-F*cos(theta) - m*l*dtheta^2*cos(theta)*sin(theta) - (M + m)*g*sin(theta))/(l*den)
  x0: {p: 0.5, theta: 2.8415926535897933, dp: 0, dtheta: 0}

controller:
  type: lqr
  Q: [10, 10, 1, 1]
  R: 0.1
  x_ref: {theta: 3.141592653589793}

simulation:
  steps: 250
