# yaml-language-server: $schema=../schemas/hilo.schema.json
# Rawlings and Mayne's gas-phase reaction A <-> B + C, 2B <-> C in a batch reactor, observed only through its
# pressure RT (cA + cB + cC): moving horizon estimation from a guess far off, (1, 0, 4) for the truth
# (0.5, 0.05, 0), with the concentrations kept >= 0. The weights are HILO-MPC's (its example of the book's
# problem): arrival 1/0.5^2, measurement 1/0.25^2, process noise 1/0.001^2; the plant is noise-free, as there.
# problems/mhe_reaction_ekf.yaml runs an extended Kalman filter on the same data.
#   hilo run problems/mhe_reaction.yaml
hilo: 1
name: mhe_reaction
description: MHE of a reversible gas-phase reaction from its pressure, concentrations bounded at zero.

model:
  dt: 0.25
  states:
    cA: {unit: mol/L, label: concentration of A}
    cB: {unit: mol/L, label: concentration of B}
    cC: {unit: mol/L, label: concentration of C}
  parameters:
    k1: {value: 0.5}
    km1: {value: 0.05}
    k2: {value: 0.2}
    km2: {value: 0.01}
    RT: {value: 32.84, unit: L atm/mol}
  equations: |
    r1 = k1*cA - km1*cB*cC
    r2 = k2*cB^2 - km2*cC
    dcA/dt = -r1
    dcB/dt = r1 - 2*r2
    dcC/dt = r1 + r2
  outputs:
    pressure: {expr: "RT*(cA + cB + cC)", unit: atm}
  x0: {cA: 0.5, cB: 0.05, cC: 0}
  discretization: {method: rk4, substeps: 2}

estimator:
  type: mhe
  horizon: 20
  x0: {cA: 1, cB: 0, cC: 4}
  P0: 0.25          # arrival weight 1/0.5^2
  R: 0.0625         # measurement weight 1/0.25^2
  Q: 1.0e-6         # process-noise weight 1/0.001^2
  arrival: fixed
  bounds: {cA: {min: 0}, cB: {min: 0}, cC: {min: 0}}

simulation:
  steps: 120
