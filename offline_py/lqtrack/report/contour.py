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

from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.model.path_geometry import (  # noqa: F401  (the paths measured here)
    CSV_CORNER_DEG,
    Corner,
    GeometricPath,
    Piece,
    path_of,
    pieces_path,
    polyline_path,
    sampled_path,
)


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
