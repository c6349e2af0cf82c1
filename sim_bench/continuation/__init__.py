"""Path-following of the capsule model's periodic orbits: branches, bifurcations, curves, optima."""
