"""Property tests on random stabilizable plants and weights (hypothesis, few examples)."""

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

import lqtrack
from lqtrack.model import plants
from lqtrack.model import references as refs

SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _rank(M: np.ndarray) -> int:
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > 1e-6 * s[0]))


@st.composite
def problems(draw):
    """A random controllable and observable (A, B, D) with Q, P > 0 and S >= 0."""
    n = draw(st.integers(1, 3))
    m = draw(st.integers(1, 2))
    p = draw(st.integers(1, 2))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    D = rng.normal(size=(p, n))
    # Kalman rank tests, independent of lqtrack's PBH checks
    ctrb = np.hstack([np.linalg.matrix_power(A, i) @ B for i in range(n)])
    obsv = np.vstack([D @ np.linalg.matrix_power(A, i) for i in range(n)])
    assume(_rank(ctrb) == n and _rank(obsv) == n)
    Lq = rng.normal(size=(p, p))
    Lp = rng.normal(size=(m, m))
    Ls = rng.normal(size=(p, p))
    Q = Lq @ Lq.T + 0.5 * np.eye(p)
    P = Lp @ Lp.T + 0.5 * np.eye(m)
    S = Ls @ Ls.T
    return A, B, D, Q, P, S, rng


@SETTINGS
@given(problems())
def test_algebraic_riccati_residual_is_tiny(prob):
    A, B, D, Q, P, _, rng = prob
    ref = refs.Reference(T=0.01, t0=0.0, r=rng.normal(size=(20, 1, D.shape[0])))
    pl = plants.lti(A, B, D)
    sol = lqtrack.solve(pl, ref, Q=Q, P=P, horizon="infinite")
    R = sol.R[0, 0]
    BPB = B @ np.linalg.solve(P, B.T)
    terms = [R @ A, A.T @ R, R @ BPB @ R, D.T @ Q @ D]
    res = terms[0] + terms[1] - terms[2] + terms[3]  # (15) with R' = 0
    scale = max(np.abs(t).max() for t in terms)
    assert np.abs(res).max() <= 1e-9 * scale
    assert np.all(np.linalg.eigvalsh(0.5 * (R + R.T)) > -1e-9 * np.abs(R).max())
    np.testing.assert_allclose(
        sol.G[0, 0], -np.linalg.solve(P, B.T @ R), rtol=1e-12, atol=1e-12 * np.abs(sol.G).max()
    )  # (14)
    Ac = A + B @ sol.G[0, 0]
    assert np.linalg.eigvals(Ac).real.max() < 0.0


def _discrete_cost(Ad, Bd, D, Q, P, S, r, x0, u, T):
    """J_d = 1/2 e_N' S e_N + 1/2 T sum_k (e_k' Q e_k + u_k' P u_k), simulated directly."""
    x = x0.copy()
    J = 0.0
    for k in range(r.shape[0]):
        e = r[k] - D @ x
        J += 0.5 * T * (e @ Q @ e + u[k] @ P @ u[k])
        x = Ad @ x + Bd @ u[k]
    e = r[-1] - D @ x
    return J + 0.5 * e @ S @ e


@SETTINGS
@given(problems(), st.floats(0.05, 1.0))
def test_discrete_optimal_control_beats_perturbed_controls(prob, eps):
    A, B, D, Q, P, S, rng = prob
    T, N = 0.05, 30
    p = D.shape[0]
    r = np.cumsum(rng.normal(scale=0.3, size=(N, p)), axis=0)
    x0 = rng.normal(size=A.shape[0])
    ref = refs.Reference(T=T, t0=0.0, r=r[:, None, :])
    sol = lqtrack.solve(
        plants.lti(A, B, D), ref, Q=Q, P=P, S=S, method="discrete", horizon="finite", x0=x0
    )
    Ad, Bd, *_ = cont2discrete((A, B, D, np.zeros((p, B.shape[1]))), T, method="zoh")
    u = sol.u_opt[:, 0]
    J_opt = _discrete_cost(Ad, Bd, D, Q, P, S, r, x0, u, T)
    for _ in range(3):
        du = eps * rng.normal(size=u.shape) * (np.abs(u).max() + 1.0)
        J_pert = _discrete_cost(Ad, Bd, D, Q, P, S, r, x0, u + du, T)
        assert J_pert >= J_opt - 1e-9 * abs(J_opt)
    # the optimal cost is stationary: a tiny perturbation changes it only to second order
    du = 1e-4 * rng.normal(size=u.shape)
    J_small = _discrete_cost(Ad, Bd, D, Q, P, S, r, x0, u + du, T)
    J_big = _discrete_cost(Ad, Bd, D, Q, P, S, r, x0, u + 100 * du, T)
    assert J_small - J_opt <= 1e-3 * (J_big - J_opt) + 1e-12 * abs(J_opt)


@SETTINGS
@given(problems())
def test_discrete_riccati_residual_is_tiny(prob):
    A, B, D, Q, P, _, rng = prob
    T = 0.02
    ref = refs.Reference(T=T, t0=0.0, r=rng.normal(size=(10, 1, D.shape[0])))
    sol = lqtrack.solve(plants.lti(A, B, D), ref, Q=Q, P=P, horizon="infinite", method="discrete")
    Ad, Bd, *_ = cont2discrete((A, B, D, np.zeros((D.shape[0], B.shape[1]))), T, method="zoh")
    R = sol.R[0, 0]
    W = T * P + Bd.T @ R @ Bd
    terms = [Ad.T @ R @ Ad, Ad.T @ R @ Bd @ np.linalg.solve(W, Bd.T @ R @ Ad), T * D.T @ Q @ D, R]
    res = terms[0] - terms[1] + terms[2] - terms[3]
    assert np.abs(res).max() <= 1e-9 * max(np.abs(t).max() for t in terms)
