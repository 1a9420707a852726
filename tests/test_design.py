"""Design to a specification (issue 12): the tolerance chooses the bandwidth, the limits the
timing. Every number asserted comes from a closed form, a physical law or the compiled run's
log measured here, never from an earlier design."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lqtrack
from lqtrack.design.search import design
from lqtrack.job.jobs import load_job
from lqtrack.run.pipeline import build_reference, run
from lqtrack.run.runner import read_log

QUANTUM = 9.587379924285257e-05  # rad: the 16-bit encoder of the TR400 jobs

TR400 = """
[job]
name = "{name}"
T = 0.01
unit = "rad"
u_unit = "V"
[plant]
kind = "hydraulic"
omega_h = 80.0
zeta = 0.3
K = 0.4
[servo]
bandwidth = 18.5
[hardware]
valve_limit = {valve}
dac_limit = 10.0
dac_bits = 12
quantization = 9.587379924285257e-05
[reference]
kind = "sawtooth"
amplitude = 0.5
velocity = 0.5
periods = 2
t_start = 1.0
t_end = 10.0
[design]
tolerance = {tol}
timing = "{timing}"
[[run]]
name = "lq_full"
law = "lq_full"
method = "discrete"
"""


def tr400(tmp_path: Path, name: str = "trd", valve: float = 10.0, tol: float = 0.01,
          timing: str = "slow_where_needed") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(TR400.format(name=name, valve=valve, tol=tol, timing=timing))
    return p


def compiled(job_file: Path, out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r, y, u) of the compiled run of the job's first run, from its log."""
    from lqtrack.run.pipeline import load_job as load_designed

    job = load_designed(job_file)
    log = read_log(run(job, out, only=[job.runs[0].name])[job.runs[0].name])
    assert log["fault_code"].max() == 0  # no saturation fault, no other fault
    J = sum(1 for k in log if k[0] == "r" and k[1:].isdigit())
    cols = [np.stack([log[f"{c}{j}"] for j in range(J)], 1) for c in "ryu"]
    return cols[0], cols[1], cols[2]


def test_single_integrator_apex_is_v_over_bandwidth():
    # Under LQ with Q = Kp^2, P = 1 the single integrator's optimal output obeys
    # y'' = (K Kp)^2 (y - r); at a saw-tooth apex of slopes +-v it is
    # y = apex - v|t| - v/(K Kp) e^{-K Kp |t|}: the apex deviation is v/(K Kp). The design must
    # choose K Kp = v/tolerance. At T = 1 ms and K Kp = 25 rad/s the sampled loop differs from
    # the continuous one by O(K Kp T) = 2.5 %.
    v, tol = 0.5, 0.02
    d = lqtrack.design({
        "job": {"name": "si", "T": 0.001},
        "plant": {"kind": "single_integrator", "K": 2.0},
        "reference": {"kind": "sawtooth", "amplitude": 0.5, "velocity": v, "periods": 1,
                      "t_start": 0.5, "t_end": 5.0},
        "run": [{"name": "lq", "law": "lq_simplified", "method": "discrete"}],
    }, tolerance=tol)
    assert d.bandwidth == pytest.approx(v / tol, rel=0.025)
    assert d.deviation.max() <= tol
    assert not d.windows and d.cycle == d.cycle0


def test_tolerance_met_not_over_met_in_the_compiled_run(tmp_path):
    # TR400 saw-tooth to 10 mrad at 0.5 rad/s with the 10 V valve (the demo's case): the
    # compiled run's worst |r - y| lies in [90 %, 100 %] of the tolerance plus one encoder step.
    r, y, u = compiled(tr400(tmp_path), tmp_path / "out")
    worst = float(np.abs(r - y).max())
    assert 0.9 * 0.01 <= worst <= 0.01 + QUANTUM
    assert np.abs(u).max() <= 10.0


