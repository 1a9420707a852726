"""Per-corner tolerances (issue 12): the time-varying Q(t) solver against independent
references written here, and designs whose compiled runs are measured from their logs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm, solve_discrete_are

import lqtrack
from lqtrack.model import plants, references
from lqtrack.solution import time_varying as tv


def _problem(N: int = 80, T: float = 0.02):
    plant = plants.double_integrator()
    t = np.arange(N) * T
    r = np.stack([np.sin(3.0 * t) + 0.3 * t, np.cos(2.0 * t)], 1)  # two axes
    ref = references.samples(r, T)
    scale = np.ones(N)
    scale[20:35] = 40.0  # a window of raised weight ...
    scale[35:40] = 5.0   # ... and its step down
    Qk = tv.scaled_weights(100.0, scale, 2, 1)
    return plant, ref, Qk


def _zoh(A, B, T):
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


@pytest.mark.parametrize("horizon", ["finite", "infinite"])
def test_discrete_matches_a_plain_per_step_loop(horizon):
    plant, ref, Qk = _problem()
    P, S, T = 0.5, 3.0, ref.T
    sol = tv.solve(plant, ref, Qk, P=P, S=S, method="discrete", horizon=horizon)
    A, B, D = plant.A, plant.B, plant.D
    Ad, Bd = _zoh(A, B, T)
    r = np.asarray(ref.r)
    N = ref.N
    for j in range(2):
        Q = Qk[:, j]
        R = (solve_discrete_are(Ad, Bd, T * D.T @ Q[-1] @ D, T * P * np.eye(1))
             if horizon == "infinite" else D.T * S @ D)
        h = -D.T * S @ r[-1, j:j + 1]
        G = np.zeros((N, 1, 2))
        uff = np.zeros((N, 1))
        for k in range(N - 1, -1, -1):  # the Riccati difference equation, one step at a time
            W = T * P + Bd.T @ R @ Bd
            G[k] = -np.linalg.solve(W, Bd.T @ R @ Ad)
            uff[k] = -np.linalg.solve(W, Bd.T @ h)
            Ac = Ad + Bd @ G[k]
            R = T * D.T @ Q[k] @ D + Ac.T @ R @ Ac + G[k].T * (T * P) @ G[k]
            h = Ac.T @ h - T * D.T @ Q[k] @ r[k, j:j + 1]
        x = np.zeros((N, 2))
        x[0] = [r[0, j], 0.0]
        for k in range(N - 1):
            x[k + 1] = Ad @ x[k] + Bd @ (G[k] @ x[k] + uff[k])
        scale = np.abs(G).max()
        np.testing.assert_allclose(sol.G[:, j], G, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(sol.u_ff[:, j], uff, rtol=0, atol=1e-10 * np.abs(uff).max())
        np.testing.assert_allclose(sol.x_opt[:, j], x, rtol=0, atol=1e-10 * np.abs(x).max())
    # the raised weight raises the gain inside the window
    assert np.abs(sol.G[27, 0, 0, 0]) > np.abs(sol.G[5, 0, 0, 0])


def test_continuous_matches_an_ode_integration():
    # the Riccati (15) and adjoint (17) ODEs integrated backwards interval by interval (Q
    # constant on each, r affine) by scipy's adaptive Runge-Kutta, at 1e-12
    plant, ref, Qk = _problem(N=40, T=0.05)
    P, S = 0.5, 3.0
    sol = tv.solve(plant, ref, Qk, P=P, S=S, method="continuous", horizon="finite")
    A, B, D = plant.A, plant.B, plant.D
    Sig = B @ B.T / P
    r = np.asarray(ref.r)
    T, N = ref.T, ref.N
    for j in range(2):
        R = D.T * S @ D
        h = -D.T[:, 0] * S * r[-1, j]
        for k in range(N - 2, -1, -1):
            Qd = float(Qk[k, j, 0, 0])
            rk, rk1 = r[k, j], r[k + 1, j]

            def f(t, z, Qd=Qd, rk=rk, rk1=rk1, tk=k * T):
                Rm, hv = z[:4].reshape(2, 2), z[4:]
                rt = rk + (rk1 - rk) * (t - tk) / T
                dR = -A.T @ Rm - Rm @ A + Rm @ Sig @ Rm - D.T @ D * Qd
                dh = -(A - Sig @ Rm).T @ hv + D.T[:, 0] * Qd * rt
                return np.concatenate([dR.ravel(), dh])

            z = solve_ivp(f, ((k + 1) * T, k * T), np.concatenate([R.ravel(), h]),
                          rtol=1e-12, atol=1e-12, method="DOP853").y[:, -1]
            R, h = z[:4].reshape(2, 2), z[4:]
            np.testing.assert_allclose(sol.G[k, j, 0], -(B.T @ R)[0] / P, rtol=1e-8, atol=1e-8)
            np.testing.assert_allclose(sol.h[k, j], h, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("method", ["discrete", "continuous"])
@pytest.mark.parametrize("horizon", ["finite", "infinite"])
def test_constant_q_is_the_existing_solver(method, horizon):
    plant = plants.hydraulic(80.0, 0.3, 0.4)
    ref = references.sawtooth(0.5, 0.5, 1, 0.01, t_start=0.2, t_end=5.0)
    Q = 400.0
    Qk = tv.scaled_weights(Q, np.ones(ref.N), 1, 1)
    a = tv.solve(plant, ref, Qk, P=1.0, method=method, horizon=horizon)
    b = lqtrack.solve(plant, ref, Q=Q, P=1.0, method=method, horizon=horizon)
    Gb = np.broadcast_to(b.G, a.G.shape)
    for x, y in ((a.G, Gb), (a.u_ff, b.u_ff), (a.x_opt, b.x_opt), (a.y_opt, b.y_opt)):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-10 * max(1.0, np.abs(y).max()))


@pytest.mark.parametrize("method", ["discrete", "continuous"])
def test_constant_q_fixed_feedback_is_the_existing_solver(method):
    plant = plants.hydraulic(80.0, 0.3, 0.4)
    ref = references.sawtooth(0.5, 0.5, 1, 0.01, t_start=0.2, t_end=5.0)
    fb = np.array([[-20.0, 0.0, 0.0]])
    Qk = tv.scaled_weights(400.0, np.ones(ref.N), 1, 1)
    a = tv.solve(plant, ref, Qk, method=method, horizon="infinite", feedback=fb)
    b = lqtrack.solve(plant, ref, Q=400.0, method=method, horizon="infinite", feedback=fb)
    for x, y in ((a.u_ff, b.u_ff), (a.x_opt, b.x_opt)):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-10 * np.abs(y).max())


# ---- designs: the compiled run's log measured here ----------------------------------------
QUANTUM = 9.587379924285257e-05  # rad: the 16-bit encoder of the TR400 job

TR400_LQ = """
[job]
name = "{name}"
T = 0.01
unit = "rad"
u_unit = "V"
[plant]
kind = "hydraulic"
omega_h = 80.0
zeta = 0.3
K = 0.4
[hardware]
valve_limit = 10.0
dac_limit = 10.0
dac_bits = 12
quantization = 9.587379924285257e-05
[reference]
kind = "sawtooth"
amplitude = 0.5
velocity = 0.5
periods = 2
t_start = 1.0
t_end = 10.0
[design]
tolerance = 0.02
corner_tolerance = {corners}
[[run]]
name = "lq"
law = "lq"
Q = 1.0
method = "discrete"
"""
# the saw-tooth's corners: from t_start = 1 s every amplitude / velocity = 1 s quarter period,
# legs of 1, 2, 2, 2, 1 quarters
SAW_CORNERS = np.array([1.0, 2.0, 4.0, 6.0, 8.0, 9.0])
SAW_TOL = [0.02, 0.02, 0.012, 0.02, 0.02, 0.02]  # corner 2 tight, the others loose


def _cli(*args: str):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "lqtrack.cli", *args], capture_output=True,
                          text=True, timeout=600)


def _per_corner(t: np.ndarray, dev: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """The worst deviation of the samples nearest to each corner."""
    own = np.argmin(np.abs(t[:, None] - corners[None, :]), axis=1)
    return np.array([dev[own == i].max() for i in range(corners.size)])


def test_tr400_one_tight_corner_in_the_compiled_run(tmp_path):
    # `lqtrack design` prints each corner against its own tolerance and writes the Q(t)
    # windows; the designed job's compiled run keeps every corner in [90 %, 100 %] of its own
    # tolerance plus one encoder step: the tight one is met, the loose ones are not over-met
    from lqtrack.job.jobs import load_job
    from lqtrack.run.pipeline import run
    from lqtrack.run.runner import read_log
    from lqtrack.tables import read_tables

    job_file = tmp_path / "trc.toml"
    job_file.write_text(TR400_LQ.format(name="trc", corners=SAW_TOL))
    out = tmp_path / "out"
    res = _cli("design", str(job_file), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "corner 2 (own)" in res.stdout and "Q(t) window" in res.stdout
    designed = load_job(out / "trc.designed.toml")
    wins = designed.runs[0].Q_windows
    assert designed.design is None and wins
    # the tight corner's window raises the weight, the start's and the end's lower it
    factor = {int(np.argmin(np.abs(SAW_CORNERS - 0.5 * (w[0] + w[1])))): w[2] for w in wins}
    assert factor[2] > 1.0 and factor[0] < 1.0 and factor[5] < 1.0
    logs = run(designed, tmp_path / "run")
    log = read_log(logs["lq"])
    assert log["fault_code"].max() == 0
    worst = _per_corner(log["t"], np.abs(log["r0"] - log["y0"]), SAW_CORNERS)
    tol = np.array(SAW_TOL)
    assert np.all(worst >= 0.9 * tol) and np.all(worst <= tol + QUANTUM), worst / tol
    # the table carries a gain per sample, and its provenance the windows
    tab = read_tables(next((tmp_path / "run").glob("*.lqt")))
    assert tab.G.shape[0] == tab.N and tab.provenance["Q_windows"] == wins


POLY = """
[job]
name = "polyc"
T = 0.01
duration = 7.5
unit = "m"
[plant]
kind = "double_integrator"
[hardware]
quantization = 0.0
[reference]
kind = "polyline"
waypoints = [[0.0, 0.0], [0.6, 0.0], [0.6, 0.5], [0.0, 0.9]]
speed = 0.3
t_start = 0.5
t_end = 8.5
[weights]
P = 1.0
[design]
tolerance = 0.01
corner_tolerance = { 1 = 0.01, 2 = 0.004 }
[[run]]
name = "lq"
law = "lq"
method = "discrete"
"""


def _polyline_distance(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline through v, segment by segment."""
    out = np.full(len(p), np.inf)
    for a, b in itertools.pairwise(v):
        s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        out = np.minimum(out, np.linalg.norm(p - (a + s[:, None] * (b - a)), axis=1))
    return out


