"""MuJoCo impulse tests: scenes simulated, noise added, effects injected."""
