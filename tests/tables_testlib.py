"""Helpers for the table-file tests, written from docs/table-format.md rather than from
lqtrack.tables: the header offsets, the CRC rule and a minimal file builder."""

from __future__ import annotations

import functools
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from lqtrack import _runtime
from lqtrack.errors import TableError
from lqtrack.tables import TableExpect, Tables, decode_table_file

ROOT = Path(__file__).resolve().parents[1]

# docs/table-format.md, "Layout": field -> (offset, struct format).
FIELDS: dict[str, tuple[int, str]] = {
    "magic": (0, "8s"), "version_major": (8, "<H"), "version_minor": (10, "<H"),
    "incompat_flags": (12, "<I"), "compat_flags": (16, "<I"), "dtype": (20, "<B"),
    "law": (21, "<B"), "section_count": (22, "<H"), "J": (24, "<I"), "n": (28, "<I"),
    "nf": (32, "<I"), "m": (36, "<I"), "p": (40, "<I"), "model_size": (44, "<I"),
    "N": (48, "<Q"), "Ng": (56, "<Q"), "T": (64, "<d"), "t0": (72, "<d"),
    "file_size": (80, "<Q"), "crc32": (124, "<I"),
}
MAGIC = b"\x89LQT\r\n\x1a\n"
SECTION_IDS = {"G": 1, "F": 2, "Kv": 3, "r": 4, "u_ff": 5, "h": 6, "x_opt": 7, "y_opt": 8,
               "u_opt": 9, "model": 10, "provenance": 11, "plant_model": 12,
               "kernel": 13, "preview": 14, "G_seg": 15}  # 13-15: format 1.2
LAW_CODES = {"lq_continuous": 1, "lq_discrete": 2, "p_feedback": 3, "fixed_feedback": 4,
             "computed_torque": 5, "preview": 6}


@functools.cache
def status_codes() -> dict[str, int]:
    """Name -> value of every lqtrack::Status, parsed from status.hpp."""
    text = (ROOT / "cpp" / "core" / "include" / "lqtrack" / "status.hpp").read_text()
    body = text[text.index("enum class Status"):]
    body = body[body.index("{") + 1:body.index("};")]
    codes, value = {}, -1
    for m in re.finditer(r"^\s*(k\w+)\s*(?:=\s*(\d+))?\s*,", body, re.MULTILINE):
        value = int(m.group(2)) if m.group(2) else value + 1
        codes[m.group(1)] = value
    return codes


def seal(data: bytes | bytearray) -> bytes:
    """CRC-32 (zlib) of every byte except the CRC field at 124..127, stored there."""
    out = bytearray(data)
    crc = zlib.crc32(bytes(out[128:]), zlib.crc32(bytes(out[:124])))
    struct.pack_into("<I", out, 124, crc)
    return bytes(out)


def field(data: bytes, name: str):
    off, fmt = FIELDS[name]
    return struct.unpack_from(fmt, data, off)[0]


def edit(data: bytes, name: str, value, *, reseal: bool = True) -> bytes:
    """The file with one header field changed (CRC recomputed unless reseal=False)."""
    out = bytearray(data)
    off, fmt = FIELDS[name]
    struct.pack_into(fmt, out, off, value)
    return seal(out) if reseal else bytes(out)


def directory(data: bytes) -> list[tuple[int, int, int, int]]:
    """(id, reserved, offset, length) of each directory entry."""
    return [struct.unpack_from("<IIQQ", data, 128 + 24 * i)
            for i in range(field(data, "section_count"))]


def section(data: bytes, name: str) -> tuple[int, int]:
    """(offset, length) of a section by name."""
    for sid, _res, off, length in directory(data):
        if sid == SECTION_IDS[name]:
            return off, length
    raise KeyError(name)


def edit_entry(data: bytes, index: int, *, sid=None, reserved=None, offset=None,
               length=None) -> bytes:
    out = bytearray(data)
    old = struct.unpack_from("<IIQQ", out, 128 + 24 * index)
    new = [v if v is not None else o for v, o in zip((sid, reserved, offset, length), old,
                                                      strict=True)]
    struct.pack_into("<IIQQ", out, 128 + 24 * index, *new)
    return seal(out)


