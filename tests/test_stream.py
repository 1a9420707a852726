"""Generation in chunks (issue 16 §1): the chunked solution against the one-chunk solution and
a per-step loop written here, the streamed table file against zlib's CRC-32 and the whole-file
writer, and `lqtrack generate`'s peak memory measured from outside (/usr/bin/time) for a job
and for one four times as long."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from lqtrack.model import plants
from lqtrack.model import references as refs
from lqtrack.solution import solver
from lqtrack.solution.stream import solve_stream
from lqtrack.table_stream import crc32_combine, from_tables, materialise, write_source
from lqtrack.tables import Tables, encode_tables, read_tables

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
FB = np.array([[-46.25, 0.0, 0.0]])  # the P loop (47) on z1 of the hydraulic joint

CASES = [
    ("hydraulic P loop, continuous", plants.hydraulic(80.0, 0.3, 0.4),
     dict(Q=46.25**2, P=1.0, method="continuous", horizon="finite", feedback=FB)),
    ("hydraulic P loop, discrete", plants.hydraulic(80.0, 0.3, 0.4),
     dict(Q=46.25**2, P=1.0, method="discrete", horizon="finite", feedback=FB)),
    ("double integrator, continuous finite", plants.double_integrator(),
     dict(Q=1e4, P=1.0, S=10.0, method="continuous", horizon="finite")),
    ("double integrator, discrete finite", plants.double_integrator(),
     dict(Q=1e4, P=1.0, S=10.0, method="discrete", horizon="finite")),
    ("hydraulic LQ, continuous infinite", plants.hydraulic(80.0, 0.3, 0.4),
     dict(Q=1e3, P=1.0, method="continuous", horizon="infinite")),
    ("hydraulic LQ, discrete finite", plants.hydraulic(80.0, 0.3, 0.4),
     dict(Q=1e3, P=1.0, method="discrete", horizon="finite")),
]


def reference() -> refs.Reference:
    return refs.polyline([[0.0, 0.0], [1.0, 0.5], [-0.5, 1.0], [0.2, 0.1]], 0.5, 0.001,
                         t_start=0.5, t_end=12.0)


def joined(st, chunk: int) -> dict[str, np.ndarray]:
    parts: dict[str, list[np.ndarray]] = {}
    k_next = 0
    for k0, block in st.blocks(chunk):
        assert k0 == k_next
        k_next = k0 + block["h"].shape[0]
        assert block["h"].shape[0] <= chunk
        for name, a in block.items():
            parts.setdefault(name, []).append(a)
    assert k_next == st.N
    return {name: np.concatenate(a) for name, a in parts.items()}


@pytest.mark.parametrize("name, plant, kw", CASES, ids=[c[0] for c in CASES])
def test_chunked_equals_one_chunk(name, plant, kw):
    """Chunks of 300, 4096 and 1000 + odd ends give the numbers of one chunk (each chunk's
    recursions start from the last state of the one before): within 1e-14 of each array's
    largest value."""
    ref = reference()
    st = solve_stream(plant, ref, **kw)
    whole = joined(st, ref.N)
    for chunk in (300, 1001, 4096):
        part = joined(st, chunk)
        assert part.keys() == whole.keys()
        for key, a in whole.items():
            scale = max(1.0, float(np.abs(a).max()))
            assert np.abs(part[key] - a).max() <= 1e-14 * scale, (key, chunk)


@pytest.mark.parametrize("name, plant, kw", CASES, ids=[c[0] for c in CASES])
def test_chunked_equals_solve(name, plant, kw):
    """The stream is solve()'s solution."""
    ref = reference()
    sol = solver.solve(plant, ref, **kw)
    part = joined(solve_stream(plant, ref, **kw), 777)
    for key in ("h", "u_ff", "x_opt", "y_opt", "u_opt"):
        a = getattr(sol, key)
        for i in range(a.shape[2]):  # per component: the states have different scales
            scale = max(1e-300, float(np.abs(a[..., i]).max()))
            assert np.abs(part[key][..., i] - a[..., i]).max() <= 1e-12 * scale, (key, i)
    if "G" in part:
        assert np.array_equal(part["G"], sol.G)


