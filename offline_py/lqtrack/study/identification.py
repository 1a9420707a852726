"""`lqtrack identify` end to end: excite the machine under the P servo, fit the sampled model
on one experiment, validate it on a fresh one (another excitation, other noise), and make the
identified job: the original with [plant] replaced by the estimates."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job
from lqtrack.study import excitation
from lqtrack.study.closed_loop import experiment, servo_run
from lqtrack.study.identify import (
    PARAMS,
    Data,
    Fit,
    data_from_log,
    fit,
    fit_percent,
    simulate,
    start_from,
)
from lqtrack.study.job_text import replace_plant


@dataclass
class Identification:
    fit: Fit
    validation_fit_percent: float
    estimation: Data
    validation: Data
    validation_yhat: np.ndarray
    settings: dict[str, Any]

    def report(self) -> dict[str, Any]:
        """The fit report (JSON): estimates, standard errors, 3σ intervals, fits."""
        f = self.fit
        return {"model": "hydraulic (7)-(9), exact ZOH, output error", **self.settings,
                "estimate": f.estimate, "stderr": f.stderr,
                "interval_3sigma": {k: [f.estimate[k] - 3 * f.stderr[k],
                                        f.estimate[k] + 3 * f.stderr[k]] for k in PARAMS},
                "correlation": {"params": list(PARAMS), "matrix": f.correlation},
                "dead_time": f.dead_time, "ssr_per_dead_time": {str(k): v for k, v in
                                                                 f.costs.items()},
                "rms_residual": f.rms_residual, "estimation_fit_percent": f.fit_percent,
                "validation_fit_percent": self.validation_fit_percent,
                "samples": {"estimation": len(self.estimation.y),
                            "validation": len(self.validation.y)}}


def experiments(job: Job, run: Any, seconds: float, kind: str, seed: int) -> tuple[Data, Data]:
    """The closed-loop experiments under the P servo `run`: estimation on excitation `seed`,
    validation on `seed + 1` (and card noise seed + 1)."""
    hw = job.run_hardware(run)

    def excite(s: int) -> Any:
        if kind == "chirp":
            return excitation.chirp(job, run, seconds)
        return excitation.prbs(job, run, seconds, seed=s)

    est = data_from_log(job, run, experiment(job, run, excite(seed), seed=hw["seed"]))
    val = data_from_log(job, run, experiment(job, run, excite(seed + 1), seed=hw["seed"] + 1))
    return est, val


def identify(job: Job, *, seconds: float = 20.0, kind: str = "prbs", seed: int = 1,
             max_delay: int = 0) -> Identification:
    """Estimation on excitation `seed`, validation on `seed + 1` (and card noise seed + 1)."""
    if job.plant["kind"] != "hydraulic":
        raise InputError(f"{job.path}: identification fits the hydraulic joint (7)-(9); this "
                         f"plant is {job.plant['kind']!r}")
    run = servo_run(job)
    est, val = experiments(job, run, seconds, kind, seed)
    start = start_from(job)
    f = fit(est, start, max_delay=max_delay)
    yv = simulate(f.estimate, val.v, val.T, f.dead_time)
    settings = {"job": job.name, "servo_run": run.name, "excitation": kind,
                "seconds": seconds, "seed": seed, "max_delay": max_delay,
                "start": start}
    return Identification(f, fit_percent(val.y, yv), est, val, yv, settings)


def identified_job_text(job: Job, ident: Identification) -> str:
    """The job file with [plant] = the estimates; [truth] the machine the job described (the
    original [plant] where its [truth] was silent), so the new job runs on the same machine."""
    text = job.path.read_text(encoding="utf-8-sig")
    f = ident.fit
    plant = {"kind": "hydraulic", **{k: f.estimate[k] for k in PARAMS}}
    machine = {k: job.truth.get(k, job.plant[k]) for k in PARAMS}
    truth = {**machine, **{k: v for k, v in job.truth.items() if k not in PARAMS}}
    comment = (f"identified by lqtrack identify from {job.path.name} (report: "
               f"{job.name}.identify.json): 1σ " +
               ", ".join(f"{k} ± {f.stderr[k]:.3g}" for k in PARAMS) +
               (f"; dead time {f.dead_time} ticks" if f.dead_time else ""))
    return replace_plant(text, plant, truth, comment)


def asjson(ident: Identification) -> dict[str, Any]:
    return {**ident.report(), "fit": asdict(ident.fit)}
