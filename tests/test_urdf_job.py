"""URDF arms from the table file to the compiled run: law 10 urdf_torque and its urdf_model
section (docs/table-format.md), written by Python and read by the C++ reader; the compiled
controller driving the emulated URDF arm. The format tests need no pinocchio: their arm is
written out by hand in the exported layout of docs/arms.md."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest

from lqtrack.errors import InputError, TableError
from lqtrack.tables import SECTION_IDS, Tables, decode_table_file, encode_tables, replace, reseal
from urdf_support import ideal, ur5_arm
from urdf_support import within_optimum_bound as _within_optimum_bound


def _chain(nv: int) -> np.ndarray:
    """An exported arm (docs/arms.md): nv revolute joints about z then y alternately, 0.3 m
    links along x, 2 kg bodies with their centre mid-link, the frame at the last link's end."""
    head = [1.0, nv, 0.0, 0.0, -9.81, nv - 1, *np.eye(3).ravel(), 0.3, 0.0, 0.0, 0.0, 0.0]
    joints = []
    for i in range(nv):
        axis = [0.0, 0.0, 1.0] if i % 2 == 0 else [0.0, 1.0, 0.0]
        joints += [i - 1, 1.0, *axis, *np.eye(3).ravel(), 0.3 if i else 0.0, 0.0, 0.0,
                   2.0, 0.15, 0.0, 0.0, 0.002, 0.0, 0.0, 0.02, 0.0, 0.02,
                   0.1, 0.0, -3.0, 3.0, 5.0, 100.0]
    return np.array(head + joints, dtype=float)


def _law_params(nv: int, rows: tuple[int, ...] | None, q_rest: np.ndarray) -> np.ndarray:
    """The model section of law urdf_torque: space, rows (-1 past the axes), null_kp, null_kd,
    coulomb_velocity, q_rest."""
    r = list(rows or ()) + [-1] * (3 - len(rows or ()))
    return np.array([1.0 if rows else 0.0, *r, 100.0, 14.1, 0.01, *q_rest], dtype=float)


def _urdf_tables(nv: int = 3, rows: tuple[int, ...] | None = (0, 2), N: int = 20) -> Tables:
    J = len(rows) if rows else nv
    q_rest = 0.1 * np.arange(1.0, nv + 1.0) + 1.0 / 3.0
    return Tables(law="urdf_torque", T=0.01, t0=0.0,
                  G=np.broadcast_to([-100.0, -14.1], (1, J, 1, 2)).copy(),
                  F=np.full((J, 1, 1), 100.0), Kv=np.zeros((J, 1, 1)),
                  r=np.zeros((N, J, 1)), u_ff=np.zeros((N, J, 1)), h=np.zeros((N, J, 2)),
                  model=_law_params(nv, rows, q_rest), urdf_model=_chain(nv),
                  provenance={"tool": "test"})


def _directory(data: bytes) -> dict[int, tuple[int, int]]:
    """{section id: (offset, length)} from the header's directory (docs/table-format.md)."""
    count = struct.unpack_from("<H", data, 22)[0]
    out = {}
    for i in range(count):
        sid, _res, off, length = struct.unpack_from("<IIQQ", data, 128 + 24 * i)
        out[sid] = (off, length)
    return out


def _patched(data: bytes, section: str, index: int, value: float, fmt: str = "<d") -> bytes:
    off, _ = _directory(data)[SECTION_IDS[section]]
    out = bytearray(data)
    struct.pack_into(fmt, out, off + struct.calcsize(fmt) * index, value)
    return reseal(out)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_urdf_table_round_trip(dtype: str):
    t = _urdf_tables()
    data = encode_tables(t, dtype=dtype)
    sec = _directory(data)
    off, length = sec[22]
    assert length == 8 * (20 + 33 * 3)  # float64 whatever the dtype
    stored = np.frombuffer(data[off:off + length], dtype="<f8")
    assert np.array_equal(stored, t.urdf_model)
    back = decode_table_file(data)
    assert back.version == (1, 2) and back.tables.law == "urdf_torque"
    assert np.array_equal(back.tables.urdf_model, t.urdf_model)  # float32 file: not rounded
    model_want = t.model.astype(np.float32 if dtype == "float32" else np.float64)
    assert np.array_equal(back.tables.model, model_want.astype(float))


