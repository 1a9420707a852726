"""The tracking problem at the controller's sample period T, for the ZOH plant.

Plant: x_{k+1} = Ad x_k + Bd u_k with Ad = e^{AT}, Bd = int_0^T e^{As} ds B (zero-order hold).
Cost (the sampled sum of (12), rectangle rule, terminal sample N with r_N := r_{N-1}):

    J_d = 1/2 e_N^T S e_N + 1/2 sum_{k=0}^{N-1} T (e_k^T Q e_k + u_k^T P u_k),  e_k = r_k - D x_k

Riccati difference equation, R_N = D^T S D, k = N-1..0 (W_k = T P + Bd^T R_{k+1} Bd):
    G_k = -W_k^-1 Bd^T R_{k+1} Ad
    R_k = T D^T Q D + (Ad + Bd G_k)^T R_{k+1} (Ad + Bd G_k) + G_k^T (T P) G_k
Affine part, h_N = -D^T S r_{N-1}:
    u_ff_k = -W_k^-1 Bd^T h_{k+1},     h_k = (Ad + Bd G_k)^T h_{k+1} - T D^T Q r_k
Control law u_k = G_k x_k + u_ff_k.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from lqtrack.errors import SolverError
from lqtrack.job.validate import algebraic_riccati, steady_state_solvable
from lqtrack.solution import scan
from lqtrack.solution.continuous import Problem, mv, tr

_CONVERGED = 1e-13


def zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation of (J, n, n), (J, n, m) via the block exponential [[A, B], [0, 0]] T."""
    J, n, m = B.shape
    Mb = np.zeros((J, n + m, n + m))
    Mb[:, :n, :n] = A
    Mb[:, :n, n:] = B
    E = expm(Mb * T)
    return E[:, :n, :n], E[:, :n, n:]


def dare(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, check: bool) -> np.ndarray | None:
    """Stabilizing solution of the discrete algebraic Riccati equation, per axis."""
    out = []
    T = pb.T
    for j in range(Ad.shape[0]):
        try:
            steady_state_solvable(Ad[j], Bd[j], pb.D[j], pb.Q[j], j, discrete=True)
        except SolverError:
            if check:
                raise
            return None
        args = (Ad[j], Bd[j], T * pb.D[j].T @ pb.Q[j] @ pb.D[j], T * pb.P[j])
        R = algebraic_riccati(solve_discrete_are, args, j, check)
        if R is None:
            return None
        out.append(R)
    return np.array(out)


def gains(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, R_next: np.ndarray):
    """G_k and the feedforward map Kff_k = -W_k^-1 Bd^T from R_{k+1}."""
    W = pb.T * pb.P + tr(Bd) @ R_next @ Bd
    G = -np.linalg.solve(W, tr(Bd) @ R_next @ Ad)
    Kff = -np.linalg.solve(W, tr(Bd))
    return G, Kff


def h_constant(pb: Problem, Ac: np.ndarray, k_end: int, h_end: np.ndarray) -> np.ndarray:
    """h_0..h_{k_end} from h_{k_end}: h_k = Ac^T h_{k+1} - T D^T Q r_k."""
    DQT = pb.T * tr(pb.D) @ pb.Q
    c = -np.einsum("jap,kjp->kja", DQT, pb.r[:k_end])
    return scan.backward(tr(Ac), c, h_end)


def finite_sweep(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, R_inf: np.ndarray | None):
    """Backward Riccati difference sweep; stops when R_k reaches the DARE solution or stops
    changing.

    Returns (k_switch (J,), G (N, J, m, n), Kff (N, J, m, n), R (N+1, J, n, n), h (N+1, J, n)).
    For axis j everything at k >= k_switch[j] is final; R[:k_switch[j] + 1, j] is R_inf (or
    the fixed point) and G, Kff before k_switch[j] are its constant gains; the caller fills
    the earlier h.
    """
    N, J, n, m, _ = pb.shape
    T = pb.T
    DQT = T * tr(pb.D) @ pb.Q
    Qd = DQT @ pb.D
    Pd = T * pb.P
    G = np.empty((N, J, m, n))
    Kff = np.empty((N, J, m, n))
    R = np.empty((N + 1, J, n, n))
    h = np.empty((N + 1, J, n))
    DS = tr(pb.D) @ pb.S
    R[N] = DS @ pb.D
    h[N] = -mv(DS, pb.r[N - 1])
    scale = None if R_inf is None else np.abs(R_inf).max(axis=(1, 2))
    k_switch = np.zeros(J, dtype=int)
    done = np.zeros(J, dtype=bool)
    at_inf = np.zeros(J, dtype=bool)  # done by nearness to R_inf (else by a fixed point)
    for k in range(N - 1, -1, -1):
        Gk, Kk = gains(pb, Ad, Bd, R[k + 1])
        Ac = Ad + Bd @ Gk
        Rk = Qd + tr(Ac) @ R[k + 1] @ Ac + tr(Gk) @ Pd @ Gk
        R[k] = 0.5 * (Rk + tr(Rk))
        h[k] = mv(tr(Ac), h[k + 1]) - mv(DQT, pb.r[k])
        G[k], Kff[k] = Gk, Kk
        # an axis is done when R_k is within _CONVERGED of the DARE solution, or when the
        # iteration has reached a floating-point fixed point R_k == R_{k+1} (then every
        # earlier R, G, Kff equals this one bit for bit: at T = 1 ms the fixed point can lie
        # 2e-13 from the DARE solution, and without this test the sweep ran all N samples)
        fixed = ~done & np.all(R[k] == R[k + 1], axis=(1, 2))
        if scale is not None:
            near = ~done & (np.abs(R[k] - R_inf).max(axis=(1, 2)) <= _CONVERGED * scale)
            at_inf[near & ~fixed] = True
            fixed |= near
        k_switch[fixed] = k
        done |= fixed
        if done.all():
            break
    Gc, Kc = (None, None) if R_inf is None else gains(pb, Ad, Bd, R_inf)
    for j in range(J):
        if done[j]:
            ks = k_switch[j]
            if at_inf[j]:
                R[: ks + 1, j] = R_inf[j]
                G[:ks, j], Kff[:ks, j] = Gc[j], Kc[j]
            else:
                R[:ks, j] = R[ks, j]
                G[:ks, j], Kff[:ks, j] = G[ks, j], Kff[ks, j]
    return k_switch, G, Kff, R, h


def simulate(
    Ad: np.ndarray,
    Bd: np.ndarray,
    G: np.ndarray,
    uff: np.ndarray,
    x0: np.ndarray,
    k_switch: np.ndarray,
) -> np.ndarray:
    """x_{k+1} = Ad x_k + Bd (G_k x_k + uff_k), k = 0..N-2 -> x (N, J, n).

    G (1, ...) is one gain for all samples; G (N, ...) is constant for k < k_switch[j] on
    axis j (the converged part), time-varying after.
    """
    N, J, _ = uff.shape
    x = np.empty((N, *x0.shape))
    for j in range(J):
        ks = N - 1 if G.shape[0] == 1 else int(k_switch[j])
        Gc = G[0, j]
        c = uff[:ks, j] @ Bd[j].T
        x[: ks + 1, j] = scan.forward((Ad[j] + Bd[j] @ Gc)[None], c[:, None], x0[j : j + 1])[:, 0]
        for k in range(ks, N - 1):
            x[k + 1, j] = Ad[j] @ x[k, j] + Bd[j] @ (G[k, j] @ x[k, j] + uff[k, j])
    return x
