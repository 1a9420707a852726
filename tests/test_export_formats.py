"""`lqtrack export`: every format read back by an independent reader (the csv module, numpy,
PyYAML where installed) and compared with the tables and logs it came from; the joint
trajectory's derivatives against the plant model's closed form."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import lqtrack
from lqtrack import cli
from lqtrack.model import plants, references
from lqtrack.tables import from_solution, read_tables, write_tables
from tables_testlib import make_tables


def _rows(path: Path) -> tuple[list[str], list[str], list[list[str]]]:
    """(comment lines, header, rows) by the csv module; '#' lines are the comments."""
    lines = path.read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    rows = list(csv.reader(ln for ln in lines if not ln.startswith("#")))
    return comments, rows[0], rows[1:]


def _bits(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.uint64)


def test_section_columns_follow_the_documented_c_order(tmp_path, capsys):
    t = make_tables("lq_discrete", N=7, J=2, n=3, m=2, p=2, T=0.02, t0=0.1)
    path = tmp_path / "t.lqt"
    write_tables(path, t)
    assert cli.main(["export", str(path), "--csv", str(tmp_path / "csv")]) == 0
    _c, head, rows = _rows(tmp_path / "csv" / "G.csv")  # (Ng=N, J, m, nf)
    assert head[:2] == ["k", "t"]
    assert head[2:] == [f"G{j}_{i}_{f}" for j in range(2) for i in range(2) for f in range(3)]
    text = (tmp_path / "csv" / "G.csv").read_text().splitlines()
    got = np.loadtxt([ln for ln in text if not ln.startswith("#")][1:], delimiter=",",
                     ndmin=2, usecols=range(2, 14))
    # column G{j}_{i}_{f} is G[k, j, i, f]: the documented index order
    for c, name in enumerate(head[2:]):
        j, i, f = (int(x) for x in name[1:].split("_"))
        assert np.array_equal(_bits(got[:, c]), _bits(t.G[:, j, i, f])), name
    _c, head, rows = _rows(tmp_path / "csv" / "r.csv")
    assert head == ["k", "t", "r0_0", "r0_1", "r1_0", "r1_1"]
    assert np.array_equal(_bits([float(r[4]) for r in rows]), _bits(t.r[:, 1, 0]))
    assert [float(r[1]) for r in rows] == [0.1 + k * 0.02 for k in range(7)]


def _lq_tables(tmp_path: Path, method: str = "discrete"):
    """A 2-axis double-integrator LQ solution on a polyline, through the API route."""
    ref = references.polyline([[0.02, 0.0], [0.12, 0.0], [0.12, 0.08]], 0.1, 0.01, t_start=0.2,
                              dwell=0.1, t_end=3.0)
    sol = lqtrack.solve(plants.double_integrator(), ref, Q=1e4, P=1.0, method=method,
                        horizon="infinite", terminal="hold")
    path = tmp_path / "di.lqt"
    write_tables(path, from_solution(sol, ref))
    return path, read_tables(path), sol


def test_trajectory_csv_holds_the_predicted_trajectory(tmp_path, capsys):
    path, t, sol = _lq_tables(tmp_path)
    assert cli.main(["export", str(path), "--format", "trajectory",
                     "--csv", str(tmp_path / "out")]) == 0
    comments, head, rows = _rows(tmp_path / "out" / "trajectory.csv")
    assert "optimal trajectory (19)" in comments[0]
    assert head == ["t", "r0", "r1", "y_opt0", "y_opt1", "u_opt0", "u_opt1", "x_opt0_0",
                    "x_opt0_1", "x_opt1_0", "x_opt1_1"]
    cols = {h: np.array([float(r[i]) for r in rows]) for i, h in enumerate(head)}
    assert np.array_equal(_bits(cols["y_opt1"]), _bits(sol.y_opt[:, 1, 0]))
    assert np.array_equal(_bits(cols["x_opt0_1"]), _bits(sol.x_opt[:, 0, 1]))
    assert np.array_equal(_bits(cols["u_opt0"]), _bits(sol.u_opt[:, 0, 0]))
    assert np.array_equal(_bits(cols["r0"]), _bits(t.r[:, 0, 0]))
    with np.load(_npz(tmp_path, path, "trajectory")) as z:
        assert np.array_equal(_bits(z["y_opt"]), _bits(sol.y_opt))


def _npz(tmp_path: Path, path: Path, fmt: str) -> Path:
    out = tmp_path / f"{fmt}.npz"
    assert cli.main(["export", str(path), "--format", fmt, "--npz", str(out)]) == 0
    return out


def test_joint_trajectory_double_integrator_csv_and_yaml(tmp_path, capsys):
    """(3)-(4): y = x1, so y' = x2 and y'' = u -- the states and control of the tables."""
    path, t, sol = _lq_tables(tmp_path)
    assert cli.main(["export", str(path), "--format", "joint_trajectory", "--joint-names",
                     "x_axis,y_axis", "--csv", str(tmp_path / "jt")]) == 0
    _c, head, rows = _rows(tmp_path / "jt" / "joint_trajectory.csv")
    assert head == ["time_from_start.sec", "time_from_start.nanosec", "positions.x_axis",
                    "positions.y_axis", "velocities.x_axis", "velocities.y_axis",
                    "accelerations.x_axis", "accelerations.y_axis"]
    a = np.array([[float(v) for v in r] for r in rows])
    ns = np.round(np.arange(t.N) * 0.01 * 1e9)
    assert np.array_equal(a[:, 0] * 1e9 + a[:, 1], ns)
    assert np.all(a[:, 1] < 1e9)
    np.testing.assert_array_equal(a[:, 2:4], sol.y_opt[:, :, 0])
    np.testing.assert_allclose(a[:, 4:6], sol.x_opt[:, :, 1], rtol=0, atol=1e-15)
    np.testing.assert_allclose(a[:, 6:8], sol.u_opt[:, :, 0], rtol=0, atol=1e-12)

    yaml = pytest.importorskip("yaml", reason="PyYAML (optional) reads the YAML back")
    msg = yaml.safe_load((tmp_path / "jt" / "joint_trajectory.yaml").read_text())
    assert msg["joint_names"] == ["x_axis", "y_axis"]
    assert msg["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    assert len(msg["points"]) == t.N
    for k in (0, 1, 57, t.N - 1):
        pt = msg["points"][k]
        assert set(pt) == {"positions", "velocities", "accelerations", "effort",
                           "time_from_start"}
        assert all(isinstance(v, float) for v in pt["positions"] + pt["velocities"])
        assert pt["positions"] == sol.y_opt[k, :, 0].tolist()
        np.testing.assert_allclose(pt["accelerations"], sol.u_opt[k, :, 0], atol=1e-12)
        d = pt["time_from_start"]
        assert d["sec"] * 10**9 + d["nanosec"] == round(k * 0.01 * 1e9)


def test_joint_trajectory_hydraulic_derivatives_are_its_states(tmp_path, capsys):
    """(7)-(9): z = (q, q', q''): the velocities and accelerations of y* are z2 and z3."""
    from lqtrack.job.jobs import load_job
    from lqtrack.run.pipeline import build_reference, tables_for

    job_text = """
[job]
name = "h"
[plant]
kind = "hydraulic"
omega_h = 60.0
zeta = 0.3
K = 1.0
[servo]
bandwidth = 18.5
[reference]
kind = "sawtooth"
amplitude = 0.25
velocity = 0.5
periods = 1
t_start = 0.5
[[run]]
name = "full"
law = "lq_full"
"""
    jp = tmp_path / "h.toml"
    jp.write_text(job_text)
    job = load_job(jp)
    t = tables_for(job, job.runs[0], build_reference(job))
    path = tmp_path / "h.lqt"
    write_tables(path, t)
    assert cli.main(["export", str(path), "--format", "joint_trajectory", "--npz",
                     str(tmp_path / "jt.npz")]) == 0
    with np.load(tmp_path / "jt.npz") as z:
        assert z["joint_names"].tolist() == ["joint0"]
        np.testing.assert_array_equal(z["positions"][:, 0], t.x_opt[:, 0, 0])
        np.testing.assert_allclose(z["velocities"][:, 0], t.x_opt[:, 0, 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(z["accelerations"][:, 0], t.x_opt[:, 0, 2], rtol=0,
                                   atol=1e-9)


def test_joint_trajectory_needs_a_predicted_trajectory(tmp_path, capsys):
    t = make_tables("p_feedback", N=5, J=1, n=1, trajectory=False)
    path = tmp_path / "p.lqt"
    write_tables(path, t)
    rc = cli.main(["export", str(path), "--format", "joint_trajectory", "--csv",
                   str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "p.lqt" in err[0] and "predicted trajectory" in err[0]
    assert not (tmp_path / "o").exists()
    path2, _t, _s = _lq_tables(tmp_path)
    rc = cli.main(["export", str(path2), "--format", "joint_trajectory", "--joint-names", "a",
                   "--csv", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--joint-names" in err[0] and "expected 2" in err[0]


LOG = ("tick,t,fault_code,reaction,r0,y0,ytrue0,u0,uff0\n"
       "0,0,0,0,0.5,0.5,0.5,0,0\n"
       "1,0.01,0,0,0.505,0.5,0.50012,0.25,0.125\n"
       "2,0.02,303,2,0.505,0.50019999999999998,0.50031,-1.5e-07,0.125\n")


def test_log_export_csv_and_npz(tmp_path, capsys):
    log = tmp_path / "j-p.log.csv"
    log.write_text(LOG)
    assert cli.main(["export", str(log), "--csv", str(tmp_path / "o")]) == 0
    comments, head, rows = _rows(tmp_path / "o" / "log.csv")
    assert head == LOG.splitlines()[0].split(",")
    assert any("ytrue{j}: true plant output" in c for c in comments)
    want = [ln.split(",") for ln in LOG.splitlines()[1:]]
    assert [[float(v) for v in r] for r in rows] == [[float(v) for v in r] for r in want]
    assert [r[2] for r in rows] == ["0", "0", "303"]  # integer columns stay integers
    assert cli.main(["export", str(log), "--npz", str(tmp_path / "log.npz")]) == 0
    with np.load(tmp_path / "log.npz") as z:
        assert z["ytrue0"].tolist() == [0.5, 0.50012, 0.50031]
        assert z["fault_code"].tolist() == [0, 0, 303]


def test_log_has_no_trajectory_format(tmp_path, capsys):
    log = tmp_path / "j-p.log.csv"
    log.write_text(LOG)
    rc = cli.main(["export", str(log), "--format", "joint_trajectory", "--csv",
                   str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "needs a table file" in err[0]


ARM = """
[job]
name = "arm"
T = 0.01
unit = "m"
[plant]
kind = "two_link_arm"
l1 = 1.1
l2 = 1.1
m1 = 10.0
m2 = 6.0
elbow = "{elbow}"
[reference]
kind = "polyline"
waypoints = [[1.4, -0.8], [1.4, 0.2], [0.8, 0.2]]
speed = 0.5
t_start = 0.3
t_end = 5.0
[[run]]
name = "ct"
law = "computed_torque"
Q = 1e4
P = 1.0
"""


@pytest.mark.parametrize("elbow", ["positive", "negative"])
def test_joint_trajectory_of_the_arm_is_in_joint_space(tmp_path, capsys, elbow):
    """Forward kinematics of the exported q, q', q'' gives back y*, its velocity x2 and its
    acceleration u* (task space, computed torque (34)): p = f(q), p' = J q',
    p'' = J q'' + J' q'."""
    from lqtrack.job.jobs import load_job
    from lqtrack.run.pipeline import build_reference, tables_for

    jp = tmp_path / "arm.toml"
    jp.write_text(ARM.replace("{elbow}", elbow))
    job = load_job(jp)
    t = tables_for(job, job.runs[0], build_reference(job))
    path = tmp_path / "arm.lqt"
    write_tables(path, t)
    assert cli.main(["export", str(path), "--format", "joint_trajectory", "--npz",
                     str(tmp_path / "jt.npz")]) == 0
    with np.load(tmp_path / "jt.npz") as z:
        q, qd, qdd = z["positions"], z["velocities"], z["accelerations"]
    l1 = l2 = 1.1
    q1, q12 = q[:, 0], q[:, 0] + q[:, 1]
    assert np.all(np.sign(q[:, 1]) == (1 if elbow == "positive" else -1))
    p = np.stack([l1 * np.cos(q1) + l2 * np.cos(q12), l1 * np.sin(q1) + l2 * np.sin(q12)], -1)
    np.testing.assert_allclose(p, t.y_opt[:, :, 0], rtol=0, atol=1e-12)
    w1, w12 = qd[:, 0], qd[:, 0] + qd[:, 1]
    pd = np.stack([-l1 * np.sin(q1) * w1 - l2 * np.sin(q12) * w12,
                   l1 * np.cos(q1) * w1 + l2 * np.cos(q12) * w12], -1)
    np.testing.assert_allclose(pd, t.x_opt[:, :, 1], rtol=0, atol=1e-10)
    a1, a12 = qdd[:, 0], qdd[:, 0] + qdd[:, 1]
    pdd = np.stack([-l1 * (np.sin(q1) * a1 + np.cos(q1) * w1**2)
                    - l2 * (np.sin(q12) * a12 + np.cos(q12) * w12**2),
                    l1 * (np.cos(q1) * a1 - np.sin(q1) * w1**2)
                    + l2 * (np.cos(q12) * a12 - np.sin(q12) * w12**2)], -1)
    np.testing.assert_allclose(pdd, t.u_opt[:, :, 0], rtol=0, atol=1e-8)
