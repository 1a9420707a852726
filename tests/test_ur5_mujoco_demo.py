"""`lqtrack demo ur5` against MuJoCo (docs/arms.md, "`lqtrack demo ur5` against MuJoCo"), on
examples/ur5.toml with its run cut at 2 s (the first line, the sharp corner at 1.25 s and most
of the second line), through lqtrack.demo.arm_demo, the function the command calls:

- both runs' results are written: the emulator's log, MuJoCo's log and joint states, both
  metrics, the overlay figure, plants.json and README.md; the UDP link ran in lockstep;
- the two frames differ, and the contour errors by no more than the first-order bound of the
  integrators' difference docs/arms.md argues, computed here from MuJoCo's joint states with
  pinocchio's Jacobian and the closed-form loop of the paper's gains;
- the task-space figures label their axes with plant.plane's coordinates (x, z), read from the
  matplotlib figures themselves.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lqtrack.demo import job_path
from lqtrack.run.pipeline import load_job
from lqtrack.run.runner import read_log

mujoco = pytest.importorskip("mujoco", reason="the MuJoCo plant needs the mujoco package "
                             "(pip install mujoco, or the [arms] extra)")
pin = pytest.importorskip("pinocchio", reason="URDF arms need pinocchio (the [arms] extra)")

DURATION = 2.0


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """arm_demo on the shortened job; every figure's axis labels as matplotlib drew them."""
    from lqtrack import demo as demo_mod
    from lqtrack.report import plots

    tmp = tmp_path_factory.mktemp("ur5_mujoco")
    text = job_path("ur5").read_text()
    assert "duration = 4.0 " in text
    path = tmp / "ur5.toml"
    path.write_text(text.replace("duration = 4.0 ", f"duration = {DURATION} "))
    job = load_job(path)
    labels: dict[str, list[tuple[str, str]]] = {}
    save = plots.save

    def recording(fig, target):
        labels[Path(target).name] = [(a.get_xlabel(), a.get_ylabel()) for a in fig.axes]
        return save(fig, target)

    out = tmp / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plots, "save", recording)
        doc = demo_mod.arm_demo(job, out)
    return {"job": job, "out": out, "doc": doc, "labels": labels}


def test_both_runs_are_written_and_ran_in_lockstep(demo):
    out = demo["out"]
    for name in ("ur5-lq.log.csv", "metrics.json", "ur5-lq-plants.png", "plants.json",
                 "README.md", "mujoco/ur5-lq.log.csv", "mujoco/ur5-lq.state.csv",
                 "mujoco/metrics.json"):
        assert (out / name).is_file(), name
    here, there = read_log(out / "ur5-lq.log.csv"), read_log(out / "mujoco/ur5-lq.log.csv")
    N = round(DURATION / demo["job"].T)
    assert len(here["t"]) == len(there["t"]) == N
    assert not np.any(there["fault_code"])
    link = json.loads((out / "plants.json").read_text())["runs"]["lq"]["link"]
    c, p = link["controller"], link["plant"]
    assert (c["accepted"], c["timeouts"], c["malformed"]) == (N, 0, 0)
    assert (p["accepted"], p["malformed"], p["foreign"], p["duplicate"]) == (N + 1, 0, 0, 0)
    states = np.loadtxt(out / "mujoco/ur5-lq.state.csv", delimiter=",", skiprows=1)
    assert states.shape == (N, 13)  # t, 6 angles, 6 velocities: one sample per tick
    np.testing.assert_allclose(states[:, 0], np.arange(N) * demo["job"].T, rtol=0, atol=1e-12)


def _loop_l1(w: float) -> float:
    """||h||_1 of (s + sqrt(2) w) / (s^2 + sqrt(2) w s + w^2), the §4 loop of the paper's
    gains g1 = -w^2, g2 = -sqrt(2) w, in closed form: h(t) = e^(-a t) (cos(b t) + sin(b t))
    with a = b = w / sqrt(2), summed finely over its decay."""
    a = w / np.sqrt(2.0)
    t = np.linspace(0.0, 60.0 / a, 600001)
    h = np.exp(-a * t) * (np.cos(a * t) + np.sin(a * t))
    return float(np.trapezoid(np.abs(h), t))


