"""Design to a specification on a URDF arm (docs/job-format.md "[design]", docs/arms.md "Joint
limits on the predicted run"), and the URDF's bytes in the job and run hashes.

The arm is the paper's 2-link arm as a URDF (examples/two_link_arm.urdf) with a lowered effort,
hanging down so that gravity is small against the torques the path's corners ask. The torques
the tests assert on are computed here, with pinocchio's rnea on the generated tables'
trajectory x*, u* (joint space: q, qd = x*, qdd = u*), and measured from the compiled run's log;
neither goes through lqtrack's own torque code."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="pinocchio (the `arms` extra: pip install "
                          "'.[test,arms]') is not installed")

from lqtrack import cli  # noqa: E402
from lqtrack.design.search import design  # noqa: E402
from lqtrack.job.jobs import load_job  # noqa: E402
from lqtrack.run.pipeline import run  # noqa: E402
from lqtrack.run.runner import read_log  # noqa: E402
from lqtrack.tables import read_tables  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MARGIN = 0.05  # [design] margin's default


def _urdf(tmp: Path, effort: float, mass2: float = 6.0) -> Path:
    text = (ROOT / "examples" / "two_link_arm.urdf").read_text()
    text = text.replace('effort="1000"', f'effort="{effort:g}"')
    text = text.replace('<mass value="6.0"/>', f'<mass value="{mass2:g}"/>')
    path = tmp / "arm.urdf"
    path.write_text(text)
    return path


def _job(tmp: Path, effort: float, timing: str = "slow_where_needed", speed: float = 2.0,
         tol: float = 0.005, velocity: float = 10.0) -> Path:
    """A joint-space job (one axis per joint): both joints 0.8 rad about the hanging pose."""
    urdf = _urdf(tmp, effort)
    urdf.write_text(urdf.read_text().replace('velocity="10"', f'velocity="{velocity:g}"'))
    path = tmp / "arm2u.toml"
    path.write_text(f"""[job]
name = "arm2u"
T = 0.01
duration = 3.0
unit = "rad"
u_unit = "rad/s²"

[plant]
kind = "urdf"
urdf = "arm.urdf"
frame = "tip"

[hardware]
sub_rate = 1000.0
quantization = 0.0

[reference]
kind = "polyline"
waypoints = [[-1.9708, -0.4], [-1.1708, 0.4]]
speed = {speed}
t_start = 0.5
t_end = 3.5

[weights]
P = 1.0
S = 0.0

[design]
tolerance = {tol}
timing = "{timing}"

[[run]]
name = "lq"
law = "computed_torque"
method = "discrete"
horizon = "infinite"
""")
    return path


def _rnea_of_tables(urdf: Path, lqt: Path, n: int) -> np.ndarray:
    """(n, 2) joint torques of the tables' optimum by pinocchio: q, qd = x*, qdd = u*."""
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    t = read_tables(lqt)
    x, u = t.x_opt[:n], t.u_opt[:n, :, 0]
    return np.array([pin.rnea(model, data, x[k, :, 0], x[k, :, 1], u[k]) for k in range(n)])


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    """`lqtrack ARGS` in this process: (exit status, stderr)."""
    capsys.readouterr()
    code = cli.main(list(args))
    return code, capsys.readouterr().err


def _hand_job(tmp: Path, Q: float, name: str = "arm2h") -> Path:
    """The same arm and path without [design]: the weights given (q = omega^4, p = 1)."""
    text = (tmp / "arm2u.toml").read_text()
    text = re.sub(r"\[design\]\n(.*\n)*?\n", "", text).replace('name = "arm2u"',
                                                                f'name = "{name}"')
    text = text.replace("P = 1.0\n", f"Q = {Q!r}\nP = 1.0\n")
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * (b - a)), axis=1)


A, B = np.array([-1.9708, -0.4]), np.array([-1.1708, 0.4])  # the path's waypoints


