"""Plant models against the paper's equations, weights and the bandwidth rule."""

import numpy as np
import pytest

import lqtrack
from lqtrack.errors import InputError
from lqtrack.model import plants
from lqtrack.model import references as refs
from lqtrack.solution.weights import bandwidth_to_weights, per_axis


def test_models_are_the_papers_equations():
    di = plants.double_integrator()  # (3)-(4)
    np.testing.assert_array_equal(di.A, [[0, 1], [0, 0]])
    np.testing.assert_array_equal(di.B, [[0], [1]])
    np.testing.assert_array_equal(di.D, [[1, 0]])
    assert (di.n, di.m, di.p) == (2, 1, 1)
    si = plants.single_integrator(2.5)  # (39)
    assert si.A.tolist() == [[0.0]] and si.B.tolist() == [[2.5]] and si.params == {"K": 2.5}
    w, z, K = 60.0, 0.3, 1.5
    hy = plants.hydraulic(w, z, K)  # (7)-(9)
    np.testing.assert_array_equal(hy.A, [[0, 1, 0], [0, 0, 1], [0, -(w**2), -2 * z * w]])
    np.testing.assert_array_equal(hy.B, [[0], [0], [K * w**2]])
    np.testing.assert_array_equal(hy.D, [[1, 0, 0]])
    assert hy.params == {"omega_h": w, "zeta": z, "K": K}
    g = plants.lti(np.eye(3), np.ones((3, 2)), np.ones((2, 3)), name="mine")
    assert (g.n, g.m, g.p, g.name) == (3, 2, 2, "mine")
    with pytest.raises(ValueError):
        hy.A[0, 0] = 1.0  # frozen


def test_bad_models_are_refused():
    with pytest.raises(InputError, match="square"):
        plants.lti(np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 3)))
    with pytest.raises(InputError, match="rows"):
        plants.lti(np.eye(2), np.ones((3, 1)), np.ones((1, 2)))
    with pytest.raises(InputError, match="columns"):
        plants.lti(np.eye(2), np.ones((2, 1)), np.ones((1, 3)))
    with pytest.raises(InputError, match="NaN"):
        plants.lti([[np.nan]], [[1.0]], [[1.0]])
    with pytest.raises(InputError, match="omega_h"):
        plants.hydraulic(0.0, 0.3, 1.0)
    with pytest.raises(InputError, match="zeta"):
        plants.hydraulic(10.0, -0.1, 1.0)
    with pytest.raises(InputError, match="K"):
        plants.single_integrator(0.0)


def test_weights_per_axis_forms():
    assert per_axis(2.0, 3, 2, "Q").shape == (3, 2, 2)
    np.testing.assert_array_equal(per_axis([1.0, 2.0], 2, 1, "Q")[:, 0, 0], [1.0, 2.0])
    M = [[2.0, 0.5], [0.5, 1.0]]
    np.testing.assert_array_equal(per_axis(M, 2, 2, "Q")[1], M)
    with pytest.raises(InputError, match="one scalar per axis"):
        per_axis([1.0, 2.0, 3.0], 2, 1, "Q")
    with pytest.raises(InputError, match=r"\(2, 2\)"):
        per_axis(np.eye(3), 2, 2, "Q")


def test_bandwidth_rule_gives_the_papers_weights_and_loop_poles():
    q, p = bandwidth_to_weights(plants.double_integrator(), 10.0)
    assert (q, p) == (1e4, 1.0)  # §5: q = 1e4, p = 1 is 10 rad/s
    ref = refs.samples(np.zeros(5), 0.01)
    sol = lqtrack.solve(plants.double_integrator(), ref, Q=q, P=p, horizon="infinite")
    G = sol.G[0, 0]
    poles = np.linalg.eigvals(plants.double_integrator().A + plants.double_integrator().B @ G)
    np.testing.assert_allclose(np.abs(poles), 10.0, rtol=1e-12)
    Kp, K = 18.5, 1.3
    Q, P = bandwidth_to_weights(plants.single_integrator(K), K * Kp)
    assert abs(Q - Kp**2) < 1e-12 and P == 1.0  # §6: Q = Kp^2, P = 1
    with pytest.raises(InputError, match="no bandwidth rule"):
        bandwidth_to_weights(plants.lti(np.eye(2), np.ones((2, 1)), np.ones((1, 2))), 1.0)
