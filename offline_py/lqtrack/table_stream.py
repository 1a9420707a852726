"""Tables produced and written chunk by chunk: memory bounded by a chunk, not by the job.

A TableSource is the table of one run before its per-sample sections exist: the header facts,
the constant sections (F, Kv, the model, a constant G), and `blocks(chunk)`, which yields the
per-sample sections (G when it varies, r, u_ff, h, x_opt, y_opt, u_opt) for consecutive rows,
at most `chunk` rows at a time. `write_source` writes each block's rows to their offsets in the
staged file (lqtrack.files) and keeps one CRC-32 per section, combined into the file's CRC at
the end; the bytes are those encode_tables writes for the same arrays (docs/table-format.md).
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from lqtrack import files
from lqtrack.errors import InputError
from lqtrack.tables import (
    ARRAY_SECTIONS,
    CRC_OFFSET,
    HEADER_SIZE,
    PREVIEW_MINOR,
    TRAJECTORY,
    VERSION_MINOR,
    Tables,
    check_head,
    encode_section,
    pack_head,
    section_layout,
    text_sections,
    urdf_section,
)

DEFAULT_CHUNK = 1 << 16  # samples per block: a few MB per section for 8 axes of 8 states
PER_SAMPLE = ("r", "u_ff", "h", "x_opt", "y_opt", "u_opt")

Block = dict[str, np.ndarray]  # section name -> rows k0..k1-1; "k0" is not a key: see blocks


@dataclass(frozen=True)
class TableSource:
    """One run's table, its per-sample sections made on demand by blocks(chunk), which yields
    (k0, {name: rows k0..k0+L-1}) in order of k0 from 0 to N, every block holding the same
    sections ("G" only when Ng = N). G0 (1, J, m, nf) is the gain at sample 0 (the constant
    gain when Ng = 1)."""

    law: str
    T: float
    t0: float
    N: int
    J: int
    n: int
    m: int
    p: int
    Ng: int
    G0: np.ndarray
    F: np.ndarray
    Kv: np.ndarray
    trajectory: bool
    blocks: Callable[[int], Iterator[tuple[int, Block]]]
    model: np.ndarray = field(default_factory=lambda: np.zeros(0))
    provenance: dict[str, Any] = field(default_factory=dict)
    plant_model: str = ""
    urdf_model: np.ndarray | None = None  # law urdf_torque: the arm (section 22, float64)

    @property
    def nf(self) -> int:
        return int(self.G0.shape[3])

    def dims(self) -> dict[str, int]:
        return {"J": self.J, "n": self.n, "nf": self.nf, "m": self.m, "p": self.p,
                "k": int(np.size(self.model)), "N": self.N, "Ng": self.Ng}

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-row shape of each per-sample section, and the full shape of the others."""
        J = self.J
        out = {"G": (J, self.m, self.nf), "F": (J, self.m, self.p), "Kv": (J, self.m, self.p),
               "r": (J, self.p), "u_ff": (J, self.m), "h": (J, self.n)}
        if self.trajectory:
            out.update({"x_opt": (J, self.n), "y_opt": (J, self.p), "u_opt": (J, self.m)})
        return out

    def sections(self) -> list[str]:
        """The array sections this table has, in file order."""
        names = [s for s in ARRAY_SECTIONS if s in self.shapes()]
        return names + (["model"] if np.size(self.model) else [])

    def replace(self, **changes: Any) -> TableSource:
        from dataclasses import replace

        return replace(self, **changes)


def from_tables(tables: Tables) -> TableSource:
    """A source whose blocks are slices of the arrays of `tables`."""
    traj = tables.has_trajectory
    varying = tables.Ng > 1

    def blocks(chunk: int) -> Iterator[tuple[int, Block]]:
        names = [s for s in (*PER_SAMPLE[:3], *(TRAJECTORY if traj else ()))
                 if getattr(tables, s) is not None]  # law constrained has no h
        for k0 in range(0, tables.N, chunk):
            k1 = min(tables.N, k0 + chunk)
            b = {s: np.asarray(getattr(tables, s))[k0:k1] for s in names}
            if varying:
                b["G"] = np.asarray(tables.G)[k0:k1]
            yield k0, b

    return TableSource(law=tables.law, T=float(tables.T), t0=float(tables.t0), N=tables.N,
                       J=tables.J, n=tables.n, m=tables.m, p=tables.p, Ng=tables.Ng,
                       G0=np.asarray(tables.G, dtype=np.float64)[:1], F=np.asarray(tables.F),
                       Kv=np.asarray(tables.Kv), trajectory=traj, blocks=blocks,
                       model=np.asarray(tables.model, dtype=np.float64).reshape(-1),
                       provenance=tables.provenance, plant_model=tables.plant_model,
                       urdf_model=tables.urdf_model)


