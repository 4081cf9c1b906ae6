# yaml-language-server: $schema=../schemas/hilo.schema.json
# PID on a first-order plus dead time plant, K e^(-0.3 s)/(2 s + 1), sampled exactly at dt = 0.1 s:
# the dead time is a chain of three delayed copies of the input.
hilo: 1
name: pid_fopdt
description: >
  A PI controller with anti-windup brings the output of a first-order plus dead time plant (gain 2, time
  constant 2 s, dead time 0.3 s) to the set point 1 with zero steady-state error; the input is limited to
  [0, 1.5], so the loop saturates at first.

model:
  time: discrete
  dt: 0.1
  states:
    y:  {label: plant output}
    d1: {label: input delayed 0.1 s}
    d2: {label: input delayed 0.2 s}
    d3: {label: input delayed 0.3 s}
  inputs:
    u: {label: plant input, min: 0, max: 1.5}
  parameters:
    K: {value: 2.0, label: plant gain}
    tau: {value: 2.0, unit: s, label: time constant}
  equations: |
    a = exp(-0.1/tau)
    y(k+1) = a*y + K*(1 - a)*d3
    d3(k+1) = d2
    d2(k+1) = d1
    d1(k+1) = u

controller:
  type: pid
  measure: y
  input: u
  setpoint: 1
  kp: 0.8
  ki: 0.5
  anti_windup: clamping

simulation:
  steps: 300
