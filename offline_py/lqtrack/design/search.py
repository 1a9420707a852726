"""Design to a specification: the smallest bandwidth whose exact predicted trajectory meets the
tolerance, and the time scaling that makes the limits hold (docs/method.md, "Design to a
specification").

Every candidate is judged on the trajectory the runtime will really produce on the plant
model: its tables are built as `lqtrack generate` builds them, and the loop the runtime closes
(the sampled plant model, the run's feedback, the one-sample delay) is simulated from the
runtime's initial state (lqtrack.job.feasibility.predicted_control, the same prediction
`lqtrack check` tests the limits on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from lqtrack.design import corners as cn
from lqtrack.design.contour import deviation
from lqtrack.design.reference import fine_reference, scaled_reference
from lqtrack.design.spec import Family, Limit, Spec, read_spec
from lqtrack.design.timescale import TimeMap
from lqtrack.errors import InputError, SolverError
from lqtrack.job import feasibility as fz
from lqtrack.job.jobs import Job, RunSpec
from lqtrack.model.references import Reference

GRID = 25          # logarithmic grid points over the bandwidth range
BISECT = 30        # bisection steps between the last infeasible and the first feasible point
ROUNDS = 40        # time-scaling rounds before the design gives up
MIN_RATE = 1e-3    # the slowest path speed a window may ask, relative to the given one


@dataclass
class Prediction:
    """The predicted run at one bandwidth b on one reference."""

    b: float
    stable: bool
    rho: float
    reference: Reference
    y: np.ndarray | None = None            # (N, J)
    dev: np.ndarray | None = None          # (N,)
    signals: dict[str, np.ndarray] = field(default_factory=dict)  # limit signal -> (N, J)
    u: np.ndarray | None = None            # (N, J)

    def worst(self) -> tuple[float, int]:
        k = int(np.argmax(self.dev))
        return float(self.dev[k]), k


@dataclass
class Design:
    """The outcome: the chosen bandwidth, the time scaling and the prediction they give."""

    job: Job                    # the designed job
    original: Job
    spec: Spec
    prediction: Prediction
    windows: list[list[float]]
    timemap: TimeMap
    reference0: Reference       # the reference as given
    bound: float                # the largest stable bandwidth searched
    cycle0: float               # motion time as given, s
    cycle: float                # motion time designed, s
    rows: list[dict[str, Any]] = field(default_factory=list)
    q_windows: list[list[float]] = field(default_factory=list)  # Q(t) [t_a, t_b, factor, ramp]
    corner: dict[int, float] = field(default_factory=dict)      # corner index -> own tolerance
    runs: list[Design] = field(default_factory=list)  # a multi-run job: every run's design
    achieved: float | None = None    # worst deviation of the compiled run that confirmed it
    achieved_u: float | None = None  # its peak |u|
    # limits = "constrained": the constrained optimum (lqtrack.solution.constrained.Constrained)
    constrained: Any = None

    @property
    def bandwidth(self) -> float:
        """The chosen bandwidth (K·Kp or omega in rad/s, or the Q multiplier)."""
        return self.prediction.b

    @property
    def t(self) -> np.ndarray:
        """(N,) sample times of the designed reference."""
        return self.prediction.reference.t[: self.prediction.dev.size]

    @property
    def r(self) -> np.ndarray:
        """(N, J) the designed (time-scaled) reference."""
        return np.asarray(self.prediction.reference.r)[: self.t.size].reshape(self.t.size, -1)

    @property
    def y(self) -> np.ndarray:
        """(N, J) the predicted output (19) of the loop the runtime closes."""
        return self.prediction.y

    @property
    def deviation(self) -> np.ndarray:
        """(N,) the predicted deviation the tolerance bounds."""
        return self.prediction.dev

    @property
    def u(self) -> np.ndarray:
        """(N, J) the predicted control."""
        return self.prediction.u

    @property
    def rate(self) -> np.ndarray:
        """(N,) the path speed relative to the reference as given, rho(tau(t))."""
        from lqtrack.design.timescale import rate

        return rate(self.timemap.tau_of(self.t), self.windows)


def _trim(job: Job, N: int) -> int:
    if job.duration is None:
        return N
    return max(1, min(N, math.floor(job.duration / job.T + 1e-9)))


def predict(job: Job, spec: Spec, run: RunSpec, b: float, reference: Reference,
            windows: list[list[float]] | None = None, tables: Any = None) -> Prediction:
    """The predicted run of `run` with bandwidth b on `reference` (unstable: stable=False);
    `windows`: its Q(t) windows (lqtrack.design.corners); `tables`: the run's tables at b,
    made by the caller (else as generate makes them)."""
    from lqtrack.run.pipeline import tables_for

    fam = spec.family
    cand = replace(fam.run(run, b), Q_windows=windows or None)
    hw = job.run_hardware(cand)
    Ad, Bd, D = fz._zoh(job)
    if fam.kind == "servo":
        rho = fz.spectral_radius(fz.closed_loop(Ad, Bd, -(b / fam.K) * D, hw["delay"]))
        if rho >= fz._STABLE:
            return Prediction(b, False, rho, reference)
    try:
        if tables is None:
            tables = tables_for(job, cand, reference)
    except (InputError, SolverError):
        return Prediction(b, False, math.inf, reference)
    if fam.kind != "servo":
        # the gain at the start, and inside each Q(t) window at its centre
        ks = [0] + [min(tables.Ng - 1, max(0, round((0.5 * (w[0] + w[1]) - reference.t0)
                                                     / reference.T))) for w in windows or ()]
        rho = max(fz.spectral_radius(fz.closed_loop(Ad, Bd, tables.G[k, j], hw["delay"]))
                  for j in range(tables.J) for k in (ks if tables.Ng > 1 else [0]))
        if rho >= fz._STABLE:
            return Prediction(b, False, rho, reference)
    x, u = fz.predicted_control(job, cand, tables)
    n = _trim(job, tables.N)
    x, u = x[:n], u[:n]
    y = x[:, :, 0]
    sig: dict[str, np.ndarray] = {"u": np.abs(u[:, :, 0])}
    if job.plant["kind"] == "hydraulic":
        v, a = x[:, :, 1], x[:, :, 2]
    else:
        v = x[:, :, 1] if x.shape[2] >= 2 else np.diff(y, axis=0, append=y[-1:]) / job.T
        a = np.diff(v, axis=0, append=v[-1:]) / job.T
    sig["v"], sig["a"] = np.abs(v), np.abs(a)
    if tables.law == "computed_torque" and any(lim.signal == "tau" for lim in spec.limits):
        sig["tau"] = np.abs(fz.arm_torques(job, tables, x, u))
    if tables.law == "urdf_torque":  # joint torques and speeds, when a limit first asks
        sig = _JointSignals(sig, lambda: fz.urdf_signals(job, tables, x, u))
    ref_n = (replace(reference, r=np.asarray(reference.r)[:n], rdot=None, rddot=None)
             if n < reference.N else reference)
    return Prediction(b, True, rho, reference, y=y, dev=deviation(ref_n, y), signals=sig,
                      u=u[:, :, 0])


class _JointSignals(dict):
    """The signals of a URDF arm's prediction: 'tau' and 'qd' (the inverse kinematics and
    dynamics along the predicted path) computed on first use, as most candidates of the
    search are judged by their deviation alone."""

    def __init__(self, given: dict[str, np.ndarray], joints: Any) -> None:
        super().__init__(given)
        self._joints = joints

    def __missing__(self, key: str) -> np.ndarray:
        if key not in ("tau", "qd"):
            raise KeyError(key)
        self.update({k: np.abs(v) for k, v in self._joints().items()})
        return self[key]


def bandwidth_range(job: Job, spec: Spec) -> tuple[float, float]:
    """(lowest, highest) bandwidth searched: for the P servo up to the sampled stability bound
    of the P loop with the runtime's delay (feasibility.sampled_kp_bound); for the LQ laws up
    to omega = 1/(2T) (a quarter of the sampling rate in rad/s: a faster loop is a sampled
    dead-beat loop, not the continuous bandwidth the weights were meant to give)."""
    fam = spec.family
    if fam.kind == "servo":
        Ad, Bd, D = fz._zoh(job)
        delay = job.run_hardware(spec.run)["delay"]
        kp = fz.sampled_kp_bound(Ad, Bd, D, delay, 4.0 / (fam.K * job.T))
        if kp is None:
            raise InputError(f"{job.path}: [design]: the P loop of run {spec.run.name!r} is not "
                             "stable for any Kp on this plant")
        hi = fam.K * kp * (1.0 - 1e-6)
    elif fam.kind == "omega":
        hi = 0.5 / job.T
    else:  # Q multiplier: the corner frequency sqrt(c Q/P) K up to 1/(2T)
        hi = (0.5 / job.T / fam.K) ** 2 * fam.P / fam.Q
    return hi * 1e-3, hi


def _meets(p: Prediction, tol: float) -> bool:
    return p.stable and float(p.dev.max()) <= tol


def search(job: Job, spec: Spec, reference: Reference, lo: float, hi: float,
           meets: Any = None, make: Any = None, rel: float = 1e-7, grid: int = GRID
           ) -> tuple[Prediction | None, Prediction | None]:
    """(the smallest bandwidth meeting the tolerance, or None; the stable candidate with the
    least deviation, for a refusal). A 25-point logarithmic scan from below finds the first
    feasible point (so a deviation that is not monotone in the bandwidth, as near the P loop's
    stability bound, cannot mislead a bisection), then bisection between it and the point
    before it. meets(p), make(b): what is met and how a candidate is predicted (default: the
    tolerance everywhere, the run at bandwidth b); rel: the bisection's relative width; grid:
    the scan's points."""
    run, tol = spec.run, spec.held
    if meets is None:
        def meets(p: Prediction) -> bool:
            return _meets(p, tol)
    if make is None:
        def make(b: float) -> Prediction:
            return predict(job, spec, run, b, reference)
    best: Prediction | None = None
    prev, first = None, None
    for b in np.geomspace(lo, hi, grid):
        p = make(float(b))
        if p.stable and (best is None or p.dev.max() < best.dev.max()):
            best = p
        if meets(p):
            first = p
            break
        prev = p
    if first is None:
        return None, best
    a = prev.b if prev is not None else None
    while a is None:  # feasible at the bottom of the range: go lower until it is not
        b = first.b / 10.0
        p = make(b)
        if not meets(p):
            a = b
        elif b < lo * 1e-6:
            return p, p
        else:
            first = p
    ok = first
    for _ in range(BISECT):
        mid = math.sqrt(a * ok.b)
        p = make(mid)
        if meets(p):
            ok = p
        else:
            a = mid
        if ok.b / a < 1.0 + rel:
            break
    return ok, best


