"""A URDF arm's joint limits are judged on the predicted run, not on the raw reference
(docs/arms.md, "Joint limits on the predicted run"); what `check` and `generate` print about
them: the job's path once, a prismatic joint's N and m/s, and each joint's peak torque.

The numbers asserted come from this file's own evaluation: the sampled closed loop of each
axis's double integrator simulated here from the table file's gains, the joint motion of
law 10 by an inverse kinematics of its own (Gauss-Newton on the minimum-norm displacement from
the rest pose) and pinocchio's frame Jacobian and its time variation, and the torques by
pinocchio's rnea; none of lqtrack's torque or motion code."""

from __future__ import annotations

import contextlib
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="pinocchio (the `arms` extra: pip install "
                          "'.[test,arms]') is not installed")

from lqtrack import cli  # noqa: E402
from lqtrack.tables import read_tables  # noqa: E402
from urdf_support import ur5_arm  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "ur5_3d.toml"
Q0 = np.array([0.0, -1.2, 1.6, -1.9, -1.5708, 0.0])  # the example's plant.q0
OMEGA = 10.0  # (Q / P)^(1/4) of the example's weights: the null-space gains omega^2, sqrt(2) omega
ROWS = 350    # duration 3.5 s at T = 0.01 s: the samples the runtime runs


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


def _lqtrack(*args: object) -> Result:
    """`lqtrack ARGS` in this process (the CLI's own exit status and output)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in args])
    return Result(code, out.getvalue(), err.getvalue())


def _refusal(*args: object) -> list[str]:
    """The stderr lines of `lqtrack ARGS`, which must exit 2 without a traceback."""
    res = _lqtrack(*args)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    return res.stderr.strip().splitlines()


def _closed_loop(tables) -> tuple[np.ndarray, np.ndarray]:
    """x (N, J, 2), u (N, J) of u_k = G_k x_k + u_ff_k on each axis's double integrator, exact
    at the sampling instants under the held u, from rest at the reference's first point."""
    T = tables.T
    A, B = np.array([[1.0, T], [0.0, 1.0]]), np.array([T * T / 2.0, T])
    N, J = tables.r.shape[:2]
    x = np.zeros((N, J, 2))
    u = np.zeros((N, J))
    x[0, :, 0] = tables.r[0, :, 0]
    for k in range(N):
        G = tables.G[min(k, tables.G.shape[0] - 1)][:, 0, :]  # (J, 2)
        u[k] = np.einsum("jn,jn->j", G, x[k]) + tables.u_ff[k, :, 0]
        if k + 1 < N:
            x[k + 1] = x[k] @ A.T + u[k][:, None] * B
    return x, u


