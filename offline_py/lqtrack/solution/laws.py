"""One run of a job -> controller tables (each law's gains: docs/job-format.md, "Laws").

TR400 laws on one joint (m = p = nf = 1), the table encoding u_k = G x_k + F r_k
+ Kv (r_k - r_{k-1}) / T + u_ff_k:

- ``p`` (44): p_feedback, G = -Kp, F = Kp;
- ``p_velff`` (46): as ``p`` plus Kv = 1/K (the velocity by finite difference, as in 1988);
- ``lq_simplified`` (39)-(43): p_feedback, G = -Kp, F = 0, u_ff = -K h1 of the single
  integrator closed by the P loop, Q = Kp^2, P = 1 (40);
- ``lq_full`` (47): fixed_feedback, G = -Kp on the measured z1, u_ff from the adjoint of the
  hydraulic joint (7)-(9) closed by the P loop (§6, second implementation);
- ``lq``: the LQ law (13) on the job's plant with the full state fed back;
- ``computed_torque`` (34)-(38): per task axis the double integrator (33), u = G x + u_ff, the
  controller turning u into torques with its model of the arm;
- ``two_step``: the baseline (lqtrack.solution.baseline);
- ``lq_estimated``: the LQ law (13) at the card rate on the estimate xhat of the steady-state
  Kalman filter (lqtrack.solution.estimator), position measured only; a P-servo law with
  ``[run.estimator]`` becomes p_estimated, the filter running beside it at the card rate.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lqtrack import __version__
from lqtrack.errors import InputError
from lqtrack.job.jobs import Job, RunSpec, servo_gain
from lqtrack.model import plants
from lqtrack.table_stream import TableSource
from lqtrack.tables import Tables

ARM_MODEL_KEYS = ("l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g")


def model_plant(job: Job) -> plants.Plant:
    """The controller's linear model of one axis of the job's plant."""
    pl = job.plant
    kind = pl["kind"]
    if kind == "hydraulic":
        return plants.hydraulic(pl["omega_h"], pl["zeta"], pl["K"])
    if kind == "single_integrator":
        return plants.single_integrator(pl["K"])
    if kind == "lti":
        return plants.lti(pl["A"], pl["B"], pl["D"])
    return plants.double_integrator()  # double_integrator, and each task axis of the arm


def initial_state(job: Job, reference: Any) -> np.ndarray | None:
    """x(0) of a linear plant, (J, n): the job's plant.x0, the origin (start = "origin"), or at
    rest on the reference's first point (start = "on_reference"): the minimum-norm x with
    D x = r_0, as lqtrack.solve's default. None for the arm (it starts on the path itself)."""
    pl = job.plant
    if pl["kind"] in ("two_link_arm", "urdf"):
        return None
    model = model_plant(job)
    J = reference.J
    if pl["x0"] is not None:
        x0 = np.array(pl["x0"], dtype=np.float64)
        if x0.ndim == 2 and x0.shape[0] != J:
            raise InputError(f"{job.path}: plant.x0: {x0.shape[0]} arrays, expected one per axis "
                             f"of the reference ({J}) or a single array of {model.n} numbers")
        return np.broadcast_to(x0, (J, model.n)).copy()
    if pl["start"] == "origin":
        return np.zeros((J, model.n))
    r0 = np.asarray(reference.r, float).reshape(reference.N, J, -1)[0]
    return np.einsum("np,jp->jn", np.linalg.pinv(model.D), r0)


def arm_model(job: Job) -> np.ndarray:
    """The computed-torque controller's arm model: the nominal arm, without the payload."""
    return np.array([float(job.plant[k]) for k in ARM_MODEL_KEYS])