def _over(p: Prediction, lim: Limit, margin: float) -> np.ndarray:
    """(N,) ratio of the signal to the limit with the margin, the largest over the axes."""
    s = p.signals[lim.signal]
    cap = np.asarray(lim.values[: s.shape[1]]) * (1.0 - margin)
    return (s / cap).max(axis=1)


def _slow(windows: list[list[float]], tm: TimeMap, t: np.ndarray, ratio: np.ndarray,
          power: float, pad: float, ramp: float) -> None:
    """Slow the stretches where ratio > 1: per stretch (samples closer than `ramp` in the
    reference's time belong to one), the path speed times 0.98 / max(ratio)^(1/power), over
    the stretch padded by `pad` (the loop's memory) on each side."""
    idx = np.flatnonzero(ratio > 1.0)
    tau = tm.tau_of(t[idx])
    breaks = np.flatnonzero(np.diff(tau) > ramp) + 1
    # the windows the ratio was predicted with: only their slowing compounds with this one's
    # (a window merged in this same call is already slowed for this prediction: min, not
    # product, or neighbouring stretches would slow each other again)
    prior = [tuple(w) for w in windows]
    for part in np.split(np.arange(idx.size), breaks):
        a, b = float(tau[part[0]]) - pad, float(tau[part[-1]]) + pad
        f = 0.98 / float(ratio[idx[part]].max()) ** (1.0 / power)
        near = [w for w in windows if w[0] - w[3] - ramp <= b and a <= w[1] + w[3] + ramp]
        base = min([w[2] for w in prior
                    if w[0] - w[3] - ramp <= b and a <= w[1] + w[3] + ramp], default=1.0)
        rate = base * f
        if near:
            for w in near:
                windows.remove(w)
            a, b = min([a, *(w[0] for w in near)]), max([b, *(w[1] for w in near)])
            rate = min([rate, *(w[2] for w in near)])
            ramp = max([ramp, *(w[3] for w in near)])
        if rate < MIN_RATE:
            raise _TooSlow(a, b)
        windows.append([a, b, rate, ramp])
    windows.sort()


