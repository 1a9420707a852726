"""Contour error: the distance from an output trajectory to the geometric path of a reference,
Euclidean over the task-space axes, and the deviation at each corner of the path.

Pure functions of the geometry and the output samples (no time): a path is built once
(:func:`path_of`, :func:`polyline_path`, :func:`sampled_path`, :func:`pieces_path`) and
measured against any output (:func:`contour_error`). docs/method.md ("Contour error") states
the definitions:

* the path is the un-blended geometry: the lines and arcs of a polyline or line-arc reference,
  the points of a CSV reference joined by straight lines; the samples of a reference known
  only by its samples (a log read alone) joined the same way, with each corner that falls
  between two samples put back at the meeting point of the lines before and after it;
* the contour error of an output sample y_k is min over the path of |y_k - p| (the dwells add
  nothing: their point is on the path already);
* a corner is a junction where the direction of travel turns by more than a threshold (for a
  CSV path `threshold_deg`, 10 degrees by default; for polyline and line-arc paths every
  change of direction, the tangent line-arc joints are not corners);
* each sample is attributed to the point of the path nearest to it, at arc length s_k; the
  deviation of a corner at arc length s_c is the largest contour error of the samples with
  |s_k - s_c| <= w_c, w_c = half the path length to the neighbouring corner or path end on
  each side (capped by `window` when given), so that no two corners share a sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lqtrack.errors import InputError

CSV_CORNER_DEG = 10.0  # default turn above which a CSV vertex is a corner
_STRAIGHT_DEG = 1e-6   # a polyline or line-arc junction turning less than this is no corner


@dataclass(frozen=True)
class Piece:
    """A line from `start` to `end`, or an arc of `radius` about `center` sweeping the signed
    `angle` [rad] (counter-clockwise > 0, planar) from `start` to `end`."""

    kind: str
    start: np.ndarray
    end: np.ndarray
    center: np.ndarray | None = None
    radius: float = 0.0
    angle: float = 0.0

    @property
    def length(self) -> float:
        if self.kind == "arc":
            return abs(self.angle) * self.radius
        return float(np.linalg.norm(self.end - self.start))

    def direction(self, at_end: bool) -> np.ndarray:
        """Unit direction of travel at the start (or the end) of the piece."""
        if self.kind == "arc":
            p = self.end if at_end else self.start
            rel = p - self.center
            tang = math.copysign(1.0, self.angle) * np.array([-rel[1], rel[0]])
            return tang / np.linalg.norm(tang)
        d = self.end - self.start
        return d / np.linalg.norm(d)

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (M,) of points (M, J) to the piece and the arc length (M,) from the piece's
        start to the nearest point on it."""
        if self.kind == "arc":
            rel = pts - self.center
            a0 = math.atan2(self.start[1] - self.center[1], self.start[0] - self.center[0])
            phi = np.arctan2(rel[:, 1], rel[:, 0]) - a0
            # angle from the start in the sweep direction, in [0, 2 pi)
            phi = np.mod(phi * math.copysign(1.0, self.angle), 2.0 * math.pi)
            on = phi <= abs(self.angle)
            radial = np.abs(np.hypot(rel[:, 0], rel[:, 1]) - self.radius)
            d0 = np.linalg.norm(pts - self.start, axis=1)
            d1 = np.linalg.norm(pts - self.end, axis=1)
            dist = np.where(on, radial, np.minimum(d0, d1))
            along = np.where(on, phi * self.radius, np.where(d0 <= d1, 0.0, self.length))
            return dist, along
        ab = self.end - self.start
        L2 = float(ab @ ab)
        s = np.clip((pts - self.start) @ ab / L2, 0.0, 1.0)
        dist = np.linalg.norm(pts - (self.start + s[:, None] * ab), axis=1)
        return dist, s * math.sqrt(L2)


@dataclass(frozen=True)
class Corner:
    """A corner of a path: its point, arc length s from the path start, turn [deg], and the
    unit directions of travel into and out of it."""

    point: np.ndarray
    s: float
    turn: float
    d_in: np.ndarray
    d_out: np.ndarray


