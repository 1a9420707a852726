"""Preview mode (law preview): the feedforward computed on line from a window of the reference.

Every expected value comes from the full off-line solution (lqtrack.solution.solver.solve with
the terminal "hold" that preview mode implies), solved independently of the kernel, and the
comparisons run both tables through the compiled controller."""

from __future__ import annotations

import dataclasses
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lqtrack import _runtime
from lqtrack.errors import InputError
from lqtrack.model import plants, references
from lqtrack.solution import preview, solver
from lqtrack.tables import Tables, encode_tables, read_tables, reseal, write_tables
from runtime_support import hydraulic_toml
from tables_testlib import edit, refused, section

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
T = 0.01
Kp = 46.25  # the TR400 servo gain (examples/tr400.toml: bandwidth 18.5 rad/s, K = 0.4)


def _reference(J: int = 1) -> references.Reference:
    return references.sawtooth([0.5] * J, [0.5] * J, 1, T, t_start=0.5, t_end=5.0)


def _fixed_solution(ref, method: str):
    pl = plants.hydraulic(80.0, 0.3, 0.4)
    fb = np.zeros((1, 3))
    fb[0, 0] = -Kp
    return solver.solve(pl, ref, Q=Kp**2, P=1.0, method=method, horizon="infinite",
                        feedback=fb, terminal="hold")


