"""An arm simulated by MuJoCo (the `mujoco` package, optional): physics lqtrack did not write,
behind the same I/O link as lqtrack-plant (docs/arms.md, "MuJoCo plant").

The model comes from an MJCF or a URDF (whose meshes are dropped: the dynamics need only the
links' inertials). Each D/A value is the generalised force on one joint (``qfrc_applied``; the
model's own actuators are not used), held over the control period while MuJoCo steps at the
model's timestep with the model's integrator, joint damping and armature. The sensors are the
joint positions, then the joint velocities; the true outputs the position of a site or body.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from lqtrack.errors import InputError


def import_mujoco():
    """The mujoco module, or InputError saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise InputError("the MuJoCo plant needs the mujoco package: pip install mujoco "
                         "(or the [arms] extra)") from None
    return mujoco


def _urdf_without_meshes(path: Path) -> str:
    """The URDF's text without its visual and collision elements (their meshes)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"{path}: not an XML file: {exc}") from None
    if root.tag != "robot":
        raise InputError(f"{path}: expected a URDF (<robot>), found <{root.tag}>")
    for link in root.iter("link"):
        for child in [c for c in link if c.tag in ("visual", "collision")]:
            link.remove(child)
    # keep every link a body, so a frame on a fixed joint (an end effector) can be named
    ext = ET.SubElement(root, "mujoco")
    ET.SubElement(ext, "compiler", {"fusestatic": "false", "discardvisual": "true"})
    return ET.tostring(root, encoding="unicode")


def load_model(mjcf: str | Path | None = None, urdf: str | Path | None = None):
    """MjModel of the MJCF or URDF file; InputError (one line) for a missing or bad file."""
    mujoco = import_mujoco()
    path = Path(mjcf if mjcf is not None else urdf)
    flag = "--mjcf" if mjcf is not None else "--urdf"
    if not path.is_file():
        raise InputError(f"{path}: {flag}: no such file")
    try:
        if mjcf is not None:
            return mujoco.MjModel.from_xml_path(str(path))
        return mujoco.MjModel.from_xml_string(_urdf_without_meshes(path))
    except ValueError as exc:
        reason = " ".join(str(exc).split())
        raise InputError(f"{path}: {flag}: MuJoCo refused the model: {reason}") from None


INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")


def set_options(model, timestep: float | None = None, integrator: str | None = None) -> None:
    """Overrides the model's timestep (s) and integrator: a URDF has no <option> of its own."""
    mujoco = import_mujoco()
    if timestep is not None:
        if not (math.isfinite(timestep) and timestep > 0.0):
            raise InputError(f"--timestep {timestep!r}: expected a step in seconds > 0")
        model.opt.timestep = timestep
    if integrator is not None:
        model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")


class MujocoArm:
    """One arm in MuJoCo: reset to (q0, q'0), step a control period with torques held, sense."""

    def __init__(self, model, frame: str, joints: int, truth: int):
        mujoco = import_mujoco()
        self._mj = mujoco
        self.model = model
        if model.nq != model.nv or model.nv != joints:
            raise InputError(f"the MuJoCo model has {model.nq} positions and {model.nv} "
                             f"velocities, expected {joints} hinge or slide joints (one per D/A "
                             "channel of PLANT.toml)")
        ok = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
        if any(int(t) not in (int(k) for k in ok) for t in model.jnt_type):
            raise InputError("the MuJoCo model has a free or ball joint, expected hinge or slide "
                             "joints only (a fixed-base arm)")
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, frame)
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame)
        if sid < 0 and bid < 0:
            raise InputError(f"--frame {frame!r}: the MuJoCo model has no site or body of that "
                             "name")
        self._site, self._body = sid, bid
        self.truth = truth
        self.data = mujoco.MjData(model)
        self.substeps = 0

    def set_period(self, T: float) -> None:
        """Substeps per control period; the model's timestep must divide T."""
        h = float(self.model.opt.timestep)
        n = round(T / h)
        if n < 1 or not math.isclose(n * h, T, rel_tol=1e-9):
            raise InputError(f"the MuJoCo model's timestep {h:g} s does not divide the control "
                             f"period T = {T:g} s")
        self.substeps = n

    def reset(self, q0: np.ndarray, qd0: np.ndarray) -> None:
        mj = self._mj
        mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = qd0
        mj.mj_forward(self.model, self.data)

    def step(self, tau: np.ndarray) -> None:
        """One control period: tau held (zero-order hold of the D/A) over the substeps."""
        self.data.qfrc_applied[:] = tau
        self._mj.mj_step(self.model, self.data, self.substeps)
        # mj_step leaves the positions derived from the state before its last integration
        self._mj.mj_kinematics(self.model, self.data)

    def sense(self) -> np.ndarray:
        """q, then q'."""
        return np.concatenate([self.data.qpos, self.data.qvel])

    def true_outputs(self) -> np.ndarray:
        """The frame's world position, its first `truth` coordinates (x, y for a planar arm);
        truth = 3 + nv (a URDF arm, as the emulated one): x, y, z, then q."""
        p = self.data.site_xpos[self._site] if self._site >= 0 else self.data.xpos[self._body]
        if self.truth == 3 + self.model.nv:
            return np.concatenate([p, self.data.qpos]).astype(float)
        return np.array(p[:self.truth], float)
