"""Compact tables: float32 storage and what it does to the tracked output.

The float64 run is the reference; the float32 table holds the same values rounded to nearest
(IEEE-754), and both run through the compiled controller on the demo's TR400 job."""

from __future__ import annotations

import dataclasses
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lqtrack import _runtime
from lqtrack.errors import TableError
from lqtrack.job.plant_config import plant_toml
from lqtrack.model import plants, references
from lqtrack.run.pipeline import load_job
from lqtrack.solution import solver
from lqtrack.tables import (
    Tables,
    decode_table_file,
    encode_tables,
    load_table_file,
    reseal,
    write_tables,
)
from runtime_support import hydraulic_toml

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
JOB = Path(__file__).resolve().parents[1] / "examples" / "tr400.toml"
RUNS = ("p_velff", "lq_simplified", "lq_full")


def _generate(out: Path, *args: str) -> None:
    cmd = [LQTRACK, "generate", str(JOB), "-o", str(out)]
    for name in RUNS if "--preview" not in args else RUNS[1:]:
        cmd += ["--run", name]
    subprocess.run(cmd + list(args), check=True)


@pytest.fixture(scope="module")
def demo_tables(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("demo")
    _generate(out / "f64")
    _generate(out / "f32", "--dtype", "float32")
    _generate(out / "prev64", "--preview")
    _generate(out / "prev32", "--preview", "--dtype", "float32")
    return {"f64": out / "f64", "f32": out / "f32", "prev64": out / "prev64",
            "prev32": out / "prev32"}


def _run(table: Path, name: str) -> dict:
    job = load_job(JOB)
    # the emulated card without quantisation and noise: the difference is the tables' alone
    text = plant_toml(job, job.run(name), axes=1)
    text = "\n".join(line for line in text.splitlines()
                     if not line.startswith(("adc_quantum", "noise_std", "dac_bits")))
    return _runtime.Hil(table, plant_text=text).run()


@pytest.mark.parametrize("name", RUNS)
def test_float32_tracked_output_within_1e6(demo_tables: dict[str, Path], name: str) -> None:
    """The tracked output y of the float32 tables against the float64 ones: < 1e-6 of the
    output's range (docs/cycle-budget.md quotes the measured figure)."""
    a = _run(demo_tables["f64"] / f"tr400-{name}.lqt", name)
    b = _run(demo_tables["f32"] / f"tr400-{name}.lqt", name)
    y64, y32 = np.asarray(a["ytrue0"]), np.asarray(b["ytrue0"])
    scale = np.abs(y64).max()
    rel = np.abs(y32 - y64).max() / scale
    print(f"{name}: float32 vs float64 tracked output, max |dy| / max |y| = {rel:.3g}")
    assert 0.0 < rel < 1e-6


@pytest.mark.parametrize("name", ("lq_simplified", "lq_full"))
def test_float32_preview_tracked_output_within_1e6(demo_tables: dict[str, Path],
                                                    name: str) -> None:
    a = _run(demo_tables["prev64"] / f"tr400-{name}.lqt", name)
    b = _run(demo_tables["prev32"] / f"tr400-{name}.lqt", name)
    y64, y32 = np.asarray(a["ytrue0"]), np.asarray(b["ytrue0"])
    rel = np.abs(y32 - y64).max() / np.abs(y64).max()
    print(f"{name} preview: float32 vs float64 tracked output, max |dy| / max |y| = {rel:.3g}")
    assert 0.0 < rel < 1e-6


def test_preview_table_is_smaller(demo_tables: dict[str, Path]) -> None:
    """A preview table holds r and the kernel: its size is N p + L m p values plus the fixed
    parts, against N (p + m + n + trajectory) values of the full table."""
    for name in ("lq_simplified", "lq_full"):
        full = (demo_tables["f64"] / f"tr400-{name}.lqt").stat().st_size
        prev = (demo_tables["prev64"] / f"tr400-{name}.lqt").stat().st_size
        assert prev < full / 4, (name, prev, full)


def _finite_lq_tables(N_seconds: float = 4.0) -> tuple[Tables, int]:
    """Finite-horizon discrete LQ on the hydraulic joint, 2 axes: constant G before the
    Riccati sweep's switch, time-varying near t_f (lqtrack.solution.discrete)."""
    ref = references.sawtooth([0.2, 0.15], [0.5, 0.5], 1, 0.01, t_start=0.5, t_end=N_seconds)
    sol = solver.solve(plants.hydraulic(80.0, 0.3, 0.4), ref, Q=1e4, P=1.0, S=1e3,
                       method="discrete", horizon="finite")
    N, J = ref.N, ref.J
    t = Tables(law="lq_discrete", T=0.01, t0=0.0, G=sol.G, F=np.zeros((J, 1, 1)),
               Kv=np.zeros((J, 1, 1)), r=np.asarray(ref.r).reshape(N, J, 1), u_ff=sol.u_ff,
               h=sol.h, x_opt=sol.x_opt, y_opt=sol.y_opt, u_opt=sol.u_opt)
    # where the gains start to vary, from the solution itself: the first G_k != G_0
    varies = np.flatnonzero(np.any(sol.G.reshape(N, -1) != sol.G[0].reshape(-1), axis=1))
    return t, int(varies[0])


def test_compact_table_holds_what_the_runtime_reads(tmp_path: Path) -> None:
    """The compact file: constant G once, the segment from the first sample whose gain
    differs, u_ff, r and y_opt; no h, x_opt, u_opt. Read back, the gains per sample are the
    solution's bit for bit."""
    t, start = _finite_lq_tables()
    assert 0 < start < t.N - 10
    full, small = tmp_path / "full.lqt", tmp_path / "compact.lqt"
    write_tables(full, t)
    write_tables(small, t, compact=True)
    tf = load_table_file(small)
    back = tf.tables
    assert tf.version == (1, 2)
    assert back.h is None and back.x_opt is None and back.u_opt is None
    np.testing.assert_array_equal(back.G, t.G)
    np.testing.assert_array_equal(back.u_ff, t.u_ff)
    np.testing.assert_array_equal(back.y_opt, t.y_opt)
    view = _runtime.load_table(small)
    assert view.compact and view.gain_segment_start == start
    # bytes: the full file minus h, x_opt, u_opt (n + n + m per sample and axis) and minus the
    # constant gain rows, each rounded to the 64-byte alignment
    J, n, m = t.J, t.n, t.m
    saved = t.N * J * (2 * n + m) * 8 + start * J * m * n * 8
    assert abs(full.stat().st_size - small.stat().st_size - saved) <= 4 * 64


def test_compact_table_runs_like_full_tables(tmp_path: Path) -> None:
    """Through the compiled controller the compact table gives the full table's log, bit for
    bit (the same values, read from other places)."""
    t, _ = _finite_lq_tables()
    full, small = tmp_path / "full.lqt", tmp_path / "compact.lqt"
    write_tables(full, t)
    write_tables(small, t, compact=True)
    plant = hydraulic_toml('sense = "state"', axes=2, omega_h=80.0, K=0.4,
                           faults="watchdog_limit = [0.05, 0.05]")
    a = _runtime.Hil(full, plant_text=plant).run()
    b = _runtime.Hil(small, plant_text=plant).run()
    assert len(a["t"]) == t.N
    for col in a:
        np.testing.assert_array_equal(a[col], b[col], err_msg=col)


def test_compact_bit_unknown_to_a_1_1_reader_is_the_documented_refusal() -> None:
    """A compact file's incompat bit 0 is what a format 1.1 reader refuses (check 5); this
    reader knows it, and refuses the next bit."""
    t, _ = _finite_lq_tables(3.0)
    data = bytearray(encode_tables(t, compact=True))
    flags = struct.unpack_from("<I", data, 12)[0]
    assert flags == 1
    struct.pack_into("<I", data, 12, flags | 2)
    with pytest.raises(TableError, match="unknown bits 0x00000002"):
        decode_table_file(reseal(bytes(data)))


def test_gain_segment_outside_a_compact_table_is_refused() -> None:
    t, _ = _finite_lq_tables(3.0)
    data = bytearray(encode_tables(t, compact=True))
    struct.pack_into("<I", data, 12, 0)  # the segment without the compact bit
    with pytest.raises(TableError, match="section G_seg needs a compact table"):
        decode_table_file(reseal(bytes(data)))


HOUR = 360_000  # samples of one hour at 100 Hz
MB_PER_VALUE = 8 * HOUR  # bytes per hour of one float64 value per tick and axis


def _hour_of_lq_full() -> tuple[Tables, Tables, references.Reference]:
    """The TR400 lq_full law (P loop Kp = 46.25 on the hydraulic joint, its adjoint) on an hour
    of saw-tooth, as full and as preview tables (the demo's plant, examples/tr400.toml)."""
    from lqtrack.solution import preview

    Kp = 18.5 / 0.4
    ref = references.sawtooth(0.5, 0.5, 899, 0.01, t_start=0.5, t_end=(HOUR - 1) * 0.01)
    fb = np.zeros((1, 3))
    fb[0, 0] = -Kp
    sol = solver.solve(plants.hydraulic(80.0, 0.3, 0.4), ref, Q=Kp**2, P=1.0,
                       method="discrete", horizon="infinite", feedback=fb, terminal="hold")
    N = ref.N
    r = np.asarray(ref.r).reshape(N, 1, 1)
    z = np.zeros((1, 1, 1))
    full = Tables(law="fixed_feedback", T=0.01, t0=0.0, G=np.full((1, 1, 1, 1), -Kp), F=z,
                  Kv=z, r=r, u_ff=sol.u_ff, h=sol.h, x_opt=sol.x_opt, y_opt=sol.y_opt,
                  u_opt=sol.u_opt)
    k = preview.kernel_of(sol)
    prev = Tables(law="preview", T=0.01, t0=0.0, G=np.full((1, 1, 1, 1), -Kp), F=z, Kv=z, r=r,
                  u_ff=None, h=None, kernel=k.W, states=3,
                  preview=(k.tol, preview.window_for(k, float(np.abs(sol.h).max()),
                                                     float(np.abs(sol.u_ff).max())), k.decay))
    return full, prev, ref


def test_an_hour_of_table_in_bytes_and_resident_memory(tmp_path: Path) -> None:
    """docs/cycle-budget.md's bytes per hour: the files of an hour of lq_full have the sizes
    the format gives (values per tick x 8 bytes x 360,000, float32 half), and
    `lqtrack-controller --check` grows by each file's size, no more."""
    from test_bad_input_table_files import CONTROLLER, _wait_rss

    full, prev, ref = _hour_of_lq_full()
    assert ref.N == HOUR
    forms = {"full64": (full, "float64", False, 10), "compact64": (full, "float64", True, 3),
             "compact32": (full, "float32", True, 1.5), "preview64": (prev, "float64", False, 1),
             "preview32": (prev, "float32", False, 0.5)}
    tiny = tmp_path / "tiny.lqt"
    write_tables(tiny, Tables(law="p_feedback", T=0.01, t0=0.0, G=np.full((1, 1, 1, 1), -1.0),
                              F=np.ones((1, 1, 1)), Kv=np.zeros((1, 1, 1)),
                              r=np.zeros((4, 1, 1)), u_ff=np.zeros((4, 1, 1)),
                              h=np.zeros((4, 1, 1))))
    rc, base, err = _wait_rss([str(CONTROLLER), "--check", str(tiny)], tmp_path)
    assert rc == 0, err
    sizes, grown = {}, {}
    for name, (tables, dtype, compact, values) in forms.items():
        path = tmp_path / f"{name}.lqt"
        write_tables(path, tables, dtype=dtype, compact=compact)
        sizes[name] = path.stat().st_size
        fixed = 16 << 10 if tables.kernel is None else (16 << 10) + tables.kernel.size * 8
        assert values * MB_PER_VALUE <= sizes[name] <= values * MB_PER_VALUE + fixed, name
        rc, rss, err = _wait_rss([str(CONTROLLER), "--check", str(path)], tmp_path)
        assert rc == 0, err
        grown[name] = rss - base
        assert sizes[name] * 0.9 - (1 << 20) <= grown[name] <= sizes[name] + (4 << 20), name
    print({k: f"{v / 1e6:.2f} MB file, RSS +{grown[k] / 1e6:.2f} MB" for k, v in sizes.items()})


def test_streamed_preview_run_memory_does_not_grow_with_the_program(tmp_path: Path) -> None:
    """A preview table of one minute, its reference streamed for a minute and for an hour:
    the controller's peak resident memory is the same (the ring of L + 1 + 1024 samples),
    where the hour's full table would add 28.8 MB."""
    from test_bad_input_table_files import CONTROLLER, _wait_rss

    _, prev, ref = _hour_of_lq_full()
    minute = 6000
    table = tmp_path / "preview.lqt"
    write_tables(table, dataclasses.replace(prev, r=prev.r[:minute]))
    plant = tmp_path / "p.toml"
    plant.write_text(hydraulic_toml(omega_h=80.0, K=0.4))
    r = np.asarray(ref.r)[:, 0]
    peaks = {}
    for name, n in (("minute", minute), ("hour", HOUR)):
        stream = tmp_path / f"{name}.txt"
        stream.write_text("\n".join(repr(float(v)) for v in r[:n]) + "\nend\n")
        rc, peaks[name], err = _wait_rss([str(CONTROLLER), "--tables", str(table), "--plant",
                                          str(plant), "--stats-interval", "600",
                                          "--reference", str(stream)], tmp_path)
        assert rc == 0, err
    print(peaks)
    assert abs(peaks["hour"] - peaks["minute"]) < 2 << 20, peaks