def _ik(m, data, fid, p: np.ndarray, q_rest: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The joint angles nearest q_rest putting the frame at p: the fixed point of
    q <- q_rest + J+ (p - p(q) + J (q - q_rest)), from q."""
    for _ in range(200):
        pin.forwardKinematics(m, data, q)
        at = np.asarray(pin.updateFramePlacement(m, data, fid).translation)
        J = np.asarray(pin.computeFrameJacobian(m, data, q, fid, pin.LOCAL_WORLD_ALIGNED))[:3]
        new = q_rest + np.linalg.pinv(J) @ (p - at + J @ (q - q_rest))
        if np.linalg.norm(new - q) < 1e-15:
            return new
        q = new
    return q


def _ik_path(m, fid, p: np.ndarray, q_rest: np.ndarray) -> np.ndarray:
    data = m.createData()
    out, q = np.empty((len(p), m.nv)), q_rest.copy()
    for k in range(len(p)):
        q = out[k] = _ik(m, data, fid, p[k], q_rest, q)
    return out


def _law_torques(m, fid, x: np.ndarray, u: np.ndarray, q_rest: np.ndarray,
                 omega: float = OMEGA) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau, q, qd), each (N, nv), of law 10 in task space (docs/arms.md): q the frame on x's
    positions nearest q_rest, qd = J+ xdot, qdd = J+ (u - Jdot qd) + (I - J+ J) z with
    z = -sqrt(2) omega qd - omega^2 (q - q_rest) (the default null-space gains),
    tau = rnea(q, qd, qdd) (the UR5's URDF has no damping or friction)."""
    assert not np.any(m.damping) and not np.any(m.friction)
    data = m.createData()
    q = _ik_path(m, fid, x[:, :, 0], q_rest)
    tau, qd = np.empty_like(q), np.empty_like(q)
    world = pin.LOCAL_WORLD_ALIGNED
    for k in range(len(q)):
        J = np.asarray(pin.computeFrameJacobian(m, data, q[k], fid, world))[:3]
        Jp = np.linalg.pinv(J)
        qd[k] = Jp @ x[k, :, 1]
        pin.computeJointJacobiansTimeVariation(m, data, q[k], qd[k])
        dJ = np.asarray(pin.getFrameJacobianTimeVariation(m, data, fid, world))[:3]
        z = -math.sqrt(2.0) * omega * qd[k] - omega**2 * (q[k] - q_rest)
        qdd = Jp @ (u[k] - dJ @ qd[k]) + (np.eye(m.nv) - Jp @ J) @ z
        tau[k] = pin.rnea(m, data, q[k], qd[k], qdd)
    return tau, q, qd


def _ur5_job(tmp: Path, name: str, speed: float, Q: float = 1.0e4, urdf: str | None = None
             ) -> Path:
    text = EXAMPLE.read_text().replace("speed = 0.2 ", f"speed = {speed!r} ")
    text = text.replace("Q = 1.0e4", f"Q = {Q!r}").replace('name = "ur5_3d"', f'name = "{name}"')
    if urdf is not None:
        text = text.replace('robot = "ur5"', f'urdf = "{urdf}"\nframe = "tool0"')
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def fast(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """examples/ur5_3d.toml at 1 m/s: its tables, `generate`'s output, and this file's own
    evaluation of the predicted run and of the raw reference."""
    arm = ur5_arm()
    tmp = tmp_path_factory.mktemp("fast")
    job = _ur5_job(tmp, "fast", 1.0)
    gen = _lqtrack("generate", job, "-o", tmp / "t")
    assert gen.returncode == 0, gen.stderr
    tables = read_tables(tmp / "t" / "fast-lq.lqt")
    m, fid = arm.model, arm.frame_id
    r = tables.r[:, :, 0]
    q_rest = _ik(m, m.createData(), fid, r[0], Q0, Q0.copy())  # the start pose
    x, u = _closed_loop(tables)
    tau, q, qd = _law_torques(m, fid, x[:ROWS], u[:ROWS], q_rest)
    return {"arm": arm, "tmp": tmp, "job": job, "stdout": gen.stdout, "tables": tables,
            "r": r, "q_ref": _ik_path(m, fid, r, Q0), "q_rest": q_rest, "tau": tau, "q": q,
            "qd": qd}


def test_the_predicted_run_decides_not_the_reference_corners(fast):
    """At 1 m/s the reference's own joint path (its inverse kinematics differenced on the grid)
    asks more than the UR5's effort of a joint within a sample of a corner or the start, where
    the velocity steps in one sample; the predicted run (which rounds the step) asks at most a
    third of any joint's effort and speed limit: `check` accepts the job."""
    arm, r = fast["arm"], fast["r"]
    m = arm.model
    effort, velocity = np.asarray(m.effortLimit), np.asarray(m.velocityLimit)
    assert np.linalg.norm(np.diff(r, axis=0), axis=1).max() == pytest.approx(0.01, rel=1e-6)
    q_ref = fast["q_ref"][:ROWS]
    qd_ref = np.gradient(q_ref, 0.01, axis=0)
    qdd_ref = np.gradient(qd_ref, 0.01, axis=0)
    data = m.createData()
    tau_ref = np.array([pin.rnea(m, data, *s) for s in zip(q_ref, qd_ref, qdd_ref, strict=True)])
    over = np.abs(tau_ref) / effort
    k, j = np.unravel_index(int(np.argmax(over)), over.shape)
    steps = np.flatnonzero(np.linalg.norm(np.diff(r[:ROWS], 2, axis=0), axis=1) > 1e-9) + 1
    assert over[k, j] > 1.0 and np.abs(steps - k).min() <= 1, (over[k, j], k, steps)
    assert (np.abs(fast["tau"]) / effort).max() < 1.0 / 3.0
    assert (np.abs(fast["qd"]) / velocity).max() < 1.0 / 3.0
    res = _lqtrack("check", fast["job"])
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert res.stdout.startswith("fast/lq: OK;"), res.stdout


def test_a_designed_job_that_keeps_its_timing_is_judged_on_its_predicted_run(fast):
    """The 1 m/s job with a [design] of a 50 mm tolerance: the design needs no slowing, so the
    designed job (`lqtrack design`'s TOML) has no [time_scaling] and the same reference, whose
    own joint path asks more than an effort (the test above); `check` accepts it."""
    import tomllib

    from lqtrack.design.search import design
    from lqtrack.design.toml_out import designed_toml
    from lqtrack.run.pipeline import load_job

    tmp = fast["tmp"]
    text = fast["job"].read_text().replace("Q = 1.0e4\n", "").replace(
        "[[run]]", "[design]\ntolerance = 0.05\n\n[[run]]")
    path = tmp / "kept.toml"
    path.write_text(text)
    d = design(load_job(path, design=False), confirm=False)
    assert not d.windows and d.cycle == pytest.approx(d.cycle0, rel=1e-12)
    out = designed_toml(d, text)
    raw = tomllib.loads(out)
    assert "time_scaling" not in raw and "design" not in raw
    assert raw["reference"] == tomllib.loads(fast["job"].read_text())["reference"]
    (tmp / "kept.designed.toml").write_text(out)
    res = _lqtrack("check", tmp / "kept.designed.toml")
    assert res.returncode == 0 and res.stderr == "", res.stderr


def test_generate_prints_each_joints_predicted_peak_torque(fast):
    """`generate` prints per joint the peak |tau| of the predicted run, its time and the URDF's
    effort: the test's own rnea of the predicted joint motion to 1e-9 relative."""
    arm, tau = fast["arm"], fast["tau"]
    lines = re.findall(r"^    joint (\w+): peak torque (\S+) N m at t = (\S+) s \((\S+) % of the "
                       r"URDF's effort (\S+) N m\), peak speed (\S+) rad/s at t = (\S+) s",
                       fast["stdout"], re.M)
    assert [g[0] for g in lines] == arm.joint_names, fast["stdout"]
    assert "peak |u|" not in fast["stdout"]
    for j, (_name, value, t, pct, limit, speed, _ts) in enumerate(lines):
        k = int(np.argmax(np.abs(tau[:, j])))
        assert float(value) == pytest.approx(abs(tau[k, j]), rel=1e-9)
        assert float(t) == pytest.approx(k * 0.01, abs=5e-4 + 1e-12)
        assert float(limit) == pytest.approx(arm.model.effortLimit[j], rel=1e-12)
        assert float(pct) == pytest.approx(100 * abs(tau[k, j]) / float(limit), abs=0.05 + 1e-9)
        assert float(speed) == pytest.approx(np.abs(fast["qd"][:, j]).max(), rel=5e-4)


def test_a_predicted_run_beyond_an_effort_is_refused_naming_joint_and_time(fast):
    """With q = 1e8 (omega = 100 rad/s) the predicted run's corners ask more than a wrist's
    28 N m: one line naming the joint and the time of the largest share of its effort, as the
    test's own rnea finds them on the predicted run of the tables made anyway."""
    arm, tmp = fast["arm"], fast["tmp"]
    job = _ur5_job(tmp, "stiff", 1.0, Q=1.0e8)
    lines = _refusal("check", job)
    assert len(lines) == 1, lines
    line = lines[0]
    got = re.fullmatch(r"lqtrack check: error: (\S+): run 'lq': the predicted run asks torque "
                       r"(\S+) N m of joint (\w+) at t = (\S+) s, beyond the URDF's effort (\S+) "
                       r"N m: slow the reference \(or \[design\]\) or raise the limit", line)
    assert got and got.group(1) == str(job), line
    made = _lqtrack("generate", job, "-o", tmp / "stiff", "--allow-saturation")
    assert made.returncode == 0, made.stderr
    tables = read_tables(tmp / "stiff" / "stiff-lq.lqt")
    x, u = _closed_loop(tables)
    tau, _q, _qd = _law_torques(arm.model, arm.frame_id, x[:ROWS], u[:ROWS], fast["q_rest"], 100.0)
    share = np.abs(tau) / np.asarray(arm.model.effortLimit)
    k, j = np.unravel_index(int(np.argmax(share)), share.shape)
    assert share[k, j] > 1.0
    assert got.group(3) == arm.joint_names[j]
    assert float(got.group(4)) == pytest.approx(k * 0.01, abs=5e-4 + 1e-12)
    assert float(got.group(2)) == pytest.approx(tau[k, j], rel=5e-4)
    assert float(got.group(5)) == arm.model.effortLimit[j]


def test_an_ik_failure_on_the_predicted_path_names_the_job_once(fast):
    """The UR5's URDF with one joint's limit put between the reference's own inverse
    kinematics (which stays inside it) and the predicted path's (whose rounding of the
    corners leaves it): `check` refuses in one line naming the job's path once, the run, the
    joint and the first sample the predicted path passes the limit."""
    from lqtrack.model.urdf import robot_urdf

    arm, tmp = fast["arm"], fast["tmp"]
    q_ref, q = fast["q_ref"], fast["q"]
    sides = [(q[:, j].max() - q_ref[:, j].max(), j, "upper") for j in range(arm.nv)]
    sides += [(q_ref[:, j].min() - q[:, j].min(), j, "lower") for j in range(arm.nv)]
    gap, j, side = max(sides)
    assert gap > 1e-4, sides
    ends = (q_ref[:, j].max(), q[:, j].max()) if side == "upper" else (q_ref[:, j].min(),
                                                                      q[:, j].min())
    limit = float(0.5 * sum(ends))
    name = arm.joint_names[j]
    text = robot_urdf("ur5").read_text()
    at = text.index(f'<joint name="{name}"')
    head, limit_tag = text[:at], re.search(r"<limit [^>]*/>", text[at:])
    tag = re.sub(rf'{side}="[^"]*"', f'{side}="{limit!r}"', limit_tag.group(0))
    (tmp / "ur5_cut.urdf").write_text(head + text[at:at + limit_tag.start()] + tag
                                      + text[at + limit_tag.end():])
    job = _ur5_job(tmp, "cut", 1.0, urdf="ur5_cut.urdf")
    lines = _refusal("check", job)
    assert len(lines) == 1 and lines[0].count(str(job)) == 1, lines
    line = lines[0]
    past = q[:, j] > limit if side == "upper" else q[:, j] < limit
    k = int(np.argmax(past))
    got = re.fullmatch(rf"lqtrack check: error: {re.escape(str(job))}: run 'lq': the predicted "
                       rf"path: at t = (\S+) s \(sample (\d+)\) joint {name} = (\S+) beyond its "
                       rf"{side} limit (\S+) \(URDF\)", line)
    assert got, line
    assert int(got.group(2)) == k and float(got.group(1)) == pytest.approx(k * 0.01, rel=1e-5)
    assert float(got.group(4)) == pytest.approx(limit, rel=1e-5)


LIFT = """<robot name="lift">
  <link name="base"/>
  <link name="carriage">
    <inertial><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="lift" type="prismatic">
    <parent link="base"/><child link="carriage"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="{effort}" velocity="{velocity}"/>
  </joint>
  <link name="boom">
    <inertial><origin xyz="0.25 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <joint name="turn" type="revolute">
    <parent link="carriage"/><child link="boom"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1000" velocity="100"/>
  </joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed">
    <parent link="boom"/><child link="tip"/><origin xyz="0.5 0 0"/>
  </joint>
</robot>
"""


def _lift_job(tmp: Path, name: str, effort: float, velocity: float, design: str = "") -> Path:
    """A vertical prismatic joint (3 kg on it) under a revolute one about the vertical: joint
    space, 0.2 m up and 0.5 rad round."""
    (tmp / f"{name}.urdf").write_text(LIFT.format(effort=effort, velocity=velocity))
    path = tmp / f"{name}.toml"
    path.write_text(f"""[job]
name = "{name}"
T = 0.01
duration = 2.0

[plant]
kind = "urdf"
urdf = "{name}.urdf"
frame = "tip"

[hardware]
sub_rate = 1000.0
quantization = 0.0

[reference]
kind = "polyline"
waypoints = [[0.0, 0.0], [0.2, 0.5]]
speed = 0.5
t_start = 0.5
t_end = 3.0

[weights]
Q = 1.0e4
P = 1.0
S = 0.0
{design}
[[run]]
name = "lq"
law = "computed_torque"
method = "discrete"
horizon = "infinite"
""")
    return path


def test_a_prismatic_joint_is_reported_in_newtons_and_metres_per_second(tmp_path):
    """`check`, `generate` and `design` name a prismatic joint's force in N and its speed in
    m/s, a revolute joint's torque in N m and speed in rad/s; the values are the test's own
    rnea (q, qd = x, qdd = u on the closed loop simulated here), with limits or without."""
    job = _lift_job(tmp_path, "lift", effort=100.0, velocity=1.0)
    gen = _lqtrack("generate", job, "-o", tmp_path / "t")
    assert gen.returncode == 0, gen.stderr
    x, u = _closed_loop(read_tables(tmp_path / "t" / "lift-lq.lqt"))
    model = pin.buildModelFromUrdf(str(tmp_path / "lift.urdf"))
    data = model.createData()
    n = 200  # duration 2 s
    tau = np.array([pin.rnea(model, data, x[k, :, 0], x[k, :, 1], u[k]) for k in range(n)])
    peak = np.abs(tau).max(axis=0)
    speed = np.abs(x[:n, :, 1]).max(axis=0)
    lift = re.search(r"^    joint lift: peak force (\S+) N at t = \S+ s \(\S+ % of the URDF's "
                     r"effort 100 N\), peak speed (\S+) m/s at t = \S+ s \(\S+ % of the "
                     r"URDF's velocity 1 m/s\)$", gen.stdout, re.M)
    turn = re.search(r"^    joint turn: peak torque (\S+) N m at t = \S+ s \(\S+ % of the "
                     r"URDF's effort 1000 N m\), peak speed (\S+) rad/s at t = \S+ s "
                     r"\(\S+ % of the URDF's velocity 100 rad/s\)$", gen.stdout, re.M)
    assert lift and turn, gen.stdout
    for j, got in enumerate((lift, turn)):
        assert float(got.group(1)) == pytest.approx(peak[j], rel=1e-9)
        assert float(got.group(2)) == pytest.approx(speed[j], rel=5e-4)
    ok = _lqtrack("check", job)
    assert ok.returncode == 0, ok.stderr
    assert re.search(rf"peak force {peak[0]:.4g} N at t = \S+ s on joint lift \(\S+ % of the "
                     rf"URDF's effort\); peak speed {speed[0]:.4g} m/s at t = \S+ s on joint "
                     rf"lift ", ok.stdout), ok.stdout
    # a URDF without limits (0: none): the same peaks, evaluated by the report itself
    free = _lift_job(tmp_path, "free", effort=0.0, velocity=0.0)
    gen = _lqtrack("generate", free, "-o", tmp_path / "f")
    assert gen.returncode == 0, gen.stderr
    got = re.search(r"^    joint lift: peak force (\S+) N at t = \S+ s \(no limit\), peak speed "
                    r"\S+ m/s at t = \S+ s \(no limit\)$", gen.stdout, re.M)
    assert got and float(got.group(1)) == pytest.approx(peak[0], rel=1e-9), gen.stdout
    # limits between the weight the lift holds (3 kg g) and the peak force, and at half the
    # peak speed: both refused, each in its unit
    slow = _lift_job(tmp_path, "slow", effort=0.5 * (peak[0] + 3.0 * 9.81),
                     velocity=0.5 * speed[0])
    lines = _refusal("check", slow)
    assert len(lines) == 2, lines
    assert re.search(rf"run 'lq': the predicted run asks force -?{peak[0]:.4g} N of joint lift "
                     rf"at t = \S+ s, beyond the URDF's effort \S+ N: ", lines[0]), lines
    assert re.search(rf"run 'lq': the predicted run asks speed -?{speed[0]:.4g} m/s of joint "
                     rf"lift at t = \S+ s, beyond the URDF's velocity \S+ m/s: ", lines[1]), lines
    # and the design's refusal of the same limits with timing = "keep"
    keep = _lift_job(tmp_path, "keep", effort=0.5 * (peak[0] + 3.0 * 9.81),
                     velocity=0.5 * speed[0],
                     design='\n[design]\ntolerance = 0.005\ntiming = "keep"\n')
    lines = _refusal("design", keep, "-o", tmp_path / "d")
    assert len(lines) == 2, lines
    assert re.search(r"the URDF's effort = \S+ N \(held to .* the predicted \|tau\| is \S+ N on "
                     r"joint lift ", lines[0]), lines
    assert re.search(r"the URDF's velocity = \S+ m/s \(held to .* the predicted \|qd\| is \S+ "
                     r"m/s on joint lift ", lines[1]), lines
