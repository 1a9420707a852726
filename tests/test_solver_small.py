"""The compiled small-problem path of lqtrack.solve (bindings/small_solve.cpp: the doubling ARE,
Lyapunov and Stein solvers, the closed-form terminal correction, stacked solves) against
independent references: scipy's solve_continuous_are / solve_discrete_are, and per-step loops
written here from the equations (scipy's expm for the exact steps), on random stable and
marginal plants of 1-6 states, several axes each."""

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are, solve_discrete_are

import lqtrack
from lqtrack import _runtime
from lqtrack.model import plants
from lqtrack.model import references as refs

TOL = 1e-10
J = 3


def _close(got, want, what):
    err = np.abs(got - want).max() / np.abs(want).max()
    assert err <= TOL, f"{what}: relative error {err:.3g}"


def _plant(rng, n, m, kind):
    """A stable (eigenvalues in -[0.5, 3]) or marginal (integrator chain, or an undamped
    oscillator, eigenvalues on the imaginary axis) plant with random B, D."""
    if kind == "stable":
        V = rng.normal(size=(n, n)) + 2.0 * np.eye(n)
        A = V @ np.diag(-rng.uniform(0.5, 3.0, n)) @ np.linalg.inv(V)
    elif n >= 2 and rng.uniform() < 0.5:
        w = rng.uniform(0.5, 3.0)
        A = np.zeros((n, n))
        A[:2, :2] = [[0.0, w], [-w, 0.0]]
        A[2:, 2:] = np.diag(np.ones(n - 3), 1) if n > 3 else 0.0
    else:
        A = np.diag(np.ones(n - 1), 1) if n > 1 else np.zeros((1, 1))
    return plants.lti(A, rng.normal(size=(n, m)), rng.normal(size=(1, n)))


def _problems():
    rng = np.random.default_rng(20261221)
    for n in range(1, 7):
        for kind in ("stable", "marginal"):
            m = 1 + (n + (kind == "marginal")) % 2
            yield (f"n{n}-{kind}", [_plant(rng, n, m, kind) for _ in range(J)],
                   10.0 ** rng.uniform(0, 3, J), rng.uniform(0.5, 2.0, J), rng.uniform(0, 3, J),
                   rng.normal(size=(J, n)), int(rng.integers(150, 400)), rng)


PROBLEMS = list(_problems())


def _reference(N, T, rng):
    t = np.arange(N) * T
    return refs.samples(np.sin(rng.uniform(0.5, 2.0, J) * t[:, None] + rng.uniform(0, 6, J)), T)


def _weights(q, p, s, n, m):
    return [qi * np.eye(1) for qi in q], [pi * np.eye(m) for pi in p], [si * np.eye(1) for si in s]


def _loop_continuous(pl, q, p, s, r, x0, T):
    """Backwards: R_k, h_k by the exact step Psi = expm(-Z T) of [x; lam; r; d] (lam = R x + h,
    r affine between samples); forwards: x_{k+1} from expm(Z T) [x_k; lam_k; r_k; d_k]."""
    A, B, D = pl.A, pl.B, pl.D
    n, m = B.shape
    Pm = p * np.eye(m)
    Z = np.zeros((2 * n + 2, 2 * n + 2))
    Z[:n, :n], Z[:n, n : 2 * n] = A, -B @ np.linalg.solve(Pm, B.T)
    Z[n : 2 * n, :n], Z[n : 2 * n, n : 2 * n] = -q * D.T @ D, -A.T
    Z[n : 2 * n, 2 * n] = q * D[0]
    Z[2 * n, 2 * n + 1] = 1.0
    Psi, Fwd = expm(-Z * T), expm(Z * T)
    N = r.size
    R = np.empty((N, n, n))
    h = np.empty((N, n))
    R[-1], h[-1] = s * D.T @ D, -s * D[0] * r[-1]  # (16), (18)
    for k in range(N - 2, -1, -1):
        z = np.array([r[k + 1], (r[k + 1] - r[k]) / T])
        Mk = Psi[:n, :n] + Psi[:n, n : 2 * n] @ R[k + 1]
        Nk = Psi[n : 2 * n, :n] + Psi[n : 2 * n, n : 2 * n] @ R[k + 1]
        R[k] = np.linalg.solve(Mk.T, Nk.T).T
        R[k] = 0.5 * (R[k] + R[k].T)
        # with x_{k+1} = 0: x_k = Psi12 h_{k+1} + w_k, lam_k = Psi22 h_{k+1} + v_k = R_k x_k + h_k
        xk = Psi[:n, n : 2 * n] @ h[k + 1] + Psi[:n, 2 * n :] @ z
        lk = Psi[n : 2 * n, n : 2 * n] @ h[k + 1] + Psi[n : 2 * n, 2 * n :] @ z
        h[k] = lk - R[k] @ xk
    x = np.empty((N, n))
    x[0] = x0
    for k in range(N - 1):
        z = np.array([r[k], (r[k + 1] - r[k]) / T])
        x[k + 1] = Fwd[:n, :n] @ x[k] + Fwd[:n, n : 2 * n] @ (R[k] @ x[k] + h[k]) + \
            Fwd[:n, 2 * n :] @ z
    G = -np.linalg.solve(Pm, B.T @ R)
    return G, h, -np.linalg.solve(Pm, B.T @ h.T).T, x


