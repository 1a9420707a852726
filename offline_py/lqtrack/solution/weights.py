"""Weights Q, P, S of the cost (12), per axis, and bandwidth-to-weights conversion."""

from __future__ import annotations

from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.validate import computable, positive_definite, positive_semidefinite
from lqtrack.model.plants import Plant, is_double_integrator


def per_axis(value: Any, J: int, size: int, name: str) -> np.ndarray:
    """Turn a weight into per-axis matrices (J, size, size).

    Accepted: a scalar (times identity, every axis); a (size, size) matrix (every axis); a
    sequence of J scalars; a (J, size, size) array or a sequence of J matrices.
    """
    if type(value) in (int, float) and abs(value) < 1e300:
        return _scalar(float(value), J, size, name)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"weight {name}: not numeric ({exc})") from None
    eye = np.eye(size)
    if arr.ndim == 0:
        return _scalar(float(arr), J, size, name)
    if arr.ndim == 1:
        if arr.shape[0] != J:
            raise InputError(
                f"weight {name}: a 1-D sequence must hold one scalar per axis ({J}), "
                f"got {arr.shape[0]}"
            )
        out = arr[:, None, None] * eye
    elif arr.ndim == 2:
        if arr.shape != (size, size):
            raise InputError(f"weight {name}: a matrix must be ({size}, {size}), got {arr.shape}")
        out = np.broadcast_to(arr, (J, size, size))
    elif arr.ndim == 3:
        if arr.shape != (J, size, size):
            raise InputError(
                f"weight {name}: per-axis matrices must be ({J}, {size}, {size}), got {arr.shape}"
            )
        out = arr
    else:
        raise InputError(f"weight {name}: too many dimensions ({arr.ndim})")
    out = np.array(out, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise InputError(f"weight {name}: contains NaN or Inf")
    _in_range(float(np.abs(out).max()) if out.size else 0.0, name)
    return out


def definite(Q: np.ndarray, P: np.ndarray, S: np.ndarray) -> None:
    """Refuse P (J, m, m) not positive definite, Q or S (J, p, p) not positive semidefinite:
    the eigenvalues of every axis in one call per weight, the refusal (naming the axis) by
    job.validate's per-matrix check of the first axis that fails."""
    for M, name, strict in ((P, "P", True), (Q, "Q", False), (S, "S", False)):
        if M.shape[-1] == 1:
            # 1 x 1: the tests below reduce to the entry > 1e-12 (strict) or >= -1e-12, one
            # reduction for all axes (the general path then names the axis that fails)
            low = float(M.min()) if M.size else 1.0
            if (low > 1e-12) if strict else (low >= -1e-12):
                continue
        w = M[:, :, 0] if M.shape[-1] == 1 else np.linalg.eigvalsh(M)  # 1 x 1: the entry
        tol = 1e-12 * np.maximum(1.0, np.abs(w).max(axis=1))
        low = w.min(axis=1)
        bad = np.flatnonzero(low <= tol if strict else low < -tol)
        if bad.size:
            check = positive_definite if strict else positive_semidefinite
            check(M[bad[0]], name, int(bad[0]))


def _scalar(v: float, J: int, size: int, name: str) -> np.ndarray:
    """v times the identity on every axis (the common case, without the general path's
    array round trips)."""
    if not np.isfinite(v):
        raise InputError(f"weight {name}: contains NaN or Inf")
    _in_range(abs(v), name)
    out = np.zeros((J, size, size))
    out.reshape(J, size * size)[:, :: size + 1] = v
    return out


def _in_range(big: float, name: str) -> None:
    msg = computable(big, "its largest entry", f"weight {name}",
                     f"{'lower' if big > 1.0 else 'raise'} {name}")
    if msg:  # the Riccati recursion squares it: 1e300 would overflow to inf
        raise InputError(msg)


def bandwidth_to_weights(plant: Plant, omega: float, P: float = 1.0) -> tuple[float, float]:
    """Scalar weights (Q, P) that give the closed loop the bandwidth omega [rad/s].

    Double integrator (3)-(4): the steady LQ loop has the poles omega * exp(±j 3pi/4) when
    q/p = omega^4 (gains g1 = -omega^2, g2 = -sqrt(2) omega, §4); q = 1e4, p = 1 gives the
    paper's 10 rad/s. Single integrator (39) and the hydraulic joint (its single-integrator
    approximation, §6): Q = Kp^2 P with Kp = omega / K, so that G = -Kp and the loop pole is
    -K Kp = -omega.
    """
    omega = float(omega)
    P = float(P)
    if not np.isfinite(omega) or omega <= 0.0:
        raise InputError(f"bandwidth_to_weights: omega must be > 0 rad/s, got {omega}")
    if not np.isfinite(P) or P <= 0.0:
        raise InputError(f"bandwidth_to_weights: P must be > 0, got {P}")
    if is_double_integrator(plant):
        return omega**4 * P, P
    if plant.name in ("single_integrator", "hydraulic") and "K" in plant.params:
        Kp = omega / plant.params["K"]
        return Kp**2 * P, P
    raise InputError(
        f"bandwidth_to_weights: no bandwidth rule for plant {plant.name!r} "
        "(known: double_integrator, single_integrator, hydraulic)"
    )
