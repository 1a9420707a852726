"""The [design] section read against its job: the run designed, what its bandwidth means for the
run's law family, and the limits with the margin (docs/job-format.md, "[design]")."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job, RunSpec, did_you_mean
from lqtrack.solution.laws import weights

P_LAWS = ("p", "p_velff", "lq_simplified", "lq_full")
U_LIMITS = ("valve_limit", "dac_limit", "output_limit")


@dataclass(frozen=True)
class Family:
    """What the searched bandwidth b is for the run's law: `servo` b = K·Kp (the P loop (44),
    Q = Kp^2 (40) where Q is not given); `omega` b = omega, q = omega^4 p on the double
    integrator (§4), Q = (omega/K)^2 P on the single integrator; `scale` b = c, Q = c·Q_given."""

    kind: str
    K: float = 1.0
    Q: float = 1.0
    P: float = 1.0
    double: bool = False

    @property
    def label(self) -> str:
        return {"servo": "K·Kp", "omega": "omega", "scale": "Q multiplier"}[self.kind]

    @property
    def unit(self) -> str:
        return "" if self.kind == "scale" else "rad/s"

    def run(self, run: RunSpec, b: float) -> RunSpec:
        """The run with bandwidth b."""
        if self.kind == "servo":
            return replace(run, Kp=b / self.K)
        return replace(run, Q=self.weight(b), P=self.P)

    def weight(self, b: float) -> float:
        if self.kind == "scale":
            return b * self.Q
        return b**4 * self.P if self.double else (b / self.K) ** 2 * self.P

    def rate(self, b: float) -> float:
        """The closed loop's corner frequency, rad/s (the time scale of its transients)."""
        if self.kind == "scale":
            return math.sqrt(b * self.Q / self.P) * self.K
        return b

    def keys(self, b: float) -> dict[str, float]:
        """The [[run]] keys that make the choice explicit in the designed job."""
        if self.kind == "servo":
            return {"Kp": b / self.K}
        return {"Q": self.weight(b), "P": self.P}


@dataclass(frozen=True)
class Limit:
    """One limit: `key` names it, `signal` is u (the control), tau (the arm's joint torques), v
    or a (the output's velocity, acceleration), qd (a URDF arm's joint speeds); `values` per
    axis (per joint for tau and qd); `power`: the signal scales about as (path speed)^power
    under time scaling; `names`: the joints' names, where the values are per joint."""

    key: str
    signal: str
    values: tuple[float, ...]
    power: float
    unit: str
    names: tuple[str, ...] = ()
    units: tuple[str, ...] = ()  # per joint, where they differ (a prismatic joint's N, m/s)

    def where(self, j: int) -> str:
        return f"joint {self.names[j]}" if self.names else f"axis {j}"

    def unit_of(self, j: int) -> str:
        return self.units[j] if self.units else self.unit


@dataclass(frozen=True)
class Spec:
    run: RunSpec
    family: Family
    tolerance: float
    limits: tuple[Limit, ...]
    timing: str
    margin: float
    # what the search holds the predicted deviation to: the tolerance, or less where the
    # compiled run on the emulated plant (not the model) showed more deviation than predicted
    target: float | None = None

    @property
    def held(self) -> float:
        return self.tolerance if self.target is None else self.target


def _run(job: Job, name: str | None) -> RunSpec:
    if name is not None:
        names = [r.name for r in job.runs]
        if name not in names:
            raise InputError(f"{job.path}: design.run: no [[run]] named {name!r}"
                             f"{did_you_mean(name, names)} (have {', '.join(names)})")
        run = job.run(name)
        if run.law == "two_step":
            raise InputError(f"{job.path}: design.run: run {name!r} has law 'two_step', whose "
                             "corner blend is not designed; name an LQ or P-servo run")
        return run
    for run in job.runs:
        if run.law != "two_step":
            return run
    raise InputError(f"{job.path}: [design]: no run to design (every [[run]] has law "
                     "'two_step'); add an LQ or P-servo run")


def design_runs(job: Job) -> list[str]:
    """The runs a job's [design] designs: design.run, else every run but 'two_step' ones."""
    name = (job.design or {}).get("run")
    if name is not None:
        return [_run(job, name).name]
    names = [r.name for r in job.runs if r.law != "two_step"]
    return names or [_run(job, None).name]


def family(job: Job, run: RunSpec) -> Family:
    pl = job.plant
    K = float(pl.get("K", 1.0))
    if run.law in P_LAWS:
        return Family("servo", K=K)
    Qg = run.Q if run.Q is not None else job.weights["Q"]
    _, P, _ = weights(job, replace(run, Q=1.0))
    if pl["kind"] in ("double_integrator", "two_link_arm", "urdf"):  # computed torque: (3)-(4)
        return Family("omega", P=P, double=True)
    if Qg is not None and Qg > 0.0:
        return Family("scale", K=K, Q=float(Qg), P=P)
    return Family("omega", K=K, P=P)


def _per_axis(job: Job, key: str, values: list[float], J: int) -> tuple[float, ...]:
    if len(values) == 1:
        return tuple(values) * J
    if len(values) != J:
        raise InputError(f"{job.path}: design.{key}: expected one value or {J} (one per axis), "
                         f"got {len(values)}")
    return tuple(values)


def read_spec(job: Job, J: int, name: str | None = None) -> Spec:
    """The job's [design] for a reference of J axes, for run `name` (default: design.run, else
    the first designable run)."""
    d: dict[str, Any] = job.design or {}
    run = _run(job, name or d.get("run"))
    hw = job.run_hardware(run)
    unit = job.unit
    limits: list[Limit] = []
    if d.get("u_max") is not None:
        limits.append(Limit("design.u_max", "u", _per_axis(job, "u_max", d["u_max"], J), 1.0,
                            job.u_unit))
    elif job.plant["kind"] != "urdf":  # a URDF arm's D/A carries torques: limited below
        given = [(hw[k], k) for k in U_LIMITS if hw.get(k) is not None and math.isfinite(hw[k])]
        if given:
            lim, key = min(given, key=lambda g: g[0])  # on a tie the first of U_LIMITS
            limits.append(Limit(f"hardware.{key}", "u", (lim,) * J, 1.0, job.u_unit))
        tau = hw.get("torque_limit")
        if tau is not None and math.isfinite(tau):
            limits.append(Limit("hardware.torque_limit", "tau", (tau,) * 2, 2.0, "N m"))
    if job.plant["kind"] == "urdf":  # joint torques (power 2) and speeds (power 1)
        limits += urdf_limits(job, hw)
    for key, sig, power, u in (("v_max", "v", 1.0, f"{unit}/s"), ("a_max", "a", 2.0,
                                                                    f"{unit}/s²")):
        if d.get(key) is not None:
            limits.append(Limit(f"design.{key}", sig, _per_axis(job, key, d[key], J), power, u))
    return Spec(run=run, family=family(job, run), tolerance=float(d["tolerance"]),
                limits=tuple(limits), timing=d.get("timing", "slow_where_needed"),
                margin=float(d.get("margin", 0.05)))


def urdf_limits(job: Job, hw: dict[str, Any]) -> list[Limit]:
    """A URDF arm's joint torque and speed limits (lqtrack.job.urdf_limits.joint_limits) as
    design limits, one value per joint; an unlimited joint is held to inf."""
    from lqtrack.job.urdf_job import arm_of
    from lqtrack.job.urdf_limits import joint_limits

    names = tuple(arm_of(job).joint_names)
    return [Limit(w.key, w.signal, w.values, 2.0 if w.signal == "tau" else 1.0, w.unit, names,
                  w.units) for w in joint_limits(job, hw)]
