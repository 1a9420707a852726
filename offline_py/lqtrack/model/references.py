"""Reference trajectories r(t) known in advance (paper §3), sampled on the controller grid
t_k = t0 + k T from the integer k.

polyline: straight lines through waypoints at constant speed (optionally rounded at the
corners by parabolic blends, Paul 1981 / Craig 1986: the "two-step" baseline); sawtooth: the
triangle wave of §6; line_arc_path: lines joined to a circular arc at constant path speed
(§5); from_csv: a time column and one column per axis, resampled linearly; samples: arrays.
"""

from __future__ import annotations

import csv
import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.errors import InputError


@dataclass(frozen=True)
class Segment:
    """One geometric piece of a path: a line from start to end, a dwell at start (= end), or an
    arc of `radius` about `center` sweeping the signed `angle` [rad] (counter-clockwise > 0)."""

    kind: str
    t_start: float
    t_end: float
    start: tuple[float, ...] = ()
    end: tuple[float, ...] = ()
    center: tuple[float, ...] | None = None
    radius: float | None = None
    angle: float | None = None


class _Fresh(np.ndarray):
    """Marks an array this module has just computed for a Reference (nobody else holds it):
    the Reference takes it without the protective copy."""


def _fresh(a: np.ndarray) -> np.ndarray:
    return a.view(_Fresh)


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = a.view(np.ndarray) if type(a) is _Fresh else np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _all_finite(a: np.ndarray) -> bool:
    # one pass: a NaN or Inf makes the sum non-finite; only then (or on overflow) look closer
    return bool(np.isfinite(a.sum())) or bool(np.all(np.isfinite(a)))


@dataclass(frozen=True)
class Reference:
    """A sampled reference: r (N, J) (or (N, J, p) for several outputs per axis) at
    t = t0 + arange(N) T, with analytic rdot/rddot (N, J) where they exist (right-hand
    derivatives at corners; None where the reference has no such derivative)."""

    T: float
    t0: float
    r: np.ndarray
    rdot: np.ndarray | None = None
    rddot: np.ndarray | None = None
    corners: tuple[float, ...] = ()
    segments: tuple[Segment, ...] = ()
    kind: str = "samples"

    def __post_init__(self) -> None:
        T = float(self.T)
        if not math.isfinite(T) or T <= 0.0:
            raise InputError(f"reference: sample period T must be > 0, got {self.T!r}")
        if not math.isfinite(float(self.t0)):
            raise InputError(f"reference: t0 must be finite, got {self.t0!r}")
        r = _frozen(self.r)
        if r.ndim not in (2, 3) or r.shape[0] < 2 or r.shape[1] < 1:
            raise InputError(f"reference: r must be (N >= 2, J) or (N, J, p), got {r.shape}")
        if not _all_finite(r):
            raise InputError("reference: r contains NaN or Inf")
        for name in ("rdot", "rddot"):
            v = _frozen(getattr(self, name))
            if v is not None and (v.shape != r.shape or not _all_finite(v)):
                raise InputError(f"reference: {name} must be finite with the shape of r {r.shape}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "t0", float(self.t0))
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "corners", tuple(float(c) for c in self.corners))
        object.__setattr__(self, "segments", tuple(self.segments))

    @property
    def N(self) -> int:
        return int(self.r.shape[0])

    @property
    def J(self) -> int:
        return int(self.r.shape[1])

    @cached_property
    def t(self) -> np.ndarray:
        """Sample times t0 + k T from the integer index k (made once, read-only as r is)."""
        t = np.arange(self.N, dtype=np.float64)  # k exactly; then in place: one array, not 3
        t *= self.T
        if self.t0 != 0.0:  # adding 0.0 changes nothing: skip the pass
            t += self.t0
        t.flags.writeable = False
        return t

    def path_distance(self, points: Any) -> np.ndarray:
        """Distance (M,) from points (M, J) to the geometric path (the contour error).

        Defined for polyline and line-arc references (the un-blended path through the
        waypoints); other references raise InputError.
        """
        geo = [s for s in self.segments if s.kind in ("line", "arc", "dwell")]
        if self.kind not in ("polyline", "line_arc") or not geo:
            raise InputError(f"path_distance: a {self.kind} reference has no geometric path")
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if pts.ndim != 2 or pts.shape[1] != self.J:
            raise InputError(f"path_distance: points must be (M, {self.J}), got {pts.shape}")
        from lqtrack.model.path_geometry import path_of

        return path_of(self).distance(pts)


