"""Start the compiled controller, ``lqtrack-controller``, and read its per-tick log.

The executable, not the bindings, is what a user deploys, so end-to-end runs go through it.
The log (docs/runtime-config.md) has the header ``tick,t,fault_code,reaction`` and
per axis ``r{j},y{j},ytrue{j},u{j},uff{j}`` (the arm adds ``q{i},tau{i}``), numbers as
``%.17g``; a run ended by a signal has the last line ``# truncated: REASON``.

The controller is a child process that never outlives its parent: SIGINT and SIGTERM to this
process are forwarded to it, the kernel sends it SIGTERM if this process dies
(PR_SET_PDEATHSIG), and every exit path of run_controller waits for it.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import sysconfig
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from lqtrack.errors import EXIT_FAULT, EXIT_SIGNAL, InputError, RuntimeFault
from lqtrack.files import MAX_LOG_BYTES, read_input

EXECUTABLE = "lqtrack-controller"
INTEGER_COLUMNS = ("tick", "fault_code", "reaction")
FORWARDED_SIGNALS = (signal.SIGINT, signal.SIGTERM)
TRUNCATED_PREFIX = "# truncated: "
_PR_SET_PDEATHSIG = 1
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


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


def child_setup(parent: int) -> None:
    """In the forked child before exec: die with the parent (Linux), and if the parent is
    already gone (it died between fork and prctl), do not start at all."""
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(EXIT_SIGNAL + signal.SIGTERM)


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _run_child(cmd: list[str]) -> tuple[subprocess.CompletedProcess[str], int]:
    """Run cmd to completion; returns the process and the signal forwarded to it (0: none)."""
    received: list[int] = []
    previous: dict[int, Any] = {}
    proc: subprocess.Popen[str] | None = None

    def forward(signum: int, _frame: FrameType | None) -> None:
        received.append(signum)
        if proc is not None and proc.poll() is None:
            proc.send_signal(signum)

    main = threading.current_thread() is threading.main_thread()
    try:
        if main:  # handlers can only be set in the main thread
            for sig in FORWARDED_SIGNALS:
                previous[sig] = signal.signal(sig, forward)
        parent = os.getpid()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: child_setup(parent))
        if received:  # a signal between installing the handlers and the child's start
            proc.send_signal(received[0])
        out, err = proc.communicate()
        return subprocess.CompletedProcess(cmd, proc.returncode, out, err), \
            received[0] if received else 0
    finally:
        if proc is not None and proc.poll() is None:  # an exception on the way: no orphan
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)


def realtime_report(stderr: str) -> dict[str, Any] | None:
    """The ``{"realtime": {...}}`` line a --realtime run prints on stderr, or None."""
    for line in stderr.splitlines():
        if line.startswith('{"realtime"'):
            try:
                report = json.loads(line)["realtime"]
            except (ValueError, KeyError, TypeError):
                return None
            return report if isinstance(report, dict) else None
    return None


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
    non-zero exit; ``exc.returncode`` is its exit code (docs/exit-codes.md): 2 refused input,
    3 a faulted run (the log is still written and shows the fault), 4 an output could not be
    written, 128 + n stopped by signal n (SIGINT or SIGTERM to this process is forwarded to the
    controller, which keeps the log marked truncated).
    """
    cmd = [str(find_controller()), "--tables", os.fspath(tables), "--plant", os.fspath(plant)]
    if log is not None:
        cmd += ["--log", os.fspath(log)]
    if duration is not None:
        cmd += ["--duration", repr(float(duration))]
    if realtime:
        cmd.append("--realtime")
    cmd += [str(a) for a in extra]
    proc, forwarded = _run_child(cmd)
    code = proc.returncode
    if code < 0:  # killed by a signal it could not handle (SIGKILL, ...)
        code = EXIT_SIGNAL - code
    if forwarded and code in (0, EXIT_FAULT):  # it had finished when the signal came
        code = EXIT_SIGNAL + forwarded
    if code != 0:
        reason = _reason(proc.stderr, code)
        stopped = f"{EXECUTABLE}: stopped by "
        for line in proc.stderr.splitlines():  # a fault (the last line) before the signal
            if line.startswith(stopped) and not reason.startswith("stopped by "):
                reason = f"{line[len(EXECUTABLE) + 2:]}; {reason}"
        if proc.returncode < 0:
            reason = f"{EXECUTABLE} was killed by {signal_name(-proc.returncode)}"
        elif forwarded and proc.returncode in (0, EXIT_FAULT):
            reason = f"stopped by {signal_name(forwarded)} after the run had ended" + (
                f": {reason}" if proc.returncode else "")
        exc = RuntimeFault(reason, code)
        exc.stderr = proc.stderr  # type: ignore[attr-defined]
        exc.stdout = proc.stdout  # type: ignore[attr-defined]
        raise exc
    return proc