class _TooSlow(Exception):
    pass


def _where(job: Job, p: Prediction, k: int) -> str:
    t = p.reference.t0 + k * p.reference.T
    cs = p.reference.corners
    if cs:
        i = int(np.argmin(np.abs(np.asarray(cs) - t)))
        return f"t = {t:.3f} s (corner {i} at {cs[i]:.3f} s)"
    return f"t = {t:.3f} s"


def _fmt_b(fam: Family, b: float) -> str:
    return f"{fam.label} = {b:.5g}{' ' + fam.unit if fam.unit else ''}"


def _tolerance_refusal(job: Job, spec: Spec, best: Prediction | None, hi: float) -> str:
    tol, unit = spec.tolerance, job.unit
    if best is None:
        return (f"{job.path}: design.tolerance = {tol:g} {unit}: no stable bandwidth up to "
                f"{_fmt_b(spec.family, hi)} (the sampled loop's bound)")
    dev, k = best.worst()
    return (f"{job.path}: design.tolerance = {tol:g} {unit} cannot be met with timing = 'keep': "
            f"the best stable bandwidth {_fmt_b(spec.family, best.b)} (bound "
            f"{_fmt_b(spec.family, hi)}) deviates {dev:.4g} {unit} at {_where(job, best, k)}, "
            f"{100.0 * (dev / tol - 1.0):.1f} % over: slow the reference (timing = "
            "'slow_where_needed') or loosen the tolerance")


