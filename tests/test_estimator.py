"""The 1 kHz estimator (laws lq_estimated, p_estimated): the Kalman gain in the table against
scipy's DARE on a model sampled here, the compiled filter's error covariance against its
Monte Carlo estimate from the run, and the closed loop against the predicted trajectory (19).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_are, solve_discrete_lyapunov

from lqtrack import _runtime
from lqtrack.errors import InputError, TableError
from lqtrack.job.jobs import load_job
from lqtrack.job.plant_config import plant_toml
from lqtrack.run.pipeline import build_reference, tables_for
from lqtrack.tables import (
    Tables,
    decode_table_file,
    encode_tables,
    read_tables,
    replace,
    reseal,
    write_tables,
)

OMEGA, ZETA, K = 80.0, 0.3, 0.4  # the TR400 joint of examples/tr400.toml


def _job(tmp_path: Path, runs: str, hardware: str = "", reference: str | None = None) -> Path:
    ref = reference or ('kind = "sawtooth"\namplitude = 0.5\nvelocity = 0.5\nperiods = 1\n'
                        't_start = 0.5\nt_end = 5.0\n')
    text = (f'[job]\nname = "est"\nT = 0.01\n[plant]\nkind = "hydraulic"\nomega_h = {OMEGA}\n'
            f'zeta = {ZETA}\nK = {K}\n[servo]\nbandwidth = 18.5\n[weights]\nQ = 1e4\nP = 1.0\n'
            f'[hardware]\n{hardware}\n[reference]\n{ref}\n{runs}')
    p = tmp_path / "est.toml"
    p.write_text(text)
    return p


def _sampled(Te: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(7)-(9) ZOH-sampled here, from the block exponential of [[A, B], [0, 0]] Te."""
    A = np.array([[0, 1, 0], [0, 0, 1], [0, -OMEGA**2, -2 * ZETA * OMEGA]])
    B = np.array([[0], [0], [K * OMEGA**2]])
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = A, B
    E = expm(M * Te)
    return E[:3, :3], E[:3, 3:], np.array([[1.0, 0.0, 0.0]])


def _filter(Te: float, sw: float, sv: float):
    Phi, Gam, C = _sampled(Te)
    P = solve_discrete_are(Phi.T, C.T, sw**2 * Gam @ Gam.T, np.array([[sv**2]]))
    L = P @ C.T / (C @ P @ C.T + sv**2)
    return Phi, Gam, C, L, (np.eye(3) - L @ C) @ P


def _run(tmp_path: Path, job_path: Path, name: str, duration: float | None = None):
    job = load_job(job_path)
    run = job.run(name)
    tab = tables_for(job, run, build_reference(job))
    path = tmp_path / f"{name}.lqt"
    write_tables(path, tab)
    sense = {"lq_estimated": "estimate"}.get(run.law, "outputs")
    text = plant_toml(job, run, axes=1, sense=sense)
    hil = _runtime.Hil(path, plant_text=text, name=f"{name}.plant.toml")
    return read_tables(path), hil.run(duration=duration), text