def materialise(src: TableSource, chunk: int = DEFAULT_CHUNK) -> Tables:
    """The whole Tables of a source (its blocks copied into full arrays)."""
    shapes = src.shapes()
    names = [s for s in PER_SAMPLE if s in shapes] + (["G"] if src.Ng > 1 else [])
    full = {s: np.empty((src.N, *shapes[s])) for s in names}
    for k0, b in src.blocks(chunk):
        for s in names:
            full[s][k0:k0 + b[s].shape[0]] = b[s]
    G = full["G"] if src.Ng > 1 else np.array(src.G0)
    return Tables(law=src.law, T=src.T, t0=src.t0, G=G, F=src.F, Kv=src.Kv, r=full["r"],
                  u_ff=full["u_ff"], h=full["h"], x_opt=full.get("x_opt"),
                  y_opt=full.get("y_opt"), u_opt=full.get("u_opt"), model=src.model,
                  provenance=src.provenance, plant_model=src.plant_model,
                  urdf_model=src.urdf_model)


# --------------------------------------------------------------------------- CRC-32 combine

_POLY = 0xEDB88320  # the reflected CRC-32 polynomial of zlib


def _gf2_times(mat: list[int], vec: int) -> int:
    out, i = 0, 0
    while vec:
        if vec & 1:
            out ^= mat[i]
        vec >>= 1
        i += 1
    return out


def _gf2_square(mat: list[int]) -> list[int]:
    return [_gf2_times(mat, c) for c in mat]


def crc32_combine(crc1: int, crc2: int, len2: int) -> int:
    """CRC-32 of A + B from crc1 = crc32(A), crc2 = crc32(B) and len(B): the CRC register is
    linear over GF(2), so crc32(A + B) = Z^len2 (crc1) ^ crc2, with Z the 32x32 matrix that
    feeds one zero byte (built from the one-bit shift, squared log2(len2) times)."""
    if len2 <= 0:
        return crc1
    bit = [_POLY] + [1 << (i - 1) for i in range(1, 32)]  # one zero bit, column i = e_i's image
    op = _gf2_square(_gf2_square(_gf2_square(bit)))  # one zero byte
    while True:
        if len2 & 1:
            crc1 = _gf2_times(op, crc1)
        len2 >>= 1
        if not len2:
            break
        op = _gf2_square(op)
    return (crc1 ^ crc2) & 0xFFFFFFFF


# --------------------------------------------------------------------------------- writing


def _checked(src: TableSource, dtype: str) -> None:
    check_head(src.law, float(src.T), float(src.t0), src.dims(), dtype)
    urdf_section(Tables(law=src.law, T=src.T, t0=src.t0, G=src.G0, F=src.F, Kv=src.Kv,
                        r=np.zeros((1, src.J, src.p)), u_ff=None, h=None,
                        urdf_model=src.urdf_model), src.dims())  # its shape, law 10 only
    for name in ("F", "Kv"):
        a = np.asarray(getattr(src, name))
        if a.shape != src.shapes()[name]:
            raise InputError(f"tables: {name} has shape {a.shape}, expected "
                             f"{src.shapes()[name]}")