def _loop_discrete(pl, q, p, s, r, x0, T):
    """The Riccati difference equation and the adjoint of lqtrack.solution.discrete's
    docstring, one step per sample, on the ZOH plant from scipy's expm."""
    A, B, D = pl.A, pl.B, pl.D
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    Ad, Bd = E[:n, :n], E[:n, n:]
    N = r.size
    R = s * D.T @ D
    h = -s * D[0] * r[-1]
    G = np.empty((N, m, n))
    uff = np.empty((N, m))
    hs = np.empty((N + 1, n))
    hs[N] = h
    for k in range(N - 1, -1, -1):
        W = T * p * np.eye(m) + Bd.T @ R @ Bd
        G[k] = -np.linalg.solve(W, Bd.T @ R @ Ad)
        uff[k] = -np.linalg.solve(W, Bd.T @ hs[k + 1])
        Ac = Ad + Bd @ G[k]
        R = T * q * D.T @ D + Ac.T @ R @ Ac + G[k].T @ (T * p * np.eye(m)) @ G[k]
        R = 0.5 * (R + R.T)
        hs[k] = Ac.T @ hs[k + 1] - T * q * D[0] * r[k]
    x = np.empty((N, n))
    x[0] = x0
    for k in range(N - 1):
        x[k + 1] = Ad @ x[k] + Bd @ (G[k] @ x[k] + uff[k])
    return G, hs[:N], uff, x


def _equals_the_loops(pls, q, p, s, x0, ref, T, method):
    """solve's G, h, u_ff and x_opt on every axis against the per-step loop of the method."""
    n, m = pls[0].n, pls[0].m
    Q, P, S = _weights(q, p, s, n, m)
    sol = lqtrack.solve(pls, ref, Q=Q, P=P, S=S, method=method, x0=x0)
    loop = _loop_continuous if method == "continuous" else _loop_discrete
    for j in range(J):
        G, h, uff, x = loop(pls[j], q[j], p[j], s[j], np.asarray(ref.r)[:, j], x0[j], T)
        _close(sol.G[:, j], G, f"G axis {j}")
        _close(sol.h[:, j], h, f"h axis {j}")
        _close(sol.u_ff[:, j], uff, f"u_ff axis {j}")
        _close(sol.x_opt[:, j], x, f"x_opt axis {j}")


@pytest.mark.parametrize("case", PROBLEMS, ids=[c[0] for c in PROBLEMS])
@pytest.mark.parametrize("method", ["continuous", "discrete"])
def test_finite_horizon_equals_per_step_loops(case, method):
    _, pls, q, p, s, x0, N, rng = case
    T = 0.01
    _equals_the_loops(pls, q, p, s, x0, _reference(N, T, rng), T, method)


