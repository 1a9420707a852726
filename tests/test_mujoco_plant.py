"""The MuJoCo plant (docs/arms.md, "MuJoCo plant"): `lqtrack plant-mujoco` serving
examples/arm2.xml over the I/O link (docs/io-protocol.md) to the compiled lqtrack-controller.

- The MJCF is the built-in arm: MuJoCo's inertia matrix (mj_fullM), bias forces (qfrc_bias) and
  tip Jacobian (mj_jacSite) equal the hand-written model's (the bindings) on random
  configurations to 1e-9 relative.
- The §5 path (examples/arm.toml, run lq) against MuJoCo and against the built-in emulator:
  both contour errors are reported, MuJoCo's lies within the bound docs/arms.md argues; with
  MuJoCo's semi-implicit Euler instead of RK4, within the first-order bound of that integrator.
- 1 % frame loss: one stale sample per lost frame, never a wrong value, as with lqtrack-plant.
- A hostile controller's random and mutated datagrams (every class of bad frame) never move
  the plant, and its counters equal the attacker's tally.
- Paced (--realtime): 100 ticks at 100 Hz take at least 0.99 s, and give the lockstep log.
"""

from __future__ import annotations

import random
import shutil
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from io_link_support import (
    END,
    INPUTS,
    OUTPUTS,
    LossyProxy,
    PlantProcess,
    counters,
    frame,
    mutants,
    parse,
)
from lqtrack import _runtime
from lqtrack.demo import job_path
from lqtrack.job.jobs import load_job
from lqtrack.report.summary import report
from lqtrack.run.pipeline import run
from lqtrack.run.runner import read_log, run_controller

mujoco = pytest.importorskip("mujoco", reason="the MuJoCo plant needs the mujoco package "
                             "(pip install mujoco, or the [arms] extra)")

ROOT = Path(__file__).resolve().parents[1]
MJCF = ROOT / "examples" / "arm2.xml"
LQTRACK = [sys.executable, "-m", "lqtrack.cli", "plant-mujoco"]
JOB = load_job(job_path("arm"))


