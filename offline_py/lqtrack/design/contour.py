"""The deviation the tolerance bounds: r - y on one axis, the contour error (Euclidean distance
to the geometric path) on several."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from lqtrack.model.path_geometry import polyline_path
from lqtrack.model.references import Reference


def deviation(reference: Reference, y: np.ndarray) -> np.ndarray:
    """|r_k - y_k| (J = 1), else the distance of y_k (N, J) to the path: the reference's own
    geometric path (polyline, line-arc), or the polyline through its samples; at the last
    sample at least the distance to the reference's last point."""
    r = np.asarray(reference.r, dtype=np.float64).reshape(y.shape)
    if y.shape[1] == 1:
        return np.abs(r[:, 0] - y[:, 0])
    if reference.kind in ("polyline", "line_arc") and reference.segments:
        dev = reference.path_distance(y)
    elif np.any(r != r[0]):
        dev = polyline_path(r).distance(y)
    else:  # a reference that never moves: its path is its point
        dev = np.linalg.norm(y - r[0], axis=1)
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
