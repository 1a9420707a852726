"""The machine unlike the model: a job's [truth] reaches PLANT.toml, the controller's
plant-model check (explicitly: model_mismatch = true) and the log's provenance; the mismatch
kinds of the emulated joint move it as an independent simulation of the sampled P loop says."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg

from lqtrack.errors import InputError
from lqtrack.job.plant_config import plant_toml
from lqtrack.run.pipeline import build_reference, generate, run
from lqtrack.study.simulate import run_log, with_hardware, with_truth
from study_support import tr400_job


def test_truth_reaches_plant_toml_and_the_log(tmp_path: Path) -> None:
    job = tr400_job(tmp_path, truth="omega_h = 60.0\nzeta = 0.25\ndead_time = 1\n")
    assert job.truth == {"omega_h": 60.0, "zeta": 0.25, "dead_time": 1}
    text = plant_toml(job, job.run("p"), axes=1)
    assert "model_mismatch = true" in text
    assert "omega_h = 60.0" in text and "zeta = 0.25" in text and "dead_time = 1" in text
    assert "K = 0.4" in text  # [truth] silent on K: the machine has the model's
    logs = run(job, tmp_path / "out", only=["p"])
    log = logs["p"]
    head = [ln for ln in log.read_text().splitlines() if ln.startswith("#")]
    assert any("tables plant_model:" in ln and "omega_h=80" in ln for ln in head)
    assert any("plant plant_model:" in ln and "omega_h=60" in ln and "dead_time=1" in ln
               for ln in head)
    meta = json.loads(log.with_name("tr400m-p.run.json").read_text())
    assert meta["truth"] == {"omega_h": 60.0, "zeta": 0.25, "dead_time": 1}


def test_no_truth_no_mismatch_and_same_hash(tmp_path: Path) -> None:
    a = tr400_job(tmp_path, "a")
    b = tr400_job(tmp_path, "a", truth="omega_h = 80.0\n")
    assert "model_mismatch" not in plant_toml(a, a.run("p"), axes=1)
    assert a.truth == {}
    assert a.hash != b.hash  # a [truth] is part of what a run depends on
    assert a.run_hash(a.run("p")) != b.run_hash(b.run("p"))


@pytest.mark.parametrize(("truth", "msg"), [
    ("omega = 60.0\n", "truth.omega: unknown key, did you mean 'omega_h'?"),
    ("dead_time = 3\n", "truth.dead_time: expected an integer in [0, 2], got 3"),
    ("friction = -0.1\n", "truth.friction: expected a number >= 0"),
    ("zeta_2 = 0.1\n", "truth.zeta_2: needs truth.omega_2"),
])
def test_bad_truth_is_one_line(tmp_path: Path, truth: str, msg: str) -> None:
    with pytest.raises(InputError) as exc:
        tr400_job(tmp_path, truth=truth)
    assert msg in str(exc.value) and "\n" not in str(exc.value)
    assert str(exc.value).startswith(str(tmp_path / "tr400m.toml"))


def _zoh(A: np.ndarray, B: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    n = A.shape[0]
    E = linalg.expm(np.block([[A * T, B[:, None] * T], [np.zeros((1, n + 1))]]))
    return E[:n, :n], E[:n, n]


def _p_loop(r: np.ndarray, Kp: float, K: float, w: float, z: float, T: float, *, delay: int = 0,
            friction: float = 0.0, fv: float = 0.01, w2: float = math.inf, z2: float = 0.05,
            substeps: int | None = None) -> np.ndarray:
    """The sampled P loop y_k -> v_k = Kp (r_k - y_k) -> valve (delayed, friction) -> joint,
    simulated here from (7)-(9) (and the link mode) with scipy's matrix exponential; with
    friction each tick is ceil(T / 0.1 ms) ZOH sub-steps, the friction taken at each one's
    start (docs/runtime-config.md)."""
    A = np.array([[0, 1, 0], [0, 0, 1], [0, -w * w, -2 * z * w]], float)
    B = np.array([0, 0, K * w * w], float)
    C = np.array([1.0, 0, 0])
    if math.isfinite(w2):
        A = np.block([[A, np.zeros((3, 2))], [np.zeros((2, 5))]])
        A[3, 4], A[4, 0], A[4, 3], A[4, 4] = 1.0, w2 * w2, -w2 * w2, -2 * z2 * w2
        B = np.concatenate([B, [0, 0]])
        C = np.array([0, 0, 0, 1.0, 0])
    sub = substeps or (math.ceil(T / 1e-4 - 1e-9) if friction > 0.0 else 1)
    Ad, Bd = _zoh(A, B, T / sub)
    x = np.zeros(A.shape[0])
    pending = [0.0] * delay
    y = np.empty(len(r))
    for k in range(len(r)):
        y[k] = C @ x
        v = Kp * (r[k] - y[k])
        if delay:
            pending.append(v)
            v = pending.pop(0)
        for _ in range(sub):
            x = Ad @ x + Bd * (v - friction * math.tanh(x[1] / fv))
    return y


@pytest.mark.parametrize("truth", [
    {"omega_h": 60.0, "zeta": 0.4, "K": 0.45},
    {"dead_time": 2},
    {"friction": 0.3, "friction_velocity": 0.02},
    {"omega_2": 150.0, "zeta_2": 0.08},
])
def test_machine_moves_as_the_sampled_loop(tmp_path: Path, truth: dict) -> None:
    """Every mismatch kind through [truth] -> PLANT.toml -> emulated joint -> compiled P law,
    against the loop simulated here (no noise, no quantisation, no D/A)."""
    job = tr400_job(tmp_path)
    job = with_truth(job, truth)
    spec = with_hardware(job.run("p"), {"noise_std": 0.0, "quantization": 0.0, "dac_limit": None,
                                "dac_bits": 0})
    tables = generate(job, tmp_path / "t", ["p"])[0]["p"]
    log = run_log(job, spec, tables)
    r = np.asarray(build_reference(job).r, float)[:, 0]
    m = {**job.plant, **truth}
    Kp = job.servo["bandwidth"] / job.plant["K"]
    want = _p_loop(r, Kp, m["K"], m["omega_h"], m["zeta"], job.T,
                   delay=m.get("dead_time", 0), friction=m.get("friction", 0.0),
                   fv=m.get("friction_velocity", 0.01), w2=m.get("omega_2", math.inf),
                   z2=m.get("zeta_2", 0.05))
    got = np.asarray(log["ytrue0"])[:len(r)]
    assert np.max(np.abs(got - want[:len(got)])) < 1e-9


def test_friction_follows_the_continuous_law(tmp_path: Path) -> None:
    """At a high friction gain (K f T / friction_velocity = 0.48) the sub-stepped friction keeps
    the joint near the continuous law (scipy's solve_ivp, tanh friction, the valve signal held
    over each tick), ten times nearer than friction held over a whole tick, which chatters."""
    from scipy.integrate import solve_ivp

    truth = {"friction": 1.2, "friction_velocity": 0.01}
    job = with_truth(tr400_job(tmp_path, periods=1), truth)
    spec = with_hardware(job.run("p"), {"noise_std": 0.0, "quantization": 0.0, "dac_limit": None,
                                "dac_bits": 0})
    tables = generate(job, tmp_path / "t", ["p"])[0]["p"]
    r = np.asarray(build_reference(job).r, float)[:, 0]
    got = np.asarray(run_log(job, spec, tables)["ytrue0"])[:len(r)]
    w, z, K, f, fv, T = 80.0, 0.3, 0.4, 1.2, 0.01, job.T
    Kp = job.servo["bandwidth"] / K
    x = np.zeros(3)
    cont = np.empty(len(r))
    for k in range(len(r)):
        cont[k] = x[0]
        v = Kp * (r[k] - x[0])
        x = solve_ivp(lambda t, s, v=v: [s[1], s[2], w * w * (K * (v - f * math.tanh(s[1] / fv))
                                                          - s[1]) - 2 * z * w * s[2]],
                      (0.0, T), x, method="LSODA", rtol=1e-10, atol=1e-12).y[:, -1]
    per_tick = _p_loop(r, Kp, K, w, z, T, friction=f, fv=fv, substeps=1)
    n = len(got)
    assert np.max(np.abs(got - cont[:n])) < 0.1 * np.max(np.abs(per_tick[:n] - cont[:n]))