def test_polyline_corner_zones_in_the_compiled_run(tmp_path):
    # a 2-axis polyline with a 10 mm zone at its first bend and 4 mm at its second: the
    # compiled run's contour error (the logged output's distance to the polyline, computed
    # here) at each bend lies in [90 %, 100 %] of that bend's zone
    from lqtrack.design.search import design
    from lqtrack.job.jobs import load_job
    from lqtrack.run.pipeline import run
    from lqtrack.run.runner import read_log

    job_file = tmp_path / "polyc.toml"
    job_file.write_text(POLY)
    d = design(load_job(job_file))
    assert d.q_windows and not d.windows
    log = read_log(run(d.job, tmp_path / "run")["lq"])
    v = np.array([[0.0, 0.0], [0.6, 0.0], [0.6, 0.5], [0.0, 0.9]])
    corners = 0.5 + np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(v, axis=0),
                                                                      axis=1))]) / 0.3
    dev = _polyline_distance(np.stack([log["y0"], log["y1"]], 1), v)
    worst = _per_corner(log["t"], dev, corners)
    for i, tol in ((1, 0.01), (2, 0.004)):
        assert 0.9 * tol <= worst[i] <= tol, (i, worst[i])
    assert worst.max() <= 0.01  # the start and the end keep the global tolerance