@dataclass(frozen=True)
class GeometricPath:
    """Pieces joined end to end (arc lengths s0 of their starts) and the corners among their
    junctions."""

    pieces: tuple[Piece, ...]
    s0: np.ndarray
    corners: tuple[Corner, ...]
    threshold_deg: float = _STRAIGHT_DEG  # the turn above which a junction is a corner

    @property
    def J(self) -> int:
        return int(self.pieces[0].start.shape[0])

    @property
    def length(self) -> float:
        return float(self.s0[-1] + self.pieces[-1].length)

    def project(self, points: Any) -> tuple[np.ndarray, np.ndarray]:
        """Distance (M,) of points (M, J) to the path, and the arc length of the nearest path
        point (the first piece wins a tie)."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if pts.ndim != 2 or pts.shape[1] != self.J:
            raise InputError(f"contour: points must be (M, {self.J}), got {pts.shape}")
        best = np.full(pts.shape[0], np.inf)
        along = np.zeros(pts.shape[0])
        for piece, s0 in zip(self.pieces, self.s0, strict=True):
            d, a = piece.project(pts)
            better = d < best
            best = np.where(better, d, best)
            along = np.where(better, s0 + a, along)
        return best, along

    def distance(self, points: Any) -> np.ndarray:
        """The contour error of each point: its distance (M,) to the path."""
        return self.project(points)[0]


def _turn_deg(d1: np.ndarray, d2: np.ndarray) -> float:
    """Angle between unit directions; 2 atan2(|d1 - d2|, |d1 + d2|) stays exact near 0 and 180
    degrees, where arccos of the dot product loses half the digits."""
    return float(np.degrees(2.0 * math.atan2(np.linalg.norm(d1 - d2), np.linalg.norm(d1 + d2))))


def pieces_path(pieces: Sequence[Piece], threshold_deg: float = _STRAIGHT_DEG) -> GeometricPath:
    """A path from pieces joined end to end; corners where the direction turns by more than
    `threshold_deg`."""
    pieces = tuple(p for p in pieces if p.length > 0.0)
    if not pieces:
        raise InputError("contour: the path has no length (every point is the same)")
    lengths = np.array([p.length for p in pieces])
    s0 = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    corners = []
    for i in range(1, len(pieces)):
        d_in, d_out = pieces[i - 1].direction(True), pieces[i].direction(False)
        turn = _turn_deg(d_in, d_out)
        if turn > threshold_deg:
            corners.append(Corner(pieces[i].start.copy(), float(s0[i]), turn, d_in, d_out))
    return GeometricPath(pieces, s0, tuple(corners), float(threshold_deg))


def _distinct(P: np.ndarray) -> np.ndarray:
    """The points with repeats (a dwell) dropped."""
    scale = max(1.0, float(np.abs(P).max()))
    return P[np.concatenate([[True], np.linalg.norm(np.diff(P, axis=0), axis=1)
                             > 1e-12 * scale])]


def polyline_path(points: Any, threshold_deg: float = CSV_CORNER_DEG) -> GeometricPath:
    """The points (W, J) joined by straight lines, repeated points (a dwell) dropped; a vertex
    is a corner where the direction turns by more than `threshold_deg` degrees."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim == 1:
        P = P[:, None]
    if P.ndim != 2 or P.shape[0] < 2 or not np.all(np.isfinite(P)):
        raise InputError(f"contour: path points must be finite (W >= 2, J), got {P.shape}")
    if not 0.0 <= threshold_deg < 180.0:
        raise InputError(f"contour: corner threshold must be in [0, 180) degrees, got "
                         f"{threshold_deg!r}")
    P = _distinct(P)
    return pieces_path([Piece("line", P[i], P[i + 1]) for i in range(len(P) - 1)],
                       threshold_deg)


def _line_meet(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray,
               tol: float) -> np.ndarray | None:
    """The point where the lines p1 + a d1 and p2 + b d2 (unit d) meet, or None where they are
    parallel or pass more than `tol` apart (the closest points of the two lines)."""
    c = float(d1 @ d2)
    if 1.0 - c * c < 1e-12:
        return None
    w = p1 - p2
    a = (c * float(d2 @ w) - float(d1 @ w)) / (1.0 - c * c)
    b = (float(d2 @ w) - c * float(d1 @ w)) / (1.0 - c * c)
    x1, x2 = p1 + a * d1, p2 + b * d2
    return 0.5 * (x1 + x2) if np.linalg.norm(x1 - x2) <= tol else None