@pytest.mark.parametrize("section, index, value, message", [
    ("urdf_model", 20 + 33 + 17, float("nan"), "section urdf_model element [70] = nan"),
    ("urdf_model", 1, 4.0, "section urdf_model: 119 values, expected 152 for nv = 4"),
    ("urdf_model", 20 + 17, -2.0, "mass"),
    ("urdf_model", 20 + 2, 0.5, "axis"),
    ("model", 0, 2.0, "section model space = 2, expected 0 (joint) or 1 (task)"),
    ("model", 2, 0.0, "urdf law: task rows must be distinct in 0..2"),
    ("model", 3, 1.0, "section model rows[2] = 1, expected -1 (no task axis)"),
    ("model", 5, -1.0, "null-space gains"),
    ("model", 8, float("inf"), "section model element [8] = inf"),
])
def test_urdf_table_refusals(section: str, index: int, value: float, message: str):
    data = _patched(encode_tables(_urdf_tables()), section, index, value)
    with pytest.raises(TableError) as err:
        decode_table_file(data, "t.lqt")
    text = str(err.value)
    assert text.startswith("t.lqt: ") and "\n" not in text
    assert message in text, text


def test_inspect_and_export_show_the_arm(tmp_path, capsys):
    """`lqtrack inspect` names the arm by joint count and the SHA-256 of its float64 bytes
    (hashlib on the values written); `lqtrack export --npz` carries them."""
    import hashlib
    import json

    from lqtrack import cli
    from lqtrack.tables import write_tables

    t = _urdf_tables()
    write_tables(tmp_path / "t.lqt", t, dtype="float32")
    assert cli.main(["inspect", "--json", str(tmp_path / "t.lqt")]) == 0
    shown = json.loads(capsys.readouterr().out)["urdf_model"]
    assert shown == {"joints": 3, "values": 119,
                     "sha256": hashlib.sha256(t.urdf_model.astype("<f8").tobytes()).hexdigest()}
    assert cli.main(["export", str(tmp_path / "t.lqt"), "--npz", str(tmp_path / "t.npz")]) == 0
    assert np.array_equal(np.load(tmp_path / "t.npz")["urdf_model"], t.urdf_model)


def test_urdf_table_dimensions():
    t = _urdf_tables(nv=3, rows=None)
    assert decode_table_file(encode_tables(t)).tables.J == 3
    with pytest.raises(TableError, match=r"urdf law: 2 joint axes for 3 joints"):
        bad = _urdf_tables(nv=3, rows=(0, 1))
        decode_table_file(encode_tables(replace(bad, model=t.model)))
    with pytest.raises(InputError, match=r"model_size = 7, law urdf_torque expects 7 \+ joints"):
        encode_tables(replace(t, model=t.model[:7]))
    with pytest.raises(InputError, match=r"urdf_model has shape \(119,\), expected \(86,\)"):
        encode_tables(replace(t, model=t.model[:9]))
    with pytest.raises(InputError, match=r"law urdf_torque needs the urdf_model"):
        encode_tables(replace(t, urdf_model=None))
    with pytest.raises(InputError, match=r"law p_feedback needs no urdf_model"):
        p = Tables(law="p_feedback", T=0.01, t0=0.0, G=np.full((1, 1, 1, 1), -1.0),
                   F=np.ones((1, 1, 1)), Kv=np.zeros((1, 1, 1)), r=np.zeros((5, 1, 1)),
                   u_ff=np.zeros((5, 1, 1)), h=np.zeros((5, 1, 1)), urdf_model=_chain(1))
        encode_tables(p)


# ---------------------------------------------------------------------------------------------
# The compiled controller (law 10) driving the emulated URDF arm of a PLANT.toml kind "urdf"

OMEGA = 10.0  # rad/s: the LQ design's bandwidth (g1 = -100, g2 = -14.1), as tests/test_urdf_arm.py
UR5_Q0 = np.array([0.0, -1.2, 1.6, -1.9, -1.5708, 0.0])
XZ = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _ideal(r: np.ndarray, T: float, deriv: int = 0) -> np.ndarray:
    return ideal(r, T, OMEGA, deriv)


