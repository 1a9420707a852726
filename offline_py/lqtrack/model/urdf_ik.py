"""Inverse kinematics of a URDF arm along a whole task-space path, off-line (pinocchio).

Per sample, Newton steps from the previous sample's solution converge to the joint angles
nearest the start pose that put the frame on the path: q minimising |q - q_start| subject to
p(q) = p_k (the step is J^+ e plus the null-space pull N (q_start - q), whose fixed point is
that minimum). Each sample is refused, with its time and a joint, where the path leaves the
workspace, passes near a singularity (the manipulability sqrt(det(J J^T)) of the task rows
below a bound) or drives a joint beyond its URDF limits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lqtrack.errors import InputError
from lqtrack.model.urdf import UrdfArm, _pinocchio


@dataclass
class JointPath:
    q: np.ndarray        # (N, nv), rad or m
    qd: np.ndarray       # (N, nv), from q on the grid (central differences)
    qdd: np.ndarray      # (N, nv)
    manipulability: np.ndarray  # (N,)


def frame_position(arm: UrdfArm, q: np.ndarray) -> np.ndarray:
    pin = _pinocchio()
    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, q)
    return np.array(pin.updateFramePlacement(arm.model, data, arm.frame_id).translation)


def _position(pin, arm: UrdfArm, data, q: np.ndarray) -> np.ndarray:
    pin.forwardKinematics(arm.model, data, q)
    return np.asarray(pin.updateFramePlacement(arm.model, data, arm.frame_id).translation)


def _task_jacobian(pin, arm: UrdfArm, data, q: np.ndarray, rows: np.ndarray) -> np.ndarray:
    J = pin.computeFrameJacobian(arm.model, data, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
    return np.asarray(J)[rows]


def _lost_joint(arm: UrdfArm, J: np.ndarray) -> str:
    """The joint that moves most along the direction the frame can barely move in: the
    smallest task singular value's right singular vector."""
    _, _, vt = np.linalg.svd(J)
    return arm.joint_names[int(np.argmax(np.abs(vt[J.shape[0] - 1])))]


def solve_path(arm: UrdfArm, t: np.ndarray, p: np.ndarray, q_start: np.ndarray, *,
               rows: tuple[int, ...] = (0, 1, 2), manipulability_min: float = 1e-3,
               tol: float = 1e-10, where: str = "reference", rates: bool = True,
               q_from: np.ndarray | None = None) -> JointPath:
    """Joint angles along the frame positions p (N, len(rows)) in base coordinates (the
    components `rows` of the frame origin) at times t, nearest q_start; `rates`: refuse speeds
    and torques beyond the URDF's limits too; `q_from`: the first sample's Newton start (a
    path continued from an earlier piece), else q_start."""
    pin = _pinocchio()
    m = arm.model
    data = m.createData()
    rows_a = np.asarray(rows)
    lower, upper = np.asarray(m.lowerPositionLimit), np.asarray(m.upperPositionLimit)
    q = np.array(q_start if q_from is None else q_from, dtype=float)
    qs = np.array(q_start, dtype=float)
    out = np.empty((len(t), m.nv))
    w = np.empty(len(t))
    for k in range(len(t)):
        target = p[k]
        for _ in range(30):
            e = target - _position(pin, arm, data, q)[rows_a]
            J = _task_jacobian(pin, arm, data, q, rows_a)
            Jp = np.linalg.pinv(J, rcond=1e-12)
            null = (np.eye(m.nv) - Jp @ J) @ (qs - q)
            if np.linalg.norm(e) <= tol and np.linalg.norm(null) <= 1e-12:
                break
            # Damped step on the task error (bounded near the workspace's edge), then the pull.
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-10 * np.eye(len(rows_a)), e) + null
        e = target - _position(pin, arm, data, q)[rows_a]
        J = _task_jacobian(pin, arm, data, q, rows_a)
        here = f"{where}: at t = {t[k]:.6g} s (sample {k})"
        if np.linalg.norm(e) > 1e-6:
            raise InputError(f"{here} the path leaves the workspace: the frame {arm.frame!r} "
                             f"stays {np.linalg.norm(e):.3g} m from {np.round(target, 6).tolist()} "
                             f"(the lost direction moves mostly joint {_lost_joint(arm, J)})")
        bad = np.flatnonzero((q < lower - 1e-12) | (q > upper + 1e-12))
        if bad.size:
            i = int(bad[0])
            side, lim = ("upper", upper[i]) if q[i] > upper[i] else ("lower", lower[i])
            raise InputError(f"{here} joint {arm.joint_names[i]} = {q[i]:.6g} beyond its {side} "
                             f"limit {lim:.6g} (URDF)")
        w[k] = float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
        if w[k] < manipulability_min:
            raise InputError(f"{here} the path passes near a singularity: manipulability "
                             f"{w[k]:.3g} < manipulability_min = {manipulability_min:g} "
                             f"(the lost direction moves mostly joint {_lost_joint(arm, J)})")
        out[k] = q
    T = float(t[1] - t[0]) if len(t) > 1 else 1.0
    qd = np.gradient(out, T, axis=0) if len(t) > 2 else np.zeros_like(out)
    qdd = np.gradient(qd, T, axis=0) if len(t) > 2 else np.zeros_like(out)
    path = JointPath(q=out, qd=qd, qdd=qdd, manipulability=w)
    if rates:
        _check_rates(arm, t, path, where)
    return path


def path_torques(arm: UrdfArm, path: JointPath) -> np.ndarray:
    """The joint torques (N, nv) the path needs: pinocchio's inverse dynamics (rnea) plus the
    URDF's joint damping."""
    pin = _pinocchio()
    m = arm.model
    data = m.createData()
    damping = np.asarray(m.damping)
    return np.array([np.asarray(pin.rnea(m, data, q, qd, qdd)) + damping * qd
                     for q, qd, qdd in zip(path.q, path.qd, path.qdd, strict=True)])


def _check_rates(arm: UrdfArm, t: np.ndarray, path: JointPath, where: str) -> None:
    """The URDF's velocity and effort limits along the path: the first sample beyond either is
    refused with its time and joint."""
    m = arm.model
    tau = path_torques(arm, path)
    checks = (("speed", np.abs(path.qd), np.asarray(m.velocityLimit), "velocity"),
              ("torque", np.abs(tau), np.asarray(m.effortLimit), "effort"))
    first = None
    for what, value, limit, key in checks:
        over = value > limit[None, :] * (1.0 + 1e-12)
        if over.any():
            k, i = np.argwhere(over)[0]
            if first is None or k < first[0]:
                first = (int(k), int(i), what, float(value[k, i]), float(limit[i]), key)
    if first is not None:
        k, i, what, value, limit, key = first
        raise InputError(f"{where}: at t = {t[k]:.6g} s (sample {k}) joint {arm.joint_names[i]} "
                         f"needs {what} {value:.6g}, beyond its URDF {key} limit {limit:.6g}")


def plane_path(arm: UrdfArm, q_start: np.ndarray, xy: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """A planar path (N, 2) placed in the workspace: its first point at the frame's start
    position, its x and y along the two orthonormal base-frame directions axes (2, 3)."""
    p0 = frame_position(arm, q_start)
    return p0 + (xy - xy[0]) @ np.asarray(axes, dtype=float)
