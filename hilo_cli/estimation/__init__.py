"""State estimation: Kalman filters (linear, extended, unscented) on a model's discretized step and outputs."""