def test_every_run_of_a_two_run_job_is_designed(tmp_path):
    # a job with the P-servo law lq_full and the full-state LQ law: each gets its own weights
    # (Kp, Q), written into the designed job, and each compiled run's worst |r - y| lies in
    # [90 %, 100 %] of the tolerance plus one encoder step
    from lqtrack.job.jobs import load_job
    from lqtrack.run.pipeline import run
    from lqtrack.run.runner import read_log

    text = TR400_LQ.format(name="two", corners="[]").replace("corner_tolerance = []\n", "")
    text = text.replace("periods = 2", "periods = 1").replace("t_end = 10.0", "t_end = 5.5")
    text += '[[run]]\nname = "lq_full"\nlaw = "lq_full"\nmethod = "discrete"\n'
    job_file = tmp_path / "two.toml"
    job_file.write_text(text)
    out = tmp_path / "out"
    res = _cli("design", str(job_file), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "two/lq: design" in res.stdout and "two/lq_full: design" in res.stdout
    designed = load_job(out / "two.designed.toml")
    lq, full = designed.run("lq"), designed.run("lq_full")
    assert lq.Q != 1.0 and full.Kp is not None
    logs = run(designed, tmp_path / "run")
    for name in ("lq", "lq_full"):
        log = read_log(logs[name])
        worst = float(np.abs(log["r0"] - log["y0"]).max())
        assert 0.9 * 0.02 <= worst <= 0.02 + QUANTUM, (name, worst)


@pytest.mark.parametrize("design, law, expect", [
    ("corner_tolerance = [0.01, 0.01]", "lq", "expected one tolerance per corner of the "
     "reference (6"),
    ("corner_tolerance = { 7 = 0.01 }", "lq", "corner 7 does not exist"),
    ("corner_tolerance = { a = 0.01 }", "lq", "design.corner_tolerance: expected corner "
     "indices"),
    ("corner_tolerance = { 2 = -1 }", "lq", "corner 2: a number > 0"),
    ("corner_tolerance = { 2 = 0.01 }", "lq_full", "per-corner tolerances need a full-state"),
])
def test_bad_corner_tolerance_is_one_line(tmp_path, design, law, expect):
    from lqtrack.errors import InputError

    text = TR400_LQ.format(name="bad", corners="0").replace("corner_tolerance = 0", design)
    job_file = tmp_path / "bad.toml"
    job_file.write_text(text.replace('law = "lq"', f'law = "{law}"'))
    with pytest.raises(InputError) as exc:
        lqtrack.design(str(job_file))
    msg = str(exc.value)
    assert expect in msg and "design.corner_tolerance" in msg and "\n" not in msg


def test_q_windows_need_a_full_state_law(tmp_path):
    res = _cli("generate", str(_bad_windows(tmp_path)), "-o", str(tmp_path / "o"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "run[0].Q_windows: a time-varying Q needs law 'lq'" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def _bad_windows(tmp_path):
    p = tmp_path / "w.toml"
    p.write_text('[job]\nname = "w"\n[plant]\nkind = "single_integrator"\n'
                 '[reference]\nkind = "sawtooth"\namplitude = 0.1\nvelocity = 0.1\nperiods = 1\n'
                 '[[run]]\nname = "p"\nlaw = "lq_simplified"\nKp = 5\n'
                 'Q_windows = [[1.0, 2.0, 4.0, 0.1]]\n')
    return p
