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
from scipy.linalg import solve_discrete_are

from lqtrack import _runtime
from lqtrack.errors import SolverError
from lqtrack.job.validate import algebraic_riccati, finite, steady_state_solvable
from lqtrack.solution import doubling, scan
from lqtrack.solution.continuous import Problem, eigvals, expm, mv, solve, terminal_correction, tr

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
    """Stabilizing solution of the discrete algebraic Riccati equation, per axis.

    check=False (the finite horizon, where R_inf only shortcuts the sweep): the batched
    doubling's answer when it has one (it is stabilizing with a small residual, see
    lqtrack.solution.doubling); else, and always for check=True, each axis checked and
    solved on its own, so that a failure names its axis."""
    T = pb.T
    DQD = T * tr(pb.D) @ pb.Q @ pb.D
    if not check:
        X = doubling.dare(Ad, Bd, DQD, T * pb.P)
        if X is not None:
            return X
    out = []
    for j in range(Ad.shape[0]):
        try:
            steady_state_solvable(Ad[j], Bd[j], pb.D[j], pb.Q[j], j, discrete=True)
        except SolverError:
            if check:
                raise
            return None
        X = doubling.dare(Ad[j : j + 1], Bd[j : j + 1], DQD[j : j + 1], T * pb.P[j : j + 1])
        if X is not None:
            out.append(X[0])
            continue
        args = (Ad[j], Bd[j], DQD[j], T * pb.P[j])
        R = algebraic_riccati(solve_discrete_are, args, j, check)
        if R is None:
            return None
        out.append(R)
    return np.array(out)


def gains(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, R_next: np.ndarray):
    """G_k and the feedforward map Kff_k = -W_k^-1 Bd^T from R_{k+1}."""
    BtR = tr(Bd) @ R_next
    W = pb.T * pb.P + BtR @ Bd
    n = Ad.shape[-1]
    rhs = np.concatenate(np.broadcast_arrays(BtR @ Ad, tr(Bd)), axis=-1)
    GK = -solve(W, rhs)  # both from one factorisation of W
    return GK[..., :n], GK[..., n:]


def h_constant(pb: Problem, Ac: np.ndarray, k_end: int, h_end: np.ndarray,
               out: np.ndarray | None = None, taps=()) -> np.ndarray:
    """h_0..h_{k_end} from h_{k_end}: h_k = Ac^T h_{k+1} - T D^T Q r_k (into `out`; taps:
    scan.Tap products of h filled on the way)."""
    DQT = pb.T * tr(pb.D) @ pb.Q
    return scan.backward_terms(tr(Ac), [(-DQT, pb.r[:k_end])], h_end, out, taps, "h")


