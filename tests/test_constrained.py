"""The constrained optimum (lqtrack.solution.constrained, law 7): the QP against the discrete LQ
tracker where no limit binds, the KKT conditions where one does (checked here from the
discrete adjoint, not from OSQP's multipliers), the cost against the unconstrained one and a
feasible competitor, the compiled run of a law-7 table, and the reader's refusal of a law-7
table without its trajectory."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from lqtrack.model import plants, references
from lqtrack.solution import solver
from lqtrack.solution.constrained import solve_constrained
from lqtrack.tables import Tables, encode_tables, reseal

OMEGA_H, ZETA, K, T = 80.0, 0.3, 0.4, 0.01
Q = (15.0 / K) ** 2  # omega = 15 rad/s, Q = (omega/K)^2 P
PLANT = plants.hydraulic(OMEGA_H, ZETA, K)
# saw-tooth at 0.5 rad/s: the ramps need 0.5 / K = 1.25 V of valve
REF = references.sawtooth(0.2, 0.5, 1, T, t_start=0.3, t_end=2.5)


def _zoh() -> tuple[np.ndarray, np.ndarray]:
    """The ZOH model at T from the block exponential, computed here."""
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = PLANT.A, PLANT.B
    E = expm(M * T)
    return E[:3, :3], E[:3, 3:]


def _cost(x: np.ndarray, u: np.ndarray, r: np.ndarray, Ad, Bd) -> float:
    """The sampled cost of (12) with S = 0 (docs/method.md): 1/2 sum T (Q e^2 + P u^2)."""
    e = r - x[:, 0]
    return 0.5 * T * float(np.sum(Q * e**2 + u**2))


def _forward(u: np.ndarray, x0: np.ndarray, Ad, Bd) -> np.ndarray:
    x = np.empty((u.size, 3))
    x[0] = x0
    for k in range(u.size - 1):
        x[k + 1] = Ad @ x[k] + Bd[:, 0] * u[k]
    return x


@pytest.fixture(scope="module")
def free():
    return solver.solve(PLANT, REF, Q=Q, P=1.0, S=0.0, method="discrete", horizon="finite")


def _r() -> np.ndarray:
    return np.asarray(REF.r, dtype=np.float64).reshape(REF.N, 1, 1)


@pytest.mark.parametrize("horizon", ["finite", "infinite"])
@pytest.mark.parametrize("u_max", [np.inf, 10.0])
def test_no_binding_limit_is_the_riccati_solution(horizon, u_max):
    sol = solver.solve(PLANT, REF, Q=Q, P=1.0, S=0.0, method="discrete", horizon=horizon)
    c = solve_constrained(sol, _r(), np.array([u_max]), sol.x_opt[0], shortcut=False)
    assert c.active == 0 and c.solve_time > 0.0  # OSQP solved it
    scale = np.abs(sol.x_opt).max(axis=(0, 1))  # per state: q, q', q''
    assert np.all(np.abs(c.x - sol.x_opt).max(axis=(0, 1)) <= 1e-9 * scale)
    assert np.abs(c.u - sol.u_opt).max() <= 1e-9 * np.abs(sol.u_opt).max()
    assert c.cost[0] == pytest.approx(c.cost_free[0], rel=1e-12)


def test_binding_limit_kkt(free):
    u_max = 1.0  # under the 1.25 V the ramps need
    c = solve_constrained(free, _r(), np.array([u_max]), free.x_opt[0])
    Ad, Bd = _zoh()
    x, u, r = c.x[:, 0], c.u[:, 0, 0], _r()[:, 0, 0]
    N = u.size
    assert np.abs(u).max() <= u_max
    assert c.active > 0
    # the dynamics hold
    assert np.abs(x[1:] - (x[:-1] @ Ad.T + np.outer(u[:-1], Bd[:, 0]))).max() <= 1e-9
    # stationarity via the discrete adjoint: lambda_N = 0 (S = 0),
    # lambda_k = T Q D^T (D x_k - r_k) + Ad^T lambda_{k+1}; mu_k = -(T P u_k + Bd^T lambda_{k+1})
    lam = np.zeros((N + 1, 3))
    for k in range(N - 1, 0, -1):
        lam[k] = T * Q * (x[k, 0] - r[k]) * np.array([1.0, 0.0, 0.0]) + Ad.T @ lam[k + 1]
    mu = -(T * u + lam[1:] @ Bd[:, 0])
    tol = 1e-7 * np.abs(lam[1:] @ Bd[:, 0]).max()
    inside = np.abs(u) < u_max * (1.0 - 1e-7)
    upper, lower = u >= u_max * (1.0 - 1e-7), u <= -u_max * (1.0 - 1e-7)
    assert upper.any() and lower.any()
    # complementary slackness: no multiplier off the bounds, and the right sign on them
    assert np.abs(mu[inside]).max() <= tol
    assert mu[upper].min() >= -tol and mu[lower].max() <= tol


def test_cost_between_free_and_clipped(free):
    u_max = 1.0
    c = solve_constrained(free, _r(), np.array([u_max]), free.x_opt[0])
    Ad, Bd = _zoh()
    r = _r()[:, 0, 0]
    J_c = _cost(c.x[:, 0], c.u[:, 0, 0], r, Ad, Bd)
    J_free = _cost(free.x_opt[:, 0], free.u_opt[:, 0, 0], r, Ad, Bd)
    # competitor: the unconstrained u* clipped to the limit and simulated forward
    u_clip = np.clip(free.u_opt[:, 0, 0], -u_max, u_max)
    J_clip = _cost(_forward(u_clip, free.x_opt[0, 0], Ad, Bd), u_clip, r, Ad, Bd)
    assert J_free < J_c < J_clip
    assert float(c.cost[0]) == pytest.approx(J_c, rel=1e-9)


JOB = """
[job]
name = "cons"
T = 0.01
unit = "rad"
u_unit = "V"

