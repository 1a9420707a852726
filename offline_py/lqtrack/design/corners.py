"""Per-corner tolerances: the weight raised (or lowered) in a window around each corner that has
its own tolerance, a time-varying Q(t) (docs/method.md, "Per-corner tolerances").

Every sample belongs to its nearest corner. The global search chooses the bandwidth b as
without corners, each sample held to the tolerance or to its corner's own where that is looser.
Then, corner by corner in time order, the window's weight is chosen as the smallest
that meets that corner's tolerance on the exact predicted trajectory (19) of the loop that
really runs, by the global search's own scan-then-bisect over the bandwidth b_i the window's Q
stands for: Q(t) = Q(b) * (Q(b_i) / Q(b))^bump(t). The window is flat over +-1/w around the
corner and ramps out by a raised cosine over a further 1/w (w the slower of the two loops'
corner frequencies), cut to half the gap to each neighbouring corner. Windows of neighbouring
corners barely interact (the loop forgets within a few 1/w); a corner a neighbour's window
moved out of its tolerance is searched again, up to PASSES rounds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job
from lqtrack.model.references import Reference

PASSES = 3
REL = 1e-5  # a window's bandwidth to this relative width (its deviation to about 1e-5 too)
GRID = 13   # the scan's points over the bandwidth range (half a decade apart)


def corner_tolerances(job: Job, spec: Any, reference: Reference) -> dict[int, float]:
    """design.corner_tolerance checked against the reference's corners: {index: tolerance}."""
    given = (job.design or {}).get("corner_tolerance")
    if not given:
        return {}
    n = len(reference.corners)
    where = f"{job.path}: design.corner_tolerance"
    if n == 0:
        raise InputError(f"{where}: the reference has no corners (kind "
                         f"{job.reference['kind']!r}); use design.tolerance")
    if isinstance(given, list):
        if len(given) != n:
            raise InputError(f"{where}: expected one tolerance per corner of the reference "
                             f"({n}, at t = {', '.join(f'{c:.3g}' for c in reference.corners)}"
                             f" s), got {len(given)}")
        given = dict(enumerate(given))
    bad = [i for i in given if i >= n]
    if bad:
        raise InputError(f"{where}: corner {bad[0]} does not exist (the reference has {n} "
                         f"corners, 0..{n - 1})")
    if spec.family.kind == "servo":
        raise InputError(f"{where}: run {spec.run.name!r} has law {spec.run.law!r}, whose "
                         "feedback is the P loop and whose Q only scales the feedforward; "
                         "per-corner tolerances need a full-state LQ law ('lq', "
                         "'computed_torque')")
    return dict(given)


def owner(reference: Reference, n: int) -> np.ndarray:
    """(n,) index of each sample's nearest corner."""
    t = reference.t[:n]
    cs = np.asarray(reference.corners)
    return np.argmin(np.abs(t[:, None] - cs[None, :]), axis=1)


def base_tolerance(tol: float, corner: dict[int, float], own: np.ndarray) -> np.ndarray:
    """(n,) what the global bandwidth holds each sample to: the tolerance, or its corner's own
    where that is looser (a tighter corner is its window's to meet)."""
    out = np.full(own.size, float(tol))
    for i, v in corner.items():
        out[own == i] = max(v, tol)
    return out


def window(reference: Reference, i: int, w: float) -> tuple[float, float, float]:
    """(t_a, t_b, ramp) of corner i's window for the loop corner frequency w."""
    cs = reference.corners
    c = cs[i]
    half = 1.0 / w
    ramp = 1.0 / w
    left = (c - cs[i - 1]) / 2.0 if i > 0 else np.inf
    right = (cs[i + 1] - c) / 2.0 if i + 1 < len(cs) else np.inf
    reach = min(left, right, half + ramp)
    k = reach / (half + ramp)
    return c - half * k, c + half * k, ramp * k


def design_windows(spec: Any, reference: Reference, b: float, corner: dict[int, float],
                   held: Callable[[float], float], search: Callable, predict: Callable,
                   lo: float, hi: float) -> tuple[Any, list[list[float]], int | None, Any]:
    """The windows of the corners with their own tolerance at the global bandwidth b.

    search(meets, make, lo, hi) -> (smallest ok, best) is the global search on a candidate
    maker; predict(windows) the prediction with Q(t) windows. Returns (prediction with every
    window, windows [[t_a, t_b, factor, ramp], ...], the corner that cannot be met or None,
    the best prediction for that corner)."""
    fam = spec.family
    qb = fam.weight(b)
    chosen: dict[int, list[float]] = {}
    searched: set[int] = set()
    pred = predict([])
    own = owner(reference, pred.dev.size)
    for _ in range(PASSES):
        moved = False
        for i, tol in corner.items():
            sel = own == i
            if not sel.any():
                continue
            lim = held(tol)
            dev = float(pred.dev[sel].max())
            if dev <= lim and (i in searched or dev >= lim * (1.0 - 10 * REL)):
                continue  # still met with its neighbours' windows, or met at b to the full
            others = [w for k, w in chosen.items() if k != i]

            def make(bi: float, others=others, i=i) -> Any:
                wa, wb, ramp = window(reference, i, min(fam.rate(b), fam.rate(bi)))
                return replace(predict([*others, [wa, wb, fam.weight(bi) / qb, ramp]]), b=bi)

            def meets(p: Any, sel=sel, lim=lim) -> bool:
                return p.stable and float(p.dev[sel].max()) <= lim

            ok, best = search(meets, make, lo, hi)
            searched.add(i)
            if ok is None:
                return pred, _ordered(chosen), i, best
            f = fam.weight(ok.b) / qb
            wa, wb, ramp = window(reference, i, min(fam.rate(b), fam.rate(ok.b)))
            chosen[i] = [wa, wb, f, ramp]
            if abs(math.log(f)) <= 10 * REL:  # the global weight itself: no window, if
                alt = predict(_ordered({k: w for k, w in chosen.items() if k != i}))
                if meets(alt):  # the corner keeps its tolerance without one
                    del chosen[i]
                    ok = alt
            pred = replace(ok, b=b)
            moved = True
        if not moved:
            break
    return pred, _ordered(chosen), None, None


def _ordered(chosen: dict[int, list[float]]) -> list[list[float]]:
    return [chosen[i] for i in sorted(chosen)]


def corner_rows(pred: Any, reference: Reference, tol: float, corner: dict[int, float],
                unit: str) -> list[dict[str, Any]]:
    """The specification table's rows per corner: predicted deviation against that corner's own
    tolerance."""
    own = owner(reference, pred.dev.size)
    rows = []
    for i, c in enumerate(reference.corners):
        sel = own == i
        if sel.any():
            rows.append({"what": f"corner {i}" + (" (own)" if i in corner else ""),
                         "t": float(c), "predicted": float(pred.dev[sel].max()),
                         "limit": corner.get(i, tol), "unit": unit, "corner": i})
    return rows
