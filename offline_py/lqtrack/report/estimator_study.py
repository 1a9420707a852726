"""What the 1 kHz estimator buys (`lqtrack demo estimator`): the rigorous LQ law on the
full model with position-only measurement (lq_estimated, 1 kHz) against the 100 Hz P + h laws on
the same noisy TR400 joint (examples/tr400_estimator.toml): corner deviation, ramp error, and
the noise sensitivity over a sweep of the encoder noise sigma, and the robustness when the
machine is not the model (each [truth] error of lqtrack.study.sweep alone, then a seeded Monte
Carlo of them together), every run through the compiled controller. Writes
`<job>-estimator.json`, `<job>-estimator.png` and `<job>-estimator-mismatch.png`."""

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
from lqtrack.study import sweep as sweeps
from lqtrack.study.sweep import Vary
from lqtrack.tables import write_tables

SIGMAS = (0.0, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3)  # rad, encoder noise of the sweep
# The machine's errors, each alone (issue #13 section 1): omega_h, zeta, K relative; the dead
# time in card samples (1 ms at the 1 kHz card, 10 ms at the 100 Hz one); Coulomb friction [V];
# an unmodelled second resonance omega_2 [rad/s] (zeta_2 = 0.05, the emulator's default).
MISMATCH = (Vary("omega_h", -0.3, 0.3), Vary("zeta", -0.3, 0.3), Vary("K", -0.3, 0.3),
            Vary("dead_time", 0, 2), Vary("friction", 0.0, 0.6), Vary("omega_2", 200.0, 800.0))
# ... and together, uniformly: the Monte Carlo of the errors
TOGETHER = (Vary("omega_h", -0.3, 0.3), Vary("zeta", -0.3, 0.3), Vary("K", -0.3, 0.3),
            Vary("dead_time", 0, 2))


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


def robustness(job: Job, tables: dict[str, Path], *, points: int = 7, samples: int = 200,
               seed: int = 1, workers: int | None = None) -> dict[str, Any]:
    """Every run of `job` (its tables in `tables`) on machines unlike the model, through
    lqtrack.study.sweep: each MISMATCH error alone on `points` values ("single"), and `samples`
    seeded draws of the TOGETHER errors at once. Rows as the sweep's; omega_2 = None where the
    machine has no second resonance."""
    single = sweeps.sweep(job, job.runs, tables, MISMATCH,
                          sweeps.design(MISMATCH, "single", points=points), workers=workers)
    for r in single:
        if not np.isfinite(r["omega_2"]):
            r["omega_2"] = None
    mc = sweeps.sweep(job, job.runs, tables, TOGETHER,
                      sweeps.design(TOGETHER, "monte_carlo", samples=samples, seed=seed),
                      workers=workers)
    summary = sweeps.summarize(mc, TOGETHER, job.runs, mode="monte_carlo", seed=seed)
    return {"single": single, "monte_carlo": {"summary": summary["laws"],
                                              "machines": summary["machines"], "seed": seed,
                                              "rows": mc}}


def at_model(v: Vary, row: dict[str, Any]) -> bool:
    """Whether every error of MISMATCH but v is at the model in this row."""
    return all((row[w.name] is None) if w.name == "omega_2" else row[w.name] == sweeps.base_value(w)
               for w in MISMATCH if w.name != v.name)


