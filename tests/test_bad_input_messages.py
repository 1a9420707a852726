"""Messages a user can act on (issue 11, section E), through the installed `lqtrack` CLI.

Each case writes a job (and a CSV) into a fresh directory, runs `lqtrack generate` on it (the
CLI's own main, the cases sharing two interpreters: cli_batch.run_many) and asserts: exit
status 2; exactly one line on stderr, without a traceback and without a raw control
character; the words that make it actionable (the suggestion, the delimiter found, the line
and column); that the file name appears once (no repeated prefix); and that nothing appeared
in the directory. Two more tests show that a UTF-8 BOM, in a job and in a CSV with CRLF
lines, is accepted.
"""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from cli_batch import run_many
from lqtrack.tables import read_tables
from runtime_support import sawtooth_job

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
TIMEOUT = 60

JOB = sawtooth_job("msg")

SAWTOOTH = """kind = "sawtooth"
amplitude = 0.25
velocity = 0.5
periods = 1
t_start = 0.2"""
CSV_JOB = JOB.replace(SAWTOOTH, 'kind = "csv"\npath = "ref.csv"')
CSV = "t,q\n0,0\n0.5,0.1\n1.0,0\n"


def edit(old: str, new: str, base: str = JOB) -> str:
    assert old in base, old
    return base.replace(old, new, 1)


@dataclass(frozen=True)
class Case:
    """`files` are written into the case directory; `words` must all be in the one line (the
    directory's path shown as <dir>); `absent` must not be; `named` is the file the message
    is about, named exactly once."""

    id: str
    files: dict[str, bytes]
    words: tuple[str, ...]
    absent: tuple[str, ...] = ()
    extra: tuple[str, ...] = ()
    named: str = "job.toml"


def job(cid: str, text: str | bytes, words: tuple[str, ...], absent: tuple[str, ...] = (),
        extra: tuple[str, ...] = (), **files: bytes) -> Case:
    data = text.encode() if isinstance(text, str) else text
    return Case(cid, {"job.toml": data, **files}, words, absent, extra)


def csv(cid: str, data: bytes, words: tuple[str, ...], absent: tuple[str, ...] = ()) -> Case:
    return replace(job(cid, CSV_JOB, words, absent, **{"ref.csv": data}), named="ref.csv")


def position(text: str, needle: str) -> str:
    """'line L, column C' of the first `needle` in `text`, counted here (1-based)."""
    i = text.index(needle)
    line = text.count("\n", 0, i) + 1
    return f"line {line}, column {i - (text.rfind(chr(10), 0, i) + 1) + 1}"


SYNTAX = edit("T = 0.01", "T = = 0.01")
AT_END = JOB + "[weights]\nQ = "

CASES = [
    # "did you mean": the closest valid key or value of that very section
    job("suggest-plant-key", edit("omega_h = 62.8", "omega = 62.8"),
        ("<dir>/job.toml: plant.omega: unknown key, did you mean 'omega_h'?",
         "known: K, omega_h, start, x0, zeta")),
    job("suggest-section", edit("[reference]", "[referenc]"),
        ("[referenc]: unknown section, did you mean 'reference'?",)),
    job("suggest-run-key", edit('law = "p"', 'law = "p"\nlable = "P"'),
        ("run[0].lable: unknown key, did you mean 'label'?",)),
    job("suggest-law", edit('law = "p"', 'law = "p_velf"'),
        ("run[0].law:", "got 'p_velf', did you mean 'p_velff'?")),
    job("suggest-run-name", JOB, ("job.toml: no [[run]] named 'pp', did you mean 'p'?",),
        extra=("--run", "pp")),
    job("suggest-nothing-close", edit("zeta = 0.3", "zeta = 0.3\nxyzzy = 1"),
        ("plant.xyzzy: unknown key (known: K, omega_h, start, x0, zeta)",), ("did you mean",)),
    # CSV layout: the delimiter and the decimal separator actually found
    csv("csv-semicolon", b"t;q\n0;0\n0.5;0.1\n1.0;0\n",
        ("<dir>/ref.csv:2: line 2 has 1 column", "the file seems to use ';' between columns")),
    csv("csv-semicolon-decimal-comma", b"0;0,5\n0,5;0,1\n1,0;0\n",
        ("<dir>/ref.csv:1: column 1 is not a number: '0;0'",
         "the file seems to use ';' between columns and a decimal comma (as in 0,5)")),
    csv("csv-semicolon-header-decimal-comma", b"t;q\n0;0,1\n0,5;0,2\n",
        ("ref.csv:1: line 1 has 1 column", "';' between columns and a decimal comma")),
    csv("csv-tabs", b"t\tq\n0\t0\n0.5\t0.1\n1.0\t0\n",
        ("ref.csv:2: line 2 has 1 column", "seems to use tabs between columns")),
    csv("csv-spaces", b"0 0\n0.5 0.1\n1.0 0\n",  # "0 0" is no number: taken as a header
        ("ref.csv:2: line 2 has 1 column", "seems to use spaces between columns")),
    csv("csv-comma-decimal-comma", b"t,q\n0,0\n0,5,0,1\n1,0,0\n",
        ("ref.csv:3: expected 2 columns, got 4", "a decimal comma (0,5) splits a number")),
    # line endings
    job("job-cr-only", JOB.replace("\n", "\r"),
        ("<dir>/job.toml: the file uses CR-only line endings", "expected LF or CRLF")),
    job("job-lone-cr", edit("zeta = 0.3\n", "zeta = 0.3\r"),
        ("<dir>/job.toml:8: a carriage return (CR) without a line feed",)),
    csv("csv-cr-only", CSV.replace("\n", "\r").encode(),
        ("<dir>/ref.csv: the file uses CR-only line endings",)),
    csv("csv-lone-cr", b"t,q\r\n0,0\r\n0.5,0.1\r1.0,0\r\n",
        ("<dir>/ref.csv:3: a carriage return (CR) without a line feed",)),
    # TOML syntax: file, line and column (counted by the test)
    job("toml-syntax-line-column", SYNTAX,
        (f"<dir>/job.toml: {position(SYNTAX, '= 0.01')}: invalid TOML: Invalid value",)),
    job("toml-error-at-end", AT_END,
        (f"<dir>/job.toml: line {AT_END.count(chr(10)) + 1}, column 5: invalid TOML",)),
    # the file and run are named once, by the outermost layer
    job("no-repeated-prefix-run", edit('kind = "hydraulic"\nomega_h = 62.8\nzeta = 0.3\nK = 1.0',
                                       'kind = "double_integrator"').replace(
                                           'law = "p"\nKp = 18.5', 'law = "lq"'),
        ("<dir>/job.toml: run 'p': no Q in the run or in [weights]",)),
    job("no-repeated-prefix-reference", edit(SAWTOOTH, 'kind = "line_arc"\narc = 0'),
        ("<dir>/job.toml: reference.arc: expected a non-zero angle, got 0",)),
    # control characters from a file are escaped (repr style), never printed raw
    job("escape-key", edit("zeta = 0.3", 'zeta = 0.3\n"om\\u001b[31mega" = 1'),
        ("plant.om\\x1b[31mega: unknown key",)),
    job("escape-bidi-key", edit("zeta = 0.3", 'zeta = 0.3\n"K\\u202e" = 1'),
        ("plant.K\\u202e: unknown key, did you mean 'K'?",)),
    job("escape-csv-path", CSV_JOB.replace("ref.csv", "r\\u0007ef.csv"),
        ("reference.path: cannot read", "r\\x07ef.csv"),),
    csv("escape-csv-cell", b"t,q\n0,0\n0.5,\x1b[2J\n1.0,0\n",
        ("ref.csv:3: column 2 is not a number: '\\x1b[2J'",)),
]
assert len({c.id for c in CASES}) == len(CASES)


