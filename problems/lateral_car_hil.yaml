# yaml-language-server: $schema=../schemas/hilo.schema.json
# The embedded example of the HILO-MPC paper: a 1:43 RC car (Liniger et al. 2015) at constant speed, its
# lateral dynamics linearized and sampled exactly at 15 ms, under linear MPC.
hilo: 1
name: lateral_car_hil
description: >
  Lateral single-track car at vx = 1.5 m/s, small-angle and zero-sideslip simplification, state
  [p_y, psi, omega], input delta. hilo linearizes the equations (they are linear already) and samples them
  with a zero-order hold at dt = 0.015 s. MPC with N = 20, Q = diag(10, 1, 0.01), R = 1, P from the discrete
  Riccati equation, |delta| <= 0.1 and |psi| <= 0.1 on the predicted states, from x0 = [0.3, 0, 0].

model:
  time: continuous
  dt: 0.015
  states:
    p_y:   {unit: m, label: lateral position}
    psi:   {unit: rad, label: heading, min: -0.1, max: 0.1}
    omega: {unit: rad/s, label: yaw rate}
  inputs:
    delta: {unit: rad, label: steering angle, min: -0.1, max: 0.1}
  parameters:
    vx: {value: 1.5, unit: m/s, label: longitudinal speed}
    Iz: {value: 27.8e-6, unit: kg m^2, label: yaw inertia}
    lf: {value: 0.029, unit: m, label: centre of mass to front axle}
    lr: {value: 0.033, unit: m, label: centre of mass to rear axle}
    Cf: {value: 0.5942, unit: N/rad, label: front cornering stiffness}
    Cr: {value: 0.7462, unit: N/rad, label: rear cornering stiffness}
  equations: |
    Fyf = Cf*(delta - lf*omega/vx)
    Fyr = Cr*lr*omega/vx
    dp_y/dt = vx*psi
    dpsi/dt = omega
    domega/dt = (lf*Fyf - lr*Fyr)/Iz
  x0: {p_y: 0.3, psi: 0, omega: 0}

controller:
  type: lmpc
  horizon: 20
  Q: [10, 1, 0.01]
  R: 1
  P: dare

simulation:
  steps: 200
