"""The tracking problem (10)-(19) with a weight Q_k that changes from sample to sample (the
per-corner windows of lqtrack.design, docs/method.md "Per-corner tolerances").

Q_k holds on the interval [t_k, t_{k+1}). Discrete (the ZOH plant, lqtrack.solution.discrete's
cost with T Q_k in sample k): R_N = D^T S D, or for horizon "infinite" the DARE solution of
Q_{N-1} (so that where Q_k is the base weight the gain is the steady one), then k = N-1..0

    W_k = T P + Bd^T R_{k+1} Bd,  G_k = -W_k^-1 Bd^T R_{k+1} Ad,  Ac_k = Ad + Bd G_k
    R_k = T D^T Q_k D + Ac_k^T R_{k+1} Ac_k + G_k^T T P G_k
    h_k = Ac_k^T h_{k+1} - T D^T Q_k r_k,  u_ff_k = -W_k^-1 Bd^T h_{k+1}.

Continuous: on each interval Q is constant, so the Hamiltonian step Psi = expm(-Z T) of
lqtrack.solution.continuous is exact there; one exponential per distinct Q_k, then the same
Mobius step for R and affine step for h, and x (19) forwards, with each interval's own Psi.
A fixed feedback (the P loop) keeps its gain; Q_k enters its adjoint (17) only.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from scipy.linalg import expm

from lqtrack.errors import InputError
from lqtrack.job.validate import finite, positive_semidefinite, stable_closed_loop
from lqtrack.solution import continuous as ct
from lqtrack.solution import discrete as dt
from lqtrack.solution import scan
from lqtrack.solution.continuous import mv, tr

_CONVERGED = 1e-13  # relative change of R_k below which a stretch of equal Q_k keeps its gain


def scaled_weights(Q: Any, scale: np.ndarray, J: int, p: int) -> np.ndarray:
    """Q_k = scale_k Q (N, J, p, p) for a base weight Q (any form lqtrack.solve takes)."""
    from lqtrack.solution.weights import per_axis

    scale = np.asarray(scale, dtype=np.float64)
    if scale.ndim != 1 or not np.all(np.isfinite(scale)) or np.any(scale < 0.0):
        raise InputError("time-varying Q: the per-sample scale must be (N,) finite numbers >= 0")
    return scale[:, None, None, None] * per_axis(Q, J, p, "Q")[None]


def _distinct(Qk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the distinct weights (D, J, p, p), index (N,) of each sample's)."""
    flat = Qk.reshape(Qk.shape[0], -1)
    uniq, idx = np.unique(flat, axis=0, return_inverse=True)
    return uniq.reshape((-1, *Qk.shape[1:])), idx.reshape(-1)


def solve(plant: Any, reference: Any, Qk: np.ndarray, P: Any = 1.0, S: Any = 0.0,
          method: str = "discrete", horizon: str = "finite", feedback: Any = None,
          x0: Any = None, terminal: str = "boundary", predict: bool = True) -> Any:
    """lqtrack.solve with the weight Q_k (N, J, p, p) per sample; the same arguments otherwise
    (no accel_ff). Returns a lqtrack.solution.solver.Solution with G (N, J, m, n) per sample
    (a fixed feedback: (1, J, m, n)); its Q is Q_0."""
    from lqtrack.solution import solver

    N, J = reference.N, reference.J
    Qk = np.asarray(Qk, dtype=np.float64)
    pb, plants, G_fixed, _, x_start = solver.prepare(
        plant, reference, Qk[0] if Qk.ndim == 4 else 1.0, P, S, method, horizon, feedback,
        False, x0, terminal)
    p = pb.D.shape[1]
    if Qk.shape != (N, J, p, p) or not np.all(np.isfinite(Qk)):
        raise InputError(f"time-varying Q: expected ({N}, {J}, {p}, {p}) finite numbers, got "
                         f"{Qk.shape}")
    Qk = 0.5 * (Qk + tr(Qk))
    uniq, idx = _distinct(Qk)
    for q in uniq:
        for j in range(J):
            positive_semidefinite(q[j], "Q", j)
    x_start = x_start if predict else None
    run = _continuous if method == "continuous" else _discrete
    G, h, u_ff, x = run(pb, Qk, uniq, idx, horizon, G_fixed, terminal, x_start)
    for name, arr in (("G", G), ("h", h), ("u_ff", u_ff), ("x_opt", x)):
        if arr is not None:
            finite(name, arr)
    y = None if x is None else scan.apply(pb.D, x)
    u = None if x is None else np.einsum("kjmn,kjn->kjm", np.broadcast_to(
        G, (N, *G.shape[1:])), x) + u_ff
    return solver.Solution(t=reference.t, T=pb.T, G=G, h=h, u_ff=u_ff, x_opt=x, y_opt=y,
                           u_opt=u, plants=plants, Q=pb.Q, P=pb.P, S=pb.S, method=method,
                           horizon=horizon, feedback=G_fixed is not None)


