"""3 task axes on a URDF arm (docs/arms.md, "A path in space"): examples/ur5_3d.toml, a 3-D
polyline of the UR5's flange with two sharp corners in no coordinate plane, through
`lqtrack run` (the compiled controller, law 10 on the frame's x, y, z) and `lqtrack report`.

The yardsticks: the tables' optimum y* and the bound 0.5 omega T max|r - y*| of the 2-axis
test (tests/urdf_support.py), and the closed form of the full-preview optimum of each axis's
double integrator, K(w) = 1 / (1 + (w / omega)^4) (tests/test_paper_arm.py): its impulse
response is k(tau) = (omega / 2) e^(-a|tau|) sin(a|tau| + pi/4), a = omega / sqrt(2), so a
ramp's optimum is the ramp plus h(|tau|) = e^(-a|tau|) cos(a|tau| + pi/4) / (2 omega), and the
optimum of a polyline at constant speed is r(t) + sum_i dv_i h(|t - t_i|) over its velocity
jumps dv_i at t_i."""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from urdf_support import ur5_arm, within_optimum_bound

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "ur5_3d.toml"
OMEGA = 10.0  # rad/s: (Q / P)^(1/4) of the example's weights


def _polyline(t: np.ndarray, ref: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The job's polyline at constant speed (at rest before t_start and after the last point):
    r (N, 3), the times of its velocity jumps, and the jumps (M, 3)."""
    W = np.array(ref["waypoints"], float)
    d = np.diff(W, axis=0)
    L = np.linalg.norm(d, axis=1)
    knots = ref["t_start"] + np.concatenate([[0.0], np.cumsum(L) / ref["speed"]])
    r = np.stack([np.interp(t, knots, W[:, j]) for j in range(3)], -1)
    v = np.vstack([np.zeros(3), d / L[:, None] * ref["speed"], np.zeros(3)])
    return r, knots, np.diff(v, axis=0)


def _optimum(t: np.ndarray, ref: dict) -> np.ndarray:
    """The closed-form full-preview optimum y*(t) of the polyline (the module doc)."""
    r, knots, dv = _polyline(t, ref)
    a = OMEGA / math.sqrt(2.0)
    tau = np.abs(t[:, None] - knots[None, :])
    h = np.exp(-a * tau) * np.cos(a * tau + math.pi / 4) / (2.0 * OMEGA)
    return r + h @ dv


def _distance(p: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Distance of the points p (N, 3) to the polyline through W."""
    best = np.full(len(p), np.inf)
    for a, b in itertools.pairwise(W):
        ab = b - a
        s = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (a + s[:, None] * ab), axis=1))
    return best


