"""Exact sampled solution of the continuous-time tracking problem (15)-(19).

Between two samples the reference is taken affine, r(t) = r_k + (t - t_k) d_k. Adding r and
its slope d to the state makes every interval an LTI system, so one matrix exponential per
problem gives the exact step from sample to sample:

- Riccati (15)-(16) and h (17)-(18) together, near t_f where G varies: the Hamiltonian system
  x' = A x - B P^-1 B^T lam, lam' = -D^T Q D x - A^T lam + D^T Q r with lam = R x + h, run
  backwards one step by Psi = expm(-Z T) (a Mobius/Radon step for R, affine for h);
- once R has converged to the algebraic solution, G is constant and the adjoint (17) with
  affine r is a constant-coefficient recursion h_k = Phi h_{k+1} + E1 r_{k+1} + E0 r_k,
  run for all remaining samples at once (scan.backward);
- the optimal trajectory (19) forwards the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm as scipy_expm
from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov

from lqtrack import _runtime
from lqtrack.errors import SolverError
from lqtrack.job.validate import algebraic_riccati, steady_state_solvable, symmetric
from lqtrack.solution import doubling, scan

_CONVERGED = 1e-13  # relative distance of R(t) to the algebraic solution at which G is constant


@dataclass
class Problem:
    """Per-axis matrices, stacked over the J axes."""

    A: np.ndarray  # (J, n, n)
    B: np.ndarray  # (J, n, m)
    D: np.ndarray  # (J, p, n)
    Q: np.ndarray  # (J, p, p)
    P: np.ndarray  # (J, m, m)
    S: np.ndarray  # (J, p, p)
    r: np.ndarray  # (N, J, p)
    T: float
    psi: np.ndarray | None = None  # cached Hamiltonian step, see _hamiltonian_step

    def axis(self, j: int) -> Problem:
        """The sub-problem of axis j alone (J = 1)."""
        sl = slice(j, j + 1)
        return Problem(
            self.A[sl],
            self.B[sl],
            self.D[sl],
            self.Q[sl],
            self.P[sl],
            self.S[sl],
            self.r[:, sl],
            self.T,
        )

    @property
    def shape(self) -> tuple[int, int, int, int, int]:
        J, n, m = self.B.shape
        return self.r.shape[0], J, n, m, self.D.shape[1]


def tr(M: np.ndarray) -> np.ndarray:
    return M.swapaxes(-1, -2)


def mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product over leading axes."""
    return np.matmul(M, x[..., None])[..., 0]


def are(pb: Problem, check: bool) -> np.ndarray | None:
    """Stabilizing solution of the algebraic Riccati equation (15) with R' = 0, per axis.

    With check=True an unsolvable axis raises SolverError; otherwise None is returned.
    check=False: the batched doubling's answer when it has one (as discrete.dare).
    """
    DQD = tr(pb.D) @ pb.Q @ pb.D
    if not check:
        X = doubling.care(pb.A, pb.B, DQD, pb.P)
        if X is not None:
            return X
    out = []
    for j in range(pb.B.shape[0]):
        try:
            steady_state_solvable(pb.A[j], pb.B[j], pb.D[j], pb.Q[j], j, discrete=False)
        except SolverError:
            if check:
                raise
            return None
        X = doubling.care(pb.A[j : j + 1], pb.B[j : j + 1], DQD[j : j + 1], pb.P[j : j + 1])
        if X is not None:
            out.append(X[0])
            continue
        args = (pb.A[j], pb.B[j], DQD[j], pb.P[j])
        R = algebraic_riccati(solve_continuous_are, args, j, check)
        if R is None:
            return None
        out.append(R)
    return np.array(out)


def expm(M: np.ndarray) -> np.ndarray:
    """e^M for every matrix of a stack (..., s, s): scipy's. (Eigen's Pade expm, tried compiled,
    was as close in norm but lost up to 1e-6 relative in the small entries of the Hamiltonian
    steps, x <- lam and the reference columns, and with them 2.7e-12 of h against the exact
    per-step loop, where scipy's gives 2e-14: tests/test_solver_small.py.)"""
    return scipy_expm(M)


