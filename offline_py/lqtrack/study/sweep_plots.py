"""The sweep figure: each metric against each varied error, one colour per law."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.report.plots import plt, save
from lqtrack.study.sweep import Vary

_ROWS = (("corner_deviation", "corner dev.", 1e3), ("ramp_error", "ramp error", 1e3),
         ("overshoot", "overshoot", 1e3), ("oscillations", "oscillations", 1.0))


def sweep_figure(path: str | os.PathLike[str], rows: Sequence[dict[str, Any]],
                 vary: Sequence[Vary], runs: Sequence[str], *, unit: str = "rad",
                 title: str = "") -> Path:
    cols = len(vary)
    fig, axes = plt.subplots(len(_ROWS), cols, figsize=(3.2 * cols + 1.0, 8.0), squeeze=False,
                             sharex="col")
    for j, v in enumerate(vary):
        for i, (key, label, scale) in enumerate(_ROWS):
            ax = axes[i][j]
            for n, name in enumerate(runs):
                mine = [r for r in rows if r["run"] == name and r[key] is not None]
                x = np.array([r[v.name] for r in mine], float) * (100.0 if v.relative else 1.0)
                y = np.array([r[key] for r in mine], float) * scale
                ax.scatter(x, y, s=5, alpha=0.5, color=f"C{n}", label=name if i == j == 0 else None)
            if j == 0:
                ax.set_ylabel(f"{label} [m{unit}]" if scale != 1.0 else label)
            if i == len(_ROWS) - 1:
                ax.set_xlabel(f"{v.name} error [%]" if v.relative else v.name)
            ax.grid(alpha=0.3)
    fig.legend(loc="upper center", ncol=min(len(runs), 4), fontsize=8, markerscale=3)
    if title:
        fig.suptitle(title, y=0.995, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return save(fig, path)