def test_kalman_gain_is_the_dare_solution(tmp_path):
    """The stored est_gain is P C^T (C P C^T + R)^-1 with P from scipy's DARE on the joint
    sampled at 1 kHz here; est_model is [[Phi, Gamma], [C, 0]]; est_period 1 ms."""
    sw, sv = 0.02, 2e-4
    jp = _job(tmp_path, f'[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n[run.estimator]\n'
                        f'rate = 1000\nprocess_noise = {sw}\nmeasurement_noise = {sv}\n')
    job = load_job(jp)
    tab = tables_for(job, job.run("lqe"), build_reference(job))
    back = decode_table_file(encode_tables(tab), "lqe.lqt")
    t = back.tables
    Phi, Gam, _, L, _ = _filter(1e-3, sw, sv)
    assert t.law == "lq_estimated" and t.T == pytest.approx(1e-3, rel=1e-15)
    assert back.version == (1, 2)
    assert t.est_period == pytest.approx(1e-3, rel=1e-15)
    np.testing.assert_allclose(t.est_gain[0], L, rtol=1e-9)
    np.testing.assert_allclose(t.est_model[0, :3, :3], Phi, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(t.est_model[0, :3, 3:], Gam, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(t.est_model[0, 3:], [[1.0, 0.0, 0.0, 0.0]])
    # The default noise model: disturbance_std and sqrt(noise_std^2 + q^2 / 12).
    q = 2 * math.pi / 65536
    jp2 = _job(tmp_path, '[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n',
               hardware=f"noise_std = 1e-4\nquantization = {q!r}\ndisturbance_std = 0.05\n")
    job2 = load_job(jp2)
    t2 = tables_for(job2, job2.run("lqe"), build_reference(job2))
    _, _, _, L2, _ = _filter(1e-3, 0.05, math.sqrt(1e-8 + q * q / 12))
    np.testing.assert_allclose(t2.est_gain[0], L2, rtol=1e-9)


def test_p_law_with_estimator_writes_p_estimated(tmp_path):
    """A P-servo law with [run.estimator] keeps its 100 Hz gains and gets the 1 kHz filter."""
    jp = _job(tmp_path, '[[run]]\nname = "lf"\nlaw = "lq_full"\nmethod = "discrete"\n'
                        '[run.estimator]\nprocess_noise = 0.02\nmeasurement_noise = 2e-4\n'
                        '[[run]]\nname = "lf0"\nlaw = "lq_full"\nmethod = "discrete"\n')
    job = load_job(jp)
    ref = build_reference(job)
    with_est = tables_for(job, job.run("lf"), ref)
    plain = tables_for(job, job.run("lf0"), ref)
    assert with_est.law == "p_estimated" and plain.law == "fixed_feedback"
    assert with_est.T == 0.01 and with_est.est_period == pytest.approx(1e-3)
    np.testing.assert_array_equal(with_est.u_ff, plain.u_ff)
    np.testing.assert_allclose(with_est.est_gain[0], _filter(1e-3, 0.02, 2e-4)[3], rtol=1e-9)


def test_estimation_error_covariance_matches_monte_carlo(tmp_path):
    """Tracking a 60 s saw-tooth with valve disturbance sigma_w and sensor noise sigma_v
    (Gaussian, no quantisation) at 1 kHz: the sample covariance of x - xhat from the compiled
    run's log matches (I - L C) P of the DARE. Tolerance from the Monte Carlo spread: the
    estimate's relative standard error is sqrt(2 tau / N) with tau the error's correlation time
    in samples (under 30 here), about 4 %; 15 % is 3.5 of them."""
    sw, sv = 0.02, 2e-4
    ref = 'kind = "sawtooth"\namplitude = 0.5\nvelocity = 0.5\nperiods = 15\nt_start = 0.5\n'
    jp = _job(tmp_path, '[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n',
              hardware=f"noise_std = {sv}\ndisturbance_std = {sw}\nseed = 7\n", reference=ref)
    _, log, text = _run(tmp_path, jp, "lqe")
    assert "rate_hz = 1000.0" in text and 'sense = "estimate"' in text
    keep = np.asarray(log["t"]) >= 0.5  # the filter's start-up transient is over long before
    e = np.stack([np.asarray(log[f"xtrue0.{c}"]) - np.asarray(log[f"xhat0.{c}"])
                  for c in range(3)])[:, keep]
    assert e.shape[1] >= 59000
    cov = np.cov(e)
    P_post = _filter(1e-3, sw, sv)[4]
    np.testing.assert_allclose(np.diag(cov), np.diag(P_post), rtol=0.15)
    corr = cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1])
    corr_pred = P_post[0, 1] / math.sqrt(P_post[0, 0] * P_post[1, 1])
    assert abs(corr - corr_pred) < 0.1
    # The position estimate is better than one raw sample: the filter does its job.
    assert cov[0, 0] < sv**2