def _discrete(pb, Qk, uniq, idx, horizon, G_fixed, terminal, x0):
    N, J, n, m, _ = pb.shape
    T = pb.T
    Ad, Bd = dt.zoh(pb.A, pb.B, T)
    DT = tr(pb.D)
    c = -T * np.einsum("jnp,kjpq,kjq->kjn", DT, Qk, pb.r)  # -T D^T Q_k r_k
    h_N = -mv(DT @ pb.S, pb.r[N - 1])
    last = replace(pb, Q=Qk[N - 1].copy())
    if G_fixed is not None:
        Ac = Ad + Bd @ G_fixed
        for j in range(J):
            stable_closed_loop(Ac[j], j, discrete=True)
        if terminal == "hold":
            h_N = np.linalg.solve(np.eye(n) - tr(Ac), c[N - 1][..., None])[..., 0]
        h = scan.backward(tr(Ac), c, h_N)  # (N+1, J, n)
        Kff = -np.linalg.solve(T * pb.P, tr(Bd))
        u_ff = scan.apply(Kff, h[1:])
        G = G_fixed[None]
        x = None if x0 is None else scan.forward(Ac, mv(Bd[None], u_ff)[:-1], x0)
        return G, h[:N], u_ff, x
    if horizon == "infinite":
        R = dt.dare(last, Ad, Bd, check=True)
        if terminal == "hold":
            Gi, _ = dt.gains(last, Ad, Bd, R)
            Ac = Ad + Bd @ Gi
            h_N = np.linalg.solve(np.eye(n) - tr(Ac), c[N - 1][..., None])[..., 0]
    else:
        R = DT @ pb.S @ pb.D
    Pd = T * pb.P
    G = np.empty((N, J, m, n))
    Kff = np.empty((N, J, m, n))
    k = N - 1
    while k >= 0:
        q = idx[k]
        Gk, Kk = dt.gains(pb, Ad, Bd, R)
        Ac = Ad + Bd @ Gk
        Rk = T * DT @ Qk[k] @ pb.D + tr(Ac) @ R @ Ac + tr(Gk) @ Pd @ Gk
        Rk = 0.5 * (Rk + tr(Rk))
        G[k], Kff[k] = Gk, Kk
        settled = np.abs(Rk - R).max() <= _CONVERGED * np.abs(R).max()
        R = Rk
        k -= 1
        if settled and k >= 0 and idx[k] == q:  # the rest of this stretch keeps the gain
            a = k
            while a > 0 and idx[a - 1] == q:
                a -= 1
            G[a:k + 1], Kff[a:k + 1] = Gk, Kk
            k = a - 1
    Ack = Ad[None] + Bd[None] @ G
    h = scan.tv_backward(tr(Ack), c, h_N)
    u_ff = np.einsum("kjmn,kjn->kjm", Kff, h[1:])
    x = None if x0 is None else scan.tv_forward(Ack[:-1], mv(Bd[None], u_ff[:-1]), x0)
    return G, h[:N], u_ff, x


def hamiltonian_step(pb: Any, Q: np.ndarray) -> np.ndarray:
    """Psi = expm(-Z T) for the weight Q (J, p, p): the exact backward step over one sample of
    [x; lam; r; d], x' = A x - B P^-1 B^T lam, lam' = -D^T Q D x - A^T lam + D^T Q r, r' = d."""
    J, n, _ = pb.A.shape
    p = pb.D.shape[1]
    Sig = pb.B @ np.linalg.solve(pb.P, tr(pb.B))
    DQ = tr(pb.D) @ Q
    size = 2 * n + 2 * p
    Z = np.zeros((J, size, size))
    Z[:, :n, :n] = pb.A
    Z[:, :n, n:2 * n] = -Sig
    Z[:, n:2 * n, :n] = -DQ @ pb.D
    Z[:, n:2 * n, n:2 * n] = -tr(pb.A)
    Z[:, n:2 * n, 2 * n:2 * n + p] = DQ
    Z[:, 2 * n:2 * n + p, 2 * n + p:] = np.eye(p)
    return expm(-Z * pb.T)


