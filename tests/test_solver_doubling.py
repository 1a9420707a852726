"""The batched doubling solvers (lqtrack.solution.doubling) against scipy's ARE and
Lyapunov solvers and against the equations themselves, and the solver's BLAS thread limit."""

import numpy as np
import pytest
from scipy.linalg import (
    expm,
    solve_continuous_are,
    solve_continuous_lyapunov,
    solve_discrete_are,
    solve_discrete_lyapunov,
)

from lqtrack.solution import doubling


def _problems():
    """The double integrator over four decades of q and three sample periods, then random
    stabilizable plants of 1-5 states and 1-2 inputs."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    for q in (1.0, 1e4, 1e8):
        for T in (1e-4, 1e-3, 1e-2):
            yield A, B, np.diag([q, 0.0]), np.eye(1), T
    rng = np.random.default_rng(3)
    for _ in range(12):
        n, m = int(rng.integers(1, 6)), int(rng.integers(1, 3))
        C = rng.normal(size=(n, n))
        yield (rng.normal(size=(n, n)), rng.normal(size=(n, m)), C @ C.T + 0.1 * np.eye(n),
               rng.uniform(0.1, 10.0) * np.eye(m), 10.0 ** rng.uniform(-4, -1))


def _zoh(A, B, T):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


@pytest.mark.parametrize("case", list(_problems()))
def test_doubling_matches_scipy_and_the_equations(case):
    A, B, Q, R, T = case
    X = doubling.care(A[None], B[None], Q[None], R[None])[0]
    Xs = solve_continuous_are(A, B, Q, R)
    assert np.abs(X - Xs).max() <= 1e-9 * np.abs(Xs).max()
    G = B @ np.linalg.solve(R, B.T)
    res = A.T @ X + X @ A - X @ G @ X + Q
    assert np.abs(res).max() <= 1e-12 * max(np.abs(X @ A).max(), np.abs(X @ G @ X).max())
    # the discrete problem of the ZOH plant with the sampled weights (lqtrack.solution.discrete)
    Ad, Bd = _zoh(A, B, T)
    Xd = doubling.dare(Ad[None], Bd[None], T * Q[None], T * R[None])[0]
    Xds = solve_discrete_are(Ad, Bd, T * Q, T * R)
    assert np.abs(Xd - Xds).max() <= 1e-9 * np.abs(Xds).max()
    K = np.linalg.solve(T * R + Bd.T @ Xd @ Bd, Bd.T @ Xd @ Ad)
    res = Ad.T @ Xd @ Ad - Xd - Ad.T @ Xd @ Bd @ K + T * Q
    assert np.abs(res).max() <= 1e-13 * np.abs(Xd).max()
    # Lyapunov and Stein equations of the stable closed loops
    Ac = A - G @ X
    W = doubling.lyapunov(Ac[None], G[None])[0]
    Ws = solve_continuous_lyapunov(Ac, -G)
    assert np.abs(W - Ws).max() <= 1e-9 * np.abs(Ws).max()
    Acd = Ad - Bd @ K
    S = Bd @ Bd.T
    L = doubling.stein(Acd[None], S[None])[0]
    Ls = solve_discrete_lyapunov(Acd, S)
    assert np.abs(L - Ls).max() <= 1e-9 * np.abs(Ls).max()


def test_doubling_declines_without_a_stabilizing_solution():
    # an unstable mode the input cannot reach: no stabilizing solution, so None (the caller
    # then checks the axis and names the problem)
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    B = np.array([[0.0], [1.0]])
    Q = np.eye(2)
    assert doubling.care(A[None], B[None], Q[None], np.eye(1)[None]) is None
    Ad, Bd = _zoh(A, B, 0.01)
    assert doubling.dare(Ad[None], Bd[None], Q[None], np.eye(1)[None]) is None


def test_solve_runs_with_one_blas_thread_and_restores_the_callers_setting():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import lqtrack
    from lqtrack.model import plants
    from lqtrack.model import references as refs
    from lqtrack.solution import scan

    seen = []
    original = scan.apply

    def spy(M, x, out=None, **kw):
        seen.append({i["filepath"]: i["num_threads"] for i in threadpoolctl.threadpool_info()
                     if i["user_api"] == "blas"})
        return original(M, x, out, **kw)

    before = {i["filepath"]: i["num_threads"] for i in threadpoolctl.threadpool_info()
              if i["user_api"] == "blas"}
    ref = refs.samples(np.linspace(0.0, 1.0, 301)[:, None], 0.001)
    scan.apply = spy
    try:
        lqtrack.solve(plants.double_integrator(), ref, Q=1e4, method="discrete")
    finally:
        scan.apply = original
    assert seen and all(set(s.values()) == {1} for s in seen)
    after = {i["filepath"]: i["num_threads"] for i in threadpoolctl.threadpool_info()
             if i["user_api"] == "blas"}
    assert after == before
