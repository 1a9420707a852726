"""The constrained optimum: the discrete tracking cost of lqtrack.solution.discrete (the sampled
(12) on the ZOH plant at T) minimised subject to |u_k| <= u_max on every sample, the timing
kept (docs/method.md, "The constrained law").

Per axis, from the fixed x_0, with the variables z = (u_0..u_{L-1}, x_1..x_L) of a window of L
samples, it is the sparse banded QP

    min 1/2 sum_{k=1}^{L-1} T (e_k^T Q e_k) + 1/2 sum_{k=0}^{L-1} T u_k^T P u_k + V_L(x_L)
    s.t. x_{k+1} = Ad x_k + Bd u_k,   -u_max <= u_k <= u_max,        e_k = r_k - D x_k

with V_L(x) = 1/2 x^T R_L x + h_L^T x the unconstrained cost-to-go of the discrete LQ tracker
(R_N = D^T S D, h_N = -D^T S r_{N-1} at the end of the table; the steady R for horizon
"infinite"). Without an active limit its solution is that tracker's x*, u*. OSQP solves it,
warm-started from x*, u* and from the tracker's costate lambda_{k+1} = R_{k+1} x*_{k+1} +
h_{k+1} (the dynamics' multipliers are -lambda). The iterations stop at 1e-6, when the
active set is found; polishing then solves the KKT system of that active set exactly (OSQP
accepts it only where it reduces the residuals: a wrong active set is rejected), and where it
is rejected the iterations go on to 1e-10 before polishing again.

A long table is solved in overlapping windows of WINDOW samples: each keeps its first
WINDOW - OVERLAP samples and the next starts from the state reached there. The cost-to-go at a
window's end is exact where no limit binds after it; the overlap (many closed-loop time
constants) keeps an active stretch near a window's end from being cut off.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from lqtrack.errors import InputError, SolverError
from lqtrack.solution import discrete as dt
from lqtrack.solution.continuous import mv, tr

WINDOW = 20_000   # samples per QP; a longer table is solved in windows
OVERLAP = 2_000   # samples shared by consecutive windows
GUESS = 1e-6      # OSQP's tolerances for the active set that polishing then solves exactly
EPS = 1e-10       # and where that polish fails, the tolerances it iterates on to


@dataclass(frozen=True)
class Constrained:
    """The constrained optimum, (sample, axis, ...) like a Solution: x (N, J, n) = x*_0..x*_{N-1},
    u (N, J, m), y (N, J, p); cost and cost_free (J,): the discrete cost J_d of it and of the
    unconstrained tracker; active: samples with some |u| at the limit (to 1e-9 relative);
    solve_time: s of OSQP (setup, iterations, polish); windows: QPs solved."""

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    u_max: np.ndarray
    cost: np.ndarray
    cost_free: np.ndarray
    active: int
    solve_time: float
    windows: int


def cost(Ad: np.ndarray, Bd: np.ndarray, D: np.ndarray, Q: np.ndarray, P: np.ndarray,
         R_N: np.ndarray, h_N: np.ndarray, r: np.ndarray, T: float, x: np.ndarray,
         u: np.ndarray) -> np.ndarray:
    """J_d (J,) of the trajectory x_0..x_{N-1}, u_0..u_{N-1} (x_N from the dynamics), with the
    terminal term 1/2 x_N^T R_N x_N + h_N^T x_N (up to the constant the terminal adds)."""
    xN = mv(Ad, x[-1]) + mv(Bd, u[-1])
    e = r - np.einsum("jpn,kjn->kjp", D, x)
    stage = np.einsum("kjp,jpq,kjq->j", e, Q, e) + np.einsum("kjm,jmo,kjo->j", u, P, u)
    term = np.einsum("jn,jno,jo->j", xN, R_N, xN) + 2.0 * np.einsum("jn,jn->j", h_N, xN)
    return 0.5 * (T * stage + term)


def terminal(D: np.ndarray, S: np.ndarray, r_last: np.ndarray, R: np.ndarray, horizon: str
             ) -> tuple[np.ndarray, np.ndarray]:
    """(R_N, h_N) of the discrete tracker: D^T S D (the steady R for horizon "infinite") and
    -D^T S r_{N-1} (lqtrack.solution.solver, terminal "boundary")."""
    R_N = R[0] if horizon == "infinite" else tr(D) @ S @ D
    return R_N, -mv(tr(D) @ S, r_last)


def _window(Ad, Bd, D, Q, P, T, r, x0, umax, R_end, h_end, xw, uw, lam):
    """One axis, one window of L = r.shape[0] samples from x0 -> (x_1..x_L, u, OSQP info).
    xw (L, n) = warm x_1..x_L, uw (L, m), lam (L, n) = warm costate lambda_1..lambda_L."""
    import osqp

    L, n, m = r.shape[0], Ad.shape[0], Bd.shape[1]
    Qx = T * D.T @ Q @ D
    blocks = [sp.kron(sp.eye(L), sp.csc_matrix(T * P))]
    Hx = sp.block_diag([sp.kron(sp.eye(L - 1), sp.csc_matrix(Qx)), sp.csc_matrix(R_end)])
    H = sp.block_diag([blocks[0], Hx], format="csc")
    qx = -T * (r[1:] @ (D.T @ Q).T)  # (L-1, n) on x_1..x_{L-1}
    q = np.concatenate([np.zeros(L * m), qx.ravel(), h_end])
    # x_{k+1} - Ad x_k - Bd u_k = 0 (k = 0: = Ad x_0)
    Ax = sp.eye(L * n) - sp.kron(sp.eye(L, k=-1), sp.csc_matrix(Ad))
    Au = -sp.kron(sp.eye(L), sp.csc_matrix(Bd))
    dyn = sp.hstack([Au, Ax])
    box = sp.hstack([sp.eye(L * m), sp.csc_matrix((L * m, L * n))])
    A = sp.vstack([dyn, box], format="csc")
    b = np.zeros(L * n)
    b[:n] = Ad @ x0
    lo = np.concatenate([b, np.full(L * m, -umax)])
    hi = np.concatenate([b, np.full(L * m, umax)])
    solver = osqp.OSQP()
    solver.setup(sp.triu(H, format="csc"), q, A, lo, hi, eps_abs=GUESS, eps_rel=GUESS,
                 eps_prim_inf=1e-12, eps_dual_inf=1e-12, max_iter=200_000, polishing=True,
                 polish_refine_iter=10, warm_starting=True, verbose=False)
    solver.warm_start(x=np.concatenate([np.clip(uw, -umax, umax).ravel(), xw.ravel()]),
                      y=np.concatenate([-lam.ravel(), np.zeros(L * m)]))
    res = solver.solve(raise_error=False)
    if res.info.status_polish != 1:  # the active set not yet right: iterate on, from here
        solver.update_settings(eps_abs=EPS, eps_rel=EPS)
        res = solver.solve(raise_error=False)
    if res.info.status != "solved" or res.x is None:
        raise SolverError(f"constrained: OSQP: {res.info.status} after {res.info.iter} "
                          "iterations")
    z = np.asarray(res.x)
    u = z[: L * m].reshape(L, m)
    x = z[L * m:].reshape(L, n)
    return x, u, res.info


def solve_constrained(sol, r: np.ndarray, u_max: np.ndarray, x0: np.ndarray,
                      shortcut: bool = True) -> Constrained:
    """The constrained optimum for the unconstrained discrete Solution `sol` (method
    "discrete", terminal "boundary") on the reference r (N, J, p), with |u| <= u_max (J,) on
    every input of axis j, from x0 (J, n). shortcut: a window that starts on the tracker's x*
    and whose u* keeps the limit is the tracker's own (the unconstrained optimum is feasible,
    hence optimal) without a QP; False solves every window by OSQP."""
    if sol.method != "discrete" or sol.feedback or sol.accel_ff:
        raise InputError("constrained: needs the discrete LQ tracker (method 'discrete', "
                         "no fixed feedback or acceleration feedforward)")
    N, J, n = sol.x_opt.shape
    m = sol.u_opt.shape[2]
    umax = np.broadcast_to(np.asarray(u_max, dtype=np.float64), (J,))
    if not np.all(umax > 0):
        raise InputError(f"constrained: u_max must be > 0 on every axis, got {umax.tolist()}")
    A = np.array([pl.A for pl in sol.plants])
    B = np.array([pl.B for pl in sol.plants])
    D = np.array([pl.D for pl in sol.plants])
    Ad, Bd = dt.zoh(A, B, sol.T)
    Rg = sol.R  # (Ng, J, n, n): R_0..R_{N-1}, or the steady R
    R_N, h_N = terminal(D, sol.S, r[N - 1], Rg, sol.horizon)

    def R_at(k: int) -> np.ndarray:
        if k == N:
            return R_N
        return Rg[0] if Rg.shape[0] == 1 else Rg[k]

    def h_at(k: int) -> np.ndarray:
        return h_N if k == N else sol.h[k]

    x = np.empty((N, J, n))
    u = np.empty((N, J, m))
    x[0] = x0
    # the tracker's state at N and costate lambda_k = R_k x_k + h_k, k = 1..N (warm start)
    xs = np.concatenate([sol.x_opt, (mv(Ad, sol.x_opt[-1]) + mv(Bd, sol.u_opt[-1]))[None]])
    t_solve, windows = 0.0, 0
    keep = WINDOW - OVERLAP
    k0 = 0
    while k0 < N:
        k1 = N if N - k0 <= WINDOW else k0 + WINDOW
        L = k1 - k0
        ks = np.arange(k0 + 1, k1 + 1)
        Rw = Rg[0][None] if Rg.shape[0] == 1 else None
        for j in range(J):
            end = L if k1 == N else keep
            if (shortcut and np.array_equal(x[k0, j], sol.x_opt[k0, j])
                    and np.all(np.abs(sol.u_opt[k0:k1, j]) <= umax[j])):
                u[k0:k0 + end, j] = sol.u_opt[k0:k0 + end, j]
                x[k0 + 1:min(k0 + end + 1, N), j] = xs[k0 + 1:min(k0 + end + 1, N), j]
                continue
            Rj = (np.broadcast_to(Rw[:, j], (L, n, n)) if Rw is not None else
                  np.stack([R_at(int(k))[j] for k in ks]))
            hj = np.stack([h_at(int(k))[j] for k in ks])
            lam = np.einsum("kno,ko->kn", Rj, xs[ks, j]) + hj
            t = time.perf_counter()
            xw, uw, _ = _window(Ad[j], Bd[j], D[j], sol.Q[j], sol.P[j], sol.T, r[k0:k1, j],
                                x[k0, j], float(umax[j]), R_at(k1)[j], h_at(k1)[j],
                                xs[ks, j], sol.u_opt[k0:k1, j], lam)
            t_solve += time.perf_counter() - t
            u[k0:k0 + end, j] = uw[:end]
            x[k0 + 1:min(k0 + end + 1, N), j] = xw[:min(end, N - 1 - k0)]
        windows += 1
        k0 = N if k1 == N else k0 + keep
    y = np.einsum("jpn,kjn->kjp", D, x)
    # the polished solution meets the bounds to rounding; clip that rounding away
    u = np.clip(u, -umax[None, :, None], umax[None, :, None])
    args = (Ad, Bd, D, sol.Q, sol.P, R_N, h_N, r, sol.T)
    at = np.abs(u) >= umax[None, :, None] * (1.0 - 1e-9)
    return Constrained(x=x, u=u, y=y, u_max=umax.copy(), cost=cost(*args, x, u),
                       cost_free=cost(*args, sol.x_opt, sol.u_opt),
                       active=int(at.any(axis=(1, 2)).sum()), solve_time=t_solve,
                       windows=windows)


def feedforward(sol, c: Constrained) -> np.ndarray:
    """u_ff_k = u*_k - G_k x*_k (N, J, m): the constrained law u*_k + G_k (x - x*_k) in the
    affine form u = G_k x + u_ff_k that the loop's predictions use."""
    from lqtrack.solution.solver import _law

    return c.u - _law(sol.G, c.x)


