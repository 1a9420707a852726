"""Bad-input matrix: every user-facing input of both executables, malformed or hostile.

Each case runs an installed executable (`lqtrack` or `lqtrack-controller`) as a subprocess on
files written into a fresh directory and asserts the guarantee of docs/reliability.md:

- exit status 2 (refused input; both tools document 2 for it),
- stderr is exactly one line, without a Python traceback, and it contains the words that name
  the file / key / line and say what was expected,
- nothing new appeared in the case directory (no output file, no temporary file), and no file
  there changed.

All cases of the module run concurrently in one fixture, and the parametrized tests then check
one outcome each. An `lqtrack` start costs about a second of CPU (mostly imports), so after the
first case of each command the `lqtrack` cases share two processes (tests/cli_batch.py).
"""

from __future__ import annotations

import hashlib
import json
import struct
import subprocess
import sys
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from cli_batch import run_many
from conftest import SANITIZER_ENV
from lqtrack.tables import Tables, encode_tables
from runtime_support import sawtooth_job

BIN = Path(sys.executable).parent
LQTRACK = str(BIN / "lqtrack")
CONTROLLER = str(BIN / "lqtrack-controller")
TIMEOUT = 60  # s; a hang is a failure too

# ---------------------------------------------------------------------------- base inputs
# Every case is one small edit of a valid input; test_base_inputs_are_accepted shows that the
# unedited inputs go through, so each refusal is caused by the edit alone.

JOB = sawtooth_job("bad")

CSV_JOB = JOB.replace("""kind = "sawtooth"
amplitude = 0.25
velocity = 0.5
periods = 1
t_start = 0.2""", """kind = "csv"
path = "ref.csv\"""")

CSV = "t,q\n0,0\n0.5,0.1\n1.0,0\n"

PLANT = """\
# one hydraulic joint, 100 Hz
[plant]
kind = "hydraulic"
axes = 1
omega_h = 62.8
zeta = 0.3
K = 1.0

[card]
seed = 1

[controller]
rate_hz = 100.0
at_end = "hold"
"""

T = 0.01
N = 200
MAGIC = b"\x89LQT\r\n\x1a\n"


def table_bytes() -> bytes:
    """A valid P-only table (44) for one joint: G = -Kp, F = Kp, a 1 s ramp and back."""
    Kp = 18.5
    k = np.arange(N)
    r = (0.5 * T * np.minimum(k, N - k)).reshape(N, 1, 1)
    t = Tables(law="p_feedback", T=T, t0=0.0, G=np.full((1, 1, 1, 1), -Kp),
               F=np.full((1, 1, 1), Kp), Kv=np.zeros((1, 1, 1)), r=r,
               u_ff=np.zeros((N, 1, 1)), h=np.zeros((N, 1, 1)),
               provenance={"test": "bad_input"})
    return encode_tables(t)


def seal(data: bytes | bytearray) -> bytes:
    """CRC-32 over bytes [0, 124) and [128, end), stored at 124 (docs/table-format.md)."""
    out = bytearray(data)
    struct.pack_into("<I", out, 124, zlib.crc32(bytes(out[128:]), zlib.crc32(bytes(out[:124]))))
    return bytes(out)


def section_offset(data: bytes, sid: int) -> int:
    count = struct.unpack_from("<H", data, 22)[0]
    for i in range(count):
        s, _res, off, _len = struct.unpack_from("<IIQQ", data, 128 + 24 * i)
        if s == sid:
            return off
    raise AssertionError(f"section {sid} not in the test table")


