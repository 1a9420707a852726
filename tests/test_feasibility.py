"""Feasibility before anything runs (issue 11 C): `lqtrack check` and the checks `lqtrack
generate` makes first. Numbers come from outside lqtrack.job.feasibility: closed loops built by
hand here and their eigenvalues from numpy, a brute-force scan for the sampled Kp bound, the
hydraulic loop simulated here for the predicted valve signal, the steady ramp's v/K, and the
sizes of tables really written."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from lqtrack.job import feasibility
from lqtrack.job.jobs import load_job

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([LQTRACK, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def hydraulic_zoh(omega_h: float, zeta: float, K: float, T: float):
    """(7)-(9) by hand, ZOH through the block exponential."""
    A = np.array([[0, 1, 0], [0, 0, 1], [0, -omega_h**2, -2 * zeta * omega_h]], float)
    B = np.array([[0], [0], [K * omega_h**2]], float)
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = A, B
    E = expm(M * T)
    return E[:3, :3], E[:3, 3:]


def p_loop_modulus(Ad, Bd, Kp, delay: bool):
    """Largest |eigenvalue| of the sampled loop u = -Kp z1, for one Kp or an array of them."""
    kp = np.atleast_1d(np.asarray(Kp, float))[:, None, None]
    C = np.zeros((1, Ad.shape[0]))
    C[0, 0] = 1.0
    if delay:  # state [x; u_pending]: the output computed at k reaches the valve at k+1
        top = np.broadcast_to(np.hstack([Ad, Bd]), (kp.shape[0], *Ad.shape[:1], Ad.shape[1] + 1))
        bottom = np.concatenate([-kp * C, np.zeros((kp.shape[0], 1, 1))], -1)
        Phi = np.concatenate([top, bottom], 1)
    else:
        Phi = Ad - kp * (Bd @ C)
    rho = np.abs(np.linalg.eigvals(Phi)).max(-1)
    return float(rho[0]) if np.ndim(Kp) == 0 else rho


def hz_job(tmp_path: Path) -> Path:
    text = (EXAMPLES / "tr400.toml").read_text(encoding="utf-8")
    assert "omega_h = 80.0 " in text
    path = tmp_path / "tr400.toml"
    path.write_text(text.replace("omega_h = 80.0 ", "omega_h = 12.7 "), encoding="utf-8")
    return path


# ------------------------------------------------------------------------------ stability


@pytest.mark.parametrize("delay", [False, True])
def test_closed_loop_modulus_matches_a_hand_built_loop(delay):
    T, Kp = 0.01, 46.25
    Ad, Bd = hydraulic_zoh(12.7, 0.3, 0.4, T)
    expected = p_loop_modulus(Ad, Bd, Kp, delay)
    import lqtrack.model.plants as plants
    from lqtrack.solution.discrete import zoh

    pl = plants.hydraulic(12.7, 0.3, 0.4)
    Ad2, Bd2 = (a[0] for a in zoh(pl.A[None], pl.B[None], T))
    got = feasibility.spectral_radius(feasibility.closed_loop(Ad2, Bd2, -Kp * pl.D, delay))
    assert got == pytest.approx(expected, rel=1e-12)
    assert expected > 1.0  # the Hz slip: unstable


@pytest.mark.parametrize("omega_h,delay", [(80.0, False), (80.0, True), (12.7, False)])
def test_sampled_kp_bound_matches_a_brute_force_scan(omega_h, delay):
    T, K, zeta = 0.01, 0.4, 0.3
    Ad, Bd = hydraulic_zoh(omega_h, zeta, K, T)
    continuous = 2 * zeta * omega_h / K  # K Kp < 2 zeta omega_h
    grid = np.linspace(continuous / 4000, continuous * 1.5, 6000)
    rho = p_loop_modulus(Ad, Bd, grid, delay)
    first_bad = grid[np.argmax(rho >= 1.0)]
    assert rho[0] < 1.0 and rho.max() >= 1.0 and np.all(rho[grid < first_bad] < 1.0)
    step = grid[1] - grid[0]
    got = feasibility.sampled_kp_bound(Ad, Bd, np.array([[1.0, 0, 0]]), delay, continuous * 4)
    assert first_bad - step <= got <= first_bad
    assert got < continuous  # sampling lowers the bound


def test_check_refuses_omega_h_given_in_hz(tmp_path):
    job = hz_job(tmp_path)
    proc = cli("check", job.name, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    runs = [r.name for r in load_job(job).runs]
    assert len(lines) == len(runs) == 6 and "Traceback" not in proc.stderr
    Ad, Bd = hydraulic_zoh(12.7, 0.3, 0.4, 0.01)
    rho = p_loop_modulus(Ad, Bd, 18.5 / 0.4, False)
    for run, line in zip(runs, lines, strict=True):
        assert line.startswith(f"lqtrack check: error: tr400.toml: run '{run}': "), line
        got = float(re.search(r"eigenvalue modulus ([0-9.]+)", line).group(1))
        assert got == pytest.approx(rho, rel=1e-5)
        assert "2·zeta·omega_h = 7.62 rad/s" in line  # 2 * 0.3 * 12.7
        assert "servo.bandwidth" in line and "plant.omega_h" in line and "Hz" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tr400.toml"]
    gen = cli("generate", job.name, "-o", "out", cwd=tmp_path)
    assert gen.returncode == 2 and not (tmp_path / "out").exists()
    # `lqtrack run` without --tables generates them: the same checks, the same refusal
    run = cli("run", job.name, "-o", "out", cwd=tmp_path)
    assert run.returncode == 2 and not (tmp_path / "out").exists()
    assert [line.split(": error: ", 1)[1] for line in run.stderr.splitlines()] == \
        [line.split(": error: ", 1)[1] for line in lines]


def test_p_loop_on_a_double_integrator_is_never_stable(tmp_path):
    (tmp_path / "di.toml").write_text("""\
