"""TOML jobs: reading and checking them, their hash, PLANT.toml, and the feasibility checks."""