def damaged(kind: str) -> bytes:
    good = table_bytes()
    if kind == "empty":
        return b""
    if kind == "garbage":
        return np.random.default_rng(7).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    if kind == "truncated":
        return good[: len(good) // 2]
    if kind == "bitflip":  # one bit in the r section: only the CRC can see it
        out = bytearray(good)
        out[section_offset(good, 4) + 8 * 17] ^= 0x10
        return bytes(out)
    if kind == "nan":  # r[17] = NaN with a valid CRC: the finiteness check must see it
        out = bytearray(good)
        struct.pack_into("<d", out, section_offset(good, 4) + 8 * 17, float("nan"))
        return seal(out)
    if kind == "huge_N":  # header claims 2^40 samples, CRC valid
        out = bytearray(good)
        struct.pack_into("<Q", out, 48, 1 << 40)
        return seal(out)
    if kind == "text":  # a user passing the PLANT.toml where the table belongs
        return PLANT.encode()
    raise AssertionError(kind)


# ---------------------------------------------------------------------------- the case type


@dataclass(frozen=True)
class Case:
    """One refused input: files to write, a command line, words the one-line reason needs.

    `args` may use {d} (the case directory); `files` maps a relative name to bytes, to an int
    (a sparse file of that size), or to None for a directory. `out` (created empty) is the
    output directory the command is pointed at.
    """

    id: str
    tool: str  # "lqtrack" | "controller"
    args: tuple[str, ...]
    words: tuple[str, ...]
    files: dict[str, bytes | int | None] = field(default_factory=dict)


def job_case(cid: str, text: str | bytes, words: tuple[str, ...], **files: bytes) -> Case:
    data = text.encode() if isinstance(text, str) else text
    return Case(cid, "lqtrack", ("generate", "{d}/job.toml", "-o", "{d}/out"), words,
                {"job.toml": data, **files})


def edit(old: str, new: str, base: str = JOB) -> str:
    assert old in base, old
    return base.replace(old, new, 1)


JOB_CASES = [
    job_case("job-empty", "", ("job.toml", "[job]", "missing")),
    job_case("job-binary-garbage", bytes(range(256)) * 4, ("job.toml", "UTF-8")),
    job_case("job-utf16", JOB.encode("utf-16"), ("job.toml", "UTF-8")),
    job_case("job-latin1-bytes", edit('name = "bad"', 'name = "bad"\ndescription = "Schwei\xdf"')
             .encode("latin-1"), ("job.toml", "UTF-8")),
    job_case("job-syntax-error", edit("T = 0.01", "T = = 0.01"), ("job.toml", "line 3")),
    job_case("job-duplicate-key", edit("zeta = 0.3", "zeta = 0.3\nzeta = 0.4"),
             ("job.toml", "line 9")),
    job_case("job-unknown-key", edit("zeta = 0.3", "zeta = 0.3\nomega = 1.0"),
             ("job.toml", "plant.omega", "unknown key")),
    job_case("job-unknown-section", JOB + "\n[extras]\nx = 1\n",
             ("job.toml", "[extras]", "unknown section")),
    job_case("job-missing-key", edit("omega_h = 62.8\n", ""),
             ("job.toml", "plant.omega_h", "missing")),
    job_case("job-missing-runs", JOB[: JOB.index("[[run]]")], ("job.toml", "[run]", "missing")),
    job_case("job-string-for-number", edit("zeta = 0.3", 'zeta = "0.3"'),
             ("job.toml", "plant.zeta", "expected a number")),
    job_case("job-bool-for-number", edit("omega_h = 62.8", "omega_h = true"),
             ("job.toml", "plant.omega_h", "expected a number")),
    job_case("job-zero-period", edit("T = 0.01", "T = 0.0"), ("job.toml", "job.T", ">=")),
    job_case("job-negative-period", edit("T = 0.01", "T = -0.01"), ("job.toml", "job.T", ">=")),
    job_case("job-nan", edit("K = 1.0", "K = nan"), ("job.toml", "plant.K", "finite")),
    job_case("job-inf", edit("Kp = 18.5", "Kp = inf"), ("job.toml", "run[0].Kp", "finite")),
    job_case("job-unknown-law", edit('law = "p"', 'law = "pid"'),
             ("job.toml", "run[0].law", "lq_simplified")),
    job_case("job-bad-name", edit('name = "bad"', 'name = "../../etc/x"'),
             ("job.toml", "job.name", "letters")),
    job_case("job-huge-periods", edit("periods = 1", "periods = 1000000000"),
             ("job.toml", "reference.periods", "10000")),
    # 1e9 s at 100 Hz is 1e11 samples (800 GB per array): must be refused, not attempted.
    job_case("job-huge-duration", edit("t_start = 0.2", "t_start = 0.2\nt_end = 1e9"),
             ("job.toml", "reference", "samples")),
    job_case("job-negative-seed", JOB + "\n[hardware]\nseed = -1\n",
             ("job.toml", "hardware.seed", "integer")),
    job_case("job-deep-nesting", edit("[plant]", "[plant]\nx = " + "[" * 5000 + "]" * 5000),
             ("job.toml", "nested")),
    job_case("job-zero-weight", edit('Kp = 18.5', 'Kp = 18.5\nP = 0.0'),
             ("job.toml", "run[0].P", "> 0")),
    # Valid keys, but the second run's LQ problem has no solution (Q = 0 hides the integrator):
    # refused naming the job and the run, and the first run's table is not left behind.
    job_case("job-second-run-unsolvable", JOB + '\n[[run]]\nname = "lq"\nlaw = "lq"\nQ = 0.0\n',
             ("job.toml", "lq", "detectable")),
    Case("job-unknown-run", "lqtrack", ("generate", "{d}/job.toml", "-o", "{d}/out", "--run",
                                        "nope"), ("job.toml", "nope", "p"),
         {"job.toml": JOB.encode()}),
    Case("job-not-found", "lqtrack", ("generate", "{d}/nope.toml", "-o", "{d}/out"),
         ("nope.toml", "No such file")),
    Case("job-is-directory", "lqtrack", ("generate", "{d}/adir", "-o", "{d}/out"),
         ("adir", "directory"), {"adir": None}),
    # Output that cannot be written: tests run as root, so a path below a regular file.
    Case("job-output-under-file", "lqtrack", ("generate", "{d}/job.toml", "-o", "{d}/job.toml/o"),
         ("job.toml/o", "Not a directory"), {"job.toml": JOB.encode()}),
]

CSV_CASES = [
    job_case("csv-missing-file", CSV_JOB, ("ref.csv", "reference.path", "No such file")),
    job_case("csv-empty", CSV_JOB, ("ref.csv", "empty"), **{"ref.csv": b""}),
    job_case("csv-binary-garbage", CSV_JOB, ("ref.csv", "UTF-8"),
             **{"ref.csv": bytes(range(128, 256)) * 8}),
    job_case("csv-utf16", CSV_JOB, ("ref.csv", "UTF-8"), **{"ref.csv": CSV.encode("utf-16")}),
    job_case("csv-latin1-header", CSV_JOB, ("ref.csv", "UTF-8"),
             **{"ref.csv": "t,Gelenk \xb0\n0,0\n1,0.1\n".encode("latin-1")}),
    job_case("csv-not-a-number", CSV_JOB, ("ref.csv:3", "column 2", "not a number"),
             **{"ref.csv": b"t,q\n0,0\n0.5,abc\n1.0,0\n"}),
    job_case("csv-nan", CSV_JOB, ("ref.csv:4", "column 2", "NaN"),
             **{"ref.csv": b"t,q\n0,0\n0.5,0.1\n1.0,nan\n"}),
    job_case("csv-time-backwards", CSV_JOB, ("ref.csv:4", "backwards"),
             **{"ref.csv": b"t,q\n0,0\n0.5,0.1\n0.4,0\n"}),
    job_case("csv-duplicate-time", CSV_JOB, ("ref.csv:4", "duplicate time"),
             **{"ref.csv": b"t,q\n0,0\n0.5,0.1\n0.5,0\n"}),
    job_case("csv-ragged-row", CSV_JOB, ("ref.csv:3", "expected 2 columns"),
             **{"ref.csv": b"t,q\n0,0\n0.5,0.1,7\n1.0,0\n"}),
    job_case("csv-one-column", CSV_JOB, ("ref.csv", "time column"),
             **{"ref.csv": b"t\n0\n0.5\n1.0\n"}),
    job_case("csv-one-point", CSV_JOB, ("ref.csv", "at least 2"),
             **{"ref.csv": b"t,q\n0,0\n"}),
    job_case("csv-nul-byte", CSV_JOB, ("ref.csv:3", "column 2", "not a number"),
             **{"ref.csv": b"t,q\n0,0\n0.5,0\x00.1\n1.0,0\n"}),
    # Two points 1e9 s apart resample to 1e11 samples: refused, not attempted.
    job_case("csv-huge-span", CSV_JOB, ("ref.csv", "samples"),
             **{"ref.csv": b"t,q\n0,0\n1e9,1\n"}),
]


def plant_case(cid: str, text: str | bytes, words: tuple[str, ...]) -> Case:
    data = text.encode() if isinstance(text, str) else text
    return Case(cid, "controller",
                ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/out/log.csv"),
                words, {"t.lqt": table_bytes(), "plant.toml": data})


def pedit(old: str, new: str) -> str:
    return edit(old, new, PLANT)


PLANT_CASES = [
    plant_case("plant-empty", "", ("plant.toml", "missing key", "plant.kind")),
    plant_case("plant-binary-garbage", bytes(range(256)) * 4, ("plant.toml", "UTF-8")),
    plant_case("plant-utf16", PLANT.encode("utf-16"), ("plant.toml:1", "UTF-8")),
    plant_case("plant-latin1-comment", pedit("# one", "# Gel\xe4nk one").encode("latin-1"),
               ("plant.toml:1", "UTF-8")),
    plant_case("plant-syntax-error", pedit("zeta = 0.3", "zeta 0.3"), ("plant.toml:6",)),
    plant_case("plant-inline-table", pedit("seed = 1", "seed = {a = 1}"), ("plant.toml:10",)),
    plant_case("plant-unknown-key", pedit("rate_hz = 100.0", "rate = 100.0"),
               ("plant.toml:13", "unknown key controller.rate", "rate_hz")),
    plant_case("plant-missing-key", pedit("rate_hz = 100.0\n", ""),
               ("plant.toml", "missing key controller.rate_hz", "> 0")),
    plant_case("plant-wrong-type", pedit("axes = 1", 'axes = "one"'),
               ("plant.toml:4", "plant.axes", "integer")),
    plant_case("plant-negative", pedit("zeta = 0.3", "zeta = -0.3"),
               ("plant.toml:6", "plant.zeta", "> 0")),
    plant_case("plant-zero-rate", pedit("rate_hz = 100.0", "rate_hz = 0.0"),
               ("plant.toml:13", "controller.rate_hz", "> 0")),
    plant_case("plant-nan", pedit("omega_h = 62.8", "omega_h = nan"),
               ("plant.toml:5", "plant.omega_h", "> 0")),
    plant_case("plant-huge-axes", pedit("axes = 1", "axes = 1000000"),
               ("plant.toml:4", "plant.axes", "1..8")),
    plant_case("plant-unknown-kind", pedit('kind = "hydraulic"', 'kind = "pneumatic"'),
               ("plant.toml:3", "plant.kind", "hydraulic")),
    plant_case("plant-nul-byte", pedit("zeta = 0.3", "zeta = 0.3\x00"), ("plant.toml:6", "NUL")),
    plant_case("plant-unterminated-string", pedit('at_end = "hold"', 'at_end = "hold'),
               ("plant.toml:14", "unterminated string")),
    plant_case("plant-deep-nesting", pedit("axes = 1", "axes = 1\nx0 = " + "[" * 100000
                                          + "]" * 100000), ("plant.toml:5", "nested")),
    plant_case("plant-huge-array", pedit("omega_h = 62.8", "omega_h = [" + ", ".join(
        ["62.8"] * 100000) + "]"), ("plant.toml:5", "plant.omega_h", "100000 values", "1")),
    plant_case("plant-int-overflow", pedit("axes = 1", "axes = 99999999999999999999999"),
               ("plant.toml:4", "64-bit")),
    plant_case("plant-too-many-faults", PLANT + "".join(
        f'\n[[card.fault]]\nkind = "nan"\ntick = {i}\n' for i in range(33)),
        ("plant.toml", "card.fault", "32")),
    plant_case("plant-period-mismatch", pedit("rate_hz = 100.0", "rate_hz = 1000.0"),
               ("t.lqt", "T = 0.01 s", "0.001 s")),
    plant_case("plant-axes-mismatch", pedit("axes = 1", "axes = 3"),
               ("t.lqt", "axes = 1", "configured for 3")),
    Case("plant-not-found", "controller",
         ("--tables", "{d}/t.lqt", "--plant", "{d}/nope.toml", "--log", "{d}/out/log.csv"),
         ("nope.toml", "No such file"), {"t.lqt": table_bytes()}),
    Case("log-under-file", "controller",
         ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/plant.toml/l.csv"),
         ("plant.toml/l.csv", "Not a directory"),
         {"t.lqt": table_bytes(), "plant.toml": PLANT.encode()}),
    Case("log-is-directory", "controller",
         ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/out"),
         ("out", "directory"), {"t.lqt": table_bytes(), "plant.toml": PLANT.encode()}),
    # the log must never overwrite the run's own inputs
    Case("log-onto-tables", "controller",
         ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/t.lqt"),
         ("t.lqt", "--tables"), {"t.lqt": table_bytes(), "plant.toml": PLANT.encode()}),
    Case("log-onto-plant", "controller",
         ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/./plant.toml"),
         ("plant.toml", "--plant"), {"t.lqt": table_bytes(), "plant.toml": PLANT.encode()}),
    Case("log-missing-dir", "controller",
         ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/nodir/l.csv"),
         ("nodir/l.csv", "No such file"),
         {"t.lqt": table_bytes(), "plant.toml": PLANT.encode()}),
]

# `lqtrack run` writes PLANT.toml from the job's [hardware]; its inputs are refused before any
# table, PLANT.toml or log is written.
RUN_CASES = [
    Case("run-bad-hardware", "lqtrack", ("run", "{d}/job.toml", "-o", "{d}/out"),
         ("job.toml", "hardware.at_end", "repeat"),
         {"job.toml": (JOB + '\n[hardware]\nat_end = "loop"\n').encode()}),
    Case("run-nan-noise", "lqtrack", ("run", "{d}/job.toml", "-o", "{d}/out"),
         ("job.toml", "hardware.noise_std", "finite"),
         {"job.toml": (JOB + "\n[hardware]\nnoise_std = nan\n").encode()}),
    Case("run-negative-duration", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/out", "--duration", "-1"),
         ("--duration", "> 0"), {"job.toml": JOB.encode()}),
    Case("run-nan-duration", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/out", "--duration", "nan"),
         ("--duration", "> 0"), {"job.toml": JOB.encode()}),
    Case("run-tables-dir-missing", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/out", "--tables", "{d}/none"),
         ("none", "lqtrack generate"), {"job.toml": JOB.encode()}),
]

# `lqtrack report` reads a run log (docs/runtime-config.md) named <job>-<run>.log.csv.
LOG_HEADER = b"tick,t,fault_code,reaction,r0,y0,ytrue0,u0,uff0\n"


def report_case(cid: str, log: bytes | None, words: tuple[str, ...]) -> Case:
    files: dict[str, bytes | None] = {"job.toml": JOB.encode()}
    if log is not None:
        files["bad-p.log.csv"] = log
    return Case(cid, "lqtrack", ("report", "{d}/bad-p.log.csv", "-o", "{d}/out", "--job",
                                 "{d}/job.toml", "--no-figures"), words, files)


REPORT_CASES = [
    report_case("report-log-missing", None, ("bad-p.log.csv", "No such file")),
    report_case("report-log-empty", b"", ("bad-p.log.csv", "tick,t,fault_code,reaction")),
    report_case("report-log-garbage", bytes(range(256)) * 8, ("bad-p.log.csv", "run log")),
    report_case("report-log-ragged", LOG_HEADER + b"0,0,0,0,0,0,0,0,0\n1,0.01,0,0,0\n",
                ("bad-p.log.csv", "columns", "9")),
    report_case("report-log-text-cell", LOG_HEADER + b"0,0,0,0,0,0,0,0,0\n1,0.01,0,0,0,abc,0,0,0\n",
                ("bad-p.log.csv", "abc")),
]

# Refusals where the output directory does not exist yet: it must not be created (every input
# is checked first). `fresh` is below the case directory, so the snapshot sees it appear.
GOOD_ROWS = b"0,0,0,0,0,0,0,0,0\n1,0.01,0,0,0,0,0,0,0\n"
PNG = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(240)  # past the 128-byte header


def fresh_report_case(cid: str, log: bytes | None, words: tuple[str, ...],
                      name: str = "bad-p.log.csv", **files: bytes | None) -> Case:
    if log is not None:
        files[name] = log
    return Case(cid, "lqtrack", ("report", f"{{d}}/{name}", "-o", "{d}/fresh", "--job",
                                 "{d}/job.toml", "--no-figures"), words,
                {"job.toml": JOB.encode(), **files})


FRESH_OUTPUT_CASES = [
    # read_log: file, 1-based line as in the file, what was expected
    fresh_report_case("fresh-report-log-missing", None, ("bad-p.log.csv", "No such file")),
    fresh_report_case("fresh-report-log-is-directory", None, ("bad-p.log.csv", "directory"),
                      **{"bad-p.log.csv": None}),
    fresh_report_case("fresh-report-log-empty", b"", ("bad-p.log.csv:", "empty file",
                                                      "tick,t,fault_code,reaction")),
    fresh_report_case("fresh-report-log-no-header", GOOD_ROWS,
                      ("bad-p.log.csv:1:", "missing header", "tick,t,fault_code,reaction")),
    fresh_report_case("fresh-report-log-field-count", LOG_HEADER + GOOD_ROWS + b"2,0.02,0,0\n",
                      ("bad-p.log.csv:4:", "4 columns", "expected 9")),
    fresh_report_case("fresh-report-log-not-a-number",
                      LOG_HEADER + GOOD_ROWS + b"2,0.02,0,0,0,0,0,abc,0\r\n",
                      ("bad-p.log.csv:4:", "'abc' in column u0", "not a number")),
    fresh_report_case("fresh-report-log-png", PNG, ("bad-p.log.csv:1:", "0x89", "run log")),
    fresh_report_case("fresh-report-log-is-table", table_bytes(), ("bad-p.log.csv:1:",
                                                                   "run log")),
    # a well-formed log that does not fit the job: named, still nothing created
    fresh_report_case("fresh-report-log-too-short", LOG_HEADER + GOOD_ROWS,
                      ("bad-p.log.csv", "2 rows", "too few")),
    fresh_report_case("fresh-report-log-no-axis-columns",
                      b"tick,t,fault_code,reaction\n" + b"".join(
        f"{k},{k / 100:g},0,0\n".encode() for k in range(10)), ("bad-p.log.csv", "'r0'")),
    Case("fresh-report-job-is-png", "lqtrack",
         ("report", "{d}/bad-p.log.csv", "-o", "{d}/fresh", "--job", "{d}/job.png"),
         ("job.png", "UTF-8"), {"job.png": PNG, "bad-p.log.csv": LOG_HEADER + GOOD_ROWS}),
    # `lqtrack run`: the run names, the reference, the tables directory and the solution are
    # all checked before the output directory is made
    Case("fresh-run-unknown-run", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/fresh", "--run", "nope"), ("job.toml", "'nope'"),
         {"job.toml": JOB.encode()}),
    Case("fresh-run-tables-dir-missing", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/fresh", "--tables", "{d}/none"),
         ("none", "no such directory", "lqtrack generate"), {"job.toml": JOB.encode()}),
    Case("fresh-run-tables-is-file", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/fresh", "--tables", "{d}/t.lqt"),
         ("t.lqt", "--tables", "not a directory"), {"job.toml": JOB.encode(),
                                                   "t.lqt": table_bytes()}),
    Case("fresh-run-tables-missing-run", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/fresh", "--tables", "{d}/tabs"),
         ("tabs/bad-p.lqt", "no table file", "'p'"), {"job.toml": JOB.encode(), "tabs": None}),
    Case("fresh-run-unsolvable", "lqtrack", ("run", "{d}/job.toml", "-o", "{d}/fresh"),
         ("job.toml", "lq", "detectable"),
         {"job.toml": (JOB + '\n[[run]]\nname = "lq"\nlaw = "lq"\nQ = 0.0\n').encode()}),
    Case("fresh-run-duration-zero", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/fresh", "--duration", "0"), ("--duration", "> 0"),
         {"job.toml": JOB.encode()}),
    # an output path that names an existing file: refused before any input is read
    Case("output-is-file-generate", "lqtrack", ("generate", "{d}/job.toml", "-o", "{d}/job.toml"),
         ("job.toml", "-o", "existing file", "directory"), {"job.toml": JOB.encode()}),
    Case("output-is-file-run", "lqtrack", ("run", "{d}/job.toml", "-o", "{d}/t.lqt"),
         ("t.lqt", "-o", "existing file", "directory"),
         {"job.toml": JOB.encode(), "t.lqt": table_bytes()}),
    Case("output-is-file-report", "lqtrack", ("report", "{d}/bad-p.log.csv", "-o", "{d}/job.toml",
                                              "--job", "{d}/job.toml"),
         ("job.toml", "-o", "existing file", "directory"),
         {"job.toml": JOB.encode(), "bad-p.log.csv": LOG_HEADER + GOOD_ROWS}),
    Case("output-is-file-demo", "lqtrack", ("demo", "tr400", "-o", "{d}/job.toml"),
         ("job.toml", "-o", "existing file", "directory"), {"job.toml": JOB.encode()}),
    Case("output-is-file-export-csv", "lqtrack", ("export", "{d}/t.lqt", "--csv", "{d}/t.lqt"),
         ("t.lqt", "--csv", "existing file", "directory"), {"t.lqt": table_bytes()}),
    Case("output-is-dir-export-npz", "lqtrack", ("export", "{d}/t.lqt", "--npz", "{d}/adir"),
         ("adir", "--npz", "directory", "file name"), {"t.lqt": table_bytes(), "adir": None}),
    # the side file of a log: JSON, but not what `lqtrack run` writes
    fresh_report_case("fresh-report-side-file-list", LOG_HEADER + GOOD_ROWS,
                      ("bad-p.run.json", "JSON object", "job_file"),
                      **{"bad-p.run.json": b"[1, 2]\n"}),
    fresh_report_case("fresh-report-side-file-no-run", LOG_HEADER + GOOD_ROWS,
                      ("bad-p.run.json", "JSON object", "run"),
                      **{"bad-p.run.json": b'{"job_file": "job.toml", "job_hash": "0"}\n'}),
    Case("fresh-export-csv-bad-table", "lqtrack", ("export", "{d}/t.png", "--csv", "{d}/fresh"),
         ("t.png", "magic"), {"t.png": PNG}),
]

DAMAGE_WORDS: dict[str, tuple[str, ...]] = {
    "empty": ("0 bytes", "128"),
    "garbage": ("magic",),
    "truncated": ("bytes", "header says"),
    "bitflip": ("CRC-32", "computed"),
    "nan": ("section r", "[17, 0, 0]", "nan"),
    "huge_N": ("N = 1099511627776", "cannot fit"),
    "text": ("magic",),
}
TABLE_ENTRY: dict[str, tuple[str, tuple[str, ...]]] = {
    "inspect": ("lqtrack", ("inspect", "{d}/t.lqt")),
    "check": ("controller", ("--check", "{d}/t.lqt")),
    "tables": ("controller",
               ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/out/l.csv")),
}
TABLE_CASES = [
    Case(f"table-{kind}-{entry}", tool, args, ("t.lqt", *words),
         {"t.lqt": damaged(kind), "plant.toml": PLANT.encode()})
    for kind, words in DAMAGE_WORDS.items() for entry, (tool, args) in TABLE_ENTRY.items()
] + [
    Case(f"table-not-found-{entry}", tool, tuple(a.replace("t.lqt", "nope.lqt") for a in args),
         ("nope.lqt", "No such file"), {"plant.toml": PLANT.encode()})
    for entry, (tool, args) in TABLE_ENTRY.items()
] + [
    # 2^32 + 1 bytes (sparse): refused from the size alone, before anything is read
    Case(f"table-over-4GiB-{entry}", tool, args, ("t.lqt", "4294967297 bytes", "at most"),
         {"t.lqt": (1 << 32) + 1, "plant.toml": PLANT.encode()})
    for entry, (tool, args) in TABLE_ENTRY.items()
] + [
    Case("table-is-directory-check", "controller", ("--check", "{d}/t.lqt"),
         ("t.lqt", "directory"), {"t.lqt": None}),
    Case("table-is-directory-tables", "controller", TABLE_ENTRY["tables"][1],
         ("t.lqt", "directory"), {"t.lqt": None, "plant.toml": PLANT.encode()}),
    Case("table-is-directory-inspect", "lqtrack", ("inspect", "{d}/t.lqt"),
         ("t.lqt", "directory"), {"t.lqt": None}),
    Case("export-npz-missing-dir", "lqtrack",
         ("export", "{d}/t.lqt", "--npz", "{d}/nodir/t.npz"), ("nodir/t.npz", "No such file"),
         {"t.lqt": table_bytes()}),
    Case("export-onto-input", "lqtrack", ("export", "{d}/t.lqt", "--npz", "{d}/t.lqt"),
         ("t.lqt", "same"), {"t.lqt": table_bytes()}),
    Case("export-csv-under-file", "lqtrack",
         ("export", "{d}/t.lqt", "--csv", "{d}/t.lqt/csv"), ("t.lqt/csv", "Not a directory"),
         {"t.lqt": table_bytes()}),
]

GOOD_RUN = ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/out/l.csv")
GOOD_FILES = {"t.lqt": table_bytes(), "plant.toml": PLANT.encode()}


def flag_case(cid: str, extra: tuple[str, ...], words: tuple[str, ...],
              base: tuple[str, ...] = GOOD_RUN) -> Case:
    return Case(cid, "controller", (*base, *extra), words, GOOD_FILES)


FLAG_CASES = [
    flag_case("flag-unknown", ("--bogus",), ("unknown option", "--bogus")),
    flag_case("flag-stray-argument", ("extra.csv",), ("unexpected argument", "extra.csv")),
    flag_case("flag-duration-negative", ("--duration", "-5"), ("--duration", "> 0")),
    flag_case("flag-duration-zero", ("--duration", "0"), ("--duration", "> 0")),
    flag_case("flag-duration-nan", ("--duration", "nan"), ("--duration", "> 0")),
    flag_case("flag-duration-text", ("--duration", "ten"), ("--duration", "ten", "seconds")),
    flag_case("flag-duration-huge", ("--duration", "1e300"), ("--duration", "2^40 ticks")),
    flag_case("flag-stats-zero", ("--stats-interval", "0"), ("--stats-interval", "> 0")),
    flag_case("flag-value-missing", ("--duration",), ("--duration", "needs a value")),
    flag_case("flag-given-twice", ("--plant", "{d}/plant.toml"), ("--plant", "twice")),
    flag_case("flag-missing-plant", (), ("missing --plant",),
              base=("--tables", "{d}/t.lqt", "--log", "{d}/out/l.csv")),
    flag_case("flag-missing-log", (), ("missing --log",),
              base=("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml")),
    flag_case("flag-check-with-run-flags", (), ("--check",),
              base=("--check", "{d}/t.lqt", "--log", "{d}/out/l.csv")),
    Case("cli-unknown-command", "lqtrack", ("frobnicate",), ("frobnicate", "generate")),
    Case("cli-unknown-option", "lqtrack", ("inspect", "{d}/t.lqt", "--bogus"), ("--bogus",),
         {"t.lqt": table_bytes()}),
    Case("cli-missing-output", "lqtrack", ("generate", "{d}/job.toml"), ("-o",),
         {"job.toml": JOB.encode()}),
    Case("cli-bad-dtype", "lqtrack", ("generate", "{d}/job.toml", "-o", "{d}/out", "--dtype",
                                      "float16"), ("--dtype", "float16", "float32"),
         {"job.toml": JOB.encode()}),
    Case("cli-demo-unknown", "lqtrack", ("demo", "tr4000", "-o", "{d}/out"),
         ("tr4000", "tr400")),
    Case("demo-output-under-file", "lqtrack", ("demo", "tr400", "-o", "{d}/job.toml/demo"),
         ("job.toml/demo", "Not a directory"), {"job.toml": JOB.encode()}),
    Case("cli-run-duration-text", "lqtrack",
         ("run", "{d}/job.toml", "-o", "{d}/out", "--duration", "ten"), ("--duration", "ten"),
         {"job.toml": JOB.encode()}),
    # lqtrack-controller as a user gets it wrong: each flag without its value, or with the next
    # flag as its value; each flag twice; numbers of seconds that give no tick, too many, or are
    # not plain decimals; a PLANT.toml that is a directory.
    *(flag_case(f"flag-{f[2:]}-value-missing", (f,), (f, "needs a value"))
      for f in ("--tables", "--plant", "--log", "--check", "--stats-interval")),
    flag_case("flag-value-is-a-flag", (), ("--tables", "needs a value", "'--plant'"),
              base=("--tables", "--plant", "{d}/plant.toml", "--log", "{d}/out/l.csv")),
    *(flag_case(f"flag-{f[2:]}-twice", (f, v, f, v), (f, "given twice"))
      for f, v in (("--duration", "1"), ("--stats-interval", "1"), ("--log", "{d}/out/m.csv"))),
    flag_case("flag-check-twice", (), ("--check", "given twice"),
              base=("--check", "{d}/t.lqt", "--check", "{d}/t.lqt")),
    flag_case("flag-duration-inf", ("--duration", "inf"), ("--duration 'inf'", "finite")),
    flag_case("flag-duration-hex", ("--duration", "0x10"), ("--duration '0x10'", "> 0")),
    flag_case("flag-duration-blank", ("--duration", " 1"), ("--duration ' 1'", "> 0")),
    flag_case("flag-duration-no-tick", ("--duration", "1e-9"),
              ("--duration '1e-9'", "1 to 2^40 ticks at 100 Hz", "controller.rate_hz")),
    flag_case("flag-stats-huge", ("--stats-interval", "1e300"),
              ("--stats-interval '1e300'", "1 to 2^40 ticks at 100 Hz")),
    flag_case("flag-stats-no-tick", ("--stats-interval", "0.001"),
              ("--stats-interval '0.001'", "1 to 2^40 ticks at 100 Hz")),
    Case("plant-is-directory", "controller",
         ("--tables", "{d}/t.lqt", "--plant", "{d}/plant.toml", "--log", "{d}/out/l.csv"),
         ("plant.toml", "is a directory", "TOML file"),
         {"t.lqt": table_bytes(), "plant.toml": None}),
]

CASES = (JOB_CASES + CSV_CASES + PLANT_CASES + RUN_CASES + REPORT_CASES + TABLE_CASES
         + FLAG_CASES + FRESH_OUTPUT_CASES)
assert len({c.id for c in CASES}) == len(CASES)

# ---------------------------------------------------------------------------- running


@dataclass
class Outcome:
    case: Case
    dir: Path
    returncode: int
    stderr: str
    stdout: str
    before: dict[str, str]
    after: dict[str, str]


def snapshot(d: Path) -> dict[str, str]:
    """Every path below d (hidden ones included) -> a digest of its content ('dir' for dirs;
    size and mtime for the sparse multi-GB files, which are not read)."""
    out = {}
    for p in sorted(d.rglob("*")):
        rel, st = str(p.relative_to(d)), p.stat()
        if p.is_dir():
            out[rel] = "dir"
        elif st.st_size > 1 << 24:
            out[rel] = f"{st.st_size}:{st.st_mtime_ns}"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def prepare(case: Case, d: Path) -> list[str]:
    d.mkdir(parents=True)
    (d / "out").mkdir()
    for name, data in case.files.items():
        if data is None:
            (d / name).mkdir()
        elif isinstance(data, int):  # a sparse file of that many bytes (no disk space used)
            with open(d / name, "wb") as f:
                f.truncate(data)
        else:
            (d / name).write_bytes(data)
    exe = LQTRACK if case.tool == "lqtrack" else CONTROLLER
    return [exe, *(a.replace("{d}", str(d)) for a in case.args)]


def execute(case: Case, d: Path, exe_override: str | None = None,
            env: dict[str, str] | None = None) -> Outcome:
    argv = prepare(case, d)
    if exe_override:
        argv[0] = exe_override
    before = snapshot(d)
    proc = subprocess.run(argv, capture_output=True, text=True, errors="replace",
                          timeout=TIMEOUT, cwd=d, env=env, stdin=subprocess.DEVNULL)
    return Outcome(case, d, proc.returncode, proc.stderr, proc.stdout, before, snapshot(d))


def check_refused(o: Outcome) -> None:
    c = o.case
    err = o.stderr.rstrip("\n")
    where = f"{c.id}: exit {o.returncode}, stderr:\n{o.stderr[-3000:]}"
    assert "Traceback" not in err, where
    assert o.returncode == 2, where
    assert err and "\n" not in err, f"not one line: {where}"
    # the words must be in the message itself, not in the case directory's name
    missing = [w for w in c.words if w not in err.replace(str(o.dir), "<dir>")]
    assert not missing, f"message lacks {missing}: {where}"
    new = sorted(set(o.after) - set(o.before))
    changed = sorted(k for k in o.before if o.after.get(k) != o.before[k])
    assert not new and not changed, f"{c.id}: left behind {new}, changed {changed}"


def execute_batch(cases: list[Case], root: Path) -> list[Outcome]:
    """The `lqtrack` cases through cli_batch.run_many: the same cli.main as the installed
    executable, without a start-up per case."""
    commands, before = [], []
    for c in cases:
        commands.append((prepare(c, root / c.id)[1:], root / c.id))
        before.append(snapshot(root / c.id))
    procs = run_many(commands, root / "batch")
    return [Outcome(c, root / c.id, p.returncode, p.stderr, p.stdout, b, snapshot(root / c.id))
            for c, p, b in zip(cases, procs, before, strict=True)]


@pytest.fixture(scope="module")
def outcomes(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
             ) -> dict[str, Outcome]:
    """Run every selected case of this module at once. The first `lqtrack` case of each
    command runs the installed executable; the other `lqtrack` cases share two processes
    (cli_batch.run_many: the same main, each case with its own directory and descriptors),
    beside the `lqtrack-controller` cases."""
    wanted = {item.callspec.params["case"].id for item in request.session.items
              if getattr(item, "callspec", None) and isinstance(
                  item.callspec.params.get("case"), Case)}
    root = tmp_path_factory.mktemp("bad_input")
    todo = [c for c in CASES if c.id in wanted]
    own, batched, seen = [], [], set()
    for c in todo:
        key = (c.tool, c.args[0])
        (own if c.tool != "lqtrack" or key not in seen else batched).append(c)
        seen.add(key)
    with ThreadPoolExecutor(max_workers=3) as pool:
        batch = pool.submit(execute_batch, batched, root)
        done = list(pool.map(lambda c: execute(c, root / c.id), own))
    return {o.case.id: o for o in done + batch.result()}


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_refused(case: Case, outcomes: dict[str, Outcome]) -> None:
    check_refused(outcomes[case.id])


def test_matrix_size() -> None:
    assert len(CASES) >= 40


# read_log itself: the whole one-line message, file:line as in the file (CRLF rows too)
READ_LOG_CASES = {
    "empty": (b"", "{p}: empty file, expected an lqtrack run log with the header "
              "'tick,t,fault_code,reaction,...'"),
    "blank-lines-only": (b"\n\r\n\n", "{p}: empty file, expected an lqtrack run log with the "
                         "header 'tick,t,fault_code,reaction,...'"),
    "no-header": (GOOD_ROWS, "{p}:1: missing header line, expected "
                  "'tick,t,fault_code,reaction,...' before the first row"),
    "other-csv": (b"time,pos\n0,1\n", "{p}:1: not an lqtrack run log (header starts "
                  "'time,pos', expected 'tick,t,fault_code,reaction')"),
    "field-count": (LOG_HEADER + GOOD_ROWS + b"2,0.02,0,0,0,0,0,0,0,7\n",
                    "{p}:4: 10 columns, expected 9 as in the header"),
    "text-cell": (LOG_HEADER.replace(b"\n", b"\r\n") + b"0,0,0,0,0,0,0,0,0\r\n"
                  b"1,0.01,0,0,0,0,0,abc,0\r\n", "{p}:3: 'abc' in column u0 is not a number"),
    "empty-cell": (LOG_HEADER + b"0,0,0,0,,0,0,0,0\n", "{p}:2: '' in column r0 is not a number"),
    "nul-in-cell": (LOG_HEADER + b"0,0,0,0,0,0\x00.5,0,0,0\n",
                    "{p}:2: '0\\x00.5' in column y0 is not a number"),
    "fractional-status": (LOG_HEADER + GOOD_ROWS.replace(b"1,0.01,0", b"1,0.01,0.5"),
                          "{p}:3: '0.5' in column fault_code is not an integer"),
    "non-ascii": (LOG_HEADER + GOOD_ROWS + "2,0.02,0,0,0,0,0,0,0 \u00b5\n".encode(),
                  "{p}:4: not an lqtrack run log (byte 0xc2 is not ASCII text; expected the "
                  "header 'tick,t,fault_code,reaction,...')"),
    "repeated-column": (b"tick,t,fault_code,reaction,r0,r0\n", "{p}:1: header names column 'r0' "
                        "twice"),
    "unnamed-column": (b"tick,t,fault_code,reaction,,u0\n", "{p}:1: header column 5 has no name"),
}


@pytest.mark.parametrize("kind", list(READ_LOG_CASES))
def test_read_log_message(kind: str, tmp_path: Path) -> None:
    from lqtrack.errors import InputError
    from lqtrack.run.runner import read_log

    data, message = READ_LOG_CASES[kind]
    path = tmp_path / "log.csv"
    path.write_bytes(data)
    with pytest.raises(InputError) as info:
        read_log(path)
    assert str(info.value) == message.format(p=path)


def test_read_log_reads_what_the_contract_allows(tmp_path: Path) -> None:
    """The positive control of the cases above: CRLF, no final newline, nan/inf cells (a
    sensor fault logs them) and a header-only log (no ticks run)."""
    from lqtrack.run.runner import read_log

    path = tmp_path / "log.csv"
    path.write_bytes(LOG_HEADER.replace(b"\n", b"\r\n") + b"0,0,0,0,0.5,nan,0,-inf,0\r\n"
                     b"1,0.01,300,1,0.25,1e-3,0,0,0")
    log = read_log(path)
    assert list(log) == LOG_HEADER.decode().strip().split(",")
    assert log["tick"].dtype == np.int64 and log["tick"].tolist() == [0, 1]
    assert log["fault_code"].tolist() == [0, 300] and log["reaction"].tolist() == [0, 1]
    assert log["r0"].tolist() == [0.5, 0.25] and np.isnan(log["y0"][0])
    assert log["u0"][0] == -np.inf and log["y0"][1] == 1e-3
    path.write_bytes(LOG_HEADER)
    assert all(len(v) == 0 for v in read_log(path).values())


# ---------------------------------------------------------------------------- positive controls


def test_base_inputs_are_accepted(tmp_path: Path) -> None:
    """The unedited job, CSV job, table and PLANT.toml go through, so every refusal above is
    caused by its edit."""
    (tmp_path / "job.toml").write_text(JOB)
    (tmp_path / "csv.toml").write_text(CSV_JOB)
    (tmp_path / "ref.csv").write_text(CSV)
    (tmp_path / "t.lqt").write_bytes(table_bytes())
    (tmp_path / "plant.toml").write_text(PLANT)
    runs = [
        [LQTRACK, "generate", "job.toml", "-o", "out1"],
        [LQTRACK, "generate", "csv.toml", "-o", "out2"],
        [LQTRACK, "inspect", "t.lqt"],
        [CONTROLLER, "--check", "t.lqt", "--plant", "plant.toml"],
        [CONTROLLER, "--tables", "t.lqt", "--plant", "plant.toml", "--log", "l.csv",
         "--duration", "1.5"],
    ]
    with ThreadPoolExecutor(max_workers=4) as pool:
        procs = list(pool.map(lambda a: subprocess.run(a, capture_output=True, text=True,
                                                       cwd=tmp_path, timeout=TIMEOUT), runs))
    for argv, p in zip(runs, procs, strict=True):
        assert p.returncode == 0, f"{argv}: {p.stderr}"
    assert (tmp_path / "out1" / "bad-p.lqt").is_file()
    assert (tmp_path / "out2" / "bad-p.lqt").is_file()
    rows = (tmp_path / "l.csv").read_text().splitlines()
    assert len(rows) == 1 + 150  # header + round(1.5 s * 100 Hz) ticks


# ---------------------------------------------------------------------------- under sanitizers
# The same executable built with ASan+UBSan (tests/conftest.py): a few representative refusals
# and injected runtime faults, so the sanitizers see the parsing and fault paths.

SANITIZED = ["plant-utf16", "plant-inline-table", "plant-deep-nesting", "plant-huge-array",
             "plant-too-many-faults", "plant-nan",
             "table-garbage-tables", "table-huge_N-check", "table-nan-tables",
             "table-truncated-check", "flag-duration-huge", "flag-value-missing",
             "log-under-file"]


def _sanitizer_clean(stderr: str) -> None:
    for marker in ("AddressSanitizer", "LeakSanitizer", "runtime error:", "UndefinedBehavior"):
        assert marker not in stderr, stderr[-4000:]


@pytest.mark.parametrize("cid", SANITIZED)
def test_refused_under_sanitizers(cid: str, sanitizer_build: Path, tmp_path: Path) -> None:
    case = next(c for c in CASES if c.id == cid)
    o = execute(case, tmp_path / "case", str(sanitizer_build / "lqtrack-controller"),
                SANITIZER_ENV)
    _sanitizer_clean(o.stderr)
    check_refused(o)


# Injected runtime faults (docs/faults.md), each with its PLANT.toml additions: `card` (the
# injection), `controller` and `faults` keys, the reaction asked for, the status code and
# reaction code (1 zero, 2 hold, 3 stop) the log must show, the tick it must be detected at
# (None: not predicted here, tests/test_runtime_faults.py pins it) and the tick offset at which
# the reaction takes over (docs/faults.md, "starts": saturation acts from the next tick).
POST = 0.2  # s of post_fault_time: the log ends POST after the fault tick


@dataclass(frozen=True)
class Fault:
    card: str = ""
    controller: str = ""
    faults: str = ""
    reaction: str = "zero"
    status: int = 0
    code: int = 1
    tick: int | None = None
    starts: int = 0
    flags: tuple[str, ...] = ()


FAULTS = {
    # NaN read at tick 50: a sensor fault at that very tick
    "sensor": Fault(card='kind = "nan"\ntick = 50\nchannel = 0', status=300, tick=50),
    # stale samples from tick 60 with 2 tolerated: the third, tick 62, is the dropout
    "dropout": Fault(card='kind = "stale"\ntick = 60\nticks = 10', faults="dropout_limit = 2",
                     reaction="hold", status=301, code=2, tick=62),
    # at_end = "stop" and a run longer than the N = 200 rows: tick 200 is the end of tables
    "end_of_tables": Fault(controller='at_end = "stop"', reaction="stop", status=304, code=3,
                           tick=200),
    # u_max far below what the ramp needs: at the limit for more than 0.1 s
    "saturation": Fault(controller="u_max = 0.001", faults="saturation_time = 0.1",
                        status=303, starts=1),
    # --realtime with a 50 ms bus stall at tick 20 and no missed deadline tolerated (the tick
    # is not pinned: on a loaded machine a deadline may be missed before the stall)
    "overrun": Fault(card="[[card.stall]]\ntick = 20\nseconds = 0.05", status=305, starts=1,
                     flags=("--realtime",)),
}


def fault_plant(f: Fault) -> str:
    text = edit('at_end = "hold"\n', f.controller + "\n" if f.controller else 'at_end = "hold"\n',
                PLANT)
    text += f'\n[faults]\nreaction = "{f.reaction}"\npost_fault_time = {POST}\n{f.faults}\n'
    if f.card.startswith("[["):
        return text + f"\n{f.card}\n"
    return text + (f"\n[[card.fault]]\n{f.card}\n" if f.card else "")


@pytest.mark.parametrize("kind", list(FAULTS))
def test_fault_under_sanitizers(kind: str, sanitizer_build: Path, tmp_path: Path) -> None:
    """An injected fault: exit 3 with one line naming the tick, the log kept and complete (the
    fault's status from the fault tick on, with its reaction), nothing else written."""
    f = FAULTS[kind]
    (tmp_path / "t.lqt").write_bytes(table_bytes())
    (tmp_path / "plant.toml").write_text(fault_plant(f))
    proc = subprocess.run([str(sanitizer_build / "lqtrack-controller"), "--tables", "t.lqt",
                           "--plant", "plant.toml", "--log", "l.csv", "--duration", "3",
                           *f.flags],
                          capture_output=True, text=True, cwd=tmp_path, env=SANITIZER_ENV,
                          timeout=TIMEOUT)
    _sanitizer_clean(proc.stderr)
    assert proc.returncode == 3, proc.stderr
    err = proc.stderr.rstrip("\n")
    if "--realtime" in f.flags:  # its report comes first: one JSON line (runtime-config.md)
        report, err = err.split("\n", 1)
        assert json.loads(report)["realtime"]["missed_deadlines"] >= 1, report
    assert "\n" not in err and "fault at tick " in err, err
    k = int(err.split("fault at tick ")[1].split()[0])
    if f.tick is not None:
        assert k == f.tick, err
    assert f"reaction: {f.reaction}" in err, err
    rows = [r.split(",") for r in (tmp_path / "l.csv").read_text().splitlines()[1:]]
    assert [int(r[0]) for r in rows] == list(range(len(rows)))
    assert all(int(r[2]) == 0 and int(r[3]) == 0 for r in rows[:k])
    assert all(int(r[2]) == f.status and int(r[3]) == f.code for r in rows[k:]), rows[k]
    if f.code == 1:  # zero: every output written once the reaction acts is 0
        assert all(float(r[7]) == 0.0 for r in rows[k + f.starts:])
    assert len(rows) == k + 1 + round(POST / T)  # the fault tick, then post_fault_time
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.csv", "plant.toml", "t.lqt"]
