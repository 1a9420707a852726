"""What the 1 kHz estimator buys (`lqtrack demo estimator`): the rigorous LQ law on the
full model with position-only measurement (lq_estimated, 1 kHz) against the 100 Hz P + h laws on
the same noisy TR400 joint (examples/tr400_estimator.toml): corner deviation, ramp error, and
the noise sensitivity over a sweep of the encoder noise sigma, every run through the compiled
controller. Writes `<job>-estimator.json` and `<job>-estimator.png`."""

from __future__ import annotations

import json
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import _runtime, files
from lqtrack.job.jobs import Job, RunSpec
from lqtrack.job.plant_config import plant_toml
from lqtrack.report.summary import run_metrics
from lqtrack.run.pipeline import build_reference, tables_for
from lqtrack.tables import write_tables

SIGMAS = (0.0, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3)  # rad, encoder noise of the sweep


def _run_one(job: Job, run: RunSpec, work: Path) -> tuple[dict[str, Any], Any]:
    """One run through the compiled controller: its metrics and its log columns."""
    reference = build_reference(job)
    tab = tables_for(job, run, reference)
    path = work / f"{job.name}-{run.name}.lqt"
    write_tables(path, tab)
    sense = "estimate" if run.law == "lq_estimated" else "outputs"
    hil = _runtime.Hil(path, plant_text=plant_toml(job, run, axes=reference.J, sense=sense),
                       name=f"{run.name}.plant.toml")
    log = hil.run()
    ref = reference if tab.T == job.T else build_reference(replace(job, T=tab.T))
    return run_metrics(replace(job, T=tab.T), run, ref, log), log


def _with_noise(job: Job, sigma: float) -> Job:
    return replace(job, hardware={**job.hardware, "noise_std": sigma})


def study(job: Job, out: Path) -> dict[str, Any]:
    """Run every law of `job` at its noise and over SIGMAS; write the JSON and the figure."""
    keys = ("max_corner_deviation", "ramp_error", "rms_error", "max_error", "peak_u")
    runs, logs, sweep = {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="lqtrack-estimator-") as tmp:
        work = Path(tmp)
        for run in job.runs:
            m, log = _run_one(job, run, work)
            runs[run.name] = {"label": run.label or run.name, "law": run.law,
                              "T": m["T"], **{k: m.get(k) for k in keys}}
            logs[run.name] = log
        for run in job.runs:
            sweep[run.name] = [{"sigma": s, **{k: _run_one(_with_noise(job, s), run, work)[0]
                                               .get(k) for k in keys}} for s in SIGMAS]
    doc = {"job": job.name, "noise_std": job.hardware["noise_std"],
           "disturbance_std": job.hardware["disturbance_std"], "runs": runs, "sweep": sweep}
    outs = files.OutputSet([job.path])
    jpath = outs.add(out / f"{job.name}-estimator.json", "metrics")
    fpath = outs.add(out / f"{job.name}-estimator.png", "figure")
    with outs:
        outs.mkdir(out)
        files.write_text(jpath, json.dumps(doc, indent=1) + "\n", "metrics")
        _figure(job, runs, logs, sweep, fpath)
    return doc


def _figure(job: Job, runs: dict[str, Any], logs: dict[str, Any], sweep: dict[str, Any],
            path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    apex = 2.0  # the first corner of the saw-tooth (t_start + amplitude / velocity)
    for name, log in logs.items():
        t = np.asarray(log["t"], float)
        e = np.asarray(log["r0"], float) - np.asarray(log["ytrue0"], float)
        sel = (t > apex - 0.4) & (t < apex + 0.8)
        ax1.plot(t[sel], 1e3 * e[sel], label=runs[name]["label"])
    ax1.set(xlabel="t [s]", ylabel="r - q [mrad]", title="Tracking error at the corner t = 2 s")
    ax1.axvline(apex, color="0.7", lw=0.8)
    ax1.legend(fontsize=8)
    for name, rows in sweep.items():
        s = np.array([max(r["sigma"], 3e-6) for r in rows])
        ax2.loglog(s, [1e3 * r["rms_error"] for r in rows], "o-", label=runs[name]["label"])
    ax2.set(xlabel="encoder noise sigma [rad] (0 plotted at 3e-6)", ylabel="RMS r - q [mrad]",
            title="Noise sensitivity")
    ax2.legend(fontsize=8)
    fig.suptitle(f"{job.name}: 1 kHz estimator + rigorous LQ against the 100 Hz P + h laws")
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    files.write_bytes(path, data, "figure")


def _png(fig: Any) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()