[job]
name = "di"
[plant]
kind = "double_integrator"
[reference]
kind = "polyline"
waypoints = [[0.0], [0.5]]
speed = 0.5
[[run]]
name = "lq_full"
law = "lq_full"
Kp = 10.0
""", encoding="utf-8")
    proc = cli("check", "di.toml", cwd=tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    assert "not stable for any Kp" in line and "law 'lq'" in line
    # sampled P on x1 of the double integrator: det = 1 + Kp T^2 / 2 > 1 at every Kp
    T, Kp = 0.01, 10.0
    Phi = np.array([[1 - Kp * T**2 / 2, T], [-Kp * T, 1.0]])
    rho = max(abs(np.linalg.eigvals(Phi)))
    got = float(re.search(r"modulus ([0-9.]+)", line).group(1))
    assert got == pytest.approx(rho, rel=1e-5) and rho > 1.0


# -------------------------------------------------------------------------------- limits

SAT_JOB = """\
[job]
name = "sat"
T = 0.01
u_unit = "V"

[plant]
kind = "hydraulic"
omega_h = 80.0
zeta = 0.3
K = 0.4

[servo]
bandwidth = 18.5

[hardware]
valve_limit = 10.0

[reference]
kind = "sawtooth"
amplitude = 4.96
velocity = 4.96
periods = 1
t_start = 1.0

