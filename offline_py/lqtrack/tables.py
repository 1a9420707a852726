"""The table file: the only thing that crosses from the off-line solver to the controller.

Byte layout in docs/table-format.md. The tables encode, per axis at tick k, the control law
``u_k = G_k x_k + F r_k + Kv (r_k - r_{k-1}) / T + u_ff_k``, i.e. (13) with u_ff = -P^-1 B^T h.
The writer is atomic; the reader is the compiled one (cpp/core/src/table.cpp through the
bindings), so Python, `lqtrack inspect` and the controller refuse a file with the same check and
message by construction.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import struct
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import files
from lqtrack.errors import InputError, TableError

MAGIC = b"\x89LQT\r\n\x1a\n"
VERSION_MAJOR = 1
VERSION_MINOR = 1  # 1.1 adds the plant_model section; a file without it is written as 1.0
VERSION_MINOR_ESTIMATOR = 2  # 1.2 adds the estimator sections 19-21 (laws 8, 9)
INCOMPAT_ESTIMATOR = 1 << 3  # incompat_flags bit 3: the table carries an estimator
FLAG_COMPACT = 1 << 0  # format 1.2: no h, y_opt may stand alone, gain segment G_seg
KNOWN_INCOMPAT_FLAGS = INCOMPAT_ESTIMATOR | FLAG_COMPACT
MAX_ESTIMATOR_STEPS = 1000  # largest T / est_period (lqtrack::kMaxEstimatorSteps)
HEADER_SIZE = 128
CRC_OFFSET = 124
DIR_ENTRY_SIZE = 24
MAX_SECTIONS = 32
ALIGN = 64
MAX_TABLE_BYTES = 1 << 32  # lqtrack::kMaxTableBytes

# Limits of cpp/core/include/lqtrack/types.hpp.
MAX_AXES, MAX_STATES, MAX_FEEDBACK, MAX_INPUTS, MAX_OUTPUTS = 8, 8, 8, 4, 4
MAX_MODEL = 64
MAX_PREVIEW = 1 << 20  # lqtrack::kMaxPreview: kernel rows
MAX_JSON_DEPTH = 64  # lqtrack::kMaxJsonDepth
ARM_MODEL_PARAMS = 9  # l1, l2, m1, m2, lc1, lc2, I1, I2, g
# urdf_torque's model section: space (0 joint, 1 task), rows[3] (-1 past the task axes),
# null_kp, null_kd, coulomb_velocity, then q_rest per joint (lqtrack::kUrdfLawParams + nv).
URDF_LAW_PARAMS = 7
URDF_HEADER_VALUES, URDF_JOINT_VALUES, MAX_URDF_JOINTS = 20, 33, 8

LAWS: dict[str, int] = {
    "lq_continuous": 1,
    "lq_discrete": 2,
    "p_feedback": 3,
    "fixed_feedback": 4,
    "computed_torque": 5,
    "preview": 6,  # format 1.2: u_ff on line from the kernel (lqtrack.solution.preview)
    "constrained": 7,  # u = u*_k + G_k (x - x*_k) about x_opt, u_opt (|u*| <= u_max), no h
    "lq_estimated": 8,  # u = G xhat + u_ff, the full state estimated from the outputs
    "p_estimated": 9,   # a P law on the outputs; the estimate feeds the watchdog and the log
    "urdf_torque": 10,  # computed torque on a URDF arm: sections urdf_model (22) and model
}
ESTIMATED_LAWS = ("lq_estimated", "p_estimated")
LAW_NAMES = {v: k for k, v in LAWS.items()}
DTYPES: dict[str, int] = {"float64": 1, "float32": 2}
DTYPE_NAMES = {v: k for k, v in DTYPES.items()}
_NP_DTYPE = {1: np.dtype("<f8"), 2: np.dtype("<f4")}

# Section ids, in the order they are written (and checked).
SECTION_IDS: dict[str, int] = {
    "G": 1, "F": 2, "Kv": 3, "r": 4, "u_ff": 5, "h": 6,
    "x_opt": 7, "y_opt": 8, "u_opt": 9, "model": 10, "provenance": 11, "plant_model": 12,
    "kernel": 13, "preview": 14,  # format 1.2, law preview
    "G_seg": 15,  # format 1.2, compact tables: the gains where they vary
    "est_model": 19, "est_gain": 20, "est_period": 21,
    "urdf_model": 22,  # law urdf_torque: the exported arm, float64 whatever the dtype
}
ESTIMATOR = ("est_model", "est_gain", "est_period")
PREVIEW_MINOR = 2  # a file with a 1.2 section is written as 1.2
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
    # Laws lq_estimated, p_estimated: est_model (J, n + p, n + m) per axis the sampled model
    # [[Phi, Gamma], [C, 0]] at est_period, est_gain (J, n, p) the Kalman filter gain L,
    # est_period the card's sample period (T / est_period an integer).
    est_model: np.ndarray | None = None
    est_gain: np.ndarray | None = None
    est_period: float | None = None
    # Law urdf_torque: the exported arm (lqtrack.model.urdf, docs/arms.md), 20 + 33 nv values.
    urdf_model: np.ndarray | None = None

    @property
    def has_estimator(self) -> bool:
        return self.est_model is not None

    # Law "preview" (format 1.2): u_ff and h are None; kernel (L, J, m, p) gives
    # u_ff_k = sum_i kernel[i] r_{k+i}; preview = (tolerance, window the 1e-9 bound needs,
    # ||(A_cl^T)^L|| at the cut); states = n (there is no h to take it from).
    kernel: np.ndarray | None = None
    preview: tuple[float, int, float] | None = None
    states: int = 0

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
        return self.states if self.h is None else int(np.shape(self.h)[2])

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
        "est_model": (J, n + p, n + m), "est_gain": (J, n, p), "est_period": (1,),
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
    if law in ("lq_continuous", "lq_discrete", "lq_estimated", "constrained") and d["nf"] != d["n"]:
        raise _Refused("kTableDimensions",
                       f"nf = {d['nf']}, law {law} feeds back the full state: "
                       f"expected n = {d['n']}")
    if law == "preview":
        if d["nf"] not in (d["n"], d["p"]):
            raise _Refused("kTableDimensions",
                           f"nf = {d['nf']}, law preview feeds back the state (n = {d['n']}) or "
                           f"the outputs (p = {d['p']})")
        if d["Ng"] != 1:
            raise _Refused("kTableDimensions",
                           f"Ng = {d['Ng']}, law preview needs constant gains (1)")
    if law in ("p_feedback", "fixed_feedback", "p_estimated") and d["nf"] != d["p"]:
        raise _Refused("kTableDimensions",
                       f"nf = {d['nf']}, law {law} feeds back the outputs: expected p = {d['p']}")
    if law == "urdf_torque":
        for key, want in (("n", 2), ("nf", 2), ("m", 1), ("p", 1)):
            if d[key] != want:
                raise _Refused("kTableDimensions",
                               f"{key} = {d[key]}, law urdf_torque expects {want}")
        lo, hi = URDF_LAW_PARAMS + 1, URDF_LAW_PARAMS + MAX_URDF_JOINTS
        if not lo <= d["k"] <= hi:
            raise _Refused("kTableDimensions",
                           f"model_size = {d['k']}, law urdf_torque expects {URDF_LAW_PARAMS} + "
                           f"joints (1..{MAX_URDF_JOINTS}): {lo}..{hi}")
    if law == "computed_torque":
        for key, want in (("J", 2), ("n", 2), ("nf", 2), ("m", 1), ("p", 1),
                          ("k", ARM_MODEL_PARAMS)):
            if d[key] != want:
                name = "model_size" if key == "k" else key
                raise _Refused("kTableDimensions",
                               f"{name} = {d[key]}, law computed_torque expects {want}")


def _first_nonfinite(name: str, a: np.ndarray, row0: int = 0) -> None:
    """Refuse the first non-finite element; row0: the first row's index in the section."""
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.unravel_index(int(np.argmax(bad.ravel())), a.shape)
        where = ", ".join(str(int(i) + (row0 if d == 0 else 0)) for d, i in enumerate(idx))
        raise _Refused("kTableNonFinite",
                       f"section {name} element [{where}] = {_g(float(a[idx]))}")


