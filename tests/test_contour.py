"""Contour error (lqtrack.report.contour) against an independent point-to-segment distance
written here, on hand-made polyline, line-arc and CSV paths, and per-corner deviations
against closed forms (a fillet cut into a corner, an overshoot past a reversal)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from lqtrack.errors import InputError
from lqtrack.model import references
from lqtrack.report import contour


def seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Point-to-segment distance by the perpendicular foot: inside the segment the length of
    the component of p - a normal to it, else the distance to the nearer end."""
    a, b, p = (np.asarray(v, float) for v in (a, b, p))
    d = b - a
    L = math.sqrt(sum(x * x for x in d))
    u = d / L
    w = p - a
    along = sum(wi * ui for wi, ui in zip(w, u, strict=True))
    if along <= 0.0:
        return math.dist(p, a)
    if along >= L:
        return math.dist(p, b)
    normal = w - along * u
    return math.sqrt(sum(x * x for x in normal))


def poly_dist(p: np.ndarray, pts: np.ndarray) -> float:
    return min(seg_dist(p, pts[i], pts[i + 1]) for i in range(len(pts) - 1)
               if math.dist(pts[i], pts[i + 1]) > 0)


def test_polyline_reference_distance_matches_point_to_segment() -> None:
    W = np.array([[0.0, 0.0], [0.4, 0.0], [0.4, 0.3], [0.1, 0.5]])
    ref = references.polyline(W, 0.5, 0.01, t_start=0.2, dwell=0.3)
    path = contour.path_of(ref)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.2, 0.7, size=(400, 2))
    want = np.array([poly_dist(p, W) for p in pts])
    np.testing.assert_allclose(path.distance(pts), want, rtol=0, atol=1e-13)
    # every waypoint where the direction changes is a corner, with its turn
    turns = [c.turn for c in path.corners]
    d = np.diff(W, axis=0)
    d /= np.linalg.norm(d, axis=1)[:, None]
    want_turns = [math.degrees(math.acos(float(d[i] @ d[i + 1]))) for i in range(2)]
    np.testing.assert_allclose(turns, want_turns, rtol=0, atol=1e-9)
    np.testing.assert_allclose([c.point for c in path.corners], W[1:3], atol=0)


def test_corner_deviation_of_a_fillet_is_rho_times_one_minus_cos45() -> None:
    """An output rounding a 90 degree corner on a circular fillet of radius rho, tangent to
    both lines, is farthest from the path at the fillet's middle: rho (1 - 1/sqrt 2)."""
    W = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    path = contour.polyline_path(W)
    rho = 0.05
    c = np.array([1.0 - rho, rho])
    a = np.linspace(-math.pi / 2, 0.0, 2001)
    fillet = c + rho * np.stack([np.cos(a), np.sin(a)], -1)
    y = np.concatenate([np.stack([np.linspace(0, 1 - rho, 300), np.zeros(300)], -1), fillet,
                        np.stack([np.ones(300), np.linspace(rho, 1, 300)], -1)])
    res = contour.contour_error(path, y)
    want = rho * (1.0 - 1.0 / math.sqrt(2.0))
    assert len(res["corners"]) == 1
    cn = res["corners"][0]
    assert cn["turn"] == pytest.approx(90.0, abs=1e-9)
    assert cn["deviation"] == pytest.approx(want, rel=1e-6)
    assert res["max"] == pytest.approx(want, rel=1e-6)
    np.testing.assert_allclose(y[cn["k"]], c + rho * np.array([1, -1]) / math.sqrt(2), atol=1e-3)
    rms = math.sqrt(np.mean([poly_dist(p, W) ** 2 for p in y]))
    assert res["rms"] == pytest.approx(rms, rel=1e-12)


def test_overshoot_past_a_reversal_is_the_corner_deviation() -> None:
    W = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    path = contour.polyline_path(W)
    assert [round(c.turn, 9) for c in path.corners] == [180.0]
    delta = 0.013
    u = np.array([1.0, 1.0]) / math.sqrt(2)
    s = np.concatenate([np.linspace(0, math.sqrt(2) + delta, 500),
                        np.linspace(math.sqrt(2) + delta, 0, 500)])
    y = s[:, None] * u + 1e-4 * np.array([-u[1], u[0]])  # a constant 0.1 mm sideways offset
    res = contour.contour_error(path, y)
    assert res["corners"][0]["deviation"] == pytest.approx(math.hypot(delta, 1e-4), rel=1e-9)