def _limit_refusals(job: Job, spec: Spec, p: Prediction) -> list[str]:
    out = []
    for lim in spec.limits:
        r = _over(p, lim, spec.margin)
        k = int(np.argmax(r))
        if r[k] <= 1.0:
            continue
        s = p.signals[lim.signal][k]
        j = int(np.argmax(s / np.asarray(lim.values[: s.size])))
        m = f" with margin {100 * spec.margin:g} %" if spec.margin else ""
        out.append(f"{job.path}: {lim.key} = {lim.values[j]:g} {lim.unit_of(j)} (held to "
                   f"{lim.values[j] * (1 - spec.margin):.4g}{m}) cannot be met with timing = "
                   f"'keep': the predicted |{lim.signal}| is {s[j]:.4g} {lim.unit_of(j)} on "
                   f"{lim.where(j)} at {_where(job, p, k)}, {100.0 * (r[k] - 1.0):.1f} % over, "
                   f"at the bandwidth "
                   f"{_fmt_b(spec.family, p.b)} the tolerance needs: slow the reference "
                   "(timing = 'slow_where_needed') or raise the limit")
    return out


def cycle_time(reference: Reference, tm: TimeMap | None = None) -> float:
    """The motion's duration: from the first to the last corner (the start and the end of the
    motion), else the whole reference."""
    cs = reference.corners
    if len(cs) >= 2:
        a, b = cs[0], cs[-1]
    else:
        a, b = reference.t0, reference.t0 + (reference.N - 1) * reference.T
    if tm is not None:
        return float(tm.t_of(b) - tm.t_of(a))
    return float(b - a)


CONFIRM = 3  # compiled confirmations before the design settles


PASSES_RUNS = 3  # rounds over the runs until they share one time scaling