def finite_sweep(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, R_inf: np.ndarray | None):
    """Backward Riccati difference sweep; stops when R_k reaches the DARE solution or stops
    changing.

    Returns (k_switch (J,), G (N, J, m, n), Kff (N, J, m, n), R (N+1, J, n, n), h (N+1, J, n)).
    For axis j everything at k >= k_switch[j] is final; R[:k_switch[j] + 1, j] is R_inf (or
    the fixed point) and G, Kff before k_switch[j] are its constant gains; the caller fills
    the earlier h. (finite_sweep_closed leaves R and Kff before min(k_switch) unwritten but
    for their first row: callers read those constant rows from row 0.)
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
    finite("h", h[int(k_switch.min()):])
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
    return trajectory(Ad, Bd, None, G, uff, x0, k_switch)[0]


def trajectory(Ad, Bd, D, G, uff, x0, k_switch):
    """simulate's x and, for D (J, p, n) given, y = D x and u = G x + uff filled on the way
    -> (x, y, u) (y, u None without D)."""
    N = uff.shape[0]
    x = np.empty((N, *x0.shape))
    y = u = None
    # every axis at its constant gain up to the first switch, then each with its G_k (which
    # repeats G_0 up to the axis's own switch): one compiled pass each
    lo = N - 1 if G.shape[0] == 1 else min(N - 1, int(k_switch.min()))
    head = lo + 1 if lo == N - 1 else lo  # rows whose outputs the first pass fills
    taps, rest = [], []
    if D is not None:
        y, u = np.empty((N, *D.shape[:2])), np.empty(uff.shape)
        taps = [scan.Tap(D, y[:head], name="y_opt"),
                scan.Tap(G[0], u[:head], add=uff[:head], name="u_opt")]
        rest = [scan.Tap(D, y[lo:], name="y_opt"),
                scan.Tap(G[lo:], u[lo:], add=uff[lo:], name="u_opt")]
    scan.forward_terms(Ad + Bd @ G[0], [(Bd, uff[:lo])], x0, out=x[: lo + 1], taps=taps,
                       name="x_opt")
    if lo < N - 1:
        scan.forward_terms(Ad + Bd @ G[lo : N - 1], [(Bd, uff[lo : N - 1])], x[lo], out=x[lo:],
                           taps=rest, name="x_opt")
    return x, y, u


def _riccati_closed_form(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, R_inf: np.ndarray):
    """R_{N-i}, i = 0..L, of the Riccati difference equation in closed form.

    With X_k = R_k - R_inf, Ac = Ad + Bd G_inf, W = T P + Bd^T R_inf Bd and S = Bd W^-1 Bd^T,
    the difference equation is X_k = Ac^T X_{k+1} (I + S X_{k+1})^-1 Ac, whose solution is
        X_{N-i} = (Ac^T)^i X_0 (I + L_i X_0)^-1 Ac^i,   L_i = L_inf - Ac^i L_inf (Ac^T)^i,
    L_inf = Ac L_inf Ac^T + S (discrete Lyapunov), X_0 = D^T S D - R_inf: only decaying powers.
    Returns (R (L+1, J, n, n), i_conv (J,): from i_conv on, the axis is within _CONVERGED of
    R_inf, -1 if never), or None where it does not apply (the caller then sweeps).
    """
    N, J = pb.r.shape[0], Ad.shape[0]
    G_inf, _ = gains(pb, Ad, Bd, R_inf)
    Ac = Ad + Bd @ G_inf
    W = pb.T * pb.P + tr(Bd) @ R_inf @ Bd
    Sg = Bd @ solve(W, tr(Bd))
    rho = float(np.abs(eigvals(Ac)).max())
    if not 0.0 < rho < 1.0:
        return None
    L_inf = doubling.stein(Ac, Sg)
    if L_inf is None:
        from scipy.linalg import solve_discrete_lyapunov

        L_inf = np.array([solve_discrete_lyapunov(Ac[j], Sg[j]) for j in range(J)])
    X0 = tr(pb.D) @ pb.S @ pb.D - R_inf
    # the decay length to 1e-16, doubled by terminal_correction where it is too short (see
    # continuous._riccati_closed_form)
    L = min(N, int(np.ceil(np.log(1e-16) / (2.0 * np.log(rho)))) + 16)
    out = terminal_correction(Ac, L_inf, X0, R_inf, L, N)
    if out is None:
        return None
    R, i_conv = out
    R[0] = tr(pb.D) @ pb.S @ pb.D  # R_N exactly
    return R, i_conv


def _window_gains(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, Qd: np.ndarray,
                  Rrev: np.ndarray):
    """G_k, Kff_k from R_{k+1} on the window Rrev = R_{N-Lc}..R_N, and per axis the largest
    residual of the one-step map, |R_k of the difference equation from R_{k+1} - Rrev|
    (compiled for n, m <= 8: one pass, no (Lc, J, n, n) temporaries)."""
    Pd = pb.T * pb.P
    n, m = Bd.shape[1:]
    if n <= 8 and m <= 8:
        return _runtime.small_dare_window(Ad, Bd, Qd, Pd, Rrev)
    Gt, Kt = gains(pb, Ad, Bd, Rrev[1:])  # G_k, Kff_k from R_{k+1}, k = N-Lc..N-1
    Act = Ad + Bd @ Gt
    Rk = Qd + tr(Act) @ Rrev[1:] @ Act + tr(Gt) @ Pd @ Gt
    return Gt, Kt, np.abs(0.5 * (Rk + tr(Rk)) - Rrev[:-1]).max(axis=(0, 2, 3))


def finite_sweep_closed(pb: Problem, Ad: np.ndarray, Bd: np.ndarray, R_inf: np.ndarray | None):
    """finite_sweep's results (same contract) from the closed form of R and one batched gain
    and adjoint pass (scan.tv_backward) instead of a Python step per sample; finite_sweep
    itself where the closed form does not apply or does not satisfy the one-step map."""
    if R_inf is None:
        return finite_sweep(pb, Ad, Bd, R_inf)
    cf = _riccati_closed_form(pb, Ad, Bd, R_inf)
    if cf is None:
        return finite_sweep(pb, Ad, Bd, R_inf)
    Ri, i_conv = cf
    N, J, n, m, _ = pb.shape
    Lc = Ri.shape[0] - 1  # Ri[i] = R_{N-i}
    Rrev = Ri[::-1]  # R_{N-Lc}..R_N
    T = pb.T
    DQT = T * tr(pb.D) @ pb.Q
    Gt, Kt, err = _window_gains(pb, Ad, Bd, DQT @ pb.D, Rrev)
    if not np.all(err <= 1e-11 * np.abs(R_inf).max(axis=(1, 2))):
        return finite_sweep(pb, Ad, Bd, R_inf)
    k_switch = np.where(i_conv >= 0, N - i_conv, 0)
    lo = int(k_switch.min())
    G = np.empty((N, J, m, n))
    Kff = np.empty((N, J, m, n))
    R = np.empty((N + 1, J, n, n))
    h = np.empty((N + 1, J, n))
    off = N - Lc
    G[off:], Kff[off:], R[off:] = Gt, Kt, Rrev
    Gc, Kc = gains(pb, Ad, Bd, R_inf)
    if lo > 0:  # every axis converged: G in full (a table), R and Kff once (see finite_sweep)
        R[0], R[lo] = R_inf, R_inf
        scan.fill_rows(G[:lo], Gc)
        Kff[0] = Kc
    for j in range(J):
        ks = int(k_switch[j])
        if i_conv[j] >= 0 and ks > lo:
            R[lo : ks + 1, j] = R_inf[j]
            G[lo:ks, j], Kff[lo:ks, j] = Gc[j], Kc[j]
    # h_k = Ac_k^T h_{k+1} - T D^T Q r_k on lo..N-1 (axes converged later than lo are filled
    # by the caller with their constant gain, as after finite_sweep)
    Ac_lo = Ad + Bd @ G[lo:]
    c = -np.einsum("jap,kjp->kja", DQT, pb.r[lo:])
    h[N] = -mv(tr(pb.D) @ pb.S, pb.r[N - 1])
    scan.tv_backward(tr(Ac_lo), c, h[N], out=h[lo:], name="h")
    return k_switch, G, Kff, R, h
