"""Fuzzing the C++ table reader under AddressSanitizer and UndefinedBehaviorSanitizer:
1e5 deterministic mutations of valid tables (cpp/fuzz/standalone_driver.cpp) find nothing."""

from __future__ import annotations

import re
import subprocess
from dataclasses import replace
from pathlib import Path

from conftest import SANITIZER_ENV
from lqtrack.tables import write_tables
from tables_testlib import make_tables, status_codes

RUNS = 100_000


def _seeds(tmp_path: Path) -> list[Path]:
    """Small valid tables of every law, both element types, with and without the optional
    sections (small so 1e5 inputs run in seconds under the sanitizers)."""
    tables = [
        ("fixed", make_tables("fixed_feedback", N=6, J=2, n=3, seed=1), "float64"),
        ("fixed32", make_tables("fixed_feedback", N=6, J=2, n=3, seed=1), "float32"),
        ("p", make_tables("p_feedback", N=4, J=1, n=1, per_sample=False, trajectory=False,
                          seed=2), "float64"),
        ("lq", make_tables("lq_discrete", N=3, J=2, n=2, m=2, p=2, seed=3), "float64"),
        ("ct", make_tables("computed_torque", N=4, per_sample=False, seed=4), "float32"),
        ("constrained", replace(make_tables("lq_discrete", N=4, J=2, n=3, seed=5),
                                law="constrained", h=None, states=3), "float64"),
    ]
    paths = []
    for name, t, dtype in tables:
        path = tmp_path / f"{name}.lqt"
        write_tables(path, t, dtype=dtype)
        paths.append(path)
    return paths


def test_fuzz_table_reader_under_sanitizers(sanitizer_build: Path, tmp_path: Path):
    exe = sanitizer_build / "table_fuzz"
    assert exe.exists(), f"{exe} not built (CMake target table_fuzz with -DLQTRACK_TESTS=ON)"
    seeds = _seeds(tmp_path)
    proc = subprocess.run([str(exe), "--runs", str(RUNS), "--seed", "20261213",
                           *map(str, seeds)], capture_output=True, text=True,
                          env=SANITIZER_ENV, timeout=300)
    assert proc.returncode == 0, f"fuzz run failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    assert "ERROR: AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr
    # the seeds themselves load
    assert re.findall(r"^seed status (\d+)$", proc.stdout, re.M) == ["0"] * len(seeds)
    counts = {int(s): int(c) for s, c in re.findall(r"^status (\d+) (\d+)$", proc.stdout, re.M)}
    assert sum(counts.values()) == RUNS
    # the mutations got past the CRC into the structural and value checks
    codes = status_codes()
    for name in ("kTableCrc", "kTableTruncated", "kTableDimensions", "kTableSizeMismatch",
                 "kTableNonFinite", "kTableBadHeader", "kTableBadProvenance",
                 "kTableMisaligned", "kTableZeroSamples", "kTableIncompatibleFlags"):
        assert counts.get(codes[name], 0) > 0, f"no fuzz input reached {name}: {counts}"