def _tracking_tables(r: np.ndarray, T: float, params: np.ndarray, values: np.ndarray) -> Tables:
    """Per axis u = y*'' + g1 (x - y*) + g2 (x' - y*'), y* the optimum of r: G = [g1, g2],
    F = -g1 on the table's reference y*, u_ff = y*'' - g2 y*'."""
    y, yd, ydd = _ideal(r, T), _ideal(r, T, 1), _ideal(r, T, 2)
    N, J = r.shape
    g1, g2 = -OMEGA**2, -np.sqrt(2.0) * OMEGA
    return Tables(law="urdf_torque", T=T, t0=0.0,
                  G=np.broadcast_to([g1, g2], (1, J, 1, 2)).copy(), F=np.full((J, 1, 1), -g1),
                  Kv=np.zeros((J, 1, 1)), r=y[:, :, None], u_ff=(ydd - g2 * yd)[:, :, None],
                  h=np.zeros((N, J, 2)), model=params, urdf_model=values,
                  provenance={"tool": "test"})


def _plant_toml(values: np.ndarray, axes: int, q0: np.ndarray, extra: str = "") -> str:
    v = ", ".join(f"{x:.17g}" for x in values)
    q = ", ".join(f"{x:.17g}" for x in q0)
    return (f'[plant]\nkind = "urdf"\naxes = {axes}\nmodel = [{v}]\nq0 = [{q}]\n{extra}'
            f'[controller]\nrate_hz = 100\n')


def _corner_path(t: np.ndarray) -> np.ndarray:
    """At rest until 0.5 s, 0.15 m along x at 0.2 m/s, a sharp 90-degree corner, 0.1 m along y,
    then at rest (tests/test_urdf_arm.py's line-corner-line)."""
    s = np.clip(0.2 * (t - 0.5), 0.0, 0.25)
    return np.stack([np.minimum(s, 0.15), np.maximum(s - 0.15, 0.0)], -1)


def _run(tmp_path, tables: Tables, plant: str) -> dict:
    from lqtrack import _runtime
    from lqtrack.tables import write_tables

    write_tables(tmp_path / "t.lqt", tables)
    hil = _runtime.Hil(tmp_path / "t.lqt", plant_text=plant, name="P.toml")
    log = hil.run()
    assert hil.fault is None, hil.fault
    return log


def test_compiled_ur5_task_space_stays_within_the_optimum_bound(tmp_path):
    """Law 10 in task space (the frame origin's x, y, z; the path in the x-z plane): the compiled
    controller's computed torque makes each axis a double integrator, so the emulated UR5's
    frame follows the optimum y* within 0.5 omega T max|r - y*| (the bound of
    tests/test_paper_arm.py and tests/test_urdf_arm.py), measured on the log's true outputs."""
    arm = ur5_arm()
    from lqtrack.model.urdf_ik import plane_path, solve_path

    T = 0.01
    t = np.arange(0.0, 3.5, T)
    r = plane_path(arm, UR5_Q0, _corner_path(t), XZ)
    solve_path(arm, t, r, UR5_Q0)  # in reach, in limits, not singular
    params = np.array([1.0, 0, 1, 2, OMEGA**2, np.sqrt(2.0) * OMEGA, 0.01, *UR5_Q0])
    log = _run(tmp_path, _tracking_tables(r, T, params, arm.values()),
               _plant_toml(arm.values(), 3, UR5_Q0))
    y = _ideal(r, T)
    out = np.stack([log[f"ytrue{j}"] for j in range(3)], -1)
    meas = np.stack([log[f"y{j}"] for j in range(3)], -1)
    assert np.array_equal(out, meas)  # an ideal card: the controller's p(q) is the true frame
    err = np.linalg.norm(out - y, axis=1).max()
    tol = 0.5 * OMEGA * T * np.linalg.norm(r - y, axis=1).max()
    assert err < tol, (err, tol)


def test_compiled_ur5_joint_space_stays_within_the_optimum_bound(tmp_path):
    """Law 10 in joint space, one axis per joint (a 0.3 rad move of every joint): the joints
    follow their optimum within the same bound; the log's ytrue is the plant's q."""
    arm = ur5_arm()
    T = 0.01
    t = np.arange(0.0, 3.0, T)
    r = UR5_Q0 + np.clip(0.3 * (t - 0.5), 0.0, 0.3)[:, None] * np.array([1, -1, 1, 0.5, -0.5, 1])
    params = np.array([0.0, -1, -1, -1, 0.0, 0.0, 0.01, *UR5_Q0])
    log = _run(tmp_path, _tracking_tables(r, T, params, arm.values()),
               _plant_toml(arm.values(), 6, UR5_Q0))
    y = _ideal(r, T)
    out = np.stack([log[f"ytrue{j}"] for j in range(6)], -1)
    err = np.linalg.norm(out - y, axis=1).max()
    tol = 0.5 * OMEGA * T * np.linalg.norm(r - y, axis=1).max()
    assert err < tol, (err, tol)