def test_closed_loop_follows_the_predicted_trajectory_without_noise(tmp_path):
    """No noise: x - xhat stays 0 from the first sample (the axis starts at rest), and the
    rigorous law on the estimate tracks its predicted trajectory (19) to rounding."""
    jp = _job(tmp_path, '[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n[run.estimator]\n'
                        'process_noise = 0.02\nmeasurement_noise = 2e-4\n')
    tab, log, _ = _run(tmp_path, jp, "lqe")
    y_opt = tab.y_opt[:, 0, 0]
    n = len(log["t"])
    assert n == tab.N
    np.testing.assert_allclose(np.asarray(log["ytrue0"]), y_opt[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(log["xhat0.1"]), tab.x_opt[:n, 0, 1], rtol=0, atol=1e-7)
    # And the law is what the table says, with the estimate as x: u = G xhat + u_ff.
    u = tab.G[0, 0, 0] @ np.stack([np.asarray(log[f"xhat0.{c}"]) for c in range(3)]) \
        + tab.u_ff[:n, 0, 0]
    np.testing.assert_allclose(np.asarray(log["u0"]), u, rtol=1e-12, atol=1e-12)


def test_closed_loop_deviation_covariance(tmp_path):
    """With noise the deviation from the predicted trajectory has the covariance of the
    separated closed loop, solved here with scipy's discrete Lyapunov solver:
    d' = (Phi + Gam G) d - Gam G e + Gam w, e' = (I - L C) Phi e + (I - L C) Gam w - L v'."""
    sw, sv = 0.02, 2e-4
    jp = _job(tmp_path, '[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n',
              hardware=f"noise_std = {sv}\ndisturbance_std = {sw}\nseed = 3\n",
              reference='kind = "sawtooth"\namplitude = 0.5\nvelocity = 0.5\nperiods = 15\n'
                        't_start = 0.5\n')
    tab, log, _ = _run(tmp_path, jp, "lqe")
    Phi, Gam, C, L, _ = _filter(1e-3, sw, sv)
    G = tab.G[0, 0]
    I3 = np.eye(3)
    A = np.block([[Phi + Gam @ G, -Gam @ G], [np.zeros((3, 3)), (I3 - L @ C) @ Phi]])
    Bw = np.vstack([Gam, (I3 - L @ C) @ Gam])
    Bv = np.vstack([np.zeros((3, 1)), -L])
    S = solve_discrete_lyapunov(A, sw**2 * Bw @ Bw.T + sv**2 * Bv @ Bv.T)
    n = len(log["t"])
    d = np.asarray(log["ytrue0"]) - tab.y_opt[:n, 0, 0]
    d = d[np.asarray(log["t"]) >= 0.5]
    assert np.var(d) == pytest.approx(S[0, 0], rel=0.2)
    assert abs(np.mean(d)) < 4 * math.sqrt(S[0, 0] / 100)


def test_p_estimated_filter_runs_between_ticks(tmp_path):
    """Law 9 at 100 Hz, card at 1 kHz, no noise: between the P law's ticks the filter predicts
    over the held valve signal and corrects at every card sample, so the logged estimate is the
    plant's true state (to rounding), velocity included."""
    jp = _job(tmp_path, '[[run]]\nname = "lf"\nlaw = "lq_full"\nmethod = "discrete"\n'
                        '[run.estimator]\nprocess_noise = 0.02\nmeasurement_noise = 2e-4\n')
    tab, log, text = _run(tmp_path, jp, "lf")
    assert "rate_hz = 1000.0" in text.split("[controller]")[0]
    n = len(log["t"])
    np.testing.assert_allclose(np.asarray(log["xhat0.0"]), np.asarray(log["ytrue0"]),
                               rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(log["xhat0.1"]), np.asarray(log["xtrue0.1"]),
                               rtol=0, atol=1e-9)
    assert n == tab.N


def test_estimator_table_refusals(tmp_path):
    """The reader refuses what a filter cannot run from: est sections without law 8/9, the
    incompat bit missing, a card period that does not divide T."""
    jp = _job(tmp_path, '[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n[run.estimator]\n'
                        'process_noise = 0.02\nmeasurement_noise = 2e-4\n')
    job = load_job(jp)
    tab = tables_for(job, job.run("lqe"), build_reference(job))
    with pytest.raises(InputError, match="est_period"):
        encode_tables(replace(tab, est_period=3e-4))
    with pytest.raises(InputError, match="needs est_model"):
        encode_tables(replace(tab, law="lq_discrete"))
    data = bytearray(encode_tables(tab))
    data[12] = 0  # incompat bit 3 cleared
    with pytest.raises(TableError, match="bit 3") as exc:
        decode_table_file(reseal(data), "x.lqt")
    assert exc.value.status == "kTableIncompatibleFlags"


def test_job_refuses_estimator_on_other_laws(tmp_path):
    jp = _job(tmp_path, '[[run]]\nname = "lq"\nlaw = "lq"\n[run.estimator]\nrate = 1000\n')
    with pytest.raises(InputError, match=r"run\[0\]\.estimator: law 'lq' takes no estimator"):
        load_job(jp)
    jp = _job(tmp_path, '[[run]]\nname = "p"\nlaw = "p"\n[run.estimator]\nrate = 150\n')
    with pytest.raises(InputError, match=r"estimator\.rate: expected an integer multiple"):
        load_job(jp)
    jp = _job(tmp_path, '[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n')
    job = load_job(jp)
    with pytest.raises(InputError, match=r"estimator\.process_noise: expected a number > 0"):
        tables_for(job, job.run("lqe"), build_reference(job))


def test_tables_round_trip_estimator_fields():
    """The writer and the C++ reader agree on the est_* sections, float32 included."""
    N = 4
    rng = np.random.default_rng(5)
    model = np.zeros((2, 4, 4))
    model[:, :3, :] = rng.normal(size=(2, 3, 4))
    model[:, 3, :3] = [1.0, 0.0, 0.0]
    t = Tables(law="p_estimated", T=0.01, t0=0.0, G=np.full((1, 2, 1, 1), -5.0),
               F=np.full((2, 1, 1), 5.0), Kv=np.zeros((2, 1, 1)), r=np.zeros((N, 2, 1)),
               u_ff=np.zeros((N, 2, 1)), h=np.zeros((N, 2, 3)), est_model=model,
               est_gain=rng.normal(size=(2, 3, 1)), est_period=0.001,
               provenance={"tool": "test"})
    for dtype in ("float64", "float32"):
        back = decode_table_file(encode_tables(t, dtype), "t.lqt").tables
        np.testing.assert_array_equal(back.est_model, model.astype(dtype).astype(float))
        np.testing.assert_array_equal(back.est_gain, t.est_gain.astype(dtype).astype(float))
        assert back.est_period == pytest.approx(0.001, rel=1e-7)


def test_cli_check_run_report(tmp_path):
    """`lqtrack check`, `run` and `report` take lq_estimated (its own 1 kHz grid) beside a
    100 Hz law: without noise the reported corner deviation of the rigorous law is that of its
    predicted trajectory (19), measured here from the table's y_opt."""
    import contextlib
    import io
    import json

    from lqtrack.cli import main
    from lqtrack.report import metrics

    jp = _job(tmp_path, '[[run]]\nname = "lqe"\nlaw = "lq_estimated"\n[run.estimator]\n'
                        'process_noise = 0.02\nmeasurement_noise = 2e-4\n'
                        '[[run]]\nname = "p"\nlaw = "p"\n')
    out = tmp_path / "out"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["check", str(jp)]) == 0
        assert main(["run", str(jp), "-o", str(out)]) == 0
        assert main(["report", *map(str, sorted(out.glob("*.log.csv"))), "-o",
                     str(out / "rep")]) == 0
    doc = json.loads((out / "rep" / "metrics.json").read_text())
    m = doc["runs"]["est/lqe"]
    assert m["samples"] == round(5.0 / 1e-3) + 1 and m["T"] == pytest.approx(1e-3)
    tab = read_tables(out / "est-lqe.lqt")
    job = load_job(jp)
    from dataclasses import replace as dc_replace
    ref = build_reference(dc_replace(job, T=1e-3))
    t, r = ref.t, np.asarray(ref.r, float).reshape(-1, 1)
    pred = metrics.corner_metrics(t, r, tab.y_opt[:, :, 0], [c for c in ref.corners
                                                            if t[0] < c < t[-1]], ref.segments)
    assert m["max_corner_deviation"] == pytest.approx(max(c["deviation"] for c in pred),
                                                      rel=1e-6)
    assert doc["runs"]["est/p"]["T"] == 0.01


