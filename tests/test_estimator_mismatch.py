"""The 1 kHz estimator laws (lq_estimated, law 8; lq_full with the filter beside it,
p_estimated, law 9) in the robustness sweep: each row is what `lqtrack run` + `lqtrack report`
give for a job with that [truth] (the executable, a log file, the report: another path), the
machine that is the model gives the run without [truth]; a valve gain error leaves the P + h
laws the ramp error of (44) with the model's feedforward, and a dead time the filter does not
know costs the rigorous law phase: more overshoot with each tick."""

from __future__ import annotations

from pathlib import Path

import pytest

from lqtrack.job.jobs import Job, load_job
from lqtrack.report import estimator_study
from lqtrack.report.summary import report
from lqtrack.run.pipeline import generate, run
from lqtrack.study import sweep

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "tr400_estimator.toml"


def _text(name: str, truth: str = "") -> str:
    """examples/tr400_estimator.toml, one saw-tooth period (5.5 s)."""
    text = EXAMPLE.read_text().replace('name = "tr400_estimator"', f'name = "{name}"')
    text = text.replace("periods = 2", "periods = 1").replace("t_end = 10.0", "t_end = 5.5")
    return text + (f"\n[truth]\n{truth}" if truth else "")


@pytest.fixture(scope="module")
def est(tmp_path_factory: pytest.TempPathFactory) -> tuple[Job, dict[str, Path]]:
    tmp = tmp_path_factory.mktemp("est")
    path = tmp / "est.toml"
    path.write_text(_text("est"))
    job = load_job(path)
    tables, _ = generate(job, tmp / "t")
    return job, tables


def test_estimator_rows_are_single_runs(tmp_path: Path, est: tuple) -> None:
    job, tables = est
    assert [r.law for r in job.runs] == ["lq_simplified", "lq_full", "lq_estimated"]
    assert job.runs[1].estimator is not None  # law 9: p_estimated
    vary = [sweep.Vary("dead_time", 0, 2), sweep.Vary("K", -0.2, 0.2)]
    errors = sweep.design(vary, "single", points=3)
    rows = sweep.sweep(job, job.runs, tables, vary, errors, workers=2)
    at = {(r["dead_time"], r["K"], r["run"]): r for r in rows}
    for truth, key in (("", (0.0, 0.0)), ("dead_time = 2\n", (2.0, 0.0)),
                       (f"K = {0.4 * (1 - 0.2)!r}\n", (0.0, -0.2))):
        name = f"m{int(key[0])}{'k' if key[1] else ''}"
        single = tmp_path / f"{name}.toml"
        single.write_text(_text(name, truth))
        sj = load_job(single)
        logs = run(sj, tmp_path / name)
        doc = report(list(logs.values()), tmp_path / name, figures=False, html=False)
        for r in job.runs:
            m = doc["runs"][f"{name}/{r.name}"]
            row = at[(*key, r.name)]
            assert row["corner_deviation"] == m["max_corner_deviation"], (name, r.name)
            assert row["ramp_error"] == m["ramp_error"]
            assert row["overshoot"] == m["max_overshoot"]
            assert row["oscillations"] == m["max_oscillations"]
            assert row["faulted"] == m["faulted"]
    # K wrong by e: the feedforward rdot / K_model drives the machine at rdot (1 + e), and the P
    # servo's steady error on the ramp (44) makes up the rest: e_ramp = rdot |1/K_t - 1/K_m| / Kp
    Km, Kp, rdot = 0.4, 18.5 / 0.4, 0.5
    for e in (-0.2, 0.2):
        want = rdot * abs(1 / (Km * (1 + e)) - 1 / Km) / Kp
        for name in ("lq_simplified", "lq_full"):
            # 1 %: the ramp windows' mean of the noise (1e-4 rad, 0.02 V per ms) and the D/A step
            assert abs(at[(0.0, e, name)]["ramp_error"] - want) < 0.01 * want, (name, e)
    # a dead time the filter's model does not have: the rigorous loop loses phase, so its
    # overshoot at the corners grows with each tick (1 ms each at the 1 kHz card)
    over = [at[(d, 0.0, "lq_estimated")]["overshoot"] for d in (0.0, 1.0, 2.0)]
    assert over[0] < over[1] < over[2], over


def test_study_table_reads_the_rows(est: tuple) -> None:
    """The demo's mismatch table: every error's values, each run's row of the sweep; the
    machine without a second resonance is the model's row."""
    job, tables = est
    robust = estimator_study.robustness(job, tables, points=2, samples=3, workers=2)
    single = robust["single"]
    table = estimator_study.mismatch_table(job, single)
    base = [r for r in single if r["sample"] == 0]
    assert all(r["omega_2"] is None and r["dead_time"] == 0.0 for r in base)
    for cell in table:
        assert set(cell["runs"]) == {r.name for r in job.runs}
        at_model = cell["value"] is None if cell["error"] == "omega_2" else (
            cell["value"] == sweep.base_value(next(v for v in estimator_study.MISMATCH
                                                   if v.name == cell["error"])))
        if at_model:
            for r in base:
                assert cell["runs"][r["run"]]["corner_deviation"] == r["corner_deviation"]
    assert {c["error"] for c in table} == {v.name for v in estimator_study.MISMATCH}
    assert robust["monte_carlo"]["machines"] == 3
    lines = estimator_study.format_mismatch(
        {"runs": {r.name: {} for r in job.runs},
         "mismatch": {"table": table, "monte_carlo": robust["monte_carlo"]}}).splitlines()
    assert lines[2].startswith("the model") and lines[-1].startswith("Monte Carlo (3)")
