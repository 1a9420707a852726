"""`lqtrack demo design`: the design examples end to end (examples/tr400_design.toml, the
TR400 saw-tooth to 10 mrad with the 10 V valve; examples/arm_design.toml, the §5 path to a 5 mm
corner zone; examples/tr400_corners.toml, per-corner tolerances by a time-varying Q(t)):
design, the designed job file, the compiled run, and a figure of the tolerance against the
predicted and the achieved deviation (per corner where the corners have their own)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import files
from lqtrack.design.contour import logged_deviation

EXAMPLES = ("tr400_design", "arm_design", "tr400_corners")


def figure(path: Path, d: Any, t: np.ndarray, dev: np.ndarray) -> Path:
    from lqtrack.report.plots import plt, save

    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    u = d.job.unit
    ax.plot(d.t, d.deviation, lw=1.2, label="predicted (19)")
    ax.plot(t, dev, lw=0.8, ls="--", label="compiled run")
    ax.axhline(d.spec.tolerance, color="k", lw=1.0, ls=":", label="tolerance")
    own = [r for r in d.rows if r.get("corner") in d.corner]
    for i, r in enumerate(own):  # each corner's own tolerance, over its neighbourhood
        ax.hlines(r["limit"], r["t"] - 0.25, r["t"] + 0.25, color="C3", lw=1.5,
                  label="corner's own tolerance" if i == 0 else None)
    for c in d.prediction.reference.corners:
        ax.axvline(c, color="0.8", lw=0.6, zorder=0)
    ax.set_ylabel(f"deviation [{u}]")
    ax.set_ylim(0.0, 1.35 * max(d.spec.tolerance, float(d.deviation.max())))  # room for the key
    ax.set_title(f"{d.job.name}: tolerance {d.spec.tolerance:g} {u}, "
                 f"{d.spec.family.label} = {d.bandwidth:.4g} {d.spec.family.unit}; cycle "
                 f"{d.cycle:.3g} s (given {d.cycle0:.3g} s)", fontsize=9)
    ax.legend(fontsize=8, loc="upper center", ncol=4)
    ax2.plot(d.t, d.rate, lw=1.0, color="C2")
    ax2.set_ylim(0.0, 1.05)
    ax2.set_ylabel("path speed\n/ as given")
    ax2.set_xlabel("t [s]")
    fig.tight_layout()
    return save(fig, path)


def corner_figure(path: Path, d: Any, t: np.ndarray, dev: np.ndarray) -> Path:
    """Per corner: its own tolerance against the predicted and the compiled run's deviation;
    below, the weight Q(t) / Q of the windows."""
    from lqtrack.design.corners import owner
    from lqtrack.report.plots import plt, save
    from lqtrack.solution.time_varying import window_scale

    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), gridspec_kw={"height_ratios": [3, 2]})
    u = d.job.unit
    rows = [r for r in d.rows if "corner" in r]
    own = owner(d.prediction.reference, min(dev.size, d.deviation.size))
    x = np.arange(len(rows))
    tol = [r["limit"] for r in rows]
    got = [float(dev[: own.size][own == r["corner"]].max(initial=0.0)) for r in rows]
    ax.bar(x, tol, width=0.6, color="0.85", edgecolor="k", lw=0.8, label="tolerance")
    ax.plot(x, [r["predicted"] for r in rows], "o", color="C0", label="predicted (19)")
    ax.plot(x, got, "x", color="C3", ms=8, mew=1.5, label="compiled run")
    ax.set_xticks(x, [f"{r['corner']}\n{r['t']:.2f} s" for r in rows])
    ax.set_ylabel(f"deviation [{u}]")
    ax.set_title(f"{d.job.name}: each corner against its own tolerance "
                 f"({d.spec.family.label} = {d.bandwidth:.4g}"
                 f"{' ' + d.spec.family.unit if d.spec.family.unit else ''} and Q(t))",
                 fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    ax2.plot(d.t, window_scale(d.t, d.q_windows), lw=1.0, color="C2")
    ax2.set_yscale("log")
    ax2.set_ylabel("Q(t) / Q")
    ax2.set_xlabel("t [s]")
    for c in d.prediction.reference.corners:
        ax2.axvline(c, color="0.8", lw=0.6, zorder=0)
    fig.tight_layout()
    return save(fig, path)


def run_design_demo(out: Path) -> list[dict[str, Any]]:
    """Design, write, run and plot each example into `out`; returns one summary per example
    (the specification table text, the worst achieved deviation, the files)."""
    from lqtrack.demo import job_path
    from lqtrack.design.search import design
    from lqtrack.design.table import format_spec
    from lqtrack.design.toml_out import designed_toml
    from lqtrack.run.pipeline import load_job, run
    from lqtrack.run.runner import read_log

    done = []
    for name in EXAMPLES:
        src = job_path(name)
        job = load_job(src, design=False)
        d = design(job)
        target = out / f"{name}.designed.toml"
        text = bytes(files.read_input(src, "job file", files.MAX_JOB_BYTES)).decode("utf-8-sig")
        with files.OutputSet([src]) as outs:
            outs.add(target, "designed job")
            outs.mkdir(out)
            outs.write_text(target, designed_toml(d, text), "designed job")
        logs = run(d.job, out)
        spec_run = d.spec.run.name
        t, dev = logged_deviation(d.job, read_log(logs[spec_run]))
        figs = [figure(out / f"{name}-design.png", d, t, dev)]
        if d.corner:
            figs.append(corner_figure(out / f"{name}-corners.png", d, t, dev))
        done.append({"name": name, "table": format_spec(d), "achieved": float(dev.max()),
                     "tolerance": d.spec.tolerance, "unit": d.job.unit,
                     "files": [target, logs[spec_run], *figs]})
    return done