def test_line_arc_reference_distance() -> None:
    ref = references.line_arc_path(R=0.3, speed=0.5, t_start=0.5, first=0.4, second=0.3,
                                   corner=math.radians(70), arc=math.radians(120), third=0.2)
    path = contour.path_of(ref)
    lines = [(np.array(s.start), np.array(s.end)) for s in ref.segments if s.kind == "line"]
    (arc,) = [s for s in ref.segments if s.kind == "arc"]
    ctr, R = np.array(arc.center), arc.radius
    a0 = math.atan2(arc.start[1] - ctr[1], arc.start[0] - ctr[0])

    def arc_dist(p: np.ndarray) -> float:
        # |p - q(theta)| minimised numerically over the sweep, in pieces of at most 45 degrees
        # (each holds at most one extremum, so the minimum is inside or at an end)
        def f(th: float) -> float:
            return math.dist(p, ctr + R * np.array([math.cos(a0 + th), math.sin(a0 + th)]))
        edges = np.linspace(0.0, arc.angle, 1 + math.ceil(abs(arc.angle) / (math.pi / 4)))
        best = min(f(e) for e in edges)
        for lo, hi in itertools.pairwise(edges):
            lo, hi = sorted((lo, hi))
            best = min(best, minimize_scalar(f, bounds=(lo, hi), method="bounded",
                                             options={"xatol": 1e-12}).fun)
        return best

    rng = np.random.default_rng(7)
    lo, hi = ref.r.min(axis=0) - 0.1, ref.r.max(axis=0) + 0.1
    pts = rng.uniform(lo, hi, size=(150, 2))
    want = [min(min(seg_dist(p, a, b) for a, b in lines), arc_dist(p)) for p in pts]
    np.testing.assert_allclose(path.distance(pts), want, rtol=0, atol=1e-10)
    # the sharp corner is a corner, the tangent line-arc joints are not
    assert [round(c.turn, 6) for c in path.corners] == [70.0]


def _write_csv(tmp_path, rows, header="t,x,y,z"):
    p = tmp_path / "path.csv"
    p.write_text("# hand-made path\n" + header + "\n"
                 + "\n".join(",".join(f"{v:.17g}" for v in r) for r in rows) + "\n")
    return p


def test_csv_path_points_joined_as_polyline_with_threshold_corners(tmp_path) -> None:
    # 3 axes; irregular times; a dwell (repeated point), a 5 degree kink (no corner at the
    # default 10 degree threshold) and a 60 degree turn (a corner)
    k5, k60 = math.radians(5), math.radians(60)
    P = [np.zeros(3), np.array([0.3, 0.0, 0.0])]
    P.append(P[-1] + 0.25 * np.array([math.cos(k5), math.sin(k5), 0.0]))
    P.append(P[-1])  # dwell
    P.append(P[-1] + 0.2 * np.array([math.cos(k5 + k60), math.sin(k5 + k60), 0.0]))
    P.append(P[-1] + np.array([0.0, 0.0, 0.15]))  # a 90 degree turn out of the plane
    P = np.array(P)
    times = [0.0, 0.73, 1.31, 1.9, 2.47, 3.05]
    csv = _write_csv(tmp_path, [[t, *p] for t, p in zip(times, P, strict=True)])
    ref = references.from_csv(csv, 0.01)
    pts_csv = references.read_csv_points(csv)[:, 1:]
    np.testing.assert_array_equal(pts_csv, P)
    path = contour.path_of(ref, points=pts_csv)
    np.testing.assert_allclose([c.turn for c in path.corners], [60.0, 90.0], atol=1e-9)
    np.testing.assert_allclose(path.corners[0].point, P[2], atol=0)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.1, 0.6, size=(300, 3))
    want = [poly_dist(p, P) for p in pts]
    np.testing.assert_allclose(path.distance(pts), want, rtol=0, atol=1e-13)
    # a lower threshold finds the kink too
    low = contour.path_of(ref, points=pts_csv, threshold_deg=2.0)
    np.testing.assert_allclose([c.turn for c in low.corners], [5.0, 60.0, 90.0], atol=1e-9)
    # per-corner deviation: an output offset by a known vector near the 60 degree corner only
    y = ref.r.reshape(ref.N, 3).copy()
    k = int(np.argmin(np.linalg.norm(y - P[2], axis=1)))
    y[k] += np.array([0.0, 0.0, 0.004])  # 4 mm out of the path plane, at the corner
    res = contour.contour_error(path, y)
    assert res["corners"][0]["deviation"] == pytest.approx(poly_dist(y[k], P), abs=1e-12)
    assert res["corners"][0]["k"] == k
    assert res["max"] == pytest.approx(max(poly_dist(p, P) for p in y), abs=1e-12)


def test_corner_windows_do_not_overlap_and_window_caps_them() -> None:
    W = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.2], [2.0, 0.2]])
    path = contour.polyline_path(W)
    # a sample 0.05 off the path half-way along the short middle piece, in both windows' reach
    y = np.array([[1.05, 0.1]])
    res = contour.contour_error(path, y)
    hits = [c["k"] for c in res["corners"]]
    assert hits.count(0) == 1  # it belongs to exactly one corner
    capped = contour.contour_error(path, y, window=0.05)
    assert [c["deviation"] for c in capped["corners"]] == [None, None]


