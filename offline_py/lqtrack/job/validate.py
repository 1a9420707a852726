"""Checks made before solving: definiteness of the weights (12), stabilizability and
detectability for the steady-state gain. Each failure names the axis and what is wrong."""

from __future__ import annotations

import math

import numpy as np

from lqtrack.errors import InputError, SolverError

_EPS = np.finfo(np.float64).eps


def symmetric(M: np.ndarray, name: str, axis: int) -> np.ndarray:
    """Return M symmetrised; refuse a matrix that is not symmetric to rounding."""
    scale = max(1.0, float(np.abs(M).max()))
    if np.abs(M - M.T).max() > 1e-10 * scale:
        raise InputError(f"weight {name} of axis {axis}: must be symmetric, got {M.tolist()}")
    return 0.5 * (M + M.T)


def positive_definite(M: np.ndarray, name: str, axis: int) -> None:
    w = np.linalg.eigvalsh(M)
    if w.min() <= 1e-12 * max(1.0, float(np.abs(w).max())):
        raise InputError(
            f"weight {name} of axis {axis}: must be positive definite, "
            f"smallest eigenvalue {w.min():.6g}"
        )


def positive_semidefinite(M: np.ndarray, name: str, axis: int) -> None:
    w = np.linalg.eigvalsh(M)
    if w.min() < -1e-12 * max(1.0, float(np.abs(w).max())):
        raise InputError(
            f"weight {name} of axis {axis}: must be positive semidefinite, "
            f"smallest eigenvalue {w.min():.6g}"
        )


def _not_stable(lam: complex, discrete: bool) -> bool:
    tol = 1e-9 * max(1.0, abs(lam))
    return abs(lam) >= 1.0 - tol if discrete else lam.real >= -tol


def _full_rank(M: np.ndarray, n: int) -> bool:
    s = np.linalg.svd(M, compute_uv=False)
    return s.size >= n and s[n - 1] > 1e-9 * max(1.0, float(s[0]))


def _unit_scale(M: np.ndarray) -> np.ndarray:
    """M / max|M|: the PBH rank of [A - lam I, B] does not depend on the scale of B, but its
    relative singular-value tolerance does (Q = 1e60 would hide A behind Q^1/2 D)."""
    big = float(np.abs(M).max()) if M.size else 0.0
    return M / big if big > 0.0 else M


def stabilizable(A: np.ndarray, B: np.ndarray, discrete: bool = False) -> bool:
    """PBH test: rank [A - lam I, B] = n for every eigenvalue that is not strictly stable."""
    n = A.shape[0]
    B = _unit_scale(B)
    for lam in np.linalg.eigvals(A):
        if _not_stable(lam, discrete) and not _full_rank(np.hstack([A - lam * np.eye(n), B]), n):
            return False
    return True


def detectable(A: np.ndarray, C: np.ndarray, discrete: bool = False) -> bool:
    """PBH test: rank [A - lam I; C] = n for every eigenvalue that is not strictly stable."""
    return stabilizable(A.T, C.T, discrete)


def steady_state_solvable(
    A: np.ndarray, B: np.ndarray, D: np.ndarray, Q: np.ndarray, axis: int, discrete: bool
) -> None:
    """Refuse an algebraic Riccati problem without a stabilizing solution."""
    if not stabilizable(A, B, discrete):
        raise SolverError(
            f"axis {axis}: (A, B) is not stabilizable, so no steady-state gain exists "
            "(use horizon='finite')"
        )
    w, V = np.linalg.eigh(Q)
    Qh = (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T
    if not detectable(A, Qh @ D, discrete):
        raise SolverError(
            f"axis {axis}: (A, Q^1/2 D) is not detectable: an unstable mode is invisible in "
            "the weighted error, so no steady-state gain exists (raise Q or use horizon='finite')"
        )


def stable_closed_loop(Ac: np.ndarray, axis: int, discrete: bool) -> None:
    """Refuse a fixed feedback whose closed loop is not asymptotically stable."""
    lam = np.linalg.eigvals(Ac)
    bad = [x for x in lam if _not_stable(x, discrete)]
    if bad:
        raise SolverError(
            f"axis {axis}: the closed loop A + B G of the given feedback is not stable "
            f"(eigenvalue {complex(bad[0]):.6g}); its adjoint h would not be bounded"
        )


def nonfinite(name: str) -> SolverError:
    return SolverError(f"solver produced non-finite {name}: the problem is ill-conditioned")


def finite(name: str, arr: np.ndarray) -> None:
    # a NaN or Inf anywhere makes the sum non-finite; only then look element by element
    if not np.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
        raise nonfinite(name)


def algebraic_riccati(solver, args: tuple, axis: int, check: bool) -> np.ndarray | None:
    """Run a scipy ARE solver; an answer that is not finite or fails is a SolverError when
    check is set (else None: the caller then does without the steady solution)."""
    try:
        R = solver(*args)
    except (np.linalg.LinAlgError, ValueError) as exc:
        if check:
            raise SolverError(
                f"axis {axis}: the algebraic Riccati equation has no stabilizing solution ({exc})"
            ) from None
        return None
    if not np.all(np.isfinite(R)):
        if check:
            raise SolverError(f"axis {axis}: the algebraic Riccati solution is not finite")
        return None
    return 0.5 * (R + R.T)


# Every derived quantity of a job must lie within [1/RANGE, RANGE] in magnitude (or be 0):
# the Riccati recursion and the ZOH form products of a few of them (B^T R B, omega_h^2 T^2,
# ...), and 1e150 squared still fits a double (1.8e308) where 1e300 squared does not.
RANGE = 1e150
# The weight ratio Q/P the Riccati solvers resolve in double precision: 1e30 still solves on
# the hydraulic joint (B = K omega_h^2 ~ 4e3), 1e40 does not ("no finite solution").
RICCATI_RANGE = 1e24


def computable(value: float, what: str, keys: str, advice: str,
               limit: float = RANGE) -> str | None:
    """None if `value` (a quantity derived from the job keys `keys`) is finite and 0 or within
    [1/limit, limit] in magnitude; else the refusal: the keys, the quantity, the range and
    what to do (`advice`, e.g. the expected unit)."""
    v = float(value)
    if math.isfinite(v) and (v == 0.0 or 1.0 / limit <= abs(v) <= limit):
        return None
    got = "overflows" if not math.isfinite(v) or abs(v) > limit else "underflows"
    what = "" if what == "the value" else f" {what} = {v:.6g}"
    return (f"{keys}:{what} {got}: expected 0 or a magnitude in [{1.0 / limit:g}, {limit:g}] "
            f"(the model's arithmetic must stay finite); {advice}")
