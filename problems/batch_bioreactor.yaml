# yaml-language-server: $schema=../schemas/hilo.schema.json
# do-mpc's batch bioreactor example (fed-batch penicillin production, do-mpc/examples/batch_reactor, do-mpc
# 5.1.2), nominal: the yield Y_x and the feed's substrate S_in at their true values 0.5 and 200.
# Facts and where they were read: bench/peers/batch_dompc.py's docstring; the peer run: that module.
#   hilo run problems/batch_bioreactor.yaml
hilo: 1
name: batch_bioreactor
description: >
  A fed batch: the feed flow brings substrate S_s to the biomass X_s, which makes the product P_s. The
  controller maximizes P_s over its horizon, with the biomass capped at 3.7 g/l and smooth feed changes.

model:
  time: continuous
  time_unit: h
  dt: 1.0
  states:
    X_s: {unit: g/l, label: biomass, min: 0, max: 3.7}
    S_s: {unit: g/l, label: substrate, min: -0.01}
    P_s: {unit: g/l, label: product (penicillin), min: 0, max: 3.0}
    V_s: {unit: m^3, label: volume, min: 0}
  inputs:
    inp: {unit: m^3/h, label: feed flow, min: 0, max: 0.2}
  parameters:
    mu_m: {value: 0.02, unit: 1/h, label: largest growth rate}
    K_m: {value: 0.05, unit: g/l, label: saturation constant}
    K_i: {value: 5.0, unit: g/l, label: inhibition constant}
    v_par: {value: 0.004, unit: 1/h, label: specific production rate}
    Y_p: {value: 1.2, label: yield of product on substrate}
    Y_x: {value: 0.5, label: yield of biomass on substrate (uncertain in do-mpc's example)}
    S_in: {value: 200.0, unit: g/l, label: substrate in the feed (uncertain in do-mpc's example)}
  equations: |
    mu_S = mu_m*S_s/(K_m + S_s + S_s^2/K_i)
    dX_s/dt = mu_S*X_s - inp/V_s*X_s
    dS_s/dt = -mu_S*X_s/Y_x - v_par*X_s/Y_p + inp/V_s*(S_in - S_s)
    dP_s/dt = v_par*X_s - inp/V_s*P_s
    dV_s/dt = inp
  x0: {X_s: 1.0, S_s: 0.5, P_s: 0.0, V_s: 120.0}
  # do-mpc's: Radau collocation of degree 2, two finite elements per step
  discretization: {method: collocation, scheme: radau, degree: 2, substeps: 2}

controller:
  type: nmpc
  # do-mpc's 20. hilo's state bounds hold at the nodes only, do-mpc's at the collocation points too: at horizons
  # 40 and 80 hilo's plan reaches X_s <= 3.7 with substrate still left to grow on, and at step 80 the plant's
  # mismatch to the model puts X_s past the bound (by 5e-6) whatever the feed; the hard bound is then infeasible
  # (written as a soft constraint, weight and linear_weight 1000, it runs through at 40 and 80: X_s <= 3.70001)
  horizon: 20
  # do-mpc's lterm = mterm = -P_s: the most product along the horizon
  stage_cost:
    - {expr: "-P_s"}
  terminal_cost:
    - {expr: "-P_s"}
  # set_rterm(inp=1.0), on the unscaled input (the example sets no scaling); model.u0 is 0, do-mpc's default
  rate_cost:
    - {var: inp, weight: 1.0}

simulation:
  steps: 100