def design(job: Job, reference: Reference | None = None, confirm: bool = True) -> Design:
    """Design every run of `job` (design.run: that one only; not 'two_step' runs), each to
    its own weights, on one time scaling: each run is designed on the slowing of the ones
    before it (slowing only adds), and the runs are designed again until none adds to it.
    Returns the first run's Design; its `runs` holds every run's, and every Design's job is
    the job with all of them."""
    from lqtrack.design.spec import design_runs

    names = design_runs(job)
    if len(names) == 1:
        return design_run(job, reference, confirm, names[0])
    windows: list[list[float]] = []
    for _ in range(PASSES_RUNS):
        ds = []
        for name in names:
            d = design_run(job, reference, confirm, name, windows)
            windows = d.windows
            ds.append(d)
        if all(d.windows == windows for d in ds):
            break
    chosen = {d.spec.run.name: d.job.run(d.spec.run.name) for d in ds}
    whole = replace(ds[-1].job, runs=tuple(chosen.get(r.name, r) for r in job.runs))
    for d in ds:
        d.job = whole
    ds[0].runs = ds
    return ds[0]


def design_run(job: Job, reference: Reference | None = None, confirm: bool = True,
               name: str | None = None, windows0: list[list[float]] | None = None) -> Design:
    """Design run `name` (default: design.run or the first designable) of `job` to its [design]
    section, starting from the time-scaling windows `windows0` (on `reference` instead of the
    job's own, read between its samples when slowed); raises fz.Infeasible naming the
    binding tolerance or limit, where and by how much.

    With `confirm` (and the job's own reference) the design is run on the compiled controller
    against the emulated plant: where that run deviates more than predicted (the arm under
    computed torque holds each torque for a sample, which the double integrator it is
    designed on does not), the search is repeated to a tolerance tightened by the ratio."""
    if (job.design or {}).get("limits") == "constrained":
        from lqtrack.design.constrained import design_constrained

        d = design_constrained(job, reference)
        if confirm and reference is None:
            d.achieved, d.achieved_u = confirmed(d)
        return d
    d = _design(job, reference, None, name, windows0)
    if not confirm or reference is not None:
        return d
    quantum = float(job.run_hardware(d.spec.run).get("quantization") or 0.0)
    for _ in range(CONFIRM):
        d.achieved, d.achieved_u = confirmed(d)
        # per corner with its own tolerance: the worst ratio of achieved to tolerance
        worst = [(d.achieved, d.spec.tolerance)] if not d.corner else [
            (row["achieved"], row["limit"]) for row in d.rows if "achieved" in row]
        if all(a <= tol + quantum for a, tol in worst):
            return d
        target = d.spec.held * min(tol / a for a, tol in worst) * (1.0 - 1e-3)
        d = _design(job, None, target, name, windows0)
    d.achieved, d.achieved_u = confirmed(d)
    return d


def confirmed(d: Design) -> tuple[float, float]:
    """(worst deviation, peak |u|) of the designed run on the compiled controller."""
    import tempfile
    from pathlib import Path

    from lqtrack.design.contour import logged_deviation
    from lqtrack.run.pipeline import run
    from lqtrack.run.runner import read_log

    name = d.spec.run.name
    with tempfile.TemporaryDirectory(prefix="lqtrack-design-") as tmp:
        log = read_log(run(d.job, Path(tmp), only=[name])[name])
    _, dev = logged_deviation(d.job, log)
    J = sum(1 for k in log if k[0] == "u" and k[1:].isdigit())
    if d.corner:  # each corner's achieved deviation beside its predicted one
        own = cn.owner(d.prediction.reference, dev.size)
        for row in d.rows:
            if "corner" in row:
                row["achieved"] = float(dev[own == row["corner"]].max(initial=0.0))
    return float(dev.max()), float(max(np.abs(log[f"u{j}"]).max() for j in range(J)))