def test_bad_paths_are_refused() -> None:
    with pytest.raises(InputError, match="no length"):
        contour.polyline_path([[1.0, 2.0], [1.0, 2.0]])
    with pytest.raises(InputError, match="corner threshold"):
        contour.polyline_path([[0.0, 0.0], [1.0, 0.0]], threshold_deg=180.0)
    with pytest.raises(InputError, match=r"\(M, 2\)"):
        contour.polyline_path([[0.0, 0.0], [1.0, 0.0]]).distance(np.zeros((3, 3)))


def _sampled_polyline(W: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` of arc length along the polyline W and its end, written here
    independently of lqtrack: the corners of W fall between samples unless a multiple of step
    hits them."""
    seg = np.diff(W, axis=0)
    L = np.linalg.norm(seg, axis=1)
    s0 = np.concatenate([[0.0], np.cumsum(L)])
    s = np.arange(0.0, s0[-1], step)
    i = np.minimum(np.searchsorted(s0, s, side="right") - 1, len(L) - 1)
    return np.vstack([W[i] + ((s - s0[i]) / L[i])[:, None] * seg[i], W[-1]])


@pytest.mark.parametrize("J", [2, 3])
def test_a_corner_between_two_samples_is_one_corner_at_its_point(J) -> None:
    W = np.array([[0.0, 0.0, 0.0], [0.1234, 0.0, 0.0], [0.1234, 0.0877, 0.0],
                  [0.05, 0.15, 0.0311], [0.2, 0.21, 0.0311]])[:, :J]
    step = 0.00713  # no corner's arc length is a multiple of it
    P = _sampled_polyline(W, step)
    raw = contour.polyline_path(P)  # the plain polyline counts each such corner twice
    assert len(raw.corners) > len(W) - 2
    path = contour.sampled_path(P)
    assert len(path.corners) == len(W) - 2
    for c, w in zip(path.corners, W[1:-1], strict=True):
        np.testing.assert_allclose(c.point, w, rtol=0, atol=1e-12)
    d_in, d_out = np.diff(W, axis=0)[:-1], np.diff(W, axis=0)[1:]
    cos = np.sum(d_in * d_out, 1) / np.linalg.norm(d_in, axis=1) / np.linalg.norm(d_out, axis=1)
    np.testing.assert_allclose([c.turn for c in path.corners], np.degrees(np.arccos(cos)),
                               atol=1e-7)
    # the points between the samples on W's lines are on the path: distance to W is the truth
    rng = np.random.default_rng(5)
    pts = rng.uniform(-0.05, 0.25, size=(200, J))
    np.testing.assert_allclose(path.distance(pts), [poly_dist(p, W) for p in pts],
                               rtol=0, atol=1e-12)


def test_a_log_read_alone_counts_each_corner_once() -> None:
    from lqtrack.report import rawlog

    W = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
    r = _sampled_polyline(W, 0.0017)
    n = len(r)
    log = {"t": np.arange(n) * 0.01, "tick": np.arange(n), "fault_code": np.zeros(n),
           "reaction": np.zeros(n), "r0": r[:, 0], "r1": r[:, 1],
           "ytrue0": r[:, 0] + 1e-4, "ytrue1": r[:, 1], "u0": np.zeros(n), "u1": np.zeros(n)}
    m = rawlog.raw_metrics(Path("x.log.csv"), log)
    corners = m["contour_error"]["corners"]
    np.testing.assert_allclose([c["point"] for c in corners], W[1:-1], atol=1e-12)
    np.testing.assert_allclose([c["turn"] for c in corners], [90.0, 90.0], atol=1e-9)


def test_the_vectorised_projection_is_the_piece_by_piece_one():
    """GeometricPath.project takes all lines at once (a sampled path has one per sample) and
    the arcs one by one: the distance and arc length of the nearest point are those of the
    plain loop over the pieces, the first piece winning a tie."""
    rng = np.random.default_rng(11)
    W = np.cumsum(rng.normal(size=(300, 2)), axis=0)
    W[120] = W[119]  # a dwell: dropped
    arc = contour.Piece("arc", W[-1], W[-1] + np.array([2.0, 0.0]), W[-1] + np.array([1.0, 0.0]),
                        1.0, -np.pi)
    lines = [contour.Piece("line", W[i], W[i + 1]) for i in range(len(W) - 1)]
    tail = contour.Piece("line", arc.end, arc.end + np.array([0.0, 3.0]))
    path = contour.pieces_path([*lines, arc, tail], 10.0)
    pts = np.concatenate([rng.normal(size=(2000, 2)) * 8.0 + W.mean(axis=0), W[::7], [arc.end]])
    best, along = np.full(len(pts), np.inf), np.zeros(len(pts))
    for piece, s0 in zip(path.pieces, path.s0, strict=True):
        d, a = piece.project(pts)
        better = d < best
        best, along = np.where(better, d, best), np.where(better, s0 + a, along)
    got_d, got_s = path.project(pts)
    np.testing.assert_allclose(got_d, best, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_s, along, rtol=0, atol=1e-9)
