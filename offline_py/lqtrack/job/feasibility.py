"""Feasibility of a job before anything runs: `lqtrack check JOB`, and the first step of
`lqtrack generate` (docs/job-format.md, "Feasibility").

Per run, in this order (a run refused at one step is not taken further):

1. numbers: every derived quantity of the job (omega_h^2, K omega_h^2, Kp, the Riccati
   inputs T Q and T P, the motion's duration in samples, ...) is finite and within
   [1/RANGE, RANGE], naming the keys (validate.computable);
2. size: the sample count and the table file's bytes, laid out as tables.encode_tables lays
   them out, against [job] max_table_mb and the readers' hard 4 GB limit, before the reference
   is built or anything is solved;
3. stability: the sampled closed loop the runtime closes (the plant model ZOH-discretised at T,
   the run's feedback, the one-sample delay as an extra state) has every eigenvalue inside the
   unit circle; for the P servo the refusal gives the continuous and the sampled bound on K*Kp;
4. limits: the control (19) the runtime will compute along the predicted trajectory stays
   inside valve_limit, dac_limit, output_limit and torque_limit (a warning instead with
   allow_saturation).

The heavy imports (scipy, the solver) happen only after the size step, so a job that is too
large is refused at the cost of reading it.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from lqtrack.errors import InputError, SolverError, with_context
from lqtrack.job.jobs import Job, RunSpec, servo_gain
from lqtrack.job.validate import RANGE, RICCATI_RANGE, computable
from lqtrack.model import references
from lqtrack.model.arm import joint_motion
from lqtrack.tables import ALIGN, DIR_ENTRY_SIZE, HEADER_SIZE, MAX_TABLE_BYTES, Tables, json_default

MB = 10**6  # max_table_mb counts decimal megabytes, as file managers show sizes
P_LAWS = ("p", "p_velff", "lq_simplified", "lq_full")
_STABLE = 1.0 - 1e-9  # a loop with |lambda| this close to 1 does not settle in any run length


class Infeasible(InputError):
    """One or more refusals, one line each (`lines`); the CLI prints every line."""

    def __init__(self, lines: Sequence[str]) -> None:
        super().__init__("\n".join(lines))
        self.lines = list(lines)


@dataclass
class RunReport:
    """What the checks found for one run (printed by `lqtrack check`)."""

    run: str
    samples: int | None = None
    table_bytes: int | None = None
    rho: float | None = None            # largest closed-loop eigenvalue modulus
    bound: str = ""                     # the sampled stability bound, where one is known
    peak: list[tuple[str, float, float, float, int]] = field(default_factory=list)
    joints: list[str] = field(default_factory=list)  # a URDF arm's peaks (job.urdf_limits)
    tables: Any = None  # the run's TableSource (lqtrack.table_stream)
    watch: Any = None  # its LimitWatch


# --------------------------------------------------------------------------- 1. numbers


def _run_key(job: Job, run: RunSpec, key: str) -> str:
    i = next(i for i, r in enumerate(job.runs) if r.name == run.name)
    return f"run[{i}].{key}"


def check_numbers(job: Job, runs: Sequence[RunSpec]) -> list[str]:
    """Refusals for derived quantities that overflow or leave the computable range: one line
    per offending key (the quantities derived from a key already refused are not repeated)."""
    pl, T, out = job.plant, job.T, []
    refused: set[str] = set()

    def need(value: float, what: str, keys: str, advice: str, limit: float = RANGE) -> None:
        names = {k.split(" = ")[0].strip() for k in keys.split(", ")}
        if names & refused:
            return
        msg = computable(value, what, keys, advice, limit)
        if msg:
            refused.update(names)
            out.append(f"{job.path}: {msg}")

    kind = pl["kind"]
    if kind == "hydraulic":
        w, z, K = pl["omega_h"], pl["zeta"], pl["K"]
        keys = f"plant.omega_h = {w:g}"
        advice = "expected omega_h in rad/s"
        need(w * T, "omega_h·T", keys, advice)
        need(w * w, "omega_h²", keys, advice)
        need(2.0 * z * w, "2·zeta·omega_h", keys, advice)
        need(K * w * w, "K·omega_h²", f"plant.K = {K:g}, {keys}", "expected K in rad/s per "
             "valve unit and omega_h in rad/s")
    if "K" in pl and kind != "hydraulic":
        need(pl["K"] * T, "K·T", f"plant.K = {pl['K']:g}", "expected K in output units/s "
             "per input unit")
    if kind == "two_link_arm":
        for key in ("l1", "l2", "m1", "m2", "lc1", "lc2"):
            need(pl[key], key, f"plant.{key} = {pl[key]:g}", "expected m and kg")
        for i in ("1", "2"):
            need(pl["m" + i] * pl["l" + i] ** 2, f"m{i}·l{i}²",
                 f"plant.m{i} = {pl['m' + i]:g}, plant.l{i} = {pl['l' + i]:g}",
                 "expected m and kg")
    for r in runs:
        hw = job.run_hardware(r)
        for key in ("valve_limit", "torque_limit", "output_limit", "dac_limit", "quantization",
                    "noise_std"):
            v = hw.get(key)
            if v:
                need(v, "the value", f"hardware.{key} = {v:g}",
                     "expected a value in the control's or the output's units")
        if hw["dac_limit"] is not None:
            need(2.0 * hw["dac_limit"] / 2.0 ** hw["dac_bits"],
                 "the D/A range 2·dac_limit / 2^dac_bits", f"hardware.dac_limit = "
                 f"{hw['dac_limit']:g}", "expected volts")
    _reference_numbers(job, need)
    for r in runs:
        _weight_numbers(job, r, need)
    return out


def _reference_numbers(job: Job, need) -> None:
    ref = job.reference
    kind = ref["kind"]
    for key, v in ref.items():
        if isinstance(v, float) and v != 0.0 and key not in ("heading", "corner", "arc"):
            need(v, "the value", f"reference.{key} = {v:g}", "expected output units and s")
    if kind == "polyline":
        W = np.array(ref["waypoints"], dtype=float)
        big = float(np.abs(W).max())
        if big:
            need(big, "the largest coordinate", "reference.waypoints", "expected output units")
        with np.errstate(over="ignore", invalid="ignore"):
            L = float(np.sum(np.linalg.norm(np.diff(W, axis=0), axis=1)))
        need(L / ref["speed"] / job.T, "the motion's sample count",
             f"reference.waypoints, reference.speed = {ref['speed']:g}",
             "expected output units and output units/s")
    if kind == "sawtooth":
        with np.errstate(over="ignore"):
            n = 4.0 * ref["periods"] * (ref["amplitude"] / ref["velocity"]) / job.T
        need(n, "the motion's sample count 4·periods·amplitude/(velocity·T)",
             f"reference.amplitude = {ref['amplitude']:g}, reference.velocity = "
             f"{ref['velocity']:g}", "expected output units and output units/s")
    if kind == "line_arc":
        L = ref["first"] + ref["second"] + ref["R"] * abs(math.radians(ref["arc"])) + ref["third"]
        need(L / ref["speed"] / job.T, "the motion's sample count",
             f"reference.first, reference.second, reference.R, reference.third, "
             f"reference.speed = {ref['speed']:g}", "expected m and m/s")
    for key in ("t_start", "t_end"):
        if ref.get(key):
            need(ref[key] / job.T, f"{key}/T", f"reference.{key} = {ref[key]:g}",
                 "expected seconds")


def _weight_numbers(job: Job, run: RunSpec, need) -> None:
    from lqtrack.solution.laws import weights

    law = run.law
    Kp = None
    if law in P_LAWS or (law == "two_step" and job.plant["kind"] != "two_link_arm"):
        Kp = servo_gain(job, run)
        given = run.Kp if run.Kp is not None else job.servo["bandwidth"]
        key = f"{_run_key(job, run, 'Kp') if run.Kp is not None else 'servo.bandwidth'} = {given:g}"
        K = job.plant.get("K", 1.0)
        need(Kp, "Kp", key, "expected Kp in valve units per output unit")
        need(Kp * K * job.T, "K·Kp·T", f"plant.K = {K:g}, {key}", "expected K·Kp in rad/s")
    if law in ("p", "p_velff") or (law == "two_step" and Kp is not None):
        return
    try:
        Q, P, S = weights(job, run, Kp)
    except InputError:
        return  # the solver names the missing weight
    keys = {}
    for name, v in (("Q", Q), ("P", P), ("S", S)):
        given = getattr(run, name)
        key = _run_key(job, run, name) if given is not None else (
            f"weights.{name}" if job.weights[name] is not None else
            "servo.bandwidth" if name == "Q" else name)
        keys[name] = f"{key} = {v:g}"
        if v != 0.0:
            direction = "lower" if abs(v) > 1.0 else "raise"
            need(v, "the value", keys[name], f"{direction} {name}")
            need(job.T * v, f"the Riccati input T·{name}", keys[name], f"{direction} {name}")
    if Q != 0.0:
        need(Q / P, "the Riccati weight ratio Q/P", f"{keys['Q']}, {keys['P']}",
             "lower Q or raise P" if Q > P else "raise Q or lower P", RICCATI_RANGE)


# ------------------------------------------------------------------------------- 2. size


def sample_count(job: Job) -> tuple[int, int] | None:
    """(N, J) of the job's reference on t_k = k T, computed as lqtrack.model.references builds it
    but without building it; None when only the builder can say (it then names the error)."""
    ref, T = job.reference, job.T
    kind = ref["kind"]
    t0 = 0.0
    if kind == "csv":
        return _csv_count(job)
    if job.time_scaling:  # slowed in windows: the builder counts (lqtrack.design)
        return None
    if kind == "sawtooth":
        J = 1
        t_motion = ref["t_start"] + 4.0 * ref["periods"] * (ref["amplitude"] / ref["velocity"])
    elif kind == "polyline":
        W = np.array(ref["waypoints"], dtype=np.float64)
        J = W.shape[1]
        t = ref["t_start"]
        for i in range(W.shape[0] - 1):
            t += float(np.linalg.norm(W[i + 1] - W[i])) / ref["speed"]
            if ref["dwell"] > 0.0 and i < W.shape[0] - 2:
                t += ref["dwell"]
        t_motion = t
    else:  # line_arc
        J = 2
        lengths = [ref["first"], ref["second"], ref["R"] * abs(math.radians(ref["arc"]))]
        lengths += [ref["third"]] if ref["third"] > 0.0 else []
        t_motion = float(ref["t_start"] + np.cumsum(lengths)[-1] / ref["speed"])
    if not math.isfinite(t_motion):
        return None
    t_end = references._end(ref["t_end"], t_motion, t0, T)
    return math.floor((t_end - t0) / T + 1e-9) + 1, J


def _csv_count(job: Job) -> tuple[int, int] | None:
    """First and last time of the CSV's data lines (from_csv checks the rest)."""
    path = job.csv_path()
    assert path is not None
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return None
    rows = [c for c in csv.reader(text.splitlines())
            if c and any(x.strip() for x in c) and not c[0].strip().startswith("#")]
    try:
        float(rows[0][0])
    except (ValueError, IndexError):
        rows = rows[1:]
    try:
        t_first, t_last = float(rows[0][0]), float(rows[-1][0])
    except (ValueError, IndexError):
        return None
    if not (math.isfinite(t_first) and math.isfinite(t_last)) or t_last - t_first < job.T:
        return None
    return math.floor((t_last - t_first) / job.T + 1e-9) + 1, len(rows[0]) - 1