def weights(job: Job, run: RunSpec, Kp: float | None = None) -> tuple[float, float, float]:
    """Q, P, S: the run's, else [weights], else Q = Kp^2, P = 1 (40) for the TR400 laws."""
    Q = run.Q if run.Q is not None else job.weights["Q"]
    P = run.P if run.P is not None else job.weights["P"]
    S = run.S if run.S is not None else job.weights["S"]
    if Q is None:
        if Kp is None:
            raise InputError(f"{job.path}: run {run.name!r}: no Q in the run or in [weights]")
        Q = Kp**2
    return float(Q), float(1.0 if P is None else P), float(0.0 if S is None else S)


def provenance(job: Job, run: RunSpec, **extra: Any) -> dict[str, Any]:
    return {"tool": "lqtrack", "version": __version__, "job": job.name,
            "job_file": job.path.name, "job_hash": job.hash, "run_hash": job.run_hash(run),
            "run": run.name, "law": run.law,
            "plant": {k: v for k, v in job.plant.items()}, **extra}


def _const(J: int, value: float) -> np.ndarray:
    return np.full((J, 1, 1), float(value))


def build_tables(job: Job, run: RunSpec, reference: Any) -> Tables:
    """Tables for `run` on `reference` (a lqtrack.model.references.Reference), whole."""
    from lqtrack.table_stream import materialise

    if run.estimator is not None:  # laws 8, 9: made whole (their tables are not streamed)
        return _with_estimator(job, run, reference)

    return materialise(stream_tables(job, run, reference))


def estimator_design(job: Job, run: RunSpec) -> Any:
    """The run's Kalman filter (lqtrack.solution.estimator.KalmanDesign) from its noise model:
    [run.estimator] process_noise and measurement_noise, by default the run's hardware
    disturbance_std and sqrt(noise_std^2 + quantization^2 / 12)."""
    from lqtrack.solution import estimator

    est = run.estimator
    assert est is not None
    hw = job.run_hardware(run)
    sw = est["process_noise"] if est["process_noise"] is not None else hw["disturbance_std"]
    sv = est["measurement_noise"]
    if sv is None:
        sv = estimator.measurement_std(hw["noise_std"], hw["quantization"])
    for key, v, hint in (("process_noise", sw, "hardware.disturbance_std"),
                         ("measurement_noise", sv, "hardware.noise_std or quantization")):
        if not v > 0:
            raise InputError(f"{job.path}: run {run.name!r}: estimator.{key}: expected a number "
                             f"> 0 (the filter's noise model), and {hint} gives 0")
    model = model_plant(job)
    return estimator.kalman_design(model.A, model.B, model.D, 1.0 / est["rate"], sw, sv)


def _with_estimator(job: Job, run: RunSpec, reference: Any) -> Tables:
    from dataclasses import replace

    from lqtrack.solution import estimator

    design = estimator_design(job, run)
    if run.law == "lq_estimated":
        from lqtrack.run.pipeline import build_reference

        fast = build_reference(replace(job, T=design.Te))  # the law runs at the card rate
        tab = build_tables(job, replace(run, law="lq", method="discrete", estimator=None),
                           fast)
        law = "lq_estimated"
    else:
        tab = build_tables(job, replace(run, estimator=None), reference)
        law = "p_estimated"
        n = design.Phi.shape[0]
        if tab.n != n:  # p, p_velff: h = 0 of one state, written for the filter's n
            tab = replace(tab, h=np.zeros((tab.N, tab.J, n)))
    prov = {**tab.provenance, "law": run.law,
            "estimator": {"rate": run.estimator["rate"], "process_noise": design.sigma_w,
                          "measurement_noise": design.sigma_v}}  # type: ignore[index]
    return replace(tab, law=law, provenance=prov, **estimator.estimator_sections(design, tab.J))


