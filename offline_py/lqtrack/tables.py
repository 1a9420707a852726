"""The table file: the only thing that crosses from the off-line solver to the controller.

Byte layout in docs/table-format.md. The tables encode, per axis at tick k, the control law
``u_k = G_k x_k + F r_k + Kv (r_k - r_{k-1}) / T + u_ff_k``, i.e. (13) with u_ff = -P^-1 B^T h.
The writer is atomic; the reader validates in the same order and with the same messages as the
C++ reader (cpp/core/src/table.cpp), so a file refused by one is refused by the other.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import files
from .errors import InputError, TableError

MAGIC = b"\x89LQT\r\n\x1a\n"
VERSION_MAJOR = 1
VERSION_MINOR = 1  # 1.1 adds the plant_model section; a file without it is written as 1.0
KNOWN_INCOMPAT_FLAGS = 0  # format 1.0 defines no incompatible feature
HEADER_SIZE = 128
CRC_OFFSET = 124
DIR_ENTRY_SIZE = 24
MAX_SECTIONS = 32
ALIGN = 64
MAX_TABLE_BYTES = 1 << 32  # lqtrack::kMaxTableBytes

# Limits of cpp/core/include/lqtrack/types.hpp.
MAX_AXES, MAX_STATES, MAX_FEEDBACK, MAX_INPUTS, MAX_OUTPUTS = 8, 8, 8, 4, 4
MAX_MODEL = 64
MAX_JSON_DEPTH = 64  # lqtrack::kMaxJsonDepth
ARM_MODEL_PARAMS = 9  # l1, l2, m1, m2, lc1, lc2, I1, I2, g

LAWS: dict[str, int] = {
    "lq_continuous": 1,
    "lq_discrete": 2,
    "p_feedback": 3,
    "fixed_feedback": 4,
    "computed_torque": 5,
}
LAW_NAMES = {v: k for k, v in LAWS.items()}
DTYPES: dict[str, int] = {"float64": 1, "float32": 2}
DTYPE_NAMES = {v: k for k, v in DTYPES.items()}
_NP_DTYPE = {1: np.dtype("<f8"), 2: np.dtype("<f4")}

# Section ids, in the order they are written (and checked).
SECTION_IDS: dict[str, int] = {
    "G": 1, "F": 2, "Kv": 3, "r": 4, "u_ff": 5, "h": 6,
    "x_opt": 7, "y_opt": 8, "u_opt": 9, "model": 10, "provenance": 11, "plant_model": 12,
}
MAX_PLANT_MODEL = 1024  # bytes of the plant_model text
SECTION_NAMES = {v: k for k, v in SECTION_IDS.items()}
ARRAY_SECTIONS = ("G", "F", "Kv", "r", "u_ff", "h", "x_opt", "y_opt", "u_opt", "model")
TRAJECTORY = ("x_opt", "y_opt", "u_opt")

# magic, major, minor, incompat, compat, dtype, law, nsections, J, n, nf, m, p, model_size,
# N, Ng, T, t0, file_size; 36 reserved bytes; CRC at 124.
_HEADER = struct.Struct("<8sHHIIBBHIIIIII QQddQ 36x I")
_DIR = struct.Struct("<IIQQ")
assert _HEADER.size == HEADER_SIZE and _DIR.size == DIR_ENTRY_SIZE


@dataclass(frozen=True)
class Tables:
    """Controller tables for J decoupled axes, arrays laid out (sample, axis, ...).

    G (Ng, J, m, nf) is the feedback gain (14) (Ng = 1: constant), F and Kv (J, m, p) the
    reference and reference-velocity gains, r (N, J, p) the reference, u_ff (N, J, m) the
    feedforward -P^-1 B^T h of (13), h (N, J, n) the adjoint vector (17); x_opt, y_opt, u_opt the
    predicted optimal trajectory (19) (all three or none); model the controller's arm model
    (computed_torque: l1, l2, m1, m2, lc1, lc2, I1, I2, g).
    """

    law: str
    T: float
    t0: float
    G: np.ndarray
    F: np.ndarray
    Kv: np.ndarray
    r: np.ndarray
    u_ff: np.ndarray
    h: np.ndarray
    x_opt: np.ndarray | None = None
    y_opt: np.ndarray | None = None
    u_opt: np.ndarray | None = None
    model: np.ndarray = field(default_factory=lambda: np.zeros(0))
    provenance: dict[str, Any] = field(default_factory=dict)
    # The canonical description of the plant model the tables were computed for (printable
    # ASCII, docs/table-format.md); the controller compares it with its PLANT.toml.
    plant_model: str = ""

    @property
    def J(self) -> int:
        return int(np.shape(self.G)[1])

    @property
    def m(self) -> int:
        return int(np.shape(self.G)[2])

    @property
    def nf(self) -> int:
        return int(np.shape(self.G)[3])

    @property
    def n(self) -> int:
        return int(np.shape(self.h)[2])

    @property
    def p(self) -> int:
        return int(np.shape(self.r)[2])

    @property
    def N(self) -> int:
        return int(np.shape(self.r)[0])

    @property
    def Ng(self) -> int:
        return int(np.shape(self.G)[0])

    @property
    def t(self) -> np.ndarray:
        """Sample times t0 + k T from the integer index k."""
        return self.t0 + np.arange(self.N) * self.T

    @property
    def has_trajectory(self) -> bool:
        return self.y_opt is not None


@dataclass(frozen=True)
class TableExpect:
    """What the controller is configured for (lqtrack::TableExpect); 0 means not checked."""

    axes: int = 0
    feedback: int = 0
    inputs: int = 0
    outputs: int = 0
    period: float = 0.0
    need_trajectory: bool = False


@dataclass(frozen=True)
class TableFile:
    """A validated table file: its tables and the header facts `lqtrack inspect` shows."""

    tables: Tables
    dtype: str
    version: tuple[int, int]
    compat_flags: int
    crc: int
    size: int


class _Refused(Exception):
    """Internal: a status name (as in status.hpp) and the message shared with the C++ reader."""

    def __init__(self, status: str, message: str) -> None:
        super().__init__(message)
        self.status = status


def _g(x: float, digits: int = 9) -> str:
    """%.9g (or %.17g) as C prints it, so Python and C++ messages agree."""
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}"


def _align(x: int) -> int:
    return (x + ALIGN - 1) // ALIGN * ALIGN


def crc32_of(data: bytes | bytearray | memoryview) -> int:
    """zlib CRC-32 of a whole file except its CRC field (bytes 124..127)."""
    mv = memoryview(data)
    return zlib.crc32(mv[HEADER_SIZE:], zlib.crc32(mv[:CRC_OFFSET])) & 0xFFFFFFFF


def reseal(data: bytes | bytearray) -> bytes:
    """The same bytes with the CRC field recomputed (for tools and damage tests)."""
    out = bytearray(data)
    struct.pack_into("<I", out, CRC_OFFSET, crc32_of(out))
    return bytes(out)


def _shapes(d: dict[str, int]) -> dict[str, tuple[int, ...]]:
    J, n, nf, m, p, N, Ng = (d[k] for k in ("J", "n", "nf", "m", "p", "N", "Ng"))
    return {
        "G": (Ng, J, m, nf), "F": (J, m, p), "Kv": (J, m, p), "r": (N, J, p),
        "u_ff": (N, J, m), "h": (N, J, n), "x_opt": (N, J, n), "y_opt": (N, J, p),
        "u_opt": (N, J, m), "model": (d["k"],),
    }


def _check_dims(law: str, d: dict[str, int], file_size: int | None) -> None:
    """Dimension rules shared by the writer and the reader (kTableZeroSamples/kTableDimensions)."""
    if d["N"] == 0:
        raise _Refused("kTableZeroSamples", "N = 0 samples, expected >= 1")
    for key, hi in (("J", MAX_AXES), ("n", MAX_STATES), ("nf", MAX_FEEDBACK),
                    ("m", MAX_INPUTS), ("p", MAX_OUTPUTS)):
        if not 1 <= d[key] <= hi:
            raise _Refused("kTableDimensions", f"{key} = {d[key]}, expected 1..{hi}")
    if d["k"] > MAX_MODEL:
        raise _Refused("kTableDimensions", f"model_size = {d['k']}, expected 0..{MAX_MODEL}")
    if file_size is not None and d["N"] > file_size:
        raise _Refused("kTableDimensions",
                       f"N = {d['N']} samples cannot fit in a file of {file_size} bytes")
    if d["Ng"] not in (1, d["N"]):
        raise _Refused("kTableDimensions", f"Ng = {d['Ng']}, expected 1 or N = {d['N']}")
    if law in ("lq_continuous", "lq_discrete") and d["nf"] != d["n"]:
        raise _Refused("kTableDimensions",
                       f"nf = {d['nf']}, law {law} feeds back the full state: "
                       f"expected n = {d['n']}")
    if law in ("p_feedback", "fixed_feedback") and d["nf"] != d["p"]:
        raise _Refused("kTableDimensions",
                       f"nf = {d['nf']}, law {law} feeds back the outputs: expected p = {d['p']}")
    if law == "computed_torque":
        for key, want in (("J", 2), ("n", 2), ("nf", 2), ("m", 1), ("p", 1),
                          ("k", ARM_MODEL_PARAMS)):
            if d[key] != want:
                name = "model_size" if key == "k" else key
                raise _Refused("kTableDimensions",
                               f"{name} = {d[key]}, law computed_torque expects {want}")


def _check_provenance(raw: bytes) -> dict[str, Any]:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _Refused("kTableBadProvenance",
                       f"provenance is not UTF-8 (byte {exc.start})") from None
    if "\x00" in text:
        raise _Refused("kTableBadProvenance", "provenance holds a NUL byte")
    too_deep = False
    try:
        value = json.loads(text, parse_constant=_reject_constant)
    except (json.JSONDecodeError, _NotJson):
        raise _Refused("kTableBadProvenance", "provenance is not valid JSON") from None
    except RecursionError:
        too_deep = True
    if too_deep or _depth(value) > MAX_JSON_DEPTH:
        raise _Refused("kTableBadProvenance",
                       f"provenance nests deeper than {MAX_JSON_DEPTH} levels")
    if not isinstance(value, dict):
        raise _Refused("kTableBadProvenance", "provenance is not a JSON object")
    return value


class _NotJson(Exception):
    pass


def _reject_constant(name: str) -> Any:
    """NaN and Infinity are Python extensions, not JSON (RFC 8259)."""
    raise _NotJson(name)


def _depth(value: Any) -> int:
    """Nesting depth of arrays/objects (the C++ validator stops at kMaxJsonDepth)."""
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    return 0


def _first_nonfinite(name: str, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.unravel_index(int(np.argmax(bad.ravel())), a.shape)
        where = ", ".join(str(int(i)) for i in idx)
        raise _Refused("kTableNonFinite",
                       f"section {name} element [{where}] = {_g(float(a[idx]))}")


def _check_expect(t: Tables, expect: TableExpect) -> None:
    for key, have, want in (("axes", t.J, expect.axes), ("feedback", t.nf, expect.feedback),
                            ("inputs", t.m, expect.inputs), ("outputs", t.p, expect.outputs)):
        if want and have != want:
            raise _Refused("kTableExpectMismatch",
                           f"{key} = {have}, controller configured for {want}")
    if expect.period and not abs(t.T - expect.period) <= 1e-9 * abs(expect.period):
        raise _Refused("kTablePeriodMismatch",
                       f"T = {_g(t.T, 17)} s, controller period {_g(expect.period, 17)} s "
                       f"({_g(1.0 / expect.period)} Hz)")
    if expect.need_trajectory and not t.has_trajectory:
        raise _Refused("kTableMissingSection",
                       "controller needs the predicted trajectory (y_opt), table has none")


# ---------------------------------------------------------------------------------------------
# Reading


def _decode(data: bytes, expect: TableExpect | None) -> TableFile:
    size = len(data)
    if size < HEADER_SIZE:
        raise _Refused("kTableTooSmall",
                       f"file has {size} bytes, the fixed header needs {HEADER_SIZE}")
    if size > MAX_TABLE_BYTES:
        raise _Refused("kTableTooLarge",
                       f"file has {size} bytes, this reader accepts at most {MAX_TABLE_BYTES}")
    (magic, major, minor, incompat, compat, dtype_code, law_code, nsec, J, n, nf, m, p, k,
     N, Ng, T, t0, declared, crc) = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise _Refused("kTableBadMagic",
                       f"magic = {magic.hex(' ')}, expected {MAGIC.hex(' ')}")
    if major != VERSION_MAJOR:
        raise _Refused("kTableVersion",
                       f"format version = {major}.{minor}, this reader reads {VERSION_MAJOR}.x")
    if incompat & ~KNOWN_INCOMPAT_FLAGS:
        raise _Refused("kTableIncompatibleFlags",
                       f"incompatible_flags = 0x{incompat:08x}, unknown bits "
                       f"0x{incompat & ~KNOWN_INCOMPAT_FLAGS:08x}")
    if size < declared:
        raise _Refused("kTableTruncated", f"file has {size} bytes, header says {declared}")
    if size > declared:
        raise _Refused("kTableSizeMismatch", f"file has {size} bytes, header says {declared}")
    computed = crc32_of(data)
    if computed != crc:
        raise _Refused("kTableCrc", f"CRC-32 = 0x{crc:08x}, computed 0x{computed:08x}")
    if dtype_code not in DTYPE_NAMES:
        raise _Refused("kTableBadDtype",
                       f"dtype = {dtype_code}, expected 1 (float64) or 2 (float32)")
    if law_code not in LAW_NAMES:
        raise _Refused("kTableBadLaw", f"law = {law_code}, expected 1..5")
    law = LAW_NAMES[law_code]
    if not (math.isfinite(T) and T > 0):
        raise _Refused("kTableBadHeader", f"T = {_g(T)}, expected finite and > 0")
    if not math.isfinite(t0):
        raise _Refused("kTableBadHeader", f"t0 = {_g(t0)}, expected finite")
    dims = {"J": J, "n": n, "nf": nf, "m": m, "p": p, "k": k, "N": N, "Ng": Ng}
    _check_dims(law, dims, size)
    if not 1 <= nsec <= MAX_SECTIONS:
        raise _Refused("kTableBadHeader", f"section_count = {nsec}, expected 1..{MAX_SECTIONS}")
    dir_end = HEADER_SIZE + nsec * DIR_ENTRY_SIZE
    if dir_end > size:
        raise _Refused("kTableTruncated",
                       f"section directory ends at byte {dir_end}, file has {size} bytes")

    itemsize = _NP_DTYPE[dtype_code].itemsize
    shapes = _shapes(dims)
    found: dict[str, tuple[int, int]] = {}
    prev_end = dir_end
    for i in range(nsec):
        sid, reserved, off, length = _DIR.unpack_from(data, HEADER_SIZE + i * DIR_ENTRY_SIZE)
        name = SECTION_NAMES.get(sid, f"#{sid}")
        if sid == 0 or reserved != 0:
            raise _Refused("kTableBadHeader",
                           f"directory entry {i}: id = {sid}, reserved = {reserved}, "
                           f"expected id >= 1 and reserved = 0")
        if name in found:
            raise _Refused("kTableBadHeader", f"section {name} appears twice")
        if off % ALIGN:
            raise _Refused("kTableMisaligned",
                           f"section {name} offset = {off}, expected a multiple of {ALIGN}")
        if off < prev_end:
            raise _Refused("kTableBadHeader",
                           f"section {name} offset = {off}, expected >= {prev_end} "
                           f"(after the {'previous section' if i else 'directory'})")
        if off > size or length > size - off:
            raise _Refused("kTableTruncated",
                           f"section {name} [{off}, +{length}) extends past the end of the "
                           f"file ({size} bytes)")
        if name in shapes:
            want = math.prod(shapes[name]) * itemsize
            if length != want:
                raise _Refused("kTableSizeMismatch",
                               f"section {name} length = {length} bytes, expected {want}")
        found.setdefault(name, (off, length))
        prev_end = off + length
    if prev_end != size:
        raise _Refused("kTableSizeMismatch",
                       f"sections end at byte {prev_end}, file has {size} bytes")
    for name in ("G", "F", "Kv", "r", "u_ff", "h", "provenance"):
        if name not in found:
            raise _Refused("kTableMissingSection", f"section {name} absent")
    if ("model" in found) != (k > 0):
        raise _Refused("kTableMissingSection",
                       f"section model {'present' if 'model' in found else 'absent'} "
                       f"with model_size = {k}")
    present = [s for s in TRAJECTORY if s in found]
    if present and len(present) != len(TRAJECTORY):
        missing = next(s for s in TRAJECTORY if s not in found)
        raise _Refused("kTableMissingSection", f"section {present[0]} present without {missing}")
    off, length = found["provenance"]
    provenance = _check_provenance(bytes(data[off:off + length]))
    plant_model = ""
    if "plant_model" in found:
        off, length = found["plant_model"]
        if length > MAX_PLANT_MODEL:
            raise _Refused("kTableBadHeader", f"section plant_model length = {length} bytes, "
                           f"expected <= {MAX_PLANT_MODEL}")
        raw = bytes(data[off:off + length])
        bad = next((i for i, c in enumerate(raw) if not 0x20 <= c <= 0x7E), None)
        if bad is not None:
            raise _Refused("kTableBadHeader", f"section plant_model byte {bad} = "
                           f"0x{raw[bad]:02x}, expected printable ASCII")
        plant_model = raw.decode("ascii")

    arrays: dict[str, np.ndarray] = {}
    for name, (off, _length) in sorted(found.items(), key=lambda kv: kv[1][0]):
        if name not in shapes:
            continue
        raw = np.frombuffer(data, dtype=_NP_DTYPE[dtype_code], count=math.prod(shapes[name]),
                            offset=off).reshape(shapes[name])
        _first_nonfinite(name, raw)
        arrays[name] = raw.astype(np.float64)  # float32 -> float64 is exact
    arrays.setdefault("model", np.zeros(0))
    tables = Tables(law=law, T=T, t0=t0, provenance=provenance, plant_model=plant_model,
                    **arrays)
    if expect is not None:
        _check_expect(tables, expect)
    return TableFile(tables=tables, dtype=DTYPE_NAMES[dtype_code], version=(major, minor),
                     compat_flags=compat, crc=crc, size=size)


def decode_table_file(data: bytes, source: str = "<bytes>",
                      expect: TableExpect | None = None) -> TableFile:
    """Validate and decode the bytes of a table file; TableError names `source` and the field."""
    try:
        return _decode(bytes(data), expect)
    except _Refused as exc:
        err = TableError(f"{source}: {exc}")
        err.status = exc.status  # type: ignore[attr-defined]
        raise err from None


def load_table_file(path: str | os.PathLike[str],
                    expect: TableExpect | None = None) -> TableFile:
    """Read and validate a table file (size limit checked before reading it)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_TABLE_BYTES:
            err = TableError(f"{path}: file has {size} bytes, this reader accepts at most "
                             f"{MAX_TABLE_BYTES}")
            err.status = "kTableTooLarge"  # type: ignore[attr-defined]
            raise err
        data = path.read_bytes()
    except OSError as exc:
        err = TableError(f"{path}: cannot read: {exc.strerror or exc}")
        err.status = "kTableIo"  # type: ignore[attr-defined]
        raise err from None
    return decode_table_file(data, str(path), expect)