def test_urdf_plant_and_table_must_agree(tmp_path):
    """A urdf_torque table runs only on a kind "urdf" plant of the same arm, value for value;
    a PLANT.toml's bad model names the key and the field."""
    from lqtrack import _runtime
    from lqtrack.tables import write_tables

    t = _urdf_tables(nv=3, rows=(0, 1, 2))
    write_tables(tmp_path / "t.lqt", t)
    q0 = np.zeros(3)
    other = t.urdf_model.copy()
    other[20 + 17] = 2.5  # joint 0's mass
    with pytest.raises(Exception, match=r"computed for another arm: urdf_model\[37\] = 2, but "
                                        r"P.toml has plant.model\[37\] = 2.5"):
        _runtime.Hil(tmp_path / "t.lqt", plant_text=_plant_toml(other, 3, q0), name="P.toml")
    hil = _runtime.Hil(tmp_path / "t.lqt", name="P.toml",
                       plant_text=_plant_toml(other, 3, q0, "model_mismatch = true\n"))
    assert hil.samples == 20
    with pytest.raises(Exception, match=r"law urdf_torque cannot drive plant.kind = "
                                        r"\"double_integrator\""):
        _runtime.Hil(tmp_path / "t.lqt", plant_text='[plant]\nkind = "double_integrator"\n'
                     'axes = 3\nsense = "state"\n[controller]\nrate_hz = 100\n', name="P.toml")
    bad = t.urdf_model.copy()
    bad[20 + 2] = 0.5  # joint 0's axis, not of unit length
    with pytest.raises(Exception, match=r"P.toml:4: plant.model\[0\]: \|axis\| = "
                                        r"1.118033988749894\d, expected 1"):
        _runtime.Hil(tmp_path / "t.lqt", plant_text=_plant_toml(bad, 3, q0), name="P.toml")
    with pytest.raises(Exception, match=r"plant.q0 has 2 values, expected 3"):
        _runtime.Hil(tmp_path / "t.lqt", plant_text=_plant_toml(t.urdf_model, 3, q0[:2]),
                     name="P.toml")


