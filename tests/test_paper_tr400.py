"""Paper §6, TR400 joint 1: the saw-tooth with the four laws of Figs. 4-7, the valve imperfection
and the two-step baseline, each run on the compiled `lqtrack-controller` against the emulated
hydraulic joint (the shipped job examples/tr400.toml). Every number
asserted comes from the paper's closed forms or from another law's run, never from a stored run.
"""

from pathlib import Path

import pytest

from lqtrack.demo import job_path
from lqtrack.job.jobs import load_job
from lqtrack.report.summary import report
from lqtrack.run.pipeline import run

JOB = load_job(job_path("tr400"))
K = JOB.plant["K"]
KKP = JOB.servo["bandwidth"]
RDOT = JOB.reference["velocity"]
E45 = RDOT / KKP  # (45): steady ramp error of the P servo, 27.03 mrad


@pytest.fixture(scope="module")
def m(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Metrics of every run of the job (no figures: test_demo looks at those)."""
    out: Path = tmp_path_factory.mktemp("tr400")
    logs = run(JOB, out)
    doc = report(list(logs.values()), out, figures=False)
    return {k.split("/")[1]: v for k, v in doc["runs"].items()}


def apexes(metrics: dict) -> list[dict]:
    """The saw-tooth's reversals (2, 4, 6, 8 s), not the start and stop of the motion."""
    cs = [c for c in metrics["corners"] if c["turn"] is not None and c["turn"] > 179.0]
    assert len(cs) == 4
    return cs


def test_runs_are_clean(m):
    assert set(m) == {r.name for r in JOB.runs}
    assert not any(v["faulted"] for v in m.values())


def test_p_ramp_error_is_45(m):
    # (45) holds exactly in steady state for the type-1 loop, also sampled (the ZOH keeps the
    # velocity constant K*Kp). What remains is the 16-bit encoder (9.6e-5 rad steps: at most
    # 0.2 % of 27 mrad as a bias) and the transient left at the window start (e^{-K Kp 0.5 s} =
    # 1e-4): 2 % is the bound with room to spare.
    for ramp in m["p"]["ramps"]:
        if ramp["t_end"] - ramp["t_start"] < 1.5:
            continue  # the half ramps at the ends
        assert abs(ramp["error"][0]) == pytest.approx(E45, rel=0.02)
        assert ramp["error"][0] * ramp["slope"][0] > 0  # the output lags


def test_velocity_feedforward_removes_ramp_error_but_oscillates(m):
    # (46): K^-1 r' makes the steady ramp error zero (the finite difference of a ramp is exact);
    # the hydraulic resonance, not in the feedforward, rings at the corner and carries the
    # output beyond the apex (Fig. 5, "oscillatory"). Bounds from issue 6; "rings" = at least
    # two swings of the error through +-5 % of its peak.
    v = m["p_velff"]
    assert v["ramp_error"] < 0.05 * m["p"]["ramp_error"]
    for c in apexes(v):
        assert c["overshoot"] >= 0.10 * E45
        assert c["oscillations"] >= 2


def test_lq_simplified_removes_ramp_error_and_rounds_the_corner(m):
    # (41)-(43): the feedforward of future references removes the ramp error and rounds the
    # corner inside the apex, centred on it (the anticausal h1 filter leads by 1/(K Kp), the P
    # loop lags by the same). 20 %: the bound on the asymmetry; the hydraulics the
    # simplified model neglects skew it (Fig. 6), our choice of omega_h keeps that below 20 %.
    s = m["lq_simplified"]
    assert s["ramp_error"] < 0.01 * m["p"]["ramp_error"]
    for c in apexes(s):
        assert c["overshoot"] < 0.01 * E45
        assert abs(c["asymmetry"]) < 0.20
        assert c["deviation"] < E45  # rounded inside the P servo's lag


def test_lq_full_model_is_better_at_the_corner(m):
    # (47): the adjoint of the full closed loop makes the output the reference filtered by the
    # autocorrelation of the loop's impulse response - symmetric, and tighter at the corner
    # than with the simplified model ("significantly better at the corner points", §6).
    f, s = m["lq_full"], m["lq_simplified"]
    assert f["ramp_error"] < 0.01 * m["p"]["ramp_error"]
    for cf, cs in zip(apexes(f), apexes(s), strict=True):
        assert cf["overshoot"] < 0.01 * E45
        assert cf["deviation"] <= 0.90 * cs["deviation"]
        assert abs(cf["asymmetry"]) < 0.05  # symmetric up to the 100 Hz sampling


def test_valve_imperfection_deviates_for_positive_velocity_only(m):
    # Flow gain K(1+a) for v > 0 only: in steady state K(1+a)(Kp e + r'/K) = r' gives
    # e = -a r' / (K Kp (1+a)) on the rising ramps and e = 0 on the falling ones (Fig. 6's
    # "small steady-state deviation when r' > 0"). 3 %: encoder quantization as above.
    a = JOB.run_hardware(JOB.run("lq_simplified_valve"))["valve_asymmetry"]
    v = m["lq_simplified_valve"]
    assert v["ramp_error_pos_signed"] == pytest.approx(-a * RDOT / (KKP * (1 + a)), rel=0.03)
    assert v["ramp_error_neg"] < 0.01 * E45


def test_two_step_baseline_is_almost_the_same(m):
    # §7: "almost the same result as splining and ideal feedforward". The blend time
    # tb = 4/(K Kp) makes the blended path pass v/(K Kp) inside the apex, the continuous-time
    # rounding of the simplified LQ law; the sampled loops and the hydraulics move each by
    # O(K Kp T + 2 zeta K Kp / omega_h) = O(0.3), hence the 30 % band. No ramp error either.
    b, s = m["two_step"], m["lq_simplified"]
    assert b["ramp_error"] < 0.01 * m["p"]["ramp_error"]
    for cb, cs in zip(apexes(b), apexes(s), strict=True):
        assert cb["deviation"] == pytest.approx(cs["deviation"], rel=0.30)
        assert cb["overshoot"] < 0.01 * E45


def test_baseline_blend_is_the_parabolic_blend_of_the_waypoint_path():
    # The two-step's corner rounding, built generically by lqtrack.solution.baseline from the
    # saw-tooth, equals the polyline through the same waypoints blended by
    # lqtrack.model.references (an independent implementation of Paul/Craig blends), and
    # passes each apex at |dv| tb / 8.
    from lqtrack.model import references
    from lqtrack.run.pipeline import build_reference
    from lqtrack.solution.baseline import blend_corners

    saw = build_reference(JOB)
    tb = JOB.run("two_step").blend
    b = blend_corners(saw, tb)
    A = JOB.reference["amplitude"]
    pl = references.polyline([[0.0], [A], [-A], [A], [-A], [0.0]], RDOT, JOB.T,
                             t_start=JOB.reference["t_start"], t_end=JOB.reference["t_end"],
                             blend=tb)
    for name in ("r", "rdot", "rddot"):
        ours, theirs = getattr(b, name), getattr(pl, name)
        assert abs(ours - theirs).max() <= 1e-12 * max(1.0, abs(theirs).max())
    k = round(2.0 / JOB.T)  # the first apex
    assert b.r[k, 0] == pytest.approx(A - 2 * RDOT * tb / 8, rel=1e-12)
    assert tb == pytest.approx(4 / KKP, rel=1e-2)  # the documented "same corner time scale"


def test_full_state_lq_law_on_the_joint(tmp_path):
    # Law `lq` (13) on the same joint with every state fed back (the state estimator the paper
    # could not afford at 100 Hz): the discrete optimum with full preview maps r to y through
    # Q|G|^2 / (Q|G|^2 + P) on the unit circle, real and even, so the corner is rounded exactly
    # symmetrically (encoder quantization aside) and no ramp error is left.
    text = job_path("tr400").read_text().split("\n[[run]]")[0]
    text += '\n[weights]\nQ = 1e4\nP = 1.0\n[[run]]\nname = "lq"\nlaw = "lq"\n'
    text = text.replace("t_end = 10.0", "t_end = 11.0")
    path = tmp_path / "lq.toml"
    path.write_text(text)
    job = load_job(path)
    out = tmp_path / "out"
    logs = run(job, out, duration=10.0)  # 1 s short of the table end (h(t_f) = 0)
    (m,) = report(list(logs.values()), out, figures=False)["runs"].values()
    assert not m["faulted"]
    assert m["ramp_error"] < 0.01 * E45
    for c in apexes(m):
        assert abs(c["asymmetry"]) < 0.02
        assert c["overshoot"] < 0.01 * E45
