"""Hostile table files through the real CLIs (`lqtrack inspect`/`export`, `lqtrack-controller
--check`): what is not a regular file is refused at once, a huge file from its header alone,
and provenance Python cannot represent with one line (exit 2, never a traceback or Infinity).
Also the resident memory a table costs the controller: its mapped file pages, not a copy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lqtrack.errors import EXIT_BAD_INPUT
from lqtrack.tables import Tables, encode_tables, write_tables
from tables_testlib import make_tables, with_provenance

BIN = Path(sys.executable).parent
LQTRACK, CONTROLLER = BIN / "lqtrack", BIN / "lqtrack-controller"
FOUR_GB = 1 << 32  # kMaxTableBytes


def _commands(path: Path) -> list[list[str]]:
    return [[str(LQTRACK), "inspect", "--json", str(path)],
            [str(LQTRACK), "export", str(path), "--npz", str(path.parent / "out.npz")],
            [str(CONTROLLER), "--check", str(path)]]


def _refused(cmd: list[str], part: str, *, within: float) -> subprocess.CompletedProcess:
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    elapsed = time.monotonic() - t0
    assert proc.returncode == EXIT_BAD_INPUT, (cmd, proc.returncode, proc.stderr)
    line = proc.stderr.strip()
    assert "\n" not in line and "Traceback" not in line, (cmd, proc.stderr)
    assert part in line, (cmd, line)
    assert "Infinity" not in proc.stdout and "NaN" not in proc.stdout
    # The CLI's own start-up (Python imports) is most of it; the refusal itself is immediate.
    assert elapsed < within, (cmd, elapsed)
    return proc


def test_a_fifo_is_refused_at_once_not_waited_on(tmp_path):
    fifo = tmp_path / "t.lqt"
    os.mkfifo(fifo)
    for cmd in _commands(fifo):
        _refused(cmd, f"{fifo}: is a FIFO, expected a regular table file", within=10)
    assert not (tmp_path / "out.npz").exists()


@pytest.mark.parametrize("device,kind", [("/dev/zero", "a character device"),
                                         ("/dev/null", "a character device")])
def test_a_device_is_refused_in_under_a_second(tmp_path, device, kind):
    _refused([str(CONTROLLER), "--check", device], f"{device}: is {kind}", within=1.0)
    if device == "/dev/zero":
        _refused([str(LQTRACK), "inspect", device], f"{device}: is {kind}", within=10)


def test_a_directory_is_refused(tmp_path):
    for cmd in _commands(tmp_path)[::2]:
        _refused(cmd, f"{tmp_path}: is a directory, expected a regular table file", within=10)


GNU_TIME = Path("/usr/bin/time")


def _wait_rss(cmd: list[str], tmp: Path) -> tuple[int, int, str]:
    """(exit status, peak RSS in bytes, stderr) of one run, as GNU time reports it: time forks
    a small child, so the peak is the controller's own (a child forked from this pytest process
    would inherit its resident pages into ru_maxrss)."""
    if not GNU_TIME.exists():
        pytest.skip("/usr/bin/time (GNU time) is needed to measure a child's peak RSS")
    rss_file = tmp / "maxrss.txt"
    proc = subprocess.run([str(GNU_TIME), "-f", "%M", "-o", str(rss_file), *cmd],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          timeout=60)
    return proc.returncode, int(rss_file.read_text().split()[-1]) * 1024, proc.stderr


def test_a_4_gb_sparse_file_with_a_bad_magic_is_refused_from_its_header(tmp_path):
    """At the size limit exactly: the size passes, the magic fails; only the first page is read."""
    path = tmp_path / "sparse.lqt"
    with open(path, "wb") as f:
        f.write(b"\x89LQX\r\n\x1a\n")
        f.truncate(FOUR_GB)
    t0 = time.monotonic()
    rc, rss, err = _wait_rss([str(CONTROLLER), "--check", str(path)], tmp_path)
    assert time.monotonic() - t0 < 1.0
    assert rc == EXIT_BAD_INPUT and "magic = 89 4c 51 58 0d 0a 1a 0a" in err, err
    assert rss < 64 << 20, f"peak RSS {rss} bytes for a refused 4 GB file"
    _refused([str(LQTRACK), "inspect", str(path)], "magic = 89 4c 51 58", within=10)
    # One byte over the limit: refused from fstat, before mapping.
    with open(path, "r+b") as f:
        f.truncate(FOUR_GB + 1)
    _refused([str(CONTROLLER), "--check", str(path)],
             f"file has {FOUR_GB + 1} bytes, this reader accepts at most {FOUR_GB}", within=1.0)


@pytest.mark.parametrize("raw,part", [
    (b'{"n": ' + b"7" * 5000 + b"}",
     f"provenance holds an integer of more than {sys.get_int_max_str_digits()} digits"),
    (b'{"n": 1e400}', "provenance holds the number 1e400, outside the float64 range"),
    (b'{"n": -1e400}', "provenance holds the number -1e400, outside the float64 range"),
    (b'{"s": "\\ud800"}', "provenance has a lone UTF-16 surrogate escape at byte 7"),
    (b'{"s": "a\\udfff\\ud800"}', "provenance has a lone UTF-16 surrogate escape at byte 8"),
])
def test_provenance_python_cannot_represent_is_one_line(tmp_path, raw, part):
    path = tmp_path / "t.lqt"
    path.write_bytes(with_provenance(raw))
    for cmd in _commands(path)[:2]:
        _refused(cmd, f"{path}: {part}", within=10)
    assert not (tmp_path / "out.npz").exists()


def test_the_controller_ignores_numbers_it_never_interprets(tmp_path):
    """Provenance is JSON the runtime does not interpret: a long integer is valid JSON there,
    while a lone surrogate (not decodable text, I-JSON) is refused by the one reader."""
    path = tmp_path / "t.lqt"
    path.write_bytes(with_provenance(b'{"n": ' + b"7" * 5000 + b"}"))
    proc = subprocess.run([str(CONTROLLER), "--check", str(path)], capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 0 and f"{path}: OK" in proc.stdout, proc.stderr
    path.write_bytes(with_provenance(b'{"s": "\\ud800"}'))
    _refused([str(CONTROLLER), "--check", str(path)], "lone UTF-16 surrogate", within=1.0)


def test_inspect_json_never_prints_infinity(tmp_path):
    """T = 5e-324 s is finite and > 0, so the table is valid, but 1/T overflows."""
    path = tmp_path / "t.lqt"
    path.write_bytes(encode_tables(make_tables("p_feedback", J=1, n=1, N=3, per_sample=False,
                                               trajectory=False, T=5e-324)))
    _refused([str(LQTRACK), "inspect", "--json", str(path)],
             f"{path}: rate_hz = inf, which JSON cannot represent", within=10)
    proc = subprocess.run([str(LQTRACK), "inspect", str(path)], capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 0, proc.stderr


def _big(law_dtype: str, path: Path, N: int) -> int:
    J, n = 2, 3
    z = np.zeros
    t = Tables(law="lq_discrete", T=0.001, t0=0.0, G=np.ones((1, J, 1, n)), F=z((J, 1, 1)),
               Kv=z((J, 1, 1)), r=np.full((N, J, 1), 0.5), u_ff=np.full((N, J, 1), 0.25),
               h=z((N, J, n)), x_opt=z((N, J, n)), y_opt=z((N, J, 1)), u_opt=z((N, J, 1)),
               provenance={"tool": "rss test"})
    write_tables(path, t, dtype=law_dtype)
    return path.stat().st_size


def test_controller_resident_memory_is_the_mapped_file_not_a_widened_copy(tmp_path):
    """`lqtrack-controller --check` reads every byte (CRC, finiteness) of a 64 MB float64 and a
    32 MB float32 table. Its peak RSS grows by the file's size (the mapping's pages), no more:
    no read buffer and no double copy (which cost 2x and 3x the file before the view)."""
    tiny = tmp_path / "tiny.lqt"
    _big("float64", tiny, 4)
    rc, base, err = _wait_rss([str(CONTROLLER), "--check", str(tiny)], tmp_path)
    assert rc == 0, err
    grown = {}
    for dtype in ("float64", "float32"):
        path = tmp_path / f"{dtype}.lqt"
        size = _big(dtype, path, 400_000)
        rc, rss, err = _wait_rss([str(CONTROLLER), "--check", str(path)], tmp_path)
        assert rc == 0, err
        grown[dtype] = rss - base
        # The file's pages, plus a little slack for page-table and allocator noise.
        assert size * 0.9 <= grown[dtype] <= size + (4 << 20), (dtype, size, grown[dtype])
    assert grown["float32"] < 0.55 * grown["float64"], grown
    print(json.dumps({"base_rss": base, "grown": grown}))