@pytest.mark.parametrize("method", ["discrete", "continuous"])
@pytest.mark.parametrize("fixed", [True, False])
def test_kernel_matches_full_solution(method: str, fixed: bool) -> None:
    """sum_i W_i r_{k+i} against the adjoint sweep of the full solution: <= 1e-9 relative with
    the window the table records, and to rounding with the whole kernel."""
    ref = _reference()
    if fixed:
        sol = _fixed_solution(ref, method)
    else:
        sol = solver.solve(plants.hydraulic(80.0, 0.3, 0.4), ref, Q=1e4, P=1.0, method=method,
                           horizon="infinite", terminal="hold")
    k = preview.kernel_of(sol)
    assert k.decay < preview.DEFAULT_TOL
    r = np.asarray(ref.r)[:, :, None]
    scale = np.abs(sol.u_ff).max()
    full = preview.feedforward(k.W, r)
    assert np.abs(full - sol.u_ff).max() <= 1e-12 * scale
    window = preview.window_for(k, float(np.abs(sol.h).max()), float(scale))
    assert 1 < window < k.L
    cut = preview.feedforward(k.W[:window], r)
    assert np.abs(cut - sol.u_ff).max() <= 1e-9 * scale
    # a window much shorter than the bound needs is visibly worse: the bound is not vacuous
    short = preview.feedforward(k.W[: window // 4], r)
    assert np.abs(short - sol.u_ff).max() > 1e-9 * scale


def test_kernel_decays_like_closed_loop_powers() -> None:
    """The discrete kernel's rows are -Kff (A_cl^T)^(i-1) T D^T Q: their norms fall at the
    spectral radius of A_cl, computed here from scipy's eigenvalues."""
    sol = _fixed_solution(_reference(), "discrete")
    k = preview.kernel_of(sol)
    rho = max(abs(np.linalg.eigvals(k.Phi[0])))
    norms = np.linalg.norm(k.W[1:, 0, 0, :], axis=-1)
    i = np.arange(50, 150)
    rate = np.exp(np.polyfit(i, np.log(norms[i]), 1)[0])
    assert rate == pytest.approx(rho, rel=1e-3)


def _full_tables(sol, ref, J: int) -> Tables:
    N = ref.N
    return Tables(law="fixed_feedback", T=T, t0=ref.t0, G=np.full((1, J, 1, 1), -Kp),
                  F=np.zeros((J, 1, 1)), Kv=np.zeros((J, 1, 1)),
                  r=np.asarray(ref.r).reshape(N, J, 1), u_ff=sol.u_ff, h=sol.h)


def _preview_tables(sol, ref, J: int, rows: int | None = None) -> Tables:
    k = preview.kernel_of(sol)
    window = preview.window_for(k, float(np.abs(sol.h).max()), float(np.abs(sol.u_ff).max()))
    W = k.W if rows is None else k.W[:rows]
    return Tables(law="preview", T=T, t0=ref.t0, G=np.full((1, J, 1, 1), -Kp),
                  F=np.zeros((J, 1, 1)), Kv=np.zeros((J, 1, 1)),
                  r=np.asarray(ref.r).reshape(N_of(ref), J, 1), u_ff=None, h=None, kernel=W,
                  preview=(k.tol, min(window, W.shape[0]), k.decay), states=3)


def N_of(ref) -> int:
    return int(ref.N)


def _run(table: Path, plant: str, reference: Path | None = None) -> dict:
    hil = _runtime.Hil(table, plant_text=plant, reference=reference)
    return hil.run()


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_preview_table_runs_like_full_tables(tmp_path: Path, dtype: str) -> None:
    """The compiled controller on a preview table and on the full tables of the same law
    (u_ff per sample from the off-line sweep): the feedforward and the control agree to 1e-9
    relative over the whole run, end hold included."""
    J = 2
    ref = _reference(J)
    sol = _fixed_solution(ref, "discrete")
    full, prev = tmp_path / "full.lqt", tmp_path / "preview.lqt"
    write_tables(full, _full_tables(sol, ref, J), dtype=dtype)
    write_tables(prev, _preview_tables(sol, ref, J), dtype=dtype)
    back = read_tables(prev)
    assert back.law == "preview" and back.u_ff is None and back.kernel.shape[1:] == (J, 1, 1)
    plant = hydraulic_toml(axes=J, omega_h=80.0, K=0.4)
    a, b = _run(full, plant), _run(prev, plant)
    assert len(a["t"]) == ref.N == len(b["t"])
    for col in [f"uff{j}" for j in range(J)] + [f"u{j}" for j in range(J)]:
        scale = np.abs(a[col]).max()
        assert scale > 0.1
        # float32 rounds the kernel and the stored u_ff differently: its bound is float32's
        tol = 1e-9 if dtype == "float64" else 1e-5
        assert np.abs(a[col] - b[col]).max() <= tol * scale, col


def _stream_text(r: np.ndarray, end: bool = True) -> str:
    lines = ["# t-ordered reference samples, axis-major"]
    lines += [" ".join(repr(float(v)) for v in row) for row in r.reshape(r.shape[0], -1)]
    return "\n".join(lines + (["end"] if end else [])) + "\n"


def test_streamed_reference_runs_like_table(tmp_path: Path) -> None:
    """The reference streamed from a file gives the same run as the table's own r; the run
    lasts until the stream's end line."""
    J = 2
    ref = _reference(J)
    sol = _fixed_solution(ref, "discrete")
    prev = tmp_path / "preview.lqt"
    write_tables(prev, _preview_tables(sol, ref, J))
    stream = tmp_path / "ref.txt"
    stream.write_text(_stream_text(np.asarray(ref.r)))
    plant = hydraulic_toml(axes=J, omega_h=80.0, K=0.4)
    a = _run(prev, plant)
    b = _run(prev, plant, stream)
    assert len(b["t"]) == ref.N
    for col in ("u0", "u1", "uff0", "uff1", "y0", "y1", "r0", "r1"):
        np.testing.assert_array_equal(a[col], b[col])


def test_stream_that_runs_dry_faults_into_stop(tmp_path: Path) -> None:
    """A stream that ends without its end line: the samples it gave are used, and the
    controller latches the dry fault at the first tick whose window it cannot fill, and stops
    (docs/faults.md)."""
    ref = references.sawtooth(0.5, 0.5, 4, T, t_start=0.5, t_end=20.0)
    sol = _fixed_solution(ref, "discrete")
    prev = tmp_path / "preview.lqt"
    tables = _preview_tables(sol, ref, 1)
    write_tables(prev, tables)
    cut = 1800  # more than the reader's ring (L + 1 + 1024): the end comes during the run
    stream = tmp_path / "ref.txt"
    stream.write_text(_stream_text(np.asarray(ref.r)[:cut], end=False))
    hil = _runtime.Hil(prev, plant_text=hydraulic_toml(omega_h=80.0, K=0.4), reference=stream)
    log = hil.run()
    L = tables.kernel.shape[0]
    assert "without the 'end' line" in hil.reference_error
    assert "reference stream ran dry" in hil.fault
    fault = np.asarray(log["fault_code"])
    first = int(np.argmax(fault != 0))
    assert first == cut - L + 1  # tick k needs samples up to k + L - 1
    assert np.all(fault[first:] == fault[first])


def test_short_stream_without_end_is_refused_before_the_run(tmp_path: Path) -> None:
    """Known broken before the first tick (the whole input read ahead, no end line): a bad
    input, nothing runs."""
    ref = _reference(1)
    prev = tmp_path / "preview.lqt"
    write_tables(prev, _preview_tables(_fixed_solution(ref, "discrete"), ref, 1))
    stream = tmp_path / "ref.txt"
    stream.write_text(_stream_text(np.asarray(ref.r)[:50], end=False))
    with pytest.raises(InputError, match="input ended after 50 samples without the 'end' line"):
        _runtime.Hil(prev, plant_text=hydraulic_toml(omega_h=80.0, K=0.4), reference=stream)


def test_bad_stream_line_is_refused_with_its_number(tmp_path: Path) -> None:
    ref = _reference(1)
    sol = _fixed_solution(ref, "discrete")
    prev = tmp_path / "preview.lqt"
    write_tables(prev, _preview_tables(sol, ref, 1))
    stream = tmp_path / "ref.txt"
    stream.write_text("0.0\n0.0\n0.0 1.0\n")
    exe = _controller()
    plant = tmp_path / "p.toml"
    plant.write_text(hydraulic_toml(omega_h=80.0, K=0.4))
    res = subprocess.run([exe, "--tables", str(prev), "--plant", str(plant), "--log",
                          str(tmp_path / "l.csv"), "--reference", str(stream)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.strip().endswith(f"{stream} line 3: 2 values, expected 1 (axes x outputs)")
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_stdin_stream_through_the_executable(tmp_path: Path) -> None:
    """`--reference -` reads the reference from a pipe; the log equals the table-driven run's."""
    ref = _reference(1)
    sol = _fixed_solution(ref, "discrete")
    prev = tmp_path / "preview.lqt"
    write_tables(prev, _preview_tables(sol, ref, 1))
    plant = tmp_path / "p.toml"
    plant.write_text(hydraulic_toml(omega_h=80.0, K=0.4))
    exe = _controller()
    base = [exe, "--tables", str(prev), "--plant", str(plant), "--log"]
    subprocess.run([*base, str(tmp_path / "a.csv")], check=True)
    subprocess.run([*base, str(tmp_path / "b.csv"), "--reference", "-"], check=True, text=True,
                   input=_stream_text(np.asarray(ref.r)))
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()


def test_generate_preview_matches_full_tables(tmp_path: Path) -> None:
    """`lqtrack generate --preview` on the demo's TR400 job: its lq_full and lq_simplified
    tables, run through the compiled controller, give the control of the full tables to 1e-9
    relative up to the last window before t_f (where the full tables' terminal condition, h
    released at t_f, and preview's held end may differ)."""
    job = Path(__file__).resolve().parents[1] / "examples" / "tr400.toml"
    for args, out in ((["--preview"], tmp_path / "prev"), ([], tmp_path / "full")):
        subprocess.run([LQTRACK, "generate", str(job), "-o", str(out),
                        "--run", "lq_full", "--run", "lq_simplified", *args], check=True)
    from lqtrack.job.plant_config import plant_toml
    from lqtrack.run.pipeline import load_job

    jb = load_job(job)
    for name in ("lq_full", "lq_simplified"):
        prev = read_tables(tmp_path / "prev" / f"tr400-{name}.lqt")
        assert prev.law == "preview" and prev.h is None
        window = prev.preview[1]
        text = plant_toml(jb, jb.run(name), axes=1)
        a = _run(tmp_path / "full" / f"tr400-{name}.lqt", text)
        b = _run(tmp_path / "prev" / f"tr400-{name}.lqt", text)
        upto = len(a["t"]) - window
        scale = np.abs(a["u0"]).max()
        assert np.abs(a["u0"][:upto] - b["u0"][:upto]).max() <= 1e-9 * scale, name


def test_generate_preview_refuses_laws_without_kernel(tmp_path: Path) -> None:
    job = Path(__file__).resolve().parents[1] / "examples" / "tr400.toml"
    res = subprocess.run([LQTRACK, "generate", str(job), "-o",
                          str(tmp_path), "--run", "p", "--preview"], capture_output=True,
                         text=True)
    assert res.returncode == 2
    assert "run 'p': law 'p' has no preview mode" in res.stderr
    assert "Traceback" not in res.stderr


def _controller() -> str:
    from conftest import _tool

    return _tool("lqtrack-controller")


def _preview_bytes() -> tuple[bytes, Tables]:
    ref = _reference(1)
    t = _preview_tables(_fixed_solution(ref, "discrete"), ref, 1)
    return encode_tables(t), t


def test_preview_section_values_are_checked() -> None:
    """The window must be a whole number 1..L and the tolerance in (0, 1) (check 18)."""
    data, t = _preview_bytes()
    L = t.kernel.shape[0]
    off, _ = section(data, "preview")
    bad = bytearray(data)
    struct.pack_into("<d", bad, off + 8, float(L + 1))
    assert refused(reseal(bytes(bad)), "kTableBadHeader") == (
        f"preview window = {L + 1}, expected a whole number 1..{L}")
    bad = bytearray(data)
    struct.pack_into("<d", bad, off, 1.5)
    assert refused(reseal(bytes(bad)), "kTableBadHeader") == (
        "preview tolerance = 1.5, expected 0 < tol < 1")


def test_a_preview_table_read_as_another_law_is_refused() -> None:
    """Its u_ff is computed on line: as law fixed_feedback the file lacks that section."""
    data, _ = _preview_bytes()
    assert refused(edit(data, "law", 4), "kTableMissingSection") == "section u_ff absent"


def test_kernel_of_a_law_without_preview_is_refused_by_the_writer() -> None:
    ref = _reference(1)
    t = _full_tables(_fixed_solution(ref, "discrete"), ref, 1)
    with pytest.raises(InputError, match="kernel and preview belong to law preview"):
        encode_tables(dataclasses.replace(t, kernel=np.zeros((3, 1, 1, 1))))