def _design(job: Job, reference: Reference | None = None, target: float | None = None,
            name: str | None = None, windows0: list[list[float]] | None = None) -> Design:
    from lqtrack.run.pipeline import reference_as_given

    base = replace(job, time_scaling=None)
    if reference is not None:
        coarse, fine = reference, reference
    else:
        try:
            coarse, fine = reference_as_given(base), None
        except InputError as exc:
            from lqtrack.errors import with_context

            raise with_context(exc, str(job.path), "[reference]") from None
    spec = replace(read_spec(job, coarse.J, name), target=target)
    corner = cn.corner_tolerances(job, spec, coarse)
    lo, hi = bandwidth_range(job, spec)
    windows: list[list[float]] = [list(w) for w in windows0 or ()]
    qwin: list[list[float]] = []
    keep = spec.timing == "keep"
    for _ in range(ROUNDS):
        if windows and fine is None:
            fine = fine_reference(base, coarse)
        ref, tm = scaled_reference(base, coarse, windows, fine)
        t = ref.t
        meets, ratio = _base_criterion(spec, ref, corner)
        ok, best = search(job, spec, ref, lo, hi, meets)
        try:
            if ok is None:
                if keep or best is None:
                    raise fz.Infeasible([_tolerance_refusal(job, spec, best, hi)])
                w = spec.family.rate(best.b)
                _slow(windows, tm, t[: best.dev.size], ratio(best), 1.0,
                      2.0 / w, max(3.0 / w, 4.0 * job.T))
                continue
            if corner:
                ok, qwin, bad, cbest = _corner_windows(job, spec, ref, ok.b, corner, lo, hi)
                if bad is not None:
                    if keep or cbest is None:
                        raise fz.Infeasible([_corner_refusal(job, spec, ref, bad, corner[bad],
                                                             cbest, hi)])
                    w = spec.family.rate(cbest.b)
                    own = cn.owner(ref, cbest.dev.size) == bad
                    _slow(windows, tm, t[: cbest.dev.size],
                          np.where(own, cbest.dev / (corner[bad] * spec.held / spec.tolerance),
                                   0.0), 1.0, 2.0 / w, max(3.0 / w, 4.0 * job.T))
                    continue
            over = [(lim, _over(ok, lim, spec.margin)) for lim in spec.limits]
            over = [(lim, r) for lim, r in over if r.max() > 1.0]
            if not over:
                return _finish(job, spec, ok, windows, tm, coarse, hi, qwin, corner)
            if keep:
                raise fz.Infeasible(_limit_refusals(job, spec, ok))
            w = spec.family.rate(ok.b)
            for lim, r in over:
                _slow(windows, tm, t[: r.size], r, lim.power, 2.0 / w, max(3.0 / w, 4.0 * job.T))
        except _TooSlow as exc:
            a, b = exc.args
            raise fz.Infeasible([f"{job.path}: [design]: the reference between {a:.3f} s and "
                                 f"{b:.3f} s (its own time) would have to slow below "
                                 f"{100 * MIN_RATE:g} % of its speed: "
                                 + "; ".join(_binding(job, spec, ok or best))]) from None
    raise fz.Infeasible([f"{job.path}: [design]: no time scaling found in {ROUNDS} rounds: "
                         + "; ".join(_binding(job, spec, ok or best))])


def _base_criterion(spec: Spec, ref: Reference, corner: dict[int, float]):
    """(meets(p), ratio(p)) of the global search: the tolerance on every sample, a corner with
    a looser one of its own held to that (corners.base_tolerance); ratio: deviation / the
    tolerance held, (N,)."""
    if not corner:
        return (lambda p: _meets(p, spec.held)), (lambda p: p.dev / spec.held)

    def held(p: Prediction) -> np.ndarray:
        own = cn.owner(ref, p.dev.size)
        return cn.base_tolerance(spec.tolerance, corner, own) * spec.held / spec.tolerance

    def meets(p: Prediction) -> bool:
        return p.stable and bool(np.all(p.dev <= held(p)))

    return meets, (lambda p: p.dev / held(p))


def _corner_windows(job: Job, spec: Spec, ref: Reference, b: float, corner: dict[int, float],
                    lo: float, hi: float):
    """corners.design_windows on this job: its search and prediction."""
    run = spec.run
    return cn.design_windows(
        spec, ref, b, corner, held=lambda tol: tol * spec.held / spec.tolerance,
        search=lambda meets, make, lo_, hi_: search(job, spec, ref, lo_, hi_, meets, make,
                                                    cn.REL, cn.GRID),
        predict=lambda w: predict(job, spec, run, b, ref, w), lo=lo, hi=hi)


