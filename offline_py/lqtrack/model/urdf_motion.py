"""A URDF arm's joint motion and torques along a predicted trajectory of law 10 (docs/arms.md,
"Computed torque"), off-line with pinocchio: what the runtime's computed torque commands when
its axes follow the predicted x* with the commands u*. The runtime evaluates the same law with
its own Newton-Euler code (cpp/core); this is pinocchio's, so the two are independent."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lqtrack.model.urdf import UrdfArm, _pinocchio
from lqtrack.model.urdf_ik import solve_path


@dataclass(frozen=True)
class LawParams:
    """The model section of a urdf_torque table: the axes' rows (None: joint space), the
    null-space gains, the Coulomb velocity and the rest pose."""

    rows: tuple[int, ...] | None
    null_kp: float
    null_kd: float
    coulomb_velocity: float
    q_rest: np.ndarray

    @classmethod
    def of(cls, model: np.ndarray) -> LawParams:
        m = np.asarray(model, dtype=float)
        rows = tuple(int(r) for r in m[1:4] if r >= 0) if m[0] == 1.0 else None
        return cls(rows, float(m[4]), float(m[5]), float(m[6]), m[7:].copy())


def joint_motion(arm: UrdfArm, law: LawParams, t: np.ndarray, x: np.ndarray, u: np.ndarray,
                 q_from: np.ndarray | None = None, where: str = "predicted path"
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd), each (N, nv), of the axes' states x (N, J, 2) and commands u (N, J).
    Joint space: q, qd = x, qdd = u. Task space: q the inverse kinematics of the predicted
    frame positions nearest the rest pose (q_from: where the Newton steps start, the previous
    piece's last q), qd = J+ xdot, and qdd = J+ (u - Jdot qd) + (I - J+ J) z with the runtime's
    null-space term z = -k_d qd - k_p (q - q_rest)."""
    if law.rows is None:
        return x[:, :, 0].copy(), x[:, :, 1].copy(), np.array(u, dtype=float)
    pin = _pinocchio()
    m, fid = arm.model, arm.frame_id
    rows = np.asarray(law.rows)
    q = np.asarray(solve_path(arm, t, x[:, :, 0], law.q_rest, rows=law.rows,
                              manipulability_min=0.0, where=where, rates=False,
                              q_from=q_from).q)
    data = m.createData()
    qd, qdd = np.empty_like(q), np.empty_like(q)
    world = pin.LOCAL_WORLD_ALIGNED
    eye = np.eye(m.nv)
    for k in range(q.shape[0]):
        J = np.asarray(pin.computeFrameJacobian(m, data, q[k], fid, world))[rows]
        Jp = np.linalg.pinv(J, rcond=1e-12)
        qd[k] = Jp @ x[k, :, 1]
        pin.forwardKinematics(m, data, q[k], qd[k], np.zeros(m.nv))
        jdqd = np.asarray(pin.getFrameClassicalAcceleration(m, data, fid, world).linear)[rows]
        z = -law.null_kd * qd[k] - law.null_kp * (q[k] - law.q_rest)
        qdd[k] = Jp @ (u[k] - jdqd) + (eye - Jp @ J) @ z
    return q, qd, qdd


def joint_torques(arm: UrdfArm, law: LawParams, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                  ) -> np.ndarray:
    """(N, nv) the computed torque M(q) qdd + b(q, qd) + f(qd) of the law (pinocchio's rnea),
    f the URDF's damping qd + friction tanh(qd / coulomb_velocity), as the runtime adds it."""
    pin = _pinocchio()
    m = arm.model
    data = m.createData()
    tau = np.array([np.asarray(pin.rnea(m, data, a, b, c)) for a, b, c in zip(q, qd, qdd,
                                                                                strict=True)])
    damping, friction = np.asarray(m.damping), np.asarray(m.friction)
    return tau + damping * qd + friction * np.tanh(qd / law.coulomb_velocity)
