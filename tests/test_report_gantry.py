"""`lqtrack report` end to end on the shipped XY gantry (examples/gantry.toml, a timed CSV
path) on the compiled controller: the contour error in metrics.json against an independent
point-to-segment distance to the CSV's points, the figures of a multi-axis run, the poles
against an independent realisation of the loop, a log read without its job, and report.html
rendered in headless Chromium."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from scipy import signal

from lqtrack.cli import main
from lqtrack.job.jobs import load_job
from lqtrack.run.pipeline import run

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Point-to-segment distance by the perpendicular foot (else the nearer end)."""
    d = b - a
    L = math.hypot(*d)
    u = d / L
    along = float((p - a) @ u)
    if along <= 0.0:
        return math.dist(p, a)
    if along >= L:
        return math.dist(p, b)
    return abs(float((p - a) @ np.array([-u[1], u[0]])))


def csv_points() -> np.ndarray:
    rows = [r for r in csv.reader((EXAMPLES / "gantry.csv").read_text().splitlines())
            if r and not r[0].startswith("#") and r[0] != "t"]
    return np.array([[float(c) for c in r] for r in rows])


def path_dist(p: np.ndarray, P: np.ndarray) -> float:
    return min(seg_dist(p, P[i], P[i + 1]) for i in range(len(P) - 1)
               if math.dist(P[i], P[i + 1]) > 0)


def cli(*args: str) -> tuple[int, str]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(list(args))
    return code, buf.getvalue()


def read_log_columns(path: Path) -> dict[str, np.ndarray]:
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    names = lines[0].split(",")
    data = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
    return {n: data[:, i] for i, n in enumerate(names)}


@pytest.fixture(scope="module")
def gantry(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str]:
    out = tmp_path_factory.mktemp("gantry")
    job = load_job(EXAMPLES / "gantry.toml")
    run(job, out)
    code, text = cli("report", *sorted(str(p) for p in out.glob("gantry-*.log.csv")),
                     "-o", str(out / "rep"))
    assert code == 0
    return out, json.loads((out / "rep" / "metrics.json").read_text()), text


def test_contour_error_against_point_to_segment_on_the_csv_path(gantry) -> None:
    out, doc, text = gantry
    P = csv_points()[:, 1:]
    # the corners: CSV vertices where the direction turns by more than 10 degrees
    want_corners = []
    for i in range(1, len(P) - 1):
        d1, d2 = P[i] - P[i - 1], P[i + 1] - P[i]
        if np.linalg.norm(d1) == 0 or np.linalg.norm(d2) == 0:
            continue
        turn = math.degrees(math.acos(np.clip(d1 @ d2 / np.linalg.norm(d1) /
                                              np.linalg.norm(d2), -1, 1)))
        if turn > 10.0:
            want_corners.append((P[i], turn))
    assert len(want_corners) == 4
    for name in ("p", "p_velff", "lq_full"):
        m = doc["runs"][f"gantry/{name}"]
        log = read_log_columns(out / f"gantry-{name}.log.csv")
        y = np.column_stack([log["ytrue0"], log["ytrue1"]])[: m["samples"]]
        d = np.array([path_dist(p, P) for p in y])
        assert m["max_contour_error"] == pytest.approx(d.max(), abs=1e-12)
        ce = m["contour_error"]
        assert ce["rms"] == pytest.approx(math.sqrt(np.mean(d ** 2)), rel=1e-9)
        assert len(ce["corners"]) == len(want_corners)
        for c, (pt, turn) in zip(ce["corners"], want_corners, strict=True):
            np.testing.assert_allclose(c["point"], pt, atol=1e-15)
            assert c["turn"] == pytest.approx(turn, abs=1e-9)
            # the corner's deviation is a sample's distance to the path, at least that of
            # every sample within 10 mm of the corner point
            k = int(np.argmin(np.abs(log["t"][: len(y)] - c["t"])))
            assert c["deviation"] == pytest.approx(d[k], abs=1e-12)
            near = np.linalg.norm(y - pt, axis=1) < 0.01
            assert near.any() and c["deviation"] >= d[near].max() - 1e-15
        assert m["max_corner_contour"] == max(c["deviation"] for c in ce["corners"])
    # the terminal table shows them, in mm
    row = next(ln for ln in text.splitlines() if ln.startswith("gantry/p "))
    assert f"{doc['runs']['gantry/p']['max_contour_error'] * 1e3:.3f}" in row.split()
    assert "contour max" in text and "corner contour" in text
    line = next(ln for ln in text.splitlines()
                if ln.startswith("gantry/p: contour deviation per corner [mm]: "))
    devs = doc["runs"]["gantry/p"]["contour_error"]["corners"]
    assert line.endswith(", ".join(f"{i + 1} ({c['turn']:.0f}°) {c['deviation'] * 1e3:.3f}"
                                   for i, c in enumerate(devs)))


