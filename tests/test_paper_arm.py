"""Paper §5: computed torque in task space on the 2-link arm, run on the compiled
`lqtrack-controller` (shipped job examples/arm.toml).

The independent yardstick is the closed form of the infinite-horizon LQ tracking optimum with
full preview: for the double integrator (33) and cost q e^2 + p u^2 the optimal output is the
reference filtered by K(w) = q / (q + p w^4) (pointwise minimum of q|R - Y|^2 + p|w^2 Y|^2),
computed here by FFT, independently of lqtrack's Riccati/adjoint solver.
"""

from pathlib import Path

import numpy as np
import pytest

from lqtrack.demo import job_path
from lqtrack.job.jobs import load_job
from lqtrack.report.summary import motion_start, report
from lqtrack.run.pipeline import build_reference, run
from lqtrack.run.runner import read_log
from lqtrack.tables import read_tables

JOB = load_job(job_path("arm"))
REF = build_reference(JOB)
Q, P = JOB.weights["Q"], JOB.weights["P"]
OMEGA = (Q / P) ** 0.25  # 10 rad/s


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out: Path = tmp_path_factory.mktemp("arm")
    logs = run(JOB, out)
    doc = report(list(logs.values()), out, figures=False)
    return {name: {"log": read_log(path), "m": doc["runs"][f"arm/{name}"],
                   "tables": read_tables(out / f"arm-{name}.lqt")}
            for name, path in logs.items()}


def ideal(r: np.ndarray, T: float, deriv: int = 0) -> np.ndarray:
    """The full-preview LQ optimum K(w) r (or its `deriv`-th derivative), by FFT; the reference
    is at rest at both ends, so padding with its end values makes the FFT's wrap harmless."""
    pad = 4000
    rp = np.vstack([np.repeat(r[:1], pad, 0), r, np.repeat(r[-1:], pad, 0)]) - r[0]
    w = 2 * np.pi * np.fft.rfftfreq(len(rp), T)
    H = Q / (Q + P * w**4) * (1j * w) ** deriv
    y = np.fft.irfft(np.fft.rfft(rp, axis=0) * H[:, None], n=len(rp), axis=0)
    return y[pad:pad + len(r)] + (r[0] if deriv == 0 else 0.0)


def windows():
    """Sample masks: away (> 0.5 s) from the start, corner and stop; and the tangent joints."""
    t = REF.t
    events = np.array([motion_start(REF), *REF.corners])
    joints = np.array([s.t_start for s in REF.segments if s.kind == "arc"]
                      + [s.t_end for s in REF.segments if s.kind == "arc"])
    far = np.abs(t[:, None] - events).min(axis=1) > 0.5
    near_joint = np.abs(t[:, None] - joints).min(axis=1) <= 0.5
    return t, far, near_joint


def test_gains_give_10_rad_s(runs):
    # §4: t_f -> inf gives g1 = -sqrt(q/p) = -100, g2 = -sqrt(2 sqrt(q/p)); the closed loop
    # s^2 - g2 s - g1 has both poles on the circle |s| = (q/p)^(1/4) = 10 rad/s.
    G = runs["lq"]["tables"].G
    assert G.shape == (1, 2, 1, 2)
    for j in range(2):
        g1, g2 = G[0, j, 0]
        assert g1 == pytest.approx(-np.sqrt(Q / P), rel=1e-12)
        assert g2 == pytest.approx(-np.sqrt(2 * np.sqrt(Q / P)), rel=1e-12)
        poles = np.roots([1.0, -g2, -g1])
        np.testing.assert_allclose(np.abs(poles), OMEGA, rtol=1e-12)
    assert OMEGA == pytest.approx(10.0, rel=1e-15)


def test_arm_starts_at_rest_on_the_path(runs):
    log = runs["lq"]["log"]
    np.testing.assert_allclose([log["ytrue0"][0], log["ytrue1"][0]], REF.r[0], atol=1e-9)
    assert not runs["lq"]["m"]["faulted"]