def eigvals(M: np.ndarray) -> np.ndarray:
    """Eigenvalues (J, n), in no particular order, of a stack (J, n, n): compiled (Eigen's real
    Schur form), numpy's where that does not converge or an entry is not finite."""
    w = _runtime.small_eigvals(M)
    return np.linalg.eigvals(M) if w is None else w


def solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^-1 B for equally stacked A (..., n, n), B (..., n, k) (compiled: numpy's per-matrix
    dispatch was the cost on thousands of small systems); broadcasting ones by numpy."""
    if A.shape[:-2] == B.shape[:-2]:
        return _runtime.solve_stack(A, B)
    return np.linalg.solve(A, B)


def gain(pb: Problem, R: np.ndarray) -> np.ndarray:
    """G = -P^-1 B^T R (14); R (..., J, n, n) -> (..., J, m, n)."""
    return -solve(pb.P, tr(pb.B)) @ R


def adjoint_steps(pb: Problem, Ac: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact backward step of (17) for constant Ac: h_k = Phi h_{k+1} + E1 r_{k+1} + E0 r_k."""
    J, n, _ = Ac.shape
    p = pb.D.shape[1]
    T = pb.T
    DQ = tr(pb.D) @ pb.Q
    # backward time s = t_{k+1} - t: dh/ds = Ac^T h - D^T Q rho, drho/ds = -d, dd/ds = 0
    Mb = np.zeros((J, n + 2 * p, n + 2 * p))
    Mb[:, :n, :n] = tr(Ac)
    Mb[:, :n, n : n + p] = -DQ
    Mb[:, n : n + p, n + p :] = -np.eye(p)
    E = expm(Mb * T)
    Phi = E[:, :n, :n]
    E1 = E[:, :n, n : n + p] + E[:, :n, n + p :] / T
    E0 = -E[:, :n, n + p :] / T
    return Phi, E1, E0


