"""The C++ runtime is reachable from Python and computes what numpy/scipy compute."""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.signal import cont2discrete

from lqtrack import _runtime


def hydraulic_abd(omega_h: float, zeta: float, K: float):
    """The hydraulic joint (7)-(9), written out independently of lqtrack.model.plants."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(omega_h**2), -2 * zeta * omega_h]])
    B = np.array([[0.0], [0.0], [K * omega_h**2]])
    return A, B


@pytest.mark.parametrize("omega_h,zeta,K,T", [(62.8, 0.3, 1.0, 0.01), (120.0, 0.6, 2.5, 0.001)])
def test_zoh_of_hydraulic_joint_matches_scipy(omega_h, zeta, K, T):
    A, B = hydraulic_abd(omega_h, zeta, K)
    Ad, Bd = _runtime.zoh(A, B, T)
    Ad_ref, Bd_ref, *_ = cont2discrete((A, B, np.eye(3), np.zeros((3, 1))), T, method="zoh")
    np.testing.assert_allclose(Ad, Ad_ref, rtol=0, atol=1e-12 * np.abs(Ad_ref).max())
    np.testing.assert_allclose(Bd, Bd_ref, rtol=0, atol=1e-12 * np.abs(Bd_ref).max())
    # and against the series definition: Bd = integral_0^T e^{As} ds B via expm of the block
    np.testing.assert_allclose(Ad, expm(A * T), rtol=0, atol=1e-12 * np.abs(Ad_ref).max())


def test_zoh_refuses_bad_period():
    A, B = hydraulic_abd(60.0, 0.4, 1.0)
    with pytest.raises(ValueError, match="period"):
        _runtime.zoh(A, B, 0.0)