def test_feedforward_moves_before_the_reference_does(runs):
    # Fig. 3: u accelerates the arm before t = 1.0 s, from future references only. The size is
    # that of the full-preview optimum's acceleration before 1 s; 10 %: the 100 Hz sampling,
    # of relative order omega T = 0.1.
    log = runs["lq"]["log"]
    t = log["t"]
    u = np.c_[log["u0"], log["u1"]]
    before = t < motion_start(REF) - 1e-9
    ideal_acc = ideal(np.asarray(REF.r), REF.T, deriv=2)[: len(t)]
    peak = np.linalg.norm(u[before], axis=1).max()
    peak_ideal = np.linalg.norm(ideal_acc[before], axis=1).max()
    assert peak == pytest.approx(peak_ideal, rel=0.10)
    assert peak > 1.0  # m/s^2: clearly non-zero (the arc itself needs v^2/R = 2 m/s^2)


@pytest.mark.parametrize("name", ["lq", "two_step"])
def test_contour_error_on_lines_and_arc(runs, name):
    # Issue 6: < 1 mm on the lines, < 2 mm on the arc, more than 0.5 s from the start, the
    # corner and the stop - and, for the LQ law, from the tangent joints as well: there the
    # curvature jumps, and the optimum itself leaves the path by 3 mm (closed form in
    # test_tangent_joint_error_is_the_closed_form), so no run of this law meets 1 mm there.
    log = runs[name]["log"]
    y = np.c_[log["ytrue0"], log["ytrue1"]]
    N = len(y)
    c = REF.path_distance(y)
    t, far, near_joint = windows()
    ok = far[:N] & (~near_joint[:N] if name == "lq" else True)
    checked = {"line": 0, "arc": 0}
    for seg in REF.segments:
        sel = ok & (t[:N] >= seg.t_start) & (t[:N] < seg.t_end)
        if seg.kind in checked and sel.any():
            assert c[sel].max() < (1e-3 if seg.kind == "line" else 2e-3), (seg, c[sel].max())
            checked[seg.kind] += int(sel.sum())
    # the first line (0.3 s of it) and the arc's middle for LQ; every segment for the baseline
    assert checked["line"] >= 25 and checked["arc"] >= 50


def test_tangent_joints_are_as_smooth_as_the_optimum(runs):
    # §7: "the transitions between the straight line and the circular arc were smooth and
    # accurate": near each tangent joint the run stays within the full-preview optimum's contour
    # error (+10 %, the sampling as above). That optimum is > 1 mm there, which is why the
    # previous test leaves the joints out of its 1 mm / 2 mm bounds.
    log = runs["lq"]["log"]
    y = np.c_[log["ytrue0"], log["ytrue1"]]
    N = len(y)
    c = REF.path_distance(y)
    c_opt = REF.path_distance(ideal(np.asarray(REF.r), REF.T)[:N])
    _, far, near_joint = windows()
    sel = far[:N] & near_joint[:N]
    assert sel.sum() > 50
    assert c[sel].max() <= 1.10 * c_opt[sel].max()
    assert c_opt[sel].max() > 1e-3


def test_tangent_joint_error_is_the_closed_form(runs):
    # Why the 1 mm bound cannot hold at a tangent joint, by hand: the optimum's error obeys
    # e'''' + omega^4 e = r'''' (from K(w) above), so e = f * r'''' with the Green's function
    # f(t) = exp(-u) (cos u + sin u) / (2 sqrt(2) omega^3), u = omega |t| / sqrt(2). Where the arc
    # ends, r'' steps from a = v^2/R along the normal n to 0 (r'''' holds -a n delta' there), and
    # on the arc r''''.n = -a w_c^2 cos(w_c tau), w_c = v/R. On the line after the arc the
    # distance to the path is the normal error, at time t after the joint:
    #   e_n(t) = -a f'(t) - a w_c^2 int_0^L f(t + tau) cos(w_c tau) dtau  (tau: time before it)
    # whose first term alone peaks at a exp(-pi/4) / (2 sqrt(2) omega^2) = 3.2 mm, t = 0.11 s.
    # The run must match max |e_n| within 10 % (the 100 Hz sampling, omega T, as above).
    from scipy.integrate import quad

    v, R = JOB.reference["speed"], JOB.reference["R"]
    a, wc = v**2 / R, v / R
    arc = next(s for s in REF.segments if s.kind == "arc")
    L = arc.t_end - arc.t_start

    def f(t):
        u = OMEGA * abs(t) / np.sqrt(2)
        return np.exp(-u) * (np.cos(u) + np.sin(u)) / (2 * np.sqrt(2) * OMEGA**3)

    def e_n(t):
        u = OMEGA * t / np.sqrt(2)
        df = -np.exp(-u) * np.sin(u) / (2 * OMEGA**2)
        return -a * df - a * wc**2 * quad(lambda tau: f(t + tau) * np.cos(wc * tau), 0, L)[0]

    closed = np.abs([e_n(t) for t in np.linspace(0.0, 0.5, 501)]).max()
    assert a * np.exp(-np.pi / 4) / (2 * np.sqrt(2) * OMEGA**2) == pytest.approx(3.224e-3, rel=1e-3)
    assert closed > 1e-3

    log = runs["lq"]["log"]
    y = np.c_[log["ytrue0"], log["ytrue1"]]
    t = REF.t[: len(y)]
    after = (t >= arc.t_end) & (t <= arc.t_end + 0.5)
    assert REF.path_distance(y)[after].max() == pytest.approx(closed, rel=0.10)


