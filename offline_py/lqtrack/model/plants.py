"""Linear plant models x' = A x + B u, y = D x (paper (10)-(11)), one per axis."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lqtrack.errors import InputError


def _matrix(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"plant: {name} must be a numeric matrix ({exc})") from None
    if arr.ndim != 2 or 0 in arr.shape:
        raise InputError(f"plant: {name} must be a non-empty 2-D matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"plant: {name} contains NaN or Inf")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Plant:
    """State-space model of one axis: x' = A x + B u (10), y = D x (11).

    `params` records the named physical parameters (omega_h, zeta, K, ...) for provenance.
    """

    name: str
    A: np.ndarray
    B: np.ndarray
    D: np.ndarray
    params: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        A = _matrix(self.A, "A")
        B = _matrix(self.B, "B")
        D = _matrix(self.D, "D")
        n = A.shape[0]
        if A.shape != (n, n):
            raise InputError(f"plant {self.name}: A must be square, got shape {A.shape}")
        if B.shape[0] != n:
            raise InputError(f"plant {self.name}: B must have {n} rows like A, got {B.shape}")
        if D.shape[1] != n:
            raise InputError(f"plant {self.name}: D must have {n} columns like A, got {D.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "D", D)
        object.__setattr__(self, "params", {k: float(v) for k, v in dict(self.params).items()})

    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @property
    def p(self) -> int:
        """Number of outputs."""
        return int(self.D.shape[0])


def double_integrator() -> Plant:
    """The computed-torque equivalent model x1' = x2, x2' = u (3)-(4), (33); y = x1."""
    return Plant(
        "double_integrator",
        np.array([[0.0, 1.0], [0.0, 0.0]]),
        np.array([[0.0], [1.0]]),
        np.array([[1.0, 0.0]]),
    )


def single_integrator(K: float = 1.0) -> Plant:
    """The simplified hydraulic joint z1' = K v (39); y = z1."""
    K = _positive(K, "K")
    return Plant("single_integrator", np.zeros((1, 1)), np.array([[K]]), np.ones((1, 1)), {"K": K})


def hydraulic(omega_h: float, zeta: float, K: float) -> Plant:
    """The hydraulic joint (7)-(9): states z1 = q, z2 = q', z3 = q''; input the valve signal v.

    z3' = -omega_h^2 z2 - 2 zeta omega_h z3 + K omega_h^2 v (9); y = z1.
    """
    omega_h = _positive(omega_h, "omega_h")
    K = _positive(K, "K")
    zeta = float(zeta)
    if not np.isfinite(zeta) or zeta < 0.0:
        raise InputError(f"plant hydraulic: zeta must be a finite number >= 0, got {zeta}")
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(omega_h**2), -2.0 * zeta * omega_h]])
    B = np.array([[0.0], [0.0], [K * omega_h**2]])
    D = np.array([[1.0, 0.0, 0.0]])
    return Plant("hydraulic", A, B, D, {"omega_h": omega_h, "zeta": zeta, "K": K})


def lti(A: Any, B: Any, D: Any, name: str = "lti") -> Plant:
    """Any user-given linear model x' = A x + B u, y = D x (10)-(11)."""
    return Plant(str(name), A, B, D)


def is_double_integrator(plant: Plant) -> bool:
    """True when the plant is exactly the model (3)-(4) with y = x1 (used by §4's variant)."""
    ref = double_integrator()
    return (
        plant.A.shape == ref.A.shape
        and plant.B.shape == ref.B.shape
        and plant.D.shape == ref.D.shape
        and bool(np.all(plant.A == ref.A) and np.all(plant.B == ref.B))
        and bool(np.all(plant.D == ref.D))
    )


def _positive(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"plant: {name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise InputError(f"plant: {name} must be a finite number > 0, got {value!r}")
    return v