def test_mujoco_within_the_first_order_bound_of_the_integrators(demo):
    """docs/arms.md: MuJoCo's semi-implicit Euler at its default step h (a URDF has no
    <option>) advances the joints as if their velocity were q' + h q''/2; the task axes' loop
    turns that velocity error into a frame error of at most ||h2||_1 max|J q''| h/2."""
    from lqtrack.job.urdf_job import arm_of

    job, out = demo["job"], demo["out"]
    defaults = mujoco.MjModel.from_xml_string("<mujoco/>").opt
    assert defaults.integrator == mujoco.mjtIntegrator.mjINT_EULER
    h = float(defaults.timestep)
    w = (job.weights["Q"] / job.weights["P"]) ** 0.25  # sqrt(-g1) of the paper's closed form
    arm = arm_of(job)
    data = arm.model.createData()
    states = np.loadtxt(out / "mujoco/ur5-lq.state.csv", delimiter=",", skiprows=1)
    q, qd = states[:, 1:7], states[:, 7:]
    qdd = np.diff(qd, axis=0) / job.T
    rows = [0, 2]  # plant.plane = "xz"
    Jq = 0.0
    for qk, ak in zip(q[:-1], qdd, strict=True):
        Jf = pin.computeFrameJacobian(arm.model, data, qk, arm.frame_id,
                                      pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        Jq = max(Jq, float(np.linalg.norm(Jf[rows] @ ak)))
    bound = _loop_l1(w) * Jq * h / 2

    here, there = read_log(out / "ur5-lq.log.csv"), read_log(out / "mujoco/ur5-lq.log.csv")
    p_here = np.stack([here["ytrue0"], here["ytrue1"]], -1)
    p_there = np.stack([there["ytrue0"], there["ytrue1"]], -1)
    diff = float(np.linalg.norm(p_here - p_there, axis=1).max())
    emu = json.loads((out / "metrics.json").read_text())["runs"]["ur5/lq"]["contour_error"]
    mj = json.loads((out / "mujoco/metrics.json").read_text())["runs"]["ur5/lq"]["contour_error"]
    print(f"\nUR5 demo, contour error max: emulator {emu['max'] * 1e3:.4f} mm, MuJoCo "
          f"{mj['max'] * 1e3:.4f} mm; frames differ by {diff * 1e3:.4f} mm, bound "
          f"{bound * 1e3:.4f} mm")
    assert 0.0 < diff <= bound  # another integrator: not the same numbers, within the bound
    assert abs(mj["max"] - emu["max"]) <= bound  # a distance to a fixed path moves no more
    # what the demo reports is what was measured here
    r = json.loads((out / "plants.json").read_text())["runs"]["lq"]
    assert r["frame_difference_max"] == pytest.approx(diff, rel=1e-12)
    assert r["mujoco"]["max"] == mj["max"] and r["emulator"]["max"] == emu["max"]
    assert r["first_order_bound"]["bound"] == pytest.approx(bound, rel=1e-3)
    assert r["first_order_bound"]["h"] == h
    readme = (out / "README.md").read_text()
    assert f"MuJoCo {mj['max'] * 1e3:.4f} / {mj['rms'] * 1e3:.4f} mm" in readme
    assert f"emulator {emu['max'] * 1e3:.4f} / {emu['rms'] * 1e3:.4f} mm" in readme


def test_task_space_figures_are_labelled_with_the_plane(demo):
    labels = demo["labels"]
    for name in ("ur5-lq-xy.png", "ur5-compare-xy.png", "ur5-lq-plants.png"):
        assert labels[name][0] == ("x [m]", "z [m]"), (name, labels[name])
    # the zooms on the corner as well
    assert labels["ur5-lq-xy.png"][1] == ("x [m]", "z [m]")
    assert labels["ur5-lq-plants.png"][1] == ("x [m]", "z [m]")
    rows = [y for _x, y in labels["ur5-lq-axes.png"][::2]]  # the left column: each axis
    assert rows == ["x [m]", "z [m]"]


def test_axis_labels_come_from_plant_plane(demo):
    from lqtrack.report.axes import axis_labels

    job = demo["job"]
    assert job.plant["plane"] == "xz"
    assert axis_labels(job, 2) == ["x", "z"]
    for plane in ("xy", "yz"):
        assert axis_labels(replace(job, plant={**job.plant, "plane": plane}), 2) == list(plane)
    arm = load_job(job_path("arm"))
    assert axis_labels(arm, 2) == ["x", "y"]


def test_a_plant_that_fails_is_one_line_naming_it(demo, tmp_path):
    from lqtrack.errors import RuntimeFault
    from lqtrack.plant.mujoco_session import run_against_mujoco

    out = demo["out"]
    with pytest.raises(RuntimeFault) as exc:
        run_against_mujoco(out / "ur5-lq.lqt", out / "ur5-lq.plant.toml", tmp_path / "x.csv",
                           model=["--urdf", str(tmp_path / "absent.urdf")], frame="tool0",
                           duration=1.0)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith("lqtrack plant-mujoco exited with status 2 before listening: ")
    assert "absent.urdf: --urdf: no such file" in msg
    assert not (tmp_path / "x.csv").exists()


def test_without_mujoco_the_demo_says_so_in_one_line(demo, monkeypatch, capsys):
    import argparse

    from lqtrack import demo_mujoco
    from lqtrack.commands import demo as command

    monkeypatch.setitem(__import__("sys").modules, "mujoco", None)  # import mujoco fails
    line = demo_mujoco.mujoco_missing()
    assert line is not None and "\n" not in line and "pip install mujoco" in line
    doc = {**demo["doc"], "mujoco": {"skipped": line}, "files": []}
    monkeypatch.setattr(command, "run_demo", lambda _e, _o: doc)
    assert command.run(argparse.Namespace(experiment="ur5", output=str(demo["out"]))) == 0
    printed = capsys.readouterr().out.splitlines()
    assert line in printed
    assert printed[0].startswith("run ") and any(p.startswith("ur5/lq ") for p in printed)
    assert not any("on MuJoCo" in p for p in printed)
