"""job.toml -> tables -> compiled controller -> log: the steps behind `lqtrack generate` and
`lqtrack run` (and the demo). File names in an output directory: `<job>-<run>.lqt` (tables),
`<job>-<run>.plant.toml`, `<job>-<run>.log.csv` and its side file `<job>-<run>.run.json`, which
names the job file, its hash and the run, so that `lqtrack report` can rebuild the reference.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import files
from lqtrack.errors import EXIT_FAULT, InputError, RuntimeFault, SolverError, with_context
from lqtrack.job import jobs
from lqtrack.job.jobs import Job, RunSpec, check_made_for
from lqtrack.model import references
from lqtrack.table_stream import TableSource, from_tables, materialise, write_source
from lqtrack.tables import Tables, read_tables, write_tables
from lqtrack.tables import replace as replace_tables


def load_job(path: str | os.PathLike[str], *, design: bool = True) -> Job:
    """jobs.load_job, after lqtrack.files has checked the job file and its reference CSV: a
    regular file each, within its size bound (a FIFO, a device or a huge file is refused at
    once instead of read). A job with [design] comes back designed (lqtrack.design), unless
    `design` is False."""
    p = Path(path)
    raw = files.read_input(p, "job file", files.MAX_JOB_BYTES)
    csv = _csv_named_in(raw, p)
    if csv is not None and os.path.lexists(csv):  # a missing CSV: jobs.py names the key
        try:
            files.check_input(csv, "reference CSV", files.MAX_CSV_BYTES)
        except InputError as exc:
            raise InputError(f"{p}: reference.path: {exc}") from None
    job = jobs.load_job(p)
    if design and job.design is not None:  # generate = design + tables, for every command
        from lqtrack.design.search import designed_job

        job = designed_job(job)
    return job


def _csv_named_in(raw: bytes, path: Path) -> Path | None:
    """The reference CSV a job's bytes name, if they parse (else jobs.py refuses them)."""
    try:
        ref = tomllib.loads(raw.decode("utf-8-sig")).get("reference")
    except (ValueError, RecursionError):  # TOMLDecodeError, bad UTF-8, a 5000-digit integer
        return None
    if not (isinstance(ref, dict) and ref.get("kind") == "csv"
            and isinstance(ref.get("path"), str)):
        return None
    csv = Path(ref["path"])
    return csv if csv.is_absolute() else path.parent / csv


def job_inputs(job: Job) -> list[Path]:
    """The files a job reads: the job file, its reference CSV and its URDF."""
    urdf = job.plant.get("urdf") if job.plant["kind"] == "urdf" else None
    return [job.path, *([job.csv_path()] if job.csv_path() is not None else []),
            *([job.path.parent / urdf] if urdf is not None else [])]


def reference_as_given(job: Job) -> references.Reference:
    """The job's [reference] as written, before any [time_scaling]; errors unwrapped."""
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
        if job.time_scaling:  # slowed in windows (lqtrack.design), the geometry kept
            from lqtrack.design.reference import apply_time_scaling

            return apply_time_scaling(job, reference_as_given(job))
        return reference_as_given(job)
    except InputError as exc:
        if job.reference["kind"] == "csv":  # from_csv names the CSV file and line itself
            raise
        raise with_context(exc, str(job.path), "[reference]") from None


def run_names(job: Job, only: Sequence[str] | None) -> list[RunSpec]:
    if not only:
        return list(job.runs)
    return [job.run(n) for n in only]


def stem(job: Job, run: RunSpec) -> str:
    """`<job>-<run>`, the start of every output file name of a run; a name that is not safe in
    a file name (a newline, '/', too long) is refused at its key in the job."""
    files.check_name(job.name, f"{job.path}: job.name", "-reference.png")
    i = job.runs.index(run) if run in job.runs else 0
    files.check_name(f"{job.name}-{run.name}", f"{job.path}: run[{i}].name", ".plant.toml")
    return f"{job.name}-{run.name}"


def source_for(job: Job, run: RunSpec, reference: references.Reference) -> TableSource:
    """The run's tables as a TableSource (made block by block when written)."""
    from lqtrack.job.plant_config import plant_model
    from lqtrack.solution.laws import build_tables, stream_tables

    model = plant_model(job, run, axes=reference.J)
    if job.constrained is not None and job.constrained["run"] == run.name:  # law 7, whole
        from lqtrack.solution.constrained import constrained_tables

        return replace_tables(constrained_tables(job, run, reference)[0], plant_model=model)
    if run.estimator is not None:  # laws 8, 9: made whole
        return replace_tables(build_tables(job, run, reference), plant_model=model)
    return stream_tables(job, run, reference).replace(plant_model=model)


