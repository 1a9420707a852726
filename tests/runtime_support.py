"""Helpers for the runtime tests: small tables written with lqtrack.tables.write_tables and
PLANT.toml files. The tables hold the gains of the paper's laws (docs/job-format.md, "Laws"),
never values taken from an earlier run of the runtime."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lqtrack.tables import Tables, write_tables

T = 0.01  # the TR400 controller period, 100 Hz


def p_tables(r: np.ndarray, Kp: float, Kv: float = 0.0, *, T: float = T, t0: float = 0.0,
             y_opt: np.ndarray | None = None) -> Tables:
    """P feedback (44), or with Kv = 1/K velocity feedforward (46): G = -Kp, F = Kp on each
    axis. r is (N,) or (N, J)."""
    r = np.asarray(r, dtype=float)
    if r.ndim == 1:
        r = r[:, None]
    N, J = r.shape
    traj = {}
    if y_opt is not None:
        y = np.asarray(y_opt, dtype=float).reshape(N, J, 1)
        traj = {"x_opt": y.copy(), "y_opt": y, "u_opt": np.zeros((N, J, 1))}
    return Tables(law="p_feedback", T=T, t0=t0, G=np.full((1, J, 1, 1), -Kp),
                  F=np.full((J, 1, 1), Kp), Kv=np.full((J, 1, 1), Kv), r=r[:, :, None],
                  u_ff=np.zeros((N, J, 1)), h=np.zeros((N, J, 1)), **traj)


def ramp(N: int, slope: float, t_start: float = 0.0, *, T: float = T) -> np.ndarray:
    """At rest until t_start, then a ramp of the given slope."""
    t = np.arange(N) * T
    return np.where(t < t_start, 0.0, slope * (t - t_start))


def write(path: Path, tables: Tables) -> Path:
    write_tables(path, tables)
    return path


def plant_file(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def hydraulic_toml(extra: str = "", *, axes: int = 1, omega_h: float = 62.8, zeta: float = 0.3,
                   K: float = 1.0, controller: str = "", faults: str = "", card: str = "") -> str:
    """A hydraulic robot (7)-(9) with a 100 Hz controller."""
    return (f"[plant]\nkind = \"hydraulic\"\naxes = {axes}\nomega_h = {omega_h!r}\n"
            f"zeta = {zeta!r}\nK = {K!r}\n{extra}\n[card]\n{card}\n"
            f"[controller]\nrate_hz = 100.0\n{controller}\n[faults]\n{faults}\n")


def single_integrator_toml(*, K: float = 1.0, controller: str = "", faults: str = "",
                           card: str = "") -> str:
    """The single integrator z1' = K v (39) with a 100 Hz controller."""
    return (f"[plant]\nkind = \"single_integrator\"\nK = {K!r}\n[card]\n{card}\n"
            f"[controller]\nrate_hz = 100.0\n{controller}\n[faults]\n{faults}\n")


def sawtooth_job(name: str) -> str:
    """A small valid job (the TR400 joint, one saw-tooth, one P run) that bad-input tests edit
    one key at a time; `name` is its [job] name."""
    return f"""\
[job]
name = "{name}"
T = 0.01

[plant]
kind = "hydraulic"
omega_h = 62.8
zeta = 0.3
K = 1.0

[reference]
kind = "sawtooth"
amplitude = 0.25
velocity = 0.5
periods = 1
t_start = 0.2

[[run]]
name = "p"
law = "p"
Kp = 18.5
"""
