"""`lqtrack export FILE (--csv DIR | --npz FILE) [--format F]`: a table file or a run log in
formats other tools read (docs/table-format.md, "Export"; the writers are lqtrack.export)."""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import files
from lqtrack.commands import output_dir
from lqtrack.errors import InputError
from lqtrack.export import columns, joint_trajectory
from lqtrack.tables import ARRAY_SECTIONS, Tables, read_tables

FORMATS = ("sections", "trajectory", "joint_trajectory")


def _sections(t: Tables) -> dict[str, np.ndarray]:
    out = {name: getattr(t, name) for name in ARRAY_SECTIONS}
    if t.has_estimator:  # laws 8, 9 (format 1.2)
        out.update(est_model=t.est_model, est_gain=t.est_gain,
                   est_period=np.array([t.est_period]))
    if t.urdf_model is not None:  # law 10 (format 1.2)
        out["urdf_model"] = t.urdf_model
    return {k: v for k, v in out.items() if v is not None and (k != "model" or v.size)}


def _write_all(out_dir: Path | None, npz: Path | None, source: str,
               texts: dict[str, Callable[[], str]], arrays: Callable[[], dict[str, Any]]
               ) -> list[Path]:
    """The CSV/JSON/YAML files `texts` (name -> text) into out_dir, or `arrays` into one .npz:
    every path checked first, all staged and renamed together (lqtrack.files), so a refusal
    leaves none of them."""
    outs = files.OutputSet([source])
    if npz is not None:
        outs.add(npz, "--npz file")
        data = arrays()
        with outs:
            outs.write_with(npz, lambda f: np.savez(f, **data), "--npz file")
        return [npz]
    assert out_dir is not None
    paths = {name: outs.add(out_dir / name, f"{name} export") for name in texts}
    with outs:
        outs.mkdir(out_dir)
        for name, text in texts.items():
            outs.write_bytes(paths[name], text().encode("utf-8"), f"{name} export")
    return list(paths.values())


def export_csv(t: Tables, out_dir: Path, source: str | None = None) -> list[Path]:
    """One CSV per section (named columns, lqtrack.export.columns) and provenance.json."""
    src = source or ""
    texts: dict[str, Callable[[], str]] = {
        f"{name}.csv": (lambda name=name, a=a: columns.section_csv(t, name, a, src))
        for name, a in _sections(t).items()}
    texts["provenance.json"] = lambda: json.dumps(t.provenance, indent=2, sort_keys=True,
                                                  ensure_ascii=False) + "\n"
    return _write_all(out_dir, None, src, texts, dict)


def export_npz(t: Tables, path: Path, source: str | None = None) -> None:
    """Every section, t, T, t0, law and provenance (JSON text) in one .npz, atomically."""
    def arrays() -> dict[str, Any]:
        out: dict[str, Any] = dict(_sections(t))
        out.update(t=t.t, T=np.float64(t.T), t0=np.float64(t.t0), law=np.str_(t.law),
                   provenance=np.str_(json.dumps(t.provenance, sort_keys=True)))
        return out
    _write_all(None, path, source or "", {}, arrays)


def _trajectory(t: Tables, source: str, out_dir: Path | None, npz: Path | None) -> list[Path]:
    if t.x_opt is None:
        raise InputError(f"{source}: tables of law {t.law} hold no predicted trajectory "
                         "(x_opt, y_opt, u_opt): --format trajectory needs tables of an LQ law")
    return _write_all(out_dir, npz, source,
                      {"trajectory.csv": lambda: columns.trajectory_csv(t, source)},
                      lambda: {"t": t.t, "r": t.r, "x_opt": t.x_opt, "y_opt": t.y_opt,
                               "u_opt": t.u_opt})