def test_limit_met_by_local_slowing_close_to_uniform(tmp_path):
    # valve_limit 1 V: on a long ramp at speed c v the joint needs the valve signal c v / K
    # (a physical law of the joint (7)-(9) at constant speed), so no program can hold
    # |u| <= 0.95 V (5 % margin) with ramps faster than 0.95 K: the shortest uniform slow-down
    # lasts at least 8 s * v / (0.95 K). The designed program must be within 10 % of it, and the
    # compiled run must never saturate and keep the tolerance.
    job_file = tr400(tmp_path, valve=1.0, tol=0.02)
    d = design(load_job(job_file))
    uniform = d.cycle0 * 0.5 / (0.95 * 1.0 * 0.4)
    assert d.windows and d.cycle <= 1.10 * uniform
    assert np.all(d.rate <= 1.0)  # never faster than the reference as given
    r, y, u = compiled(job_file, tmp_path / "out")
    assert np.abs(u).max() < 1.0
    assert float(np.abs(r - y).max()) <= 0.02 + QUANTUM


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "lqtrack.cli", *args], capture_output=True,
                          text=True, timeout=600)


def test_keep_refuses_the_binding_limit(tmp_path):
    out = tmp_path / "out"
    res = _cli("design", str(tr400(tmp_path, valve=1.0, tol=0.02, timing="keep")), "-o", str(out))
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "hardware.valve_limit = 1 V" in err[0] and "% over" in err[0]
    assert "Traceback" not in res.stderr and not out.exists()


def test_keep_refuses_a_tolerance_beyond_the_stability_bound(tmp_path):
    # 1 mrad at 0.5 rad/s asks the single-integrator law for K Kp = 500 rad/s, ten times the
    # P loop's bound 2 zeta omega_h = 48 rad/s
    res = _cli("generate", str(tr400(tmp_path, tol=0.001, timing="keep")), "-o",
               str(tmp_path / "out"))
    assert res.returncode == 2
    assert "design.tolerance = 0.001 rad cannot be met" in res.stderr
    assert "Traceback" not in res.stderr