def test_lq_tracks_the_optimum(runs):
    # The whole run against the closed-form optimum, until the tables' horizon nears (h(t_f) = 0
    # with s = 0 pulls the end, so the job runs 1 s short of it). Tolerance: the 100 Hz
    # implementation (ZOH of u, sampled feedback) differs from the continuous optimum by
    # O(omega T / 2) relative to the largest error of the optimum (at the sharp corner).
    log = runs["lq"]["log"]
    y = np.c_[log["ytrue0"], log["ytrue1"]]
    r = np.asarray(REF.r)[: len(y)]
    y_opt = ideal(np.asarray(REF.r), REF.T)[: len(y)]
    tol = 0.5 * OMEGA * REF.T * np.linalg.norm(r - y_opt, axis=1).max()
    assert np.linalg.norm(y - y_opt, axis=1).max() < tol


def test_sharp_corner_lq_versus_two_step(runs):
    # §7 in numbers at the sharp corner. Two-step: the arm follows the blended path (exact
    # acceleration feedforward), which passes the corner at |v2 - v1| tb / 8 (parabolic blend);
    # LQ: the deviation of the full-preview optimum. 10 %: omega T as above.
    tc = REF.corners[1]
    lq = {c["t"]: c for c in runs["lq"]["m"]["corners"]}[tc]
    ts = {c["t"]: c for c in runs["two_step"]["m"]["corners"]}[tc]
    v1 = np.asarray(REF.rdot)[round(tc / REF.T) - 2]
    v2 = np.asarray(REF.rdot)[round(tc / REF.T) + 2]
    tb = JOB.run("two_step").blend
    assert ts["deviation"] == pytest.approx(np.linalg.norm(v2 - v1) * tb / 8, rel=0.10)
    t = REF.t
    r = np.asarray(REF.r)
    w = (t >= tc - 0.65) & (t <= tc + 0.4)  # the metric's corner window (half-way to the
    # start, and to the end of the segment after the corner)
    dev_opt = np.linalg.norm(r[w] - ideal(r, REF.T)[w], axis=1).max()
    assert lq["deviation"] == pytest.approx(dev_opt, rel=0.10)
    assert not runs["two_step"]["m"]["faulted"]


def test_baseline_blend_on_the_line_arc_path():
    # The blended path: continuous velocity, the parabola's constant acceleration dv/tb at the
    # corner, the centripetal v^2/R on the arc, nothing elsewhere.
    from lqtrack.solution.baseline import blend_corners

    tb = JOB.run("two_step").blend
    b = blend_corners(REF, tb)
    v = JOB.reference["speed"]
    R = JOB.reference["R"]
    dv = np.diff(np.asarray(b.r), axis=0) / REF.T
    assert np.abs(np.diff(dv, axis=0)).max() < 4 * v / R * v * REF.T  # no velocity jumps
    acc = np.linalg.norm(np.asarray(b.rddot), axis=1)
    t = REF.t
    arc = next(s for s in REF.segments if s.kind == "arc")
    on_arc = (t >= arc.t_start) & (t < arc.t_end - 1e-9)
    np.testing.assert_allclose(acc[on_arc], v**2 / R, rtol=1e-9)
    tc = REF.corners[1]
    at_corner = np.abs(t - tc) < tb / 2 - 1e-9
    np.testing.assert_allclose(acc[at_corner], np.sqrt(2) * v / tb, rtol=1e-9)  # 90° turn
    lines = ~on_arc & (np.abs(t[:, None] - np.array([1.0, tc, REF.corners[2]])).min(axis=1)
                       > tb / 2 + 1e-9)
    assert acc[lines].max() == 0.0