def stream_tables(job: Job, run: RunSpec, reference: Any) -> TableSource:
    """The tables of `run` on `reference` as a TableSource: made chunk by chunk when written
    (lqtrack.table_stream), so that memory is bounded by a chunk rather than by N."""
    from lqtrack.solution import baseline
    from lqtrack.solution.stream import solve_stream
    from lqtrack.table_stream import from_tables

    N, J, T = reference.N, reference.J, reference.T
    r = np.asarray(reference.r, float).reshape(N, J, 1)
    law = run.law
    if law in ("p", "p_velff"):
        Kp = servo_gain(job, run)
        K = job.plant["K"]

        def p_blocks(chunk: int):
            for k0 in range(0, N, chunk):
                rc = r[k0:k0 + chunk]
                yield k0, {"r": rc, "u_ff": np.zeros(rc.shape), "h": np.zeros(rc.shape)}

        return TableSource(law="p_feedback", T=T, t0=reference.t0, N=N, J=J, n=1, m=1, p=1,
                           Ng=1, G0=np.full((1, J, 1, 1), -Kp), F=_const(J, Kp),
                           Kv=_const(J, 1.0 / K if law == "p_velff" else 0.0),
                           trajectory=False, blocks=p_blocks,
                           provenance=provenance(job, run, Kp=Kp))
    if law in ("lq_simplified", "lq_full"):
        Kp = servo_gain(job, run)
        Q, P, S = weights(job, run, Kp)
        if law == "lq_simplified":
            model = plants.single_integrator(job.plant["K"])
        else:
            model = model_plant(job)
        fb = np.zeros((1, model.n))
        fb[0, 0] = -Kp  # the P loop (47): u_fb = -Kp z1
        x0 = initial_state(job, reference)
        if law == "lq_simplified":  # the single integrator's state is the position D x
            x0 = np.einsum("pn,jn->jp", model_plant(job).D, x0)
        sol = solve_stream(model, reference, Q=Q, P=P, S=S, method=run.method,
                           horizon=run.horizon, feedback=fb, x0=x0)
        return TableSource(law="p_feedback" if law == "lq_simplified" else "fixed_feedback",
                           T=T, t0=reference.t0, N=N, J=J, n=model.n, m=1, p=1, Ng=1,
                           G0=np.full((1, J, 1, 1), -Kp), F=_const(J, 0.0), Kv=_const(J, 0.0),
                           trajectory=True, blocks=_with_r(sol, r, gain=False),
                           provenance=provenance(job, run, Kp=Kp, Q=Q, P=P, S=S,
                                                 method=run.method, horizon=run.horizon,
                                                 model=model.name))
    if law in ("lq", "computed_torque"):
        Q, P, S = weights(job, run)
        model = model_plant(job)
        extra: dict[str, Any] = {}
        if run.Q_windows:  # Q(t) of a per-corner design: a gain per sample
            from lqtrack.solution import time_varying as tv

            Qk = tv.scaled_weights(Q, tv.window_scale(reference.t, run.Q_windows), J, model.p)
            sol = tv.stream(model, reference, Qk, P=P, S=S, method=run.method,
                            horizon=run.horizon, x0=initial_state(job, reference))
            extra = {"Q_windows": [list(w) for w in run.Q_windows]}
        else:
            sol = solve_stream(model, reference, Q=Q, P=P, S=S, method=run.method,
                               horizon=run.horizon, x0=initial_state(job, reference))
        urdf_model = None
        if law == "lq":
            tab_law = "lq_continuous" if run.method == "continuous" else "lq_discrete"
            model_params = np.zeros(0)
        elif job.plant["kind"] == "urdf":  # law 10: the arm and the law's parameters
            from lqtrack.job.urdf_job import arm_of, law_params, start_pose

            tab_law, urdf_model = "urdf_torque", arm_of(job).values()
            model_params = law_params(job, run, J, start_pose(job, reference))
        else:
            tab_law, model_params = "computed_torque", arm_model(job)
        p = model.p
        return TableSource(law=tab_law, T=T, t0=reference.t0, N=N, J=J, n=model.n, m=model.m,
                           p=p, Ng=sol.Ng, G0=sol.G0, F=np.zeros((J, model.m, p)),
                           Kv=np.zeros((J, model.m, p)), trajectory=True,
                           blocks=_with_r(sol, r, gain=True), model=model_params,
                           urdf_model=urdf_model,
                           provenance=provenance(job, run, Q=Q, P=P, S=S, method=run.method,
                                                 horizon=run.horizon, **extra))
    if law == "two_step":
        return from_tables(baseline.two_step_tables(job, run, reference))
    raise InputError(f"{job.path}: run {run.name!r}: unknown law {law!r}")


