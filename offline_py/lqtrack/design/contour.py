"""The deviation the tolerance bounds: r - y on one axis, the contour error (Euclidean distance
to the geometric path) on several."""

from __future__ import annotations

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
    geometric path (polyline, line-arc), or the polyline through its samples."""
    r = np.asarray(reference.r, dtype=np.float64).reshape(y.shape)
    if y.shape[1] == 1:
        return np.abs(r[:, 0] - y[:, 0])
    if reference.kind in ("polyline", "line_arc") and reference.segments:
        return reference.path_distance(y)
    keep = np.concatenate([[True], np.any(np.diff(r, axis=0) != 0.0, axis=1)])
    return polyline_distance(y, r[keep])