def axis_limits(values: list[float], J: int, where: str) -> np.ndarray:
    """u_max per axis from one value or J."""
    if len(values) not in (1, J):
        raise InputError(f"{where}: expected one value or {J} (one per axis), got {len(values)}")
    return np.broadcast_to(np.asarray(values, dtype=np.float64), (J,)).copy()


def refuse_delay(job, run) -> None:
    """The QP's plant is the ZOH model without the runtime's one-sample delay: with the delay
    the run would leave x*, u* from the first tick and reach the limit it was solved to keep."""
    if job.run_hardware(run)["delay"]:
        raise InputError("hardware.delay = true: the constrained optimum is solved for the "
                         "plant without the one-sample output delay; run it with delay = false "
                         "or use limits = 'time_scaling'")


def constrained_tables(job, run, reference, u_max: np.ndarray | None = None):
    """(Tables of law "constrained", Constrained) for the job's run on `reference`, with
    |u| <= u_max (J,) (default: the job's [constrained] u_max)."""
    from lqtrack.solution import solver
    from lqtrack.solution.laws import initial_state, model_plant, provenance, weights
    from lqtrack.tables import Tables

    N, J, T = reference.N, reference.J, reference.T
    refuse_delay(job, run)
    if u_max is None:
        u_max = axis_limits(job.constrained["u_max"], J, "constrained.u_max")
    Q, P, S = weights(job, run)
    model = model_plant(job)
    x0 = initial_state(job, reference)
    sol = solver.solve(model, reference, Q=Q, P=P, S=S, method="discrete",
                       horizon=run.horizon, x0=x0)
    r = np.asarray(reference.r, dtype=np.float64).reshape(N, J, model.p)
    c = solve_constrained(sol, r, u_max, sol.x_opt[0])
    m, p = model.m, model.p
    prov = provenance(job, run, Q=Q, P=P, S=S, method="discrete", horizon=run.horizon,
                      u_max=c.u_max.tolist(),
                      constrained={"cost": c.cost.tolist(), "cost_unconstrained":
                                   c.cost_free.tolist(), "samples_at_limit": c.active,
                                   "windows": c.windows})
    tab = Tables(law="constrained", T=T, t0=reference.t0, G=sol.G, F=np.zeros((J, m, p)),
                 Kv=np.zeros((J, m, p)), r=r, u_ff=feedforward(sol, c), h=None, x_opt=c.x,
                 y_opt=c.y, u_opt=c.u, states=model.n, provenance=prov)
    return tab, c
