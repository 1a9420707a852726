"""`lqtrack export FILE --csv DIR | --npz FILE`: the tables in formats other tools read."""

from __future__ import annotations

import argparse
import io
import itertools
import json
import os
from pathlib import Path

import numpy as np

from lqtrack import files
from lqtrack.commands import output_dir
from lqtrack.errors import InputError
from lqtrack.tables import ARRAY_SECTIONS, Tables, read_tables

ARM_MODEL_NAMES = ("l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g")
PER_SAMPLE = ("r", "u_ff", "h", "x_opt", "y_opt", "u_opt")


def _sections(t: Tables) -> dict[str, np.ndarray]:
    out = {name: getattr(t, name) for name in ARRAY_SECTIONS}
    if t.has_estimator:  # laws 8, 9 (format 1.2)
        out.update(est_model=t.est_model, est_gain=t.est_gain,
                   est_period=np.array([t.est_period]))
    return {k: v for k, v in out.items() if v is not None and (k != "model" or v.size)}


def section_csv(t: Tables, name: str, a: np.ndarray) -> str:
    """One section as CSV: per-sample sections get columns k, t; then one column per value
    (a{axis}_{i}, or a{axis}_{row}_{col} for gains); numbers as %.17g (round-trips)."""
    per_sample = name in PER_SAMPLE or (name == "G" and t.Ng > 1)
    if name == "model":
        cols = list(ARM_MODEL_NAMES) if t.law == "computed_torque" else [
            f"m{i}" for i in range(a.size)]
        rows = a.reshape(1, -1)
    elif name == "est_period":
        cols, rows = ["est_period"], a.reshape(1, -1)
    else:
        body = a if per_sample else a[np.newaxis]
        inner = body.shape[2:]
        cols = [f"a{j}_" + "_".join(map(str, idx))
                for j in range(body.shape[1]) for idx in itertools.product(*map(range, inner))]
        rows = body.reshape(body.shape[0], -1)
    buf = io.StringIO()
    if per_sample:
        cols = ["k", "t", *cols]
        k = np.arange(rows.shape[0])
        buf.write(",".join(cols) + "\n")
        for i, row in enumerate(rows):
            vals = [str(int(k[i])), f"{t.t0 + k[i] * t.T:.17g}", *(f"{v:.17g}" for v in row)]
            buf.write(",".join(vals) + "\n")
    else:
        buf.write(",".join(cols) + "\n")
        for row in rows:
            buf.write(",".join(f"{v:.17g}" for v in row) + "\n")
    return buf.getvalue()


def export_csv(t: Tables, out_dir: Path, source: str | None = None) -> list[Path]:
    """Write one CSV per section and provenance.json into out_dir: every path checked first,
    all staged and renamed together (lqtrack.files), so a refusal leaves none of them."""
    outs = files.OutputSet([source])
    sections = _sections(t)
    paths = {name: outs.add(out_dir / f"{name}.csv", f"section {name} CSV") for name in sections}
    prov = outs.add(out_dir / "provenance.json", "provenance JSON")
    with outs:
        outs.mkdir(out_dir)
        for name, a in sections.items():
            outs.write_bytes(paths[name], section_csv(t, name, a).encode("ascii"))
        outs.write_bytes(prov, (json.dumps(t.provenance, indent=2, sort_keys=True,
                                           ensure_ascii=False) + "\n").encode("utf-8"))
    return [*paths.values(), prov]


def export_npz(t: Tables, path: Path, source: str | None = None) -> None:
    """Write every section, t, T, t0, law and provenance (JSON text) to one .npz, atomically."""
    outs = files.OutputSet([source])
    outs.add(path, "--npz file")
    arrays = dict(_sections(t))
    arrays.update(t=t.t, T=np.float64(t.T), t0=np.float64(t.t0), law=np.str_(t.law),
                  provenance=np.str_(json.dumps(t.provenance, sort_keys=True)))
    with outs:
        outs.write_with(path, lambda f: np.savez(f, **arrays), "--npz file")


def run(args: argparse.Namespace) -> int:
    if args.npz and os.path.isdir(args.npz):
        raise InputError(f"{args.npz}: --npz names a directory, expected a file name")
    if args.npz and os.path.exists(args.npz) and os.path.samefile(args.npz, args.file):
        raise InputError(f"{args.npz}: --npz names the same file as the table read, "
                         f"{args.file}; expected another file name")
    csv_dir = output_dir(args.csv, "--csv") if args.csv else None
    if args.npz:  # checked before the table is read
        files.OutputSet([args.file]).add(args.npz, "--npz file")
    t = read_tables(args.file)
    if csv_dir is not None:
        for p in export_csv(t, csv_dir, args.file):
            print(p)
    else:
        export_npz(t, Path(args.npz), args.file)
        print(args.npz)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("export", help="export a table file to CSV or .npz",
                              description="Validate a table file and write its sections as "
                              "CSV (one file per section, with a header) or as one .npz.")
    p.add_argument("file", metavar="FILE", help="table file (.lqt)")
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--csv", metavar="DIR", help="directory for one CSV per section")
    group.add_argument("--npz", metavar="FILE", help="output .npz file")
    p.set_defaults(func=run)
