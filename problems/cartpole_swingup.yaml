# yaml-language-server: $schema=../schemas/hilo.schema.json
# Cart-pole swing-up by NMPC: the standard benchmark of nonlinear MPC (the pendulum of lqr_cartpole.yaml).
# The same OCP is solved by do-mpc and rockit (IPOPT and FATROP) in bench/peers/cartpole.py.
#   hilo run problems/cartpole_swingup.yaml
hilo: 1
name: cartpole_swingup
description: >
  A pendulum hangs at rest below a cart. With the force on the cart bounded by 10 N (saturated for most of
  the swing) and the cart kept within 1.5 m of the centre, the controller swings it back once, then up to
  upright (theta = pi), and balances it there with the cart back at the centre.

model:
  time: continuous
  dt: 0.05
  states:
    p:      {unit: m, label: cart position, min: -1.5, max: 1.5}
    theta:  {unit: rad, label: pendulum angle (0 hangs down)}
    dp:     {unit: m/s, label: cart speed}
    dtheta: {unit: rad/s, label: pendulum rate}
  inputs:
    F: {unit: N, label: force on the cart, min: -10, max: 10}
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
  x0: {p: 0, theta: 0, dp: 0, dtheta: 0}
  # one explicit RK4 step per interval: the same discrete model in every tool of the benchmark
  discretization: {method: rk4}

controller:
  type: nmpc
  horizon: 50
  stage_cost:
    - {vars: [p, theta, dp, dtheta], ref: [0, 3.141592653589793, 0, 0], weight: [10, 10, 0.1, 0.1]}
    - {var: F, weight: 0.01}
  terminal_cost:
    - {vars: [p, theta, dp, dtheta], ref: [0, 3.141592653589793, 0, 0], weight: [100, 100, 10, 10]}

simulation:
  steps: 80