@pytest.mark.parametrize("case", PROBLEMS, ids=[c[0] for c in PROBLEMS])
def test_steady_solutions_equal_scipy(case):
    _, pls, q, p, _, _, _, rng = case
    T = 0.01
    n, m = pls[0].n, pls[0].m
    ref = _reference(20, T, rng)
    Q, P, _ = _weights(q, p, np.zeros(J), n, m)
    for method in ("continuous", "discrete"):
        sol = lqtrack.solve(pls, ref, Q=Q, P=P, method=method, horizon="infinite")
        for j, pl in enumerate(pls):
            DQD = q[j] * pl.D.T @ pl.D
            if method == "continuous":
                want = solve_continuous_are(pl.A, pl.B, DQD, P[j])
            else:
                M = np.zeros((n + m, n + m))
                M[:n, :n], M[:n, n:] = pl.A, pl.B
                E = expm(M * T)
                want = solve_discrete_are(E[:n, :n], E[:n, n:], T * DQD, T * P[j])
            _close(sol.R[0, j], want, f"{method} R axis {j}")


def test_doubling_kernels_batched_equal_scipy():
    """Several axes of different plants in one call: each axis as scipy solves it alone."""
    rng = np.random.default_rng(5)
    for n in range(1, 7):
        A = rng.normal(size=(4, n, n))
        B = rng.normal(size=(4, n, 2))
        C = rng.normal(size=(4, n, n))
        Q = C @ np.swapaxes(C, 1, 2) + 0.1 * np.eye(n)
        R = np.broadcast_to(np.eye(2), (4, 2, 2)) * rng.uniform(0.5, 2.0, (4, 1, 1))
        X = _runtime.small_care(A, B, Q, R)
        for j in range(4):
            _close(X[j], solve_continuous_are(A[j], B[j], Q[j], R[j]), f"care n={n} axis {j}")
        Ad = A / (1.1 * np.abs(np.linalg.eigvals(A)).max(axis=1))[:, None, None]
        Xd = _runtime.small_dare(Ad, B, Q, R)
        for j in range(4):
            _close(Xd[j], solve_discrete_are(Ad[j], B[j], Q[j], R[j]), f"dare n={n} axis {j}")


def test_stacked_solve_equals_numpy():
    rng = np.random.default_rng(9)
    for n, k in ((1, 1), (2, 3), (6, 1), (10, 4)):  # 10: beyond the stack-allocated size
        A = rng.normal(size=(50, 3, n, n)) + 3.0 * np.eye(n)
        B = rng.normal(size=(50, 3, n, k))
        _close(_runtime.solve_stack(A, B), np.linalg.solve(A, B), f"solve_stack n={n}")


def _small_matrices(rng):
    """Random matrices of 1-9 and 12 states (12: beyond the stack-allocated size), stable
    (eigenvalues in the left half plane) and unstable, norms 0.01-20."""
    for s in (*range(1, 10), 12):
        for kind in ("stable", "unstable"):
            V = rng.normal(size=(s, s)) + 2.0 * np.eye(s)
            lam = rng.uniform(0.1, 3.0, s) * (-1.0 if kind == "stable" else 1.0)
            A = V @ np.diag(lam) @ np.linalg.inv(V) + 0.3 * rng.normal(size=(s, s))
            yield f"{kind} s={s}", A * 10.0 ** rng.uniform(-2, 0.8) / max(1.0, np.abs(lam).max())


def test_the_tracking_step_keeps_the_exact_loops_digits():
    """The 1 kHz double integrator at q = 1e4 on a saw-tooth (the benchmark's problem, where
    the time-varying window covers 2600 samples): h and G agree with the exact per-step loop
    to 1e-13 and 2e-13 of their scale. The steps' small entries matter here: Eigen's Pade
    exponential, tried in place of scipy's, was as close in norm but lost up to 1e-6 relative
    in them, and with them 2.7e-12 of h."""
    T, N = 0.001, 6000
    ref = refs.sawtooth(0.5, 0.5, 1, T, t_start=0.5, t_end=(N - 1) * T)
    r = np.asarray(ref.r)[:, 0]
    sol = lqtrack.solve(plants.double_integrator(), ref, Q=1e4, P=1.0)
    G, h, _, _ = _loop_continuous(plants.double_integrator(), 1e4, 1.0, 0.0, r,
                                  sol.x_opt[0, 0], T)
    assert np.abs(sol.h[:, 0] - h).max() <= 1e-13 * np.abs(h).max()
    # the loop's own R settles 1.4e-13 (relative) from the algebraic solution lqtrack uses
    assert np.abs(sol.G[:, 0] - G).max() <= 2e-13 * np.abs(G).max()