def sampled_path(points: Any, threshold_deg: float = CSV_CORNER_DEG) -> GeometricPath:
    """The path of a sampled reference (a log's r, a table's samples): the polyline through the
    samples, with every corner that falls between two samples restored.

    Such a corner shows as two junctions, each turning by part of the corner, joined by one
    chord shorter than the sample steps beside it; the lines through those steps meet at the
    real corner, which replaces the chord, so the corner is one corner at its true point."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim == 1:
        P = P[:, None]
    if P.ndim != 2 or P.shape[0] < 4 or not np.all(np.isfinite(P)):
        return polyline_path(P, threshold_deg)
    scale = max(1.0, float(np.abs(P).max()))
    P = _distinct(P)
    steps = np.diff(P, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    dirs = steps / lengths[:, None]
    out, i = [P[0]], 1
    while i < len(P) - 1:
        # step i, from sample i to i + 1, is a chord when it is shorter than both steps beside
        # it (a cut corner's chord is shorter than a sample step, a sampled arc's are not) and
        # the direction turns across it by more than the threshold
        if (i + 1 < len(P) - 1
                and lengths[i] < (1.0 - 1e-9) * min(lengths[i - 1], lengths[i + 1])
                and _turn_deg(dirs[i - 1], dirs[i + 1]) > threshold_deg):
            x = _line_meet(P[i], dirs[i - 1], P[i + 1], dirs[i + 1], 1e-9 * scale)
            if (x is not None and float((x - P[i]) @ dirs[i - 1]) >= 0.0
                    and float((P[i + 1] - x) @ dirs[i + 1]) >= 0.0):
                out.extend([P[i], x, P[i + 1]])
                i += 2
                continue
        out.append(P[i])
        i += 1
    out.extend(P[i:])
    return polyline_path(np.array(out), threshold_deg)


def _segment_piece(seg: Any) -> Piece:
    start, end = np.asarray(seg.start, float), np.asarray(seg.end, float)
    if seg.kind == "arc":
        return Piece("arc", start, end, np.asarray(seg.center, float), float(seg.radius),
                     float(seg.angle))
    return Piece("line", start, end)


def path_of(reference: Any, *, points: Any = None,
            threshold_deg: float = CSV_CORNER_DEG) -> GeometricPath:
    """The geometric path of a reference: its line and arc segments (polyline, line-arc),
    else the polyline through `points` (a CSV file's points, lqtrack.model.references.
    read_csv_points) or through the reference samples themselves. `threshold_deg` applies to
    the polylines through points."""
    geo = [s for s in getattr(reference, "segments", ()) if s.kind in ("line", "arc")]
    if getattr(reference, "kind", None) in ("polyline", "line_arc") and geo:
        return pieces_path([_segment_piece(s) for s in geo])
    if points is None:
        J = reference.J
        return sampled_path(np.asarray(reference.r, float).reshape(reference.N, J),
                            threshold_deg)
    return polyline_path(points, threshold_deg)


def contour_error(path: GeometricPath, y: Any, *,
                  window: float | None = None) -> dict[str, Any]:
    """Contour error of the output samples y (M, J) against `path` (see the module doc):
    max (with its sample index k_max), rms, the path's corner threshold, and per corner its
    point, turn [deg], arc length s, the deviation and the sample index k where it occurs
    (None when no sample falls in the corner's window). JSON-able."""
    dist, along = path.project(y)
    if dist.size == 0:
        raise InputError("contour: no output samples")
    cs = np.array([c.s for c in path.corners])
    # each sample to the corner nearest along the path (the first on a tie): disjoint windows
    owner = (np.argmin(np.abs(along[:, None] - cs[None, :]), axis=1) if cs.size
             else np.zeros(0, int))
    out_corners = []
    for i, c in enumerate(path.corners):
        lo = cs[i - 1] if i > 0 else 0.0
        hi = cs[i + 1] if i + 1 < len(cs) else path.length
        wb, wa = 0.5 * (c.s - lo), 0.5 * (hi - c.s)
        if window is not None:
            wb, wa = min(wb, window), min(wa, window)
        sel = np.flatnonzero((owner == i) & (along >= c.s - wb) & (along <= c.s + wa))
        k = int(sel[np.argmax(dist[sel])]) if sel.size else None
        out_corners.append({"point": [float(v) for v in c.point], "turn": c.turn, "s": c.s,
                            "deviation": float(dist[k]) if k is not None else None, "k": k})
    k_max = int(np.argmax(dist))
    return {"max": float(dist[k_max]), "k_max": k_max,
            "rms": float(np.sqrt(np.mean(dist ** 2))), "threshold_deg": path.threshold_deg,
            "corners": out_corners}
