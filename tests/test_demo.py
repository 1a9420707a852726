"""`lqtrack demo` and the step-by-step commands (generate, run, report) through the CLI, on the
compiled controller. The demo's own run is the one this module checks (no timed test: it is
kept fast, a few seconds of work, and must stay under the issue's 60 s)."""

import contextlib
import io
import json
import shutil
import struct
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from lqtrack.cli import main
from lqtrack.demo import job_path
from lqtrack.job.jobs import load_job

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
RUN_KEYS = {"job", "job_hash", "run", "law", "title", "unit", "u_unit", "samples", "faulted",
            "rms_error", "max_error", "peak_u", "peak_du_dt", "ramp_error", "ramps", "corners",
            "max_corner_deviation", "max_overshoot", "max_oscillations", "max_abs_asymmetry",
            "peak_u_before_motion", "figures", "log", "fault"}
CORNER_KEYS = {"t", "deviation", "overshoot", "asymmetry", "oscillations", "turn"}
TASK_KEYS = {"contour", "contour_line_interior_max", "contour_arc_interior_max",
             "contour_line_max", "contour_arc_max", "peak_tau"}
JOINT_KEYS = {"ramp_error_pos", "ramp_error_neg", "theory"}


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("demo") / "out"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["demo", "-o", str(out)]) == 0
    return out, buf.getvalue()


def all_runs() -> list[str]:
    return [f"{name}/{r.name}" for name in ("tr400", "arm") for r in load_job(job_path(name)).runs]


def test_demo_writes_every_artefact(demo):
    out, _ = demo
    for key in all_runs():
        job, run = key.split("/")
        for suffix in (".lqt", ".log.csv", ".plant.toml", ".run.json"):
            assert (out / f"{job}-{run}{suffix}").is_file()
    assert (out / "metrics.json").is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left over


def test_metrics_json_is_complete(demo):
    out, _ = demo
    doc = json.loads((out / "metrics.json").read_text(), parse_constant=pytest.fail)
    assert set(doc["runs"]) == set(all_runs())
    for key, m in doc["runs"].items():
        need = RUN_KEYS | (TASK_KEYS if key.startswith("arm/") else JOINT_KEYS)
        assert need <= set(m), (key, need - set(m))
        assert m["corners"] and all(CORNER_KEYS <= set(c) for c in m["corners"])
        assert m["ramps"] and not m["faulted"]
        assert all(isinstance(m[k], float) for k in ("rms_error", "peak_u", "peak_du_dt"))


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_figures_are_real_images(demo):
    out, _ = demo
    doc = json.loads((out / "metrics.json").read_text())
    names = list(doc["figures"]) + [f for m in doc["runs"].values() for f in m["figures"]]
    # Fig. 1 (reference), 2-3 per arm run; Fig. 4-7 and the rest one per joint run; the corner
    assert {"arm-reference.png", "tr400-corner.png", "arm-lq-xy.png", "arm-lq-u.png",
            "tr400-p.png", "tr400-p_velff.png", "tr400-lq_simplified.png",
            "tr400-lq_full.png"} <= set(names)
    for name in names:
        path = out / name
        w, h = png_size(path)
        assert w >= 600 and h >= 400 and path.stat().st_size > 20_000
        # the same permissions as the other outputs (not mkstemp's 0600)
        assert path.stat().st_mode & 0o777 == (out / "metrics.json").stat().st_mode & 0o777
        img = matplotlib.image.imread(path)  # decodes
        assert img.shape[:2] == (h, w)
        assert float(np.std(img[..., :3])) > 0.02  # not a blank canvas


def test_terminal_table_lists_every_run(demo):
    _, text = demo
    for key in all_runs():
        assert key in text
    assert "errors in mm, mrad" in text


def test_step_by_step_commands_on_the_csv_example(tmp_path, capsys):
    # The CSV import example, as a user runs it: generate, run, report.
    job = tmp_path / "csv_import.toml"
    shutil.copy(EXAMPLES / "csv_import.toml", job)
    shutil.copy(EXAMPLES / "csv_import.csv", tmp_path / "csv_import.csv")
    out = tmp_path / "out"
    assert main(["generate", str(job), "-o", str(out)]) == 0
    assert main(["run", str(job), "--tables", str(out), "-o", str(out)]) == 0
    logs = sorted(str(p) for p in out.glob("*.log.csv"))
    assert len(logs) == 2
    assert main(["report", *logs, "-o", str(out)]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    m = doc["runs"]
    # LQ feedforward of the full model removes most of the P servo's lag on this path too
    assert m["csv_import/lq_full"]["rms_error"] < 0.25 * m["csv_import/p"]["rms_error"]
    assert "csv_import/lq_full" in capsys.readouterr().out
    # the job changed after the run: report refuses the stale logs
    job.write_text(job.read_text().replace("zeta = 0.3", "zeta = 0.35"))
    assert main(["report", *logs, "-o", str(out)]) == 2
    assert "changed since the run" in capsys.readouterr().err


def test_bad_job_is_one_line_exit_2(tmp_path, capsys):
    job = tmp_path / "bad.toml"
    job.write_text(job_path("tr400").read_text().replace("zeta = 0.3", "zeta = -0.3"))
    assert main(["generate", str(job), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(job) in err and "plant.zeta" in err


def test_a_faulted_run_keeps_its_log_and_fails_the_command(tmp_path, capsys):
    # at_end = "stop" past the table's end is the runtime's `end of tables` fault (exit 3):
    # every run still runs and keeps its log, the command fails with one line naming them.
    job = tmp_path / "csv_import.toml"
    text = (EXAMPLES / "csv_import.toml").read_text()
    # (the table's last 0.5 s, run only past duration = 6, asks 10.1 V of lq_full: a valve of
    # 10.5 V keeps `lqtrack run`'s feasibility check out of a test of the end-of-tables fault)
    text = text.replace("duration = 6.0", "duration = 7.0").replace(
        "[hardware]", '[hardware]\nat_end = "stop"').replace("valve_limit = 10.0",
                                                            "valve_limit = 10.5")
    job.write_text(text)
    shutil.copy(EXAMPLES / "csv_import.csv", tmp_path / "csv_import.csv")
    out = tmp_path / "out"
    assert main(["run", str(job), "-o", str(out)]) == 3  # EXIT_FAULT (docs/exit-codes.md)
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "2 run(s) faulted" in err and "p:" in err and "lq_full:" in err
    for run in ("p", "lq_full"):
        assert (out / f"csv_import-{run}.log.csv").is_file()
        assert json.loads((out / f"csv_import-{run}.run.json").read_text())["fault"]
    assert main(["report", str(out / "csv_import-p.log.csv"), "-o", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())["runs"]["csv_import/p"]
    assert m["faulted"] and "end of tables" in m["fault"]


def test_demo_has_the_fig7_experiment_under_mismatch(demo):
    """The mismatch study of the demo: each error alone, the full-model law's corner deviation
    over the simplified one's; on the model itself (no error) it is the demo's own ratio."""
    out, _ = demo
    doc = json.loads((out / "tr400-mismatch.json").read_text())
    assert png_size(out / "tr400-mismatch.png")[0] > 800
    metrics = json.loads((out / "metrics.json").read_text())["runs"]
    exact = (metrics["tr400/lq_full"]["max_corner_deviation"]
             / metrics["tr400/lq_simplified"]["max_corner_deviation"])
    for name, lim in doc["advantage_vanishes"].items():
        zero = lim["ratio"]["0.0"]
        assert zero == pytest.approx(exact, rel=1e-12), name
