"""job.toml -> tables -> compiled controller -> log: the steps behind `lqtrack generate` and
`lqtrack run` (and the demo). File names in an output directory: `<job>-<run>.lqt` (tables),
`<job>-<run>.plant.toml`, `<job>-<run>.log.csv` and its side file `<job>-<run>.run.json`, which
names the job file, its hash and the run, so that `lqtrack report` can rebuild the reference.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import references
from .errors import InputError, RuntimeFault, SolverError
from .jobs import Job, RunSpec, load_job
from .tables import Tables, write_tables


def write_text_atomic(path: Path, text: str) -> None:
    """Write text to a temporary file beside `path`, then rename it onto `path`."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _reference(job: Job) -> references.Reference:
    ref = job.reference
    kind, T = ref["kind"], job.T
    if kind == "sawtooth":
        return references.sawtooth(ref["amplitude"], ref["velocity"], ref["periods"], T,
                                   t_start=ref["t_start"], t_end=ref["t_end"],
                                   offset=ref["offset"])
    if kind == "polyline":
        return references.polyline(ref["waypoints"], ref["speed"], T, dwell=ref["dwell"],
                                   t_start=ref["t_start"], t_end=ref["t_end"])
    if kind == "line_arc":
        if ref["arc"] == 0.0:
            raise InputError(f"{job.path}: reference.arc: expected a non-zero angle, got 0")
        return references.line_arc_path(
            R=ref["R"], speed=ref["speed"], T=T, t_start=ref["t_start"], start=ref["start"],
            heading=math.radians(ref["heading"]), first=ref["first"],
            corner=math.radians(ref["corner"]), second=ref["second"],
            arc=math.radians(ref["arc"]), third=ref["third"], t_end=ref["t_end"])
    csv = job.csv_path()
    assert csv is not None
    return references.from_csv(csv, T)


def build_reference(job: Job) -> references.Reference:
    """The job's [reference] on the controller grid t_k = k T; errors name the job file."""
    try:
        return _reference(job)
    except InputError as exc:
        if job.reference["kind"] == "csv":  # from_csv names the CSV file and line itself
            raise
        raise InputError(f"{job.path}: [reference]: {exc}") from None


def run_names(job: Job, only: Sequence[str] | None) -> list[RunSpec]:
    if not only:
        return list(job.runs)
    return [job.run(n) for n in only]


def stem(job: Job, run: RunSpec) -> str:
    return f"{job.name}-{run.name}"


def tables_for(job: Job, run: RunSpec, reference: references.Reference) -> Tables:
    from .laws import build_tables

    return build_tables(job, run, reference)


def generate(job: Job, out: Path, only: Sequence[str] | None = None,
             dtype: str = "float64", prebuilt: dict[str, Tables | None] | None = None
             ) -> dict[str, Path]:
    """Write one table file per run into directory `out`; returns run name -> path.

    Every run is solved before the first file is written, so a run that cannot be solved
    leaves no tables of the others behind. `prebuilt`: tables already solved per run name
    (by lqtrack.feasibility.check), not solved again.
    """
    reference = build_reference(job)
    built = []
    for run in run_names(job, only):
        if prebuilt and prebuilt.get(run.name) is not None:
            built.append((run, prebuilt[run.name]))
            continue
        try:
            built.append((run, tables_for(job, run, reference)))
        except (InputError, SolverError) as exc:
            raise type(exc)(f"{job.path}: run {run.name!r}: {exc}") from None
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for run, tables in built:
        path = out / f"{stem(job, run)}.lqt"
        write_tables(path, tables, dtype=dtype)
        written[run.name] = path
    return written


def arm_initial_q(job: Job, p: np.ndarray) -> tuple[float, float]:
    """Inverse kinematics of the 2-link arm for the tip at p, on the job's elbow branch."""
    l1, l2 = job.plant["l1"], job.plant["l2"]
    x, y = float(p[0]), float(p[1])
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 < c2 < 1.0:
        raise InputError(f"{job.path}: the path starts at ({x:g}, {y:g}) m, outside the reach "
                         f"of the arm (|l1 - l2| < |p| < l1 + l2)")
    q2 = math.acos(c2) * (1.0 if job.plant["elbow"] == "positive" else -1.0)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return q1, q2


