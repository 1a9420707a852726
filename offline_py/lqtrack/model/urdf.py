"""URDF arms off-line: the URDF read by pinocchio, reduced to its moving joints, and exported
as the description of docs/arms.md ("The exported model"), which the runtime evaluates with
its own Newton-Euler and composite-body code (cpp/core urdf_model.hpp). pinocchio, and
example-robot-data for robots by name, come with the `arms` extra; without them this module
refuses with one line saying what to install."""

from __future__ import annotations

import hashlib
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack.errors import InputError

HEADER_VALUES = 20  # = kUrdfHeaderValues
JOINT_VALUES = 33   # = kUrdfJointValues
MODEL_VERSION = 1
MAX_JOINTS = 8

# robot = NAME: the URDF in example-robot-data's share/ directory, and the joints a job locks
# by default (a Panda's gripper fingers).
ROBOTS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", (), "tool0"),
    "panda": ("panda_description/urdf/panda.urdf",
              ("panda_finger_joint1", "panda_finger_joint2"), "panda_hand"),
}


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError:
        raise InputError("plant.kind = 'urdf' needs pinocchio: pip install 'lqtrack[arms]' "
                         "(the pin package)") from None
    return pinocchio


def robot_urdf(name: str) -> Path:
    """The URDF of an example-robot-data robot, found under the wheel's cmeel prefix (its
    Python loader is not needed)."""
    if name not in ROBOTS:
        raise InputError(f"plant.robot = {name!r}: expected one of {', '.join(sorted(ROBOTS))}")
    rel = ROBOTS[name][0]
    for base in sys.path:
        path = Path(base, "cmeel.prefix", "share", "example-robot-data", "robots", rel)
        if path.is_file():
            return path
    raise InputError(f"plant.robot = {name!r}: share/example-robot-data/robots/{rel} not found "
                     "under any cmeel.prefix on sys.path: pip install 'lqtrack[arms]' "
                     "(example-robot-data)")


def robot_defaults(name: str) -> tuple[tuple[str, ...], str]:
    """(locked joints, end-effector frame) a job on robot NAME gets unless it says otherwise."""
    return ROBOTS[name][1], ROBOTS[name][2]


def strip_geometry(text: str) -> str:
    """The URDF without <visual> and <collision> elements: the dynamics need neither, and their
    meshes are files the runtime never reads."""
    root = ET.fromstring(text)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    return ET.tostring(root, encoding="unicode")


@dataclass
class UrdfArm:
    """A URDF arm as pinocchio models it, its moving joints only (locked ones fixed)."""
    model: Any            # pinocchio.Model (reduced)
    frame: str
    frame_id: int
    joint_names: list[str]
    source: str           # what the URDF was: a path or robot name
    text: str             # the URDF text read (geometry stripped)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    def values(self) -> np.ndarray:
        return export_values(self)

    def model_hash(self) -> str:
        """SHA-256 of the exported values' float64 bytes: one name for this model."""
        return hashlib.sha256(self.values().astype("<f8").tobytes()).hexdigest()

    def limits(self) -> dict[str, np.ndarray]:
        m = self.model
        return {"lower": np.array(m.lowerPositionLimit), "upper": np.array(m.upperPositionLimit),
                "velocity": np.array(m.velocityLimit), "effort": np.array(m.effortLimit)}