class RunLog(dict[str, np.ndarray]):
    """The columns of a run log by name; ``truncated`` is the reason from the log's last line
    ``# truncated: REASON`` when a signal cut the run short, else None; ``preamble`` the text of
    the ``# ...`` lines before the header (both plant models of a model_mismatch run)."""

    preamble: tuple[str, ...] = ()
    truncated: str | None = None
    non_finite: str | None = None  # set by measurable(): where the measured columns stop
    first_line: int = 2            # the file line of the first row


def measurable(log: RunLog, prefixes: tuple[str, ...] = ("t", "r", "ytrue", "u")) -> RunLog:
    """The rows before the first non-finite value of a measured column (t, r*, ytrue*, u*: a
    diverged plant's truth), with ``.non_finite`` saying where; the log itself when all are
    finite. The measured y may be NaN (a failed sensor): the metrics do not read it."""
    cols = [c for c in log if c == "t" or re.fullmatch(r"(r|ytrue|u)\d+", c)]
    cols = [c for c in cols if c.rstrip("0123456789") in prefixes]
    bad = [(int(np.argmin(np.isfinite(log[c]))), c) for c in cols
           if not np.all(np.isfinite(log[c]))]
    if not bad:
        return log
    k, c = min(bad)
    out = RunLog({name: col[:k] for name, col in log.items()})
    out.preamble, out.truncated, out.first_line = log.preamble, log.truncated, log.first_line
    out.non_finite = (f"line {k + log.first_line}: column {c} is {float(log[c][k])!r}; the "
                      "rows from there on are left out")
    return out


LOG_HEADER = "tick,t,fault_code,reaction"
# Before the columns were named for what they hold; such logs are read with the new names.
_OLD_HEADER = "tick,t,status,fault"


def read_log(path: str | os.PathLike[str]) -> RunLog:
    """Columns of a per-tick log by name: float64 arrays, int64 for tick, fault_code and
    reaction; ``.truncated`` says whether (and why) the run was cut short.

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
    # "# ..." lines before the header: the preamble (both plant models with model_mismatch)
    lead = 0
    while lead < len(lines) - 1 and lines[lead].startswith("#"):
        lead += 1
    out = RunLog()
    out.preamble = tuple(line.rstrip("\r")[1:].strip() for line in lines[:lead])
    names = _header(p, lines[lead].rstrip("\r"), lead + 1)
    body = [line.rstrip("\r") for line in lines[lead + 1:]]  # CRLF rows too
    truncated = None
    if body and body[-1].startswith(TRUNCATED_PREFIX):
        truncated = body.pop()[len(TRUNCATED_PREFIX):].strip() or "no reason given"
    for i, line in enumerate(body):
        if line.count(",") != len(names) - 1:
            raise InputError(f"{p}:{i + lead + 2}: {line.count(',') + 1} columns, expected "
                             f"{len(names)} as in the header")
    try:  # numpy's C parser for the usual, valid log; Python's float() to name a bad cell
        rows = (np.loadtxt(body, delimiter=",", comments=None, dtype=np.float64, ndmin=2)
                if body else np.zeros((0, len(names))))
    except ValueError:
        rows = _parse_rows(p, names, body, lead + 2)
    out.truncated = truncated
    out.first_line = lead + 2
    for j, name in enumerate(names):
        col = np.ascontiguousarray(rows[:, j])
        if name in INTEGER_COLUMNS:
            whole = np.isfinite(col) & (col == np.round(col))
            if not whole.all():
                i = int(np.argmin(whole))
                raise InputError(f"{p}:{i + lead + 2}: {body[i].split(',')[j][:40]!r} in column "
                                 f"{name} is not an integer")
            col = col.astype(np.int64)
        out[name] = col
    return out


def _header(p: Path, header: str, line: int = 1) -> list[str]:
    """The header line's column names, checked: the first four, no blank or repeated."""
    names = header.split(",")
    if names[:4] == _OLD_HEADER.split(","):
        names[2:4] = LOG_HEADER.split(",")[2:4]
    if names[:4] != LOG_HEADER.split(","):
        if all(_is_number(v) for v in names):
            raise InputError(f"{p}:{line}: missing header line, expected '{LOG_HEADER},...' "
                             "before the first row")
        raise InputError(f"{p}:{line}: not an lqtrack run log (header starts {header[:40]!r}, "
                         f"expected '{LOG_HEADER}')")
    seen: set[str] = set()
    for k, name in enumerate(names):
        if not name.strip():
            raise InputError(f"{p}:{line}: header column {k + 1} has no name")
        if name in seen:
            raise InputError(f"{p}:{line}: header names column {name!r} twice")
        seen.add(name)
    return names


def _parse_rows(p: Path, names: list[str], body: list[str], first: int = 2) -> np.ndarray:
    """The rows by float(); raises InputError at the first cell that is not a number."""
    rows = np.empty((len(body), len(names)))
    for i, line in enumerate(body):
        for j, v in enumerate(line.split(",")):
            try:
                rows[i, j] = float(v)
            except ValueError:
                raise InputError(f"{p}:{i + first}: {v[:40]!r} in column {names[j]} is not a "
                                 "number") from None
    return rows


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True