def tables_for(job: Job, run: RunSpec, reference: references.Reference,
               preview: float | None = None) -> Tables:
    """The run's tables, whole; preview (a kernel tolerance): its preview table instead."""
    if preview is not None:
        from lqtrack.job.plant_config import plant_model

        if job.constrained is not None and job.constrained["run"] == run.name:
            raise InputError(f"{job.path}: run {run.name!r}: its [constrained] tables run about "
                             "x_opt and u_opt per sample, which a preview table has not; "
                             "generate it without --preview")
        from lqtrack.solution.laws import build_preview_tables

        return replace_tables(build_preview_tables(job, run, reference, preview),
                              plant_model=plant_model(job, run, axes=reference.J))
    src = source_for(job, run, reference)
    return src if isinstance(src, Tables) else materialise(src, job.chunk_samples)


def generate(job: Job, out: Path, only: Sequence[str] | None = None,
             dtype: str = "float64", prebuilt: dict[str, Any] | None = None,
             watches: dict[str, Any] | None = None, allow_saturation: bool = False,
             preview: float | None = None, compact: bool = False
             ) -> tuple[dict[str, Path], list[str]]:
    """Write one table file per run into directory `out`; returns (run name -> path, the
    saturation warnings).

    Every output path is checked, and every run set up, before the first file is written; the
    tables are staged and renamed together, so a refusal leaves no table of the others behind.
    Each table is made and written block by block ([job] chunk_samples samples at a time), so
    memory does not grow with the job's length. `prebuilt`: a TableSource (or Tables) per run
    name from lqtrack.job.feasibility.check; `watches`: its LimitWatch per run, run over the
    blocks as they are written: a refusal (without allow_saturation) raises Infeasible, and
    nothing is left behind. `preview`: write preview tables with this kernel tolerance;
    `compact`: write only what the runtime reads (lqtrack.tables.encode_tables); both are made
    whole.
    """
    from lqtrack.job.feasibility import Infeasible

    runs = run_names(job, only)
    outs = files.OutputSet(job_inputs(job))
    paths = {run.name: outs.add(out / f"{stem(job, run)}.lqt", "table file") for run in runs}
    # prebuilt sources hold the reference they were made from: a second one is built only
    # for a run without one (two copies of a long reference would double the peak memory)
    reference = None
    sources = []
    for run in runs:
        given = (prebuilt or {}).get(run.name) if preview is None else None
        try:
            if given is None:
                if reference is None:
                    reference = build_reference(job)
                given = (tables_for(job, run, reference, preview) if preview is not None
                         else source_for(job, run, reference))
            if compact and isinstance(given, TableSource):
                given = materialise(given, job.chunk_samples)
            whole = isinstance(given, Tables) and (given.has_estimator or preview is not None
                                                   or compact or given.law == "constrained")
            sources.append((run, given if isinstance(given, TableSource) or whole
                            else from_tables(given)))
        except (InputError, SolverError) as exc:
            raise with_context(exc, str(job.path), f"run {run.name!r}") from None
    refusals: list[str] = []
    warnings: list[str] = []
    with outs:
        outs.mkdir(out)
        for run, src in sources:
            watch = (watches or {}).get(run.name)
            try:
                if isinstance(src, Tables):  # written whole
                    checked = (prebuilt or {}).get(run.name)
                    if watch is not None and isinstance(checked, TableSource):
                        for k0, block in checked.blocks(job.chunk_samples):  # the limits
                            watch(k0, block)
                    write_tables(paths[run.name], src, dtype,
                                 compact=compact and src.law != "preview")
                else:
                    write_source(paths[run.name], src, dtype, job.chunk_samples, on_block=watch)
            except (InputError, SolverError) as exc:
                raise with_context(exc, str(job.path), f"run {run.name!r}") from None
            if watch is not None:
                from lqtrack.job.feasibility import RunReport

                sat = watch.finish(RunReport(run.name))
                (warnings if allow_saturation else refusals).extend(sat)
        if refusals:
            raise Infeasible(refusals)
    return paths, warnings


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
        duration: float | None = None,
        on_realtime: Callable[[str, dict[str, Any] | None], None] | None = None,
        allow_saturation: bool = False, on_warning: Callable[[str], None] | None = None
        ) -> dict[str, Path]:
    """Run the compiled controller for each run of `job`; returns run name -> log path.
    With `realtime`, on_realtime(run name, the controller's timing report) follows each run.
    Without `tables_dir` the tables are generated first, after the checks of `lqtrack check`
    (lqtrack.job.feasibility; `allow_saturation` and on_warning as for `lqtrack generate`).

    Tables are read from `tables_dir` (as written by generate), or generated into `out` first.
    A run that faults (the controller's exit 3: its log shows the fault) does not stop the
    others; after the last one RuntimeFault names every faulted run.
    """
    from lqtrack.job.plant_config import plant_toml
    from lqtrack.run.runner import realtime_report, run_controller

    if duration is not None and not (math.isfinite(duration) and duration > 0.0):
        raise InputError(f"--duration {duration!r}: expected a number of seconds > 0")
    # Every input is checked before `out` is made: a refusal leaves nothing behind.
    runs = run_names(job, only)
    reference = build_reference(job)
    q0 = None
    if job.plant["kind"] == "two_link_arm":
        q0 = arm_initial_q(job, np.asarray(reference.r)[0])
    elif job.plant["kind"] == "urdf":  # the inverse kinematics of the path, refused with its time
        from lqtrack.job.urdf_job import start_pose

        q0 = start_pose(job, reference)
    from lqtrack.solution.laws import initial_state

    x0 = initial_state(job, reference)  # None for the arm
    axes = reference.J
    del reference  # the generation below builds its own: one long reference at a time
    generating = tables_dir is None
    if tables_dir is None:
        tables_dir = out
    elif not tables_dir.is_dir():
        what = "not a directory" if tables_dir.exists() else "no such directory"
        raise InputError(f"{tables_dir}: --tables: {what}, expected the tables of "
                         f"`lqtrack generate {job.path} -o {tables_dir}`")
    outs = files.OutputSet(job_inputs(job))
    for spec in runs if not generating else ():
        tab = tables_dir / f"{stem(job, spec)}.lqt"
        if not os.path.lexists(tab):
            raise InputError(f"{tab}: no table file for run {spec.name!r} "
                             f"(run `lqtrack generate {job.path} -o {tables_dir}` first)")
        check_made_for(job, spec, read_tables(tab).provenance.get("run_hash"), tab,
                       "the job was edited after `lqtrack generate`",
                       f"run `lqtrack generate {job.path} -o {tables_dir}` again")
        outs.add_inputs([tab])
    for spec in runs:  # every output of every run checked before the first run starts
        for suffix, what in ((".plant.toml", "PLANT.toml"), (".log.csv", "run log"),
                             (".run.json", "run side file")):
            outs.add(out / f"{stem(job, spec)}{suffix}", what)
    if generating:  # the run outputs were checked first; generate solves all, then writes
        from lqtrack.job.feasibility import check

        reports, warnings = check(job, runs, allow_saturation=allow_saturation,
                                  limits_later=True)
        _, sat = generate(job, out, [r.name for r in runs],
                          prebuilt={rep.run: rep.tables for rep in reports},
                          watches={rep.run: rep.watch for rep in reports},
                          allow_saturation=allow_saturation)
        for line in warnings + sat:
            if on_warning is not None:
                on_warning(line)
    out.mkdir(parents=True, exist_ok=True)
    logs = {}
    faults = []
    for spec in runs:
        tab = tables_dir / f"{stem(job, spec)}.lqt"
        sense = {"lq": "state", "lq_estimated": "estimate"}.get(spec.law, "outputs")
        plant = out / f"{stem(job, spec)}.plant.toml"
        files.write_text(plant, plant_toml(job, spec, axes=axes, sense=sense, q0=q0, x0=x0),
                         "PLANT.toml")
        log = out / f"{stem(job, spec)}.log.csv"
        fault = None
        try:
            stderr = run_controller(tab, plant, log, duration=duration or job.duration,
                                    realtime=realtime).stderr
        except RuntimeFault as exc:
            if exc.returncode != EXIT_FAULT:
                raise  # refused input, an output error or a signal: stop here
            fault = str(exc)
            faults.append(f"{spec.name}: {fault}")
            stderr = getattr(exc, "stderr", "")
        if realtime and on_realtime is not None:
            on_realtime(spec.name, realtime_report(stderr))
        meta = {"job_file": str(job.path.resolve()), "job_hash": job.hash,
                "run_hash": job.run_hash(spec), "job": job.name, "run": spec.name,
                "law": spec.law, "title": spec.title,
                "tables": str(tab.resolve()), "plant": str(plant.resolve()), "fault": fault}
        if job.truth:  # the machine the log was taken on, where it is not the tables' model
            meta["truth"] = job.truth
        files.write_text(log.with_name(f"{stem(job, spec)}.run.json"),
                         json.dumps(meta, indent=1) + "\n", "run side file")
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
        if not os.path.lexists(side):
            raise FileNotFoundError(side)
        meta = json.loads(files.read_input(side, "run side file", files.MAX_SIDE_BYTES)
                          .decode("utf-8"))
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
        job = load_job(meta["job_file"])  # this module's: the job file checked first
    if "run_hash" in meta:  # the run's own inputs: other runs added or edited do not matter
        check_made_for(job, job.run(meta["run"]), meta["run_hash"], log,
                       "the job changed since the run",
                       f"rerun it: `lqtrack run {job.path} -o {log.parent}`")
    elif job.hash != meta.get("job_hash"):  # a log from before run hashes: the whole job
        raise InputError(f"{log}: made from {meta.get('job_file')} with hash "
                         f"{str(meta.get('job_hash'))[:12]}..., but that job now hashes to "
                         f"{job.hash[:12]}... (changed since the run: rerun it)")
    return job