# ---------------------------------------------------------------- piecewise quadratics in time


@dataclass
class _Pieces:
    """r(t) = c0 + c1 (t - ta) + c2 (t - ta)^2 on [ta_i, ta_{i+1}); held after the last piece."""

    ta: list[float]
    c0: list[np.ndarray]
    c1: list[np.ndarray]
    c2: list[np.ndarray]

    def add(self, ta: float, c0: Any, c1: Any, c2: Any = 0.0) -> None:
        a0 = np.atleast_1d(np.asarray(c0, dtype=np.float64))
        J = a0.shape[0]
        self.ta.append(float(ta))
        for store, c in ((self.c0, a0), (self.c1, c1), (self.c2, c2)):
            a = np.asarray(c, dtype=np.float64)
            store.append(a if a.shape == (J,) else np.full(J, a))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """r, rdot, rddot (len(t), J) at the ascending times t."""
        ta = np.array(self.ta)
        # piece i holds the samples with ta_i <= t < ta_{i+1} (the first also those before
        # ta_0): the index ranges from one search per piece instead of one per sample
        start = np.searchsorted(t, ta[1:], side="left")
        C0, C1, C2 = (np.array(c) for c in (self.c0, self.c1, self.c2))
        if not np.any(C2) and t.size >= 256 * len(ta):
            # long straight pieces (c1 + tau * 0 is c1, rddot = 0): slice by slice, in cache
            J = C0.shape[1]
            r, rd = np.empty((t.size, J)), np.empty((t.size, J))
            bounds = np.concatenate([[0], start, [t.size]]).tolist()
            for i in range(len(ta)):
                a, b = bounds[i], bounds[i + 1]
                if b <= a:
                    continue
                tau = t[a:b] - ta[i]
                for j in range(J):  # Python floats: a few us per piece
                    c0, c1 = float(C0[i, j]), float(C1[i, j])
                    col = tau * c1
                    np.add(col, c0, out=r[a:b, j])
                    rd[a:b, j] = c1
            return r, rd, np.zeros(r.shape)
        # piece index per sample: +1 at every later piece's first sample, summed up
        idx = np.cumsum(np.bincount(start, minlength=t.size + 1)[: t.size])
        tau = (t - np.take(ta, idx))[:, None]
        c0, c1, c2 = (np.take(c, idx, axis=0) for c in (C0, C1, C2))
        return c0 + tau * (c1 + tau * c2), c1 + 2.0 * tau * c2, 2.0 * c2


def _end(t_end: float | None, t_motion: float, t0: float, T: float) -> float:
    """t_end, by default the first grid time at or after the end of the motion."""
    if t_end is None:
        return t0 + math.ceil((t_motion - t0) / T - 1e-9) * T
    return float(t_end)


# 10^7 samples = 27.8 h at 100 Hz, far beyond one motion program (a longer run repeats a
# shorter table, controller.at_end = "repeat"); more is refused before anything is allocated.
MAX_SAMPLES = 10**7


def _grid(t0: float, t_end: float, T: float) -> np.ndarray:
    N = math.floor((t_end - t0) / T + 1e-9) + 1
    if N > MAX_SAMPLES:
        raise InputError(f"reference: {N} samples ({t0:g} to {t_end:g} s at T = {T:g} s), "
                         f"expected at most {MAX_SAMPLES}")
    t = np.arange(N, dtype=np.float64)  # k exactly; in place: one array, not 3
    t *= T
    if t0 != 0.0:
        t += t0
    return t


def _period(T: Any) -> float:
    try:
        T = float(T)
    except (TypeError, ValueError):
        raise InputError(f"reference: sample period T must be a number, got {T!r}") from None
    if not math.isfinite(T) or T <= 0.0:
        raise InputError(f"reference: sample period T must be > 0, got {T}")
    return T


