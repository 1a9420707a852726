"""The recursions of lqtrack.solution.scan equal the plain loop."""

import numpy as np
import pytest

from lqtrack.solution import scan


def _loop(Phi, c, x0):
    x = np.empty((c.shape[0] + 1, *x0.shape))
    x[0] = x0
    for j in range(x0.shape[0]):
        A, xj, cj = Phi[j], x[:, j], c[:, j]
        for k in range(c.shape[0]):
            xj[k + 1] = A @ xj[k] + cj[k]
    return x


@pytest.mark.parametrize("J,n", [(1, 1), (1, 2), (2, 3), (3, 5), (12, 3)])
@pytest.mark.parametrize("L", [0, 1, 256, 1025])
def test_forward_and_backward_equal_the_plain_loop(J, n, L):
    rng = np.random.default_rng(J * 1000 + n * 10 + L)
    Phi = rng.normal(size=(J, n, n))
    Phi /= 1.01 * np.abs(np.linalg.eigvals(Phi)).max(axis=-1)[:, None, None]  # stable
    c = rng.normal(size=(L, J, n))
    x0 = rng.normal(size=(J, n))
    ref = _loop(Phi, c, x0)
    out = scan.forward(Phi, c, x0)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    back = scan.backward(Phi, c, x0)
    ref_b = _loop(Phi, c[::-1], x0)[::-1]
    np.testing.assert_allclose(back, ref_b, rtol=0, atol=1e-13 * np.abs(ref_b).max())


def test_apply_is_the_per_axis_product():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(3, 2, 4))
    x = rng.normal(size=(7, 3, 4))
    np.testing.assert_allclose(scan.apply(M, x), np.einsum("jab,kjb->kja", M, x), rtol=1e-14)


def test_long_recursion_stays_exact():
    # 70001 steps of a lightly damped rotation
    rng = np.random.default_rng(5)
    Phi = np.array([[[0.999, 0.02], [-0.02, 0.999]]])
    c = rng.normal(size=(70001, 1, 2))
    x0 = rng.normal(size=(1, 2))
    ref = _loop(Phi, c, x0)
    np.testing.assert_allclose(
        scan.forward(Phi, c, x0), ref, rtol=0, atol=1e-12 * np.abs(ref).max()
    )
    ref_b = _loop(Phi, c[::-1], x0)[::-1]
    np.testing.assert_allclose(
        scan.backward(Phi, c, x0), ref_b, rtol=0, atol=1e-12 * np.abs(ref_b).max()
    )