def test_p_estimated_watchdog_compares_the_estimate(tmp_path):
    """Law 9's watchdog compares C xhat with y_opt. With sigma_v = 3 mrad of encoder noise and a
    5 mrad limit, one raw sample beyond it has probability 2 (1 - Phi(5/3)) = 9.6 %: the plain
    law (fixed_feedback, the watchdog on y) trips within the first second, while the filter's
    position error (sqrt of (I - L C) P's first entry, 0.16 mrad here) never comes near it."""
    sv = 3e-3
    jp = _job(tmp_path, '[[run]]\nname = "lf"\nlaw = "lq_full"\nmethod = "discrete"\n'
                        f'[run.estimator]\nprocess_noise = 0.02\nmeasurement_noise = {sv}\n'
                        '[[run]]\nname = "lf0"\nlaw = "lq_full"\nmethod = "discrete"\n',
              hardware=f"noise_std = {sv}\ndisturbance_std = 0.02\n")
    assert math.sqrt(_filter(1e-3, 0.02, sv)[4][0, 0]) < 2e-4
    job = load_job(jp)
    faults = {}
    for name in ("lf", "lf0"):
        run = job.run(name)
        path = tmp_path / f"{name}.lqt"
        write_tables(path, tables_for(job, run, build_reference(job)))
        text = plant_toml(job, run, axes=1) + "\n[faults]\nwatchdog_limit = 0.005\n"
        hil = _runtime.Hil(path, plant_text=text, name=f"{name}.plant.toml")
        log = hil.run()
        codes = np.asarray(log["fault_code"])
        faults[name] = (int(codes.max()), float(np.asarray(log["t"])[np.argmax(codes > 0)]))
    assert faults["lf"][0] == 0
    assert faults["lf0"][0] == 302 and faults["lf0"][1] < 1.0  # kFaultWatchdog


