"""Tracking metrics of one run: ramp error (45), corner deviation, overshoot, rounding symmetry,
oscillation, RMS/max error, peak control and control rate, and the task-space contour error.

Everything is numpy in, plain floats/dicts out (JSON-able). The error is e = r - y as in (12).
Definitions (docs/paper-reproduction.md repeats them):

* steady-state ramp error of a segment: mean of e over the central half of the segment, so that
  the transients of the corners at both ends have died out;
* corner window: tc +- W with W = min(max_window, half the distance to the neighbouring corner
  or segment end);
* corner deviation: max |e| in the window;
* overshoot: how far the output runs past the corner point along the incoming direction d1
  after tc, beyond where the reference itself has gone in that direction:
  max(0, max_{t in [tc, tc+W]} (y - r_c).d1 - max(0, (r - r_c).d1)); at a reversal (a saw-tooth
  apex) this is exactly "beyond the apex";
* rounding asymmetry: with d = e - e_ss (the steady ramp error of the segment on each side),
  (A_after - A_before) / max(A_after, A_before), A the integral of |d| over each half window;
  0 is a corner rounded symmetrically about the apex, +1 a corner cut late (pure lag), -1 early;
* oscillation: sign changes of d after tc, counting only swings from above +thr to below -thr
  (or back), thr = osc_fraction * max |d| in the window;
* contour error: distance from the output to the geometric path (task space).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from lqtrack.errors import InputError


def _trapz(f: np.ndarray, x: np.ndarray) -> float:
    """Trapezoid rule (np.trapezoid needs numpy 2)."""
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))


def _seg_tuple(s: Any) -> tuple[str, float, float]:
    if isinstance(s, tuple | list):
        return str(s[0]), float(s[1]), float(s[2])
    return str(s.kind), float(s.t_start), float(s.t_end)


def _as2d(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a[:, None] if a.ndim == 1 else a


def ramp_errors(t: np.ndarray, r: np.ndarray, y: np.ndarray,
                segments: Sequence[Any]) -> list[dict[str, Any]]:
    """Steady-state error (45) of each moving segment: mean of e = r - y over its central half.

    `r`, `y` (N,) or (N, J). Returns per segment: kind, t_start, t_end, the reference slope
    (mean dr/dt over the window, per axis) and the error (per axis), both lists.
    """
    t = np.asarray(t, float)
    r2, y2 = _as2d(r), _as2d(y)
    out = []
    for seg in segments:
        kind, t0, t1 = _seg_tuple(seg)
        if kind == "dwell":
            continue
        lo, hi = t0 + 0.25 * (t1 - t0), t1 - 0.25 * (t1 - t0)
        w = (t >= lo) & (t <= hi)
        if w.sum() < 3:
            continue
        tw = t[w]
        slope = (r2[w][-1] - r2[w][0]) / (tw[-1] - tw[0])
        err = (r2[w] - y2[w]).mean(axis=0)
        out.append({"kind": kind, "t_start": t0, "t_end": t1,
                    "slope": slope.tolist(), "error": err.tolist()})
    return out


def _windows(corners: Sequence[float], segments: Sequence[Any], t: np.ndarray,
             max_window: float) -> list[tuple[float, float]]:
    """Half-widths (before, after) of each corner's window."""
    edges = sorted({float(t[0]), float(t[-1]), *[float(c) for c in corners],
                    *[b for s in segments for b in _seg_tuple(s)[1:]]})
    out = []
    for tc in corners:
        prev = max([e for e in edges if e < tc - 1e-9], default=float(t[0]))
        nxt = min([e for e in edges if e > tc + 1e-9], default=float(t[-1]))
        out.append((min(max_window, 0.5 * (tc - prev)), min(max_window, 0.5 * (nxt - tc))))
    return out


def _steady_error(ramps: list[dict[str, Any]], tc: float, side: str, J: int) -> np.ndarray:
    for rm in ramps:
        if side == "before" and abs(rm["t_end"] - tc) < 1e-6:
            return np.asarray(rm["error"])
        if side == "after" and abs(rm["t_start"] - tc) < 1e-6:
            return np.asarray(rm["error"])
    return np.zeros(J)


def _turn(d1: np.ndarray, d2: np.ndarray) -> float | None:
    """Angle between the incoming and outgoing directions in degrees (None at a start/stop)."""
    n1, n2 = np.linalg.norm(d1), np.linalg.norm(d2)
    if n1 == 0 or n2 == 0:
        return None
    return float(np.degrees(np.arccos(np.clip(d1 @ d2 / (n1 * n2), -1.0, 1.0))))


def count_oscillations(d: np.ndarray, thr: float) -> int:
    """Sign changes of d with hysteresis: a swing counts from >= +thr to <= -thr or back."""
    state = 0
    n = 0
    for x in np.asarray(d, float):
        s = 1 if x >= thr else (-1 if x <= -thr else 0)
        if s and state and s != state:
            n += 1
        if s:
            state = s
    return n