# ---------------------------------------------------------------------------------------------
# Reading


def _table_error(message: str, status: str) -> TableError:
    err = TableError(message)
    err.status = status  # type: ignore[attr-defined]
    return err


def _c_expect(expect: TableExpect | None) -> Any:
    from lqtrack import _runtime

    e = expect or TableExpect()
    return _runtime.TableExpect(axes=e.axes, feedback=e.feedback, inputs=e.inputs,
                                outputs=e.outputs, period=e.period,
                                need_trajectory=e.need_trajectory)


def _refused(exc: Exception, prefix: str) -> TableError:
    """The C++ reader's refusal as a TableError with the status's name."""
    from lqtrack import _runtime

    status = _runtime.TABLE_STATUS_NAMES.get(getattr(exc, "status", 0), "kTableIo")
    return _table_error(f"{prefix}{exc}", status)


def _reject_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Unreadable(f"provenance holds the number {text[:40]}, outside the float64 range")
    return value


class _Unreadable(ValueError):
    pass


def _provenance(text: str, source: str) -> dict[str, Any]:
    """The provenance object the C++ reader validated as JSON, decoded by Python. What Python
    cannot represent faithfully -- an integer over its digit limit, a number that overflows
    float64 -- is refused here, so `inspect --json` never prints Infinity."""
    try:
        value = json.loads(text, parse_float=_reject_float)
    except _Unreadable as exc:
        raise _table_error(f"{source}: {exc}", "kTableBadProvenance") from None
    except ValueError:  # int-string conversion limit (sys.get_int_max_str_digits)
        raise _table_error(f"{source}: provenance holds an integer of more than "
                           f"{sys.get_int_max_str_digits()} digits, which Python does not "
                           f"read", "kTableBadProvenance") from None
    return value


