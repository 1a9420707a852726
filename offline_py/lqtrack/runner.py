"""Start the compiled controller, ``lqtrack-controller``, and read its per-tick log.

The executable, not the bindings, is what a user deploys, so end-to-end runs go through it.
The log (contract C, docs/runtime-config.md) has the header ``tick,t,status,fault`` and per
axis ``r{j},y{j},ytrue{j},u{j},uff{j}`` (the arm adds ``q{i},tau{i}``), numbers as ``%.17g``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sysconfig
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import InputError, RuntimeFault
from .files import MAX_LOG_BYTES, read_input

EXECUTABLE = "lqtrack-controller"
INTEGER_COLUMNS = ("tick", "status", "fault")


def find_controller() -> Path:
    """Path of ``lqtrack-controller``: the running interpreter's scripts directory first (where
    ``pip install`` put it beside this package), then PATH."""
    scripts = sysconfig.get_path("scripts")
    if scripts:
        candidate = Path(scripts) / EXECUTABLE
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    found = shutil.which(EXECUTABLE)
    if found:
        return Path(found)
    raise RuntimeFault(
        f"{EXECUTABLE} not found in {scripts or 'the scripts directory'} or on PATH: "
        "install lqtrack with pip (it builds the executable)"
    )


def _reason(stderr: str, returncode: int) -> str:
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    if not lines:
        return f"{EXECUTABLE} exited with status {returncode} and no message"
    last = lines[-1]
    prefix = f"{EXECUTABLE}: "
    return last[len(prefix):] if last.startswith(prefix) else last


def run_controller(
    tables: str | os.PathLike[str],
    plant: str | os.PathLike[str],
    log: str | os.PathLike[str] | None,
    *,
    duration: float | None = None,
    realtime: bool = False,
    extra: Sequence[str] = (),
) -> subprocess.CompletedProcess[str]:
    """Run the tables on the emulated hardware of ``plant`` (PLANT.toml) and write ``log``.

    Returns the completed process (stdout holds ``--stats-interval`` lines, stderr the
    ``--realtime`` report). Raises RuntimeFault with the executable's one-line reason on any
    non-zero exit: a refused input (exit 2) or a faulted run (exit 3, the log is still written
    and shows the fault); ``exc.returncode`` tells them apart.
    """
    cmd = [str(find_controller()), "--tables", os.fspath(tables), "--plant", os.fspath(plant)]
    if log is not None:
        cmd += ["--log", os.fspath(log)]
    if duration is not None:
        cmd += ["--duration", repr(float(duration))]
    if realtime:
        cmd.append("--realtime")
    cmd += [str(a) for a in extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        exc = RuntimeFault(_reason(proc.stderr, proc.returncode))
        exc.returncode = proc.returncode  # type: ignore[attr-defined]
        exc.stderr = proc.stderr  # type: ignore[attr-defined]
        exc.stdout = proc.stdout  # type: ignore[attr-defined]
        raise exc
    return proc


LOG_HEADER = "tick,t,status,fault"


def read_log(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Columns of a per-tick log by name: float64 arrays, int64 for tick, status and fault.

    Raises InputError naming the file, the line (1-based, as in the file) and what was
    expected for an unreadable, empty, non-ASCII or malformed log.
    """
    p = Path(path)
    raw = read_input(p, "run log", MAX_LOG_BYTES)  # a regular file, size-bounded
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(f"{p}:{line}: not an lqtrack run log (byte 0x{raw[exc.start]:02x} is "
                         f"not ASCII text; expected the header '{LOG_HEADER},...')") from None
    lines = text.split("\n")
    while lines and not lines[-1].strip():  # the final newline (and blank lines after it)
        lines.pop()
    if not lines:
        raise InputError(f"{p}: empty file, expected an lqtrack run log with the header "
                         f"'{LOG_HEADER},...'")
    names = _header(p, lines[0].rstrip("\r"))
    body = [line.rstrip("\r") for line in lines[1:]]  # CRLF rows too
    for i, line in enumerate(body):
        if line.count(",") != len(names) - 1:
            raise InputError(f"{p}:{i + 2}: {line.count(',') + 1} columns, expected "
                             f"{len(names)} as in the header")
    try:  # numpy's C parser for the usual, valid log; Python's float() to name a bad cell
        rows = (np.loadtxt(body, delimiter=",", comments=None, dtype=np.float64, ndmin=2)
                if body else np.zeros((0, len(names))))
    except ValueError:
        rows = _parse_rows(p, names, body)
    out: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        col = np.ascontiguousarray(rows[:, j])
        if name in INTEGER_COLUMNS:
            whole = np.isfinite(col) & (col == np.round(col))
            if not whole.all():
                i = int(np.argmin(whole))
                raise InputError(f"{p}:{i + 2}: {body[i].split(',')[j][:40]!r} in column "
                                 f"{name} is not an integer")
            col = col.astype(np.int64)
        out[name] = col
    return out


def _header(p: Path, header: str) -> list[str]:
    """The column names of line 1, checked: the contract's first four, no blank or repeated."""
    names = header.split(",")
    if names[:4] != LOG_HEADER.split(","):
        if all(_is_number(v) for v in names):
            raise InputError(f"{p}:1: missing header line, expected '{LOG_HEADER},...' "
                             "before the first row")
        raise InputError(f"{p}:1: not an lqtrack run log (header starts {header[:40]!r}, "
                         f"expected '{LOG_HEADER}')")
    seen: set[str] = set()
    for k, name in enumerate(names):
        if not name.strip():
            raise InputError(f"{p}:1: header column {k + 1} has no name")
        if name in seen:
            raise InputError(f"{p}:1: header names column {name!r} twice")
        seen.add(name)
    return names


def _parse_rows(p: Path, names: list[str], body: list[str]) -> np.ndarray:
    """The rows by float(); raises InputError at the first cell that is not a number."""
    rows = np.empty((len(body), len(names)))
    for i, line in enumerate(body):
        for j, v in enumerate(line.split(",")):
            try:
                rows[i, j] = float(v)
            except ValueError:
                raise InputError(f"{p}:{i + 2}: {v[:40]!r} in column {names[j]} is not a "
                                 "number") from None
    return rows


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True