def forward_steps(
    pb: Problem, Ac: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact forward step of (19) for constant Ac, h following (17) inside the interval:
    x_{k+1} = Phi x_k + Fh h_k + F0 r_k + F1 r_{k+1}."""
    J, n, _ = Ac.shape
    p = pb.D.shape[1]
    T = pb.T
    Sig = pb.B @ solve(pb.P, tr(pb.B))
    DQ = tr(pb.D) @ pb.Q
    size = 2 * n + 2 * p
    Z = np.zeros((J, size, size))
    Z[:, :n, :n] = Ac
    Z[:, :n, n : 2 * n] = -Sig
    Z[:, n : 2 * n, n : 2 * n] = -tr(Ac)
    Z[:, n : 2 * n, 2 * n : 2 * n + p] = DQ
    Z[:, 2 * n : 2 * n + p, 2 * n + p :] = np.eye(p)
    F = expm(Z * T)
    Fr, Fd = F[:, :n, 2 * n : 2 * n + p], F[:, :n, 2 * n + p :]
    return F[:, :n, :n], F[:, :n, n : 2 * n], Fr - Fd / T, Fd / T


def h_constant(
    pb: Problem, Ac: np.ndarray, k_end: int, h_end: np.ndarray, out: np.ndarray | None = None,
    taps=(),
) -> np.ndarray:
    """h_0..h_{k_end} from h_{k_end} with the constant closed loop Ac -> (k_end+1, J, n)
    (written into `out` when given; taps: scan.Tap products of h filled on the way)."""
    Phi, E1, E0 = adjoint_steps(pb, Ac)
    return scan.backward_affine(Phi, E1, E0, pb.r[: k_end + 1], h_end, out, taps, "h")


def x_constant(
    pb: Problem,
    Ac: np.ndarray,
    x0: np.ndarray,
    h: np.ndarray,
    k_end: int,
    out: np.ndarray | None = None,
    taps=(),
) -> np.ndarray:
    """x_0..x_{k_end} of (19) from x0 with constant Ac and the sampled exact h (taps as for
    h_constant)."""
    Phi, Fh, F0, F1 = forward_steps(pb, Ac)
    r = pb.r
    terms = [(Fh, h[:k_end]), (F0, r[:k_end]), (F1, r[1 : k_end + 1])]
    return scan.forward_terms(Phi, terms, x0, out, taps, "x_opt")


def substeps(pb: Problem) -> int:
    """Sub-samples per sample so that the Hamiltonian's growing modes stay below e^2 per step
    (beyond that the one-step exponentials lose digits to cancellation)."""
    J, n, _ = pb.A.shape
    H = np.empty((J, 2 * n, 2 * n))
    H[:, :n, :n] = pb.A
    H[:, :n, n:] = -(pb.B @ solve(pb.P, tr(pb.B)))
    H[:, n:, :n] = -(tr(pb.D) @ pb.Q @ pb.D)
    H[:, n:, n:] = -tr(pb.A)
    worst = float(np.abs(eigvals(H).real).max())
    return max(1, int(np.ceil(worst * pb.T / 2.0)))


def _hamiltonian_step(pb: Problem) -> np.ndarray:
    """Psi = expm(-Z T) (computed once per problem)"""
    if pb.psi is None:
        pb.psi = _hamiltonian_exp(pb)
    return pb.psi


def _hamiltonian_exp(pb: Problem) -> np.ndarray:
    """Psi = expm(-Z T): the exact backward step of [x; lam; r; d] over one sample, where
    x' = A x - B P^-1 B^T lam, lam' = -D^T Q D x - A^T lam + D^T Q r, r' = d, d' = 0."""
    J, n, _ = pb.A.shape
    p = pb.D.shape[1]
    Sig = pb.B @ solve(pb.P, tr(pb.B))
    DQ = tr(pb.D) @ pb.Q
    size = 2 * n + 2 * p
    Z = np.zeros((J, size, size))
    Z[:, :n, :n] = pb.A
    Z[:, :n, n : 2 * n] = -Sig
    Z[:, n : 2 * n, :n] = -DQ @ pb.D
    Z[:, n : 2 * n, n : 2 * n] = -tr(pb.A)
    Z[:, n : 2 * n, 2 * n : 2 * n + p] = DQ
    Z[:, 2 * n : 2 * n + p, 2 * n + p :] = np.eye(p)
    return expm(-Z * pb.T)


def _mobius(Psi: np.ndarray, R_next: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """One exact backward Riccati step R_k = (Psi21 + Psi22 R_{k+1})(Psi11 + Psi12 R_{k+1})^-1;
    returns (R_k, M_k = Psi11 + Psi12 R_{k+1}). Works on any leading batch axes."""
    M = Psi[..., :n, :n] + Psi[..., :n, n : 2 * n] @ R_next
    Nn = Psi[..., n : 2 * n, :n] + Psi[..., n : 2 * n, n : 2 * n] @ R_next
    R = tr(solve(tr(M), tr(Nn)))
    return 0.5 * (R + tr(R)), M


def _mobius_residual(Psi: np.ndarray, Ri: np.ndarray, n: int) -> np.ndarray:
    """Per axis, the largest |_mobius(Psi, Ri[i]) - Ri[i+1]| over a window Ri (L+1, J, n, n)
    (compiled for n <= 8: one pass, no (L, J, n, n) temporaries)."""
    if n <= 8:
        return _runtime.small_mobius_residual(Psi, Ri)
    step, _ = _mobius(Psi, Ri[:-1], n)
    return np.abs(step - Ri[1:]).max(axis=(0, 2, 3))


def _riccati_closed_form(pb: Problem, R_inf: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """R(t_k) on the time-varying part from the explicit solution of (15)-(16).

    With X = R - R_inf, Ac = A - B P^-1 B^T R_inf and tau = t_f - t:
        X(tau) = e^{Ac^T tau} X0 (I + W(tau) X0)^-1 e^{Ac tau},  X0 = D^T S D - R_inf,
        W(tau) = W_inf - e^{Ac tau} W_inf e^{Ac^T tau},  Ac W_inf + W_inf Ac^T = -B P^-1 B^T,
    which only involves decaying exponentials. Returns (R (L+1, J, n, n) for tau = i T,
    i = 0..L, i_conv (J,): from i_conv on the axis is within _CONVERGED of R_inf, or -1 if it
    never gets there), or None when the formula does not apply (the caller then iterates the
    exact step instead).
    """
    N, J = pb.r.shape[0], pb.A.shape[0]
    Sig = pb.B @ solve(pb.P, tr(pb.B))
    Ac = pb.A - Sig @ R_inf
    X0 = tr(pb.D) @ pb.S @ pb.D - R_inf
    alpha = float(eigvals(Ac).real.max())
    if not alpha < 0.0:
        return None
    W_inf = doubling.lyapunov(Ac, Sig)
    if W_inf is None:
        W_inf = np.array([solve_continuous_lyapunov(Ac[j], -Sig[j]) for j in range(J)])
    Phi = expm(Ac * pb.T)
    # the decay length to 1e-16 (1000x below _CONVERGED); terminal_correction doubles the
    # window where an axis has not converged within it, so the convergence test decides
    L = min(N - 1, int(np.ceil(np.log(1e-16) / (2.0 * alpha * pb.T))) + 16)
    out = terminal_correction(Phi, W_inf, X0, R_inf, L, N - 1)
    if out is None:
        return None
    R, i_conv = out
    R[0] = tr(pb.D) @ pb.S @ pb.D  # (16) exactly
    return R, i_conv


def terminal_correction(Phi: np.ndarray, W_inf: np.ndarray, X0: np.ndarray, R_inf: np.ndarray,
                        L: int, L_max: int) -> tuple[np.ndarray, np.ndarray] | None:
    """R_inf + X_i, X_i = (Phi^T)^i X0 (I + W_i X0)^-1 Phi^i, W_i = W_inf - Phi^i W_inf (Phi^T)^i,
    for i = 0..L, the window L doubled (up to L_max) until every axis has converged within it:
    the closed form of the continuous (15)-(16) and of the discrete Riccati difference equation
    alike. Returns (R (L+1, J, n, n), i_conv (J,), -1 where an axis never converges), or None
    where the formula breaks down (a singular I + W X0, a non-finite R)
    (the powers Phi^i by doubling: Phi^(k + 2^d) = Phi^k Phi^(2^d)). Compiled
    (bindings/small_solve.cpp): a few (n, n) products per sample and axis."""
    return _runtime.small_terminal_correction(Phi, W_inf, X0, R_inf, int(L), int(L_max),
                                              _CONVERGED)


def riccati_finite(pb: Problem, R_inf: np.ndarray | None) -> tuple[np.ndarray, int, np.ndarray]:
    """R(t_k) of (15)-(16) on the grid from t_f = t_{N-1}.

    Returns (tail, k_lo, k_switch): tail = R[k_lo:] (N - k_lo, J, n, n); for k <= k_switch[j]
    axis j has converged and R = R_inf there (k_switch[j] = 0 if it never converges);
    k_lo = min(k_switch), so R = R_inf on every axis before k_lo.
    """
    N = pb.r.shape[0]
    J, n, _ = pb.A.shape
    Psi = _hamiltonian_step(pb)
    if R_inf is not None:
        cf = _riccati_closed_form(pb, R_inf)
        if cf is not None:
            Ri, i_conv = cf
            L = Ri.shape[0] - 1
            # the explicit formula must satisfy the exact one-step map to rounding
            err = _mobius_residual(Psi, Ri, n)
            if np.all(err <= 1e-11 * np.abs(R_inf).max(axis=(1, 2))):
                k_switch = np.where(i_conv >= 0, N - 1 - i_conv, 0)
                k_lo = int(k_switch.min())
                tail = Ri[::-1][k_lo - (N - 1 - L) :].copy()
                for j in range(J):
                    if i_conv[j] >= 0:
                        tail[: k_switch[j] - k_lo + 1, j] = R_inf[j]
                return tail, k_lo, k_switch
    # general case: iterate the exact Mobius step, stopping once every axis has converged
    R = np.empty((N, J, n, n))
    R[N - 1] = tr(pb.D) @ pb.S @ pb.D
    k_switch = np.zeros(J, dtype=int)
    done = np.zeros(J, dtype=bool)
    scale = None if R_inf is None else np.abs(R_inf).max(axis=(1, 2))
    for k in range(N - 2, -1, -1):
        R[k], _ = _mobius(Psi, R[k + 1], n)
        if scale is not None:
            now = ~done & (np.abs(R[k] - R_inf).max(axis=(1, 2)) <= _CONVERGED * scale)
            k_switch[now] = k
            done |= now
            if done.all():
                break
    k_lo = int(k_switch.min())
    tail = R[k_lo:]
    for j in range(J):
        if done[j]:
            tail[: k_switch[j] - k_lo + 1, j] = R_inf[j]
    return tail, k_lo, k_switch


def _tv_terms(pb: Problem, k_lo: int):
    n = pb.A.shape[1]
    Psi = _hamiltonian_step(pb)
    r1 = pb.r[k_lo + 1 :]
    d = (r1 - pb.r[k_lo:-1]) / pb.T
    # w = Psi1r r_{k+1} + Psi1d d_k, v = Psi2r r_{k+1} + Psi2d d_k (L, J, n): one product
    wv = scan.apply(Psi[:, : 2 * n, 2 * n :], np.concatenate([r1, d], axis=-1))
    return Psi, wv[..., :n], wv[..., n:]


def time_varying_h(pb: Problem, tail: np.ndarray, k_lo: int, h: np.ndarray) -> None:
    """Exact h (17) on samples k_lo..N-2 where G varies, in place from h[N-1] (18).

    With lam = R x + h in the Hamiltonian step (x_k = M_k x_{k+1} + c_k,
    c_k = Psi12 h_{k+1} + w_k; w_k, v_k carry r_{k+1} and the slope d_k):
        h_k = (Psi22 - R_k Psi12) h_{k+1} + v_k - R_k w_k.
    """
    N = pb.r.shape[0]
    n = pb.A.shape[1]
    if k_lo >= N - 1:
        return
    Psi, w, v = _tv_terms(pb, k_lo)
    if n <= 8:  # compiled, one pass without temporaries
        Phi_h, b = _runtime.small_tv_terms(Psi, tail, w, v, False)
    else:
        Rk = tail[:-1]  # R_k for k = k_lo..N-2
        Phi_h = Psi[:, n : 2 * n, n : 2 * n] - Rk @ Psi[:, :n, n : 2 * n]  # (L, J, n, n)
        b = v - mv(Rk, w)
    scan.tv_backward(Phi_h, b, h[N - 1], out=h[k_lo:], name="h")


def time_varying_x(pb: Problem, tail: np.ndarray, k_lo: int, h: np.ndarray, x: np.ndarray) -> None:
    """Exact x (19) forwards from x[k_lo]: x_{k+1} = M_k^-1 (x_k - c_k), in place."""
    N = pb.r.shape[0]
    n = pb.A.shape[1]
    if k_lo >= N - 1:
        return
    Psi, w, _ = _tv_terms(pb, k_lo)
    if n <= 8:  # compiled, one pass without temporaries
        Minv, d = _runtime.small_tv_terms(Psi, tail, h[k_lo + 1 :], w, True)
        scan.tv_forward(Minv, d, x[k_lo], out=x[k_lo:], name="x_opt")
        return
    M = Psi[:, :n, :n] + Psi[:, :n, n : 2 * n] @ tail[1:]  # M_k from R_{k+1}
    c = mv(Psi[:, :n, n : 2 * n], h[k_lo + 1 :]) + w
    rhs = np.empty((*M.shape[:-1], n + 1))  # M_k^-1 [I, c_k] in one solve
    rhs[..., :n] = np.eye(n)
    rhs[..., n] = c
    sol = solve(M, rhs)
    scan.tv_forward(sol[..., :n], -sol[..., n], x[k_lo], out=x[k_lo:], name="x_opt")


def weights_checked(pb: Problem) -> None:
    """Symmetrise the weights in place, all axes at once; an axis that is not symmetric to
    rounding is refused by job.validate.symmetric (validation of definiteness is done by the
    caller)."""
    for name in ("Q", "P", "S"):
        M = getattr(pb, name)
        if M.shape[-1] == 1:  # 1 x 1: symmetric as it is
            continue
        Mt = tr(M)
        scale = np.maximum(1.0, np.abs(M).max(axis=(1, 2)))
        bad = np.flatnonzero(np.abs(M - Mt).max(axis=(1, 2)) > 1e-10 * scale)
        if bad.size:
            symmetric(M[bad[0]], name, int(bad[0]))
        M[...] = 0.5 * (M + Mt)
