"""The solver's fast paths against independent references: the compiled recursions of
lqtrack.solution.scan over many samples against plain loops, the early stop of the discrete
Riccati sweep against the full recursion."""

import numpy as np
import pytest
from scipy.linalg import expm

import lqtrack
from lqtrack.model import plants
from lqtrack.model import references as refs
from lqtrack.solution import scan


def _loop_backward(Phi, E1, E0, r, hN):
    L = r.shape[0] - 1
    h = np.empty((L + 1, *hN.shape))
    h[L] = hN
    for k in range(L - 1, -1, -1):
        for j in range(hN.shape[0]):
            h[k, j] = Phi[j] @ h[k + 1, j] + E1[j] @ r[k + 1, j] + E0[j] @ r[k, j]
    return h


def _stable(rng, J, n):
    Phi = rng.normal(size=(J, n, n))
    return Phi / (1.02 * np.abs(np.linalg.eigvals(Phi)).max(axis=-1)[:, None, None])


def test_long_recursions_equal_plain_loops():
    # 20001 steps, two axes
    rng = np.random.default_rng(7)
    J, n, L = 2, 3, 20000
    Phi = _stable(rng, J, n)
    E1, E0 = rng.normal(size=(J, n, 1)), rng.normal(size=(J, n, 1))
    r = np.cumsum(rng.normal(size=(L + 1, J, 1)), axis=0)
    hN = rng.normal(size=(J, n))
    ref = _loop_backward(Phi, E1, E0, r, hN)
    got = scan.backward_affine(Phi, E1, E0, r, hN)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    # forwards with several input terms
    Fh, F0 = rng.normal(size=(J, n, n)), rng.normal(size=(J, n, 1))
    x0 = rng.normal(size=(J, n))
    x = np.empty((L + 1, J, n))
    x[0] = x0
    for k in range(L):
        for j in range(J):
            x[k + 1, j] = Phi[j] @ x[k, j] + Fh[j] @ ref[k, j] + F0[j] @ r[k, j]
    got = scan.forward_terms(Phi, [(Fh, ref[:L]), (F0, r[:L])], x0)
    np.testing.assert_allclose(got, x, rtol=0, atol=1e-12 * np.abs(x).max())
    M = rng.normal(size=(J, 2, n))
    np.testing.assert_allclose(
        scan.apply(M, x), np.einsum("jab,kjb->kja", M, x), rtol=0, atol=1e-13 * np.abs(x).max()
    )


def test_discrete_sweep_stopped_at_its_fixed_point_equals_the_full_recursion():
    """At T = 1 ms the Riccati difference equation settles on a floating-point fixed point
    about 2e-13 from the DARE solution; the sweep stops there, and its gains must equal the
    plain recursion of the module docstring run over every sample."""
    T, N, q = 0.001, 4000, 1e4
    di = plants.double_integrator()
    r = 0.5 * np.sin(np.arange(N) * T)
    sol = lqtrack.solve(di, refs.samples(r, T), Q=q, P=1.0, method="discrete", predict=False)
    Ad, Bd = expm(di.A * T), np.array([[T**2 / 2], [T]])
    Qd, Pd = T * q * di.D.T @ di.D, T * np.eye(1)
    R = np.zeros((2, 2))
    G = np.empty((N, 1, 2))
    for k in range(N - 1, -1, -1):
        W = Pd + Bd.T @ R @ Bd
        G[k] = -np.linalg.solve(W, Bd.T @ R @ Ad)
        Ac = Ad + Bd @ G[k]
        R = Qd + Ac.T @ R @ Ac + G[k].T @ Pd @ G[k]
        R = 0.5 * (R + R.T)
    np.testing.assert_allclose(sol.G[:, 0], G, rtol=0, atol=1e-11 * np.abs(G).max())


@pytest.mark.parametrize("N", [0, 1, 3, 1025])
def test_fill_rows_is_the_broadcast(N):
    g = np.arange(6.0).reshape(2, 1, 3)
    G = np.empty((N, 2, 1, 3))
    scan.fill_rows(G, g)
    assert np.array_equal(G, np.broadcast_to(g, G.shape))
    H = np.empty((N, 4, 1, 3))[:, ::2]  # not contiguous
    scan.fill_rows(H, g)
    assert np.array_equal(H, np.broadcast_to(g, H.shape))