def _from_view(t: Any, source: str) -> TableFile:
    """Tables (numpy copies of the sections, float64) built from a validated C++ view."""
    tables = Tables(law=t.law, T=t.period, t0=t.t0, G=t.G, F=t.F, Kv=t.Kv, r=t.r, u_ff=t.u_ff,
                    h=t.h, x_opt=t.x_opt, y_opt=t.y_opt, u_opt=t.u_opt,
                    model=t.model if t.model_size else np.zeros(0),
                    provenance=_provenance(t.provenance, source), plant_model=t.plant_model,
                    est_model=t.est_model, est_gain=t.est_gain, est_period=t.est_period,
                    kernel=t.kernel, preview=t.preview, states=t.states,
                    urdf_model=t.urdf_model)
    return TableFile(tables=tables, dtype="float32" if t.stored_as_float32 else "float64",
                     version=tuple(t.version), compat_flags=t.compat_flags, crc=t.crc,
                     size=t.size)


def decode_table_file(data: bytes, source: str = "<bytes>",
                      expect: TableExpect | None = None) -> TableFile:
    """Validate and decode the bytes of a table file with the C++ reader (lqtrack::Table);
    TableError names `source` and the field, with the check's status name in `.status`."""
    from lqtrack import _runtime

    try:
        view = _runtime.load_table_bytes(bytes(data), _c_expect(expect))
    except _runtime.TableLoadError as exc:
        raise _refused(exc, f"{source}: ") from None
    return _from_view(view, source)