[plant]
kind = "hydraulic"
omega_h = 80.0
zeta = 0.3
K = 0.4

[hardware]
valve_limit = 1.0
output_limit = 1.0

[reference]
kind = "sawtooth"
amplitude = 0.2
velocity = 0.5
periods = 1
t_start = 0.3
t_end = 2.5

[design]
tolerance = 0.01
limits = "constrained"

[[run]]
name = "lq"
law = "lq"
method = "discrete"
"""


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lqtrack.cli", *args], capture_output=True,
                          text=True)


def test_design_generate_run(tmp_path: Path):
    """`lqtrack design` prints the table; the designed job's compiled run follows x*, y* of
    the QP to 1e-9 (no noise, the exact ZOH plant) and never reaches the limit."""
    from lqtrack.run.runner import read_log
    from lqtrack.tables import read_tables

    job = tmp_path / "cons.toml"
    job.write_text(JOB)
    out = tmp_path / "out"
    p = _cli("design", str(job), "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert "limits = 'constrained'" in p.stdout and "OSQP" in p.stdout
    designed = out / "cons.designed.toml"
    data = tomllib.loads(designed.read_text())
    assert data["constrained"] == {"run": "lq", "u_max": [0.95]}
    for cmd in (("generate", str(designed), "-o", str(out)),
                ("run", str(designed), "--tables", str(out), "-o", str(out))):
        p = _cli(*cmd)
        assert p.returncode == 0, p.stderr
    tab = read_tables(out / "cons-lq.lqt")
    assert tab.law == "constrained" and tab.h is None
    # lqtrack check's planned size bounds the file's from above by at most the costs' digits
    # and one alignment (no h section in law 7; the costs are known only once solved)
    from lqtrack.job import feasibility
    from lqtrack.job.jobs import load_job

    dj = load_job(designed)
    N, J = feasibility.sample_count(dj)
    size = (out / "cons-lq.lqt").stat().st_size
    assert size <= feasibility.planned_bytes(dj, dj.run("lq"), N, J) <= size + 128
    assert np.abs(tab.u_opt).max() <= 0.95
    log = read_log(out / "cons-lq.log.csv")
    n = min(tab.N, log["y0"].size)
    assert np.all(log["fault_code"] == 0)
    assert np.abs(log["y0"][:n] - tab.y_opt[:n, 0, 0]).max() <= 1e-9
    assert np.abs(log["u0"][:n] - tab.u_opt[:n, 0, 0]).max() <= 1e-9
    # never saturates: the written control stays under the held limit, below the clamp
    assert np.abs(log["u0"]).max() <= 0.95 + 1e-9
    # the limit binds (the QP is not the unconstrained law in disguise)
    assert int(np.sum(np.abs(tab.u_opt[:, 0, 0]) >= 0.95 * (1 - 1e-9))) > 10


def _law7_without_trajectory() -> bytes:
    N = 4
    tab = Tables(law="lq_discrete", T=T, t0=0.0, G=np.full((1, 1, 1, 3), -1.0),
                 F=np.zeros((1, 1, 1)), Kv=np.zeros((1, 1, 1)), r=np.zeros((N, 1, 1)),
                 u_ff=np.zeros((N, 1, 1)), h=np.zeros((N, 1, 3)), provenance={"tool": "t"})
    data = bytearray(encode_tables(tab))
    data[21] = 7  # the law byte: constrained
    return reseal(data)


def test_law7_needs_x_opt_and_u_opt():
    from lqtrack.errors import TableError
    from lqtrack.tables import decode_table_file

    with pytest.raises(TableError) as exc:
        decode_table_file(_law7_without_trajectory(), "t.lqt")
    assert exc.value.status == "kTableMissingSection"
    assert str(exc.value) == "t.lqt: section x_opt absent"


def test_windows(free, monkeypatch):
    """A table solved in overlapping windows: exactly the tracker where no limit binds; with
    a binding limit one feasible trajectory of the plant whose cost is the one-QP optimum's
    once the overlap (1 s) outlasts the active stretches (0.7 s on these ramps)."""
    from lqtrack.solution import constrained as cs

    whole = solve_constrained(free, _r(), np.array([1.0]), free.x_opt[0])
    monkeypatch.setattr(cs, "WINDOW", 150)
    monkeypatch.setattr(cs, "OVERLAP", 100)
    free_w = solve_constrained(free, _r(), np.array([np.inf]), free.x_opt[0], shortcut=False)
    assert free_w.windows == 4  # 251 samples: windows at 0, 50, 100 and the last 101 from 150
    assert np.abs(free_w.x - free.x_opt).max() <= 1e-9 * np.abs(free.x_opt).max()
    assert np.abs(free_w.u - free.u_opt).max() <= 1e-9 * np.abs(free.u_opt).max()
    bound = solve_constrained(free, _r(), np.array([1.0]), free.x_opt[0])
    assert np.abs(bound.u).max() <= 1.0
    Ad, Bd = _zoh()  # the pieces join into one trajectory of the plant
    x, u = bound.x[:, 0], bound.u[:, 0, 0]
    assert np.abs(x[1:] - (x[:-1] @ Ad.T + np.outer(u[:-1], Bd[:, 0]))).max() <= 1e-9
    assert whole.cost[0] * (1 - 1e-12) <= bound.cost[0] <= whole.cost[0] * (1 + 1e-6)


@pytest.mark.parametrize("edit, expect", [
    (('law = "lq"', 'law = "lq_full"\nKp = 40.0'),
     "constrained.run: run 'lq' has law 'lq_full', method 'discrete': the constrained optimum "
     "needs law 'lq'"),
    (("u_max = [0.95]", "u_max = [0.95, 1.0]"),
     "run 'lq': constrained.u_max: expected one value or 1 (one per axis), got 2"),
    (("output_limit = 1.0", "output_limit = 1.0\ndelay = true"),
     "run 'lq': hardware.delay = true: the constrained optimum is solved for the plant without "
     "the one-sample output delay"),
])
def test_bad_constrained_section_is_one_line(tmp_path: Path, edit, expect):
    text = JOB.replace('[design]\ntolerance = 0.01\nlimits = "constrained"',
                       '[constrained]\nrun = "lq"\nu_max = [0.95]')
    text = text.replace('method = "discrete"', 'method = "discrete"\nQ = 1406.25').replace(*edit)
    job = tmp_path / "bad.toml"
    job.write_text(text)
    p = _cli("check", str(job))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and "Traceback" not in p.stderr


def test_finite_horizon_table_in_memory(tmp_path: Path):
    """A hand-written [constrained] with per-sample gains (horizon "finite"), run through the
    bindings: the log follows x*, u* of the QP to 1e-9 and stays at or under u_max."""
    from lqtrack.job.jobs import parse_job
    from lqtrack.run.pipeline import build_reference, tables_for
    from lqtrack.study.simulate import run_log
    from lqtrack.tables import write_tables

    text = JOB.replace('[design]\ntolerance = 0.01\nlimits = "constrained"',
                       '[constrained]\nrun = "lq"\nu_max = 0.9')
    text = text.replace('method = "discrete"', 'method = "discrete"\nhorizon = "finite"\n'
                        'Q = 1406.25')
    job = parse_job(tomllib.loads(text), tmp_path / "fin.toml")
    run = job.runs[0]
    tab = tables_for(job, run, build_reference(job))
    assert tab.law == "constrained" and tab.Ng == tab.N
    path = tmp_path / "fin.lqt"
    write_tables(path, tab)
    log = run_log(job, run, path)
    n = tab.N
    assert np.all(log["fault_code"] == 0)
    assert np.abs(log["y0"][:n] - tab.y_opt[:, 0, 0]).max() <= 1e-9
    assert np.abs(log["u0"][:n] - tab.u_opt[:, 0, 0]).max() <= 1e-9
    assert np.abs(log["u0"]).max() <= 0.9 + 1e-9
    assert int(np.sum(np.abs(tab.u_opt) >= 0.9 * (1 - 1e-9))) > 10  # the limit binds
