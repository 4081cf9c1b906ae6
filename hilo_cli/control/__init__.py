"""Controllers: the protocol, SolveInfo and the registry of kinds (base); NMPC (nmpc, nlp_options,
compiled_nmpc), linear MPC (lmpc, condensing, generated), LQR (lqr, linear_design), PID (pid)."""