def _provenance(job: Job, run: RunSpec) -> dict[str, Any]:
    """The provenance lqtrack.solution.laws (and lqtrack.solution.baseline) write for `run`."""
    from lqtrack.solution.laws import model_plant, provenance, weights

    law, kind = run.law, job.plant["kind"]
    if law in ("p", "p_velff"):
        return provenance(job, run, Kp=servo_gain(job, run))
    if law == "two_step":
        prov = provenance(job, run, blend=run.blend, feedforward=run.feedforward)
        if kind == "two_link_arm":
            Q, P, S = weights(job, run)
            return {**prov, "Q": Q, "P": P, "S": S}
        return {**prov, "Kp": servo_gain(job, run)}
    if law in ("lq_simplified", "lq_full"):
        Kp = servo_gain(job, run)
        Q, P, S = weights(job, run, Kp)
        model = "single_integrator" if law == "lq_simplified" else model_plant(job).name
        return provenance(job, run, Kp=Kp, Q=Q, P=P, S=S, method=run.method,
                          horizon=run.horizon, model=model)
    Q, P, S = weights(job, run)
    cons = job.constrained or {}
    if cons.get("run") == run.name:
        # law 7 records its optimum's costs, known only once solved: the longest numbers in
        # their place make the planned size an upper bound
        longest, axes = -1.2345678901234567e-300, len(cons["u_max"])
        return provenance(job, run, Q=Q, P=P, S=S, method="discrete", horizon=run.horizon,
                          u_max=[float(v) for v in cons["u_max"]],
                          constrained={"cost": [longest] * axes,
                                       "cost_unconstrained": [longest] * axes,
                                       "samples_at_limit": 2 ** 40, "windows": 2 ** 40})
    return provenance(job, run, Q=Q, P=P, S=S, method=run.method, horizon=run.horizon)