def mismatch_table(job: Job, single: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per error and value, each run's corner deviation, ramp error, overshoot, oscillations."""
    out = []
    for v in MISMATCH:
        mine = [r for r in single if at_model(v, r)]
        values = sorted({r[v.name] for r in mine if r[v.name] is not None}) or [None]
        if v.name == "omega_2":
            values = [None, *values]
        for x in dict.fromkeys(values):
            cell = {"error": v.name, "value": x, "runs": {}}
            for r in mine:
                if r[v.name] == x:
                    cell["runs"][r["run"]] = {m: r[m] for m in (*sweeps.METRICS, "faulted")}
            out.append(cell)
    return out


def format_mismatch(doc: dict[str, Any]) -> str:
    """The terminal table: each run's corner deviation [mrad] on the model, at each error's
    ends alone, and over the Monte Carlo (median / 90 % / worst)."""
    mm = doc["mismatch"]
    names = list(doc["runs"])
    lines = ["corner deviation [mrad] on machines unlike the model",
             f"{'machine':<22}" + "".join(f"{n:>22}" for n in names)]
    ends: dict[str, list[Any]] = {}
    for cell in mm["table"]:
        ends.setdefault(cell["error"], []).append(cell)
    first = MISMATCH[0]
    rows = [("the model", next(c for c in ends[first.name]
                                if c["value"] == sweeps.base_value(first)))]
    for v in MISMATCH:
        cells = [c for c in ends[v.name] if c["value"] is not None
                 and c["value"] != sweeps.base_value(v)]
        # both ends where the range spans the model, the far end where it starts there
        for c in cells[-1:] if sweeps.base_value(v) == v.lo else (cells[0], cells[-1]):
            x = c["value"]
            label = (f"{v.name} {100 * x:+.0f} %" if v.relative else f"{v.name} {x:g}")
            rows.append((label, c))
    for label, c in rows:
        lines.append(f"{label:<22}" + "".join(
            f"{1e3 * c['runs'][n]['corner_deviation']:>22.2f}" for n in names))
    mc = mm["monte_carlo"]
    cells = []
    for n in names:
        cd = mc["summary"][n]["corner_deviation"]
        cells.append(f"{1e3 * cd['median']:.1f}/{1e3 * cd['p90']:.1f}/{1e3 * cd['max']:.1f}")
    lines.append(f"{'Monte Carlo (' + str(mc['machines']) + ')':<22}"
                 + "".join(f"{c:>22}" for c in cells) + "  (median/90 %/worst)")
    return "\n".join(lines)


def study(job: Job, out: Path, *, workers: int | None = None) -> dict[str, Any]:
    """Run every law of `job` at its noise, on mismatched machines and over SIGMAS; write the
    JSON and the figures."""
    keys = ("max_corner_deviation", "ramp_error", "rms_error", "max_error", "peak_u")
    runs, logs, sweep = {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="lqtrack-estimator-") as tmp:
        work = Path(tmp)
        for run in job.runs:
            m, log = _run_one(job, run, work)
            runs[run.name] = {"label": run.label or run.name, "law": run.law,
                              "T": m["T"], **{k: m.get(k) for k in keys}}
            logs[run.name] = log
        tables = {run.name: work / f"{job.name}-{run.name}.lqt" for run in job.runs}
        robust = robustness(job, tables, workers=workers)
        for run in job.runs:  # (overwrites the tables: each sigma has its own filter)
            sweep[run.name] = [{"sigma": s, **{k: _run_one(_with_noise(job, s), run, work)[0]
                                               .get(k) for k in keys}} for s in SIGMAS]
    doc = {"job": job.name, "noise_std": job.hardware["noise_std"],
           "disturbance_std": job.hardware["disturbance_std"], "runs": runs, "sweep": sweep,
           "mismatch": {"vary": [{"name": v.name, "lo": v.lo, "hi": v.hi,
                                  "relative": v.relative} for v in MISMATCH],
                        "table": mismatch_table(job, robust["single"]),
                        "monte_carlo": {k: robust["monte_carlo"][k]
                                        for k in ("machines", "seed", "summary")},
                        "rows": robust["single"]}}
    outs = files.OutputSet([job.path])
    jpath = outs.add(out / f"{job.name}-estimator.json", "metrics")
    fpath = outs.add(out / f"{job.name}-estimator.png", "figure")
    mpath = outs.add(out / f"{job.name}-estimator-mismatch.png", "figure")
    with outs:
        outs.mkdir(out)
        files.write_text(jpath, json.dumps(doc, indent=1) + "\n", "metrics")
        _figure(job, runs, logs, sweep, fpath)
        _mismatch_figure(job, runs, robust["single"], mpath)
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


def _mismatch_figure(job: Job, runs: dict[str, Any], single: list[dict[str, Any]],
                     path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = (("corner_deviation", "corner deviation [mrad]", 1e3),
               ("ramp_error", "ramp error [mrad]", 1e3),
               ("overshoot", "overshoot [mrad]", 1e3))
    fig, axes = plt.subplots(len(metrics), len(MISMATCH), figsize=(16, 8), sharex="col",
                             squeeze=False)
    for j, v in enumerate(MISMATCH):
        mine = [r for r in single if at_model(v, r)]
        for n, name in enumerate(runs):
            pts = sorted((np.inf if r[v.name] is None else r[v.name], r)
                         for r in mine if r["run"] == name)
            if v.name == "omega_2":  # no resonance drawn at the right edge, as 1.2 x the range
                pts = [(v.hi * 1.2 if not np.isfinite(x) else x, r) for x, r in pts]
                pts.sort(key=lambda p: p[0])
            x = np.array([p[0] for p in pts]) * (100.0 if v.relative else 1.0)
            for i, (key, label, scale) in enumerate(metrics):
                y = np.array([np.nan if p[1][key] is None else p[1][key] * scale for p in pts])
                bad = np.array([bool(p[1]["faulted"]) for p in pts])
                ax = axes[i][j]
                ax.plot(x, y, "o-", ms=3, color=f"C{n}",
                        label=runs[name]["label"] if i == j == 0 else None)
                if bad.any():
                    ax.plot(x[bad], y[bad], "x", color="k", ms=7)
                if key != "overshoot":  # an overshoot is often exactly 0: linear
                    ax.set_yscale("log")
                ax.grid(alpha=0.3, which="both")
                if j == 0:
                    ax.set_ylabel(label)
        axes[-1][j].set_xlabel(
            f"machine {v.name} error [%]" if v.relative else
            {"dead_time": "dead time [card samples]", "friction": "Coulomb friction [V]",
             "omega_2": "omega_2 [rad/s] (right: none)"}[v.name])
    fig.legend(loc="upper center", ncol=len(runs), fontsize=8, bbox_to_anchor=(0.5, 0.965))
    fig.suptitle(f"{job.name}: the 1 kHz estimator + LQ and the 100 Hz P + h laws on machines "
                 "unlike the model (each error alone; x: faulted)", y=0.995, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    data = _png(fig)
    plt.close(fig)
    files.write_bytes(path, data, "figure")


def _png(fig: Any) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()
