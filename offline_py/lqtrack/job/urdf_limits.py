"""A URDF arm job's joint limits along the predicted run: the torque each joint gets (the
emulated arm clamps at hardware.torque_limit, else the URDF's effort) and the URDF's joint
speed limit, against the joint motion of law 10 on the predicted trajectory
(lqtrack.model.urdf_motion). `lqtrack check` refuses beyond them; design-to-spec slows the
reference to them (docs/job-format.md, "[design]")."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class JointLimit:
    key: str                    # what the user edits: hardware.torque_limit or the URDF's
    signal: str                 # tau (joint torque) or qd (joint speed)
    values: tuple[float, ...]   # per joint, inf where unlimited
    unit: str


def _unlimited_as_inf(values: np.ndarray) -> tuple[float, ...]:
    """The URDF writes no limit as 0 (pinocchio's default for a missing attribute)."""
    return tuple(float(v) if v > 0.0 else math.inf for v in values)


def joint_limits(job: Any, hw: dict[str, Any]) -> list[JointLimit]:
    """The finite joint limits of the job's arm with the run's hardware `hw`."""
    from lqtrack.job.urdf_job import arm_of

    arm = arm_of(job)
    lim = arm.limits()
    if hw.get("torque_limit") is not None:
        tau = JointLimit("hardware.torque_limit", "tau", (float(hw["torque_limit"]),) * arm.nv,
                         "N m")
    else:
        tau = JointLimit("the URDF's effort", "tau", _unlimited_as_inf(lim["effort"]), "N m")
    speed = JointLimit("the URDF's velocity", "qd", _unlimited_as_inf(lim["velocity"]), "rad/s")
    return [w for w in (tau, speed) if any(math.isfinite(v) for v in w.values)]


class JointMotion:
    """The law's joint motion and torques along the predicted run, block by block: call it with
    each block's predicted (x, u); the inverse kinematics of a task-space path continues from
    the previous block's last pose."""

    def __init__(self, job: Any, src: Any) -> None:
        from lqtrack.job.urdf_job import arm_of
        from lqtrack.model.urdf_motion import LawParams

        self.arm, self.law, self.src = arm_of(job), LawParams.of(src.model), src
        self.q_last: np.ndarray | None = None
        self.where = f"{job.path}: the predicted path"

    def __call__(self, k0: int, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """{'tau': (L, nv), 'qd': (L, nv)} for the block's rows k0.. (x (L, J, n), u (L, J, m))."""
        from lqtrack.model.urdf_motion import joint_motion, joint_torques

        t = self.src.t0 + (k0 + np.arange(x.shape[0])) * self.src.T
        q, qd, qdd = joint_motion(self.arm, self.law, t, x[:, :, :2], u[:, :, 0], self.q_last,
                                  self.where)
        self.q_last = q[-1].copy()
        return {"tau": joint_torques(self.arm, self.law, q, qd, qdd), "qd": qd}


class UrdfWatch:
    """LimitWatch for a URDF arm: the predicted joint torques and speeds against joint_limits,
    the first refusal per limit naming the joint, the time and the value."""

    def __init__(self, job: Any, run: Any, src: Any, rows: int) -> None:
        self.job, self.run, self.src, self.rows = job, run, src, rows
        self.limits = joint_limits(job, job.run_hardware(run))
        self.motion = JointMotion(job, src) if self.limits else None
        self.names = self.motion.arm.joint_names if self.motion else []
        # per limit: (ratio, value, k, joint) of the worst sample so far
        self.best: list[tuple[float, float, int, int] | None] = [None] * len(self.limits)

    def __call__(self, k0: int, x: np.ndarray, u: np.ndarray) -> None:
        n = self.rows - k0
        sig = self.motion(k0, x[:n], u[:n])
        for i, lim in enumerate(self.limits):
            v = sig[lim.signal]
            r = np.abs(v) / np.asarray(lim.values)
            k, j = np.unravel_index(int(np.argmax(r)), r.shape)
            if self.best[i] is None or r[k, j] > self.best[i][0]:
                self.best[i] = (float(r[k, j]), float(v[k, j]), int(k0 + k), int(j))

    def finish(self, report: Any) -> list[str]:
        out = []
        for lim, best in zip(self.limits, self.best, strict=True):
            if best is None:
                continue
            ratio, value, k, j = best
            t = self.src.t0 + k * self.src.T
            what = "torque" if lim.signal == "tau" else "speed"
            report.joints.append(f"peak {what} {abs(value):.4g} {lim.unit} at t = {t:.3f} s "
                                 f"on joint {self.names[j]} ({100 * ratio:.1f} % of {lim.key})")
            if ratio > 1.0 + 1e-12:
                out.append(f"{self.job.path}: run {self.run.name!r}: the predicted run asks "
                           f"{what} {value:.4g} {lim.unit} of joint {self.names[j]} at t = "
                           f"{t:.3f} s, beyond {lim.key} {lim.values[j]:g} {lim.unit}: slow "
                           "the reference (or [design]) or raise the limit")
        return out