@pytest.fixture(scope="module")
def ur5_3d(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """examples/ur5_3d.toml run and reported once; the axis labels of the path figures."""
    ur5_arm()
    import json

    from lqtrack import cli
    from lqtrack.report import plots

    out = tmp_path_factory.mktemp("ur5_3d")
    assert cli.main(["run", str(EXAMPLE), "-o", str(out / "run")]) == 0
    labels = []
    draw = plots.xy_tracked

    def recorded(path, *args, **kw):
        labels.append((Path(path).name, kw.get("axis_labels")))
        return draw(path, *args, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plots, "xy_tracked", recorded)
        assert cli.main(["report", str(out / "run" / "ur5_3d-lq.log.csv"), "-o",
                         str(out / "rep")]) == 0
    metrics = json.loads((out / "rep" / "metrics.json").read_text())["runs"]["ur5_3d/lq"]
    return {"run": out / "run", "rep": out / "rep", "m": metrics, "labels": labels,
            "job": tomllib.loads(EXAMPLE.read_text())}


def test_three_axes_are_the_frame_position_through_the_compiled_controller(ur5_3d):
    """A 3-axis reference on the 6-joint UR5 runs law 10 in task space on the frame's x, y, z
    (the table's rows 0, 1, 2 and the null-space term on the 3 free joints); the emulated
    arm's frame starts on the first waypoint (the inverse kinematics of the start pose)."""
    from lqtrack.run.runner import read_log
    from lqtrack.tables import read_tables

    t = read_tables(ur5_3d["run"] / "ur5_3d-lq.lqt")
    assert t.law == "urdf_torque" and t.J == 3
    assert list(t.model[:4]) == [1.0, 0.0, 1.0, 2.0]  # task space, rows x, y, z
    assert t.model[4] == pytest.approx(OMEGA**2) and t.model[5] == pytest.approx(
        math.sqrt(2.0) * OMEGA)
    plant = (ur5_3d["run"] / "ur5_3d-lq.plant.toml").read_text()
    assert 'kind = "urdf"' in plant and "\naxes = 3\n" in plant
    log = read_log(ur5_3d["run"] / "ur5_3d-lq.log.csv")
    start = [log[f"ytrue{j}"][0] for j in range(3)]
    np.testing.assert_allclose(start, ur5_3d["job"]["reference"]["waypoints"][0], atol=1e-6)
    assert not ur5_3d["m"]["faulted"]


def test_each_axis_stays_within_the_optimum_bound_away_from_corners(ur5_3d):
    """Away from the corners (and the start and stop), each of x, y and z follows its optimum
    within 0.5 omega T max|r_j - y*_j|, its own axis's bound; over the whole run, corners
    included, the frame within the bound of the norm over the axes (the 2-axis test's)."""
    err, tol = within_optimum_bound(ur5_3d["run"], "ur5_3d-lq")
    assert err < tol, (err, tol)
    t, e, tol_axis = within_optimum_bound(ur5_3d["run"], "ur5_3d-lq", per_axis=True)
    _, knots, _ = _polyline(t, ur5_3d["job"]["reference"])
    away = np.abs(t[:, None] - knots[None, :]).min(axis=1) > 0.1
    assert away.sum() > len(t) // 2
    worst = e[away].max(axis=0)
    assert np.all(worst < tol_axis), (worst, tol_axis)


def test_corner_contour_error_is_the_optimum_s(ur5_3d):
    """At each corner (the 90° one in the plane normal to (-0.6, -0.64, 0.48), no coordinate
    plane; then 119°) the report's 3-D contour error is the closed-form optimum's distance to
    the path there, within the bound above (the distance to a fixed path moves by no more than
    the frame does); the tables' own prediction (metrics' predicted.corner_contour) is the
    closed form's."""
    ref = ur5_3d["job"]["reference"]
    W = np.array(ref["waypoints"], float)
    d = np.diff(W, axis=0)
    normal = np.cross(d[0], d[1]) / np.linalg.norm(np.cross(d[0], d[1]))
    assert np.abs(normal).min() > 0.4  # not in a coordinate plane
    L = np.linalg.norm(d, axis=1)
    turns = [math.degrees(math.acos(d[i] @ d[i + 1] / L[i] / L[i + 1])) for i in (0, 1)]
    assert turns[0] == pytest.approx(90.0)
    _, tol = within_optimum_bound(ur5_3d["run"], "ur5_3d-lq")
    T = 0.01
    corners = ur5_3d["m"]["contour_error"]["corners"]
    assert len(corners) == 2
    for i, corner in enumerate(corners):
        tc = ref["t_start"] + L[: i + 1].sum() / ref["speed"]
        # the report's window: half-way to the neighbouring corner or end, >= 0.25 s each side
        t = np.arange(round((tc - 0.25) / T), round((tc + 0.25) / T) + 1) * T
        predicted = float(_distance(_optimum(t, ref), W).max())
        assert corner["turn"] == pytest.approx(turns[i]) and corner["t"] == pytest.approx(tc)
        np.testing.assert_allclose(corner["point"], W[i + 1], atol=1e-12)
        assert abs(corner["deviation"] - predicted) < tol, (i, corner["deviation"], predicted)
        # The tables' optimum starts at rest at t = 0, where the closed form's (an infinite
        # past) is off by |dv| h(0.5 s) = 0.12 mm; the difference decays as e^(-a t): 2e-8 m at
        # the first corner.
        assert abs(ur5_3d["m"]["predicted"]["corner_contour"][i] - predicted) < 1e-6


def test_path_figures_are_projections_labelled_x_y_z(ur5_3d):
    """The run's path is drawn as its x-y and x-z projections, the axes labelled with the
    frame's coordinates; a 2-axis job's labels are its plane's (examples/ur5.toml: x, z)."""
    from lqtrack.job.jobs import load_job
    from lqtrack.report.axes import axis_labels

    got = dict(ur5_3d["labels"])
    assert got == {"ur5_3d-lq-xy.png": ("x [m]", "y [m]"), "ur5_3d-lq-xz.png": ("x [m]", "z [m]")}
    for name in got:
        assert (ur5_3d["rep"] / name).stat().st_size > 10_000
    assert axis_labels(load_job(ROOT / "examples" / "ur5.toml")) == ["x", "z"]


def _check(tmp_path: Path, capsys, text: str) -> str:
    from lqtrack import cli

    job = tmp_path / "j.toml"
    job.write_text(text)
    assert cli.main(["check", str(job)]) == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and "Traceback" not in line, line
    return line


def test_a_plane_key_with_three_axes_exits_2(tmp_path, capsys):
    """plant.plane names a 2-axis path's plane: with 3 axes it is refused, naming the key."""
    ur5_arm()
    text = EXAMPLE.read_text().replace('robot = "ur5"', 'robot = "ur5"\nplane = "xy"')
    line = _check(tmp_path, capsys, text)
    assert re.fullmatch(r"lqtrack check: error: \S+j\.toml: plant\.plane = 'xy': a reference of "
                        r"3 axes is the frame's full position \(x, y, z\) .*", line), line


def test_another_axis_count_exits_2_listing_the_choices(tmp_path, capsys):
    """4 axes on the 6-joint UR5 are neither joint nor task space: the line lists both."""
    ur5_arm()
    text = re.sub(r"(\[0\.\d+, 0\.\d+, 0\.\d+)\]", r"\1, 0.0]", EXAMPLE.read_text())
    assert len(tomllib.loads(text)["reference"]["waypoints"][0]) == 4
    line = _check(tmp_path, capsys, text)
    assert line.endswith("j.toml: [reference]: 4 axes on a 6-joint arm, expected 6 (one per "
                         "joint) or 2 (the frame in plant.plane = 'xz') or 3 (its x, y, z)"), line


def test_an_unreachable_point_exits_2_naming_the_time(tmp_path, capsys):
    """A last leg to x = 1.3 m leaves the UR5's reach: refused at the first sample the inverse
    kinematics cannot reach, a time on that leg no later than where the path leaves the ball
    no frame position can be outside (about the shoulder, radius the sum of the link offsets
    after it: the triangle inequality), its point the reference's at that time."""
    arm = ur5_arm()
    far = [1.3, 0.147, 0.328]
    text = EXAMPLE.read_text().replace("[0.524, 0.147, 0.328]]", f"[0.524, 0.147, 0.328], {far}]")
    text = text.replace("t_end = 5.0 ", "t_end = 9.0 ")
    ref = tomllib.loads(text)["reference"]
    assert ref["waypoints"][-1] == far
    line = _check(tmp_path, capsys, text)
    m = re.fullmatch(r"lqtrack check: error: \S+j\.toml: \[reference\]: at t = ([0-9.]+) s "
                     r"\(sample (\d+)\) the path leaves the workspace: the frame 'tool0' stays "
                     r"\S+ m from \[(\S+), (\S+), (\S+)\] \(the lost direction moves mostly "
                     r"joint \w+\)", line)
    assert m, line
    t_bad, k = float(m.group(1)), int(m.group(2))
    assert t_bad == pytest.approx(k * 0.01)
    t = np.arange(0.0, 9.0, 0.01)
    r, knots, _ = _polyline(t, ref)
    np.testing.assert_allclose([float(m.group(i)) for i in (3, 4, 5)], r[k], atol=1e-6)
    pl = arm.model.jointPlacements
    centre = np.asarray(pl[1].translation)  # the shoulder, on the base's first joint axis
    reach = sum(np.linalg.norm(pl[i].translation) for i in range(2, arm.model.njoints))
    reach += np.linalg.norm(arm.model.frames[arm.frame_id].placement.translation)
    outside = np.linalg.norm(r - centre, axis=1) > reach
    assert outside.any()
    assert knots[-2] < t_bad <= t[np.argmax(outside)], (t_bad, knots[-2], t[np.argmax(outside)])
