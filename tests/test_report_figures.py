"""Which figures a report draws (lqtrack.report.figures), on synthetic logs (no controller): a
comparison figure for a job with dwells and no reversal, the projections of a 3-axis run, and
the contour error of a 3-axis polyline run against point-to-segment distances."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from lqtrack.job.jobs import load_job
from lqtrack.report import figures
from lqtrack.report.summary import geometric_path, run_metrics
from lqtrack.run.pipeline import build_reference


def _job(tmp_path: Path, plant: str, waypoints: str, dwell: float) -> Path:
    p = tmp_path / "job.toml"
    p.write_text(f"""[job]
name = "synthetic"
T = 0.01
unit = "m"
[plant]
kind = "{plant}"
[servo]
bandwidth = 20.0
[reference]
kind = "polyline"
waypoints = {waypoints}
speed = 0.2
dwell = {dwell}
t_start = 0.3
t_end = 5.5
[[run]]
name = "a"
law = "lq"
Q = 1e4
P = 1.0
[[run]]
name = "b"
law = "lq"
Q = 1e6
P = 1.0
""")
    return p


def _log(reference, lag: int) -> dict[str, np.ndarray]:
    """A lagging output: y_k = r_{k-lag}, u its finite-difference velocity."""
    N, J = reference.N, reference.J
    r = np.asarray(reference.r, float).reshape(N, J)
    y = np.vstack([np.repeat(r[:1], lag, axis=0), r[:-lag]])
    u = np.vstack([np.zeros((1, J)), np.diff(y, axis=0) / reference.T])
    log = {"t": reference.t, "tick": np.arange(N), "fault_code": np.zeros(N, int),
           "reaction": np.zeros(N, int)}
    for j in range(J):
        log |= {f"r{j}": r[:, j], f"ytrue{j}": y[:, j], f"u{j}": u[:, j]}
    return log


def test_a_job_with_dwells_gets_a_comparison_figure(tmp_path: Path) -> None:
    job = load_job(_job(tmp_path, "double_integrator", "[[0.0], [0.2], [0.35]]", 0.5))
    ref = build_reference(job)
    views = []
    for spec, lag in zip(job.runs, (3, 8), strict=True):
        log = _log(ref, lag)
        m = run_metrics(job, spec, ref, log)
        views.append(figures.RunView(job, spec, ref, log, m,
                                     y_pred=np.asarray(ref.r).reshape(ref.N, 1)))
    (fig,) = figures.job_figures(job, ref, views, tmp_path)
    assert fig.name == "synthetic-corner.png"
    img = matplotlib.image.imread(fig)
    assert img.shape[1] > 600 and img[..., :3].std() > 0.05


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    s = min(max(float((p - a) @ d) / float(d @ d), 0.0), 1.0)
    return math.dist(p, a + s * d)


def test_three_axis_run_projections_and_contour(tmp_path: Path) -> None:
    Wp = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.3, 0.2, 0.1], [0.0, 0.2, 0.2]])
    job = load_job(_job(tmp_path, "double_integrator", str(Wp.tolist()), 0.0))
    ref = build_reference(job)
    spec = job.runs[0]
    log = _log(ref, 6)
    path = geometric_path(job, ref)
    m = run_metrics(job, spec, ref, log, path=path)
    y = np.column_stack([log[f"ytrue{j}"] for j in range(3)])
    d = np.array([min(_seg_dist(p, Wp[i], Wp[i + 1]) for i in range(3)) for p in y])
    assert m["max_contour_error"] == pytest.approx(d.max(), abs=1e-13)
    assert len(m["contour_error"]["corners"]) == 2
    v = figures.RunView(job, spec, ref, log, m, y_pred=np.asarray(ref.r).reshape(ref.N, 3),
                        u_pred=np.zeros((ref.N, 3)), path=path)
    names = [p.name for p in figures.run_figures(v, tmp_path)]
    assert names == ["synthetic-a-xy.png", "synthetic-a-xz.png", "synthetic-a-axes.png",
                     "synthetic-a-u.png"]
    h = matplotlib.image.imread(tmp_path / "synthetic-a-axes.png").shape[0]
    assert h > 700  # three rows, one per axis
