"""The problem: plant models (A, B, D) and reference trajectories."""