def test_effort_limit_slows_the_path_and_the_compiled_run_keeps_it(tmp_path, capsys):
    """0.005 rad at 2 rad/s needs omega ~ 29 rad/s, whose corners ask ~320 N m of q1; with the
    URDF's effort lowered to 200 N m the design slows the corners. Checked independently: the
    designed tables' x*, u* through pinocchio's rnea stay within the effort, the same
    bandwidth at the path's own timing does not, and the compiled run's torques (rnea of the
    logged joint angles, their differences and the logged command) stay below the effort, with
    the contour error (distance to the waypoints' segment) within the tolerance."""
    effort = 200.0
    job_file = _job(tmp_path, effort)
    d = design(load_job(job_file))
    assert d.windows and d.cycle > d.cycle0
    assert np.all(d.rate <= 1.0)
    out = tmp_path / "out"
    log = read_log(run(d.job, out, only=["lq"])["lq"])
    n = len(log["tick"])
    urdf = tmp_path / "arm.urdf"
    tau = _rnea_of_tables(urdf, out / "arm2u-lq.lqt", n)
    assert np.abs(tau).max() <= (1.0 - MARGIN) * effort * (1.0 + 1e-6)
    # the limit binds: at the path's own timing the designed bandwidth asks more
    # (`lqtrack check` refuses that run, naming the joint; with --allow-saturation it is made)
    hand = _hand_job(tmp_path, d.bandwidth**4)
    code, err = _cli(capsys, "check", str(hand))
    assert code == 2 and re.search(r"arm2h\.toml: run 'lq': the predicted run asks "
                                             r"torque -?[0-9.]+ N m of joint q1 at t = [0-9.]+ s, "
                                             r"beyond the URDF's effort 200 N m", err), err
    assert _cli(capsys, "generate", str(hand), "-o", str(tmp_path / "hand"),
                "--allow-saturation")[0] == 0
    assert np.abs(_rnea_of_tables(urdf, tmp_path / "hand" / "arm2h-lq.lqt", n)).max() > effort
    # the compiled run
    assert log["fault_code"].max() == 0
    q = np.stack([log["ytrue0"], log["ytrue1"]], -1)
    qd = np.gradient(q, 0.01, axis=0)
    u = np.stack([log["u0"], log["u1"]], -1)
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    run_tau = np.array([pin.rnea(model, data, q[k], qd[k], u[k]) for k in range(n)])
    assert np.abs(run_tau).max() < effort
    assert _segment_distance(q, A, B).max() <= 0.005 * (1.0 + 1e-3)


def test_keep_refuses_naming_the_joint_the_time_and_by_how_much(tmp_path, capsys):
    job_file = _job(tmp_path, 200.0, timing="keep")
    out = tmp_path / "out"
    code, stderr = _cli(capsys, "design", str(job_file), "-o", str(out))
    assert code == 2, stderr
    err = stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in stderr and not out.exists()
    assert re.search(r"arm2u\.toml: the URDF's effort = 200 N m \(held to 190 with margin 5 %\) "
                     r"cannot be met with timing = 'keep': the predicted \|tau\| is [0-9.]+ N m "
                     r"on joint q[12] at t = [0-9.]+ s .*, [0-9.]+ % over", err[0]), err[0]


def test_a_limit_that_does_not_bind_keeps_the_timing(tmp_path, capsys):
    """The URDF's own effort (1000 N m): the design chooses the bandwidth only, and the
    designed job (`lqtrack design -o`, its URDF named by its full path) has no time scaling;
    its tables' torques (pinocchio's rnea) stay within a third of the effort."""
    job_file = _job(tmp_path, 1000.0)
    code, err = _cli(capsys, "design", str(job_file), "-o", str(tmp_path / "d"))
    assert code == 0, err
    designed = tmp_path / "d" / "arm2u.designed.toml"
    raw = tomllib.loads(designed.read_text())
    assert "time_scaling" not in raw and "design" not in raw
    assert raw["plant"]["urdf"] == str((tmp_path / "arm.urdf").resolve())
    assert _cli(capsys, "generate", str(designed), "-o", str(tmp_path / "t"))[0] == 0
    tau = _rnea_of_tables(tmp_path / "arm.urdf", tmp_path / "t" / "arm2u-lq.lqt", 300)
    assert np.abs(tau).max() < 1000.0 / 3.0
    reference = read_tables(tmp_path / "t" / "arm2u-lq.lqt").r[:, :, 0]
    # the reference as given: 3.5 s at T = 0.01 s, the motion over at 0.5 s + |B - A| / 2 rad/s
    assert reference.shape[0] == 351
    k = round((0.5 + np.linalg.norm(B - A) / 2.0) / 0.01) + 1
    assert np.allclose(reference[k], B) and not np.allclose(reference[k - 2], B)


def test_velocity_limit_slows_the_path_close_to_uniform(tmp_path):
    """The URDF's joint speed limit lowered to 1 rad/s: along the 45-degree joint-space line at
    2 rad/s each joint moves at 2 / sqrt(2) rad/s, so no program holds 0.95 rad/s (5 % margin)
    on the line faster than a uniform slow-down by 0.95 sqrt(2) / 2; the designed motion is
    within 10 % of that, and its predicted joint speeds within the held limit."""
    d = design(load_job(_job(tmp_path, 1000.0, velocity=1.0)), confirm=False)
    uniform = d.cycle0 / (0.95 * np.sqrt(2.0) / 2.0)
    assert d.windows and uniform <= d.cycle <= 1.10 * uniform
    rows = [r for r in d.rows if r["what"].startswith("the URDF's velocity joint")]
    assert len(rows) == 2 and all(r["predicted"] <= r["held"] for r in rows)