def png_size(path: Path) -> tuple[int, int]:
    img = matplotlib.image.imread(path)
    return img.shape[1], img.shape[0]


def test_every_multi_axis_run_has_xy_axes_and_control_figures(gantry) -> None:
    out, doc, _ = gantry
    rep = out / "rep"
    for name in ("p", "p_velff", "lq_full"):
        figs = doc["runs"][f"gantry/{name}"]["figures"]
        assert figs == [f"gantry-{name}-xy.png", f"gantry-{name}-axes.png",
                        f"gantry-{name}-u.png"]
        for f in figs:
            w, h = png_size(rep / f)
            assert w > 600 and h > 300
    assert doc["figures"] == ["gantry-compare-xy.png"]
    img = matplotlib.image.imread(rep / "gantry-compare-xy.png")
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_poles_and_bandwidth_of_the_p_loop_against_an_independent_realisation(gantry) -> None:
    _, doc, _ = gantry
    m = doc["runs"]["gantry/p"]
    job = load_job(EXAMPLES / "gantry.toml")
    T = job.T
    omega, zeta, K = (job.plant[k] for k in ("omega_h", "zeta", "K"))
    Kp = job.servo["bandwidth"] / K
    # y/v = K omega^2 / (s (s^2 + 2 zeta omega s + omega^2)) in companion form
    A = np.array([[0, 1, 0], [0, 0, 1], [0, -omega ** 2, -2 * zeta * omega]], float)
    B = np.array([[0], [0], [K * omega ** 2]], float)
    C = np.array([[1.0, 0, 0]])
    Ad, Bd, Cd, _, _ = signal.cont2discrete((A, B, C, np.zeros((1, 1))), T, method="zoh")
    Phi = Ad - Kp * Bd @ Cd
    want = sorted(np.linalg.eigvals(Phi), key=lambda q: (abs(q), q.imag))
    (lp,) = m["law_info"]["loops"]
    got = [complex(*p["z"]) for p in lp["poles"]]
    np.testing.assert_allclose(got, want, atol=1e-9)
    num, den = signal.ss2tf(Phi, Kp * Bd, Cd, np.zeros((1, 1)))
    num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-15, 0.0, num[0]), "f")
    wgrid = np.linspace(1e-3, math.pi / T, 200001)
    _, H = signal.dfreqresp(signal.dlti(num, den, dt=T), w=wgrid * T)
    mag = np.abs(H.ravel())
    wb = wgrid[int(np.argmax(mag < mag[0] / math.sqrt(2)))]
    assert m["bandwidth_hz"] * 2 * math.pi == pytest.approx(wb, abs=2 * (wgrid[1] - wgrid[0]))
    assert m["law_info"]["parameters"]["Kp"] == pytest.approx(Kp)
    assert doc["runs"]["gantry/lq_full"]["predicted"]["source"].startswith("optimal")
    assert doc["runs"]["gantry/p"]["predicted"]["source"] == "model closed by the law"


def test_a_log_without_its_job_gives_what_needs_no_job(gantry, tmp_path) -> None:
    out, _, _ = gantry
    raw = tmp_path / "board.log.csv"
    shutil.copyfile(out / "gantry-p.log.csv", raw)  # as lqtrack-controller wrote it
    code, text = cli("report", str(raw), "-o", str(tmp_path / "rep"))
    assert code == 0
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())["runs"]["board"]
    log = read_log_columns(raw)
    r = np.column_stack([log["r0"], log["r1"]])
    y = np.column_stack([log["ytrue0"], log["ytrue1"]])
    e = np.linalg.norm(r - y, axis=1)
    assert m["rms_error"] == pytest.approx(math.sqrt(np.mean(e ** 2)), rel=1e-12)
    assert m["max_error"] == pytest.approx(e.max(), rel=1e-12)
    # contour error against the polyline through the logged reference samples
    keep = np.concatenate([[True], np.linalg.norm(np.diff(r, axis=0), axis=1) > 0])
    d = np.array([path_dist(p, r[keep]) for p in y[::7]])
    ce = m["contour_error"]
    assert ce["max"] >= d.max() - 1e-15
    assert m["job"] is None and m["law"] is None
    said = [ln for ln in text.splitlines() if ln.startswith("board: measured from the log")]
    assert len(said) == 1 and "not measured: ramp errors" in said[0]
    assert "the law and its gain are in the job" in said[0]
    assert {x["metrics"] for x in m["missing"]} >= {"closed-loop poles and bandwidth",
                                                    "predicted y* and its errors"}
    assert (tmp_path / "rep" / "report.html").is_file()