[[run]]
name = "p"
law = "p"
"""


def simulate_p_servo(text_T=0.01, omega_h=80.0, zeta=0.3, K=0.4, Kp=18.5 / 0.4, v=4.96,
                     amp=4.96, t_start=1.0):
    """The valve signal of the P servo u = Kp (r - y) on the hydraulic joint, from rest."""
    T = text_T
    Ad, Bd = hydraulic_zoh(omega_h, zeta, K, T)
    q = amp / v
    t = np.arange(round((t_start + 4 * q) / T) + 1) * T
    # triangle: up to +amp, down to -amp, back to 0
    s = np.clip(t - t_start, 0, None)
    r = np.interp(s, [0, q, 3 * q, 4 * q, 1e9], [0, amp, -amp, 0, 0])
    x = np.zeros(3)
    u = np.empty(t.size)
    for k in range(t.size):
        u[k] = Kp * (r[k] - x[0])
        x = Ad @ x + Bd[:, 0] * u[k]
    return t, u


def test_saturating_reference_is_refused_with_time_axis_value_limit(tmp_path):
    (tmp_path / "sat.toml").write_text(SAT_JOB, encoding="utf-8")
    proc = cli("check", "sat.toml", cwd=tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    t, u = simulate_p_servo()
    k = int(np.argmax(abs(u)))
    assert abs(u[k]) == pytest.approx(4.96 / 0.4, rel=0.03)  # the ramp needs v/K = 12.4 V
    m = re.search(r"the reference asks (-?[0-9.]+) V at t = ([0-9.]+) s on axis 0; "
                  r"hardware.valve_limit = 10 V: slow the reference or raise the limit", line)
    assert m, line
    assert float(m.group(1)) == pytest.approx(u[k], abs=0.051)
    assert float(m.group(2)) == pytest.approx(t[k], abs=0.0051)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sat.toml"]


def test_allow_saturation_warns_and_generates(tmp_path):
    (tmp_path / "sat.toml").write_text(SAT_JOB, encoding="utf-8")
    refused = cli("generate", "sat.toml", "-o", "out", cwd=tmp_path)
    assert refused.returncode == 2 and not (tmp_path / "out").exists()
    proc = cli("generate", "sat.toml", "-o", "out", "--allow-saturation", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stderr.splitlines()
    assert line.startswith("lqtrack generate: warning: sat.toml: run 'p': the reference asks ")
    assert (tmp_path / "out" / "sat-p.lqt").is_file()


def test_feasible_reference_passes_with_its_peak(tmp_path):
    (tmp_path / "ok.toml").write_text(SAT_JOB.replace("velocity = 4.96", "velocity = 2.0"),
                                      encoding="utf-8")
    proc = cli("check", "ok.toml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    _t, u = simulate_p_servo(v=2.0)
    peak = float(re.search(r"peak \|u\| = ([0-9.]+) V", proc.stdout).group(1))
    assert peak == pytest.approx(abs(u).max(), rel=1e-3)


# ---------------------------------------------------------------------------------- size


def test_planned_bytes_equal_the_written_tables(tmp_path):
    text = (EXAMPLES / "tr400.toml").read_text(encoding="utf-8") + """
[[run]]
name = "lq_finite"
law = "lq"
Q = 1e4
horizon = "finite"
"""
    (tmp_path / "j.toml").write_text(text, encoding="utf-8")
    checked = cli("check", "j.toml", cwd=tmp_path)
    assert checked.returncode == 0, checked.stderr
    planned = dict(re.findall(r"^tr400/(\S+): OK; \d+ samples, table (\d+) bytes",
                              checked.stdout, re.M))
    gen = cli("generate", "j.toml", "-o", "out", "--dtype", "float32", cwd=tmp_path)
    assert gen.returncode == 0, gen.stderr
    job = load_job(tmp_path / "j.toml")
    assert len(planned) == len(job.runs) == 7
    N, J = feasibility.sample_count(job)
    for run in job.runs:
        path = tmp_path / "out" / f"tr400-{run.name}.lqt"
        assert path.stat().st_size == feasibility.planned_bytes(job, run, N, J, "float32")
    gen64 = cli("generate", "j.toml", "-o", "out64", cwd=tmp_path)
    assert gen64.returncode == 0
    for name, size in planned.items():
        assert (tmp_path / "out64" / f"tr400-{name}.lqt").stat().st_size == int(size)


def test_arm_table_size_is_planned_exactly(tmp_path):
    job = load_job(EXAMPLES / "arm.toml")
    from lqtrack.run.pipeline import build_reference, tables_for
    from lqtrack.tables import encode_tables

    ref = build_reference(job)
    assert feasibility.sample_count(job) == (ref.N, ref.J)
    run = job.runs[0]
    assert len(encode_tables(tables_for(job, run, ref))) == feasibility.planned_bytes(
        job, run, ref.N, ref.J)


def test_size_limit_and_key(tmp_path):
    (tmp_path / "s.toml").write_text(SAT_JOB.replace("T = 0.01", "T = 0.01\nmax_table_mb = 0.01")
                                     .replace("velocity = 4.96", "velocity = 1.0"),
                                     encoding="utf-8")
    proc = cli("generate", "s.toml", "-o", "out", cwd=tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    N = round((1.0 + 4 * 4.96) / 0.01) + 1  # the sawtooth's samples
    assert f"{N} samples" in line and "job.max_table_mb = 0.01" in line
    assert not (tmp_path / "out").exists()


def test_csv_in_milliseconds_is_refused_fast(tmp_path):
    # 100 s of motion written in ms: 10^7 samples at 100 Hz, a 1 GB table
    with open(tmp_path / "ms.csv", "w", encoding="utf-8") as f:
        f.write("t_ms,q\n")
        f.writelines(f"{k * 1000},{0.1 * (k % 2)}\n" for k in range(101))
    (tmp_path / "ms.toml").write_text("""\
