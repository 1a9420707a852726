"""The two-step method the paper argues against (§1, §7): round the corners of the path with
polynomial blends (Paul 1981 / Craig 1986), then add ideal feedforward of the smoothed reference.

The blend of a corner at tc with incoming velocity v1 and outgoing velocity v2 is the parabola
of constant acceleration (v2 - v1)/tb over [tc - tb/2, tc + tb/2]; it leaves the path at
tc - tb/2 and rejoins it at tc + tb/2, passing the corner at a distance |v2 - v1| tb / 8. Every
velocity discontinuity is blended (a corner, the start and end of the motion); tangent joints
(a line into an arc: velocity continuous, acceleration not) are left as they are, because
acceleration feedforward can follow an acceleration step.

Ideal feedforward, per plant:
- hydraulic joint (7)-(9) under the P loop (44): v = Kp (r_b - z1) + (r_b' + (2 zeta/omega_h)
  r_b'') / K, the exact inverse of the joint's velocity and acceleration dynamics; the jerk term
  r_b'''/omega_h^2 of the full inverse is impulsive for parabolic blends and is left out
  (feedforward "velocity"; "velocity_accel" is the default);
- single integrator (39): v = Kp (r_b - z1) + r_b'/K;
- the arm in task space: computed torque with acceleration feedforward (21)-(25),
  u = r_b'' + G (x - x_ref) (solve(..., accel_ff=True)).
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job, RunSpec, servo_gain
from lqtrack.tables import Tables

_JUMP = 1e-6  # velocity change, relative to the peak speed, that counts as a discontinuity


def _seg(s: Any) -> tuple[str, float, float]:
    return str(s.kind), float(s.t_start), float(s.t_end)


def blend_events(reference: Any) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """The velocity discontinuities of `reference`: (tc, corner point, v_in, v_out) for every
    listed corner and every start/end of motion (a dwell next to a moving segment) where the
    velocity really jumps; tangent joints (no jump) are skipped. Velocities are those of the
    straight segments next to tc, from samples one step clear of it."""
    N, T, t0 = reference.N, reference.T, reference.t0
    r = np.asarray(reference.r, float).reshape(N, -1)
    times = {float(c) for c in reference.corners}
    segs = [_seg(s) for s in reference.segments]
    for (k1, _, e1), (k2, s2, _) in itertools.pairwise(segs):
        if (k1 == "dwell") != (k2 == "dwell") and abs(e1 - s2) < 0.5 * T:
            times.add(s2)
    vmax = max(float(np.abs(np.diff(r, axis=0)).max()) / T, 1e-300)
    out = []
    for tc in sorted(times):
        k = int(np.floor((tc - t0) / T + 1e-9))  # last sample at or before tc
        if k < 2 or k + 3 >= N:
            continue
        v1 = (r[k - 1] - r[k - 2]) / T
        v2 = (r[k + 3] - r[k + 2]) / T
        if np.linalg.norm(v2 - v1) <= _JUMP * vmax:
            continue
        pc = r[k - 1] + v1 * (tc - (t0 + (k - 1) * T))
        out.append((tc, pc, v1, v2))
    return out


def blend_corners(reference: Any, tb: float) -> Any:
    """A copy of `reference` with every velocity discontinuity (blend_events) rounded by a
    parabolic blend of duration tb (module doc), with analytic rdot and rddot. Both segments next
    to a blended corner must be straight for at least tb/2."""
    T, N = reference.T, reference.N
    if not np.isfinite(tb) or tb < 2 * T:
        raise InputError(f"blend time tb = {tb} s: expected at least two samples (>= {2 * T} s)")
    t = reference.t
    shape = np.shape(reference.r)
    r = np.asarray(reference.r, float).reshape(N, -1).copy()
    J = r.shape[1]
    if reference.rdot is not None:
        rdot = np.asarray(reference.rdot, float).reshape(N, J).copy()
    else:  # piecewise linear: the velocity of the interval after each sample
        rdot = np.vstack([np.diff(r, axis=0) / T, np.zeros((1, J))])
    if reference.rddot is not None:
        rddot = np.asarray(reference.rddot, float).reshape(N, J).copy()
    else:  # lines: 0; arcs: the centripetal |rdot|^2 / R towards the centre
        rddot = np.zeros((N, J))
        for sg in reference.segments:
            if sg.kind == "arc":
                w = (t >= sg.t_start - 1e-9) & (t < sg.t_end - 1e-9)
                speed2 = np.sum(rdot[w] ** 2, axis=1, keepdims=True)
                rddot[w] = speed2 / sg.radius**2 * (np.asarray(sg.center) - r[w])
    events = blend_events(reference)
    for (a, *_), (b, *_) in itertools.pairwise(events):
        if b - a < tb - 1e-9:
            raise InputError(f"blend time tb = {tb} s is longer than the segment between the "
                             f"corners at t = {a:g} s and t = {b:g} s: the blends would overlap")
    for tc, pc, v1, v2 in events:
        ts = tc - tb / 2
        w = (t >= ts - 1e-12) & (t <= tc + tb / 2 + 1e-12)
        if np.abs(rddot[w]).max() > 0:
            raise InputError(f"corner at t = {tc:g} s: a blend of tb = {tb} s needs straight "
                             "segments on both sides for tb/2; the reference curves there")
        s = (t[w] - ts)[:, None]
        r[w] = pc - v1 * (tb / 2) + v1 * s + (v2 - v1) * s**2 / (2 * tb)
        rdot[w] = v1 + (v2 - v1) * s / tb
        rddot[w] = (v2 - v1) / tb
    return dataclasses.replace(reference, r=r.reshape(shape), rdot=rdot.reshape(shape),
                               rddot=rddot.reshape(shape), corners=())


def two_step_tables(job: Job, run: RunSpec, reference: Any) -> Tables:
    """Tables of the two-step baseline for `run` (blend time run.blend) on `reference`."""
    from lqtrack.solution import laws, solver

    assert run.blend is not None
    rb = blend_corners(reference, run.blend)
    N, J, T = rb.N, rb.J, rb.T
    kind = job.plant["kind"]
    r = np.asarray(rb.r, float).reshape(N, J, 1)
    rdot = np.asarray(rb.rdot, float).reshape(N, J)
    rddot = np.asarray(rb.rddot, float).reshape(N, J)
    prov = laws.provenance(job, run, blend=run.blend, feedforward=run.feedforward)
    if kind in ("hydraulic", "single_integrator"):
        Kp = servo_gain(job, run)
        K = job.plant["K"]
        u_ff = rdot / K
        if kind == "hydraulic" and run.feedforward == "velocity_accel":
            u_ff = u_ff + (2 * job.plant["zeta"] / job.plant["omega_h"]) * rddot / K
        return Tables(law="p_feedback", T=T, t0=rb.t0, G=np.full((1, J, 1, 1), -Kp),
                      F=np.full((J, 1, 1), Kp), Kv=np.zeros((J, 1, 1)), r=r,
                      u_ff=u_ff.reshape(N, J, 1), h=np.zeros((N, J, 1)),
                      provenance={**prov, "Kp": Kp})
    if kind == "two_link_arm":
        Q, P, S = laws.weights(job, run)
        sol = solver.solve(laws.model_plant(job), rb, Q=Q, P=P, S=S, method=run.method,
                           horizon=run.horizon, accel_ff=True)
        return Tables(law="computed_torque", T=T, t0=rb.t0, G=sol.G,
                      F=np.zeros((J, 1, 1)), Kv=np.zeros((J, 1, 1)), r=r, u_ff=sol.u_ff,
                      h=sol.h, x_opt=sol.x_opt, y_opt=sol.y_opt, u_opt=sol.u_opt,
                      model=laws.arm_model(job), provenance={**prov, "Q": Q, "P": P, "S": S})
    raise InputError(f"{job.path}: run {run.name!r}: law two_step is not defined for plant "
                     f"{kind!r}")