def read_tables(path: str | os.PathLike[str], expect: TableExpect | None = None) -> Tables:
    """Read a table file, validating it like the C++ reader; raises TableError."""
    return load_table_file(path, expect).tables


# ---------------------------------------------------------------------------------------------
# Writing


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def _as_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape:
        raise InputError(f"tables: {name} has shape {a.shape}, expected {shape}")
    return a


def encode_tables(tables: Tables, dtype: str = "float64") -> bytes:
    """The bytes of a table file (docs/table-format.md); raises InputError on bad tables."""
    if dtype not in DTYPES:
        raise InputError(f"tables: dtype = {dtype!r}, expected 'float64' or 'float32'")
    if tables.law not in LAWS:
        raise InputError(f"tables: law = {tables.law!r}, expected one of {', '.join(LAWS)}")
    T, t0 = float(tables.T), float(tables.t0)
    if not (math.isfinite(T) and T > 0):
        raise InputError(f"tables: T = {_g(T)}, expected finite and > 0")
    if not math.isfinite(t0):
        raise InputError(f"tables: t0 = {_g(t0)}, expected finite")
    for name in ("G", "r", "h"):
        if np.ndim(getattr(tables, name)) != (4 if name == "G" else 3):
            raise InputError(f"tables: {name} has shape {np.shape(getattr(tables, name))}, "
                             f"expected {'(Ng, J, m, nf)' if name == 'G' else '(N, J, ...)'}")
    model = np.asarray(tables.model, dtype=np.float64).reshape(-1)
    dims = {"J": tables.J, "n": tables.n, "nf": tables.nf, "m": tables.m, "p": tables.p,
            "k": model.size, "N": tables.N, "Ng": tables.Ng}
    try:
        _check_dims(tables.law, dims, None)
    except _Refused as exc:
        raise InputError(f"tables: {exc}") from None
    traj = [getattr(tables, s) is not None for s in TRAJECTORY]
    if any(traj) and not all(traj):
        raise InputError("tables: x_opt, y_opt and u_opt must be given together or not at all")
    shapes = _shapes(dims)
    np_dtype = _NP_DTYPE[DTYPES[dtype]]
    payload: list[tuple[str, bytes]] = []
    for name in ARRAY_SECTIONS:
        value = model if name == "model" else getattr(tables, name)
        if value is None or (name == "model" and model.size == 0):
            continue
        a = _as_array(name, value, shapes[name])
        with np.errstate(over="ignore"):  # overflow to inf is refused just below
            stored = a.astype(np_dtype)  # float32: IEEE round to nearest, ties to even
        try:
            _first_nonfinite(name, a)
            _first_nonfinite(name, stored)
        except _Refused as exc:
            raise InputError(f"tables: {exc} (as {dtype})") from None
        payload.append((name, np.ascontiguousarray(stored).tobytes()))
    if not isinstance(tables.provenance, dict):
        raise InputError("tables: provenance must be a dict")
    try:
        prov = json.dumps(tables.provenance, sort_keys=True, ensure_ascii=False,
                          allow_nan=False, default=_json_default).encode("utf-8")
    except (TypeError, ValueError) as exc:
        raise InputError(f"tables: provenance is not JSON-serialisable: {exc}") from None
    payload.append(("provenance", prov))
    if tables.plant_model:
        pm = str(tables.plant_model)
        if len(pm) > MAX_PLANT_MODEL or not all(0x20 <= ord(c) <= 0x7E for c in pm):
            raise InputError(f"tables: plant_model must be printable ASCII of at most "
                             f"{MAX_PLANT_MODEL} characters, got {pm[:60]!r}")
        payload.append(("plant_model", pm.encode("ascii")))

    offset = _align(HEADER_SIZE + len(payload) * DIR_ENTRY_SIZE)
    entries = []
    for name, blob in payload:
        entries.append((SECTION_IDS[name], offset, len(blob)))
        offset = _align(offset + len(blob))
    file_size = entries[-1][1] + entries[-1][2]
    if file_size > MAX_TABLE_BYTES:
        raise InputError(f"tables: file would have {file_size} bytes, readers accept at most "
                         f"{MAX_TABLE_BYTES}")
    out = bytearray(file_size)
    minor = VERSION_MINOR if tables.plant_model else 0
    _HEADER.pack_into(out, 0, MAGIC, VERSION_MAJOR, minor, 0, 0, DTYPES[dtype],
                      LAWS[tables.law], len(payload), dims["J"], dims["n"], dims["nf"], dims["m"],
                      dims["p"], dims["k"], dims["N"], dims["Ng"], T, t0, file_size, 0)
    for i, ((sid, off, length), (_name, blob)) in enumerate(zip(entries, payload, strict=True)):
        _DIR.pack_into(out, HEADER_SIZE + i * DIR_ENTRY_SIZE, sid, 0, off, length)
        out[off:off + length] = blob
    return reseal(out)


def write_tables(path: str | os.PathLike[str], tables: Tables, dtype: str = "float64") -> None:
    """Write a table file atomically (lqtrack.files: staged in the command's output set, if
    any); float32 rounds each value to nearest (ties to even)."""
    files.write_bytes(path, encode_tables(tables, dtype), "table file")


def replace(tables: Tables, **changes: Any) -> Tables:
    """A copy of `tables` with some fields changed (dataclasses.replace)."""
    return dataclasses.replace(tables, **changes)
