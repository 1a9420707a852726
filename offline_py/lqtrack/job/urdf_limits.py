"""A URDF arm job's joint limits along the predicted run: the torque each joint gets (the
emulated arm clamps at hardware.torque_limit, else the URDF's effort) and the URDF's joint
speed limit, against the joint motion of law 10 on the predicted trajectory
(lqtrack.model.urdf_motion). `lqtrack check` refuses beyond them; design-to-spec slows the
reference to them (docs/job-format.md, "[design]"). A prismatic joint's torque is a force (N)
and its speed m/s; a revolute joint's N m and rad/s."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

# pinocchio's joint models of a URDF prismatic joint: along x, y, z, or another axis
_PRISMATIC = re.compile(r"JointModelP[XYZ]|JointModelPrismaticUnaligned")


@dataclass(frozen=True)
class JointLimit:
    key: str                    # what the user edits: hardware.torque_limit or the URDF's
    signal: str                 # tau (joint torque or force) or qd (joint speed)
    values: tuple[float, ...]   # per joint, inf where unlimited
    units: tuple[str, ...]      # per joint: N m or N (tau), rad/s or m/s (qd)

    @property
    def unit(self) -> str:
        """The joints' unit, both where revolute and prismatic joints mix ("N m or N")."""
        return " or ".join(dict.fromkeys(self.units))


def prismatic(arm: Any) -> tuple[bool, ...]:
    """Per joint of the arm (lqtrack.model.urdf.UrdfArm): whether it slides, from pinocchio's
    joint model of the URDF's joint type."""
    m = arm.model
    return tuple(bool(_PRISMATIC.fullmatch(m.joints[j].shortname())) for j in range(1, m.njoints))


def _units(arm: Any, signal: str) -> tuple[str, ...]:
    slide, turn = ("N", "N m") if signal == "tau" else ("m/s", "rad/s")
    return tuple(slide if p else turn for p in prismatic(arm))


def _what(signal: str, slides: bool) -> str:
    return ("force" if slides else "torque") if signal == "tau" else "speed"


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
                         _units(arm, "tau"))
    else:
        tau = JointLimit("the URDF's effort", "tau", _unlimited_as_inf(lim["effort"]),
                         _units(arm, "tau"))
    speed = JointLimit("the URDF's velocity", "qd", _unlimited_as_inf(lim["velocity"]),
                       _units(arm, "qd"))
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
    the first refusal per limit naming the joint, the time and the value; and each joint's own
    peaks (joint_peaks, what `lqtrack generate` prints). `peaks`: evaluate the joint motion
    even where no limit is finite."""

    def __init__(self, job: Any, run: Any, src: Any, rows: int, *, peaks: bool = False) -> None:
        self.job, self.run, self.src, self.rows = job, run, src, rows
        self.limits = joint_limits(job, job.run_hardware(run))
        self.motion = JointMotion(job, src) if self.limits or peaks else None
        arm = self.motion.arm if self.motion else None
        self.names = arm.joint_names if arm else []
        self.slides = prismatic(arm) if arm else ()
        # per limit: (ratio, value, k, joint) of the worst sample so far
        self.best: list[tuple[float, float, int, int] | None] = [None] * len(self.limits)
        # per signal: each joint's largest |value| so far and its sample
        self.peak: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, k0: int, x: np.ndarray, u: np.ndarray) -> None:
        n = self.rows - k0
        sig = self.motion(k0, x[:n], u[:n])
        for name, v in sig.items():
            a = np.abs(v)
            k = np.argmax(a, axis=0)
            top = a[k, np.arange(a.shape[1])]
            if name not in self.peak:
                self.peak[name] = (top, k0 + k)
            else:
                old, ks = self.peak[name]
                more = top > old
                self.peak[name] = (np.where(more, top, old), np.where(more, k0 + k, ks))
        for i, lim in enumerate(self.limits):
            v = sig[lim.signal]
            r = np.abs(v) / np.asarray(lim.values)
            k, j = np.unravel_index(int(np.argmax(r)), r.shape)
            if self.best[i] is None or r[k, j] > self.best[i][0]:
                self.best[i] = (float(r[k, j]), float(v[k, j]), int(k0 + k), int(j))

    def joint_peaks(self) -> list[dict[str, Any]]:
        """Per joint: its name, whether it slides, and per signal ("tau", "qd") the peak |value|,
        its time, unit and limit (inf where unlimited) with the limit's key."""
        hw = self.job.run_hardware(self.run)
        by_signal = {lim.signal: lim for lim in joint_limits(self.job, hw)}
        out = []
        for j, name in enumerate(self.names):
            row: dict[str, Any] = {"joint": name, "prismatic": self.slides[j]}
            for sig in ("tau", "qd"):
                lim = by_signal.get(sig)
                top, ks = self.peak[sig]
                row[sig] = {"value": float(top[j]), "t": float(self.src.t0 + ks[j] * self.src.T),
                            "unit": _units(self.motion.arm, sig)[j],
                            "limit": lim.values[j] if lim else math.inf,
                            "key": lim.key if lim else None}
            out.append(row)
        return out

    def finish(self, report: Any) -> list[str]:
        out = []
        for lim, best in zip(self.limits, self.best, strict=True):
            if best is None:
                continue
            ratio, value, k, j = best
            t = self.src.t0 + k * self.src.T
            what, unit = _what(lim.signal, self.slides[j]), lim.units[j]
            report.joints.append(f"peak {what} {abs(value):.4g} {unit} at t = {t:.3f} s "
                                 f"on joint {self.names[j]} ({100 * ratio:.1f} % of {lim.key})")
            if ratio > 1.0 + 1e-12:
                out.append(f"{self.job.path}: run {self.run.name!r}: the predicted run asks "
                           f"{what} {value:.4g} {unit} of joint {self.names[j]} at t = "
                           f"{t:.3f} s, beyond {lim.key} {lim.values[j]:g} {unit}: slow "
                           "the reference (or [design]) or raise the limit")
        return out


def predicted_joints(job: Any, run: Any, src: Any, x: np.ndarray, u: np.ndarray, rows: int
                     ) -> list[dict[str, Any]]:
    """Each joint's peak torque (or force) and speed over the first `rows` samples of the
    predicted run (x, u), evaluated as `lqtrack check` evaluates them (UrdfWatch)."""
    watch = UrdfWatch(job, run, src, rows, peaks=True)
    watch(0, x, u)
    return watch.joint_peaks()
