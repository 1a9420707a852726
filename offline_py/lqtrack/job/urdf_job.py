"""A job's [plant] kind = "urdf" (docs/job-format.md): the arm read from its URDF, the space the
law runs in (one axis per joint, the frame's position in a coordinate plane of the base, or
its full position x, y, z in the base),
the start pose and the off-line inverse kinematics of the whole reference, the law 10
parameters, and the arm's lines of PLANT.toml and of the plant-model text."""

from __future__ import annotations

import hashlib
import math
from typing import Any

import numpy as np

from lqtrack.errors import InputError

PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
_ARMS: dict[tuple[str, str], Any] = {}
_STARTS: dict[tuple[str, str, str], np.ndarray] = {}


def arm_of(job: Any) -> Any:
    """The job's arm (lqtrack.model.urdf.UrdfArm), read once per job file and hash."""
    from lqtrack.model.urdf import load_arm

    key = (str(job.path), job.hash)
    if key not in _ARMS:
        pl = job.plant
        urdf = None if pl["urdf"] is None else job.path.parent / pl["urdf"]
        _ARMS[key] = load_arm(urdf=urdf, robot=pl["robot"], frame=pl["frame"],
                              locked=pl["locked"], where=f"{job.path}: plant")
    return _ARMS[key]


def task_rows(job: Any, J: int) -> tuple[int, ...] | None:
    """The frame-origin components the axes are (task space), None for joint space: one axis
    per joint is joint space, two axes are the coordinates of plant.plane (default "xz"), three
    the frame's full position (x, y, z); a plane key with other than 2 axes contradicts them."""
    nv = arm_of(job).nv
    plane = job.plant["plane"]
    if J == nv:
        if plane is not None:
            raise InputError(f"{job.path}: plant.plane = {plane!r}: a reference of {J} axes on "
                             f"this {nv}-joint arm is joint space (one axis per joint), with no "
                             f"plane; remove plant.plane or give 2 axes")
        return None
    if J == 3 and nv > 3:
        if plane is not None:
            raise InputError(f"{job.path}: plant.plane = {plane!r}: a reference of 3 axes is the "
                             f"frame's full position (x, y, z) in the base, with no plane; remove "
                             f"plant.plane or give 2 axes")
        return (0, 1, 2)
    if J != 2:
        task = [f"2 (the frame in plant.plane = {plane or 'xz'!r})"] * (nv > 2)
        task += ["3 (its x, y, z)"] * (nv > 3)
        raise InputError(f"{job.path}: [reference]: {J} axes on a {nv}-joint arm, expected "
                         + " or ".join([f"{nv} (one per joint)", *task]))
    return PLANES[plane or "xz"]


def coordinate_names(job: Any, J: int) -> list[str]:
    """The names of the axes' coordinates: "x", "y", "z" of the frame in the base for task
    space (a plane's two letters for 2 axes), the URDF's joint names for joint space."""
    rows = task_rows(job, J)
    return arm_of(job).joint_names[:J] if rows is None else ["xyz"[i] for i in rows]


def start_pose(job: Any, reference: Any) -> np.ndarray:
    """The joint angles the arm starts at: the reference's first sample (joint space), or the
    inverse kinematics of the whole path from plant.q0 (task space), which refuses -- naming
    the time and the joint -- a path that leaves the workspace, passes a joint limit or comes
    near a singularity."""
    r = np.asarray(reference.r, float).reshape(reference.N, -1)
    t = reference.t0 + np.arange(reference.N) * reference.T
    key = (str(job.path), job.hash, hashlib.sha256(r.tobytes() + t.tobytes()).hexdigest())
    if key not in _STARTS:  # solved once per job and reference (check, then the tables)
        _STARTS[key] = _solve_start(job, r, t)
    return _STARTS[key].copy()


