"""The deviation the tolerance bounds: r - y on one axis, the contour error (Euclidean distance
to the geometric path) on several."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from lqtrack.model.references import Reference

_BLOCK = 1 << 22  # point-segment pairs per block


def polyline_distance(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Distance (M,) from each point (M, J) to the polyline through `vertices` (V, J)."""
    a, b = vertices[:-1], vertices[1:]
    ab = b - a
    L2 = np.einsum("sj,sj->s", ab, ab)
    L2 = np.where(L2 > 0.0, L2, 1.0)
    best = np.full(points.shape[0], np.inf)
    step = max(1, _BLOCK // max(len(a), 1))
    for i in range(0, points.shape[0], step):
        p = points[i:i + step, None, :]
        s = np.clip(np.einsum("msj,sj->ms", p - a, ab) / L2, 0.0, 1.0)
        d = np.linalg.norm(p - (a + s[..., None] * ab), axis=-1)
        best[i:i + step] = d.min(axis=1)
    return best


def deviation(reference: Reference, y: np.ndarray) -> np.ndarray:
    """|r_k - y_k| (J = 1), else the distance of y_k (N, J) to the path: the reference's own
    geometric path (polyline, line-arc), or the polyline through its samples; at the last
    sample at least the distance to the reference's last point."""
    r = np.asarray(reference.r, dtype=np.float64).reshape(y.shape)
    if y.shape[1] == 1:
        return np.abs(r[:, 0] - y[:, 0])
    if reference.kind in ("polyline", "line_arc") and reference.segments:
        dev = reference.path_distance(y)
    else:
        keep = np.concatenate([[True], np.any(np.diff(r, axis=0) != 0.0, axis=1)])
        dev = polyline_distance(y, r[keep])
    # the last sample also counts its distance to the reference's last point: an output that
    # never leaves the start has no contour error, and the path must be followed to its end
    dev[-1] = max(dev[-1], float(np.linalg.norm(r[-1] - y[-1])))
    return dev


def logged_deviation(job: Any, log: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(t, deviation) of a compiled run's log: |r - y| on one axis, the distance of the measured
    output to the designed reference's path on several."""
    from lqtrack.run.pipeline import build_reference

    ref = build_reference(job)
    J = ref.J
    y = np.stack([log[f"y{j}"] for j in range(J)], 1)
    n = min(len(y), ref.N)
    ref_n = replace(ref, r=np.asarray(ref.r)[:n], rdot=None, rddot=None)
    if J == 1:  # against the reference the controller used, as logged
        return log["t"][:n], np.abs(log["r0"][:n] - y[:n, 0])
    return log["t"][:n], deviation(ref_n, y[:n])