def load_arm(*, urdf: str | os.PathLike[str] | None = None, robot: str | None = None,
             frame: str | None = None, locked: tuple[str, ...] | list[str] | None = None,
             lock_values: dict[str, float] | None = None, where: str = "plant") -> UrdfArm:
    """Read a URDF (a path, or an example-robot-data robot by name), lock the joints named in
    `locked` at `lock_values` (0 by default), and check what the runtime supports: a fixed
    base, 1..8 revolute or prismatic joints, the frame by name."""
    pin = _pinocchio()
    if (urdf is None) == (robot is None):
        raise InputError(f"{where}: give exactly one of urdf = PATH and robot = NAME")
    if robot is not None:
        path = robot_urdf(robot)
        default_locked, default_frame = robot_defaults(robot)
        locked = default_locked if locked is None else locked
        frame = default_frame if frame is None else frame
        source = robot
    else:
        path = Path(urdf)
        source = str(path)
    if frame is None:
        raise InputError(f"{where}.frame: required key missing (the end-effector frame's name)")
    try:
        raw = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{where}.urdf: {path}: cannot read ({exc})") from None
    try:
        text = strip_geometry(raw)
    except ET.ParseError as exc:
        raise InputError(f"{where}.urdf: {path}: not XML ({exc})") from None
    try:
        full = pin.buildModelFromXML(text)
    except Exception as exc:  # pinocchio raises ValueError/RuntimeError for a bad URDF
        raise InputError(f"{where}.urdf: {path}: pinocchio cannot read it "
                         f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                         ) from None
    locked = list(locked or ())
    lock_values = lock_values or {}
    ids = []
    for name in locked:
        if not full.existJointName(name):
            raise InputError(f"{where}.locked: no joint {name!r} in {path}")
        ids.append(full.getJointId(name))
    q_lock = pin.neutral(full)
    for name, value in lock_values.items():
        if name not in locked:
            raise InputError(f"{where}.lock_values: {name!r} is not a locked joint")
        jid = full.getJointId(name)
        q_lock[full.joints[jid].idx_q] = value
    model = pin.buildReducedModel(full, ids, q_lock) if ids else full
    names = [str(n) for n in list(model.names)[1:]]
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        if jm.nq != 1 or jm.nv != 1:
            raise InputError(f"{where}.urdf: joint {names[jid - 1]!r} is {jm.shortname()} "
                             f"(nq = {jm.nq}, nv = {jm.nv}): only revolute and prismatic "
                             "joints are supported; lock it (locked = [...]) or fix it")
    if model.nv > MAX_JOINTS or model.nv < 1:
        raise InputError(f"{where}: {model.nv} moving joints, expected 1..{MAX_JOINTS} "
                         "(lock the others: locked = [...])")
    if not model.existFrame(frame):
        raise InputError(f"{where}.frame: no frame {frame!r} in {path}")
    return UrdfArm(model=model, frame=frame, frame_id=int(model.getFrameId(frame)),
                   joint_names=names, source=source, text=text)


def _joint_axis(pin: Any, model: Any, jid: int) -> tuple[bool, np.ndarray]:
    """(prismatic, unit axis in the joint frame), from the joint's motion subspace at q = 0."""
    data = model.createData()
    J = pin.computeJointJacobian(model, data, pin.neutral(model), jid)  # LOCAL frame
    col = J[:, model.joints[jid].idx_v]
    v, w = col[:3], col[3:]
    prismatic = float(np.linalg.norm(w)) == 0.0
    axis = v if prismatic else w
    return prismatic, axis / np.linalg.norm(axis)


def export_values(arm: UrdfArm) -> np.ndarray:
    """The exported model: the header, then 33 values per joint (docs/arms.md)."""
    pin = _pinocchio()
    m = arm.model
    out = np.zeros(HEADER_VALUES + JOINT_VALUES * m.nv)
    fr = m.frames[arm.frame_id]
    parent = int(fr.parentJoint if hasattr(fr, "parentJoint") else fr.parent)  # pinocchio 3 / 2
    if parent == 0:
        raise InputError(f"plant.frame: {arm.frame!r} is fixed to the base, not moved by a joint")
    out[0], out[1] = MODEL_VERSION, m.nv
    out[2:5] = np.asarray(m.gravity.linear)
    out[5] = parent - 1
    out[6:15] = np.asarray(fr.placement.rotation).reshape(9)
    out[15:18] = np.asarray(fr.placement.translation)
    for jid in range(1, m.njoints):
        w = out[HEADER_VALUES + JOINT_VALUES * (jid - 1):][:JOINT_VALUES]
        prismatic, axis = _joint_axis(pin, m, jid)
        pl, inert = m.jointPlacements[jid], m.inertias[jid]
        I = np.asarray(inert.inertia)
        iv = m.joints[jid].idx_v
        w[0] = m.parents[jid] - 1
        w[1] = 2.0 if prismatic else 1.0
        w[2:5] = axis
        w[5:14] = np.asarray(pl.rotation).reshape(9)
        w[14:17] = np.asarray(pl.translation)
        w[17] = inert.mass
        w[18:21] = np.asarray(inert.lever)
        w[21:27] = I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]
        w[27], w[28] = m.damping[iv], m.friction[iv]
        w[29], w[30] = m.lowerPositionLimit[iv], m.upperPositionLimit[iv]
        w[31], w[32] = m.velocityLimit[iv], m.effortLimit[iv]
    if not np.all(np.isfinite(out)):
        k = int(np.argmax(~np.isfinite(out)))
        raise InputError(f"plant.urdf: {arm.source}: a non-finite value in the model "
                         f"(exported value {k}; a joint without <limit>?)")
    return out