def build(header: dict, sections: list[tuple[int, bytes]]) -> bytes:
    """A file assembled by the rules of docs/table-format.md: directory after the 128-byte
    header, each section at the next multiple of 64, file ending at the last section."""
    offset = -(-(128 + 24 * len(sections)) // 64) * 64
    entries = []
    for sid, blob in sections:
        entries.append((sid, offset, len(blob)))
        offset = -(-(offset + len(blob)) // 64) * 64
    size = entries[-1][1] + entries[-1][2]
    out = bytearray(size)
    values = {"magic": MAGIC, "version_major": 1, "version_minor": 0, "incompat_flags": 0,
              "compat_flags": 0, "section_count": len(sections), "file_size": size, "crc32": 0,
              **header}
    for name, value in values.items():
        o, fmt = FIELDS[name]
        struct.pack_into(fmt, out, o, value)
    for i, (sid, off, length) in enumerate(entries):
        struct.pack_into("<IIQQ", out, 128 + 24 * i, sid, 0, off, length)
        out[off:off + length] = next(b for s, b in sections if s == sid)
    return seal(out)


def make_tables(law: str = "fixed_feedback", *, N: int = 12, J: int = 2, n: int = 3,
                m: int = 1, p: int = 1, per_sample: bool = True, trajectory: bool = True,
                seed: int = 0, T: float = 0.01, t0: float = 0.0,
                provenance: dict | None = None) -> Tables:
    """Random but valid tables (values spanning many binades, signs, subnormal and -0.0)."""
    rng = np.random.default_rng(seed)
    nf = {"lq_continuous": n, "lq_discrete": n, "computed_torque": 2}.get(law, p)
    if law == "computed_torque":
        J, n, nf, m, p = 2, 2, 2, 1, 1

    def arr(*shape):
        a = rng.standard_normal(shape) * 10.0 ** rng.integers(-30, 30, shape)
        flat = a.reshape(-1)
        if flat.size > 2:
            flat[0], flat[1] = -0.0, 5e-324
        return a

    model = (np.array([0.5, 0.4, 3.0, 2.0, 0.25, 0.2, 0.06, 0.03, 9.81])
             if law == "computed_torque" else np.zeros(0))
    return Tables(
        law=law, T=T, t0=t0, G=arr(N if per_sample else 1, J, m, nf), F=arr(J, m, p),
        Kv=arr(J, m, p), r=arr(N, J, p), u_ff=arr(N, J, m), h=arr(N, J, n),
        x_opt=arr(N, J, n) if trajectory else None, y_opt=arr(N, J, p) if trajectory else None,
        u_opt=arr(N, J, m) if trajectory else None, model=model,
        provenance=provenance if provenance is not None else
        {"job_sha256": "ab" * 32, "tool": "lqtrack 0.1.0", "Q": 1e4, "P": 1.0,
         "plant": {"omega_h": 62.8, "zeta": 0.3, "K": 1.0}, "note": "Trallfa TR400 — §6"},
    )


def c_expect(expect: TableExpect | None) -> _runtime.TableExpect:
    e = expect or TableExpect()
    return _runtime.TableExpect(axes=e.axes, feedback=e.feedback, inputs=e.inputs,
                                outputs=e.outputs, period=e.period,
                                need_trajectory=e.need_trajectory)


def refused(data: bytes, status: str, expect: TableExpect | None = None) -> str:
    """The one reader refuses `data` with `status`, seen from Python (TableError with the
    status name and the file-name prefix) and from the bindings directly (TableLoadError with
    the numeric status), leaving the table empty; returns the message."""
    with pytest.raises(TableError) as py_err:
        decode_table_file(data, "t.lqt", expect)
    table = _runtime.Table()
    with pytest.raises(_runtime.TableLoadError) as c_err:
        table.load_bytes(data, c_expect(expect))
    assert not table.loaded and table.samples == 0, "a refused table must stay empty"
    assert py_err.value.status == status, str(py_err.value)
    assert c_err.value.status == status_codes()[status], str(c_err.value)
    assert str(py_err.value) == f"t.lqt: {c_err.value}"
    return str(c_err.value)


def with_provenance(raw: bytes, *, T: float = 0.01) -> bytes:
    """A small valid p_feedback file whose provenance section is exactly `raw` (assembled by
    the documented rules, so bytes the writer would never produce can be tried)."""
    t = make_tables("p_feedback", J=1, n=1, N=3, per_sample=False, trajectory=False)
    sections = [(i + 1, np.asarray(getattr(t, name), "<f8").tobytes())
                for i, name in enumerate(("G", "F", "Kv", "r", "u_ff", "h"))] + [(11, raw)]
    header = {"dtype": 1, "law": 3, "J": 1, "n": 1, "nf": 1, "m": 1, "p": 1, "model_size": 0,
              "N": 3, "Ng": 1, "T": T, "t0": 0.0}
    return build(header, sections)