def layout(job: Job, run: RunSpec, N: int, J: int) -> dict[str, int]:
    """Dimensions of the run's table: law, J, n, nf, m, p, N, Ng, trajectory, model_size (and
    h = 0 where the table has no h section)."""
    kind, law = job.plant["kind"], run.law
    n_model = {"hydraulic": 3, "single_integrator": 1}.get(kind, 2)
    if kind == "lti":
        n_model = len(job.plant["A"])
    Ng = N if run.horizon == "finite" else 1
    if run.estimator is not None and law != "lq_estimated":  # p_estimated: n = the model's
        return {**layout(job, replace(run, estimator=None), N, J), "n": n_model, "est": 1}
    if law in ("p", "p_velff") or (law == "two_step" and kind != "two_link_arm"):
        return dict(J=J, n=1, nf=1, m=1, p=1, N=N, Ng=1, traj=0, model=0)
    if law == "lq_simplified":
        return dict(J=J, n=1, nf=1, m=1, p=1, N=N, Ng=1, traj=1, model=0)
    if law == "lq_full":
        return dict(J=J, n=n_model, nf=1, m=1, p=1, N=N, Ng=1, traj=1, model=0)
    if law == "lq_estimated":
        return dict(J=J, n=n_model, nf=n_model, m=1, p=1, N=N, Ng=Ng, traj=1, model=0, est=1)
    if law in ("lq", "lq_estimated"):
        # law 7 (the [constrained] run): no h, the trajectory is its optimum
        free = (job.constrained or {}).get("run") != run.name
        return dict(J=J, n=n_model, nf=n_model, m=1, p=1, N=N, Ng=Ng, traj=1, model=0, h=free)
    return dict(J=J, n=2, nf=2, m=1, p=1, N=N, Ng=Ng, traj=1, model=9)  # computed torque