def _corner_refusal(job: Job, spec: Spec, ref: Reference, i: int, tol: float,
                    best: Prediction | None, hi: float) -> str:
    where = f"{job.path}: design.corner_tolerance: corner {i} (t = {ref.corners[i]:.3f} s)"
    if best is None:
        return f"{where}: no stable weight in its window up to {_fmt_b(spec.family, hi)}"
    dev = float(best.dev[cn.owner(ref, best.dev.size) == i].max())
    return (f"{where} = {tol:g} {job.unit} cannot be met with timing = 'keep': the best "
            f"window weight (as {_fmt_b(spec.family, best.b)}) deviates {dev:.4g} {job.unit}, "
            f"{100.0 * (dev / tol - 1.0):.1f} % over: slow the reference (timing = "
            "'slow_where_needed') or loosen the corner's tolerance")


def _binding(job: Job, spec: Spec, p: Prediction | None) -> list[str]:
    if p is None or not p.stable:
        return ["no stable bandwidth"]
    out = []
    dev, k = p.worst()
    if dev > spec.tolerance:
        out.append(f"design.tolerance = {spec.tolerance:g} {job.unit} exceeded by "
                   f"{100 * (dev / spec.tolerance - 1):.1f} % at {_where(job, p, k)}")
    for lim in spec.limits:
        r = _over(p, lim, spec.margin)
        k = int(np.argmax(r))
        if r[k] > 1.0:
            out.append(f"{lim.key} exceeded by {100 * (r[k] - 1):.1f} % at {_where(job, p, k)}")
    return out or ["limits still exceeded"]


def _finish(job: Job, spec: Spec, p: Prediction, windows: list[list[float]], tm: TimeMap,
            coarse: Reference, hi: float, qwin: list[list[float]] | None = None,
            corner: dict[int, float] | None = None) -> Design:
    runs = tuple(replace(spec.family.run(r, p.b), Q_windows=qwin or None)
                 if r.name == spec.run.name else r for r in job.runs)
    duration = job.duration
    if duration is not None and windows:
        duration = float(tm.t_of(coarse.t0 + duration) - coarse.t0)
    designed = replace(job, runs=runs, design=None, duration=duration,
                       time_scaling={"windows": [list(w) for w in windows]} if windows else None)
    d = Design(job=designed, original=job, spec=spec, prediction=p, windows=windows, timemap=tm,
               reference0=coarse, bound=hi, cycle0=cycle_time(coarse),
               cycle=cycle_time(coarse, tm), q_windows=list(qwin or []), corner=corner or {})
    d.rows = spec_rows(d)
    return d


def spec_rows(d: Design) -> list[dict[str, Any]]:
    """The specification table: a row per corner (predicted deviation against the tolerance)
    and per limit and axis (predicted peak against the limit)."""
    p, spec = d.prediction, d.spec
    t = p.reference.t[: p.dev.size]
    rows: list[dict[str, Any]] = []
    cs = np.asarray(p.reference.corners)
    if d.corner:
        rows = cn.corner_rows(p, p.reference, spec.tolerance, d.corner, d.job.unit)
    elif cs.size:
        near = np.argmin(np.abs(t[:, None] - cs[None, :]), axis=1)
        for i, c in enumerate(cs):
            sel = near == i
            if sel.any():
                rows.append({"what": f"corner {i}", "t": float(c), "predicted":
                             float(p.dev[sel].max()), "limit": spec.tolerance,
                             "unit": d.job.unit})
    else:
        rows.append({"what": "path", "t": float(t[int(np.argmax(p.dev))]),
                     "predicted": float(p.dev.max()), "limit": spec.tolerance, "unit": d.job.unit})
    for lim in spec.limits:
        s = p.signals[lim.signal]
        for j in range(s.shape[1]):
            k = int(np.argmax(s[:, j]))
            rows.append({"what": f"{lim.key} {lim.where(j)}", "t": float(t[k]),
                         "predicted": float(s[k, j]), "limit": float(lim.values[j]),
                         "held": float(lim.values[j] * (1 - spec.margin)), "unit": lim.unit_of(j)})
    return rows


def designed_job(job: Job) -> Job:
    """The job with its [design] carried out (what generate, run and report use)."""
    return design(job).job
