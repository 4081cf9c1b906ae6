"""Many runs of specs: suites held against golden results, sweeps of overrides, the pytest plugin."""