def run(job: Job, out: Path, *, tables_dir: Path | None = None,
        only: Sequence[str] | None = None, realtime: bool = False,
        duration: float | None = None) -> dict[str, Path]:
    """Run the compiled controller for each run of `job`; returns run name -> log path.

    Tables are read from `tables_dir` (as written by generate), or generated into `out` first.
    A run that faults (the controller's exit 3: its log shows the fault) does not stop the
    others; after the last one RuntimeFault names every faulted run.
    """
    from .plant_config import plant_toml
    from .runner import run_controller

    if duration is not None and not (math.isfinite(duration) and duration > 0.0):
        raise InputError(f"--duration {duration!r}: expected a number of seconds > 0")
    # Every input is checked before `out` is made: a refusal leaves nothing behind.
    runs = run_names(job, only)
    reference = build_reference(job)
    q0 = None
    if job.plant["kind"] == "two_link_arm":
        q0 = arm_initial_q(job, np.asarray(reference.r)[0])
    if tables_dir is None:
        generate(job, out, [r.name for r in runs])  # solves every run before it writes
        tables_dir = out
    elif not tables_dir.is_dir():
        what = "not a directory" if tables_dir.exists() else "no such directory"
        raise InputError(f"{tables_dir}: --tables: {what}, expected the tables of "
                         f"`lqtrack generate {job.path} -o {tables_dir}`")
    for spec in runs:
        tab = tables_dir / f"{stem(job, spec)}.lqt"
        if not tab.is_file():
            raise InputError(f"{tab}: no table file for run {spec.name!r} "
                             f"(run `lqtrack generate {job.path} -o {tables_dir}` first)")
    out.mkdir(parents=True, exist_ok=True)
    logs = {}
    faults = []
    for spec in runs:
        tab = tables_dir / f"{stem(job, spec)}.lqt"
        sense = "state" if spec.law == "lq" else "outputs"
        plant = out / f"{stem(job, spec)}.plant.toml"
        write_text_atomic(plant, plant_toml(job, spec, axes=reference.J, sense=sense, q0=q0))
        log = out / f"{stem(job, spec)}.log.csv"
        fault = None
        try:
            run_controller(tab, plant, log, duration=duration or job.duration, realtime=realtime)
        except RuntimeFault as exc:
            if getattr(exc, "returncode", None) != 3:
                raise  # refused input: nothing ran
            fault = str(exc)
            faults.append(f"{spec.name}: {fault}")
        meta = {"job_file": str(job.path.resolve()), "job_hash": job.hash, "job": job.name,
                "run": spec.name, "law": spec.law, "title": spec.title,
                "tables": str(tab.resolve()), "plant": str(plant.resolve()), "fault": fault}
        write_text_atomic(log.with_name(f"{stem(job, spec)}.run.json"),
                          json.dumps(meta, indent=1) + "\n")
        logs[spec.name] = log
    if faults:
        raise RuntimeFault(f"{len(faults)} run(s) faulted, logs kept in {out}: "
                           + "; ".join(faults))
    return logs


def run_meta(log: Path, job: Job | None = None) -> dict[str, Any]:
    """The side file `lqtrack run` wrote next to `log`; without one, and given the job, the run
    is taken from the file name `<job>-<run>.log.csv`."""
    name = log.name.removesuffix(".log.csv")
    side = log.with_name(f"{name}.run.json")
    try:
        meta = json.loads(side.read_text(encoding="utf-8"))
    except FileNotFoundError:
        if job is not None and name.startswith(f"{job.name}-"):
            return {"job_file": str(job.path), "job_hash": job.hash, "job": job.name,
                    "run": name[len(job.name) + 1:]}
        raise InputError(f"{log}: no side file {side.name} (logs from `lqtrack run` have one; "
                         "otherwise name the log <job>-<run>.log.csv and give --job JOB)"
                         ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{side}: unreadable run side file: {exc}") from None
    if not isinstance(meta, dict) or not all(isinstance(meta.get(k), str)
                                             for k in ("job_file", "job_hash", "run")):
        raise InputError(f"{side}: expected a JSON object with the strings job_file, job_hash "
                         "and run (as `lqtrack run` writes it)")
    return meta


def job_for_log(log: Path, meta: dict[str, Any], job: Job | None) -> Job:
    if job is None:
        job = load_job(meta["job_file"])
    if job.hash != meta.get("job_hash"):
        raise InputError(f"{log}: made from {meta.get('job_file')} with hash "
                         f"{str(meta.get('job_hash'))[:12]}..., but that job now hashes to "
                         f"{job.hash[:12]}... (changed since the run: rerun it)")
    return job
