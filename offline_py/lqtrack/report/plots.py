"""Figures of real runs, rebuilt after the paper's: Fig. 1-3 (§5, task space) and Fig. 4-7 (§6,
the saw-tooth on TR400 joint 1, each with its tracking error). matplotlib, Agg backend (headless);
every figure is written through lqtrack.files (staged beside its target, renamed at the end).
"""

from __future__ import annotations

import contextlib
import contextvars
import io
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from lqtrack import files

Log = Mapping[str, np.ndarray]
_DPI = 110
# the predicted y* (and u*): dashed, every figure, drawn over the measured line
PRED = {"color": "C1", "lw": 1.2, "ls": "--", "zorder": 3}


_CAPTURE: contextvars.ContextVar[dict[str, bytes] | None] = contextvars.ContextVar(
    "lqtrack_png_capture", default=None)


@contextlib.contextmanager
def capture() -> Iterator[dict[str, bytes]]:
    """Within the block, every figure saved is also kept as PNG bytes by file name (the HTML
    report embeds them before the staged files are renamed into place)."""
    images: dict[str, bytes] = {}
    token = _CAPTURE.set(images)
    try:
        yield images
    finally:
        _CAPTURE.reset(token)


def save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    """Write `fig` as PNG through lqtrack.files (staged in the command's output set, or
    atomically at once) and close it."""
    try:
        buf = io.BytesIO()
        fig.savefig(buf, dpi=_DPI, format="png")
    finally:
        plt.close(fig)
    data = buf.getvalue()
    images = _CAPTURE.get()
    if images is not None:
        images[Path(path).name] = data
    return files.write_bytes(path, data, "figure")


def _mark_corners(ax: plt.Axes, corners: Sequence[float]) -> None:
    for k, tc in enumerate(corners):
        ax.axvline(tc, color="0.75", lw=0.8, ls=":", label="corner" if k == 0 else None, zorder=0)


def axis_run(path: str | os.PathLike[str], t: np.ndarray, r: np.ndarray, y: np.ndarray,
             title: str, *, corners: Sequence[float] = (), zoom_at: float | None = None,
             r_used: np.ndarray | None = None, unit: str = "rad", err_scale: float = 1e3,
             err_unit: str = "mrad", zoom_half_width: float = 0.25,
             y_pred: np.ndarray | None = None) -> Path:
    """Fig. 4-7 style: reference r and output y over time with a zoom on one corner, and below
    them the error e = r - y. `r_used`: the reference the controller ran on when it differs
    from r (the blended reference of the two-step baseline); `y_pred`: the predicted output
    y* (dashed), its error dashed below."""
    fig = plt.figure(figsize=(9.0, 5.8))
    gs = fig.add_gridspec(2, 2 if zoom_at is not None else 1, height_ratios=[3, 2],
                          width_ratios=[3.2, 1.0] if zoom_at is not None else None)
    a1 = fig.add_subplot(gs[0, 0])
    a2 = fig.add_subplot(gs[1, 0], sharex=a1)
    for ax in (a1,):
        ax.plot(t, r, color="0.45", lw=1.2, ls="--", label="reference r")
        if r_used is not None:
            ax.plot(t, r_used, color="C2", lw=1.0, ls=":", label="blended reference")
        if y_pred is not None:
            ax.plot(t, y_pred, **PRED, label="predicted y*")
        ax.plot(t, y, color="C0", lw=1.3, label="output y")
    _mark_corners(a1, corners)
    a1.set_ylabel(f"position [{unit}]")
    a1.legend(loc="upper right", fontsize=7)
    a1.set_title(title, fontsize=10)
    a1.grid(alpha=0.3)
    plt.setp(a1.get_xticklabels(), visible=False)
    if zoom_at is not None:
        az = fig.add_subplot(gs[0, 1])
        w = (t >= zoom_at - zoom_half_width) & (t <= zoom_at + zoom_half_width)
        az.plot(t[w] - zoom_at, r[w], color="0.45", lw=1.2, ls="--")
        if r_used is not None:
            az.plot(t[w] - zoom_at, r_used[w], color="C2", lw=1.0, ls=":")
        if y_pred is not None:
            az.plot(t[w] - zoom_at, y_pred[w], **PRED)
        az.plot(t[w] - zoom_at, y[w], color="C0", lw=1.3)
        az.axvline(0.0, color="0.75", lw=0.8, ls=":")
        az.set_title(f"zoom: corner at {zoom_at:g} s", fontsize=9)
        az.set_ylabel(f"[{unit}]", fontsize=8)
        az.tick_params(labelsize=7)
        az.grid(alpha=0.3)
        plt.setp(az.get_xticklabels(), visible=False)
        ae = fig.add_subplot(gs[1, 1], sharex=az)
        if y_pred is not None:
            ae.plot(t[w] - zoom_at, err_scale * (r[w] - y_pred[w]), **PRED)
        ae.plot(t[w] - zoom_at, err_scale * (r[w] - y[w]), color="C3", lw=1.1)
        ae.axhline(0.0, color="k", lw=0.6)
        ae.axvline(0.0, color="0.75", lw=0.8, ls=":")
        ae.set_xlabel("time from corner [s]", fontsize=8)
        ae.set_ylabel(f"[{err_unit}]", fontsize=8)
        ae.tick_params(labelsize=7)
        ae.grid(alpha=0.3)
    if y_pred is not None:
        a2.plot(t, err_scale * (r - y_pred), **PRED, label="predicted r - y*")
    a2.plot(t, err_scale * (r - y), color="C3", lw=1.1, label="measured r - y")
    a2.axhline(0.0, color="k", lw=0.6)
    _mark_corners(a2, corners)
    if y_pred is not None:
        a2.legend(loc="upper right", fontsize=7)
    a2.set_ylabel(f"error r - y [{err_unit}]")
    a2.set_xlabel("time [s]")
    a2.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, path)