def test_inspect_and_export_show_the_filter(tmp_path):
    """`lqtrack inspect --json` reports the card period, the samples per row and L; `export`
    writes est_model, est_gain and est_period as CSV with the values of the table."""
    import contextlib
    import io
    import json

    from lqtrack.cli import main

    jp = _job(tmp_path, '[[run]]\nname = "p"\nlaw = "p"\n[run.estimator]\n'
                        'process_noise = 0.02\nmeasurement_noise = 2e-4\n')
    job = load_job(jp)
    tab = tables_for(job, job.run("p"), build_reference(job))
    path = tmp_path / "p.lqt"
    write_tables(path, tab)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["inspect", str(path), "--json"]) == 0
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["export", str(path), "--csv", str(tmp_path / "csv")]) == 0
    est = json.loads(buf.getvalue())["estimator"]
    L = _filter(1e-3, 0.02, 2e-4)[3]
    assert est["steps"] == 10 and est["period"] == pytest.approx(1e-3)
    np.testing.assert_allclose(np.array(est["gain"])[0], L, rtol=1e-9)
    gain = _export_values(tmp_path / "csv" / "est_gain.csv")
    np.testing.assert_array_equal(gain.ravel(), tab.est_gain.ravel())
    period = _export_values(tmp_path / "csv" / "est_period.csv")
    assert float(period[0, 0]) == tab.est_period


def _export_values(path):
    """The values of an export CSV as docs/table-format.md ("Export") has it: `#` comment
    lines, one header line, then the rows."""
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    return np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