def corner_metrics(t: np.ndarray, r: np.ndarray, y: np.ndarray, corners: Sequence[float],
                   segments: Sequence[Any], *, max_window: float = 1.0,
                   osc_fraction: float = 0.05) -> list[dict[str, Any]]:
    """Deviation, overshoot, rounding asymmetry and oscillation at each corner (see module doc).

    Works for one axis ((N,) arrays) and for task space ((N, J)): the deviation is then the
    Euclidean norm of e, the overshoot is along the incoming direction.
    """
    t = np.asarray(t, float)
    r2, y2 = _as2d(r), _as2d(y)
    J = r2.shape[1]
    ramps = ramp_errors(t, r2, y2, segments)
    out = []
    for tc, (wb, wa) in zip(corners, _windows(corners, segments, t, max_window), strict=True):
        kc = int(np.argmin(np.abs(t - tc)))
        tk = t[kc]  # the corner sample: both half windows include it (trapezoid rule)
        before = (t >= tk - wb - 1e-9) & (t <= tk + 1e-9)
        after = (t >= tk - 1e-9) & (t <= tk + wa + 1e-9)
        if before.sum() < 2 or after.sum() < 2:
            continue
        rc = r2[kc]
        # incoming / outgoing directions from the reference a few samples off the corner
        k_in = max(kc - 3, 0)
        k_out = min(kc + 3, len(t) - 1)
        d1 = rc - r2[k_in]
        d2 = r2[k_out] - rc
        n1 = np.linalg.norm(d1)
        d1 = d1 / n1 if n1 > 0 else d1
        e = r2 - y2
        win = before | after
        dev = float(np.linalg.norm(e[win], axis=1).max())
        past_y = (y2[after] - rc) @ d1
        past_r = np.maximum(0.0, (r2[after] - rc) @ d1)
        overshoot = float(max(0.0, (past_y - past_r).max()))
        e_b = _steady_error(ramps, tc, "before", J)
        e_a = _steady_error(ramps, tc, "after", J)
        d_b = np.linalg.norm(e[before] - e_b, axis=1)
        d_a = e[after] - e_a
        A_b = float(_trapz(d_b, t[before]))
        A_a = float(_trapz(np.linalg.norm(d_a, axis=1), t[after]))
        asym = (A_a - A_b) / max(A_a, A_b) if max(A_a, A_b) > 0 else 0.0
        # oscillation: the component of d along the axis where it is largest
        j = int(np.argmax(np.abs(d_a).max(axis=0)))
        thr = osc_fraction * float(np.abs(np.concatenate([e[before, j] - e_b[j],
                                                          d_a[:, j]])).max())
        osc = count_oscillations(d_a[:, j], thr) if thr > 0 else 0
        out.append({"t": float(tc), "deviation": dev, "overshoot": overshoot,
                    "asymmetry": float(asym), "oscillations": int(osc),
                    "turn": _turn(d1, d2)})
    return out


def error_stats(t: np.ndarray, r: np.ndarray, y: np.ndarray, u: np.ndarray) -> dict[str, float]:
    """RMS and max |e| (Euclidean over axes), peak |u| and peak |du/dt| (finite difference)."""
    t = np.asarray(t, float)
    e = np.linalg.norm(_as2d(r) - _as2d(y), axis=1)
    u2 = _as2d(u)
    T = float(np.median(np.diff(t)))
    du = np.abs(np.diff(u2, axis=0)) / T if len(u2) > 1 else np.zeros((1, u2.shape[1]))
    return {"rms_error": float(np.sqrt(np.mean(e**2))), "max_error": float(e.max()),
            "peak_u": float(np.abs(u2).max()), "peak_du_dt": float(du.max())}


def contour_metrics(t: np.ndarray, y: np.ndarray, distance: Callable[[np.ndarray], np.ndarray],
                    segments: Sequence[Any], corners: Sequence[float], t_motion: float, *,
                    away: float = 0.5) -> list[dict[str, Any]]:
    """Contour error (distance from output to path) per segment, over the whole segment and over
    its interior: more than `away` seconds from every corner and from the motion start."""
    t = np.asarray(t, float)
    c = np.asarray(distance(np.asarray(y, float)), float)
    if c.shape != t.shape:
        raise InputError(f"contour distance returned shape {c.shape}, expected {t.shape}")
    events = np.array([t_motion, *corners], float)
    far = np.abs(t[:, None] - events[None, :]).min(axis=1) > away
    out = []
    for seg in segments:
        kind, t0, t1 = _seg_tuple(seg)
        w = (t >= t0) & (t < t1)
        if not w.any():
            continue
        wi = w & far
        out.append({"kind": kind, "t_start": t0, "t_end": t1,
                    "max": float(c[w].max()), "rms": float(np.sqrt(np.mean(c[w] ** 2))),
                    "interior_max": float(c[wi].max()) if wi.any() else None,
                    "interior_samples": int(wi.sum())})
    return out


def summarize_ramps(ramps: list[dict[str, Any]], axis: int = 0) -> dict[str, float | None]:
    """Mean |ramp error| over all moving segments, and separately for dr/dt > 0 and < 0."""
    def mean_abs(sel: list[dict[str, Any]]) -> float | None:
        return float(np.mean([abs(m["error"][axis]) for m in sel])) if sel else None
    pos = [m for m in ramps if m["slope"][axis] > 0]
    neg = [m for m in ramps if m["slope"][axis] < 0]
    moving = [m for m in ramps if m["slope"][axis] != 0]
    signed = {"ramp_error_pos_signed": float(np.mean([m["error"][axis] for m in pos]))
              if pos else None,
              "ramp_error_neg_signed": float(np.mean([m["error"][axis] for m in neg]))
              if neg else None}
    return {"ramp_error": mean_abs(moving), "ramp_error_pos": mean_abs(pos),
            "ramp_error_neg": mean_abs(neg), **signed}