def load_table_file(path: str | os.PathLike[str],
                    expect: TableExpect | None = None) -> TableFile:
    """Map and validate a table file with the C++ reader (lqtrack::TableFile): a regular file
    of at most MAX_TABLE_BYTES, refused from its header before the rest is read."""
    from lqtrack import _runtime

    source = str(Path(path))
    try:
        view = _runtime.load_table(source, _c_expect(expect))
    except _runtime.TableLoadError as exc:
        raise _refused(exc, "") from None  # the C++ message starts with the path
    return _from_view(view, source)


def read_tables(path: str | os.PathLike[str], expect: TableExpect | None = None) -> Tables:
    """Read a table file, validated by the C++ reader; raises TableError."""
    return load_table_file(path, expect).tables


# ---------------------------------------------------------------------------------------------
# Writing


def json_default(obj: Any) -> Any:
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


def compact_gains(G: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """G (Ng, J, m, nf) as the constant rows before the first sample whose gain differs from
    G_0 (bit for bit), and the segment of rows from there to the end (None: constant)."""
    flat = G.reshape(G.shape[0], -1)
    same = np.all(flat == flat[0], axis=1)
    if same.all():
        return G[:1], None
    return G[:1], G[int(np.argmin(same)):]


def _compacted(tables: Tables) -> tuple[Tables, np.ndarray | None]:
    """What the runtime reads: no h, no x_opt or u_opt, the gains as constant plus segment."""
    if tables.law == "preview":
        raise InputError("tables: a preview table is compact already (no u_ff, h or gains per "
                         "sample); write it without compact")
    if tables.law == "constrained":
        raise InputError("tables: law constrained runs about x_opt and u_opt, which a compact "
                         "table drops; write it without compact")
    if np.ndim(tables.G) != 4 or np.ndim(tables.h) != 3:
        raise InputError(f"tables: G has shape {np.shape(tables.G)} and h {np.shape(tables.h)}, "
                         f"expected (Ng, J, m, nf) and (N, J, n)")
    G0, seg = compact_gains(np.asarray(tables.G, dtype=np.float64))
    return dataclasses.replace(tables, G=G0, h=None, x_opt=None, u_opt=None,
                               states=tables.n), seg


def check_head(law: str, T: float, t0: float, dims: dict[str, int], dtype: str) -> None:
    """The header facts a writer accepts (InputError otherwise): dtype, law, T, t0, dims."""
    if dtype not in DTYPES:
        raise InputError(f"tables: dtype = {dtype!r}, expected 'float64' or 'float32'")
    if law not in LAWS:
        raise InputError(f"tables: law = {law!r}, expected one of {', '.join(LAWS)}")
    if not (math.isfinite(T) and T > 0):
        raise InputError(f"tables: T = {_g(T)}, expected finite and > 0")
    if not math.isfinite(t0):
        raise InputError(f"tables: t0 = {_g(t0)}, expected finite")
    try:
        _check_dims(law, dims, None)
    except _Refused as exc:
        raise InputError(f"tables: {exc}") from None


def encode_section(name: str, a: np.ndarray, dtype: str, row0: int = 0) -> bytes:
    """The stored bytes of section `name` (or of its rows from row0 on, for a chunk): refused
    (InputError naming the element, counted from the section's first row) where a value or its
    float32 rounding is not finite."""
    with np.errstate(over="ignore"):  # overflow to inf is refused just below
        stored = a.astype(_NP_DTYPE[DTYPES[dtype]])  # float32: IEEE round to nearest, even
    try:
        if not (_all_finite(a) and _all_finite(stored)):
            _first_nonfinite(name, a, row0)
            _first_nonfinite(name, stored, row0)
    except _Refused as exc:
        raise InputError(f"tables: {exc} (as {dtype})") from None
    return np.ascontiguousarray(stored).tobytes()


def _all_finite(a: np.ndarray) -> bool:
    with np.errstate(over="ignore", invalid="ignore"):
        return bool(np.isfinite(a.sum())) or bool(np.all(np.isfinite(a)))


def text_sections(provenance: Any, plant_model: str) -> list[tuple[str, bytes]]:
    """The provenance JSON and (format 1.1) the plant_model text, as stored."""
    if not isinstance(provenance, dict):
        raise InputError("tables: provenance must be a dict")
    try:
        prov = json.dumps(provenance, sort_keys=True, ensure_ascii=False,
                          allow_nan=False, default=json_default).encode("utf-8")
    except (TypeError, ValueError) as exc:
        raise InputError(f"tables: provenance is not JSON-serialisable: {exc}") from None
    out = [("provenance", prov)]
    if plant_model:
        pm = str(plant_model)
        if len(pm) > MAX_PLANT_MODEL or not all(0x20 <= ord(c) <= 0x7E for c in pm):
            raise InputError(f"tables: plant_model must be printable ASCII of at most "
                             f"{MAX_PLANT_MODEL} characters, got {pm[:60]!r}")
        out.append(("plant_model", pm.encode("ascii")))
    return out


def section_layout(lengths: list[tuple[str, int]]) -> tuple[list[tuple[int, int, int]], int]:
    """(section id, offset, length) of each section, each at the next multiple of ALIGN after
    the header and the directory, and the file size; refused over MAX_TABLE_BYTES."""
    offset = _align(HEADER_SIZE + len(lengths) * DIR_ENTRY_SIZE)
    entries = []
    for name, length in lengths:
        entries.append((SECTION_IDS[name], offset, length))
        offset = _align(offset + length)
    file_size = entries[-1][1] + entries[-1][2]
    if file_size > MAX_TABLE_BYTES:
        raise InputError(f"tables: file would have {file_size} bytes, readers accept at most "
                         f"{MAX_TABLE_BYTES}")
    return entries, file_size


def pack_head(law: str, T: float, t0: float, dims: dict[str, int], dtype: str,
              entries: list[tuple[int, int, int]], file_size: int, minor: int,
              incompat: int = 0) -> bytearray:
    """Header and directory (CRC field 0), up to the first section's offset."""
    out = bytearray(entries[0][1])
    _HEADER.pack_into(out, 0, MAGIC, VERSION_MAJOR, minor, incompat, 0, DTYPES[dtype],
                      LAWS[law], len(entries), dims["J"], dims["n"], dims["nf"], dims["m"],
                      dims["p"], dims["k"], dims["N"], dims["Ng"], T, t0, file_size, 0)
    for i, (sid, off, length) in enumerate(entries):
        _DIR.pack_into(out, HEADER_SIZE + i * DIR_ENTRY_SIZE, sid, 0, off, length)
    return out


def encode_tables(tables: Tables, dtype: str = "float64", compact: bool = False) -> bytes:
    """The bytes of a table file (docs/table-format.md); raises InputError on bad tables.
    compact: store only what the runtime reads (format 1.2, incompat bit 0): no h, the
    trajectory's y_opt alone, the gains once plus the segment where they vary (G_seg)."""
    seg = None
    if compact:
        tables, seg = _compacted(tables)
    T, t0 = float(tables.T), float(tables.t0)
    preview = tables.law == "preview"
    no_h = preview or compact or tables.law == "constrained"
    for name in ("G", "r") if no_h else ("G", "r", "h"):
        if np.ndim(getattr(tables, name)) != (4 if name == "G" else 3):
            raise InputError(f"tables: {name} has shape {np.shape(getattr(tables, name))}, "
                             f"expected {'(Ng, J, m, nf)' if name == 'G' else '(N, J, ...)'}")
    model = np.asarray(tables.model, dtype=np.float64).reshape(-1)
    dims = {"J": tables.J, "n": tables.n, "nf": tables.nf, "m": tables.m, "p": tables.p,
            "k": model.size, "N": tables.N, "Ng": tables.Ng}
    check_head(tables.law, T, t0, dims, dtype)
    traj = [getattr(tables, s) is not None for s in TRAJECTORY]
    if any(traj) and not all(traj) and not (compact and traj == [False, True, False]):
        raise InputError("tables: x_opt, y_opt and u_opt must be given together or not at all")
    constrained = tables.law == "constrained"
    if constrained and not all(traj):
        raise InputError("tables: law constrained needs x_opt, y_opt and u_opt (it runs about "
                         "them)")
    shapes = _shapes(dims)
    estimator = _estimator_sections(tables, shapes)
    payload: list[tuple[str, bytes]] = []
    for name in ARRAY_SECTIONS:
        value = model if name == "model" else getattr(tables, name)
        if value is None and (name == "u_ff" or (name == "h" and not compact and not constrained)
                              ) and not preview:
            raise InputError(f"tables: {name} is required for law {tables.law}")
        if value is None or (name == "model" and model.size == 0) or (
                preview and name in ("u_ff", "h")):
            continue
        payload.append((name, encode_section(name, _as_array(name, value, shapes[name]),
                                             dtype)))
    payload += text_sections(tables.provenance, tables.plant_model)  # ids 11, 12
    payload += _preview_sections(tables, dims, _NP_DTYPE[DTYPES[dtype]], dtype)  # ids 13, 14
    if seg is not None:
        payload.append(("G_seg", encode_section("G_seg", seg, dtype)))  # id 15
    payload += [(name, encode_section(name, a, dtype)) for name, a in estimator]  # ids 19-21
    urdf = urdf_section(tables, dims)
    payload += urdf  # id 22
    entries, file_size = section_layout([(name, len(blob)) for name, blob in payload])
    minor = (PREVIEW_MINOR if estimator or preview or compact or constrained or urdf
             else VERSION_MINOR if tables.plant_model else 0)
    incompat = (INCOMPAT_ESTIMATOR if estimator else 0) | (FLAG_COMPACT if compact else 0)
    head = pack_head(tables.law, T, t0, dims, dtype, entries, file_size, minor, incompat)
    out = bytearray(file_size)
    out[:len(head)] = head
    for (_sid, off, length), (_name, blob) in zip(entries, payload, strict=True):
        out[off:off + length] = blob
    return reseal(out)


def urdf_section(tables: Tables, dims: dict[str, int]) -> list[tuple[str, bytes]]:
    """The urdf_model section (law urdf_torque only), float64 whatever the table's dtype; the
    reader checks the arm itself (urdf_model_read) and the law's parameters against it."""
    if (tables.law == "urdf_torque") != (tables.urdf_model is not None):
        raise InputError(f"tables: law {tables.law} needs "
                         f"{'the' if tables.law == 'urdf_torque' else 'no'} urdf_model")
    if tables.urdf_model is None:
        return []
    nv = dims["k"] - URDF_LAW_PARAMS
    values = _as_array("urdf_model", tables.urdf_model,
                       (URDF_HEADER_VALUES + URDF_JOINT_VALUES * nv,))
    return [("urdf_model", encode_section("urdf_model", values, "float64"))]


def _estimator_sections(tables: Tables, shapes: dict[str, tuple[int, ...]]
                        ) -> list[tuple[str, np.ndarray]]:
    """The est_* sections (laws lq_estimated, p_estimated only), checked as the reader will."""
    given = [getattr(tables, s) is not None for s in ESTIMATOR]
    if (tables.law in ESTIMATED_LAWS) != all(given) or (any(given) and not all(given)):
        raise InputError(f"tables: law {tables.law} needs est_model, est_gain and est_period "
                         f"{'all' if tables.law in ESTIMATED_LAWS else 'none'}")
    if not all(given):
        return []
    period = np.array([float(tables.est_period)])  # type: ignore[arg-type]
    steps = tables.T / period[0]  # float64 here; the reader allows float32's rounding
    if not (period[0] > 0 and 1 <= round(steps) <= MAX_ESTIMATOR_STEPS
            and abs(steps - round(steps)) <= 1e-9 * round(steps)):
        raise InputError(f"tables: est_period = {_g(period[0], 17)} s, expected T / est_period "
                         f"an integer 1..{MAX_ESTIMATOR_STEPS} (T = {_g(tables.T, 17)} s)")
    model = _as_array("est_model", tables.est_model, shapes["est_model"])
    n = shapes["est_gain"][1]
    if np.any(model[:, n:, n:] != 0):
        raise InputError("tables: est_model's lower right block must be 0 (no feedthrough)")
    return [("est_model", model), ("est_gain", _as_array("est_gain", tables.est_gain,
                                                         shapes["est_gain"])),
            ("est_period", period)]


def _preview_sections(tables: Tables, dims: dict[str, int], np_dtype: np.dtype,
                      dtype: str) -> list[tuple[str, bytes]]:
    """The kernel (in the file's dtype) and preview (3 float64) sections of a preview table."""
    if tables.law != "preview":
        if tables.kernel is not None or tables.preview is not None:
            raise InputError(f"tables: kernel and preview belong to law preview, not {tables.law}")
        return []
    if tables.kernel is None or tables.preview is None:
        raise InputError("tables: law preview needs its kernel and preview parameters")
    W = np.asarray(tables.kernel, dtype=np.float64)
    want = (dims["J"], dims["m"], dims["p"])
    if W.ndim != 4 or W.shape[1:] != want or not 1 <= W.shape[0] <= MAX_PREVIEW:
        raise InputError(f"tables: kernel has shape {W.shape}, expected "
                         f"(L, {', '.join(map(str, want))}) with 1 <= L <= {MAX_PREVIEW}")
    kernel = _stored("kernel", W, np_dtype, dtype)
    tol, window, decay = (float(v) for v in tables.preview)
    if not (0.0 < tol < 1.0 and window == int(window) and 1 <= window <= W.shape[0]
            and math.isfinite(decay) and decay >= 0.0):
        raise InputError(f"tables: preview = {tables.preview!r}, expected (tolerance in (0, 1), "
                         f"window 1..{W.shape[0]}, decay >= 0)")
    info = struct.pack("<3d", tol, float(window), decay)
    return [("kernel", kernel), ("preview", info)]


def _stored(name: str, a: np.ndarray, np_dtype: np.dtype, dtype: str) -> bytes:
    """An array's bytes in the file's dtype; a value that is not finite there is refused."""
    with np.errstate(over="ignore"):
        stored = a.astype(np_dtype)
    try:
        _first_nonfinite(name, a)
        _first_nonfinite(name, stored)
    except _Refused as exc:
        raise InputError(f"tables: {exc} (as {dtype})") from None
    return np.ascontiguousarray(stored).tobytes()


def write_tables(path: str | os.PathLike[str], tables: Tables, dtype: str = "float64",
                 compact: bool = False) -> None:
    """Write a table file atomically (lqtrack.files: staged in the command's output set, if
    any); float32 rounds each value to nearest (ties to even); compact as encode_tables."""
    files.write_bytes(path, encode_tables(tables, dtype, compact), "table file")


def replace(tables: Tables, **changes: Any) -> Tables:
    """A copy of `tables` with some fields changed (dataclasses.replace)."""
    return dataclasses.replace(tables, **changes)


def from_solution(sol: Any, reference: Any, *, delay: bool = False,
                  provenance: dict[str, Any] | None = None) -> Tables:
    """Tables of a lqtrack.solve Solution for the controller (the full-state law (13)), ready
    for write_tables; lqtrack.solution.runtime_files.plant_toml(sol) writes its PLANT.toml."""
    from lqtrack.solution.runtime_files import tables_from_solution

    return tables_from_solution(sol, reference, delay=delay, provenance=provenance)
