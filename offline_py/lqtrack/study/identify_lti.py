"""The general LTI option of `lqtrack identify` (`--model lti`): the closed-loop experiment of
the hydraulic fit, identified by subspace (lqtrack.study.subspace) instead of the model
(7)-(9): the loop r -> (y, v) by PO-MOESP, the plant v -> y from it, of a given order or the
one its singular values show; the continuous model in the basis (y, y', ...) for a job with
`kind = "lti"` and law `lq`; the validation fit on fresh data."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.study import subspace
from lqtrack.study.identify import Data, fit_percent


@dataclass
class LtiFit:
    """The identified plant (sampled, and continuous in the output basis) and its fits."""

    plant: subspace.StateSpace
    A: np.ndarray  # continuous, x = (y, y', ...): the job's [plant] A, B, D
    B: np.ndarray
    D: np.ndarray
    singular_values: np.ndarray
    fit_percent: float
    validation_fit_percent: float = float("nan")
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def order(self) -> int:
        return self.plant.order

    def poles(self) -> np.ndarray:
        """The continuous poles, eigenvalues of A [1/s]."""
        return np.linalg.eigvals(self.A)

    def report(self) -> dict[str, Any]:
        poles = sorted(self.poles(), key=lambda z: (abs(z), z.imag))
        return {"model": "general LTI, PO-MOESP on the closed loop r -> (y, v), the plant "
                         "v -> y from it", **self.settings, "order": self.order,
                "singular_values": self.singular_values[:12].tolist(),
                "A": self.A.tolist(), "B": self.B.tolist(), "D": self.D.tolist(),
                "sampled": {"A": self.plant.A.tolist(), "B": self.plant.B.tolist(),
                            "C": self.plant.C.tolist(), "D": self.plant.D.tolist(),
                            "T": self.plant.T},
                "poles": [[float(z.real), float(z.imag)] for z in poles],
                "resonances": resonances(self.poles()),
                "estimation_fit_percent": self.fit_percent,
                "validation_fit_percent": self.validation_fit_percent}


def resonances(poles: np.ndarray) -> list[dict[str, float]]:
    """omega and zeta of each complex pole pair (upper half-plane), by omega."""
    out = [{"omega": float(abs(z)), "zeta": float(-z.real / abs(z))}
           for z in poles if z.imag > 1e-9]
    return sorted(out, key=lambda d: d["omega"])


def fit_lti(est: Data, val: Data, *, order: int | None = None, horizon: int = 15) -> LtiFit:
    """Subspace fit on `est`; the plant's output from `val`'s valve signal alone, from rest
    (the experiment starts at rest at 0), measured against `val`'s y."""
    if est.r is None or val.r is None:
        raise InputError("lti identification needs the servo's reference in the data")
    loop = subspace.moesp(est.r, np.column_stack([est.y, est.v]), est.T, order=order,
                          horizon=horizon)
    plant = subspace.plant_from_loop(loop.model)
    plant = subspace.StateSpace(plant.A, plant.B, plant.C, np.zeros((1, 1)), plant.T)
    A, B, D = subspace.continuous_observable(plant)
    yhat = plant.simulate(est.v)[:, 0]
    f = LtiFit(plant, A, B, D, loop.singular_values, fit_percent(est.y, yhat))
    f.validation_fit_percent = fit_percent(val.y, plant.simulate(val.v)[:, 0])
    return f


def identify_lti(job: Any, *, seconds: float = 20.0, kind: str = "prbs", seed: int = 1,
                 order: int | None = None) -> tuple[LtiFit, Data, Data]:
    """The experiments of lqtrack.study.identification.identify (estimation on excitation
    `seed`, validation on `seed + 1` with card noise seed + 1), fitted by subspace."""
    from lqtrack.study.closed_loop import servo_run
    from lqtrack.study.identification import experiments

    run = servo_run(job)
    if job.run_hardware(run)["delay"]:
        raise InputError(f"{job.path}: --model lti: the P servo with hardware.delay does not "
                         "pass the reference straight to the valve; run it without the delay")
    est, val = experiments(job, run, seconds, kind, seed)
    f = fit_lti(est, val, order=order)
    f.settings = {"job": job.name, "servo_run": run.name, "excitation": kind,
                  "seconds": seconds, "seed": seed, "order_given": order,
                  "samples": {"estimation": len(est.y), "validation": len(val.y)}}
    return f, est, val


def lti_job_text(job: Any, f: LtiFit) -> str:
    """The job with [plant] = the identified continuous model (kind "lti"), its runs replaced
    by one law `lq` run (full-state LQ (13), Q = Kp^2 and P = 1 as (40), on the state
    (y, y', ...)). [truth]: the machine (7)-(9) in that same state where it is the plain
    hydraulic joint and the order is 3; otherwise none (the run then drives the model)."""
    from lqtrack.job.jobs import servo_gain
    from lqtrack.study.closed_loop import servo_run

    text = job.path.read_text(encoding="utf-8-sig")
    mat = {"A": f.A, "B": f.B, "D": f.D}
    plant = {"kind": "lti", **{k: [[float(x) for x in row] for row in m] for k, m in mat.items()}}
    machine = {**{k: job.plant[k] for k in ("omega_h", "zeta", "K")}, **job.truth}
    truth: dict[str, Any] = {}
    plain = set(machine) == {"omega_h", "zeta", "K"} and not job.hardware.get("valve_asymmetry")
    if plain and f.order == 3:
        w, z, K = machine["omega_h"], machine["zeta"], machine["K"]
        truth = {"A": [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -w * w, -2.0 * z * w]],
                 "B": [[0.0], [0.0], [K * w * w]], "D": [[1.0, 0.0, 0.0]]}
    Kp = servo_gain(job, servo_run(job))
    resn = "; ".join(f"omega {r['omega']:.4g} rad/s, zeta {r['zeta']:.3g}"
                     for r in resonances(f.poles()))
    comment = (f"identified by lqtrack identify --model lti from {job.path.name} (report: "
               f"{job.name}.identify.json): order {f.order}, state (y, y', ...); validation "
               f"fit {f.validation_fit_percent:.2f} %" + (f"; {resn}" if resn else "")
               + ("" if truth else "\n[truth] omitted: the machine is not this model in "
                  "this state, so the run drives the identified model itself"))
    runs = (f'[[run]]\nname = "lq"\nlaw = "lq"\ntitle = "Full-state LQ tracking (13) on '
            f'the identified model"\nQ = {float(Kp) ** 2!r}\nP = 1.0\nmethod = "discrete"\n')
    from lqtrack.study.job_text import rekey, replace_plant

    text = replace_plant(text, plant, truth, comment, runs=runs)
    # an lti plant has no valve: its limit becomes the controller's output clamp
    return rekey(text, "hardware", {"valve_limit": "output_limit", "valve_asymmetry": None},
                 "the valve limit of the identified machine, as the controller's clamp")
