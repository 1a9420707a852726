"""URDF arms: the runtime's model (cpp/core urdf_model, through the bindings) against pinocchio
and MuJoCo, which compute M, b and J independently from the same URDF; the paper's 2-link arm
as a URDF against the hand-written arm model; the off-line inverse kinematics and its refusals.
Skips, saying which, where the `arms` extra (pin, example-robot-data, mujoco) is missing."""

from __future__ import annotations

import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="pinocchio (pip install '.[arms]') is not installed")
mujoco = pytest.importorskip("mujoco", reason="mujoco (pip install '.[arms]') is not installed")

from lqtrack import _runtime  # noqa: E402
from lqtrack.errors import InputError  # noqa: E402
from lqtrack.model import urdf as urdf_mod  # noqa: E402
from lqtrack.model.urdf_ik import frame_position, plane_path, solve_path  # noqa: E402
from urdf_support import ideal, robot_arm  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TWO_LINK = ROOT / "examples" / "two_link_arm.urdf"
REL = 1e-9


def _mujoco_model(arm: urdf_mod.UrdfArm, locked: tuple[str, ...]):
    """MuJoCo's own model of the same URDF text (geometry already stripped), the locked joints
    made fixed at 0 as pinocchio's reduced model has them."""
    root = ET.fromstring(arm.text)
    for j in root.iter("joint"):
        if j.get("name") in locked:
            j.set("type", "fixed")
            for tag in ("limit", "mimic", "axis", "dynamics"):
                for el in j.findall(tag):
                    j.remove(el)
    comp = ET.SubElement(ET.SubElement(root, "mujoco"), "compiler")
    comp.set("discardvisual", "true")
    comp.set("fusestatic", "false")
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    names = [model.joint(i).name for i in range(model.njnt)]
    assert names == arm.joint_names  # the same joints in the same order
    return model


def _mj_full_inertia(model, data) -> np.ndarray:
    M = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, M)  # mujoco >= 3.3
    except TypeError:
        mujoco.mj_fullM(model, M, data.qM)
    return M


def _close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    scale = max(float(np.abs(want).max()), 1e-300)
    err = float(np.abs(got - want).max()) / scale
    assert err <= REL, f"{what}: relative difference {err:.3g} > {REL:g}"


