"""`lqtrack demo ur5`, second half: the tables the emulator ran, run once more through
`lqtrack-controller --io` against `lqtrack plant-mujoco --urdf` (MuJoCo's own model of the same
URDF), measured like the first run, compared with it (docs/arms.md, "`lqtrack demo ur5`
against MuJoCo"). Writes mujoco/ (the logs, MuJoCo's states, metrics.json), <job>-<run>-plants.png,
plants.json and README.md."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lqtrack import files
from lqtrack.job.jobs import Job

# MuJoCo's defaults for a model without <option> (a URDF has none): its semi-implicit Euler at
# 2 ms, five steps per 10 ms tick. The emulator integrates with RK4 at its sub_rate.
INTEGRATOR, TIMESTEP = "Euler", 0.002
SUBDIR = "mujoco"


def mujoco_missing() -> str | None:
    """Why the MuJoCo run cannot happen here (one line), or None."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return ("MuJoCo run left out: the mujoco package is not installed (pip install mujoco, "
                "or the [arms] extra)")
    return None


def _model_file(job: Job) -> Path:
    if job.plant["urdf"] is not None:
        return job.path.parent / job.plant["urdf"]
    from lqtrack.model.urdf import robot_urdf

    return robot_urdf(job.plant["robot"])


def _labels(job: Job) -> tuple[str, str]:
    rate = job.hardware["sub_rate"]
    return (f"built-in emulator (RK4, {1e3 / rate:g} ms)",
            f"MuJoCo ({INTEGRATOR}, {TIMESTEP * 1e3:g} ms)")


def against_mujoco(job: Job, logs: Mapping[str, Path], doc: Mapping[str, Any],
                   out: Path) -> dict[str, Any]:
    """Every run of `job` (run name -> the emulator's log in `out`, measured in `doc`) against
    MuJoCo; returns per run both contour errors, the largest frame difference, its first-order
    bound and the link counters, and writes the files of the module doc."""
    from lqtrack.job.urdf_job import arm_of, task_rows
    from lqtrack.plant.mujoco_session import run_against_mujoco
    from lqtrack.report import plants
    from lqtrack.report.summary import report
    from lqtrack.run.pipeline import build_reference
    from lqtrack.run.runner import read_log
    from lqtrack.tables import read_tables

    arm = arm_of(job)
    model = ["--urdf", str(_model_file(job))]
    options = ["--integrator", INTEGRATOR, "--timestep", f"{TIMESTEP:g}"]
    mdir = out / SUBDIR
    mdir.mkdir(exist_ok=True)
    there, states, links = {}, {}, {}
    for name, log in logs.items():
        stem = log.name.removesuffix(".log.csv")
        there[name] = mdir / log.name
        states[name] = mdir / f"{stem}.state.csv"
        side = log.with_name(f"{stem}.run.json")  # `lqtrack report` finds the job through it
        files.write_bytes(mdir / side.name, side.read_bytes(), "run side file")
        links[name] = run_against_mujoco(
            out / f"{stem}.lqt", out / f"{stem}.plant.toml", there[name], model=model,
            frame=arm.frame, duration=job.duration, state_log=states[name], options=options)
    mj_doc = report(list(there.values()), mdir, figures=False, html=False)
    reference = build_reference(job)
    emu_label, mj_label = _labels(job)
    result: dict[str, Any] = {"integrator": INTEGRATOR, "timestep": TIMESTEP,
                              "model": model[1], "frame": arm.frame, "runs": {}}
    for name, log in logs.items():
        key = f"{job.name}/{name}"
        stem = log.name.removesuffix(".log.csv")
        emu, mj = doc["runs"][key], mj_doc["runs"][key]
        emu_log, mj_log = read_log(log), read_log(there[name])
        tables = read_tables(out / f"{stem}.lqt")
        rows = task_rows(job, reference.J) or tuple(range(arm.nv))
        bound = (plants.euler_bound(plants.read_state_log(states[name]), tables.urdf_model,
                                    rows, tables.G[0, 0, 0], TIMESTEP)
                 if tables.G.shape[0] == 1 else None)  # time-invariant gains only
        figure = plants.plants_figure(job, reference, {emu_label: emu_log, mj_label: mj_log},
                                      out, f"{stem}-plants.png",
                                      None if bound is None else bound["bound"])
        result["runs"][name] = {
            "emulator": _contour(emu), "mujoco": _contour(mj),
            "frame_difference_max": plants.frame_difference(emu_log, mj_log, reference.J),
            "first_order_bound": bound, "link": links[name], "figure": figure.name,
            "mujoco_metrics": mj}
    result["urdf_friction"] = _friction(tables.urdf_model)
    result["mujoco_model"] = _model_facts(Path(model[1]))
    files.write_text(out / "plants.json", json.dumps(result, indent=1, allow_nan=False) + "\n",
                     "plant comparison")
    files.write_text(out / "README.md", readme(job, doc, result), "demo summary")
    return result


def _contour(m: Mapping[str, Any]) -> dict[str, float]:
    ce = m["contour_error"]
    return {"max": ce["max"], "rms": ce["rms"],
            "line_interior_max": m.get("contour_line_interior_max"),
            "arc_interior_max": m.get("contour_arc_interior_max")}


