"""`lqtrack generate` prints what each run is predicted to do, before anything runs: checked
against the closed-form ramp error (45), a hand simulation of the sampled P loop, and an
independent point-to-segment distance for the contour error."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from lqtrack import cli
from lqtrack.tables import read_tables

SAW = """
[job]
name = "s"
[plant]
kind = "single_integrator"
K = 2.0
[hardware]
output_limit = 4.0
[reference]
kind = "sawtooth"
amplitude = 1.0
velocity = 0.5
periods = 1
t_start = 0.5
[[run]]
name = "p"
law = "p"
Kp = 10.0
"""


def _generate(tmp_path: Path, text: str, capsys, *extra: str) -> str:
    job = tmp_path / "job.toml"
    job.write_text(text)
    assert cli.main(["generate", str(job), "-o", str(tmp_path / "out"), *extra]) == 0
    return capsys.readouterr().out


def _number(out: str, label: str) -> tuple[float, str]:
    m = re.search(label + r" ([-0-9.e+]+) ?([A-Za-z]*)", out)
    assert m, (label, out)
    return float(m.group(1)), m.group(2)


def _loop(r: np.ndarray) -> np.ndarray:
    """The sampled P loop x+ = x + T K u, u = Kp (r - x), from rest on r0, by hand."""
    x = np.empty(len(r))
    x[0] = r[0]
    for i in range(len(r) - 1):
        x[i + 1] = x[i] + 0.01 * 2.0 * 10.0 * (r[i] - x[i])
    return x


def test_p_loop_ramp_error_and_peak_u(tmp_path, capsys):
    out = _generate(tmp_path, SAW, capsys)
    assert "predicted (model closed by the law)" in out
    # (45): the P servo's steady ramp error is v / (K Kp), 0.5 / 20 = 25 mrad
    ramp, unit = _number(out, "ramp error")
    assert unit.startswith("mrad") and abs(ramp - 25.0) < 0.01
    # peak |u|: the sampled loop x+ = x + T K u, u = Kp (r - x), from rest on r0, by hand
    tab = read_tables(tmp_path / "out" / "s-p.lqt")
    r = tab.r[:, 0, 0]
    u = 10.0 * (r - _loop(r))
    peak = float(np.abs(u).max())
    got, _ = _number(out, r"peak \|u\|")
    # on a ramp the P loop settles at u = v / K = 0.25 (K x' = v); the reversal stays below it
    assert abs(got - peak) <= 5e-4 * peak and abs(got - 0.25) <= 5e-4
    t_got = float(re.search(r"peak \|u\| \S+ at t = ([0-9.]+) s", out).group(1))
    assert abs(abs(u[round(t_got / 0.01)]) - peak) < 1e-6
    assert f"output_limit = 4: {100 * peak / 4:.0f} %" in out


POLY = """
[job]
name = "g"
unit = "m"
[plant]
kind = "double_integrator"
[reference]
kind = "polyline"
waypoints = [[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]]
speed = 0.1
t_start = 0.2
t_end = 4.0
[[run]]
name = "lq"
law = "lq"
Q = 1e4
P = 1.0
"""


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    s = np.clip(((p - a) @ d) / (d @ d), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * d), axis=1)


def _check_contour(out: str, y: np.ndarray, W: np.ndarray, corners: list[int],
                   turns: list[float]) -> None:
    """The printed contour figures against point-to-segment distances computed here."""
    dist = np.min([_seg_dist(y, W[i], W[i + 1]) for i in range(len(W) - 1)], axis=0)
    got, unit = _number(out, "max contour error")
    assert unit == "mm" and abs(got - 1e3 * dist.max()) <= 5e-4 * 1e3 * dist.max()
    lines = re.findall(r"corner \d+ at \(([-0-9.e, +]+)\), turn ([0-9]+) deg: contour error "
                       r"([0-9.e+-]+) mm", out)
    assert [float(t) for _p, t, _d in lines] == turns
    for (pt, _t, _d), i in zip(lines, corners, strict=True):
        assert np.allclose([float(v) for v in pt.split(",")], W[i])
    worst, _ = _number(out, "max corner contour error")
    assert worst == max(float(d) for _p, _t, d in lines) <= got


def test_contour_error_and_corners(tmp_path, capsys):
    out = _generate(tmp_path, POLY, capsys, "--corners")
    assert "predicted (optimal trajectory y* (19))" in out
    y = read_tables(tmp_path / "out" / "g-lq.lqt").y_opt[:, :, 0]
    W = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
    _check_contour(out, y, W, [1, 2], [90.0, 90.0])


def test_contour_error_of_a_csv_path(tmp_path, capsys):
    """A CSV's points joined as a polyline; a 45-degree turn is a corner, a 2-degree one not."""
    a = np.radians(47.0)  # 2 degrees on from the 45-degree piece before it
    W = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.1],
                  [0.2 + 0.1 * np.cos(a), 0.1 + 0.1 * np.sin(a)]])
    times = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1) / 0.1)])
    rows = "".join(f"{float(tt)!r},{float(x)!r},{float(yy)!r}\n"
                   for tt, (x, yy) in zip(times, W, strict=True))
    (tmp_path / "path.csv").write_text("t,x,y\n" + rows)
    text = POLY.replace("""kind = "polyline"
waypoints = [[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]]
speed = 0.1
t_start = 0.2
t_end = 4.0""", 'kind = "csv"\npath = "path.csv"')
    assert 'path = "path.csv"' in text
    out = _generate(tmp_path, text, capsys, "--corners")
    y = read_tables(tmp_path / "out" / "g-lq.lqt").y_opt[:, :, 0]
    _check_contour(out, y, W, [1], [45.0])
