"""Closed-loop poles and bandwidth (lqtrack.report.loop) against closed forms of the sampled P
loop on an integrator, and against scipy.signal's discrete frequency response for a state
feedback on the double integrator."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm

from lqtrack.report import loop


def test_p_loop_on_an_integrator_closed_form() -> None:
    K, Kp, T = 0.4, 50.0, 0.01
    Ad, Bd, D = np.array([[1.0]]), np.array([[K * T]]), np.array([[1.0]])
    res = loop.loop_summary(Ad, Bd, D, np.array([[-Kp]]), False, T)
    a, b = 1.0 - K * Kp * T, K * Kp * T  # y_{k+1} = a y_k + b r_k
    (p,) = res["poles"]
    assert p["z"] == pytest.approx([a, 0.0], abs=1e-15)
    assert p["s"][0] == pytest.approx(math.log(a) / T, rel=1e-12)
    assert p["omega_n"] == pytest.approx(-math.log(a) / T, rel=1e-12)
    assert p["zeta"] == pytest.approx(1.0, abs=1e-12)
    # |b / (e^{j theta} - a)|^2 = 1/2  <=>  cos theta = (1 + a^2 - 2 b^2) / (2 a)
    theta = math.acos((1 + a * a - 2 * b * b) / (2 * a))
    assert res["bandwidth"] == pytest.approx(theta / T, rel=1e-9)
    assert res["bandwidth_hz"] == pytest.approx(theta / T / (2 * math.pi), rel=1e-9)
    assert res["stable"] and res["max_abs_z"] == pytest.approx(a, abs=1e-15)


def test_p_loop_with_delay_has_the_poles_of_z2_minus_z_plus_KKpT() -> None:
    K, Kp, T = 1.0, 20.0, 0.01
    Ad, Bd, D = np.array([[1.0]]), np.array([[K * T]]), np.array([[1.0]])
    res = loop.loop_summary(Ad, Bd, D, np.array([[-Kp]]), True, T)
    c = K * Kp * T
    roots = sorted([(1 + cmath.sqrt(1 - 4 * c)) / 2, (1 - cmath.sqrt(1 - 4 * c)) / 2],
                   key=lambda z: (abs(z), z.imag))
    got = [complex(*p["z"]) for p in res["poles"]]
    np.testing.assert_allclose(got, roots, atol=1e-12)
    assert res["delay"] is True


def test_state_feedback_bandwidth_against_scipy_dfreqresp() -> None:
    T = 0.01
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    M = expm(np.block([[A, B], [np.zeros((1, 3))]]) * T)  # ZOH by the matrix exponential
    Ad, Bd = M[:2, :2], M[:2, 2:]
    D = np.array([[1.0, 0.0]])
    G = np.array([[-400.0, -28.0]])  # s^2 + 28 s + 400: omega_n 20, zeta 0.7
    res = loop.loop_summary(Ad, Bd, D, G, False, T)
    # the same loop for scipy: u = G x - G[0,0] r (the command enters where y does)
    num, den = signal.ss2tf(Ad + Bd @ G, Bd * -G[0, 0], D, np.zeros((1, 1)))
    num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-15, 0.0, num[0]), "f")  # exact zeros
    sys = signal.dlti(num, den, dt=T)
    w = np.linspace(1e-3, math.pi / T, 400001)
    _, H = signal.dfreqresp(sys, w=w * T)
    mag = np.abs(H.ravel())
    k = int(np.argmax(mag < mag[0] / math.sqrt(2)))
    assert res["bandwidth"] == pytest.approx(w[k], abs=2 * (w[1] - w[0]))
    # the poles: the eigenvalues of the sampled loop (a conjugate pair, from the trace and
    # determinant), s = ln(z) / T
    Phi = Ad + Bd @ G
    tr, det = np.trace(Phi), np.linalg.det(Phi)
    z = (tr + cmath.sqrt(tr * tr - 4 * det)) / 2
    s = cmath.log(z) / T
    got = sorted((complex(*p["z"]) for p in res["poles"]), key=lambda c: c.imag)
    np.testing.assert_allclose(got, [z.conjugate(), z], atol=1e-12)
    for p in res["poles"]:
        assert p["omega_n"] == pytest.approx(abs(s), rel=1e-12)
        assert p["zeta"] == pytest.approx(-s.real / abs(s), rel=1e-12)


def test_unstable_loop_has_no_bandwidth() -> None:
    T = 0.01
    res = loop.loop_summary(np.array([[1.0]]), np.array([[T]]), np.array([[1.0]]),
                            np.array([[-250.0]]), False, T)  # z = 1 - 2.5
    assert not res["stable"] and res["bandwidth"] is None
