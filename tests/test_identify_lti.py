"""Subspace identification (`lqtrack identify --model lti`) on known LTI truths: two that are
not hydraulic joints (a motor with a lag, two resonances in series), simulated here by scipy
under a P servo with white measurement noise, and hydraulic joints (with and without an
unmodelled second resonance) through the compiled controller. The frequency-response tolerance
is set by the noise, measured here: the spread of the estimate over independent noise
realisations of the same experiment (the estimate is exact without noise, its error is the
noise's), against which one more estimate, and the mean (no bias), are held."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from lqtrack.job.jobs import load_job
from lqtrack.study import subspace
from study_support import tr400_text

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
REPLICAS = 5  # noise realisations that measure the estimate's spread
# One estimate's error within K_SPREAD of the spread measured from REPLICAS others: 3 standard
# deviations, times 2 for a spread measured from 5 samples (chi-square, 4 dof: the sample
# standard deviation is below half the true one with probability ~1.5 %).
K_SPREAD = 6.0


def _sampled(A, B, C, T):
    Ad, Bd, Cd, _, _ = signal.cont2discrete((A, B, C, np.zeros((1, 1))), T, method="zoh")
    return Ad, Bd, Cd


def _closed_loop(Ad, Bd, Cd, Kp, r, sigma, rng):
    """v_k = Kp (r_k - y_k), y_k measured with white noise sigma; the plant driven by v."""
    x = np.zeros(Ad.shape[0])
    y, v = np.empty(len(r)), np.empty(len(r))
    for k in range(len(r)):
        y[k] = Cd[0] @ x + sigma * rng.standard_normal()
        v[k] = Kp * (r[k] - y[k])
        x = Ad @ x + Bd[:, 0] * v[k]
    return y, v


def _prbs(N, hold, amp, rng):
    return np.repeat(rng.choice([-amp, amp], N // hold + 1), hold)[:N]


def _tf(Ad, Bd, Cd, w, T):
    return np.array([(Cd @ np.linalg.solve(z * np.eye(len(Ad)) - Ad, Bd))[0, 0]
                     for z in np.exp(1j * w * T)])


@pytest.mark.parametrize("case", ["motor", "two_modes"])
def test_subspace_on_non_hydraulic_truths(case: str) -> None:
    T, N, sigma = 0.01, 3000, 1e-4
    if case == "motor":  # position of a motor with a 50 ms lag: K / (s (tau s + 1))
        K, tau, Kp = 2.0, 0.05, 3.0
        A = np.array([[0.0, 1.0], [0.0, -1.0 / tau]])
        B = np.array([[0.0], [K / tau]])
        C = np.array([[1.0, 0.0]])
    else:  # two lightly damped modes in series, a stable 4th-order plant
        w1, z1, w2, z2, Kp = 20.0, 0.2, 60.0, 0.1, 0.4
        A = np.zeros((4, 4))
        A[0, 1], A[1, 0], A[1, 1], A[1, 2] = 1.0, -w1**2, -2 * z1 * w1, w1**2
        A[2, 3], A[3, 2], A[3, 3] = 1.0, -w2**2, -2 * z2 * w2
        B = np.array([[0.0], [0.0], [0.0], [w2**2]])
        C = np.array([[1.0, 0.0, 0.0, 0.0]])
    Ad, Bd, Cd = _sampled(A, B, C, T)
    cl = np.linalg.eigvals(Ad - Kp * Bd @ Cd)
    assert np.all(np.abs(cl) < 1.0)  # the experiment's loop is stable (the test's premise)
    r = _prbs(N, 3, 0.05, np.random.default_rng(7))
    w = np.geomspace(0.5, 0.8 * math.pi / T, 40)
    G = _tf(Ad, Bd, Cd, w, T)
    fits = []
    for seed in range(REPLICAS + 1):
        y, v = _closed_loop(Ad, Bd, Cd, Kp, r, sigma, np.random.default_rng(100 + seed))
        loop = subspace.moesp(r, np.column_stack([y, v]), T)
        plant = subspace.plant_from_loop(loop.model)
        assert plant.order == A.shape[0]  # the order the singular values show is the truth's
        fits.append(plant)
    err = np.array([f.frequency_response(w)[:, 0, 0] - G for f in fits])
    spread = np.sqrt(np.mean(np.abs(err[1:]) ** 2, axis=0))  # about the truth: bias included
    assert np.all(np.abs(err[0]) <= K_SPREAD * spread)
    assert np.all(np.abs(err[1:].mean(axis=0)) <= K_SPREAD * spread / math.sqrt(REPLICAS))
    # and the spread is the noise's: without noise the estimate is the truth
    y, v = _closed_loop(Ad, Bd, Cd, Kp, r, 0.0, np.random.default_rng(0))
    exact = subspace.plant_from_loop(subspace.moesp(r, np.column_stack([y, v]), T).model)
    assert np.max(np.abs(exact.frequency_response(w)[:, 0, 0] - G) / np.abs(G)) < 1e-6
    # the continuous poles: the truth's eigenvalues, held the same way
    want = np.sort_complex(np.linalg.eigvals(A))
    poles = []
    for f in fits:
        Ac, _, Cc = subspace.continuous_observable(f)
        poles.append(np.sort_complex(np.linalg.eigvals(Ac)))
        assert np.allclose(Cc, np.eye(1, A.shape[0]))  # the state starts with the output
    perr = np.array(poles) - want
    pspread = np.sqrt(np.mean(np.abs(perr[1:]) ** 2, axis=0))
    assert np.all(np.abs(perr[0]) <= K_SPREAD * pspread), (poles[0], want)
    Ac, _, _ = subspace.continuous_observable(exact)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(Ac)), want, rtol=1e-6, atol=1e-6)


def test_block_log_inverts_the_zoh() -> None:
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -6400.0, -48.0]])
    B = np.array([[0.0], [0.0], [2560.0]])
    Ad, Bd, Cd = _sampled(A, B, np.eye(1, 3), 0.01)
    Ac, Bc = subspace.to_continuous(subspace.StateSpace(Ad, Bd, Cd, np.zeros((1, 1)), 0.01))
    assert np.allclose(Ac, A, atol=1e-6 * 6400) and np.allclose(Bc, B, rtol=1e-8)


def _identify(tmp: Path, name: str, truth: str, *extra: str, section: str = ""
              ) -> tuple[dict, str, Path]:
    path = tmp / f"{name}.toml"
    path.write_text(section + tr400_text(name, truth, periods=1))
    out = tmp / "o"
    proc = subprocess.run([LQTRACK, "identify", str(path), "-o", str(out), "--model", "lti",
                           *extra], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return (json.loads((out / f"{name}.identify.json").read_text()),
            (out / f"{name}.identified.toml").read_text(), out)


def test_hydraulic_joint_through_the_runtime(tmp_path: Path) -> None:
    # the machine is not the job's model: the fit is not told omega_h 96, zeta 0.22, K 0.34
    rep, text, out = _identify(tmp_path, "h3", "omega_h = 96.0\nzeta = 0.22\nK = 0.34\n",
                               section='[sweep]\nruns = ["lq_full"]\n')
    assert rep["order"] == 3
    (res,) = rep["resonances"]
    # the acceptance for the hydraulic fit: omega_h within 3 %, zeta within 10 %
    assert res["omega"] == pytest.approx(96.0, rel=0.03)
    assert res["zeta"] == pytest.approx(0.22, rel=0.10)
    # the state is (q, q', q''): A's last row is (~0, -omega^2, -2 zeta omega), B's K omega^2
    A, B = np.array(rep["A"]), np.array(rep["B"])
    assert A[2, 1] == pytest.approx(-96.0**2, rel=0.06)
    assert B[2, 0] == pytest.approx(0.34 * 96.0**2, rel=0.06)
    assert rep["validation_fit_percent"] > 99.0
    data = tomllib.loads(text)
    assert data["plant"]["kind"] == "lti" and [r["law"] for r in data["run"]] == ["lq"]
    assert "sweep" not in data  # it named the runs that are gone
    assert data["truth"]["A"][2] == [0.0, -96.0**2, -2 * 0.22 * 96.0]
    job = load_job(out / "h3.identified.toml")  # and it loads, and runs
    run = subprocess.run([LQTRACK, "run", str(job.path), "-o", str(tmp_path / "r")],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_second_resonance_needs_order_five(tmp_path: Path) -> None:
    # a 5th-order machine (the link behind a resonance at 260 rad/s): not (7)-(9)
    rep, text, _ = _identify(tmp_path, "h5", "omega_2 = 260.0\nzeta_2 = 0.1\n",
                             "--order", "5")
    res = rep["resonances"]
    assert len(res) == 2
    assert res[0]["omega"] == pytest.approx(80.0, rel=0.03)
    assert res[1]["omega"] == pytest.approx(260.0, rel=0.05)
    assert rep["validation_fit_percent"] > 99.0
    assert "truth" not in tomllib.loads(text)  # no 5-state machine to name: the model runs


def test_bad_order(tmp_path: Path) -> None:
    path = tmp_path / "j.toml"
    path.write_text(tr400_text("j", periods=1))
    proc = subprocess.run([LQTRACK, "identify", str(path), "-o", str(tmp_path / "o"),
                           "--order", "4"], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "--order: only with --model lti" in proc.stderr