def table_bytes(d: dict[str, int], provenance_bytes: int, itemsize: int = 8,
                plant_model_bytes: int = 0) -> int:
    """File size of a table with dimensions d, as tables.encode_tables lays it out: the header,
    the directory, then each section at the next multiple of ALIGN (docs/table-format.md), the
    provenance and (format 1.1) the plant_model text last."""
    J, n, nf, m, p, N, Ng = (d[k] for k in ("J", "n", "nf", "m", "p", "N", "Ng"))
    counts = [Ng * J * m * nf, J * m * p, J * m * p, N * J * p, N * J * m]
    if d.get("h", 1):
        counts.append(N * J * n)
    if d["traj"]:
        counts += [N * J * n, N * J * p, N * J * m]
    if d["model"]:
        counts.append(d["model"])
    # est_model, est_gain, est_period (format 1.2), written after the texts
    est = [J * (n + p) * (n + m), J * n * p, 1] if d.get("est") else []
    texts = 1 + (plant_model_bytes > 0)
    offset = _align(HEADER_SIZE + (len(counts) + texts + len(est)) * DIR_ENTRY_SIZE)
    for c in counts:
        offset = _align(offset + c * itemsize)
    end = offset + provenance_bytes
    if plant_model_bytes:
        end = _align(end) + plant_model_bytes
    for c in est:
        end = _align(end) + c * itemsize
    return end


def _align(x: int) -> int:
    return (x + ALIGN - 1) // ALIGN * ALIGN


def planned_bytes(job: Job, run: RunSpec, N: int, J: int, dtype: str = "float64") -> int:
    prov = json.dumps(_provenance(job, run), sort_keys=True, ensure_ascii=False,
                      allow_nan=False, default=json_default).encode("utf-8")
    from lqtrack.job.plant_config import plant_model

    return table_bytes(layout(job, run, N, J), len(prov), 8 if dtype == "float64" else 4,
                       len(plant_model(job, run, axes=J)))


def check_size(job: Job, run: RunSpec, N: int, J: int, dtype: str, report: RunReport
               ) -> str | None:
    size = planned_bytes(job, run, N, J, dtype)
    report.samples, report.table_bytes = N, size
    where = f"{job.path}: run {run.name!r}"
    what = (f"{N} samples of T = {job.T:g} s ({N * job.T:.6g} s) on {J} ax"
            f"{'is' if J == 1 else 'es'} make a table of {size / MB:.1f} MB ({size} bytes)")
    hint = ""
    if job.reference["kind"] == "csv":
        hint = f" ({job.csv_path()} spans {(N - 1) * job.T:.6g} s: are its times in ms, not s?)"
    if size > MAX_TABLE_BYTES:
        return (f"{where}: {what}, over the table readers' hard limit of {MAX_TABLE_BYTES} "
                f"bytes (4 GB){hint}: shorten the reference or raise job.T")
    limit = job.max_table_mb * MB
    if size > limit:
        return (f"{where}: {what}, over job.max_table_mb = {job.max_table_mb:g}{hint}: shorten "
                "the reference, raise job.T, or raise job.max_table_mb")
    return None


# -------------------------------------------------------------------------- 3. stability


