"""The paper's Fig. 7 experiment on an emulated machine unlike the model: the full-model and
the simplified LQ laws, each error alone (ω_h, ζ, K relative; the dead time in ticks), where
the full model's advantage at the corners vanishes; and a seeded Monte Carlo of every error
together. Part of `lqtrack demo`
(`<job>-mismatch.png`, `<job>-mismatch.json`); docs/paper-reproduction.md, "The experiment"."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import files
from lqtrack.job.jobs import Job
from lqtrack.run.pipeline import stem
from lqtrack.study import sweep

VARY = (sweep.Vary("omega_h", -0.6, 0.6), sweep.Vary("zeta", -0.6, 0.6),
        sweep.Vary("K", -0.6, 0.6), sweep.Vary("dead_time", 0, 2),
        sweep.Vary("friction", 0.0, 1.2))


def full_vs_simplified(job: Job, tables_dir: Path, *, points: int = 25,
                       workers: int | None = None) -> dict[str, Any]:
    """Rows and the advantage limits of the single-error sweep of the job's lq_full and
    lq_simplified runs (the first of each), on the tables in `tables_dir`."""
    full = next(r for r in job.runs if r.law == "lq_full" and not r.hardware)
    simp = next(r for r in job.runs if r.law == "lq_simplified" and not r.hardware)
    runs = [simp, full]
    tables = {r.name: tables_dir / f"{stem(job, r)}.lqt" for r in runs}
    errors = sweep.design(VARY, "single", points=points)
    rows = sweep.sweep(job, runs, tables, VARY, errors, workers=workers)
    limits = sweep.advantage_limits(rows, VARY, better=full.name, than=simp.name)
    return {"full": full.name, "simplified": simp.name, "rows": rows, "limits": limits}


def write(job: Job, out: Path, result: dict[str, Any]) -> list[Path]:
    """`<job>-mismatch.json` (limits and rows) and `<job>-mismatch.png`."""
    from lqtrack.report.plots import plt, save

    doc = {"full": result["full"], "simplified": result["simplified"],
           "metric": "corner_deviation", "advantage_vanishes": result["limits"],
           "rows": result["rows"]}
    paths = [files.write_text(out / f"{job.name}-mismatch.json",
                              json.dumps(doc, indent=1) + "\n", "mismatch study")]
    fig, axes = plt.subplots(1, len(VARY), figsize=(15.0, 3.6), sharey=True)
    rows = result["rows"]
    for ax, v in zip(axes, VARY, strict=True):
        lim = result["limits"][v.name]
        x = np.array(sorted(lim["ratio"]))
        scale = 100.0 if v.relative else 1.0
        ax.plot(x * scale, [lim["ratio"][k] for k in x], "o-", ms=3, color="C3")
        ax.axhline(1.0, color="0.4", lw=0.8, ls="--")
        for edge in (lim["below"], lim["above"]):
            if edge is not None:
                ax.axvline(edge * scale, color="C0", lw=0.8, ls=":")
        ax.set_xlabel(f"machine {v.name} error [%]" if v.relative else
                      {"dead_time": "machine dead time [ticks]",
                       "friction": "machine Coulomb friction [V]"}[v.name])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("corner deviation, full / simplified")
    n = len({r["sample"] for r in rows})
    fig.suptitle(f"{job.name}: Fig. 7 on a machine unlike the model ({n} machines, each error "
                 "alone): above 1 the full model's advantage is gone", fontsize=10)
    fig.tight_layout()
    paths.append(save(fig, out / f"{job.name}-mismatch.png"))
    return paths
