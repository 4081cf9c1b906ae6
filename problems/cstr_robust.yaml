# yaml-language-server: $schema=../schemas/hilo.schema.json
# do-mpc's CSTR example (Klatt and Engell's van de Vusse reactor, do-mpc/examples/CSTR, do-mpc 5.1.2): multi-stage
# robust NMPC over the 9 combinations of the uncertain alpha and beta, robust horizon 1.
# Facts and where they were read: bench/peers/cstr_dompc.py's docstring; the peer run: that module.
#   hilo run problems/cstr_robust.yaml
hilo: 1
name: cstr_robust
description: >
  The same reactor under multi-stage robust NMPC: the controller does not know alpha and beta, plans
  one first input for all 9 combinations of their values and keeps the reactor temperature below 140 degC
  in every scenario, so the plant (alpha = beta = 1) stays clear of the limit.

model:
  time: continuous
  time_unit: h
  dt: 0.005
  states:
    C_a: {unit: mol/l, label: concentration of A, min: 0.1, max: 2}
    C_b: {unit: mol/l, label: concentration of B (the product), min: 0.1, max: 2}
    T_R: {unit: degC, label: reactor temperature, min: 50, scale: 100}
    T_K: {unit: degC, label: jacket temperature, min: 50, max: 140, scale: 100}
  inputs:
    F:     {unit: 1/h, label: feed flow per reactor volume, min: 5, max: 100, scale: 100}
    Q_dot: {unit: kW, label: heat removed by the jacket, min: -8500, max: 0, scale: 2000}
  parameters:
    alpha: {value: 1.0, label: uncertain factor on the activation energy of A -> D}
    beta:  {value: 1.0, label: uncertain factor on the rate of A -> B}
    K0_ab: {value: 1.287e12, unit: 1/h}
    K0_bc: {value: 1.287e12, unit: 1/h}
    K0_ad: {value: 9.043e9, unit: l/(mol h)}
    E_A_ab: {value: 9758.3, unit: K}
    E_A_bc: {value: 9758.3, unit: K}
    E_A_ad: {value: 8560.0, unit: K}
    H_R_ab: {value: 4.2, unit: kJ/mol}
    H_R_bc: {value: -11.0, unit: kJ/mol}
    H_R_ad: {value: -41.85, unit: kJ/mol}
    Rou: {value: 0.9342, unit: kg/l, label: density}
    Cp: {value: 3.01, unit: kJ/(kg K), label: heat capacity}
    Cp_k: {value: 2.0, unit: kJ/(kg K), label: coolant heat capacity}
    A_R: {value: 0.215, unit: m^2, label: reactor wall area}
    V_R: {value: 10.01, unit: l, label: reactor volume}
    m_k: {value: 5.0, unit: kg, label: coolant mass}
    T_in: {value: 130.0, unit: degC, label: feed temperature}
    K_w: {value: 4032.0, unit: kJ/(h m^2 K), label: heat transfer coefficient}
    C_A0: {value: 5.1, unit: mol/l, label: feed concentration of A ((5.7 + 4.5)/2)}
  equations: |
    K_1 = beta*K0_ab*exp(-E_A_ab/(T_R + 273.15))
    K_2 = K0_bc*exp(-E_A_bc/(T_R + 273.15))
    K_3 = K0_ad*exp(-alpha*E_A_ad/(T_R + 273.15))
    dC_a/dt = F*(C_A0 - C_a) - K_1*C_a - K_3*C_a^2
    dC_b/dt = -F*C_b + K_1*C_a - K_2*C_b
    heat = (K_1*C_a*H_R_ab + K_2*C_b*H_R_bc + K_3*C_a^2*H_R_ad)/(-Rou*Cp)
    dT_R/dt = heat + F*(T_in - T_R) + K_w*A_R*(T_K - T_R)/(Rou*Cp*V_R)
    dT_K/dt = (Q_dot + K_w*A_R*(T_R - T_K))/(m_k*Cp_k)
  x0: {C_a: 0.8, C_b: 0.5, T_R: 134.14, T_K: 130.0}
  # model.u0, the input before the first step where the rate cost starts from, is left at its default 0, as
  # do-mpc's example leaves mpc.u0 (a feed of 0 before the controller starts, below the controller's min 5)
  # do-mpc's: Radau collocation of degree 2, one finite element per step
  discretization: {method: collocation, scheme: radau, degree: 2}

controller:
  type: nmpc
  horizon: 20
  stage_cost:
    - {var: C_b, ref: 0.6, weight: 1}
  terminal_cost:
    - {var: C_b, ref: 0.6, weight: 1}
  # do-mpc's set_rterm(F=0.1, Q_dot=1e-3) weighs the change of the *scaled* inputs (u/scale); in the inputs'
  # units that is 0.1/100^2 and 1e-3/2000^2
  rate_cost:
    - {var: F, weight: 1.0e-5}
    - {var: Q_dot, weight: 2.5e-10}
  constraints:
    # do-mpc's set_nl_cons('T_R', ub=140, soft_constraint=True, penalty_term_cons=1e2): a slack per stage,
    # costing 100 times the slack (linear), in every scenario: like do-mpc, hilo prices each scenario's slack
    # in full while the costs are averaged over the scenarios
    - {expr: "T_R <= 140", soft: {weight: 0, linear_weight: 100}}
  # do-mpc's set_uncertainty_values(alpha=[1, 1.05, 0.95], beta=[1, 1.1, 0.9]) with n_robust 1: 9 scenarios
  # (every combination), branching at the first step only, weighted equally
  scenarios:
    parameters: {alpha: [1.0, 1.05, 0.95], beta: [1.0, 1.1, 0.9]}
    combine: all
    robust_horizon: 1
  # the robust NLP is nearly flat (Q_dot's rate weight is 2.5e-10): at IPOPT's default tol 1e-8 do-mpc's own loop
  # ends 0.17 K in T_R max from the converged one; at 1e-10 hilo's loop lies within 0.8 % of each state's range and
  # 0.5 % of each input's of do-mpc's solved to 1e-12 (tests/test_peer_benchmarks.py)
  solver: {tol: 1.0e-10}

simulation:
  steps: 50
  # do-mpc's simulator: the true parameters are the nominal ones
  parameters: {alpha: 1.0, beta: 1.0}
