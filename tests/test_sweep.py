"""Robustness sweeps: each row is the run `lqtrack run` + `lqtrack report` give for a job with
that [truth] (the executable, a log file, the report's metrics: another path through the
code), the same whatever the number of processes; the errors map onto the machine as stated."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lqtrack.errors import InputError
from lqtrack.report.summary import report
from lqtrack.run.pipeline import generate, run
from lqtrack.study import sweep
from study_support import tr400_job, tr400_text

LQTRACK = str(Path(sys.executable).parent / "lqtrack")


def test_errors_map_onto_the_machine(tmp_path: Path) -> None:
    job = tr400_job(tmp_path, truth="zeta = 0.35\n")
    vary = [sweep.Vary("omega_h", -0.3, 0.3), sweep.Vary("zeta", -0.3, 0.3),
            sweep.Vary("dead_time", 0, 2), sweep.Vary("valve_asymmetry", -0.1, 0.1)]
    truth, hw = sweep.machine(job, vary, [0.25, -0.2, 2, -0.05])
    assert truth["omega_h"] == pytest.approx(80.0 * 1.25)
    assert truth["zeta"] == pytest.approx(0.35 * 0.8)  # on top of the job's own [truth]
    assert truth["dead_time"] == 2 and hw == {"valve_asymmetry": -0.05}
    g = sweep.design(vary[:3], "grid", points=3)
    assert g.shape == (3 * 3 * 3, 3)
    assert sorted(set(g[:, 2])) == [0.0, 1.0, 2.0]
    mc = sweep.design(vary[:3], "monte_carlo", samples=500, seed=4)
    assert np.all((mc[:, 0] >= -0.3) & (mc[:, 0] <= 0.3))
    assert np.array_equal(mc, sweep.design(vary[:3], "monte_carlo", samples=500, seed=4))
    single = sweep.design(vary[:2], "single", points=5)
    assert len(single) == 1 + 4 + 4 and np.all(np.sum(single != 0, axis=1) <= 1)


@pytest.mark.parametrize(("text", "msg"), [
    ("omega=-0.3:0.3", "unknown error 'omega'"),
    ("zeta=0.3:-0.3", "expected NAME=LO:HI with LO <= HI"),
    ("K=-1.5:0.3", "a relative error must be > -1"),
    ("dead_time=0:3", "dead_time is whole ticks in 0..2"),
])
def test_bad_vary(text: str, msg: str) -> None:
    with pytest.raises(InputError, match=msg):
        sweep.parse_vary(text)


def test_sweep_rows_are_single_runs(tmp_path: Path) -> None:
    job = tr400_job(tmp_path, periods=1)
    runs = [job.run("lq_simplified"), job.run("lq_full")]
    tables, _ = generate(job, tmp_path / "t", [r.name for r in runs])
    vary = list(sweep.DEFAULT_VARY)
    errors = sweep.design(vary, "monte_carlo", samples=6, seed=3)
    rows = sweep.sweep(job, runs, tables, vary, errors, workers=2)
    assert rows == sweep.sweep(job, runs, tables, vary, errors, workers=1)
    assert [(r["sample"], r["run"]) for r in rows] == [
        (i, n) for i in range(6) for n in ("lq_simplified", "lq_full")]
    for i in (0, 5):  # two machines as job files of their own, through the executable
        truth, _ = sweep.machine(job, vary, errors[i])
        lines = "".join(f"{k} = {v!r}\n" for k, v in truth.items())
        path = tmp_path / f"m{i}.toml"
        path.write_text(tr400_text(f"m{i}", lines, periods=1))
        from lqtrack.run.pipeline import load_job

        single = load_job(path)
        logs = run(single, tmp_path / f"o{i}", only=[r.name for r in runs])
        doc = report(list(logs.values()), tmp_path / f"o{i}", figures=False)
        for r in runs:
            m = doc["runs"][f"m{i}/{r.name}"]
            row = next(x for x in rows if x["sample"] == i and x["run"] == r.name)
            assert row["corner_deviation"] == m["max_corner_deviation"]
            assert row["ramp_error"] == m["ramp_error"]
            assert row["overshoot"] == m["max_overshoot"]
            assert row["oscillations"] == m["max_oscillations"]


def test_sweep_command(tmp_path: Path) -> None:
    path = tmp_path / "j.toml"
    path.write_text(tr400_text("j", periods=1))
    out = tmp_path / "o"
    proc = subprocess.run([LQTRACK, "sweep", str(path), "-o", str(out),
                           "--mode", "single", "--points", "3", "--vary", "omega_h=-0.3:0.3",
                           "--vary", "dead_time=0:1", "--run", "lq_simplified", "--run",
                           "lq_full", "--workers", "2"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((out / "j.sweep.csv").open()))
    assert len(rows) == 2 * (1 + 2 + 1)
    summary = json.loads((out / "j.sweep.json").read_text())
    assert set(summary["laws"]) == {"lq_simplified", "lq_full"}
    assert "advantage_vanishes" in summary["full_vs_simplified"]
    assert (out / "j-sweep.png").stat().st_size > 10000
    bad = subprocess.run([LQTRACK, "sweep", str(path), "-o", str(out),
                          "--vary", "omega=0:1"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "unknown error" in bad.stderr