def test_chunked_adjoint_against_loop():
    """Discrete P loop (fixed feedback): h_k = Ac^T h_{k+1} - T D^T Q r_k, h_N = 0 (S = 0),
    u_ff_k = -(T P)^-1 Bd^T h_{k+1} and x_{k+1} = Ac x_k + Bd u_ff_k by a plain loop here."""
    pl = plants.hydraulic(80.0, 0.3, 0.4)
    ref = refs.polyline([[0.0], [1.0], [-0.4]], 0.5, 0.002, t_start=0.3, t_end=7.0)
    T, Q, P = 0.002, 46.25**2, 1.0
    part = joined(solve_stream(pl, ref, Q=Q, P=P, method="discrete", feedback=FB), 500)
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = pl.A, pl.B
    E = expm(M * T)
    Ad, Bd = E[:3, :3], E[:3, 3:]
    Ac = Ad + Bd @ FB
    r = np.asarray(ref.r)[:, 0]
    N = r.size
    h = np.zeros((N + 1, 3))
    for k in range(N - 1, -1, -1):
        h[k] = Ac.T @ h[k + 1] - T * Q * pl.D[0] * r[k]
    uff = np.array([-(Bd.T @ h[k + 1]) / (T * P) for k in range(N)])
    x = np.zeros((N, 3))
    for k in range(N - 1):
        x[k + 1] = Ac @ x[k] + Bd[:, 0] * uff[k, 0]
    for key, want in (("h", h[:N]), ("u_ff", uff), ("x_opt", x)):
        got = part[key][:, 0]
        for i in range(want.shape[1]):
            scale = float(np.abs(want[:, i]).max())
            assert np.abs(got[:, i] - want[:, i]).max() <= 1e-10 * scale, (key, i)


@pytest.mark.parametrize("len2", [0, 1, 7, 64, 1000, 65537])
def test_crc32_combine(len2):
    rng = np.random.default_rng(len2)
    a = rng.bytes(333)
    b = rng.bytes(len2)
    assert crc32_combine(zlib.crc32(a), zlib.crc32(b), len(b)) == zlib.crc32(a + b)


def _tables(traj: bool, varying: bool) -> Tables:
    rng = np.random.default_rng(3)
    N, J = 1500, 2
    G = rng.normal(size=(N if varying else 1, J, 1, 2))
    return Tables(law="lq_discrete", T=0.01, t0=0.5, G=G, F=np.zeros((J, 1, 1)),
                  Kv=np.zeros((J, 1, 1)), r=rng.normal(size=(N, J, 1)),
                  u_ff=rng.normal(size=(N, J, 1)), h=rng.normal(size=(N, J, 2)),
                  x_opt=rng.normal(size=(N, J, 2)) if traj else None,
                  y_opt=rng.normal(size=(N, J, 1)) if traj else None,
                  u_opt=rng.normal(size=(N, J, 1)) if traj else None,
                  provenance={"tool": "test"}, plant_model="kind=test")


@pytest.mark.parametrize("traj, varying", [(True, True), (False, False), (True, False)])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_streamed_file_is_encode_tables(tmp_path, traj, varying, dtype):
    """write_source in blocks of 256 writes the bytes encode_tables writes for the whole
    arrays, and the compiled reader accepts its CRC."""
    t = _tables(traj, varying)
    path = tmp_path / "t.lqt"
    write_source(path, from_tables(t), dtype, chunk=256)
    assert path.read_bytes() == encode_tables(t, dtype)
    back = read_tables(path)
    assert np.array_equal(back.h, t.h.astype(dtype).astype(np.float64))
    m = materialise(from_tables(t), 100)
    assert np.array_equal(m.h, t.h) and np.array_equal(m.G, t.G)


def test_streamed_nonfinite_names_the_row(tmp_path):
    t = _tables(True, False)
    h = t.h.copy()
    h[1300, 1, 0] = np.nan
    from lqtrack.errors import InputError
    from lqtrack.tables import replace

    with pytest.raises(InputError, match=r"section h element \[1300, 1, 0\]"):
        write_source(tmp_path / "t.lqt", from_tables(replace(t, h=h)), chunk=256)
    assert not any(tmp_path.iterdir())  # the staged file is removed


JOB = """\
[job]
name = "long"
T = 0.001
max_table_mb = 4000
chunk_samples = {chunk}
[plant]
kind = "hydraulic"
omega_h = 62.8
zeta = 0.3
K = 1.0
[servo]
bandwidth = 18.5
[hardware]
valve_limit = 10.0
[reference]
kind = "polyline"
waypoints = [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.8, 0.6, -0.5, 0.4, -0.3],
             [-1.0, -0.8, -0.6, 0.5, -0.4, 0.3], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
speed = {speed}
t_start = 1.0
t_end = {t_end}
[[run]]
name = "lq_full"
law = "lq_full"
method = "discrete"
[[run]]
name = "lq"
law = "lq"
method = "continuous"
Q = 1e4
"""


