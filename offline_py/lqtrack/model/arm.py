"""The planar 2-link arm's kinematics along a whole task-space trajectory (§5)."""

from __future__ import annotations

import numpy as np

from lqtrack.errors import InputError


def joint_motion(l1: float, l2: float, elbow: str, p: np.ndarray, pd: np.ndarray,
                 pdd: np.ndarray, *, clip: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint angles q, rates q' and accelerations q'' (each (N, 2)) of the arm whose tip moves
    p, p', p'' (N, 2), by inverse kinematics on the elbow branch: q' = J^-1 p',
    q'' = J^-1 (p'' - J' q'). A tip out of reach is refused (InputError naming the sample), or
    with clip taken to the nearest reachable angle."""
    c2 = (p[:, 0] ** 2 + p[:, 1] ** 2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if clip:
        c2 = np.clip(c2, -1.0, 1.0)
    elif np.any(np.abs(c2) >= 1.0):
        k = int(np.argmax(np.abs(c2) >= 1.0))
        raise InputError(f"y* leaves the arm's reach at sample {k} (|l1 - l2| < |p| < l1 + l2): "
                         "no joint angles")
    q2 = np.arccos(c2) * (1.0 if elbow == "positive" else -1.0)
    q1 = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    Jq = np.empty((len(q1), 2, 2))
    Jq[:, 0, 0], Jq[:, 0, 1] = -l1 * s1 - l2 * s12, -l2 * s12
    Jq[:, 1, 0], Jq[:, 1, 1] = l1 * c1 + l2 * c12, l2 * c12
    qd = np.linalg.solve(Jq, pd[..., None])[..., 0]
    w1, w12 = qd[:, 0], qd[:, 0] + qd[:, 1]
    jdqd = np.stack([-l1 * c1 * w1**2 - l2 * c12 * w12**2,
                     -l1 * s1 * w1**2 - l2 * s12 * w12**2], -1)
    qdd = np.linalg.solve(Jq, (pdd - jdqd)[..., None])[..., 0]
    return np.stack([q1, q2], -1), qd, qdd
