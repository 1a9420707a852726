"""Identification on emulated joints whose parameters the fit is not told (the job's [truth]),
under the P servo with noise sigma = 1e-4 rad, a 16-bit encoder and a 12-bit D/A: K and
omega_h within 3 %, zeta within 10 %, each within 3 of its reported standard errors; the
identified model's tables recover >= 80 % of the corner-deviation improvement the true model
gives the full-model law; the sampled model against the closed-form ramp response."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lqtrack.job.jobs import load_job
from lqtrack.report.summary import run_metrics
from lqtrack.run.pipeline import build_reference, generate
from lqtrack.study import identification
from lqtrack.study.identify import PARAMS, simulate, three_sigma
from lqtrack.study.simulate import run_log
from study_support import tr400_job, tr400_text

LQTRACK = str(Path(sys.executable).parent / "lqtrack")

TRUTHS = [
    {"omega_h": 65.0, "zeta": 0.38, "K": 0.46},
    {"omega_h": 96.0, "zeta": 0.22, "K": 0.34},
    {"omega_h": 72.0, "zeta": 0.5, "K": 0.43},
]


def _truth_text(t: dict) -> str:
    return "".join(f"{k} = {v!r}\n" for k, v in t.items())


def test_sampled_model_is_the_ramp_closed_form() -> None:
    # z1 under a constant v from rest: K v (t - 2 zeta/w + e^{-zeta w t}((2 zeta/w) cos wd t
    # + ((2 zeta^2 - 1)/wd) sin wd t)), the unit-ramp response of w^2/(s^2 + 2 zeta w s + w^2)
    K, w, z, T, v = 0.4, 80.0, 0.3, 0.01, 1.3
    k = np.arange(300)
    t = k * T
    wd = w * math.sqrt(1 - z * z)
    decay = np.exp(-z * w * t)
    want = K * v * (t - 2 * z / w + decay * ((2 * z / w) * np.cos(wd * t)
                                             + ((2 * z * z - 1) / wd) * np.sin(wd * t)))
    got = simulate({"K": K, "omega_h": w, "zeta": z}, np.full(300, v), T)
    assert np.max(np.abs(got - want)) < 1e-12
    delayed = simulate({"K": K, "omega_h": w, "zeta": z}, np.full(300, v), T, dead_time=2)
    assert np.array_equal(delayed[2:], got[:-2]) and np.all(delayed[:2] == 0.0)


@pytest.fixture(scope="module")
def identified(tmp_path_factory: pytest.TempPathFactory) -> list:
    out = []
    for i, truth in enumerate(TRUTHS):
        job = tr400_job(tmp_path_factory.mktemp(f"id{i}"), f"id{i}", _truth_text(truth))
        out.append((job, truth, identification.identify(job, seconds=20.0, seed=10 + i)))
    return out


@pytest.mark.parametrize("i", range(len(TRUTHS)))
def test_estimates_within_the_bounds_and_their_3_sigma(identified: list, i: int) -> None:
    job, truth, ident = identified[i]
    f = ident.fit
    assert f.estimate["K"] == pytest.approx(truth["K"], rel=0.03)
    assert f.estimate["omega_h"] == pytest.approx(truth["omega_h"], rel=0.03)
    assert f.estimate["zeta"] == pytest.approx(truth["zeta"], rel=0.10)
    assert all(three_sigma(f, truth).values()), (f.estimate, f.stderr, truth)
    # the residual is the encoder and the noise: sigma^2 + q^2/12, nothing of the model left
    q = job.hardware["quantization"]
    assert f.rms_residual == pytest.approx(math.sqrt(1e-4**2 + q * q / 12), rel=0.1)
    assert ident.validation_fit_percent > 99.0


def _corner_dev(job, law: str, machine_truth: dict, tmp: Path) -> float:
    """Corner deviation of `job`'s run `law` (its tables from the job's [plant]) on the machine."""
    from lqtrack.study.simulate import with_truth

    spec = job.run(law)
    tables = generate(job, tmp, [law])[0][law]
    jt = with_truth(job, machine_truth)
    log = run_log(jt, spec, tables)
    return run_metrics(jt, spec, build_reference(job), log)["max_corner_deviation"]


@pytest.mark.parametrize("i", range(len(TRUTHS)))
def test_identified_tables_recover_the_true_models_improvement(identified: list, i: int,
                                                               tmp_path: Path) -> None:
    """On the machine: the true model's full-model law improves the corner over the
    simplified law by D; the identified model's full-model law recovers at least 0.8 D."""
    job, truth, ident = identified[i]
    path = tmp_path / f"{job.name}.identified.toml"
    path.write_text(identification.identified_job_text(job, ident))
    id_job = load_job(path)
    true_path = tmp_path / "true.toml"
    true_path.write_text(tr400_text("true", plant=_truth_text(truth)))
    true_job = load_job(true_path)
    simplified = _corner_dev(true_job, "lq_simplified", truth, tmp_path / "s")
    ideal = _corner_dev(true_job, "lq_full", truth, tmp_path / "t")
    got = _corner_dev(id_job, "lq_full", truth, tmp_path / "i")
    nominal = _corner_dev(job, "lq_full", truth, tmp_path / "n")  # the un-identified model
    assert simplified - ideal > 1e-3  # the full model is worth over 1 mrad at the corner
    assert simplified - got >= 0.8 * (simplified - ideal)
    assert abs(got - ideal) < abs(nominal - ideal)  # and identification beats not doing it


def test_dead_time_is_found(tmp_path: Path) -> None:
    truth = {"omega_h": 70.0, "zeta": 0.3, "K": 0.42, "dead_time": 1}
    job = tr400_job(tmp_path, "dt", _truth_text(truth))
    ident = identification.identify(job, seconds=20.0, seed=5, max_delay=2)
    f = ident.fit
    assert f.dead_time == 1
    assert f.estimate["omega_h"] == pytest.approx(70.0, rel=0.03)
    assert f.estimate["K"] == pytest.approx(0.42, rel=0.03)


def test_identify_command(tmp_path: Path) -> None:
    path = tmp_path / "cmd.toml"
    path.write_text(tr400_text("cmd", _truth_text(TRUTHS[1])))
    out = tmp_path / "out"
    proc = subprocess.run([LQTRACK, "identify", str(path), "-o", str(out)], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    new = tomllib.loads((out / "cmd.identified.toml").read_text())
    rep = json.loads((out / "cmd.identify.json").read_text())
    for k in PARAMS:
        assert new["plant"][k] == rep["estimate"][k]
        assert new["truth"][k] == TRUTHS[1][k]  # the same machine as the original job
    assert new["run"][2]["law"] == "lq_full" and new["servo"]["bandwidth"] == 18.5
    assert (out / "cmd-identify.png").stat().st_size > 10000
    arm = subprocess.run([LQTRACK, "identify", str(Path(__file__).parents[1] / "examples" /
                                                   "arm.toml"), "-o", str(out)],
                         capture_output=True, text=True)
    assert arm.returncode == 2 and arm.stderr.count("\n") == 1 and "hydraulic" in arm.stderr
