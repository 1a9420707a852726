"""Compact tables: float32 storage and what it does to the tracked output.

The float64 run is the reference; the float32 table holds the same values rounded to nearest
(IEEE-754), and both run through the compiled controller on the demo's TR400 job."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lqtrack import _runtime
from lqtrack.job.plant_config import plant_toml
from lqtrack.run.pipeline import load_job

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