def test_design_writes_the_designed_job(tmp_path):
    job_file = tr400(tmp_path, valve=1.0, tol=0.02)
    out = tmp_path / "out"
    res = _cli("design", str(job_file), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "corner 2" in res.stdout and "hardware.valve_limit axis 0" in res.stdout
    assert "cycle time" in res.stdout
    designed = load_job(out / "trd.designed.toml")
    assert designed.design is None and designed.time_scaling is not None
    # the designed file rebuilds the reference and the gain the design chose, exactly
    d = design(load_job(job_file))
    assert designed.runs[0].Kp == d.bandwidth / 0.4
    np.testing.assert_array_equal(np.asarray(build_reference(designed).r).ravel(), d.r.ravel())


def test_time_scaling_keeps_the_geometry(tmp_path):
    # a 2-axis polyline slowed in a window: every sample stays on the path (distance 0 up to
    # rounding), the path speed never exceeds the given one, and the motion takes longer
    from lqtrack.design.reference import scaled_reference
    from lqtrack.run.pipeline import reference_as_given

    p = tmp_path / "poly.toml"
    p.write_text('[job]\nname = "poly"\nT = 0.01\n[plant]\nkind = "double_integrator"\n'
                 '[reference]\nkind = "polyline"\nwaypoints = [[0, 0], [1, 0], [1, 1]]\n'
                 'speed = 0.5\nt_start = 0.5\n[[run]]\nname = "lq"\nlaw = "lq"\nQ = 1e4\n')
    job = load_job(p)
    coarse = reference_as_given(job)
    ref, tm = scaled_reference(job, coarse, [[2.0, 2.5, 0.3, 0.2]])
    r = np.asarray(ref.r)
    assert float(coarse.path_distance(r).max()) < 1e-12
    speed = np.linalg.norm(np.diff(r, axis=0), axis=1) / job.T
    assert speed.max() <= 0.5 * (1 + 1e-9)
    # t(tau) = int dtau / rho(tau): the added time by an independent quadrature
    from lqtrack.design.timescale import rate

    tau = np.linspace(1.0, 3.5, 250001)
    added = np.trapezoid(1.0 / rate(tau, [[2.0, 2.5, 0.3, 0.2]]) - 1.0, tau)
    assert tm.added == pytest.approx(added, rel=1e-6)
    assert (ref.N - coarse.N) * job.T == pytest.approx(added, abs=job.T)


@pytest.mark.parametrize("extra, expect", [
    ("[design]\ntolerance = 0.01\nspeed = 2\n", "design.speed: unknown key"),
    ("[design]\ntolerance = -1\n", "design.tolerance: expected a number > 0"),
    ("[design]\ntolerance = 0.01\ntiming = \"slow_where_neded\"\n",
     "did you mean 'slow_where_needed'"),
    ("[design]\ntolerance = 0.01\nu_max = [1, 2]\n", "design.u_max: expected one value or 1"),
    ("[design]\ntolerance = 0.01\nrun = \"lqq\"\n", "did you mean 'lq'"),
    ("[time_scaling]\nwindows = [[1, 2, 1.5, 0.1]]\n", "time_scaling.windows: expected window 0"),
])
def test_bad_design_input_is_one_line(tmp_path, extra, expect):
    p = tmp_path / "bad.toml"
    p.write_text('[job]\nname = "bad"\n[plant]\nkind = "single_integrator"\n'
                 '[reference]\nkind = "sawtooth"\namplitude = 0.1\nvelocity = 0.1\nperiods = 1\n'
                 '[[run]]\nname = "lq"\nlaw = "lq_simplified"\nKp = 5\n' + extra)
    res = _cli("design", str(p), "-o", str(tmp_path / "out"))
    assert res.returncode == 2
    assert expect in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr


def test_design_without_section_is_refused(tmp_path):
    p = tmp_path / "plain.toml"
    p.write_text('[job]\nname = "plain"\n[plant]\nkind = "single_integrator"\n'
                 '[reference]\nkind = "sawtooth"\namplitude = 0.1\nvelocity = 0.1\nperiods = 1\n'
                 '[[run]]\nname = "lq"\nlaw = "lq_simplified"\nKp = 5\n')
    res = _cli("design", str(p), "-o", str(tmp_path / "o"))
    assert res.returncode == 2 and "[design]: required section missing" in res.stderr


def test_arm_corner_zone_met_in_the_compiled_run(tmp_path):
    # The §5 path at 1 m/s to a 5 mm zone (examples/arm_design.toml): the sharp corner needs
    # more than the sampled loop's 1/(2T) = 50 rad/s at full speed, so the design slows the path
    # there; the compiled run on the emulated arm (ideal sensors) keeps the contour error,
    # measured here as the distance of the logged tip to the line-arc path, in [90 %, 100 %].
    from lqtrack.demo import job_path
    from lqtrack.model.references import line_arc_path

    job = load_job(job_path("arm_design"))
    d = design(job)
    assert d.windows and d.cycle > d.cycle0
    assert np.all(d.rate <= 1.0)
    ref = job.reference
    geometric = line_arc_path(R=ref["R"], speed=ref["speed"], T=job.T, t_start=ref["t_start"],
                              start=ref["start"], heading=np.radians(ref["heading"]),
                              first=ref["first"], corner=np.radians(ref["corner"]),
                              second=ref["second"], arc=np.radians(ref["arc"]),
                              third=ref["third"])
    log = read_log(run(d.job, tmp_path / "out", only=["lq"])["lq"])
    assert log["fault_code"].max() == 0
    worst = float(geometric.path_distance(np.stack([log["y0"], log["y1"]], 1)).max())
    assert 0.9 * 0.005 <= worst <= 0.005