def _job(tmp_path: Path, minutes: float, chunk: int) -> Path:
    t_end = 60.0 * minutes
    path = tmp_path / f"long-{minutes:g}-{chunk}.toml"
    # three legs of length 1.58, 3.16 and 1.58 (6 axes) over most of the program
    path.write_text(JOB.format(chunk=chunk, speed=6.4 / (t_end - 5.0), t_end=t_end))
    return path


def test_generate_chunked_equals_unchunked(tmp_path):
    """`lqtrack generate` with [job] chunk_samples = 2048 (15 chunks) and = 2^24 (one chunk):
    the same tables (the job hash in the provenance differs, as the job file does)."""
    out = {}
    for chunk in (2048, 1 << 24):
        job = _job(tmp_path, 0.5, chunk)
        res = subprocess.run([LQTRACK, "generate", str(job), "-o", str(tmp_path / str(chunk))],
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr
        out[chunk] = {run: read_tables(tmp_path / str(chunk) / f"long-{run}.lqt")
                      for run in ("lq_full", "lq")}
    for run in ("lq_full", "lq"):
        a, b = out[2048][run], out[1 << 24][run]
        for key in ("G", "r", "u_ff", "h", "x_opt", "y_opt", "u_opt"):
            x, y = getattr(a, key), getattr(b, key)
            assert np.abs(x - y).max() <= 1e-14 * max(1.0, float(np.abs(y).max())), (run, key)


def _peak_rss_mb(args: list[str]) -> float:
    res = subprocess.run(["/usr/bin/time", "-f", "%M", *args], capture_output=True, text=True,
                         timeout=1800)
    assert res.returncode == 0, res.stderr
    return int(res.stderr.strip().splitlines()[-1]) / 1024.0


@pytest.mark.skipif(not os.access("/usr/bin/time", os.X_OK), reason="needs /usr/bin/time")
def test_generate_memory_does_not_grow_with_the_job(tmp_path):
    """Peak RSS of `lqtrack generate` (6 axes at 1 kHz, lq_full and lq) for 2 and 8 minutes:
    the longer job's table is 4 times larger, its peak RSS grows by the reference it holds
    (8 bytes per sample and axis, 17 MB) and one chunk's work at most, and stays far below
    1 GB."""
    peaks = []
    for minutes in (2.0, 8.0):
        job = _job(tmp_path, minutes, 1 << 16)
        out = tmp_path / f"out{minutes:g}"
        peaks.append(_peak_rss_mb([LQTRACK, "generate", str(job), "-o", str(out)]))
        size = sum(p.stat().st_size for p in out.iterdir()) / 1e6
        assert size > 50 * minutes  # the tables really were written (57 MB per minute)
        shutil.rmtree(out)
    short, long_ = peaks
    assert long_ < 1000.0
    assert long_ - short < 120.0, peaks


@pytest.mark.parametrize("plant, Q, S, T", [
    (plants.double_integrator(), 1e4, 10.0, 0.001),
    (plants.double_integrator(), 1e4, 0.0, 0.001),
    (plants.hydraulic(80.0, 0.3, 0.4), 1e3, 0.0, 0.01),
])
def test_discrete_closed_form_against_the_sweep(plant, Q, S, T):
    """The closed-form Riccati difference solution (steady state plus a decaying terminal
    correction) against the per-step sweep: G, Kff, R and h within 1e-10 relative where both
    vary, R = the DARE solution (scipy) before both switch samples."""
    from scipy.linalg import solve_discrete_are

    from lqtrack.solution import discrete as dt

    N = 20000
    t = np.arange(N) * T
    ref = refs.samples(np.stack([np.sin(t), 0.5 * np.cos(0.7 * t)], -1), T)
    pb, *_ = solver.prepare(plant, ref, Q, 1.0, S, "discrete", "finite", None, False, None,
                            "boundary")
    Ad, Bd = dt.zoh(pb.A, pb.B, pb.T)
    R_inf = dt.dare(pb, Ad, Bd, check=False)
    sweep = dt.finite_sweep(pb, Ad, Bd, R_inf)
    closed = dt.finite_sweep_closed(pb, Ad, Bd, R_inf)
    lo = int(max(sweep[0].max(), closed[0].max()))
    assert lo > N // 2  # both stop early
    for a, b in zip(sweep[1:], closed[1:], strict=True):
        assert np.abs(a[lo:] - b[lo:]).max() <= 1e-10 * np.abs(a[lo:]).max()
    dare = solve_discrete_are(Ad[0], Bd[0], T * Q * pb.D[0].T @ pb.D[0], T * np.eye(1))
    assert np.abs(closed[3][0, 0] - dare).max() <= 1e-9 * np.abs(dare).max()