def write_source(path: str | os.PathLike[str], src: TableSource, dtype: str = "float64",
                 chunk: int = DEFAULT_CHUNK,
                 on_block: Callable[[int, Block], None] | None = None) -> None:
    """Write the table of `src` to `path` (staged in the active lqtrack.files output set, or
    atomically now), block by block: memory for one block, whatever N. on_block(k0, block) sees
    every block before it is written (the feasibility check of the limits runs there; its
    exception aborts the staged file)."""
    _checked(src, dtype)
    itemsize = np.dtype(np.float64 if dtype == "float64" else np.float32).itemsize
    shapes = src.shapes()
    texts = text_sections(src.provenance, src.plant_model)
    if src.urdf_model is not None:  # id 22 after the texts: float64 bytes, whatever the dtype
        texts.append(("urdf_model", encode_section(
            "urdf_model", np.asarray(src.urdf_model, np.float64), "float64")))
    names = src.sections()
    per_sample = [s for s in names if s in PER_SAMPLE or (s == "G" and src.Ng > 1)]
    fixed = {"F": np.asarray(src.F, np.float64), "Kv": np.asarray(src.Kv, np.float64),
             "model": np.asarray(src.model, np.float64).reshape(-1)}
    if src.Ng == 1:
        fixed["G"] = np.asarray(src.G0, np.float64)

    def length(s: str) -> int:
        if s in per_sample:
            return src.N * int(np.prod(shapes[s])) * itemsize
        return fixed[s].size * itemsize

    lengths = [(s, length(s)) for s in names] + [(s, len(b)) for s, b in texts]
    entries, file_size = section_layout(lengths)
    offsets = {s: off for (s, _), (_sid, off, _ln) in zip(lengths, entries, strict=True)}
    head = pack_head(src.law, float(src.T), float(src.t0), src.dims(), dtype, entries,
                     file_size, PREVIEW_MINOR if src.urdf_model is not None
                     else VERSION_MINOR if src.plant_model else 0)
    crcs = dict.fromkeys(per_sample, 0)
    filled = dict.fromkeys(per_sample, 0)

    def write(f: IO[bytes]) -> None:
        for s in names:
            if s not in per_sample:
                f.seek(offsets[s])
                f.write(encode_section(s, fixed[s], dtype))
        for s, blob in texts:
            f.seek(offsets[s])
            f.write(blob)
        for k0, block in src.blocks(chunk):
            if on_block is not None:
                on_block(k0, block)
            for s in per_sample:
                a = block[s]
                if k0 != filled[s] or a.shape[1:] != shapes[s]:
                    raise InputError(f"tables: block of {s} at row {k0} with shape {a.shape}, "
                                     f"expected row {filled[s]} and rows of {shapes[s]}")
                blob = encode_section(s, a, dtype, k0)
                f.seek(offsets[s] + k0 * int(np.prod(shapes[s])) * itemsize)
                f.write(blob)
                crcs[s] = zlib.crc32(blob, crcs[s])
                filled[s] = k0 + a.shape[0]
        short = [s for s in per_sample if filled[s] != src.N]
        if short:
            raise InputError(f"tables: section {short[0]} has {filled[short[0]]} rows, "
                             f"expected N = {src.N}")
        crc = _file_crc(head, entries, names, texts, per_sample, crcs, fixed, dtype, file_size)
        head[CRC_OFFSET:CRC_OFFSET + 4] = crc.to_bytes(4, "little")
        f.seek(0)
        f.write(head)
        f.truncate(file_size)

    files.write_with(path, write, "table file")


def _file_crc(head: bytearray, entries, names, texts, per_sample, crcs, fixed, dtype,
              file_size: int) -> int:
    """CRC-32 of the file except its CRC field, from the head and the per-section CRCs; the
    alignment padding between sections is zeros."""
    crc = zlib.crc32(memoryview(head)[HEADER_SIZE:], zlib.crc32(memoryview(head)[:CRC_OFFSET]))
    texts_d = dict(texts)
    pos = len(head)
    for (_sid, off, length), s in zip(entries, [*names, *(t for t, _ in texts)], strict=True):
        crc = zlib.crc32(bytes(off - pos), crc)
        if s in per_sample:
            crc = crc32_combine(crc, crcs[s], length)
        else:
            blob = texts_d[s] if s in texts_d else encode_section(s, fixed[s], dtype)
            crc = zlib.crc32(blob, crc)
        pos = off + length
    assert pos == file_size
    return crc & 0xFFFFFFFF