def test_eigvals_leave_non_finite_input_to_numpy():
    from lqtrack.solution import continuous as ct

    A = np.zeros((2, 3, 3))
    A[1, 0, 2] = np.inf
    assert _runtime.small_eigvals(A) is None
    with pytest.raises(np.linalg.LinAlgError):
        ct.eigvals(A)  # numpy's refusal of a non-finite matrix


def test_eigvals_equal_numpy():
    rng = np.random.default_rng(78)
    for name, A in _small_matrices(rng):
        got = np.sort_complex(_runtime.small_eigvals(A[None])[0])
        want = np.sort_complex(np.linalg.eigvals(A))
        err = np.abs(got - want).max() / np.abs(want).max()
        assert err <= 1e-10, f"eigvals {name}: relative error {err:.3g}"


def _window(rng, L, n, scale=1.0):
    """A symmetric positive definite R window (L+1, J, n, n)."""
    C = rng.normal(size=(L + 1, J, n, n))
    return scale * (C @ np.swapaxes(C, -1, -2) + np.eye(n))


@pytest.mark.parametrize("n,m", [(1, 1), (2, 1), (3, 2), (4, 1), (6, 3), (8, 8)])
def test_window_kernels_equal_per_step_loops(n, m):
    """small_dare_window, small_mobius_residual and small_tv_terms against the formulas of
    their docstrings, one sample and axis at a time in numpy."""
    rng = np.random.default_rng(100 + 10 * n + m)
    L = 7
    Ad, Bd = rng.normal(size=(J, n, n)), rng.normal(size=(J, n, m))
    C = rng.normal(size=(J, n, n))
    Qd = C @ np.swapaxes(C, 1, 2)
    Pd = np.eye(m) * rng.uniform(0.5, 2.0, (J, 1, 1))
    R = _window(rng, L, n)
    G, K, err = _runtime.small_dare_window(Ad, Bd, Qd, Pd, R)
    s = 2 * n + 2
    Psi = expm(0.05 * rng.normal(size=(J, s, s)))
    w, v, h = (rng.normal(size=(L, J, n)) for _ in range(3))
    Phi_h, b = _runtime.small_tv_terms(Psi, R, w, v, False)
    Minv, d = _runtime.small_tv_terms(Psi, R, h, w, True)
    mob = _runtime.small_mobius_residual(Psi, R)
    for j in range(J):
        worst = worst_mob = 0.0
        P11, P12 = Psi[j, :n, :n], Psi[j, :n, n : 2 * n]
        P21, P22 = Psi[j, n : 2 * n, :n], Psi[j, n : 2 * n, n : 2 * n]
        for i in range(L):
            Rn = R[i + 1, j]
            W = Pd[j] + Bd[j].T @ Rn @ Bd[j]
            g = -np.linalg.solve(W, Bd[j].T @ Rn @ Ad[j])
            _close(G[i, j], g, f"G {i} {j}")
            _close(K[i, j], -np.linalg.solve(W, Bd[j].T), f"Kff {i} {j}")
            Ac = Ad[j] + Bd[j] @ g
            Rk = Qd[j] + Ac.T @ Rn @ Ac + g.T @ Pd[j] @ g
            worst = max(worst, np.abs(0.5 * (Rk + Rk.T) - R[i, j]).max())
            step = (P21 + P22 @ R[i, j]) @ np.linalg.inv(P11 + P12 @ R[i, j])
            worst_mob = max(worst_mob, np.abs(0.5 * (step + step.T) - Rn).max())
            _close(Phi_h[i, j], P22 - R[i, j] @ P12, f"Phi_h {i} {j}")
            _close(b[i, j], v[i, j] - R[i, j] @ w[i, j], f"b {i} {j}")
            M = P11 + P12 @ Rn
            _close(Minv[i, j], np.linalg.inv(M), f"M^-1 {i} {j}")
            _close(d[i, j], -np.linalg.solve(M, P12 @ h[i, j] + w[i, j]), f"d {i} {j}")
        assert abs(err[j] - worst) <= 1e-12 * worst, f"dare window residual axis {j}"
        assert abs(mob[j] - worst_mob) <= 1e-12 * worst_mob, f"mobius residual axis {j}"


