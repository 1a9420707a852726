"""`lqtrack inspect FILE`: validate a table file and summarise it (docs/table-format.md)."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from typing import Any

from lqtrack.errors import TableError
from lqtrack.tables import TableFile, load_table_file


def summary(f: TableFile) -> dict[str, Any]:
    """The facts `inspect` reports, JSON-able."""
    t = f.tables
    return {
        "format": f"{f.version[0]}.{f.version[1]}",
        "dtype": f.dtype,
        "bytes": f.size,
        "crc32": f"0x{f.crc:08x}",
        "checksum_ok": True,
        "law": t.law,
        "J": t.J, "n": t.n, "nf": t.nf, "m": t.m, "p": t.p, "N": t.N, "Ng": t.Ng,
        "T": t.T,
        "rate_hz": 1.0 / t.T,
        "t0": t.t0,
        "duration": t.N * t.T,
        "trajectory": t.has_trajectory,
        # format 1.2: a compact table may keep y_opt alone; a preview table has its kernel
        "trajectory_sections": [n for n in ("x_opt", "y_opt", "u_opt")
                                if getattr(t, n) is not None],
        "preview": None if t.preview is None else {
            "kernel_rows": int(t.kernel.shape[0]), "tolerance": t.preview[0],
            "window_1e9": int(t.preview[1]), "decay": t.preview[2]},
        "model": t.model.tolist(),
        # law 10: the arm's exported model (docs/arms.md), by its joint count and SHA-256 of
        # its float64 bytes (lqtrack.model.urdf's model_hash)
        "urdf_model": None if t.urdf_model is None else {
            "joints": int(t.urdf_model[1]), "values": int(t.urdf_model.size),
            "sha256": hashlib.sha256(t.urdf_model.astype("<f8").tobytes()).hexdigest()},
        "provenance": t.provenance,
        "plant_model": t.plant_model,
        # laws 8, 9: the card period, card samples per row and the Kalman gain L (J, n, p)
        "estimator": None if not t.has_estimator else {
            "period": t.est_period, "steps": round(t.T / t.est_period),
            "gain": t.est_gain.tolist()},
    }


def _text(path: str, s: dict[str, Any]) -> str:
    gains = "per sample" if s["Ng"] > 1 else "constant"
    lines = [
        f"{path}: OK (format {s['format']}, {s['dtype']}, {s['bytes']} bytes, "
        f"CRC-32 {s['crc32']} OK)",
        f"  law         {s['law']}",
        f"  dimensions  J = {s['J']} axes, n = {s['n']} states, nf = {s['nf']} feedback, "
        f"m = {s['m']} inputs, p = {s['p']} outputs",
        f"  samples     N = {s['N']}, gains {gains}",
        f"  period      T = {s['T']:.9g} s ({s['rate_hz']:.9g} Hz)",
        f"  time        t0 = {s['t0']:.9g} s, duration N T = {s['duration']:.9g} s",
        f"  trajectory  {', '.join(s['trajectory_sections']) or 'none'}",
        *([f"  preview     {s['preview']['kernel_rows']} kernel rows (cut at "
           f"{s['preview']['tolerance']:.3g}), window {s['preview']['window_1e9']} for 1e-9"]
          if s["preview"] else []),
        f"  model       {', '.join(f'{v:.9g}' for v in s['model']) or 'none'}",
        *([f"  urdf model  {s['urdf_model']['joints']} joints, {s['urdf_model']['values']} "
           f"float64 values, SHA-256 {s['urdf_model']['sha256']}"] if s["urdf_model"] else []),
        f"  plant model {s['plant_model'] or '(none)'}",
        *([f"  estimator   card T = {s['estimator']['period']:.9g} s, "
           f"{s['estimator']['steps']} samples per row, L = "
           f"{json.dumps(s['estimator']['gain'])}"] if s["estimator"] else []),
        "  provenance",
    ]
    prov = s["provenance"]
    if not prov:
        lines.append("    (empty)")
    for key in sorted(prov):
        lines.append(f"    {key}: {json.dumps(prov[key], sort_keys=True, ensure_ascii=False)}")
    return "\n".join(lines)


def _json(path: str, s: dict[str, Any]) -> str:
    """RFC 8259 JSON: a value with no JSON form (1/T overflowing for a subnormal T) refuses the
    file with one line rather than printing Infinity."""
    for key in ("T", "rate_hz", "t0", "duration"):
        if not math.isfinite(s[key]):
            raise TableError(f"{path}: {key} = {s[key]}, which JSON cannot represent "
                             f"(T = {s['T']:.17g} s)")
    try:
        return json.dumps(s, indent=2, sort_keys=True, ensure_ascii=False, allow_nan=False)
    except ValueError as exc:
        raise TableError(f"{path}: summary is not representable as JSON: {exc}") from None


def run(args: argparse.Namespace) -> int:
    f = load_table_file(args.file)
    s = summary(f)
    print(_json(args.file, s) if args.json else _text(args.file, s))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("inspect", help="validate a table file and summarise it",
                              description="Validate a table file (every check of "
                              "docs/table-format.md) and print a summary; exit 2 with the "
                              "reason if it is refused.")
    p.add_argument("file", metavar="FILE", help="table file (.lqt)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)