def _continuous(pb, Qk, uniq, idx, horizon, G_fixed, terminal, x0):
    N, J, n, _, p = pb.shape
    T = pb.T
    for q in uniq:
        if ct.substeps(replace(pb, Q=q)) > 1:
            raise InputError("time-varying Q, method 'continuous': the Hamiltonian grows by "
                             "more than e^2 over one sample for a window's weight; use method "
                             "'discrete' or a shorter T")
    iv = idx[:N - 1]  # the weight of interval [t_k, t_{k+1})
    r0, r1 = pb.r[:-1], pb.r[1:]
    d = (r1 - r0) / T
    h_N = -mv(tr(pb.D) @ pb.S, pb.r[N - 1])
    if G_fixed is not None:
        Ac = pb.A + pb.B @ G_fixed
        for j in range(J):
            stable_closed_loop(Ac[j], j, discrete=False)
        steps = [ct.adjoint_steps(replace(pb, Q=q), Ac) for q in uniq]
        E1 = np.stack([s[1] for s in steps])[iv]
        E0 = np.stack([s[2] for s in steps])[iv]
        if terminal == "hold":
            rhs = mv(tr(pb.D) @ Qk[N - 1], pb.r[N - 1])
            h_N = np.linalg.solve(tr(Ac), rhs[..., None])[..., 0]
        Phi = np.broadcast_to(steps[0][0], (N - 1, J, n, n))
        h = scan.tv_backward(Phi, mv(E1, r1) + mv(E0, r0), h_N)
        u_ff = scan.apply(-np.linalg.solve(pb.P, tr(pb.B)), h)
        x = None
        if x0 is not None:
            fw = [ct.forward_steps(replace(pb, Q=q), Ac) for q in uniq]
            Fh, F0, F1 = (np.stack([f[i] for f in fw])[iv] for i in (1, 2, 3))
            c = mv(Fh, h[:-1]) + mv(F0, r0) + mv(F1, r1)
            x = scan.tv_forward(np.broadcast_to(fw[0][0], (N - 1, J, n, n)), c, x0)
        return G_fixed[None], h, u_ff, x
    Psi = np.stack([hamiltonian_step(pb, q) for q in uniq])[iv]  # (N-1, J, 2n+2p, ...)
    if horizon == "infinite":
        R = ct.are(replace(pb, Q=Qk[N - 1].copy()), check=True)
        if terminal == "hold":
            Ac = pb.A + pb.B @ ct.gain(pb, R)
            rhs = mv(tr(pb.D) @ Qk[N - 1], pb.r[N - 1])
            h_N = np.linalg.solve(tr(Ac), rhs[..., None])[..., 0]
    else:
        R = tr(pb.D) @ pb.S @ pb.D
    Rs = np.empty((N, J, n, n))
    Rs[N - 1] = R
    for k in range(N - 2, -1, -1):
        Rs[k], _ = ct._mobius(Psi[k], Rs[k + 1], n)
    G = ct.gain(pb, Rs)
    P1r, P1d = Psi[..., :n, 2 * n:2 * n + p], Psi[..., :n, 2 * n + p:]
    P2r, P2d = Psi[..., n:2 * n, 2 * n:2 * n + p], Psi[..., n:2 * n, 2 * n + p:]
    w = mv(P1r, r1) + mv(P1d, d)
    v = mv(P2r, r1) + mv(P2d, d)
    Psi12 = Psi[..., :n, n:2 * n]
    Rk = Rs[:-1]
    h = scan.tv_backward(Psi[..., n:2 * n, n:2 * n] - Rk @ Psi12, v - mv(Rk, w), h_N)
    u_ff = scan.apply(-np.linalg.solve(pb.P, tr(pb.B)), h)
    x = None
    if x0 is not None:
        M = Psi[..., :n, :n] + Psi12 @ Rs[1:]
        Minv = np.linalg.inv(M)
        c = mv(Psi12, h[1:]) + w
        x = scan.tv_forward(Minv, -mv(Minv, c), x0)
    return G, h, u_ff, x


def stream(plant: Any, reference: Any, Qk: np.ndarray, **kw: Any) -> Any:
    """solve() as a lqtrack.solution.stream.StreamSolution (the whole solution, handed out in
    blocks) for lqtrack.solution.laws."""
    from lqtrack.solution.stream import StreamSolution

    sol = solve(plant, reference, Qk, **kw)
    N, J = sol.N, sol.J
    n, m, p = sol.plants[0].n, sol.plants[0].m, sol.plants[0].p
    names = ("h", "u_ff") + (("x_opt", "y_opt", "u_opt") if sol.x_opt is not None else ())

    def blocks(chunk: int):
        for k0 in range(0, N, max(1, int(chunk))):
            b = {s: getattr(sol, s)[k0:k0 + chunk] for s in names}
            if sol.G.shape[0] > 1:
                b["G"] = sol.G[k0:k0 + chunk]
            yield k0, b

    return StreamSolution(N, J, n, m, p, sol.G.shape[0], sol.G[:1].copy(),
                          sol.x_opt is not None, blocks)


def window_scale(t: np.ndarray, windows: Any) -> np.ndarray:
    """The factor Q(t_k) / Q (N,) of Q(t) windows [[t_a, t_b, factor, ramp], ...]: per window
    factor^b(t), b = 1 on [t_a, t_b], a raised-cosine ramp to 0 over `ramp` seconds on each side
    (ramp 0: a step); overlapping windows multiply."""
    t = np.asarray(t, dtype=np.float64)
    log = np.zeros_like(t)
    for a, b, f, ramp in windows:
        d = np.maximum(a - t, t - b)  # > 0 outside [a, b]
        if ramp > 0.0:
            bump = np.where(d <= 0.0, 1.0, np.where(d < ramp, 0.5 * (1.0 + np.cos(
                np.pi * np.clip(d, 0.0, ramp) / ramp)), 0.0))
        else:
            bump = (d <= 0.0).astype(np.float64)
        log += bump * np.log(f)
    return np.exp(log)
