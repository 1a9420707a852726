"""The metrics on synthetic signals whose answers are known in closed form."""

import numpy as np
import pytest

from lqtrack.report import metrics

T = 0.01
A, V = 0.5, 0.5  # apex and ramp speed of the test triangle
TC = 2.0  # apex time: r rises from 1.0 s to 2.0 s, falls until 3.0 s


def triangle(t: np.ndarray, delay: float = 0.0) -> np.ndarray:
    s = t - delay
    return np.where(s < 1.0, 0.0, np.where(s < TC, V * (s - 1.0), A - V * (s - TC)))


SEGS = [("dwell", 0.0, 1.0), ("line", 1.0, TC), ("line", TC, 3.0)]
t = np.arange(301) * T  # 0 .. 3.0 s


def test_ramp_error_of_pure_lag_is_v_times_delay():
    # y(t) = r(t - delta): on a ramp e = v*delta exactly, the steady error of (45) with
    # K*Kp = 1/delta; the window (central half) lies > delta from every corner.
    delta = 0.05
    ramps = metrics.ramp_errors(t, triangle(t), triangle(t, delta), SEGS)
    assert [m["kind"] for m in ramps] == ["line", "line"]
    assert ramps[0]["error"][0] == pytest.approx(V * delta, rel=1e-12)
    assert ramps[1]["error"][0] == pytest.approx(-V * delta, rel=1e-12)
    assert ramps[0]["slope"][0] == pytest.approx(V, rel=1e-12)
    s = metrics.summarize_ramps(ramps)
    assert s["ramp_error"] == pytest.approx(V * delta, rel=1e-12)
    assert s["ramp_error_pos_signed"] == pytest.approx(V * delta, rel=1e-12)
    assert s["ramp_error_neg_signed"] == pytest.approx(-V * delta, rel=1e-12)


def test_pure_lag_is_cut_late_without_overshoot():
    # Delay: before the apex d = e - e_ss = 0 exactly, after it d = 2v(delta - s) on [0, delta]:
    # asymmetry +1; y reaches the apex value exactly at tc + delta and never exceeds it.
    delta = 0.05
    (c,) = metrics.corner_metrics(t, triangle(t), triangle(t, delta), [TC], SEGS[1:])
    assert c["asymmetry"] == pytest.approx(1.0, abs=1e-12)
    assert c["overshoot"] == pytest.approx(0.0, abs=1e-12)
    assert c["deviation"] == pytest.approx(V * delta, rel=1e-9)
    assert c["turn"] == pytest.approx(180.0, abs=1e-6)


def test_symmetric_rounding_has_zero_asymmetry():
    # e = c exp(-a |t - tc|): symmetric about the apex, inside the corner (y below r).
    a, c0 = 20.0, 0.02
    r = triangle(t)
    y = r - c0 * np.exp(-a * np.abs(t - TC))
    (c,) = metrics.corner_metrics(t, r, y, [TC], SEGS[1:], max_window=0.5)
    # The exponential tails at the window ends (e^-10 of the peak) are not in e_ss, which is
    # taken over the segments' central halves where e < c0 e^-5 = 1.3e-4: |asym| ~ 1e-2 bound.
    assert abs(c["asymmetry"]) < 2e-2
    assert c["deviation"] == pytest.approx(c0, rel=1e-12)
    assert c["overshoot"] == 0.0
    assert c["oscillations"] == 0


def test_overshoot_beyond_apex():
    # After the apex y = A + beta s exp(-s/tau) (s = t - tc): max beyond the apex beta*tau/e,
    # attained at s = tau, a sample instant.
    beta, tau = 0.3, 0.05
    r = triangle(t)
    s = t - TC
    y = np.where(s < 0, r, A + beta * np.clip(s, 0, None) * np.exp(-np.clip(s, 0, None) / tau))
    (c,) = metrics.corner_metrics(t, r, y, [TC], SEGS[1:])
    assert c["overshoot"] == pytest.approx(beta * tau / np.e, rel=1e-12)


def test_oscillation_count_of_a_sine():
    # sin over 3.25 periods swings through +-1 seven times: six counted sign changes; the
    # threshold (5% of the peak) rejects none of them, and noise below it adds none.
    s = np.linspace(0.0, 3.25, 3251)
    d = np.sin(2 * np.pi * s)
    assert metrics.count_oscillations(d, 0.05) == 6
    rng = np.random.default_rng(1)
    assert metrics.count_oscillations(0.04 * rng.uniform(-1, 1, 1000), 0.05) == 0


def test_error_stats_closed_form():
    # u = sin(w t): peak 1 at a sample; peak finite-difference rate 2 sin(w T/2)/T, attained at
    # the zero crossings (sample pairs straddling them symmetrically).
    w = np.pi / 2  # period 4 s
    tt = np.arange(401) * T
    u = np.sin(w * tt + w * T / 2)  # peak and zero crossings midway between samples
    st = metrics.error_stats(tt, np.full_like(tt, 0.3), np.full_like(tt, 0.1), u)
    assert st["rms_error"] == pytest.approx(0.2, rel=1e-12)
    assert st["max_error"] == pytest.approx(0.2, rel=1e-12)
    assert st["peak_du_dt"] == pytest.approx(2 * np.sin(w * T / 2) / T, rel=1e-12)
    assert st["peak_u"] <= 1.0 and st["peak_u"] == pytest.approx(np.cos(w * T / 2), rel=1e-12)


def test_task_space_corner_overshoot_along_incoming_direction():
    # 90 degree corner at (1, 0): along +x, then +y. The output runs b past the corner in x
    # then comes back; the reference itself never goes past x = 1.
    b = 0.004
    tt = np.arange(201) * T
    tc = 1.0
    r = np.where(tt[:, None] < tc, np.c_[tt, 0 * tt], np.c_[np.ones_like(tt), tt - tc])
    y = r.copy()
    s = tt - tc
    bump = b * np.sin(np.pi * np.clip(s, 0, 0.2) / 0.2)  # peak b at s = 0.1
    y[:, 0] += np.where(s > 0, bump, 0.0)
    (c,) = metrics.corner_metrics(tt, r, y, [tc], [("line", 0, tc), ("line", tc, 2.0)])
    assert c["overshoot"] == pytest.approx(b, rel=1e-12)
    assert c["turn"] == pytest.approx(90.0, abs=1e-6)


def test_contour_metrics_on_a_circle():
    # Output on a circle of radius R + delta around the path's circle of radius R: contour
    # error delta everywhere; interior excludes samples within 0.5 s of corner and start.
    R, delta = 0.5, 0.001
    tt = np.arange(0, 4.0, T)
    th = tt
    y = (R + delta) * np.c_[np.cos(th), np.sin(th)]

    def dist(p):
        return np.abs(np.linalg.norm(p, axis=1) - R)

    out = metrics.contour_metrics(tt, y, dist, [("arc", 0.0, 2.0), ("arc", 2.0, 4.0)], [2.0],
                                  t_motion=0.0)
    assert [m["max"] for m in out] == pytest.approx([delta, delta], rel=1e-9)
    assert out[0]["interior_samples"] == int(np.sum((tt > 0.5) & (tt < 1.5)))