def test_ur5_over_the_io_link_is_the_in_process_run_bit_for_bit(tmp_path):
    """lqtrack-controller --io udp:// against lqtrack-plant serving the same kind "urdf"
    PLANT.toml (a noisy, seeded card) writes the in-process log byte for byte."""
    import subprocess

    from io_link_support import PlantProcess, counters
    from lqtrack.run.runner import find_controller
    from lqtrack.tables import write_tables

    arm = ur5_arm()
    from lqtrack.model.urdf_ik import plane_path

    T, N = 0.01, 150
    t = np.arange(N) * T
    r = plane_path(arm, UR5_Q0, _corner_path(t + 0.5), XZ)
    params = np.array([1.0, 0, 1, 2, OMEGA**2, np.sqrt(2.0) * OMEGA, 0.01, *UR5_Q0])
    write_tables(tmp_path / "t.lqt", _tracking_tables(r, T, params, arm.values()))
    toml = _plant_toml(arm.values(), 3, UR5_Q0).replace(
        "[controller]", "[card]\nnoise_std = 1e-6\nseed = 5\n[controller]")
    (tmp_path / "P.toml").write_text(toml)
    exe = find_controller()

    def run(log, *extra):
        done = subprocess.run([str(exe), "--tables", str(tmp_path / "t.lqt"), "--plant",
                               str(tmp_path / "P.toml"), "--log", str(tmp_path / log), *extra],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        return done

    run("here.csv")
    server = PlantProcess(exe.with_name("lqtrack-plant"), tmp_path / "P.toml", "--sessions", "1")
    there = run("there.csv", "--io", server.url)
    assert (tmp_path / "there.csv").read_bytes() == (tmp_path / "here.csv").read_bytes()
    c = counters(there.stderr, "controller")
    assert (c["sent"], c["accepted"], c["timeouts"]) == (N + 1, N, 0)  # + the end frame
    rc, err = server.finish()
    assert rc == 0, err


def test_ur5_against_mujoco_is_the_emulated_run_to_integration_roundoff(tmp_path):
    """The compiled controller on the task-space UR5 table drives MuJoCo's own model of the
    UR5's URDF (lqtrack plant-mujoco --urdf, RK4 at 1 ms as the emulator): the frame stays
    within the optimum bound, and the two plants' frames agree to 1 nm, both integrating the
    same contact-free, undamped rigid-body dynamics with the same method and step (M, b agree
    to 1e-9: tests/test_urdf_arm.py)."""
    import subprocess
    import sys

    pytest.importorskip("mujoco", reason="mujoco (pip install '.[arms]') is not installed")
    from io_link_support import PlantProcess
    from lqtrack.model.urdf import robot_urdf
    from lqtrack.model.urdf_ik import plane_path
    from lqtrack.run.runner import find_controller, read_log
    from lqtrack.tables import write_tables

    arm = ur5_arm()
    T = 0.01
    t = np.arange(0.0, 3.5, T)
    r = plane_path(arm, UR5_Q0, _corner_path(t), XZ)
    params = np.array([1.0, 0, 1, 2, OMEGA**2, np.sqrt(2.0) * OMEGA, 0.01, *UR5_Q0])
    write_tables(tmp_path / "t.lqt", _tracking_tables(r, T, params, arm.values()))
    (tmp_path / "P.toml").write_text(_plant_toml(arm.values(), 3, UR5_Q0))
    exe = find_controller()

    def run(log, *extra):
        done = subprocess.run([str(exe), "--tables", str(tmp_path / "t.lqt"), "--plant",
                               str(tmp_path / "P.toml"), "--log", str(tmp_path / log), *extra],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr

    run("here.csv")
    server = PlantProcess([sys.executable, "-m", "lqtrack.cli", "plant-mujoco"],
                          tmp_path / "P.toml", "--urdf", str(robot_urdf("ur5")), "--frame",
                          "tool0", "--timestep", "0.001", "--integrator", "RK4", "--sessions", "1")
    run("mujoco.csv", "--io", server.url)
    assert server.finish()[0] == 0
    here, there = read_log(tmp_path / "here.csv"), read_log(tmp_path / "mujoco.csv")
    y = _ideal(r, T)
    frames = [np.stack([log[f"ytrue{j}"] for j in range(3)], -1) for log in (here, there)]
    tol = 0.5 * OMEGA * T * np.linalg.norm(r - y, axis=1).max()
    for out in frames:
        assert np.linalg.norm(out - y, axis=1).max() < tol
    assert np.abs(frames[0] - frames[1]).max() < 1e-9


# ---------------------------------------------------------------------------------------------
# Jobs: [plant] kind = "urdf" through `lqtrack run` (examples/ur5.toml)

ROOT_DIR = Path(__file__).resolve().parents[1]


def test_ur5_demo_runs_end_to_end_within_the_optimum_bound(tmp_path):
    """`lqtrack demo ur5`: examples/ur5.toml (the §5 lines and arc in the UR5's x-z plane)
    generated, run through the compiled controller and reported. The flange follows the
    tables' optimum y* within 0.5 omega T max|r - y*| over the whole run, corners included."""
    ur5_arm()
    from lqtrack import cli

    out = tmp_path / "out"
    assert cli.main(["demo", "ur5", "-o", str(out)]) == 0
    err, tol = _within_optimum_bound(out, "ur5-lq")
    assert err < tol, (err, tol)
    plant = (out / "ur5-lq.plant.toml").read_text()
    assert 'kind = "urdf"' in plant and "axes = 2" in plant
    for name in ("ur5-lq-xy.png", "ur5-lq-axes.png", "metrics.json", "report.html"):
        assert (out / name).is_file(), name


def _joint_job(tmp_path: Path, waypoints: str) -> Path:
    text = f"""[job]
name = "ur5j"
T = 0.01
duration = 3.0
[plant]
kind = "urdf"
robot = "ur5"
[reference]
kind = "polyline"
waypoints = {waypoints}
speed = 0.3
t_start = 0.5
t_end = 4.0
[weights]
Q = 1.0e4
P = 1.0
[[run]]
name = "lq"
law = "computed_torque"
method = "continuous"
horizon = "infinite"
"""
    path = tmp_path / "ur5j.toml"
    path.write_text(text)
    return path


def test_ur5_joint_space_job_stays_within_the_optimum_bound(tmp_path):
    """A reference of one axis per joint runs law 10 in joint space (`lqtrack run`, then
    `lqtrack report`): every joint follows the optimum of its own move (0.3 rad on each)
    within the same bound."""
    ur5_arm()
    from lqtrack import cli

    job = _joint_job(tmp_path, "[[0.0, -1.2, 1.6, -1.9, -1.5708, 0.0], "
                               "[0.3, -1.5, 1.9, -1.6, -1.2708, 0.3]]")
    assert cli.main(["run", str(job), "-o", str(tmp_path / "out")]) == 0
    err, tol = _within_optimum_bound(tmp_path / "out", "ur5j-lq")
    assert err < tol, (err, tol)
    assert cli.main(["report", str(tmp_path / "out" / "ur5j-lq.log.csv"), "-o",
                     str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "metrics.json").is_file()


def test_a_plane_key_on_a_joint_space_reference_exits_2(tmp_path, capsys):
    """plant.plane names a 2-axis task path's plane; with one axis per joint it would be
    silently meaningless, so it is refused, naming the key."""
    ur5_arm()
    from lqtrack import cli

    job = _joint_job(tmp_path, "[[0.0, -1.2, 1.6, -1.9, -1.5708, 0.0], "
                               "[0.3, -1.5, 1.9, -1.6, -1.2708, 0.3]]")
    job.write_text(job.read_text().replace('robot = "ur5"', 'robot = "ur5"\nplane = "xz"'))
    assert cli.main(["check", str(job)]) == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and "Traceback" not in line, line
    assert line.endswith("ur5j.toml: plant.plane = 'xz': a reference of 6 axes on this 6-joint "
                         "arm is joint space (one axis per joint), with no plane; remove "
                         "plant.plane or give 2 axes"), line


def test_a_path_out_of_reach_exits_2_naming_time_and_joint(tmp_path):
    """`lqtrack check`, `generate` and `run` refuse a path that leaves the workspace (a first
    line of 0.5 m upwards) with exit status 2 and one line naming the time and a joint; a joint
    reference beyond a URDF limit likewise."""
    import subprocess
    import sys

    ur5_arm()
    text = (ROOT_DIR / "examples" / "ur5.toml").read_text()
    assert "first = 0.15 " in text
    far = tmp_path / "far.toml"
    far.write_text(text.replace("first = 0.15 ", "first = 0.5 "))
    for cmd in (["check"], ["generate", "-o", str(tmp_path / "g")],
                ["run", "-o", str(tmp_path / "r")]):
        done = subprocess.run([sys.executable, "-m", "lqtrack.cli", cmd[0], str(far), *cmd[1:]],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 2, (cmd, done.stderr)
        line = done.stderr.strip()
        assert "\n" not in line and "Traceback" not in line, line
        assert re.fullmatch(r"lqtrack \w+: error: \S+far\.toml: \[reference\]: at t = [0-9.]+ s "
                            r"\(sample \d+\) the path leaves the workspace: .* moves mostly "
                            r"joint \w+\)", line), line
    assert not (tmp_path / "g").exists() and not (tmp_path / "r").exists()
    from lqtrack.job.jobs import load_job

    bad = tmp_path / "truth.toml"
    bad.write_text(text + "\n[truth]\nframe = \"wrist_3_link\"\n")
    with pytest.raises(InputError, match=r"truth.toml: \[truth\]: not for plant.kind = \"urdf\""):
        load_job(bad)
    both = tmp_path / "both.toml"
    both.write_text(text.replace('robot = "ur5"', 'robot = "ur5"\nurdf = "arm.urdf"'))
    with pytest.raises(InputError, match=r"both.toml: plant.urdf: give exactly one of"):
        load_job(both)
    job = _joint_job(tmp_path, "[[0.0, -1.2, 2.9, -1.9, -1.5708, 0.0], "
                               "[0.0, -1.2, 3.3, -1.9, -1.5708, 0.0]]")  # the elbow's is pi
    done = subprocess.run([sys.executable, "-m", "lqtrack.cli", "check", str(job)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert re.search(r"at t = [0-9.]+ s \(sample \d+\) joint elbow_joint = 3\.14\d* beyond its "
                     r"upper limit 3\.14159 \(URDF\)$", done.stderr.strip()), done.stderr
