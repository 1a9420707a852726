"""A job's [sweep] section: the choices of `lqtrack sweep`'s flags kept with the job, checked
with one-line errors naming the key; the section gives what the same flags give, and a flag
given overrides its key."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from lqtrack.errors import InputError
from lqtrack.job.jobs import load_job
from study_support import tr400_text

LQTRACK = str(Path(sys.executable).parent / "lqtrack")

SECTION = """
[sweep]
mode = "single"
points = 3
seed = 4
runs = ["lq_simplified", "lq_full"]
[sweep.vary]
omega_h = [-0.3, 0.3]
dead_time = [0, 1]
"""


def _job(tmp: Path, name: str, section: str) -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(tr400_text(name, periods=1) + section)
    return path


@pytest.mark.parametrize(("section", "msg"), [
    ('[sweep]\nmode = "random"\n', "sweep.mode: expected one of monte_carlo, grid, single"),
    ("[sweep]\nsample = 10\n", "sweep.sample: unknown key, did you mean 'samples'?"),
    ("[sweep]\nsamples = 0\n", "sweep.samples: expected an integer in [1, 10000000]"),
    ('[sweep]\nruns = ["lq_ful"]\n', "sweep.runs: no [[run]] named 'lq_ful'"),
    ("[sweep]\nruns = []\n", "sweep.runs: expected a non-empty array of run names"),
    ("[sweep.vary]\nomega = [0.0, 0.1]\n", "sweep.vary.omega: unknown error 'omega'"),
    ("[sweep.vary]\nzeta = [0.3, -0.3]\n", "sweep.vary.zeta: expected LO <= HI"),
    ("[sweep.vary]\nK = [-1.0, 0.3]\n", "sweep.vary.K: a relative error must be > -1"),
    ("[sweep.vary]\ndead_time = [0, 3]\n", "sweep.vary.dead_time: dead_time is whole ticks"),
    ("[sweep.vary]\nzeta = 0.3\n", "sweep.vary.zeta: expected [LO, HI], two numbers"),
])
def test_bad_section(tmp_path: Path, section: str, msg: str) -> None:
    path = _job(tmp_path, "bad", section)
    with pytest.raises(InputError) as exc:
        load_job(path)
    text = str(exc.value)
    assert msg in text and str(path) in text and "\n" not in text


def test_bad_section_on_the_command_line(tmp_path: Path) -> None:
    path = _job(tmp_path, "bad", "[sweep.vary]\nomega = [0.0, 0.1]\n")
    proc = subprocess.run([LQTRACK, "sweep", str(path), "-o", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "sweep.vary.omega: unknown error" in proc.stderr


def _sweep(path: Path, out: Path, *flags: str) -> tuple[str, dict]:
    proc = subprocess.run([LQTRACK, "sweep", str(path), "-o", str(out), "--workers", "1",
                           *flags], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    name = path.stem
    return ((out / f"{name}.sweep.csv").read_text(),
            json.loads((out / f"{name}.sweep.json").read_text()))


def test_section_is_the_flags_and_flags_override(tmp_path: Path) -> None:
    with_section = _job(tmp_path, "s", SECTION)
    job = load_job(with_section)
    assert job.sweep == {"mode": "single", "points": 3, "seed": 4,
                         "runs": ["lq_simplified", "lq_full"],
                         "vary": {"omega_h": (-0.3, 0.3), "dead_time": (0.0, 1.0)}}
    (tmp_path / "plain").mkdir()
    plain = _job(tmp_path / "plain", "s", "")  # the same job without the section
    bare = load_job(plain)  # no run depends on [sweep], nor the job's hash
    assert bare.run_hashes == job.run_hashes and bare.hash == job.hash
    by_section, summary = _sweep(with_section, tmp_path / "a")
    by_flags, _ = _sweep(plain, tmp_path / "b", "--mode", "single", "--points", "3", "--seed",
                         "4", "--vary", "omega_h=-0.3:0.3", "--vary", "dead_time=0:1",
                         "--run", "lq_simplified", "--run", "lq_full")
    assert by_section == by_flags
    assert summary["mode"] == "single" and summary["seed"] == 4
    assert summary["machines"] == 1 + 2 + 1
    # flags given override their keys; the others still come from the section
    over, summary = _sweep(with_section, tmp_path / "c", "--mode", "grid", "--points", "2",
                           "--run", "lq_full")
    rows = list(csv.DictReader(over.splitlines()))
    assert {r["run"] for r in rows} == {"lq_full"}
    assert len(rows) == 2 * 2  # omega_h on 2 points by dead_time 0, 1
    assert summary["mode"] == "grid"
    assert [v["name"] for v in summary["vary"]] == ["omega_h", "dead_time"]