def _zoh(job: Job) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The runtime's plant per axis, ZOH at T: the hydraulic joint (7)-(9), the single
    integrator, or the double integrator (the arm's task axes under computed torque)."""
    from lqtrack.solution.discrete import zoh
    from lqtrack.solution.laws import model_plant

    pl = model_plant(job)
    Ad, Bd = zoh(pl.A[None], pl.B[None], job.T)
    return Ad[0], Bd[0], pl.D


def closed_loop(Ad: np.ndarray, Bd: np.ndarray, Gx: np.ndarray, delay: bool) -> np.ndarray:
    """x_{k+1} = Ad x_k + Bd u_k with u_k = Gx x_k, or with delay u_k = w_k, w_{k+1} = Gx x_k
    (the runtime writes the output computed at tick k at tick k+1)."""
    if not delay:
        return Ad + Bd @ Gx
    n, m = Bd.shape
    Phi = np.zeros((n + m, n + m))
    Phi[:n, :n], Phi[:n, n:], Phi[n:, :n] = Ad, Bd, Gx
    return Phi


def spectral_radius(Phi: np.ndarray) -> float:
    return float(np.abs(np.linalg.eigvals(Phi)).max())


def sampled_kp_bound(Ad: np.ndarray, Bd: np.ndarray, D: np.ndarray, delay: bool,
                     Kp_hi: float) -> float | None:
    """The largest Kp < Kp_hi with a stable sampled P loop u = -Kp y (bisection; the stable
    set of the P servo is an interval (0, Kp*)); None if the loop is unstable at any Kp."""
    def stable(kp: float) -> bool:
        return spectral_radius(closed_loop(Ad, Bd, -kp * D, delay)) < _STABLE

    lo, hi = Kp_hi * 1e-6, Kp_hi
    if not stable(lo):
        return None
    for _ in range(60):  # find an unstable Kp above
        if not stable(hi):
            break
        lo, hi = hi, 2.0 * hi
    else:
        return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def check_p_loop(job: Job, run: RunSpec, report: RunReport) -> str | None:
    """The P servo (44), (46), (41), (47): u = -Kp y on the plant model, sampled."""
    Kp = servo_gain(job, run)
    hw = job.run_hardware(run)
    Ad, Bd, D = _zoh(job)
    rho = spectral_radius(closed_loop(Ad, Bd, -Kp * D, hw["delay"]))
    report.rho = rho
    pl, K, T = job.plant, job.plant.get("K", 1.0), job.T
    key = _run_key(job, run, "Kp") if run.Kp is not None else "servo.bandwidth"
    delay = ", with the one-sample delay" if hw["delay"] else ""
    kp_s = sampled_kp_bound(Ad, Bd, D, hw["delay"], max(Kp, 1.0 / (K * T)) * 4.0)
    cont = ""
    if pl["kind"] == "hydraulic":
        cont = f"the continuous bound K·Kp < 2·zeta·omega_h = {2 * pl['zeta'] * pl['omega_h']:.4g}"
    if kp_s is not None:
        report.bound = f"sampled bound K·Kp < {K * kp_s:.4g} rad/s"
    if rho < _STABLE:
        return None
    where = f"{job.path}: run {run.name!r}"
    if kp_s is None:
        return (f"{where}: a P loop on the position of the {pl['kind'].replace('_', ' ')} "
                f"(3)-(4) has no damping and is not stable for any Kp (largest sampled "
                f"closed-loop eigenvalue modulus {rho:.6g} at Kp = {Kp:g}): use law 'lq' "
                "(full state feedback)")
    bound = f"the sampled bound K·Kp < {K * kp_s:.4g} rad/s at T = {T:g} s{delay}"
    if cont:
        bound = f"{cont} rad/s, and {bound}"
    hint = " or plant.omega_h (in rad/s, not Hz)" if pl["kind"] == "hydraulic" else ""
    return (f"{where}: the sampled P loop is unstable: largest closed-loop eigenvalue modulus "
            f"{rho:.6g} >= 1 at K·Kp = {K * Kp:.6g} rad/s, breaking {bound}: lower {key}{hint}")


def check_gain_loop(job: Job, run: RunSpec, tables: Tables, report: RunReport) -> str | None:
    """Full-state LQ (13) or computed torque (34): the table's gain G_0 on the sampled model
    (the finite horizon's gain at the start, where it has converged to the steady one)."""
    hw = job.run_hardware(run)
    Ad, Bd, _ = _zoh(job)
    rho = 0.0
    G0 = tables.G0[0] if hasattr(tables, "G0") else tables.G[0]  # a TableSource or Tables
    for j in range(tables.J):
        rho = max(rho, spectral_radius(closed_loop(Ad, Bd, G0[j], hw["delay"])))
    report.rho = rho
    if rho < _STABLE:
        return None
    why = []
    if run.method == "continuous":
        why.append("method = 'discrete' (the gain for the sampled plant)")
    if hw["delay"]:
        why.append("hardware.delay = false")
    fix = "lower Q (the bandwidth) relative to P" + ("".join(f", or {w}" for w in why))
    return (f"{job.path}: run {run.name!r}: the sampled closed loop of the table's gain is "
            f"unstable: largest eigenvalue modulus {rho:.6g} >= 1 (T = {job.T:g} s, method = "
            f"{run.method!r}, delay = {str(hw['delay']).lower()}): {fix}")


# ----------------------------------------------------------------------------- 4. limits


def predicted_control(job: Job, run: RunSpec, tables: Tables
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The plant state x_k (N, J, n) and the control u_k (N, J, m) the runtime computes, on the
    plant model closed by the table's law from the runtime's initial state (at rest at zero;
    the arm on the path's first point): u_k = G y_k + F r_k + Kv (r_k - r_{k-1}) / T + u_ff_k
    (P laws, y = D x) or u_k = G_k x_k + u_ff_k; with delay, u_k reaches the plant at k+1."""
    from lqtrack.table_stream import from_tables

    loop = ClosedLoop(job, run, from_tables(tables))
    block = {"r": tables.r, "u_ff": tables.u_ff}
    if tables.Ng > 1:
        block["G"] = tables.G
    return loop.step(block)


class ClosedLoop:
    """The runtime's closed loop on the plant model (predicted_control), run block by block:
    step(block) takes the table rows of the next block and returns their (x, u), carrying the
    state and the previous reference sample to the next block."""

    def __init__(self, job: Job, run: RunSpec, src: Any) -> None:
        Ad, Bd, self.D = _zoh(job)
        self.delay = job.run_hardware(run)["delay"]
        self.src = src
        J = src.J
        n, m = Ad.shape[0], Bd.shape[1]
        self.n = n
        # where the emulated plant starts (PLANT.toml x0; the arm at rest on the path's first
        # point), set by the first block
        self.job = job
        self.x: np.ndarray | None = None
        if self.delay:
            Aa = np.zeros((J, n + m, n + m))
            Aa[:, :n, :n], Aa[:, :n, n:] = Ad, Bd
            Ba = np.zeros((J, n + m, m))
            Ba[:, n:] = np.eye(m)
            self.Ad, self.Bd = Aa, Ba
        else:
            self.Ad = np.ascontiguousarray(np.broadcast_to(Ad, (J, n, n)))
            self.Bd = np.ascontiguousarray(np.broadcast_to(Bd, (J, n, m)))
        self.r_prev: np.ndarray | None = None

    def _gain(self, G: np.ndarray) -> np.ndarray:
        if self.src.law in ("p_feedback", "fixed_feedback", "p_estimated"):
            G = np.einsum("gjmp,pn->gjmn", G, self.D)  # feedback on the measured output
        if not self.delay:
            return G
        Ga = np.zeros((*G.shape[:3], self.Ad.shape[1]))
        Ga[..., : self.n] = G
        return Ga

    def step(self, block: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        from lqtrack.solution.discrete import simulate

        src, r = self.src, block["r"]
        T = src.T
        if self.x is None:  # the first block: the initial state
            from lqtrack.solution.laws import initial_state

            J = src.J
            self.x = np.zeros((J, self.Ad.shape[1]))
            if src.law in ("computed_torque", "urdf_torque"):  # at rest on the path's start
                self.x[:, 0] = r[0, :, 0]
            else:
                self.x[:, : self.n] = initial_state(self.job, _Grid(r))
        c = np.array(block["u_ff"], dtype=np.float64)
        if src.law in ("p_feedback", "fixed_feedback", "p_estimated"):
            first = r[:1] if self.r_prev is None else self.r_prev[None]
            rp = np.concatenate([first, r[:-1]])
            c += np.einsum("jmp,kjp->kjm", src.F, r) + np.einsum(
                "jmp,kjp->kjm", src.Kv, (r - rp) / T)
        G_ = self._gain(block["G"] if "G" in block else src.G0)
        L, J = r.shape[0], r.shape[1]
        ks = np.zeros(J, dtype=int)
        if G_.shape[0] > 1:  # the leading part of the block with the block's first gain
            for j in range(J):
                moved = np.any(G_[:, j] != G_[0, j], axis=(1, 2))
                ks[j] = int(np.argmax(moved)) if moved.any() else L - 1
        x = simulate(self.Ad, self.Bd, G_, c, self.x, ks)
        if G_.shape[0] == 1:
            u = np.einsum("jmn,kjn->kjm", G_[0], x) + c
        else:
            u = np.einsum("kjmn,kjn->kjm", G_, x) + c
        self.x = np.einsum("jab,jb->ja", self.Ad, x[-1]) + np.einsum(
            "jam,jm->ja", self.Bd, u[-1])
        self.r_prev = r[-1].copy()
        return x[..., : self.n], u


class _Grid:
    """The reference as the tables hold it, r (N, J, p): what initial_state reads."""

    def __init__(self, r: np.ndarray) -> None:
        self.r, self.N, self.J = r, r.shape[0], r.shape[1]


def arm_torques(job: Job, tables: Tables, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Joint torques (N, 2) of computed torque (34)-(38) along the predicted task trajectory:
    tau = M(q) J^-1 (u - Jdot qdot) + c(q, qdot) + g(q) with the table's arm model."""
    l1, l2, m1, m2, lc1, lc2, I1, I2, g = (float(v) for v in tables.model)
    q, qd, qdd = joint_motion(l1, l2, job.plant["elbow"], x[:, :, 0], x[:, :, 1], u[:, :, 0],
                              clip=True)
    q2 = q[:, 1]
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q2)
    m22 = m2 * lc2**2 + I2
    h0 = m2 * l1 * lc2
    cq2 = np.cos(q2)
    m11 = m1 * lc1**2 + I1 + m2 * (l1 * l1 + 2 * l1 * lc2 * cq2) + m22
    m12 = m22 + h0 * cq2
    h = h0 * np.sin(q2)
    tau1 = m11 * qdd[:, 0] + m12 * qdd[:, 1] - h * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2) \
        + g * ((m1 * lc1 + m2 * l1) * c1 + m2 * lc2 * c12)
    tau2 = m12 * qdd[:, 0] + m22 * qdd[:, 1] + h * qd[:, 0] ** 2 + g * m2 * lc2 * c12
    return np.stack([tau1, tau2], -1)


def urdf_signals(job: Job, tables: Tables, x: np.ndarray, u: np.ndarray
                 ) -> dict[str, np.ndarray]:
    """A URDF arm's joint torques 'tau' and speeds 'qd' (N, nv) of law 10 along the predicted
    trajectory (lqtrack.job.urdf_limits.JointMotion: pinocchio's rnea)."""
    from lqtrack.job.urdf_limits import JointMotion

    return JointMotion(job, tables)(0, x, u)


def check_limits(job: Job, run: RunSpec, tables: Tables, report: RunReport) -> list[str]:
    from lqtrack.table_stream import from_tables

    watch = LimitWatch(job, run, from_tables(tables))
    if watch.limits:
        for k0, block in watch.src.blocks(watch.src.N):
            watch(k0, block)
    return watch.finish(report)


class LimitWatch:
    """The predicted control against the hardware limits, block by block: call it with each
    block of the table (it is write_source's on_block), then finish(report) gives the
    refusals (or warnings)."""

    def __init__(self, job: Job, run: RunSpec, src: Any) -> None:
        hw = job.run_hardware(run)
        keys = ("valve_limit", "dac_limit", "output_limit", "torque_limit")
        self.job, self.run, self.src = job, run, src
        # the runtime runs job.duration, not the whole table
        self.rows = src.N if job.duration is None else max(
            1, min(src.N, math.floor(job.duration / src.T + 1e-9)))
        self.urdf = None
        if src.law == "urdf_torque":  # per-joint torques and speeds (lqtrack.job.urdf_limits)
            from lqtrack.job.urdf_limits import UrdfWatch

            self.urdf = UrdfWatch(job, run, src, self.rows)
            self.limits: list[Any] = self.urdf.limits
        else:
            self.limits = [(k, hw[k]) for k in keys if hw.get(k) is not None]
        self.loop = ClosedLoop(job, run, src) if self.limits else None
        self.best: tuple[float, float, int, int] | None = None  # |v|, v, k, j

    def __call__(self, k0: int, block: dict[str, np.ndarray]) -> None:
        if self.loop is None or k0 >= self.rows:
            return
        x, u = self.loop.step(block)
        if self.urdf is not None:
            self.urdf(k0, x, u)
            return
        if self.src.law == "computed_torque":
            v = arm_torques(self.job, self.src, x, u)
        else:
            v = u[:, :, 0]
        v = v[: self.rows - k0]
        a = np.abs(v)
        k, j = np.unravel_index(int(np.argmax(a)), a.shape)
        if self.best is None or a[k, j] > self.best[0]:
            self.best = (float(a[k, j]), float(v[k, j]), int(k0 + k), int(j))

    def finish(self, report: RunReport) -> list[str]:
        if self.urdf is not None:
            return self.urdf.finish(report)
        if self.best is None:
            return []
        peak, value, k, j = self.best
        job, run = self.job, self.run
        if self.src.law == "computed_torque":
            unit, what = "N m", "joint"
        else:
            unit, what = job.u_unit or "(units of u)", "axis"
        t = self.src.t0 + k * self.src.T
        out = []
        for key, lim in self.limits:
            report.peak.append((key, peak, float(lim), float(t), int(j)))
            if peak > lim * (1.0 + 1e-12):
                out.append(f"{job.path}: run {run.name!r}: the reference asks {value:.3g} {unit} "
                           f"at t = {t:.3f} s on {what} {j}; hardware.{key} = {lim:g} {unit}: "
                           "slow the reference or raise the limit")
        return out


# ------------------------------------------------------------------------------ all steps


def check(job: Job, runs: Sequence[RunSpec], *, allow_saturation: bool = False,
          dtype: str = "float64", limits_later: bool = False
          ) -> tuple[list[RunReport], list[str]]:
    """Every check for `runs` of `job`; returns the per-run reports (with each run's tables as
    a lqtrack.table_stream.TableSource, not yet made) and the saturation warnings, or raises
    Infeasible with one line per refusal. limits_later: the limits are not checked here but
    left to each report's `watch` (LimitWatch), for the writer to run over the blocks it
    writes (one pass over the samples instead of two)."""
    lines = check_numbers(job, runs)
    if lines:
        raise Infeasible(lines)
    reports = [RunReport(r.name) for r in runs]
    # Each run on its own grid: lq_estimated's is the estimator's rate (jobs.control_period).
    rjobs = [_run_job(job, r) for r in runs]
    counts = [sample_count(rj) for rj in rjobs]
    lines = [m for r, rj, c, rep in zip(runs, rjobs, counts, reports, strict=True)
             if c is not None and (m := check_size(rj, r, *c, dtype, rep))]
    if lines:
        raise Infeasible(lines)
    from lqtrack.run.pipeline import build_reference, source_for, tables_for

    reference = build_reference(job)
    if job.plant["kind"] == "urdf":  # the path's inverse kinematics, refused naming its time
        from lqtrack.job.urdf_job import start_pose

        start_pose(job, reference)
    refs = [reference if rj is job else build_reference(rj) for rj in rjobs]
    lines = [m for r, rj, c, rf, rep in zip(runs, rjobs, counts, refs, reports, strict=True)
             if c is None and (m := check_size(rj, r, rf.N, rf.J, dtype, rep))]
    if lines:  # the CSV's count, now that the builder has read it
        raise Infeasible(lines)
    warnings: list[str] = []
    for run, rjob, rep in zip(runs, rjobs, reports, strict=True):
        p_loop = run.law in P_LAWS or (run.law == "two_step"
                                       and rjob.plant["kind"] != "two_link_arm")
        if p_loop and (msg := check_p_loop(rjob, run, rep)):
            lines.append(msg)
            continue
        try:
            # laws 8, 9 are made whole, on the run's own grid; the others block by block
            src = (tables_for(rjob, run, reference) if run.estimator is not None
                   else source_for(job, run, reference))
        except (InputError, SolverError) as exc:
            lines.append(_in_run(rjob, run, exc))
            continue
        rep.tables = src
        if not p_loop and (msg := check_gain_loop(rjob, run, src, rep)):
            lines.append(msg)
            continue
        if run.estimator is not None or isinstance(src, Tables):  # made whole (laws 7, 8, 9)
            sat = check_limits(rjob, run, src, rep)
        else:
            rep.watch = LimitWatch(job, run, src)
            if limits_later:
                continue
            try:
                if rep.watch.limits:
                    for k0, block in src.blocks(job.chunk_samples):
                        rep.watch(k0, block)
            except (InputError, SolverError) as exc:
                lines.append(_in_run(job, run, exc))
                continue
            sat = rep.watch.finish(rep)
        (warnings if allow_saturation else lines).extend(sat)
    if lines:
        raise Infeasible(lines)
    return reports, warnings


def _in_run(job: Job, run: RunSpec, exc: Exception) -> str:
    """The error as the run's line, the job's path once (the predicted path's inverse
    kinematics names it already)."""
    return str(with_context(exc, str(job.path), f"run {run.name!r}"))


def _run_job(job: Job, run: RunSpec) -> Job:
    """The job as `run` sees it: T is the run's table period (jobs.control_period)."""
    from lqtrack.job.jobs import control_period

    T = control_period(job, run)
    return job if T == job.T else replace(job, T=T)


def describe(job: Job, rep: RunReport) -> str:
    """One line per run for `lqtrack check`."""
    parts = [f"{job.name}/{rep.run}: OK"]
    if rep.samples is not None:
        parts.append(f"{rep.samples} samples, table {rep.table_bytes} bytes")
    if rep.rho is not None:
        parts.append(f"closed-loop |lambda|max = {rep.rho:.6g}"
                     + (f" ({rep.bound})" if rep.bound else ""))
    if rep.peak:
        _key, peak, _lim, t, j = rep.peak[0]
        limits = ", ".join(f"{key} = {lim:g}" for key, _p, lim, _t, _j in rep.peak)
        parts.append(f"peak |u| = {peak:.4g} {job.u_unit} at t = {t:.3f} s on axis {j} "
                     f"({limits})")
    parts += rep.joints
    return "; ".join(parts)