def test_one_blas_thread_sets_and_restores_the_pools():
    from threadpoolctl import threadpool_info, threadpool_limits

    from lqtrack.solution.threads import one_blas_thread

    def blas():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    with threadpool_limits(limits=2, user_api="blas"):
        before = blas()
        with one_blas_thread():
            assert all(k == 1 for k in blas())
            with one_blas_thread():  # nested: the outer one's setting stays
                assert all(k == 1 for k in blas())
            assert all(k == 1 for k in blas())
        assert blas() == before


def test_scalar_weight_checks_agree_with_the_per_matrix_checks():
    """weights.definite's one-reduction test of 1 x 1 weights refuses exactly what
    job.validate's eigenvalue checks refuse, around the 1e-12 thresholds, naming the axis."""
    from lqtrack.errors import InputError
    from lqtrack.job.validate import positive_definite, positive_semidefinite

    ref = refs.samples(np.zeros((20, 3)), 0.01)
    di = plants.double_integrator()
    for v in (-1.0, -2e-12, -1e-12, -5e-13, 0.0, 5e-13, 1e-12, 2e-12, 1.0, 1e6):
        for name, check in (("P", positive_definite), ("Q", positive_semidefinite),
                            ("S", positive_semidefinite)):
            try:
                check(np.array([[v]]), name, 1)
                want = None
            except InputError as exc:
                want = str(exc)
            kw = {name: [1.0, v, 1.0]}
            if want is None:
                lqtrack.solve(di, ref, predict=False, **kw)
            else:
                with pytest.raises(InputError) as err:
                    lqtrack.solve(di, ref, predict=False, **kw)
                assert str(err.value) == want


@pytest.mark.parametrize("method", ["continuous", "discrete"])
def test_nine_states_take_the_numpy_window_path_and_equal_the_loops(method):
    """n = 9 is beyond the compiled window kernels (n <= 8): the numpy formulation they
    replace, against the same per-step loops."""
    rng = np.random.default_rng(909)
    n, m, N, T = 9, 2, 150, 0.01
    pls = [_plant(rng, n, m, "stable") for _ in range(J)]
    q, p, s = 10.0 ** rng.uniform(0, 2, J), rng.uniform(0.5, 2.0, J), rng.uniform(0, 3, J)
    x0 = rng.normal(size=(J, n))
    _equals_the_loops(pls, q, p, s, x0, _reference(N, T, rng), T, method)


def test_window_residuals_are_inf_on_a_non_finite_step():
    """A NaN in the window makes that axis's residual inf (so the closed form is not taken),
    the other axes' residuals as without it."""
    rng = np.random.default_rng(303)
    n, m, L = 2, 1, 5
    Ad, Bd = rng.normal(size=(J, n, n)), rng.normal(size=(J, n, m))
    Qd, Pd = np.broadcast_to(np.eye(n), (J, n, n)), np.broadcast_to(np.eye(m), (J, m, m))
    Psi = expm(0.05 * rng.normal(size=(J, 2 * n + 2, 2 * n + 2)))
    R = _window(rng, L, n)
    _, _, err = _runtime.small_dare_window(Ad, Bd, Qd, Pd, R)
    mob = _runtime.small_mobius_residual(Psi, R)
    bad = R.copy()
    bad[3, 1, 0, 1] = np.nan
    _, _, err_bad = _runtime.small_dare_window(Ad, Bd, Qd, Pd, bad)
    mob_bad = _runtime.small_mobius_residual(Psi, bad)
    for got, want in ((err_bad, err), (mob_bad, mob)):
        assert got[1] == np.inf
        np.testing.assert_array_equal(got[[0, 2]], want[[0, 2]])
