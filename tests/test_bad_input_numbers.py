"""Bad input: numbers whose arithmetic overflows (issue 11 C and E), through the real CLI.

Each case is one edit of a valid job; `lqtrack generate` must exit 2 with exactly one line on
stderr naming the key, no traceback, and create nothing (its output directory stays absent).
The cases run in one fixture, sharing two interpreters (cli_batch.run_many); the base job
runs the installed executable.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cli_batch import run_many
from runtime_support import sawtooth_job

LQTRACK = str(Path(sys.executable).parent / "lqtrack")

JOB = sawtooth_job("num")

LQ = JOB.replace('law = "p"\nKp = 18.5', 'law = "lq"\nQ = 1e4')
POLY = JOB.replace('kind = "sawtooth"\namplitude = 0.25\nvelocity = 0.5\nperiods = 1\n'
                   't_start = 0.2', 'kind = "polyline"\nwaypoints = [[0.0], [0.5]]\nspeed = 0.5')
ARC = JOB.replace('kind = "sawtooth"\namplitude = 0.25\nvelocity = 0.5\nperiods = 1\n'
                  't_start = 0.2', 'kind = "line_arc"').replace(
    'kind = "hydraulic"\nomega_h = 62.8\nzeta = 0.3\nK = 1.0',
    'kind = "two_link_arm"\nl1 = 1.0\nl2 = 1.0\nm1 = 1.0\nm2 = 1.0').replace(
    'law = "p"\nKp = 18.5', 'law = "computed_torque"\nQ = 1e4').replace(
    '[reference]', '[reference]\nstart = [0.5, 0.5]')


def edit(base: str, old: str, new: str) -> str:
    assert old in base, old
    return base.replace(old, new, 1)


# name -> (job text, words the one line must contain, words it must not contain)
CASES: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    "omega_h_1e300": (edit(JOB, "omega_h = 62.8", "omega_h = 1e300"),
                      ("plant.omega_h = 1e+300", "overflows", "rad/s"), ()),
    "omega_h_1e-200": (edit(JOB, "omega_h = 62.8", "omega_h = 1e-200"),
                       ("plant.omega_h = 1e-200", "underflows"), ()),
    "K_1e300": (edit(JOB, "K = 1.0", "K = 1e300"), ("plant.K = 1e+300", "K·omega_h²"), ()),
    "T_400_digits": (edit(JOB, "T = 0.01", "T = " + "1" * 400),
                     ("job.T", "an integer of 400 digits"), ()),
    "amplitude_400_digits": (edit(JOB, "amplitude = 0.25", "amplitude = " + "9" * 400),
                             ("reference.amplitude", "400 digits"), ()),
    "amplitude_1e307": (edit(JOB, "amplitude = 0.25", "amplitude = 1e307"),
                        ("reference.amplitude = 1e+307", "overflows"), ()),
    "velocity_1e-300": (edit(JOB, "velocity = 0.5", "velocity = 1e-300"),
                        ("reference.velocity = 1e-300", "underflows"), ()),
    "t_end_1e300": (edit(JOB, "t_start = 0.2", "t_start = 0.2\nt_end = 1e300"),
                    ("reference.t_end = 1e+300",), ()),
    "Kp_5000_digits": (edit(JOB, "Kp = 18.5", "Kp = " + "7" * 5000),
                       ("invalid TOML", "4300 digits"), ()),
    "Kp_1e200": (edit(JOB, "Kp = 18.5", "Kp = 1e200"), ("run[0].Kp = 1e+200", "overflows"), ()),
    "Q_1e300": (edit(LQ, "Q = 1e4", "Q = 1e300"), ("run[0].Q = 1e+300", "lower Q"),
                ("raise Q",)),
    "Q_1e40": (edit(LQ, "Q = 1e4", "Q = 1e40"), ("run[0].Q = 1e+40", "Q/P", "lower Q"),
               ("raise Q",)),
    "Q_1e-30": (edit(LQ, "Q = 1e4", "Q = 1e-30"), ("run[0].Q = 1e-30", "raise Q"), ()),
    "P_1e-300": (edit(LQ, "Q = 1e4", "Q = 1e4\nP = 1e-300"), ("run[0].P = 1e-300",
                                                             "underflows", "raise P"), ()),
    "weights_S_1e300": (edit(LQ, "[[run]]", "[weights]\nS = 1e300\n\n[[run]]"),
                        ("weights.S = 1e+300", "lower S"), ("raise S",)),
    "noise_std_1e300": (edit(JOB, "[reference]", "[hardware]\nnoise_std = 1e300\n\n[reference]"),
                        ("hardware.noise_std = 1e+300",), ()),
    "dac_limit_1e308": (edit(JOB, "[reference]",
                             "[hardware]\ndac_limit = 1e308\n\n[reference]"),
                        ("hardware.dac_limit = 1e+308", "overflows"), ()),
    "waypoints_1e200": (edit(POLY, "[[0.0], [0.5]]", "[[0.0], [1e200]]"),
                        ("reference.waypoints", "overflows"), ()),
    "speed_1e-300": (edit(POLY, "speed = 0.5", "speed = 1e-300"),
                     ("reference.speed = 1e-300",), ()),
    "arm_m1_1e300": (edit(ARC, "m1 = 1.0", "m1 = 1e300"), ("plant.m1 = 1e+300",), ()),
    "arc_R_1e300": (edit(ARC, "start = [0.5, 0.5]", "start = [0.5, 0.5]\nR = 1e300"),
                    ("reference.R = 1e+300",), ()),
    "max_table_mb_zero": (edit(JOB, "T = 0.01", "T = 0.01\nmax_table_mb = 0"),
                          ("job.max_table_mb", "> 0"), ()),
}


GENERATE = ["generate", "job.toml", "-o", "out"]


def _write(case_dir: Path, text: str) -> Path:
    case_dir.mkdir()
    (case_dir / "job.toml").write_text(text, encoding="utf-8")
    return case_dir


def _run(case_dir: Path, text: str) -> subprocess.CompletedProcess:
    return subprocess.run([LQTRACK, *GENERATE], cwd=_write(case_dir, text), capture_output=True,
                          text=True, timeout=120)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, object]]:
    """Every case through cli_batch.run_many (lqtrack's own main, one start-up per worker)."""
    root = tmp_path_factory.mktemp("numbers")
    dirs = {name: _write(root / name, text) for name, (text, _, _) in CASES.items()}
    procs = run_many([(GENERATE, d) for d in dirs.values()], root / "batch")
    return {name: (d, p) for (name, d), p in zip(dirs.items(), procs, strict=True)}


def test_base_job_is_accepted(tmp_path):
    proc = _run(tmp_path / "base", JOB)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "base" / "out" / "num-p.lqt").is_file()


@pytest.mark.parametrize("name", sorted(CASES))
def test_overflowing_number_is_one_line_exit_2(outcomes, name):
    case_dir, proc = outcomes[name]
    _, words, absent = CASES[name]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert lines[0].startswith("lqtrack generate: error: job.toml: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    for w in absent:
        assert w not in lines[0], (w, lines[0])
    assert sorted(p.name for p in case_dir.iterdir()) == ["job.toml"]