def _checked(value: Any, name: str, *, zero_ok: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"reference: {name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not zero_ok):
        raise InputError(f"reference: {name} must be {'>=' if zero_ok else '>'} 0, got {value!r}")
    return v


def _positive(value: Any, name: str) -> float:
    return _checked(value, name, zero_ok=False)


def _nonnegative(value: Any, name: str) -> float:
    return _checked(value, name, zero_ok=True)


# ------------------------------------------------------------------------------------ polyline


def polyline(
    waypoints: Any,
    speed: float,
    T: float,
    *,
    dwell: float = 0.0,
    t_start: float = 0.0,
    t_end: float | None = None,
    blend: float | None = None,
    t0: float = 0.0,
) -> Reference:
    """Straight lines through waypoints (W, J) at constant speed (Euclidean in the J axes).

    At rest on waypoints[0] until t_start, a stop of `dwell` seconds at every interior
    waypoint, at rest on the last waypoint until t_end (default: the first sample at or after
    the end of the motion, or half a blend later). blend=tb rounds every velocity change
    (start, corners, dwells, stop) with a parabolic blend of duration tb centred on it (linear
    segments with parabolic blends, Paul 1981 / Craig 1986): rdot is then continuous and rddot
    exists. Without a blend, rdot is the
    right-hand derivative and rddot is None. `corners` are the times of the velocity changes of
    the un-blended path (the blends are centred on them).
    """
    T = _period(T)
    try:
        W = np.array(waypoints, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"polyline: waypoints must be numeric ({exc})") from None
    if W.ndim == 1:
        W = W[:, None]
    if W.ndim != 2 or W.shape[0] < 2 or W.shape[1] < 1:
        raise InputError(f"polyline: waypoints must be (W >= 2, J), got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise InputError("polyline: waypoints contain NaN or Inf")
    speed = _positive(speed, "speed")
    dwell = _nonnegative(dwell, "dwell")
    t0 = float(t0)
    t_start = float(t_start)
    if not math.isfinite(t_start) or t_start < t0:
        raise InputError(f"polyline: t_start must be >= t0 = {t0}, got {t_start}")
    tb = None if blend is None else _positive(blend, "blend")

    # timed linear pieces (t_a, t_b, position at t_a, velocity)
    lin: list[tuple[float, float, np.ndarray, np.ndarray]] = []
    segs: list[Segment] = []
    zero = np.zeros(W.shape[1])
    if t_start > t0:
        lin.append((t0, t_start, W[0], zero))
        segs.append(Segment("dwell", t0, t_start, tuple(W[0]), tuple(W[0])))
    t = t_start
    for i in range(W.shape[0] - 1):
        L = float(np.linalg.norm(W[i + 1] - W[i]))
        if L < speed * T:
            raise InputError(
                f"polyline: waypoints {i} and {i + 1} are {L:.6g} apart, closer than one sample "
                f"at speed {speed} (speed*T = {speed * T:.6g})"
            )
        dur = L / speed
        lin.append((t, t + dur, W[i], (W[i + 1] - W[i]) / dur))
        segs.append(Segment("line", t, t + dur, tuple(W[i]), tuple(W[i + 1])))
        t += dur
        if dwell > 0.0 and i < W.shape[0] - 2:
            lin.append((t, t + dwell, W[i + 1], zero))
            segs.append(Segment("dwell", t, t + dwell, tuple(W[i + 1]), tuple(W[i + 1])))
            t += dwell
    t_motion = t
    t_end = _end(t_end, t_motion + (0.5 * tb if tb is not None else 0.0), t0, T)
    if not math.isfinite(t_end) or t_end < t_motion - 1e-12:
        raise InputError(f"polyline: t_end = {t_end} is before the end of the motion {t_motion}")
    if t_end > t_motion:
        segs.append(Segment("dwell", t_motion, t_end, tuple(W[-1]), tuple(W[-1])))
    lin.append((t_motion, math.inf, W[-1], zero))

    # velocity changes between consecutive pieces
    corners = []
    for a, b in itertools.pairwise(lin):
        if np.max(np.abs(a[3] - b[3])) > 1e-12 * max(1.0, float(np.abs(a[3]).max())):
            corners.append(a[1])
    if t_start == t0:  # moving from the first sample: the jump from rest is at t0
        corners.insert(0, t0)

    pieces = _Pieces([], [], [], [])
    if tb is None:
        for ta, _tb, pa, v in lin:
            pieces.add(ta, pa, v)
    else:
        _blend(lin, set(corners), tb, t0, t_end, pieces)
    tk = _grid(t0, t_end, T)
    r, rd, rdd = pieces.evaluate(tk)
    return Reference(
        T=T,
        t0=t0,
        r=_fresh(r),
        rdot=_fresh(rd),
        rddot=_fresh(rdd) if tb is not None else None,
        corners=tuple(corners),
        segments=tuple(segs),
        kind="polyline",
    )


def _blend(lin, corners: set, tb: float, t0: float, t_end: float, pieces: _Pieces) -> None:
    """Linear pieces shortened by tb/2 at every corner, joined by constant-acceleration blends."""
    half = 0.5 * tb
    if t0 in corners:
        raise InputError(f"polyline: with blend={tb}, t_start must be at least t0 + blend/2")
    for i, (ta, tbnd, pa, v) in enumerate(lin):
        a = ta + half if ta in corners else ta
        b = tbnd - half if tbnd in corners else tbnd
        if b < a - 1e-12:
            raise InputError(
                f"polyline: blend={tb} is too long for the piece [{ta:.6g}, {tbnd:.6g}] s "
                "(every straight piece and dwell must last one blend time, the rest before "
                "the start half of one)"
            )
        pieces.add(a, pa + v * (a - ta), v)
        if tbnd in corners:
            vn = lin[i + 1][3]
            pieces.add(b, pa + v * (b - ta), v, 0.5 * (vn - v) / tb)
    if t_end < lin[-1][0] + half - 1e-12:
        raise InputError(f"polyline: t_end must leave half a blend ({half} s) after the stop")


# ------------------------------------------------------------------------------------ sawtooth


def sawtooth(
    amplitude: float | Sequence[float],
    velocity: float | Sequence[float],
    periods: int,
    T: float,
    *,
    t_start: float = 0.0,
    t_end: float | None = None,
    offset: float | Sequence[float] = 0.0,
    t0: float = 0.0,
) -> Reference:
    """Triangle wave of §6: from rest at `offset` it ramps with +velocity to offset+amplitude,
    with -velocity to offset-amplitude, back to offset (one period, 4 amplitude / velocity),
    `periods` times, then rests. At rest until t_start (the motion starts with a velocity jump
    there; t_start = t0 starts moving at once). amplitude, velocity, offset: scalars or one per
    axis. rdot = ±velocity (right-hand derivative at the peaks), rddot None.
    """
    T = _period(T)
    amp = np.atleast_1d(np.asarray(amplitude, dtype=np.float64))
    vel = np.atleast_1d(np.asarray(velocity, dtype=np.float64))
    off = np.atleast_1d(np.asarray(offset, dtype=np.float64))
    J = max(amp.size, vel.size, off.size)
    try:
        amp, vel, off = (np.broadcast_to(a, (J,)) for a in (amp, vel, off))
    except ValueError:
        raise InputError(
            "sawtooth: amplitude, velocity, offset need one value or one per axis"
        ) from None
    for j in range(J):
        _positive(amp[j], "amplitude")
        _positive(vel[j], "velocity")
        if not math.isfinite(off[j]):
            raise InputError("sawtooth: offset must be finite")
    if isinstance(periods, bool) or int(periods) != periods or periods < 1:
        raise InputError(f"sawtooth: periods must be a whole number >= 1, got {periods!r}")
    periods = int(periods)
    t0 = float(t0)
    t_start = float(t_start)
    if not math.isfinite(t_start) or t_start < t0:
        raise InputError(f"sawtooth: t_start must be >= t0 = {t0}, got {t_start}")
    quarter = amp / vel
    if np.any(quarter < T):
        raise InputError("sawtooth: amplitude / velocity is shorter than one sample period")
    t_motion = t_start + 4.0 * periods * float(quarter.max())
    t_end = _end(t_end, t_motion, t0, T)
    if not math.isfinite(t_end) or t_end < t_motion - 1e-12:
        raise InputError(f"sawtooth: t_end = {t_end} is before the end of the motion {t_motion}")
    tk = _grid(t0, t_end, T)
    r = np.empty((tk.size, J)) if J > 1 else None
    rd = np.empty((tk.size, J)) if J > 1 else None
    corners: set[float] = set()
    segs: list[Segment] = []
    for j in range(J):
        pieces = _Pieces([], [], [], [])
        pieces.add(t0, off[j], 0.0)
        q = float(quarter[j])
        legs = [(+1.0, q)] + [(-1.0, 2 * q), (+1.0, 2 * q)] * periods
        legs[-1] = (+1.0, q)
        t, y = t_start, float(off[j])
        if J == 1 and t_start > t0:
            segs.append(Segment("dwell", t0, t_start, (y,), (y,)))
        for sign, dur in legs:
            pieces.add(t, y, sign * vel[j])
            corners.add(t)
            if J == 1:
                segs.append(Segment("line", t, t + dur, (y,), (y + sign * vel[j] * dur,)))
            t, y = t + dur, y + sign * vel[j] * dur
        pieces.add(t, off[j], 0.0)
        corners.add(t)
        rj, rdj, _ = pieces.evaluate(tk)
        if J == 1:  # the arrays themselves, no copy
            r, rd = rj, rdj
        else:
            r[:, j], rd[:, j] = rj[:, 0], rdj[:, 0]
    return Reference(
        T=T,
        t0=t0,
        r=_fresh(r),
        rdot=_fresh(rd),
        rddot=None,
        corners=tuple(sorted(corners)),
        segments=tuple(segs),
        kind="sawtooth",
    )


# ------------------------------------------------------------------------------ line-arc path


def line_arc_path(
    *,
    R: float = 0.5,
    speed: float = 1.0,
    T: float = 0.01,
    t_start: float = 1.0,
    start: Sequence[float] = (0.0, 0.0),
    heading: float = 0.0,
    first: float = 0.5,
    corner: float = math.pi / 2,
    second: float = 0.5,
    arc: float = math.pi / 2,
    third: float = 0.5,
    t_end: float | None = None,
    t0: float = 0.0,
) -> Reference:
    """The §5 path in the plane (J = 2): a line of length `first` from `start` along `heading`
    [rad], a sharp corner turning by `corner` [rad], a line of length `second` joined
    tangentially to a circular arc of radius R sweeping `arc` [rad] (counter-clockwise > 0),
    and a tangent line of length `third` (0 to end on the arc). Constant path speed ds/dt =
    speed, at rest on `start` until t_start and at the end until t_end (default: the first
    sample at or after the end of the motion). Defaults: a path of 1 m x 1 m extent. rdot is
    the right-hand derivative; rddot is None (the corner and the start are velocity jumps).
    """
    T = _period(T)
    R = _positive(R, "R")
    speed = _positive(speed, "speed")
    first = _positive(first, "first")
    second = _positive(second, "second")
    third = _nonnegative(third, "third")
    if not math.isfinite(float(arc)) or float(arc) == 0.0 or abs(float(arc)) >= 2 * math.pi:
        raise InputError(f"line_arc_path: arc must be a non-zero angle below 2 pi, got {arc!r}")
    arc = float(arc)
    p0 = np.array(start, dtype=np.float64)
    if p0.shape != (2,) or not np.all(np.isfinite(p0)):
        raise InputError(f"line_arc_path: start must be a finite (x, y), got {start!r}")
    t0 = float(t0)
    t_start = float(t_start)
    if not math.isfinite(t_start) or t_start < t0:
        raise InputError(f"line_arc_path: t_start must be >= t0 = {t0}, got {t_start}")
    h0 = float(heading)
    h1 = h0 + float(corner)
    d0 = np.array([math.cos(h0), math.sin(h0)])
    d1 = np.array([math.cos(h1), math.sin(h1)])
    p1 = p0 + first * d0
    p2 = p1 + second * d1
    side = math.copysign(1.0, arc)
    center = p2 + side * R * np.array([-d1[1], d1[0]])
    h2 = h1 + arc
    d2 = np.array([math.cos(h2), math.sin(h2)])
    p3 = center - side * R * np.array([-d2[1], d2[0]])
    p4 = p3 + third * d2
    L_arc = R * abs(arc)
    lengths = [first, second, L_arc] + ([third] if third > 0.0 else [])
    for i, L in enumerate(lengths):
        if L < speed * T:
            raise InputError(f"line_arc_path: piece {i} ({L:.6g} m) is shorter than one sample")
    s_b = np.concatenate([[0.0], np.cumsum(lengths)])
    t_b = t_start + s_b / speed
    t_motion = float(t_b[-1])
    t_end = _end(t_end, t_motion, t0, T)
    if not math.isfinite(t_end) or t_end < t_motion - 1e-12:
        raise InputError(f"line_arc_path: t_end = {t_end} is before the end of the motion")
    tk = _grid(t0, t_end, T)
    s = np.clip((tk - t_start) * speed, 0.0, s_b[-1])
    moving = (tk >= t_start) & (tk < t_motion)
    r = np.empty((tk.size, 2))
    rd = np.zeros((tk.size, 2))
    lines = [(p0, d0), (p1, d1), None, (p3, d2)]
    idx = np.clip(np.searchsorted(s_b, s, side="right") - 1, 0, len(lengths) - 1)
    for i in range(len(lengths)):
        sel = idx == i
        u = s[sel] - s_b[i]
        if i == 2:
            ang0 = h1 - side * math.pi / 2  # direction from the centre to p2
            ang = ang0 + side * u / R
            r[sel] = center + R * np.stack([np.cos(ang), np.sin(ang)], -1)
            tang = side * np.stack([-np.sin(ang), np.cos(ang)], -1)
            rd[sel] = speed * tang * moving[sel, None]
        else:
            pa, da = lines[i]
            r[sel] = pa + u[:, None] * da
            rd[sel] = speed * da * moving[sel, None]
    segs = []
    if t_start > t0:
        segs.append(Segment("dwell", t0, t_start, tuple(p0), tuple(p0)))
    segs += [
        Segment("line", float(t_b[0]), float(t_b[1]), tuple(p0), tuple(p1)),
        Segment("line", float(t_b[1]), float(t_b[2]), tuple(p1), tuple(p2)),
        Segment("arc", float(t_b[2]), float(t_b[3]), tuple(p2), tuple(p3), tuple(center), R, arc),
    ]
    if third > 0.0:
        segs.append(Segment("line", float(t_b[3]), float(t_b[4]), tuple(p3), tuple(p4)))
    end = p4 if third > 0.0 else p3
    if t_end > t_motion:
        segs.append(Segment("dwell", t_motion, t_end, tuple(end), tuple(end)))
    corners = [t_start, float(t_b[1]), t_motion]
    if float(corner) % (2 * math.pi) == 0.0:
        corners.remove(float(t_b[1]))
    return Reference(
        T=T,
        t0=t0,
        r=_fresh(r),
        rdot=_fresh(rd),
        rddot=None,
        corners=tuple(corners),
        segments=tuple(segs),
        kind="line_arc",
    )


# ----------------------------------------------------------------------------- arrays and CSV


def samples(r: Any, T: float, *, t0: float = 0.0, rdot: Any = None, rddot: Any = None) -> Reference:
    """A reference given directly as samples r (N, J) on t0 + k T (r (N,) means J = 1)."""
    r = np.asarray(r, dtype=np.float64)
    if r.ndim == 1:
        r = r[:, None]
        rdot = None if rdot is None else np.asarray(rdot, dtype=np.float64).reshape(r.shape)
        rddot = None if rddot is None else np.asarray(rddot, dtype=np.float64).reshape(r.shape)
    return Reference(T=_period(T), t0=float(t0), r=r, rdot=rdot, rddot=rddot, kind="samples")


def refuse_lone_cr(path: Path, text: str) -> None:
    """Refuse a carriage return without a line feed after it (CR-only line endings, as classic
    Mac OS wrote them): the readers split lines at LF, and CRLF is accepted."""
    i = text.find("\r")
    while i != -1 and text.startswith("\r\n", i):
        i = text.find("\r", i + 2)
    if i == -1:
        return
    if "\n" not in text:
        raise InputError(f"{path}: the file uses CR-only line endings (classic Mac OS); "
                         "expected LF or CRLF: convert it, e.g. with tr '\\r' '\\n'")
    line = text.count("\n", 0, i) + 1
    raise InputError(f"{path}:{line}: a carriage return (CR) without a line feed; expected "
                     "LF or CRLF line endings")


_DECIMAL_COMMA = re.compile(r"^[+-]?\d+,\d+(?:[eE][+-]?\d+)?$")
_DELIMITERS = ((";", "';'"), ("\t", "tabs"), ("|", "'|'"))


def _layout_hint(*lines: str) -> str:
    """What CSV lines that lqtrack cannot read seem to use instead of ',' between columns and
    '.' as decimal point, as the end of a message ("" when they look like neither)."""
    found = max(_DELIMITERS, key=lambda d: sum(ln.count(d[0]) for ln in lines))
    if any(found[0] in ln for ln in lines):
        cells = [c.strip() for ln in lines for c in ln.split(found[0])]
        what = found[1]
    else:
        cells = [c for ln in lines for c in ln.split()]
        if len(cells) < 2 * len(lines):
            return ""
        what = "spaces"
    comma = next((c for c in cells if _DECIMAL_COMMA.match(c)), None)
    if comma is not None:
        return (f"; the file seems to use {what} between columns and a decimal comma "
                f"(as in {comma}): lqtrack reads ',' between columns and '.' as the decimal "
                "point")
    return (f"; the file seems to use {what} between columns: lqtrack reads ',' (and '.' as "
            "the decimal point)")


def from_csv(path: str | Path, T: float) -> Reference:
    """Read a reference from CSV: a time column [s] then one column per axis, comma separated,
    an optional header line, blank lines and lines starting with '#' ignored. Times must
    increase strictly; the samples are resampled onto t = t_first + k T by linear
    interpolation (k = 0.. while t <= t_last). Lines end in LF or CRLF; a UTF-8 BOM is
    skipped. Every bad input raises InputError naming the file and line, with a hint when the
    line seems to use another delimiter or a decimal comma.
    """
    T = _period(T)
    path = Path(path)
    data = read_csv_points(path)
    t_first, t_last = float(data[0, 0]), float(data[-1, 0])
    if t_last - t_first < T:
        raise InputError(
            f"{path}: the times span {t_last - t_first:.6g} s, less than one sample period {T}"
        )
    try:
        tk = _grid(t_first, t_last, T)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    r = np.stack([np.interp(tk, data[:, 0], data[:, c]) for c in range(1, data.shape[1])], -1)
    return Reference(T=T, t0=t_first, r=_fresh(r), kind="csv")


def read_csv_points(path: str | Path) -> np.ndarray:
    """The checked rows (n, 1 + J) of a reference CSV as written (time, then the axes), before
    resampling: from_csv resamples them, the contour error joins their points as a path."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")  # bytes: no newline translation
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file ({exc.reason})") from None
    refuse_lone_cr(path, text)
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the final line feed
    lines = [ln.removesuffix("\r") for ln in lines]
    rows: list[tuple[int, list[str]]] = []
    for lineno, cells in enumerate(csv.reader(lines), start=1):
        cells = [c.strip() for c in cells]
        if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
            continue
        rows.append((lineno, cells))
    if not rows:
        raise InputError(f"{path}: empty file (expected a time column and one column per axis)")
    ncol = len(rows[0][1])

    def number(cell: str) -> bool:
        try:
            float(cell)
        except ValueError:
            return False
        return True

    first = rows[0][0]
    if not any(number(c) for c in rows[0][1]):
        rows = rows[1:]  # a header: no cell is a number (a data line with a bad cell is not)
    if ncol < 2:
        # the first data line when it has one column too: its numbers can show a decimal comma
        lineno, count = ((rows[0][0], len(rows[0][1])) if rows and len(rows[0][1]) < 2
                         else (first, ncol))
        sample = {lines[n - 1]: None for n in (lineno, *(n for n, _ in rows[:1]))}
        raise InputError(
            f"{path}:{lineno}: line {lineno} has {count} column, expected a time column and at "
            f"least one axis column{_layout_hint(*sample)}"
        )
    data = np.empty((len(rows), ncol))
    for i, (lineno, cells) in enumerate(rows):
        if len(cells) != ncol:
            hint = _layout_hint(lines[lineno - 1])
            if not hint and len(cells) > ncol and re.search(r"\d,\d", lines[lineno - 1]):
                hint = "; a decimal comma (0,5) splits a number in two columns: write 0.5"
            raise InputError(f"{path}:{lineno}: expected {ncol} columns, got {len(cells)}{hint}")
        for c, cell in enumerate(cells):
            try:
                v = float(cell)
            except ValueError:
                raise InputError(
                    f"{path}:{lineno}: column {c + 1} is not a number: {cell!r}"
                    f"{_layout_hint(lines[lineno - 1])}"
                ) from None
            if not math.isfinite(v):
                raise InputError(f"{path}:{lineno}: column {c + 1} is {cell!r} (NaN/Inf)")
            data[i, c] = v
        if i > 0:
            prev = data[i - 1, 0]
            if data[i, 0] == prev:
                raise InputError(f"{path}:{lineno}: duplicate time {cells[0]} s")
            if data[i, 0] < prev:
                raise InputError(
                    f"{path}:{lineno}: time {cells[0]} s goes backwards (previous {prev:g})"
                )
    if data.shape[0] < 2:
        raise InputError(f"{path}: too few points ({data.shape[0]}), need at least 2 data lines")
    return data
