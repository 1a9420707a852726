"""The exact solution: Riccati and adjoint sweeps, the fixed-feedback laws, weights, baselines."""