def corner_zoom(path: str | os.PathLike[str], t: np.ndarray, r: np.ndarray,
                outputs: Mapping[str, np.ndarray], tc: float, *, half_width: float = 0.3,
                unit: str = "rad", err_scale: float = 1e3, err_unit: str = "mrad",
                title: str = "", predicted: Mapping[str, np.ndarray] | None = None,
                xlabel: str = "time from the corner [s]") -> Path:
    """Every law at one corner: the outputs near the apex (top) and their errors (bottom);
    each law's predicted y* dashed in its colour."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9.5, 6.0), sharex=True)
    w = (t >= tc - half_width) & (t <= tc + half_width)
    s = t[w] - tc
    a1.plot(s, r[w], color="0.2", lw=1.6, ls="--", label="reference r")
    for k, (name, y) in enumerate(outputs.items()):
        a1.plot(s, y[w], color=f"C{k}", lw=1.3, label=name)
        a2.plot(s, err_scale * (r[w] - y[w]), color=f"C{k}", lw=1.3)
        yp = (predicted or {}).get(name)
        if yp is not None:
            a1.plot(s, yp[w], color=f"C{k}", lw=1.0, ls="--", zorder=3,
                    label="predicted y* (dashed)" if k == 0 else None)
            a2.plot(s, err_scale * (r[w] - yp[w]), color=f"C{k}", lw=1.0, ls="--", zorder=3)
    for a in (a1, a2):
        a.axvline(0.0, color="0.6", lw=0.8, ls=":")
        a.grid(alpha=0.3)
    a1.set_ylabel(f"position [{unit}]")
    a1.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    a1.set_title(title or "every law at one corner", fontsize=10)
    a2.axhline(0.0, color="k", lw=0.6)
    a2.set_ylabel(f"error r - y [{err_unit}]")
    a2.set_xlabel(xlabel)
    fig.tight_layout()
    return save(fig, path)


def xy_reference(path: str | os.PathLike[str], r_xy: np.ndarray, *,
                 labels: Sequence[tuple[str, np.ndarray]] = (), title: str = "",
                 arm: np.ndarray | None = None) -> Path:
    """Fig. 1: the reference path as an xy-plot, with marked points (start, corner, joints)
    and, when given, the arm in its start pose (`arm`: base, elbow and tip, (3, 2))."""
    fig, ax = plt.subplots(figsize=(8.6, 6.0))
    if arm is not None:
        ax.plot(arm[:, 0], arm[:, 1], color="0.7", lw=5, solid_capstyle="round",
                label="arm at the start", zorder=0)
        ax.plot(*arm[0], "ks", ms=8, label="base (joint 1)", zorder=1)
    ax.plot(r_xy[:, 0], r_xy[:, 1], color="0.2", lw=1.5, label="reference r(t)")
    mid = len(r_xy) // 2
    k = int(np.argmax(np.linalg.norm(np.diff(r_xy, axis=0), axis=1) > 0))  # first motion
    for a in sorted({k + 20, mid}):  # direction of travel
        if a + 1 < len(r_xy):
            ax.annotate("", xy=r_xy[a + 1], xytext=r_xy[a],
                        arrowprops={"arrowstyle": "-|>", "color": "0.2", "lw": 1.2})
    for k, (name, p) in enumerate(labels):  # p: (2,) one point or (2, M) several
        ax.plot(*np.asarray(p).reshape(2, -1), "o", color=f"C{k + 1}", ms=6, ls="none",
                label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.set_title(title or "Fig. 1: reference trajectory (xy-plot)", fontsize=10)
    fig.tight_layout()
    return save(fig, path)


def xy_tracked(path: str | os.PathLike[str], r: np.ndarray, y: np.ndarray, t: np.ndarray, *,
               corner: np.ndarray | None = None, zoom: float = 0.12, title: str = "",
               contour: np.ndarray | None = None, events: Sequence[tuple[str, float]] = (),
               bounds: Sequence[tuple[str, float]] = (), inside: np.ndarray | None = None,
               r_used: np.ndarray | None = None, y_pred: np.ndarray | None = None,
               axis_labels: tuple[str, str] = ("x [m]", "y [m]"), output: str = "tip position y",
               scale: tuple[float, str] = (1e3, "mm"), zoom_label: str = "the sharp corner"
               ) -> Path:
    """Fig. 2: the tracked xy-path over the reference (r, y (N, 2) in m), a zoom on the sharp
    corner (shifted by `inside`, a unit vector into the corner), and the contour error over time
    with the `events` (name, t) marked and the acceptance `bounds` (name, m) drawn. `r_used`:
    the reference the controller ran on when it differs from r (the two-step's blend); `y_pred`
    the predicted y* (dashed). `axis_labels`: the two axis labels (a projection for 3 or more axes);
    `scale`: factor and unit of the contour error axis."""
    ncol = 1 + (corner is not None) + (contour is not None)
    fig, axes = plt.subplots(1, ncol, figsize=(5.2 * ncol, 5.0), squeeze=False)
    ax = axes[0, 0]
    ax.plot(r[:, 0], r[:, 1], color="0.45", lw=1.2, ls="--", label="reference r")
    if r_used is not None:
        ax.plot(r_used[:, 0], r_used[:, 1], color="C2", lw=1.0, ls=":",
                label="blended reference")
    if y_pred is not None:
        ax.plot(y_pred[:, 0], y_pred[:, 1], **PRED, label="predicted y*")
    ax.plot(y[:, 0], y[:, 1], color="C0", lw=1.3, label=output)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(axis_labels[0])
    ax.set_ylabel(axis_labels[1])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "Fig. 2: tracked xy-path", fontsize=10)
    col = 1
    if corner is not None:
        az = axes[0, col]
        col += 1
        az.plot(r[:, 0], r[:, 1], color="0.45", lw=1.2, ls="--", label="reference r")
        if r_used is not None:
            az.plot(r_used[:, 0], r_used[:, 1], color="C2", lw=1.0, ls=":",
                    label="blended reference")
        if y_pred is not None:
            az.plot(y_pred[:, 0], y_pred[:, 1], **PRED, label="predicted y*")
        tick = np.median(np.diff(t)) if len(t) > 1 else 0.0
        az.plot(y[:, 0], y[:, 1], color="C0", lw=1.2, marker=".", ms=3,
                label=f"output, every {tick * 1e3:.3g} ms tick")
        c = np.asarray(corner, float) + (0.6 * zoom * inside if inside is not None else 0.0)
        az.set_xlim(c[0] - zoom, c[0] + zoom)
        az.set_ylim(c[1] - zoom, c[1] + zoom)
        az.set_aspect("equal")
        az.set_xlabel(axis_labels[0])
        az.set_ylabel(axis_labels[1])
        az.grid(alpha=0.3)
        az.legend(fontsize=8, loc="lower left")
        az.set_title(f"zoom on {zoom_label} ({2 * zoom * scale[0]:.3g} {scale[1]} square)",
                     fontsize=10)
        ax.add_patch(plt.Rectangle((c[0] - zoom, c[1] - zoom), 2 * zoom, 2 * zoom,
                                   fill=False, color="C3", lw=1.0))
    if contour is not None:
        ac = axes[0, col]
        floor = 1e-6 * scale[0]
        ac.semilogy(t, np.maximum(contour * scale[0], floor), color="C3", lw=1.1,
                    label="contour error")
        shaded = False
        for name, te in events if bounds else ():  # bounds do not apply within 0.5 s of these
            if name != "tangent joint":
                ac.axvspan(te - 0.5, te + 0.5, color="0.9", zorder=0,
                           label="_" if shaded else "±0.5 s: bounds not applied")
                shaded = True
        kinds: list[str] = []
        for name, te in events:  # one colour and one legend entry per kind of event
            if name not in kinds:
                kinds.append(name)
                label = name
            else:
                label = "_"
            ac.axvline(te, color=f"C{kinds.index(name) % 8}", lw=0.9, ls=":", label=label)
        for name, b in bounds:
            ac.axhline(b * scale[0], color="0.3", lw=0.8, ls="--")
            ac.text(t[0], b * scale[0] * 1.08, name, fontsize=7, color="0.3")
        ac.set_ylim(floor, None)
        ac.set_xlabel("time [s]")
        ac.set_ylabel(f"distance from the path [{scale[1]}]")
        ac.grid(alpha=0.3)
        ac.legend(fontsize=7, loc="lower right")
        ac.set_title("contour error", fontsize=10)
    fig.tight_layout()
    return save(fig, path)


def controls(path: str | os.PathLike[str], log: Log, *, t_motion: float | None = None,
             title: str = "", names: Sequence[str] = ("u_x", "u_y"),
             unit: str = "m/s²", u_pred: np.ndarray | None = None) -> Path:
    """Fig. 3: the control variables (task-space acceleration commands u of (34)) over time,
    and below them the joint torques tau the computed-torque law made of them (when logged).
    `u_pred` (N, J): the predicted control u*, dashed in each axis's colour."""
    t = log["t"]
    has_tau = "tau0" in log
    fig, axes = plt.subplots(2 if has_tau else 1, 1, figsize=(8.5, 6.2 if has_tau else 4.4),
                             sharex=True, squeeze=False)
    ax = axes[0, 0]
    for j, name in enumerate(names):
        ax.plot(t, log[f"u{j}"], color=f"C{j}", lw=1.2, label=name)
        if u_pred is not None:
            n = min(len(t), len(u_pred))
            ax.plot(t[:n], u_pred[:n, j], color=f"C{j}", lw=1.0, ls="--", zorder=3,
                    label=f"predicted {name}*")
    axs = [a for a in axes[:, 0]]
    for a in axs:
        if t_motion is not None:
            a.axvline(t_motion, color="0.5", lw=0.9, ls=":",
                      label="reference starts moving" if a is ax else None)
        a.axhline(0.0, color="k", lw=0.5)
        a.grid(alpha=0.3)
    ax.set_ylabel(f"control u [{unit}]")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title or "Fig. 3: control variables", fontsize=10)
    if has_tau:
        at = axes[1, 0]
        for i in range(2):
            at.plot(t, log[f"tau{i}"], color=f"C{i + 2}", lw=1.2, label=f"tau_{i + 1}")
        at.set_ylabel("joint torque [N m]")
        at.legend(fontsize=8, loc="best")
    axs[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return save(fig, path)


def axes_time(path: str | os.PathLike[str], t: np.ndarray, r: np.ndarray, y: np.ndarray, *,
              y_pred: np.ndarray | None = None, names: Sequence[str] = (),
              corners: Sequence[float] = (), unit: str = "m", err_scale: float = 1e3,
              err_unit: str = "mm", title: str = "") -> Path:
    """Every axis over time, one row each: r, the predicted y* (dashed) and the output y on the
    left, the errors r - y and r - y* on the right. r, y, y_pred (N, J)."""
    J = r.shape[1]
    names = list(names) or [f"axis {j}" for j in range(J)]
    fig, axes = plt.subplots(J, 2, figsize=(11.0, 2.3 * J + 1.0), sharex=True, squeeze=False)
    for j in range(J):
        a, ae = axes[j, 0], axes[j, 1]
        a.plot(t, r[:, j], color="0.45", lw=1.2, ls=":", label="reference r")
        if y_pred is not None:
            a.plot(t, y_pred[:, j], **PRED, label="predicted y*")
            ae.plot(t, err_scale * (r[:, j] - y_pred[:, j]), **PRED, label="predicted r - y*")
        a.plot(t, y[:, j], color="C0", lw=1.2, label="output y")
        ae.plot(t, err_scale * (r[:, j] - y[:, j]), color="C3", lw=1.1, label="measured r - y")
        ae.axhline(0.0, color="k", lw=0.5)
        for ax in (a, ae):
            _mark_corners(ax, corners)
            ax.grid(alpha=0.3)
        a.set_ylabel(f"{names[j]} [{unit}]")
        ae.set_ylabel(f"error [{err_unit}]")
        if j == 0:
            a.legend(fontsize=7, loc="best")
            ae.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    fig.suptitle(title or "every axis over time", fontsize=10)
    fig.tight_layout()
    return save(fig, path)


def xy_compare(path: str | os.PathLike[str], r: np.ndarray, t: np.ndarray,
               outputs: Mapping[str, np.ndarray], contours: Mapping[str, np.ndarray], *,
               predicted: Mapping[str, np.ndarray] | None = None,
               corner: np.ndarray | None = None, zoom: float = 0.05,
               axes: tuple[str, str] = ("x [m]", "y [m]"),
               scale: tuple[float, str] = (1e3, "mm"), title: str = "") -> Path:
    """Every law of a job in the plane (r, outputs (N, 2)): the paths, a zoom on the worst
    corner (each law's y* dashed in its colour), and each law's contour error over time."""
    ncol = 2 + (corner is not None)
    fig, axs = plt.subplots(1, ncol, figsize=(5.0 * ncol, 4.8), squeeze=False)
    panels = [axs[0, 0]] + ([axs[0, 1]] if corner is not None else [])
    for ax in panels:
        ax.plot(r[:, 0], r[:, 1], color="0.45", lw=1.2, ls=":", label="reference r")
        for k, (name, y) in enumerate(outputs.items()):
            ax.plot(y[:, 0], y[:, 1], color=f"C{k}", lw=1.2, label=name)
            yp = (predicted or {}).get(name)
            if yp is not None:
                ax.plot(yp[:, 0], yp[:, 1], color=f"C{k}", lw=1.0, ls="--", zorder=3,
                        label="predicted y* (dashed)" if k == 0 else None)
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1])
        ax.grid(alpha=0.3)
    axs[0, 0].set_aspect("equal", adjustable="datalim")
    axs[0, 0].legend(fontsize=7, loc="best")
    axs[0, 0].set_title(title or "every law in the plane", fontsize=10)
    if corner is not None:
        az = axs[0, 1]
        c = np.asarray(corner, float)
        az.set_xlim(c[0] - zoom, c[0] + zoom)
        az.set_ylim(c[1] - zoom, c[1] + zoom)
        az.set_aspect("equal")
        az.set_title(f"zoom on the worst corner ({2 * zoom * scale[0]:.3g} {scale[1]} square)",
                     fontsize=10)
        axs[0, 0].add_patch(plt.Rectangle((c[0] - zoom, c[1] - zoom), 2 * zoom, 2 * zoom,
                                          fill=False, color="C3", lw=1.0))
    ac = axs[0, -1]
    for k, (name, ce) in enumerate(contours.items()):
        ac.plot(t[: len(ce)], ce * scale[0], color=f"C{k}", lw=1.1, label=name)
    ac.set_xlabel("time [s]")
    ac.set_ylabel(f"contour error [{scale[1]}]")
    ac.grid(alpha=0.3)
    ac.legend(fontsize=7, loc="best")
    ac.set_title("contour error of every law", fontsize=10)
    fig.tight_layout()
    return save(fig, path)
