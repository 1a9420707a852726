"""The geometric path of a reference: its un-blended lines and arcs (polyline, line-arc), or
the polyline through points (a CSV file's, or the samples of a reference known only by its
samples, with each corner that falls between two samples put back at the meeting point of the
lines before and after it), with the corners among its junctions. The distance of points to it
is the contour error (docs/method.md, "Contour error"); lqtrack.report.contour measures runs
against it, the design bounds it, and Reference.path_distance is it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lqtrack.errors import InputError

_BLOCK = 1 << 22  # point-piece pairs per block of the vectorised projection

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
        point (the first piece wins a tie). The lines all at once, a block of points at a
        time (a sampled path has one per sample), the arcs one by one."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if pts.ndim != 2 or pts.shape[1] != self.J:
            raise InputError(f"contour: points must be (M, {self.J}), got {pts.shape}")
        M = pts.shape[0]
        best, along = np.full(M, np.inf), np.zeros(M)
        owner = np.full(M, len(self.pieces))  # the piece of the nearest point
        lines = [i for i, p in enumerate(self.pieces) if p.kind != "arc"]
        if lines:
            a = np.array([self.pieces[i].start for i in lines])
            ab = np.array([self.pieces[i].end for i in lines]) - a
            L2 = np.einsum("sj,sj->s", ab, ab)  # > 0: pieces_path dropped empty pieces
            step = max(1, _BLOCK // len(lines))
            for k in range(0, M, step):
                p = pts[k:k + step, None, :]
                s = np.clip(np.einsum("msj,sj->ms", p - a, ab) / L2, 0.0, 1.0)
                d = np.linalg.norm(p - (a + s[..., None] * ab), axis=-1)
                i = np.argmin(d, axis=1)  # the first on a tie
                rows = np.arange(len(i))
                best[k:k + step] = d[rows, i]
                along[k:k + step] = self.s0[lines][i] + s[rows, i] * np.sqrt(L2[i])
                owner[k:k + step] = np.asarray(lines)[i]
        for i, piece in enumerate(self.pieces):
            if piece.kind != "arc":
                continue
            d, a_arc = piece.project(pts)
            better = (d < best) | ((d == best) & (i < owner))
            best = np.where(better, d, best)
            along = np.where(better, self.s0[i] + a_arc, along)
            owner = np.where(better, i, owner)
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