def _random_states(arm: urdf_mod.UrdfArm, count: int, seed: int):
    rng = np.random.default_rng(seed)
    lo = np.maximum(np.asarray(arm.model.lowerPositionLimit), -np.pi)
    hi = np.minimum(np.asarray(arm.model.upperPositionLimit), np.pi)
    for _ in range(count):
        yield rng.uniform(lo, hi), rng.uniform(-2.0, 2.0, arm.nv), rng.uniform(-3.0, 3.0, arm.nv)


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_runtime_dynamics_agree_with_pinocchio_and_mujoco(robot: str) -> None:
    arm = robot_arm(robot)
    locked = urdf_mod.robot_defaults(robot)[0]
    rt = _runtime.UrdfModel(arm.values())
    assert rt.nv == arm.nv == {"ur5": 6, "panda": 7}[robot]
    np.testing.assert_array_equal(rt.values(), arm.values())
    pm, pd = arm.model, arm.model.createData()
    mm = _mujoco_model(arm, locked)
    md = mujoco.MjData(mm)
    body = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, arm.frame)
    assert body >= 0
    for k, (q, qd, qdd) in enumerate(_random_states(arm, 20, seed=17)):
        M, b, J = rt.inertia(q), rt.bias(q, qd), rt.jacobian(q)
        pos, rot = rt.frame(q)
        # pinocchio: CRBA (upper triangle), RNEA, the frame's Jacobian
        Mp = pin.crba(pm, pd, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        _close(M, Mp, f"{robot} #{k}: M vs pinocchio crba")
        _close(b, pin.nonLinearEffects(pm, pd, q, qd), f"{robot} #{k}: b vs pinocchio")
        _close(rt.rnea(q, qd, qdd), pin.rnea(pm, pd, q, qd, qdd), f"{robot} #{k}: rnea")
        Jp = pin.computeFrameJacobian(pm, pd, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        _close(J, Jp, f"{robot} #{k}: J vs pinocchio")
        pin.forwardKinematics(pm, pd, q, qd, np.zeros(arm.nv))
        frame = pin.updateFramePlacement(pm, pd, arm.frame_id)
        _close(pos, frame.translation, f"{robot} #{k}: frame position")
        _close(rot, frame.rotation, f"{robot} #{k}: frame rotation")
        acc = pin.getFrameClassicalAcceleration(pm, pd, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)
        _close(rt.jdot_qdot(q, qd), acc.linear, f"{robot} #{k}: J'q' vs pinocchio")
        # MuJoCo: its inertia, bias forces and point Jacobian
        md.qpos[:], md.qvel[:] = q, qd
        mujoco.mj_forward(mm, md)
        _close(M, _mj_full_inertia(mm, md), f"{robot} #{k}: M vs mj_fullM")
        _close(b, md.qfrc_bias, f"{robot} #{k}: b vs qfrc_bias")
        jacp, jacr = np.zeros((3, mm.nv)), np.zeros((3, mm.nv))
        mujoco.mj_jac(mm, md, jacp, jacr, pos, body)
        _close(J, np.vstack([jacp, jacr]), f"{robot} #{k}: J vs mj_jac")
        _close(pos, md.xpos[body], f"{robot} #{k}: frame position vs MuJoCo")


def test_two_link_urdf_matches_the_hand_written_arm() -> None:
    """examples/two_link_arm.urdf is examples/arm.toml's arm: the runtime's URDF model of it
    and the hand-written (1) agree. The URDF's arm plane is the world's x-z (its base turned
    +90 degrees about x), so the tip (x, y) of (1) is the frame's (x, z) and n = -b."""
    arm = urdf_mod.load_arm(urdf=TWO_LINK, frame="tip")
    rt = _runtime.UrdfModel(arm.values())
    params = dict(l1=1.1, l2=1.1, m1=10.0, m2=6.0, lc1=0.55, lc2=0.55, I1=10.0 * 1.1**2 / 12,
                  I2=6.0 * 1.1**2 / 12, g=9.81, payload=0.0, coulomb_velocity=0.01,
                  viscous=[0.0, 0.0], coulomb=[0.0, 0.0])
    rng = np.random.default_rng(3)
    for k in range(20):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-2.0, 2.0, 2)
        _close(rt.inertia(q), _runtime.arm_inertia(q, **params), f"#{k}: M")
        _close(-rt.bias(q, qd), _runtime.arm_bias(q, qd, **params), f"#{k}: n = -b")
        pos, _ = rt.frame(q)
        _close(pos[[0, 2]], _runtime.arm_tip(q, **params), f"#{k}: tip")
        assert abs(pos[1]) <= 1e-15
        _close(rt.jacobian(q)[[0, 2]], _runtime.arm_jacobian(q, **params), f"#{k}: J")


def test_bad_exported_models_are_refused_with_the_field() -> None:
    arm = urdf_mod.load_arm(urdf=TWO_LINK, frame="tip")
    v = arm.values()
    cases = {"version": (0, 2.0), "nv": (1, 9.0), "type": (20 + 1, 3.0), "parent": (20 + 0, 0.0)}
    messages = {"version": "version 2", "nv": "nv = 9", "type": "urdf_model[0]: type = 3",
                "parent": "urdf_model[0]: parent = 0"}
    for name, (i, value) in cases.items():
        bad = v.copy()
        bad[i] = value
        with pytest.raises(ValueError, match=re.escape(messages[name])):
            _runtime.UrdfModel(bad)
    with pytest.raises(ValueError, match="expected 86 for nv = 2"):
        _runtime.UrdfModel(v[:-1])


def test_urdf_errors_name_the_file_and_key(tmp_path: Path) -> None:
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'/>", encoding="utf-8")
    with pytest.raises(InputError, match=r"plant.urdf: .*broken.urdf: not XML"):
        urdf_mod.load_arm(urdf=broken, frame="a")
    with pytest.raises(InputError, match=r"plant.frame: no frame 'nope'"):
        urdf_mod.load_arm(urdf=TWO_LINK, frame="nope")
    with pytest.raises(InputError, match=r"plant.locked: no joint 'q9'"):
        urdf_mod.load_arm(urdf=TWO_LINK, frame="tip", locked=["q9"])
    root = ET.fromstring(TWO_LINK.read_text(encoding="utf-8"))
    next(j for j in root.iter("joint") if j.get("name") == "q1").set("type", "continuous")
    endless = tmp_path / "endless.urdf"
    endless.write_text(ET.tostring(root, encoding="unicode"), encoding="utf-8")
    with pytest.raises(InputError, match=r"plant.urdf: joint 'q1' is .*nq = 2, nv = 1.*lock it"):
        urdf_mod.load_arm(urdf=endless, frame="tip")
    # locked, it is fixed at 0 and the arm keeps one joint
    assert urdf_mod.load_arm(urdf=endless, frame="tip", locked=["q1"]).joint_names == ["q2"]


# A UR5 start pose well inside its workspace (elbow bent, wrist down) and the plane x-z.
UR5_Q0 = np.array([0.0, -1.2, 1.6, -1.9, -1.5708, 0.0])
XZ = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _ramp(t: np.ndarray) -> np.ndarray:
    return np.clip((t - 0.2) / 1.0, 0.0, 1.0)


def test_ik_follows_a_plane_path_on_the_ur5() -> None:
    arm = robot_arm("ur5")
    t = np.arange(0.0, 1.5, 0.01)
    s = _ramp(t)
    xy = np.stack([-0.2 * s, 0.15 * np.sin(np.pi * s)], -1)
    p = plane_path(arm, UR5_Q0, xy, XZ)
    path = solve_path(arm, t, p, UR5_Q0)
    np.testing.assert_array_equal(path.q[0], UR5_Q0)
    rt = _runtime.UrdfModel(arm.values())
    for k in range(0, len(t), 15):  # the compiled forward kinematics puts the frame on the path
        pos, _ = rt.frame(path.q[k])
        assert np.abs(pos - p[k]).max() <= 1e-9
    # the path stays in the plane y = y0 and the least-motion solution keeps the last joint
    assert np.ptp(p[:, 1]) == 0.0
    assert np.abs(path.q[:, 5] - UR5_Q0[5]).max() <= 1e-8


def test_ik_refuses_a_path_out_of_reach_with_time_and_joint() -> None:
    arm = robot_arm("ur5")
    t = np.arange(0.0, 1.5, 0.01)
    xy = np.stack([1.0 * _ramp(t), 0.0 * t], -1)  # 1 m further out: beyond the UR5's reach
    with pytest.raises(InputError, match=r"at t = [0-9.]+ s \(sample \d+\) the path leaves the "
                                         r"workspace.*joint \w+"):
        solve_path(arm, t, plane_path(arm, UR5_Q0, xy, XZ), UR5_Q0)


def test_ik_refuses_a_singularity_and_a_joint_limit(tmp_path: Path) -> None:
    """The 2-link arm's elbow straightens (q2 -> 0) where the tip reaches |p| = l1 + l2: a
    path ending just inside that circle passes the manipulability bound l1 l2 |sin q2|."""
    arm = urdf_mod.load_arm(urdf=TWO_LINK, frame="tip")
    q0 = np.array([0.0, 1.0])
    t = np.arange(0.0, 1.5, 0.01)
    p0 = frame_position(arm, q0)
    reach = 2.2 - 1e-5  # m, short of the stretched arm's 2.2 m
    target = np.array([reach, 0.0, 0.0])
    p = p0 + _ramp(t)[:, None] * (target - p0)
    with pytest.raises(InputError, match=r"at t = [0-9.]+ s \(sample \d+\) the path passes near "
                                         r"a singularity: manipulability .* < manipulability_"
                                         r"min = 0.01 \(the lost direction moves mostly "
                                         r"joint q\d\)"):
        solve_path(arm, t, p[:, [0, 2]], q0, rows=(0, 2), manipulability_min=0.01)
    # Bound the elbow to [0.5, 2] rad in a copy of the URDF: the same arm folding its tip in
    # to 0.8 m from the base needs q2 = 2 acos(0.8 / 2.2) = 2.397 rad.
    root = ET.fromstring(TWO_LINK.read_text(encoding="utf-8"))
    next(j for j in root.iter("joint") if j.get("name") == "q2").find("limit").set("upper", "2.0")
    (tmp_path / "limited.urdf").write_text(ET.tostring(root, encoding="unicode"), encoding="utf-8")
    limited = urdf_mod.load_arm(urdf=tmp_path / "limited.urdf", frame="tip")
    q_in = np.array([0.0, 1.0])
    p_in = frame_position(limited, q_in)
    p = p_in + _ramp(t)[:, None] * (np.array([0.8, 0.0, 0.0]) - p_in)
    with pytest.raises(InputError, match=r"at t = [0-9.]+ s \(sample \d+\) joint q2 = 2.0\d* "
                                         r"beyond its upper limit 2 \(URDF\)"):
        solve_path(limited, t, p[:, [0, 2]], q_in, rows=(0, 2))


def test_without_pinocchio_the_urdf_plant_says_what_to_install(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['pinocchio'] = None\n"
            "from lqtrack.model.urdf import load_arm\n"
            "from lqtrack.errors import InputError\n"
            f"try:\n    load_arm(urdf={str(TWO_LINK)!r}, frame='tip')\n"
            "except InputError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "pip install 'lqtrack[arms]'" in out.stdout


def _friction(arm: urdf_mod.UrdfArm, qd: np.ndarray, vc: float = 0.01) -> np.ndarray:
    """The URDF's <dynamics>: damping q' + friction tanh(q' / vc) (pinocchio's aba has none)."""
    m = arm.model
    return np.asarray(m.damping) * qd + np.asarray(m.friction) * np.tanh(qd / vc)


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_computed_torque_makes_each_axis_a_double_integrator(robot: str) -> None:
    """The torque of the law, applied to pinocchio's forward dynamics (aba), gives q'' = u in
    joint space, and in task space the frame acceleration J q'' + J'q' = u with the null-space
    part of q'' equal to N z, z = -kd q' - kp (q - q_rest)."""
    arm = robot_arm(robot)
    rt = _runtime.UrdfModel(arm.values())
    pm, pd = arm.model, arm.model.createData()
    rng = np.random.default_rng(5)
    q_rest = rng.uniform(-1.0, 1.0, arm.nv)
    kp, kd = 4.0, 3.0
    for k, (q, qd, _) in enumerate(_random_states(arm, 20, seed=29)):
        u = rng.uniform(-2.0, 2.0, arm.nv)
        tau = rt.law_torque(q, qd, u, [], kp, kd, q_rest)
        qdd = pin.aba(pm, pd, q, qd, tau - _friction(arm, qd))
        _close(qdd, u, f"{robot} #{k}: joint space q'' = u")
        ut = rng.uniform(-2.0, 2.0, 3)
        tau = rt.law_torque(q, qd, ut, [0, 1, 2], kp, kd, q_rest)
        qdd = pin.aba(pm, pd, q, qd, tau - _friction(arm, qd))
        J = pin.computeFrameJacobian(pm, pd, q, arm.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
        pin.forwardKinematics(pm, pd, q, qd, np.zeros(arm.nv))
        jd = pin.getFrameClassicalAcceleration(pm, pd, arm.frame_id, pin.LOCAL_WORLD_ALIGNED).linear
        _close(J @ qdd + jd, ut, f"{robot} #{k}: task space p'' = u")
        N = np.eye(arm.nv) - np.linalg.pinv(J) @ J
        z = -kd * qd - kp * (q - q_rest)
        np.testing.assert_allclose(N @ qdd, N @ z, rtol=0, atol=1e-9 * np.abs(z).max(),
                                   err_msg=f"{robot} #{k}: null space")


def test_emulated_urdf_arm_follows_pinocchio_and_keeps_its_energy() -> None:
    """The emulated UR5 (RK4, 1 kHz) against scipy's adaptive integration of pinocchio's
    forward dynamics under the same held torques; unpowered and undamped it keeps its energy
    (kinetic + potential), and torques beyond the URDF effort are clamped to it."""
    from scipy.integrate import solve_ivp

    arm = robot_arm("ur5")
    model = _runtime.UrdfModel(arm.values())
    pm, pd = arm.model, arm.model.createData()
    zero = np.zeros(arm.nv)
    tau = np.array([20.0, -30.0, 10.0, 2.0, -1.0, 0.5])
    plant = _runtime.UrdfPlant(model, tau_max=zero, q0=UR5_Q0, qd0=zero)
    for _ in range(50):
        plant.step(tau)
    sol = solve_ivp(lambda _t, x: np.concatenate([x[6:], pin.aba(pm, pd, x[:6], x[6:], tau)]),
                    (0.0, 0.5), np.concatenate([UR5_Q0, zero]), rtol=1e-11, atol=1e-12)
    assert plant.time == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(plant.q, sol.y[:6, -1], rtol=0, atol=1e-8)
    np.testing.assert_allclose(plant.qd, sol.y[6:, -1], rtol=0, atol=1e-7)
    free = _runtime.UrdfPlant(model, tau_max=zero, q0=UR5_Q0, qd0=zero)
    e0 = free.energy
    for _ in range(100):
        free.step(zero)
    assert np.abs(free.q - UR5_Q0).max() > 0.1  # it fell
    assert abs(free.energy - e0) <= 1e-6 * abs(e0)
    a, b = (_runtime.UrdfPlant(model, tau_max=zero, q0=UR5_Q0, qd0=zero) for _ in range(2))
    a.step(np.array([1e4, 0, 0, 0, 0, 0.0]))
    b.step(np.array([150.0, 0, 0, 0, 0, 0.0]))  # the URDF's effort of shoulder_pan_joint
    np.testing.assert_array_equal(a.q, b.q)


OMEGA = 10.0  # rad/s: Q = 1e4, P = 1 per axis, as examples/arm.toml (g1 = -100, g2 = -14.14)


def _ideal(r: np.ndarray, T: float, deriv: int = 0) -> np.ndarray:
    return ideal(r, T, OMEGA, deriv)


def _corner_path(t: np.ndarray) -> np.ndarray:
    """At rest until 0.5 s, 0.15 m along x at 0.2 m/s, a sharp 90-degree corner, 0.1 m along y,
    then at rest (the §5 path's line-corner-line, scaled to a UR5's workspace)."""
    s = np.clip(0.2 * (t - 0.5), 0.0, 0.25)
    return np.stack([np.minimum(s, 0.15), np.maximum(s - 0.15, 0.0)], -1)


START = {"ur5": UR5_Q0, "panda": np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])}


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_task_space_lines_stay_within_the_optimum_bound(robot: str) -> None:
    """Closed loop through the compiled law and emulated arm at 100 Hz (torque held, RK4 at
    1 kHz): the LQ command u = y*'' + g1 (p - y*) + g2 (p' - y*') per task axis, y* the optimum
    for the reference's own spectrum. With computed torque making each axis a double
    integrator the frame follows y* to the sampled implementation's O(omega T / 2) of the
    optimum's largest error, the bound of tests/test_paper_arm.py; the null-space term holds
    the redundant joints (3 of the UR5's 6, 4 of the Panda's 7; its gains at the task's
    10 rad/s): the arm ends at rest."""
    arm = robot_arm(robot)
    q0 = START[robot]
    model = _runtime.UrdfModel(arm.values())
    T = 0.01
    t = np.arange(0.0, 3.5, T)
    r = plane_path(arm, q0, _corner_path(t), XZ)
    solve_path(arm, t, r, q0)  # the path is feasible: in reach, in limits, not singular
    y, yd, ydd = _ideal(r, T), _ideal(r, T, 1), _ideal(r, T, 2)
    zero = np.zeros(arm.nv)
    plant = _runtime.UrdfPlant(model, tau_max=zero, q0=q0, qd0=zero)
    g1, g2 = -OMEGA**2, -np.sqrt(2.0) * OMEGA
    out = np.empty_like(r)
    for k in range(len(t)):
        q, qd = plant.q, plant.qd
        p, _ = model.frame(q)
        v = model.jacobian(q)[:3] @ qd
        out[k] = p
        u = ydd[k] + g1 * (p - y[k]) + g2 * (v - yd[k])
        plant.step(model.law_torque(q, qd, u, [0, 1, 2], -g1, -g2, q0))
    err = np.linalg.norm(out - y, axis=1).max()
    tol = 0.5 * OMEGA * T * np.linalg.norm(r - y, axis=1).max()
    assert err < tol, (err, tol)
    assert np.abs(plant.qd).max() < 1e-3


def test_ur5_joint_space_tracks_each_joint_as_a_double_integrator() -> None:
    """One axis per joint: the joints follow their optimum of a 0.3 rad move within the same
    bound."""
    arm = robot_arm("ur5")
    model = _runtime.UrdfModel(arm.values())
    T = 0.01
    t = np.arange(0.0, 3.0, T)
    ramp = np.clip(0.3 * (t - 0.5), 0.0, 0.3)[:, None]
    r = UR5_Q0 + ramp * np.array([1.0, -1.0, 1.0, 0.5, -0.5, 1.0])
    y, yd, ydd = _ideal(r, T), _ideal(r, T, 1), _ideal(r, T, 2)
    zero = np.zeros(arm.nv)
    plant = _runtime.UrdfPlant(model, tau_max=zero, q0=UR5_Q0, qd0=zero)
    g1, g2 = -OMEGA**2, -np.sqrt(2.0) * OMEGA
    out = np.empty_like(r)
    for k in range(len(t)):
        q, qd = plant.q, plant.qd
        out[k] = q
        u = ydd[k] + g1 * (q - y[k]) + g2 * (qd - yd[k])
        plant.step(model.law_torque(q, qd, u, [], 0.0, 0.0, UR5_Q0))
    # the norm over the axes, as tests/test_paper_arm.py measures its two task axes
    err = np.linalg.norm(out - y, axis=1).max()
    tol = 0.5 * OMEGA * T * np.linalg.norm(r - y, axis=1).max()
    assert err < tol, (err, tol)


def test_ik_refuses_speed_and_torque_beyond_the_urdf_limits() -> None:
    """A 0.1 m UR5 move in 1 s stays within the URDF's limits; 0.4 m in 0.1 s (4 m/s) needs
    more speed or torque than a joint's URDF velocity (3.15 rad/s) or effort limit allows. The
    torques come from pinocchio's rnea, the limits from the URDF."""
    arm = robot_arm("ur5")
    t = np.arange(0.0, 1.0, 0.01)
    slow = np.stack([-0.1 * _ramp(t), 0.0 * t], -1)
    path = solve_path(arm, t, plane_path(arm, UR5_Q0, slow, XZ), UR5_Q0)
    assert np.abs(path.qd).max() < 3.15
    fast = np.stack([-0.4 * np.clip((t - 0.2) / 0.1, 0.0, 1.0), 0.0 * t], -1)  # 4 m/s
    with pytest.raises(InputError, match=r"at t = [0-9.]+ s \(sample \d+\) joint \w+ needs "
                                         r"(speed|torque) [0-9.]+, beyond its URDF "
                                         r"(velocity|effort) limit"):
        solve_path(arm, t, plane_path(arm, UR5_Q0, fast, XZ), UR5_Q0)