def _solve_start(job: Any, r: np.ndarray, t: np.ndarray) -> np.ndarray:
    arm = arm_of(job)
    rows = task_rows(job, r.shape[1])
    where = f"{job.path}: [reference]"
    if rows is None:
        lim = arm.limits()
        for i, name in enumerate(arm.joint_names):
            for side, bad in (("lower", r[:, i] < lim["lower"][i] - 1e-12),
                              ("upper", r[:, i] > lim["upper"][i] + 1e-12)):
                if bad.any():
                    k = int(np.argmax(bad))
                    raise InputError(f"{where}: at t = {t[k]:.6g} s (sample {k}) joint {name} = "
                                     f"{r[k, i]:.6g} beyond its {side} limit "
                                     f"{lim[side][i]:.6g} (URDF)")
        return r[0].copy()
    from lqtrack.model.urdf_ik import solve_path

    if job.plant["q0"] is None or len(job.plant["q0"]) != arm.nv:
        raise InputError(f"{job.path}: plant.q0: a task-space path needs the start pose of the "
                         f"inverse kinematics, an array of {arm.nv} joint angles "
                         f"({', '.join(arm.joint_names)}), got {job.plant['q0']!r}")
    q0 = np.array(job.plant["q0"], dtype=float)
    # no speeds or torques of the reference itself: its corners' velocity steps ask of the
    # joints what the loop never does; `check` judges them on the predicted run
    # (lqtrack.job.urdf_limits), the motion the controller makes
    path = solve_path(arm, t, r, q0, rows=rows,
                      manipulability_min=job.plant["manipulability_min"], where=where,
                      rates=False)
    return np.asarray(path.q)[0].copy()


def null_gains(job: Any, run: Any) -> tuple[float, float]:
    """The null-space term's k_p, k_d (docs/arms.md): the plant's, else at the task axes'
    bandwidth omega = (Q / P)^(1/4) of the double integrator: omega^2 and sqrt(2) omega."""
    from lqtrack.solution.laws import weights

    Q, P, _ = weights(job, run)
    w = (Q / P) ** 0.25
    kp = job.plant["null_kp"] if job.plant["null_kp"] is not None else w * w
    kd = job.plant["null_kd"] if job.plant["null_kd"] is not None else math.sqrt(2.0) * w
    return float(kp), float(kd)


def law_params(job: Any, run: Any, J: int, q_rest: np.ndarray) -> np.ndarray:
    """The model section of a urdf_torque table (docs/table-format.md, law 10)."""
    rows = task_rows(job, J)
    r = list(rows or ()) + [-1] * (3 - len(rows or ()))
    kp, kd = null_gains(job, run) if rows else (0.0, 0.0)
    vc = job.plant["coulomb_velocity"] or 0.01
    return np.array([1.0 if rows else 0.0, *r, kp, kd, vc, *q_rest], dtype=float)


def plant_model_fields(job: Any) -> list[str]:
    """What the plant-model text adds for kind urdf: the joint count (the arm itself is
    compared value by value, docs/runtime-config.md)."""
    return [f"nv={arm_of(job).nv}"]


def plant_toml_lines(job: Any, hw: dict[str, Any], axes: int, q0: Any) -> list[str]:
    """[plant] lines of PLANT.toml for the arm (docs/runtime-config.md, kind "urdf")."""
    arm = arm_of(job)
    values = ", ".join(repr(float(v)) for v in arm.values())
    effort = arm.limits()["effort"]
    tau = hw["torque_limit"] if hw["torque_limit"] is not None else [
        float(e) if e > 0 else math.inf for e in effort]
    q = [float(v) for v in (q0 if q0 is not None else np.zeros(arm.nv))]

    def toml(x: Any) -> str:
        if isinstance(x, list):
            return "[" + ", ".join(toml(v) for v in x) + "]"
        return "inf" if math.isinf(x) else repr(float(x))

    lines = [f"axes = {axes}", f"model = [{values}]", f"q0 = {toml(q)}",
             f"qd0 = {toml([0.0] * arm.nv)}", f"tau_max = {toml(tau)}",
             f"sub_rate = {toml(hw['sub_rate'])}"]
    if job.plant["coulomb_velocity"] is not None:
        lines.append(f"coulomb_velocity = {toml(job.plant['coulomb_velocity'])}")
    return lines


def urdf_sha256(path: Any, plant: dict[str, Any]) -> str:
    """SHA-256 (hex) of the bytes of the URDF a job at `path` reads (plant.urdf, relative to
    the job file; or plant.robot's in example-robot-data): the job and run hashes include it, so
    an edited URDF makes the tables and logs made from it stale."""
    from lqtrack import files
    from lqtrack.model.urdf import robot_urdf

    try:
        urdf = (path.parent / plant["urdf"] if plant["urdf"] is not None
                else robot_urdf(plant["robot"]))
        data = files.read_input(urdf, "URDF", files.MAX_JOB_BYTES)
    except InputError as exc:
        key = "urdf" if plant["urdf"] is not None else "robot"
        raise InputError(f"{path}: plant.{key}: {exc}") from None
    return hashlib.sha256(data).hexdigest()
