"""One run's table on two plants, the built-in emulator and MuJoCo (`lqtrack demo ur5`): the
figure overlaying both paths and contour errors, the difference of the two frames, and the
first-order bound docs/arms.md argues for MuJoCo's semi-implicit Euler step."""
# The figure is drawn here, not in lqtrack.report.plots: only this comparison needs it.

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.job.jobs import Job
from lqtrack.report.axes import axis_labels
from lqtrack.report.figures import aligned, milli, plots
from lqtrack.report.summary import geometric_path


def read_state_log(path: Path) -> dict[str, np.ndarray]:
    """`lqtrack plant-mujoco --state-log`: t (N,), q (N, nv), qd (N, nv)."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    nv = (data.shape[1] - 1) // 2
    return {"t": data[:, 0], "q": data[:, 1:1 + nv], "qd": data[:, 1 + nv:]}


def loop_l1(g1: float, g2: float) -> float:
    """||h||_1 of h the impulse response of (s - g2) / (s^2 - g2 s - g1): a velocity error on a
    task axis's position to its position error, the §4 loop e'' = g2 e' + g1 e closed."""
    from scipy import signal

    wn = np.sqrt(-g1)
    tt = np.linspace(0.0, 40.0 / wn, 200001)  # e^(-zeta wn t) has died out long before
    _, h = signal.impulse(([1.0, -g2], [1.0, -g2, -g1]), T=tt)
    return float(np.sum(np.abs(h)) * (tt[1] - tt[0]))


def euler_bound(state: Mapping[str, np.ndarray], urdf_model: np.ndarray, rows: tuple[int, ...],
                gains: np.ndarray, h: float) -> dict[str, float]:
    """docs/arms.md: semi-implicit Euler advances q with the new velocity, as if q' were
    q' + h q''/2, which the task axes see as the velocity error J q'' h/2 on their position.
    To first order in h the frame's task coordinates stay within
    ||(s - g2) / (s^2 - g2 s - g1)||_1 max|J q''| h/2 of an exact integration (the emulator's
    RK4), q'' per period from MuJoCo's own q' (the state log), J the exported model's."""
    from lqtrack import _runtime

    model = _runtime.UrdfModel(np.asarray(urdf_model, float))
    T = float(np.median(np.diff(state["t"])))
    qdd = np.diff(state["qd"], axis=0) / T
    Jq = max(float(np.linalg.norm(np.asarray(model.jacobian(q))[list(rows)] @ a))
             for q, a in zip(state["q"][:-1], qdd, strict=True))
    g1, g2 = float(gains[0]), float(gains[1])
    l1 = loop_l1(g1, g2)
    return {"bound": l1 * Jq * h / 2, "loop_l1": l1, "max_Jqdd": Jq, "h": h}


def frame_difference(emu: Mapping[str, np.ndarray], other: Mapping[str, np.ndarray],
                     J: int) -> float:
    """The largest distance between the two logs' true outputs over their common ticks."""
    n = min(len(emu["t"]), len(other["t"]))
    a = np.column_stack([np.asarray(emu[f"ytrue{j}"], float)[:n] for j in range(J)])
    b = np.column_stack([np.asarray(other[f"ytrue{j}"], float)[:n] for j in range(J)])
    return float(np.linalg.norm(a - b, axis=1).max())


def plants_figure(job: Job, reference: Any, logs: Mapping[str, Mapping[str, np.ndarray]],
                  out: Path, name: str, bound: float | None = None) -> Path:
    """One run on two plants (`logs`: label -> log, the emulator's first): both paths over the
    reference in the plane, a zoom on the worst corner wide enough to tell them apart, each
    contour error over time, and the distance between the two frames against `bound` (the
    first-order bound, m). The axes are the plane's (axis_labels)."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    path = geometric_path(job, reference)
    (l0, log0), (l1, log1) = logs.items()
    t, r, y0 = aligned(reference, log0)
    y1 = aligned(reference, log1)[2]
    n = min(len(y0), len(y1))
    t, r, y0, y1 = t[:n], r[:n], y0[:n], y1[:n]
    c0, c1 = path.distance(y0), path.distance(y1)
    diff = np.linalg.norm(y1 - y0, axis=1)
    names = axis_labels(job, reference.J)
    xl, yl = f"{names[0]} [{job.unit}]", f"{names[1]} [{job.unit}]"
    scale, err_unit = milli(job.unit)
    fig, axs = plt.subplots(1, 4, figsize=(19.0, 4.8))
    k = int(np.argmax(c0))  # the emulator's worst contour error: the zoom's centre
    half = max(12.0 * float(diff.max()), 1e-6)
    for ax, zoom in ((axs[0], False), (axs[1], True)):
        ax.plot(r[:, 0], r[:, 1], color="0.45", lw=1.2, ls=":", label="reference r")
        ax.plot(y0[:, 0], y0[:, 1], color="C0", lw=1.3, label=l0,
                marker="." if zoom else None, ms=4)
        ax.plot(y1[:, 0], y1[:, 1], color="C1", lw=1.1, ls="--", label=l1,
                marker="x" if zoom else None, ms=4)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
        ax.set_aspect("equal", adjustable="datalim" if not zoom else "box")
    c = y0[k]
    axs[1].set_xlim(c[0] - half, c[0] + half)
    axs[1].set_ylim(c[1] - half, c[1] + half)
    axs[1].xaxis.set_major_locator(MaxNLocator(4))
    axs[1].yaxis.set_major_locator(MaxNLocator(4))
    axs[0].add_patch(plt.Rectangle((c[0] - half, c[1] - half), 2 * half, 2 * half, fill=False,
                                   color="C3", lw=1.0))
    axs[0].legend(fontsize=7, loc="best")
    axs[0].set_title(f"{job.name}: one table, two plants", fontsize=10)
    axs[1].legend(fontsize=7, loc="best")
    axs[1].set_title(f"zoom at t = {t[k]:.2f} s, the largest contour error "
                     f"({2 * half * scale:.3g} {err_unit} square)", fontsize=10)
    axs[2].plot(t, c0 * scale, color="C0", lw=1.2, label=l0)
    axs[2].plot(t, c1 * scale, color="C1", lw=1.0, ls="--", label=l1)
    axs[2].set_ylabel(f"contour error [{err_unit}]")
    axs[2].set_title("contour error: distance from the path", fontsize=10)
    axs[3].plot(t, diff * scale, color="C3", lw=1.2, label="|y MuJoCo - y emulator|")
    if bound is not None:
        axs[3].axhline(bound * scale, color="0.3", lw=0.9, ls="--",
                       label="first-order bound of the integrators' difference")
        axs[3].set_ylim(0.0, 1.5 * max(bound, float(diff.max())) * scale)
    axs[3].set_ylabel(f"distance between the two frames [{err_unit}]")
    axs[3].set_title("the two plants' frames apart", fontsize=10)
    for ax in axs[2:]:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return plots.save(fig, out / name)