def _joint_trajectory(t: Tables, source: str, out_dir: Path | None, npz: Path | None,
                      names: list[str] | None) -> list[Path]:
    try:
        jt = joint_trajectory.from_tables(t, names)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    return _write_all(
        out_dir, npz, source,
        {"joint_trajectory.csv": lambda: joint_trajectory.to_csv(jt, source),
         "joint_trajectory.yaml": lambda: joint_trajectory.to_yaml(jt, source)},
        lambda: {"joint_names": np.array(jt.joint_names),
                 "time_from_start_ns": jt.nanoseconds, "positions": jt.positions,
                 "velocities": jt.velocities, "accelerations": jt.accelerations})


def _log(path: str, out_dir: Path | None, npz: Path | None) -> list[Path]:
    from lqtrack.run.runner import read_log

    log = read_log(path)
    return _write_all(out_dir, npz, path,
                      {"log.csv": lambda: columns.log_csv(log, path, log.truncated)},
                      lambda: dict(log))


def is_log(path: str) -> bool:
    """A run log is a `.csv` file (the controller writes LOG.csv); anything else is read as a
    table file, whose reader names what is wrong with it."""
    return path.lower().endswith(".csv")


def run(args: argparse.Namespace) -> int:
    if args.npz and os.path.isdir(args.npz):
        raise InputError(f"{args.npz}: --npz names a directory, expected a file name")
    if args.npz and os.path.exists(args.npz) and os.path.samefile(args.npz, args.file):
        raise InputError(f"{args.npz}: --npz names the same file as the one read, "
                         f"{args.file}; expected another file name")
    log = is_log(args.file)
    if log and args.format not in (None, "sections"):
        raise InputError(f"{args.file}: --format {args.format} needs a table file (.lqt) with "
                         "the predicted trajectory; a run log exports as it is (no --format)")
    names = None
    if args.joint_names is not None:
        if args.format != "joint_trajectory":
            raise InputError("--joint-names: only with --format joint_trajectory")
        names = [n.strip() for n in args.joint_names.split(",")]
    csv_dir = output_dir(args.csv, "--csv") if args.csv else None
    npz = Path(args.npz) if args.npz else None
    if npz is not None:  # checked before the input is read
        files.OutputSet([args.file]).add(npz, "--npz file")
    if log:
        written = _log(args.file, csv_dir, npz)
    else:
        t = read_tables(args.file)
        fmt = args.format or "sections"
        if fmt == "trajectory":
            written = _trajectory(t, args.file, csv_dir, npz)
        elif fmt == "joint_trajectory":
            written = _joint_trajectory(t, args.file, csv_dir, npz, names)
        elif csv_dir is not None:
            written = export_csv(t, csv_dir, args.file)
        else:
            assert npz is not None
            export_npz(t, npz, args.file)
            written = [npz]
    for p in written:
        print(p)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export", help="export a table file or a run log to CSV, YAML or .npz",
        description="Validate a table file (or read a run log, FILE ending in .csv) and write "
        "it in formats other tools read: CSV with named columns and a '#' comment saying what "
        "they hold, or one .npz. --format trajectory: the predicted optimal trajectory (19); "
        "--format joint_trajectory: y* as a ros2 trajectory_msgs/JointTrajectory (CSV and "
        "YAML). docs/table-format.md, \"Export\".")
    p.add_argument("file", metavar="FILE", help="table file (.lqt), or a run log (LOG.csv)")
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--csv", metavar="DIR", help="directory for the CSV (and YAML) files")
    group.add_argument("--npz", metavar="FILE", help="output .npz file")
    p.add_argument("--format", choices=FORMATS, default=None,
                   help="what of a table file to export: sections (default: every section, "
                   "one CSV each, and provenance.json), trajectory (t, r, y*, u*, x* in one "
                   "CSV), joint_trajectory (joint_trajectory.csv and .yaml)")
    p.add_argument("--joint-names", metavar="A,B,...",
                   help="joint names of --format joint_trajectory (default joint0, joint1, ...)")
    p.set_defaults(func=run)