[job]
name = "ms"
[plant]
kind = "single_integrator"
[reference]
kind = "csv"
path = "ms.csv"
[[run]]
name = "lq"
law = "lq"
Q = 100.0
""", encoding="utf-8")
    t0 = time.monotonic()
    proc = cli("generate", "ms.toml", "-o", "out", cwd=tmp_path)
    assert time.monotonic() - t0 < 10.0  # interpreter start on a loaded 2-core machine
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    assert "10000001 samples" in line and "max_table_mb" in line
    assert "ms.csv spans 100000 s: are its times in ms" in line
    assert not (tmp_path / "out").exists()


def test_job_over_4_gb_is_refused_at_once(tmp_path):
    (tmp_path / "big.toml").write_text("""\
[job]
name = "big"
[plant]
kind = "hydraulic"
omega_h = 62.8
zeta = 0.3
K = 1.0
[reference]
kind = "polyline"
waypoints = [[0, 0, 0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1, 1, 1]]
speed = 2.9e-5
[[run]]
name = "lq"
law = "lq"
Q = 1e4
horizon = "finite"
""", encoding="utf-8")
    t0 = time.monotonic()
    proc = cli("generate", "big.toml", "-o", "out", cwd=tmp_path)
    wall = time.monotonic() - t0
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    assert "hard limit of 4294967296 bytes" in line, line
    assert wall < 3.0, wall
    assert not (tmp_path / "out").exists()


def test_arm_torque_prediction_matches_the_compiled_run(tmp_path):
    """The peak joint torque the check predicts is the one the compiled controller commands
    against the emulated arm (its log's tau columns), to the 3 digits the message prints."""
    text = (EXAMPLES / "arm.toml").read_text(encoding="utf-8")
    (tmp_path / "arm.toml").write_text(text, encoding="utf-8")
    ran = cli("run", "arm.toml", "-o", "out", "--run", "lq", cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    log = np.genfromtxt(tmp_path / "out" / "arm-lq.log.csv", delimiter=",", names=True)
    tau = np.abs(np.stack([log["tau0"], log["tau1"]], -1))
    k, j = np.unravel_index(int(np.argmax(tau)), tau.shape)
    limited = text.replace("sub_rate = 1000.0", "sub_rate = 1000.0\ntorque_limit = 10.0")
    (tmp_path / "limited.toml").write_text(limited, encoding="utf-8")
    proc = cli("check", "limited.toml", "--run", "lq", cwd=tmp_path)
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    m = re.search(r"asks (-?[0-9.]+) N m at t = ([0-9.]+) s on joint (\d); "
                  r"hardware.torque_limit = 10 N m", line)
    assert m, line
    assert abs(float(m.group(1))) == pytest.approx(tau[k, j], rel=0.01)
    assert int(m.group(3)) == j
    assert float(m.group(2)) == pytest.approx(log["t"][k], abs=0.05)


def test_detectability_does_not_depend_on_the_scale_of_q():
    """(A, c D) is detectable iff (A, D) is, for any c != 0: Q = 1e60 is not 'raise Q'."""
    from lqtrack.job.validate import detectable, stabilizable
    from lqtrack.model import plants

    pl = plants.hydraulic(62.8, 0.3, 1.0)
    for c in (1e-30, 1.0, 1e30, 1e60):
        assert detectable(pl.A, c * pl.D) and stabilizable(pl.A, c * pl.B)
    assert not detectable(pl.A, 1e30 * np.array([[0.0, 1.0, 0.0]]))  # position unobserved


def test_api_refuses_a_weight_the_riccati_recursion_would_overflow():
    import lqtrack
    from lqtrack.errors import InputError
    from lqtrack.model import plants, references

    ref = references.sawtooth(0.25, 0.5, 1, 0.01)
    with pytest.raises(InputError, match=r"weight Q: its largest entry = 1e\+300 overflows.*"
                       r"lower Q$"):
        lqtrack.solve(plants.double_integrator(), ref, Q=1e300)