def _with_r(sol: Any, r: np.ndarray, gain: bool):
    """The solution's blocks with the reference rows added (and G dropped for a fixed-feedback
    law, whose table gain is the P loop's)."""
    def blocks(chunk: int):
        for k0, b in sol.blocks(chunk):
            b = dict(b)
            if not gain:
                b.pop("G", None)
            b["r"] = r[k0:k0 + b["h"].shape[0]]
            yield k0, b

    return blocks

PREVIEW_LAWS = ("lq", "lq_simplified", "lq_full")


def build_preview_tables(job: Job, run: RunSpec, reference: Any,
                         tol: float | None = None) -> Tables:
    """A preview table (law "preview", docs/table-format.md) for `run`: its constant gains and
    the kernel of its feedforward, u_ff_k = sum_i W_i r_{k+i}, instead of u_ff and h per
    sample. Beyond the program's end the reference is held (solve's terminal "hold"); the
    table records the window the 1e-9 relative bound needs on this reference."""
    from lqtrack.solution import preview, solver

    where = f"{job.path}: run {run.name!r}"
    if run.law not in PREVIEW_LAWS:
        raise InputError(f"{where}: law {run.law!r} has no preview mode (it has "
                         f"{'no feedforward' if run.law in ('p', 'p_velff') else 'no kernel'}); "
                         f"preview needs one of {', '.join(PREVIEW_LAWS)}")
    if run.Q_windows:
        raise InputError(f"{where}: preview needs constant gains, and Q_windows makes them vary")
    if run.law == "lq" and run.horizon != "infinite":
        raise InputError(f"{where}: preview needs constant gains: horizon = \"infinite\", "
                         f"got {run.horizon!r}")
    tol = preview.DEFAULT_TOL if tol is None else tol
    N, J, T = reference.N, reference.J, reference.T
    r = np.asarray(reference.r, float).reshape(N, J, 1)
    extra: dict[str, Any] = {}
    if run.law == "lq":
        Q, P, S = weights(job, run)
        model = model_plant(job)
        sol = solver.solve(model, reference, Q=Q, P=P, S=S, method=run.method,
                           horizon="infinite", terminal="hold")
        G = sol.G
    else:
        Kp = servo_gain(job, run)
        Q, P, S = weights(job, run, Kp)
        model = (plants.single_integrator(job.plant["K"]) if run.law == "lq_simplified"
                 else model_plant(job))
        fb = np.zeros((1, model.n))
        fb[0, 0] = -Kp  # the P loop (47): u_fb = -Kp z1
        sol = solver.solve(model, reference, Q=Q, P=P, S=S, method=run.method,
                           horizon=run.horizon, feedback=fb, terminal="hold")
        G = np.full((1, J, 1, 1), -Kp)  # fed back on the measured output, as build_tables
        extra = {"Kp": Kp, "model": model.name}
    k = preview.kernel_of(sol, tol)
    window = preview.window_for(k, float(np.abs(sol.h).max()), float(np.abs(sol.u_ff).max()))
    m, p = model.m, model.p
    return Tables(law="preview", T=T, t0=reference.t0, G=G, F=np.zeros((J, m, p)),
                  Kv=np.zeros((J, m, p)), r=r, u_ff=None, h=None, kernel=k.W,
                  preview=(k.tol, window, k.decay), states=model.n,
                  provenance=provenance(job, run, Q=Q, P=P, S=S, method=run.method,
                                        horizon="infinite" if run.law == "lq" else run.horizon,
                                        terminal="hold", preview_tolerance=k.tol,
                                        preview_rows=k.L, preview_window_1e9=window, **extra))