def _model_facts(urdf: Path) -> dict[str, Any]:
    """What MuJoCo's model of the URDF adds to the rigid bodies: joint damping, friction loss
    and armature (largest over the joints), and the number of geoms that could touch."""
    from lqtrack.plant.mujoco_plant import load_model

    m = load_model(urdf=urdf)
    return {"damping": float(max(m.dof_damping, default=0.0)),
            "frictionloss": float(max(m.dof_frictionloss, default=0.0)),
            "armature": float(max(m.dof_armature, default=0.0)), "geoms": int(m.ngeom)}


def _friction(urdf_model: Any) -> bool:
    """Whether any joint of the exported model has URDF damping or friction (per joint 33
    values after a header of 20, damping and friction at 27, 28: docs/arms.md)."""
    nv = int(urdf_model[1])
    return any(urdf_model[20 + 33 * i + k] != 0.0 for i in range(nv) for k in (27, 28))


def table_rows(doc: Mapping[str, Any], result: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The demo's metrics rows: each run on the emulator, then on MuJoCo (its run named so)."""
    rows = list(doc["runs"].values())
    for m in list(rows):
        mine = result["runs"].get(m["run"])
        if mine is not None:
            rows.append({**mine["mujoco_metrics"],
                         "run": f"{m['run']} on MuJoCo ({result['integrator']}, "
                                f"{result['timestep'] * 1e3:g} ms)"})
    return rows


def summary_lines(result: Mapping[str, Any]) -> list[str]:
    """Per run: both contour errors, the frames' difference against its bound, the link."""
    lines = []
    for name, r in result["runs"].items():
        e, m, b = r["emulator"], r["mujoco"], r["first_order_bound"]
        c = r["link"]["controller"]
        lines.append(
            f"{name}: contour error max / rms, emulator {e['max'] * 1e3:.4f} / "
            f"{e['rms'] * 1e3:.4f} mm, MuJoCo {m['max'] * 1e3:.4f} / {m['rms'] * 1e3:.4f} mm; "
            f"the frames differ by at most {r['frame_difference_max'] * 1e3:.4f} mm"
            + ("" if b is None else
               f", {'within' if r['frame_difference_max'] <= b['bound'] else 'BEYOND'} the "
               f"first-order bound of the integrators' difference {b['bound'] * 1e3:.4f} mm "
               "(docs/arms.md)")
            + f"; {c.get('accepted', 0)} ticks over UDP, {c.get('timeouts', 0)} timeouts")
    return lines


def readme(job: Job, doc: Mapping[str, Any], result: Mapping[str, Any]) -> str:
    """README.md of the demo's folder: what ran, both runs side by side, why they differ."""
    from lqtrack.report.summary import format_table

    emu_label = _labels(job)[0]
    mm = result["mujoco_model"]
    plain = mm["damping"] == mm["frictionloss"] == mm["armature"] == 0.0 and mm["geoms"] == 0
    same = (("the URDF has no `<dynamics>` damping or friction" if not result["urdf_friction"]
             else "the URDF's `<dynamics>` damping and friction in both, each its own way")
            + (", and MuJoCo's model of it has no joint damping, friction loss or armature "
               "and no geometry, so nothing touches" if plain else
               f"; MuJoCo's model adds damping up to {mm['damping']:g}, friction loss up to "
               f"{mm['frictionloss']:g}, armature up to {mm['armature']:g} and {mm['geoms']} "
               "geoms"))
    runs = "\n".join(f"- {name}: `{r['figure']}` overlays both paths and contour errors"
                     for name, r in result["runs"].items())
    return f"""# {job.name}: one table on two plants

{job.description or job.name} ({job.path.name}).

The tables were generated once and run by the compiled controller twice: against the
{emu_label} in process, and in lockstep over UDP against MuJoCo's own model of the
same URDF:

    lqtrack plant-mujoco --plant PLANT.toml --urdf {Path(result['model']).name} \\
        --frame {result['frame']} --integrator {result['integrator']} \\
        --timestep {result['timestep']:g} --listen udp://127.0.0.1:0
    lqtrack-controller --tables TABLES.lqt --plant PLANT.toml --io udp://127.0.0.1:PORT

```
{format_table(table_rows(doc, result))}
```

{chr(10).join("- " + ln for ln in summary_lines(result))}

Why they differ (docs/arms.md, "`lqtrack demo ur5` against MuJoCo"): both plants integrate the
same rigid-body dynamics, M(q) and the bias forces agreeing to 1e-9 ({same}). What differs
is the integrator: MuJoCo's semi-implicit Euler advances the joints with the new velocity, a
velocity error of h q''/2 on the position that the §4 loop of each task axis turns into a
frame error of at most ||(s - g2) / (s^2 - g2 s - g1)||_1 max|J q''| h/2, to first order in the
step h; a contour error, a distance to a fixed path, moves by no more than the frame.

Files: the emulator's run as `lqtrack demo` writes it (tables *.lqt, PLANT.toml, logs
*.log.csv, metrics.json, figures *.png, report.html); mujoco/: the run against MuJoCo (its log,
MuJoCo's joint states *.state.csv, metrics.json); plants.json: the numbers above.
{runs}
"""