def test_a_non_finite_value_in_a_log_cuts_the_metrics_there(gantry, tmp_path) -> None:
    # a diverged plant's truth: the rows before it are measured, metrics.json stays strict JSON
    out, _, _ = gantry
    lines = (out / "gantry-p.log.csv").read_text().splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("tick,"))
    col = lines[head].split(",").index("ytrue1")
    cut = 150
    cells = lines[head + 1 + cut].split(",")
    cells[col] = "nan"
    lines[head + 1 + cut] = ",".join(cells)
    raw = tmp_path / "board.log.csv"
    raw.write_text("\n".join(lines) + "\n")
    code, text = cli("report", str(raw), "-o", str(tmp_path / "rep"), "--no-html")
    assert code == 0
    doc = json.loads((tmp_path / "rep" / "metrics.json").read_text(),
                     parse_constant=lambda c: pytest.fail(f"metrics.json holds {c}"))
    m = doc["runs"]["board"]
    assert m["samples"] == cut
    assert f"line {head + 2 + cut}: column ytrue1 is nan" in m["non_finite"]
    log = read_log_columns(out / "gantry-p.log.csv")
    e = np.hypot(log["r0"][:cut] - log["ytrue0"][:cut], log["r1"][:cut] - log["ytrue1"][:cut])
    assert m["max_error"] == pytest.approx(e.max(), rel=1e-12)
    assert "board: the log has a non-finite value" in text


def _chromium() -> str:
    """Debian's chromium, installed here where missing (as .ci/run does)."""
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    if os.geteuid() == 0 and shutil.which("apt-get"):
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True, timeout=900)
        subprocess.run(["apt-get", "install", "-y", "-q", "chromium"], env=env,
                       capture_output=True, timeout=1800)
        found = shutil.which("chromium")
        if found:
            return found
    pytest.skip("Debian's chromium is not installed and could not be installed with apt-get")


_PROBE = """<script>
window.addEventListener('load', function () {
  var out = [];
  for (var im of document.images) out.push(im.complete + ':' + im.naturalWidth);
  var p = document.createElement('pre'); p.id = 'lqtrack-probe';
  p.textContent = 'IMAGES ' + out.join(' ') + ' END';
  document.body.appendChild(p);
});
</script>"""


def test_report_html_renders_in_headless_chromium(gantry, tmp_path) -> None:
    out, doc, _ = gantry
    page = out / "rep" / "report.html"
    text = page.read_text()
    assert "<script" not in text and "http://" not in text and "https://" not in text
    for name in ("gantry/p", "gantry/lq_full", "gantry/p_velff"):
        assert f'id="{name}"' in text
    assert "Closed-loop poles and bandwidth" in text and "Contour deviation per corner" in text
    assert "kind = &quot;csv&quot;" in text  # the job text
    exe = _chromium()
    # a copy with a probe script beside the original: it records what each image loaded
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("</body>", _PROBE + "</body>"))
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
             "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([exe, *flags, "--virtual-time-budget=20000", "--dump-dom",
                          probe.as_uri()], capture_output=True, text=True, timeout=300).stdout
    found = re.search(r'<pre id="lqtrack-probe">IMAGES (.*?) END</pre>', dom)
    assert found, dom[-2000:]
    images = found.group(1).split()
    n_figs = len(doc["figures"]) + sum(len(m["figures"]) for m in doc["runs"].values())
    assert len(images) == n_figs
    assert all(s.startswith("true:") and int(s.split(":")[1]) > 100 for s in images), images
    shot = tmp_path / "shot.png"
    subprocess.run([exe, *flags, f"--screenshot={shot}", "--window-size=1280,1600",
                    page.as_uri()], capture_output=True, timeout=300)
    img = matplotlib.image.imread(shot)[..., :3]
    assert img.shape[0] == 1600 and img.shape[1] == 1280
    assert img.std() > 0.05 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # not blank