@pytest.fixture(scope="module")
def arm(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The §5 run `lq` on the built-in emulator (in process), then the same tables and
    PLANT.toml against the MuJoCo plant; both logs with their side files for `lqtrack report`."""
    out = tmp_path_factory.mktemp("arm_mujoco")
    here = run(JOB, out, only=["lq"])["lq"]
    there_dir = out / "mujoco"
    there_dir.mkdir()
    there = there_dir / here.name
    shutil.copy(here.with_name("arm-lq.run.json"), there_dir / "arm-lq.run.json")
    plant = out / "arm-lq.plant.toml"
    server = PlantProcess(LQTRACK, plant, "--mjcf", str(MJCF), "--sessions", "1")
    proc = run_controller(out / "arm-lq.lqt", plant, there, duration=JOB.duration,
                          extra=["--io", server.url])
    rc, err = server.finish()
    assert rc == 0, err
    return {"out": out, "plant": plant, "tables": out / "arm-lq.lqt", "here": here,
            "there": there, "controller": counters(proc.stderr, "controller"),
            "plant_counters": counters(err, "plant"),
            "params": tomllib.loads(plant.read_text())["plant"]}


def _model_params(p: dict) -> dict:
    return {k: p[k] for k in ("l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g")}


def test_mjcf_is_the_hand_written_arm(arm):
    m = mujoco.MjModel.from_xml_path(str(MJCF))
    d = mujoco.MjData(m)
    kw = _model_params(arm["params"])
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip")
    rng = np.random.default_rng(17)
    for _ in range(200):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5.0, 5.0, 2)
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(m, d)
        M = np.zeros((2, 2))
        mujoco.mj_fullM(m, d, M)
        jac = np.zeros((3, 2))
        mujoco.mj_jacSite(m, d, jac, None, site)
        # (1): M q'' = n + tau with n = -(C q' + g): MuJoCo's bias force is -n
        pairs = ((M, _runtime.arm_inertia(q, **kw)),
                 (-d.qfrc_bias, _runtime.arm_bias(q, qd, **kw)),
                 (jac[:2], _runtime.arm_jacobian(q, **kw)),
                 (d.site_xpos[site][:2], _runtime.arm_tip(q, **kw)))
        for mj, ours in pairs:
            assert np.linalg.norm(mj - ours) <= 1e-9 * np.linalg.norm(ours), (q, qd, mj, ours)
        assert np.all(jac[2] == 0.0)  # the arm stays in its plane


def _loop_l1(num: list[float]) -> float:
    """||h||_1 of num(s) / (s^2 - g2 s - g1): the §4 loop of each task-space axis, its gains in
    closed form from the weights (g1 = -sqrt(q/p), g2 = -sqrt(2 sqrt(q/p)))."""
    from scipy import signal

    w2 = np.sqrt(JOB.weights["Q"] / JOB.weights["P"])
    g1, g2 = -w2, -np.sqrt(2 * w2)
    tt = np.linspace(0.0, 5.0, 50001)  # the loop's 10 rad/s response has died out by 5 s
    _, h = signal.impulse((num, [1.0, -g2, -g1]), T=tt)
    return float(np.sum(np.abs(h)) * (tt[1] - tt[0]))


def _path_terms(log, kw: dict) -> dict:
    """From the emulator's log: q (every tick), q' and q'' by central differences, and along
    the path max ||J||_2, max cond M, min eigenvalue of M and max |n(q, q')|."""
    q = np.stack([log["q0"], log["q1"]], axis=1)
    qd = (q[2:] - q[:-2]) / (2 * JOB.T)
    qdd = np.diff(q, 2, axis=0) / JOB.T**2
    Ms = [_runtime.arm_inertia(qk, **kw) for qk in q[1:-1]]
    return {"qdd": float(np.linalg.norm(qdd, axis=1).max()),
            "J": max(np.linalg.norm(_runtime.arm_jacobian(qk, **kw), 2) for qk in q),
            "cond": max(np.linalg.cond(M) for M in Ms),
            "lmin": min(np.linalg.eigvalsh(M)[0] for M in Ms),
            "n": max(np.linalg.norm(_runtime.arm_bias(qk, vk, **kw))
                     for qk, vk in zip(q[1:-1], qd, strict=True))}


def _compare(arm, there: Path, tmp_path: Path, label: str) -> tuple[float, float]:
    """Both runs measured by `lqtrack report`; returns (|contour max difference|, max tip
    difference) and prints both contour errors."""
    here = read_log(arm["here"])
    other = read_log(there)
    assert len(other["t"]) == len(here["t"]) and not np.any(other["fault_code"])
    emu = report([arm["here"]], tmp_path / "emu", figures=False, html=False)["runs"]["arm/lq"]
    mj = report([there], tmp_path / "mj", figures=False, html=False)["runs"]["arm/lq"]
    ce, cm = emu["contour_error"], mj["contour_error"]
    tip = np.hypot(other["ytrue0"] - here["ytrue0"], other["ytrue1"] - here["ytrue1"]).max()
    print(f"\n§5 path, contour error max / rms: emulator {ce['max'] * 1e3:.6f} / "
          f"{ce['rms'] * 1e3:.6f} mm, {label} {cm['max'] * 1e3:.6f} / {cm['rms'] * 1e3:.6f} mm; "
          f"tip difference max {tip:.3e} m")
    return abs(cm["max"] - ce["max"]), float(tip)


def test_section5_path_on_mujoco_within_the_documented_bound(arm, tmp_path):
    c, p = arm["controller"], arm["plant_counters"]
    N = len(read_log(arm["here"])["t"])
    assert (c["accepted"], c["timeouts"], c["malformed"]) == (N, 0, 0)
    assert (p["accepted"], p["malformed"], p["foreign"], p["duplicate"]) == (N + 1, 0, 0, 0)
    dc, tip = _compare(arm, arm["there"], tmp_path, "MuJoCo RK4")
    # docs/arms.md: the same contact-free, undamped dynamics (1), RK4 at the same step; the
    # right-hand sides differ by the models' disagreement, eps = 1e-9 relative at most (the test
    # above): |da| <= eps cond(M) |q''| + eps |n| / lambda_min(M). The tip error of the task-space
    # loop obeys e'' = g2 e' + g1 e + J da, so |e| <= ||1 / (s^2 - g2 s - g1)||_1 ||J|| max |da|;
    # a contour error (a distance to a fixed path) moves by no more than the tip.
    k = _path_terms(read_log(arm["here"]), _model_params(arm["params"]))
    eps = 1e-9
    da = eps * k["cond"] * k["qdd"] + eps * k["n"] / k["lmin"]
    bound = _loop_l1([1.0]) * k["J"] * da
    print(f"bound {bound:.3e} m")
    assert tip <= bound
    assert dc <= bound


def test_section5_path_on_mujoco_euler_within_the_first_order_bound(arm, tmp_path):
    # MuJoCo's semi-implicit Euler instead (its default integrator): the position advances
    # with the new velocity, as if the velocity were q' + h q'' / 2. A velocity error d on the
    # loop's position gives the tip error (s - g2) / (s^2 - g2 s - g1) J d, so to first order in
    # h: |e| <= ||(s - g2) / (s^2 - g2 s - g1)||_1 ||J|| h max |q''| / 2 (docs/arms.md).
    text = MJCF.read_text()
    assert 'integrator="RK4"' in text
    xml = tmp_path / "arm2_euler.xml"
    xml.write_text(text.replace('integrator="RK4"', 'integrator="Euler"'))
    there = tmp_path / "mujoco" / "arm-lq.log.csv"
    there.parent.mkdir()
    shutil.copy(arm["here"].with_name("arm-lq.run.json"), there.parent / "arm-lq.run.json")
    server = PlantProcess(LQTRACK, arm["plant"], "--mjcf", str(xml), "--sessions", "1")
    run_controller(arm["tables"], arm["plant"], there, duration=JOB.duration,
                   extra=["--io", server.url])
    assert server.finish()[0] == 0
    dc, tip = _compare(arm, there, tmp_path, "MuJoCo Euler")
    h = float(mujoco.MjModel.from_xml_path(str(xml)).opt.timestep)
    k = _path_terms(read_log(arm["here"]), _model_params(arm["params"]))
    w2 = np.sqrt(JOB.weights["Q"] / JOB.weights["P"])
    bound = _loop_l1([1.0, np.sqrt(2 * w2)]) * k["J"] * h * k["qdd"] / 2
    print(f"first-order bound {bound:.3e} m")
    assert tip <= bound
    assert dc <= bound


def test_one_percent_frame_loss_against_mujoco(arm, tmp_path):
    plant = tmp_path / "lossy.plant.toml"
    text = arm["plant"].read_text()
    assert "[faults]" not in text
    plant.write_text(text + "\n[faults]\ndropout_limit = 4\n")
    server = PlantProcess(LQTRACK, plant, "--mjcf", str(MJCF), "--sessions", "1")
    proxy = LossyProxy(server.port, 0.01, seed=11)
    log_path = tmp_path / "lossy.csv"
    proc = run_controller(arm["tables"], plant, log_path, duration=3.0,
                          extra=["--io", f"udp://127.0.0.1:{proxy.port}", "--io-timeout", "0.25"])
    proxy.thread.join(timeout=60)
    server.finish()
    c = counters(proc.stderr, "controller")
    log = read_log(log_path)
    N = len(log["t"])
    lost = proxy.dropped["outputs"] + proxy.dropped["inputs"]
    assert lost > 0  # 1 % of 2 x 300 frames, seeded
    assert c["timeouts"] == lost + c["out_of_order"]
    assert c["accepted"] == N - c["timeouts"]
    assert c["malformed"] == c["foreign"] == c["duplicate"] == 0
    y = np.stack([log["q0"], log["q1"]], axis=1)  # the sampled joint angles the tick used
    u = np.stack([log["tau0"], log["tau1"]], axis=1)  # the D/A values: the joint torques
    delivered = {f["tick"]: f["values"][:2] for f in proxy.to_ctl}
    used = 0
    for k in range(N):  # the plant's sample of that tick, or else the last one (stale)
        if k in delivered and np.array_equal(y[k], delivered[k]):
            used += 1
        else:
            assert k > 0 and np.array_equal(y[k], y[k - 1]), k
    assert used == c["accepted"]
    for f in proxy.to_plant:  # the plant got exactly what the controller wrote a tick earlier
        if f["kind"] == OUTPUTS and f["tick"] > 0:
            assert np.array_equal(f["values"], u[f["tick"] - 1])


def test_hostile_controller_never_gets_a_bad_frame_into_the_mujoco_plant(arm):
    ticks = 150

    def session(hostile: bool):
        """One session against a fresh plant process: its replies and its counters."""
        server = PlantProcess(LQTRACK, arm["plant"], "--mjcf", str(MJCF), "--sessions", "1")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(30)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # another sender
        other.bind(("127.0.0.1", 0))
        dest = ("127.0.0.1", server.port)
        rng, urng = random.Random(31), random.Random(8)  # the attack's, the torques'
        tally = dict.fromkeys(("malformed", "foreign", "duplicate", "out_of_order"), 0)
        sid, seq, replies, history = 0x5EED1234, 0, [], []
        for k in range(ticks):
            u = [urng.uniform(-5, 5), urng.uniform(-5, 5)]
            seq += 1
            good = frame(OUTPUTS, sid, seq, k, u)
            if hostile and k > 0:
                burst = mutants(rng, good, sid, seq, k, OUTPUTS, 2, 0)
                burst.append((rng.choice(history), "duplicate"))
                burst.append((frame(OUTPUTS, sid, seq, k - 1, u), "out_of_order"))
                burst.append((frame(OUTPUTS, sid, seq, k + 10, u), "out_of_order"))  # a jump
                burst.append((good, "other sender"))
                rng.shuffle(burst)
                for dgram, where in burst:
                    if where == "other sender":
                        other.sendto(dgram, dest)
                        tally["foreign"] += 1
                    else:
                        sock.sendto(dgram, dest)
                        tally[where] += 1
            sock.sendto(good, dest)
            history.append(good)
            f = parse(sock.recvfrom(2048)[0])
            assert (f["kind"], f["tick"], f["session"]) == (INPUTS, k, sid)
            replies.append(f["values"] + f["truth"])
        sock.sendto(frame(END, sid, seq + 1, ticks - 1), dest)
        rc, err = server.finish()
        assert rc == 0, err[-3000:]
        return np.array(replies), counters(err, "plant"), tally

    clean, _, _ = session(hostile=False)
    attacked, c, tally = session(hostile=True)
    assert sum(tally.values()) > 5_000
    assert {k: c[k] for k in tally} == tally
    assert c["accepted"] == ticks + 1
    assert np.array_equal(attacked, clean)  # no bad frame moved the plant


def test_paced_mujoco_plant_takes_real_time_and_gives_the_lockstep_log(arm, tmp_path):
    server = PlantProcess(LQTRACK, arm["plant"], "--mjcf", str(MJCF), "--sessions", "1",
                          "--realtime")
    t0 = time.monotonic()
    run_controller(arm["tables"], arm["plant"], tmp_path / "paced.csv", duration=1.0,
                   extra=["--io", server.url])
    elapsed = time.monotonic() - t0
    server.finish()
    paced, lockstep = read_log(tmp_path / "paced.csv"), read_log(arm["there"])
    assert len(paced["t"]) == 100
    assert elapsed >= 0.99  # tick 99's sample leaves 99 periods after tick 0's
    for name in ("q0", "q1", "tau0", "tau1", "y0", "y1", "u0", "u1", "ytrue0", "ytrue1"):
        assert np.array_equal(paced[name], lockstep[name][:100]), name


URDF = """<robot name="arm2">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="{lc1} 0 0"/><mass value="{m1}"/>
      <inertia ixx="1e-6" iyy="{I1}" izz="{I1}" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://absent/link1.stl"/></geometry></visual>
  </link>
  <link name="link2">
    <inertial><origin xyz="{lc2} 0 0"/><mass value="{m2}"/>
      <inertia ixx="1e-6" iyy="{I2}" izz="{I2}" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><mesh filename="package://absent/link2.stl"/></geometry></collision>
  </link>
  <link name="tip"/>
  <joint name="q1" type="continuous"><parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="q2" type="continuous"><parent link="link1"/><child link="link2"/>
    <origin xyz="{l1} 0 0"/><axis xyz="0 0 1"/></joint>
  <joint name="tip_fixed" type="fixed"><parent link="link2"/><child link="tip"/>
    <origin xyz="{l2} 0 0"/></joint>
</robot>
"""


def test_urdf_arm_loads_without_its_meshes_and_is_the_same_arm(arm, tmp_path):
    from lqtrack.plant.mujoco_plant import MujocoArm, load_model, set_options

    kw = _model_params(arm["params"])
    path = tmp_path / "arm2.urdf"
    path.write_text(URDF.format(**{k: repr(v) for k, v in kw.items()}))
    m = load_model(urdf=path)  # the mesh files do not exist: they are never read
    set_options(m, 0.001, "RK4")
    plant = MujocoArm(m, "tip", joints=2, truth=2)  # a fixed joint's link stays a body
    plant.set_period(JOB.T)
    assert plant.substeps == 10
    rng = np.random.default_rng(5)
    for _ in range(50):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5.0, 5.0, 2)
        plant.reset(q, qd)
        M = np.zeros((2, 2))
        mujoco.mj_fullM(m, plant.data, M)
        # a URDF's gravity is MuJoCo's, along -z: normal to this arm's plane, no joint torque
        flat = {**kw, "g": 0.0}
        for mj, ours in ((M, _runtime.arm_inertia(q, **flat)),
                         (-plant.data.qfrc_bias, _runtime.arm_bias(q, qd, **flat)),
                         (plant.true_outputs(), _runtime.arm_tip(q, **flat))):
            assert np.linalg.norm(mj - ours) <= 1e-9 * np.linalg.norm(ours)


def test_ur5_of_example_robot_data_loads_in_mujoco():
    # example-robot-data's URDFs are under the cmeel prefix, beside the cmeel package
    cmeel = pytest.importorskip("cmeel", reason="example-robot-data (the [arms] extra) is not "
                                "installed")
    urdf = (Path(cmeel.__file__).resolve().parents[1] / "cmeel.prefix" / "share"
            / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf")
    if not urdf.is_file():
        pytest.skip("example-robot-data (the [arms] extra) is not installed")
    from lqtrack.plant.mujoco_plant import MujocoArm, load_model

    m = load_model(urdf=urdf)  # its meshes are not read
    plant = MujocoArm(m, "tool0", joints=6, truth=3)
    plant.reset(np.zeros(6), np.zeros(6))
    # UR5 at zero angles, from the URDF's joint origins: the tool flange out along x by the
    # upper arm and forearm (0.425 + 0.39225), aside by 0.13585 - 0.1197 + 0.093 + 0.0823, and
    # the shoulder height less the wrist 2 offset (0.089159 - 0.09465)
    np.testing.assert_allclose(plant.true_outputs(), [0.81725, 0.19145, -0.005491], atol=1e-9)


def test_consecutive_runs_against_one_process_are_bit_for_bit(arm, tmp_path):
    # each session restarts the model and the card (noise seeded): lockstep is deterministic,
    # and the card's noise is drawn as lqtrack-plant's card draws it
    plant = tmp_path / "noisy.plant.toml"
    plant.write_text(arm["plant"].read_text().replace("noise_std = 0.0", "noise_std = 1e-6"))
    assert "noise_std = 1e-6" in plant.read_text()
    server = PlantProcess(LQTRACK, plant, "--mjcf", str(MJCF), "--sessions", "2")
    for name in ("one.csv", "two.csv"):
        run_controller(arm["tables"], plant, tmp_path / name, duration=1.0,
                       extra=["--io", server.url])
    assert server.finish()[0] == 0
    one = read_log(tmp_path / "one.csv")
    clean = read_log(arm["there"])
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "two.csv").read_bytes()
    assert not np.array_equal(one["q0"], clean["q0"][:100])  # the noise is there
    # and it is the emulated card's, draw for draw (the same generator and seed): against the
    # in-process run the samples differ by far less than one standard deviation, not by ~1e-6
    run_controller(arm["tables"], plant, tmp_path / "here.csv", duration=1.0)
    here = read_log(tmp_path / "here.csv")
    for name in ("q0", "q1"):
        assert np.abs(one[name] - here[name]).max() < 1e-3 * 1e-6


@pytest.mark.parametrize("args, expected", [
    (["--mjcf", "missing.xml"], "missing.xml: --mjcf: no such file"),
    (["--mjcf", str(MJCF), "--listen", "udp://10.1.2.3:4000"], "not a loopback address"),
])
def test_bad_input_is_one_line(arm, tmp_path, args, expected):
    if "--listen" not in args:
        args = [*args, "--listen", "udp://127.0.0.1:0"]
    proc = subprocess.run([*LQTRACK, "--plant", str(arm["plant"]), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lqtrack plant-mujoco: error: "), lines
    assert expected in lines[0]


def test_bad_models_are_refused_naming_the_file(tmp_path):
    from lqtrack.errors import InputError
    from lqtrack.plant.mujoco_plant import MujocoArm, load_model

    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='hinge'/></body></worldbody></mujoco>\n")
    with pytest.raises(InputError, match=r"bad\.xml: --mjcf: MuJoCo refused the model: "):
        load_model(mjcf=bad)
    (tmp_path / "bad.urdf").write_text("<robot name='x'><link name='a'>")
    with pytest.raises(InputError, match=r"bad\.urdf: not an XML file"):
        load_model(urdf=tmp_path / "bad.urdf")
    m = load_model(mjcf=MJCF)
    with pytest.raises(InputError, match="--frame 'hand': the MuJoCo model has no site or body"):
        MujocoArm(m, "hand", joints=2, truth=2)
    with pytest.raises(InputError, match="2 positions and 2 velocities, expected 6 hinge"):
        MujocoArm(m, "tip", joints=6, truth=3)
    with pytest.raises(InputError, match=r"timestep 0\.001 s does not divide the control period"):
        MujocoArm(m, "tip", joints=2, truth=2).set_period(0.0125)


@pytest.mark.parametrize("extra, expected", [
    ("[[card.fault]]\nkind = \"nan\"\ntick = 5\n", "card.fault: not emulated by the MuJoCo plant"),
    ("disturbance_std = 0.1\n", "card.disturbance_std: not emulated by the MuJoCo plant"),
])
def test_card_features_it_does_not_emulate_are_refused(arm, tmp_path, extra, expected):
    from lqtrack.errors import InputError
    from lqtrack.plant.card import read_plant_file

    text = arm["plant"].read_text().replace("[card]\n", "[card]\n" + (
        extra if not extra.startswith("[[") else ""))
    if extra.startswith("[["):
        text += "\n" + extra
    plant = tmp_path / "plant.toml"
    plant.write_text(text)
    with pytest.raises(InputError, match=expected):
        read_plant_file(plant)
    # a zero disturbance is no disturbance
    plant.write_text(arm["plant"].read_text().replace("[card]\n", "[card]\ndisturbance_std = 0\n"))
    assert read_plant_file(plant).inputs == 4
