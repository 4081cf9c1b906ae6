"""Models: the spec's model section built into CasADi form (build, matrices, dynamic_model), discretized
(discretization), linearized (linearization) and simulated as the plant (plant)."""