def test_an_edited_urdf_changes_the_hashes_and_makes_the_tables_stale(tmp_path, capsys):
    """The job and run hashes include the URDF file's bytes: an edited mass gives new ones,
    and `lqtrack run --tables` refuses the tables generated before the edit."""
    _job(tmp_path, 1000.0)
    job_file = _hand_job(tmp_path, 1.0e4)
    before = load_job(job_file)
    assert _cli(capsys, "generate", str(job_file), "-o", str(tmp_path / "t"))[0] == 0
    prov = read_tables(tmp_path / "t" / "arm2h-lq.lqt").provenance
    assert prov["run_hash"] == before.run_hashes["lq"]
    same = load_job(job_file)
    assert same.hash == before.hash and same.run_hashes == before.run_hashes
    _urdf(tmp_path, 1000.0, mass2=6.5)
    after = load_job(job_file)
    assert after.hash != before.hash
    assert after.run_hashes["lq"] != before.run_hashes["lq"]
    code, stderr = _cli(capsys, "run", str(job_file), "--tables", str(tmp_path / "t"), "-o",
                        str(tmp_path / "o"))
    assert code == 2, stderr
    err = stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in stderr
    assert (f"with run hash {before.run_hashes['lq'][:12]}, but in {job_file} that run now "
            f"hashes to {after.run_hashes['lq'][:12]}") in err[0], err[0]


def test_task_space_joint_motion_is_the_laws(tmp_path):
    """A UR5's flange on a smooth 0.1 m move in the x-z plane: the joint motion the design and
    the check take for a task-space prediction puts the flange on the path (forward
    kinematics), moves it at the path's velocity (J qd) and acceleration (pinocchio's classical
    frame acceleration at q, qd, qdd), with the null-space part of qdd the law's term
    (I - J+ J)(-k_d qd - k_p (q - q_rest)); and its torques, through pinocchio's forward
    dynamics (aba, not the rnea they come from), give back qdd."""
    from lqtrack.model.urdf import load_arm
    from lqtrack.model.urdf_motion import LawParams, joint_motion, joint_torques

    arm = load_arm(robot="ur5")
    m, fid = arm.model, arm.frame_id
    data = m.createData()
    q_rest = np.array([0.0, -1.2, 1.6, -1.9, -1.5708, 0.0])
    pin.forwardKinematics(m, data, q_rest)
    p0 = np.asarray(pin.updateFramePlacement(m, data, fid).translation)[[0, 2]]
    t = np.arange(60) * 0.01
    s = 0.5 * (1.0 - np.cos(np.pi * t / t[-1]))  # 0 -> 1, at rest at both ends
    w = np.pi / t[-1]
    d = np.array([-0.06, 0.08])
    x = np.stack([p0 + s[:, None] * d, (0.5 * w * np.sin(w * t))[:, None] * d], -1)
    u = (0.5 * w * w * np.cos(w * t))[:, None] * d
    law = LawParams((0, 2), 100.0, 14.1, 0.01, q_rest)
    q, qd, qdd = joint_motion(arm, law, t, x, u)
    tau = joint_torques(arm, law, q, qd, qdd)
    world = pin.LOCAL_WORLD_ALIGNED
    for k in range(t.size):
        pin.forwardKinematics(m, data, q[k], qd[k], qdd[k])
        pos = np.asarray(pin.updateFramePlacement(m, data, fid).translation)[[0, 2]]
        acc = np.asarray(pin.getFrameClassicalAcceleration(m, data, fid, world).linear)[[0, 2]]
        J = np.asarray(pin.computeFrameJacobian(m, data, q[k], fid, world))[[0, 2]]
        N = np.eye(m.nv) - np.linalg.pinv(J) @ J
        z = -14.1 * qd[k] - 100.0 * (q[k] - q_rest)
        assert np.allclose(pos, x[k, :, 0], atol=1e-9)
        assert np.allclose(J @ qd[k], x[k, :, 1], atol=1e-9)
        assert np.allclose(acc, u[k], atol=1e-9)
        assert np.allclose(N @ qdd[k], N @ z, atol=1e-9)
        assert np.allclose(pin.aba(m, data, q[k], qd[k], tau[k]), qdd[k], atol=1e-8)