@dataclass
class Outcome:
    returncode: int
    stderr: str
    before: set[str]
    after: set[str]


def _listing(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Outcome]:
    """Every case's `lqtrack generate` through cli_batch.run_many (lqtrack's own main, one
    start-up per worker), each in its own directory."""
    root = tmp_path_factory.mktemp("messages")
    commands, before = [], []
    for c in CASES:
        d = root / c.id
        d.mkdir(parents=True)
        for name, data in c.files.items():
            (d / name).write_bytes(data)
        before.append(_listing(d))
        commands.append((["generate", str(d / "job.toml"), "-o", str(d / "out"), *c.extra], d))
    procs = run_many(commands, root / "batch")
    return {c.id: Outcome(p.returncode, p.stderr.replace(str(root / c.id), "<dir>"), b,
                          _listing(root / c.id))
            for c, p, b in zip(CASES, procs, before, strict=True)}


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_message(case: Case, outcomes: dict[str, Outcome]) -> None:
    o = outcomes[case.id]
    line = o.stderr.removesuffix("\n")
    where = f"{case.id}: exit {o.returncode}, stderr: {o.stderr!r}"
    assert o.returncode == 2 and "Traceback" not in line, where
    assert line and "\n" not in line, where
    assert line.isprintable(), f"raw control character: {where}"
    assert line.startswith("lqtrack generate: error: "), where
    for w in case.words:
        assert w in line, f"lacks {w!r}: {where}"
    for w in case.absent:
        assert w not in line, f"has {w!r}: {where}"
    assert line.count(f"<dir>/{case.named}") == 1, f"file not named once: {where}"
    assert o.after == o.before, f"left behind {sorted(o.after - o.before)}"


def test_matrix_size() -> None:
    assert len(CASES) >= 15


def run_ok(d: Path) -> list[Path]:
    proc = subprocess.run([LQTRACK, "generate", str(d / "job.toml"), "-o", str(d / "out")],
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0 and not proc.stderr, proc.stderr
    return sorted((d / "out").iterdir())


def test_bom_job_and_bom_crlf_csv_are_accepted(tmp_path: Path) -> None:
    # As Windows editors write them: the same content without the BOM gives the same tables
    # (the provenance differs: the CSV's bytes are in the hashes).
    plain, bom = tmp_path / "plain", tmp_path / "bom"
    for d, prefix, eol in ((plain, b"", b"\n"), (bom, b"\xef\xbb\xbf", b"\r\n")):
        d.mkdir()
        (d / "job.toml").write_bytes(prefix + CSV_JOB.encode().replace(b"\n", eol))
        (d / "ref.csv").write_bytes(prefix + CSV.encode().replace(b"\n", eol))
    with ThreadPoolExecutor(max_workers=2) as pool:
        a, b = pool.map(run_ok, (plain, bom))
    assert [p.name for p in a] == [p.name for p in b] == ["msg-p.lqt"]
    ta, tb = read_tables(a[0]), read_tables(b[0])
    for name in ("r", "G", "F", "Kv", "u_ff", "h"):
        assert np.array_equal(getattr(ta, name), getattr(tb, name)), name
    assert ta.r[:, 0, 0].max() == pytest.approx(0.1, abs=1e-12)  # the CSV's peak
