"""The MuJoCo plant (docs/arms.md, "MuJoCo plant"): `lqtrack plant-mujoco` serving
examples/arm2.xml over the I/O link (docs/io-protocol.md) to the compiled lqtrack-controller.

- The MJCF is the built-in arm: MuJoCo's inertia matrix (mj_fullM), bias forces (qfrc_bias) and
  tip Jacobian (mj_jacSite) equal the hand-written model's (the bindings) on random
  configurations to 1e-9 relative.
- The §5 path (examples/arm.toml, run lq) against MuJoCo and against the built-in emulator:
  both contour errors are reported, MuJoCo's lies within the bound docs/arms.md argues.
- 1 % frame loss: one stale sample per lost frame, never a wrong value, as with lqtrack-plant.
- Paced (--realtime): 100 ticks at 100 Hz take at least 0.99 s, and give the lockstep log.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from io_link_support import OUTPUTS, LossyProxy, PlantProcess, counters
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


def test_section5_path_on_mujoco_within_the_documented_bound(arm, tmp_path):
    c, p = arm["controller"], arm["plant_counters"]
    here, there = read_log(arm["here"]), read_log(arm["there"])
    N = len(here["t"])
    assert len(there["t"]) == N
    assert (c["accepted"], c["timeouts"], c["malformed"]) == (N, 0, 0)
    assert (p["accepted"], p["malformed"], p["foreign"], p["duplicate"]) == (N + 1, 0, 0, 0)
    assert not np.any(there["fault_code"])
    emu = report([arm["here"]], tmp_path / "emu", figures=False, html=False)["runs"]["arm/lq"]
    mj = report([arm["there"]], tmp_path / "mj", figures=False, html=False)["runs"]["arm/lq"]
    ce, cm = emu["contour_error"]["max"], mj["contour_error"]["max"]
    re, rm = emu["contour_error"]["rms"], mj["contour_error"]["rms"]
    print(f"\n§5 path, contour error max: emulator {ce * 1e3:.6f} mm, MuJoCo {cm * 1e3:.6f} mm; "
          f"rms {re * 1e3:.6f} / {rm * 1e3:.6f} mm")
    # The bound of docs/arms.md: the two plants integrate the same contact-free, undamped
    # dynamics (1) with RK4 at the same step; their right-hand sides differ by the models'
    # disagreement, at most eps = 1e-9 relative (test above). Under computed torque the joint
    # error e obeys e'' = g2 e' + g1 e + da with |da| <= 2 eps cond(M) |q''| (+ the bias's
    # share), so |e| <= ||H||_1 max|da|, H(s) = 1 / (s^2 - g2 s - g1); the tip moves by at most
    # (l1 + l2) |e|, and a contour error (a distance to a set) by no more than the tip.
    q = np.stack([here["q0"], here["q1"]], axis=1)  # the joint angles the log records
    qdd = np.diff(q, 2, axis=0) / JOB.T**2
    kw = _model_params(arm["params"])
    cond = max(np.linalg.cond(_runtime.arm_inertia(qk, **kw)) for qk in q[::10])
    tau_scale = max(np.linalg.norm(_runtime.arm_bias(qk, np.zeros(2), **kw)) for qk in q[::10])
    M_min = min(np.linalg.eigvalsh(_runtime.arm_inertia(qk, **kw))[0] for qk in q[::10])
    eps = 1e-9
    da = 2 * eps * cond * np.abs(qdd).max() + 2 * eps * tau_scale / M_min
    g1, g2 = -np.sqrt(JOB.weights["Q"] / JOB.weights["P"]), -np.sqrt(2 * np.sqrt(
        JOB.weights["Q"] / JOB.weights["P"]))
    from scipy import signal as sig
    tt = np.linspace(0.0, 5.0, 50001)
    _, h = sig.impulse(([1.0], [1.0, -g2, -g1]), T=tt)
    h1 = float(np.sum(np.abs(h)) * (tt[1] - tt[0]))
    bound = (kw["l1"] + kw["l2"]) * h1 * da
    tip = np.stack([there["ytrue0"] - here["ytrue0"], there["ytrue1"] - here["ytrue1"]], axis=1)
    print(f"tip difference max {np.linalg.norm(tip, axis=1).max():.3e} m, bound {bound:.3e} m")
    assert abs(cm - ce) <= bound
    assert np.linalg.norm(tip, axis=1).max() <= bound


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


@pytest.mark.parametrize("args, expected", [
    (["--mjcf", "missing.xml"], "missing.xml: --mjcf: no such file"),
    (["--mjcf", "bad.xml"], "bad.xml: --mjcf: MuJoCo refused the model"),
    (["--mjcf", str(MJCF), "--frame", "hand"], "--frame 'hand': the MuJoCo model has no site"),
    (["--mjcf", str(MJCF), "--listen", "udp://10.1.2.3:4000"], "not a loopback address"),
])
def test_bad_input_is_one_line(arm, tmp_path, args, expected):
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><body><joint type='hinge'/>"
                                      "</body></worldbody></mujoco>\n")
    if "--listen" not in args:
        args = [*args, "--listen", "udp://127.0.0.1:0"]
    proc = subprocess.run([*LQTRACK, "--plant", str(arm["plant"]), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lqtrack plant-mujoco: error: "), lines
    assert expected in lines[0]

