"""Every kind of damage to a table file is refused by the one reader (lqtrack::Table, also
behind Python's decode_table_file) with its own status and documented message, never a crash
or a partial load; `lqtrack inspect` and `lqtrack-controller
--check` exit non-zero with that one line."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lqtrack import cli
from lqtrack.tables import KNOWN_INCOMPAT_FLAGS, TableExpect, encode_tables
from tables_testlib import (
    build,
    directory,
    edit,
    edit_entry,
    field,
    make_tables,
    refused,
    seal,
    section,
)

T64 = encode_tables(make_tables("fixed_feedback", N=12, J=2, n=3, per_sample=True, seed=3))
T32 = encode_tables(make_tables("fixed_feedback", N=12, J=2, n=3, per_sample=True, seed=3),
                    "float32")
SIZE = len(T64)


def test_truncation_at_every_section_boundary_and_at_random_points():
    cuts = {0, 1, 8, 64, 127, 128, 128 + 24 * field(T64, "section_count"), SIZE - 1}
    for _sid, _res, off, length in directory(T64):
        cuts |= {off, off + length, off + length - 1}
    rng = np.random.default_rng(42)
    cuts |= set(rng.integers(0, SIZE, 40).tolist())
    cuts.discard(SIZE)
    for cut in sorted(cuts):
        if cut < 128:
            assert refused(T64[:cut], "kTableTooSmall") == (
                f"file has {cut} bytes, the fixed header needs 128")
        else:
            assert refused(T64[:cut], "kTableTruncated") == (
                f"file has {cut} bytes, header says {SIZE}")


def test_trailing_bytes_are_refused():
    assert refused(T64 + b"\0", "kTableSizeMismatch") == (
        f"file has {SIZE + 1} bytes, header says {SIZE}")


def _flip_status(byte: int, bit: int = 0) -> str:
    """Which check a one-bit flip at `byte` meets first (docs/table-format.md, "Checks"); a
    known incompatible-feature bit (1.2: compact) passes check 5 and meets the CRC."""
    if 12 <= byte < 16 and (1 << (8 * (byte - 12) + bit)) & KNOWN_INCOMPAT_FLAGS:
        return "kTableCrc"
    if byte < 8:
        return "kTableBadMagic"
    if byte < 10:
        return "kTableVersion"
    if 12 <= byte < 16:  # bit 3 (the estimator, format 1.2) is known: the CRC catches it
        return "kTableCrc" if (byte, bit) == (12, 3) else "kTableIncompatibleFlags"
    if 80 <= byte < 88:
        return "size"
    return "kTableCrc"


@pytest.mark.parametrize("data", [T64, T32], ids=["float64", "float32"])
def test_a_flipped_bit_anywhere_is_refused(data):
    """Every bit of the header and directory, and a random bit of every payload byte."""
    rng = np.random.default_rng(7)
    payload = directory(data)[0][2]
    for byte in range(len(data)):
        for bit in range(8) if byte < payload else [int(rng.integers(8))]:
            damaged = bytearray(data)
            damaged[byte] ^= 1 << bit
            status = _flip_status(byte, bit)
            if status == "size":
                status = ("kTableTruncated" if field(bytes(damaged), "file_size") > len(data)
                          else "kTableSizeMismatch")
            msg = refused(bytes(damaged), status)
            if status == "kTableCrc":
                assert msg.startswith("CRC-32 = 0x"), msg


def test_wrong_magic():
    npy = b"\x93NUMPY\x01\x00" + T64[8:]
    assert refused(npy, "kTableBadMagic") == (
        "magic = 93 4e 55 4d 50 59 01 00, expected 89 4c 51 54 0d 0a 1a 0a")
    # a text-mode transfer (CRLF -> LF) changes the magic first
    refused(T64.replace(b"\r\n", b"\n"), "kTableBadMagic")
    refused(b"PK\x03\x04" + T64[4:], "kTableBadMagic")


def test_newer_major_version():
    assert refused(edit(T64, "version_major", 2), "kTableVersion") == (
        "format version = 2.0, this reader reads 1.x")
    refused(edit(T64, "version_major", 0), "kTableVersion")


def test_unknown_incompatible_flag():
    assert refused(edit(T64, "incompat_flags", 1 << 5), "kTableIncompatibleFlags") == (
        "incompatible_flags = 0x00000020, unknown bits 0x00000020")


def test_crc_field_itself_damaged():
    crc = field(T64, "crc32")
    assert refused(edit(T64, "crc32", crc ^ 1, reseal=False), "kTableCrc") == (
        f"CRC-32 = 0x{crc ^ 1:08x}, computed 0x{crc:08x}")


def _poke(data: bytes, name: str, index: tuple[int, ...], shape: tuple[int, ...], value: float,
          float32: bool = False) -> bytes:
    off, _length = section(data, name)
    flat = int(np.ravel_multi_index(index, shape))
    out = bytearray(data)
    item = 4 if float32 else 8
    struct.pack_into("<f" if float32 else "<d", out, off + flat * item, value)
    return seal(out)  # CRC recomputed: the finiteness check is what fires


@pytest.mark.parametrize("value,text", [(math.nan, "nan"), (math.inf, "inf"),
                                        (-math.inf, "-inf")])
@pytest.mark.parametrize("float32", [False, True], ids=["float64", "float32"])
def test_nan_or_inf_in_the_payload(value, text, float32):
    data = T32 if float32 else T64
    N, J, n = 12, 2, 3
    shapes = {"G": (N, J, 1, 1), "F": (J, 1, 1), "r": (N, J, 1), "u_ff": (N, J, 1),
              "h": (N, J, n), "y_opt": (N, J, 1)}
    where = {"G": (11, 1, 0, 0), "F": (1, 0, 0), "r": (0, 0, 0), "u_ff": (5, 1, 0),
             "h": (7, 1, 2), "y_opt": (3, 0, 0)}
    for name, index in where.items():
        msg = refused(_poke(data, name, index, shapes[name], value, float32), "kTableNonFinite")
        assert msg == f"section {name} element [{', '.join(map(str, index))}] = {text}"


@pytest.mark.parametrize("key,value", [("axes", 3), ("feedback", 3), ("inputs", 2),
                                       ("outputs", 2)])
def test_dimensions_that_do_not_match_the_controller(key, value):
    have = {"axes": 2, "feedback": 1, "inputs": 1, "outputs": 1}[key]
    msg = refused(T64, "kTableExpectMismatch", TableExpect(**{key: value}))
    assert msg == f"{key} = {have}, controller configured for {value}"


def test_period_not_the_controller_rate():
    msg = refused(T64, "kTablePeriodMismatch", TableExpect(period=0.001))
    assert msg == "T = 0.01 s, controller period 0.001 s (1000 Hz)"


def test_controller_needs_trajectory_the_table_lacks():
    data = encode_tables(make_tables("p_feedback", n=1, trajectory=False))
    assert refused(data, "kTableMissingSection", TableExpect(need_trajectory=True)) == (
        "controller needs the predicted trajectory (y_opt), table has none")


def test_zero_samples():
    assert refused(edit(T64, "N", 0), "kTableZeroSamples") == "N = 0 samples, expected >= 1"


@pytest.mark.parametrize("name,value,status,message", [
    ("N", 1 << 40, "kTableDimensions",
     f"N = 1099511627776 samples cannot fit in a file of {SIZE} bytes"),
    ("N", (1 << 64) - 1, "kTableDimensions",
     f"N = 18446744073709551615 samples cannot fit in a file of {SIZE} bytes"),
    ("N", 13, "kTableDimensions", "Ng = 12, expected 1 or N = 13"),
    ("N", 11, "kTableDimensions", "Ng = 12, expected 1 or N = 11"),
    ("Ng", 1, "kTableSizeMismatch", "section G length = 192 bytes, expected 16"),
    ("J", 9, "kTableDimensions", "J = 9, expected 1..8"),
    ("J", 1 << 31, "kTableDimensions", "J = 2147483648, expected 1..8"),
    ("J", 3, "kTableSizeMismatch", "section G length = 192 bytes, expected 288"),
    ("n", 0, "kTableDimensions", "n = 0, expected 1..8"),
    ("nf", 3, "kTableDimensions",
     "nf = 3, law fixed_feedback feeds back the outputs: expected p = 1"),
    ("m", 5, "kTableDimensions", "m = 5, expected 1..4"),
    ("p", 0xFFFFFFFF, "kTableDimensions", "p = 4294967295, expected 1..4"),
    ("model_size", 65, "kTableDimensions", "model_size = 65, expected 0..64"),
    ("model_size", 9, "kTableMissingSection", "section model absent with model_size = 9"),
    ("law", 5, "kTableDimensions", "n = 3, law computed_torque expects 2"),
    ("law", 0, "kTableBadLaw", "law = 0, expected 1..10"),
    ("law", 6, "kTableDimensions", "Ng = 12, law preview needs constant gains (1)"),
    ("law", 7, "kTableDimensions",
     "nf = 1, law constrained feeds back the full state: expected n = 3"),
    ("law", 9, "kTableMissingSection", "section est_model absent with law p_estimated"),
    ("law", 10, "kTableDimensions", "n = 3, law urdf_torque expects 2"),
    ("law", 11, "kTableBadLaw", "law = 11, expected 1..10"),
    ("dtype", 3, "kTableBadDtype", "dtype = 3, expected 1 (float64) or 2 (float32)"),
    ("dtype", 2, "kTableSizeMismatch", "section G length = 192 bytes, expected 96"),
    ("T", 0.0, "kTableBadHeader", "T = 0, expected finite and > 0"),
    ("T", -0.01, "kTableBadHeader", "T = -0.01, expected finite and > 0"),
    ("T", math.nan, "kTableBadHeader", "T = nan, expected finite and > 0"),
    ("t0", math.inf, "kTableBadHeader", "t0 = inf, expected finite"),
    ("section_count", 0, "kTableBadHeader", "section_count = 0, expected 1..32"),
    ("section_count", 33, "kTableBadHeader", "section_count = 33, expected 1..32"),
    ("section_count", 12, "kTableBadHeader",
     "section G offset = 384, expected >= 416 (after the directory)"),
])
def test_absurd_or_inconsistent_header_fields(name, value, status, message):
    assert refused(edit(T64, name, value), status) == message


def test_section_directory_damage():
    entries = directory(T64)
    h = next(i for i, e in enumerate(entries) if e[0] == 6)
    off_h, len_h = entries[h][2], entries[h][3]
    cases = [
        (edit_entry(T64, h, offset=off_h + 8), "kTableMisaligned",
         f"section h offset = {off_h + 8}, expected a multiple of 64"),
        (edit_entry(T64, h, offset=entries[h - 1][2]), "kTableBadHeader",
         f"section h offset = {entries[h - 1][2]}, expected >= "
         f"{entries[h - 1][2] + entries[h - 1][3]} (after the previous section)"),
        (edit_entry(T64, h, length=(1 << 64) - 1), "kTableTruncated",
         f"section h [{off_h}, +18446744073709551615) extends past the end of the file "
         f"({SIZE} bytes)"),
        (edit_entry(T64, h, offset=(1 << 64) - 64), "kTableTruncated",
         f"section h [18446744073709551552, +{len_h}) extends past the end of the file "
         f"({SIZE} bytes)"),
        (edit_entry(T64, h, length=len_h - 8), "kTableSizeMismatch",
         f"section h length = {len_h - 8} bytes, expected {len_h}"),
        (edit_entry(T64, h, sid=99), "kTableMissingSection", "section h absent"),
        (edit_entry(T64, h, sid=5), "kTableBadHeader", "section u_ff appears twice"),
        (edit_entry(T64, h, sid=0), "kTableBadHeader",
         f"directory entry {h}: id = 0, reserved = 0, expected id >= 1 and reserved = 0"),
        (edit_entry(T64, h, reserved=1), "kTableBadHeader",
         f"directory entry {h}: id = 6, reserved = 1, expected id >= 1 and reserved = 0"),
        (edit_entry(T64, 7, sid=98), "kTableMissingSection", "section x_opt present without y_opt"),
        (edit(T64, "section_count", 40), "kTableBadHeader", "section_count = 40, expected 1..32"),
    ]
    for data, status, message in cases:
        assert refused(data, status) == message


def _with_provenance(raw: bytes) -> bytes:
    t = make_tables("p_feedback", J=1, n=1, N=3, per_sample=False, trajectory=False)
    sections = [(i + 1, np.asarray(getattr(t, name), "<f8").tobytes())
                for i, name in enumerate(("G", "F", "Kv", "r", "u_ff", "h"))] + [(11, raw)]
    header = {"dtype": 1, "law": 3, "J": 1, "n": 1, "nf": 1, "m": 1, "p": 1, "model_size": 0,
              "N": 3, "Ng": 1, "T": 0.01, "t0": 0.0}
    return build(header, sections)


@pytest.mark.parametrize("raw,message", [
    (b'{"a": "\xff"}', "provenance is not UTF-8 (byte 7)"),
    (b'{"a": "\xc0\x80"}', "provenance is not UTF-8 (byte 7)"),     # overlong NUL
    (b'{"a": "\xed\xa0\x80"}', "provenance is not UTF-8 (byte 7)"),  # a UTF-16 surrogate
    (b'{"a": "\xe2\x82"}', "provenance is not UTF-8 (byte 7)"),      # cut short
    (b'{"a": 1}\x00', "provenance holds a NUL byte"),
    (b'{"a": 1', "provenance is not valid JSON"),
    (b'{"a": NaN}', "provenance is not valid JSON"),
    (b"{'a': 1}", "provenance is not valid JSON"),
    (b'{"a": 01}', "provenance is not valid JSON"),
    (b'{"a": 1} x', "provenance is not valid JSON"),
    (b"", "provenance is not valid JSON"),
    (b"[1, 2]", "provenance is not a JSON object"),
    (b'"text"', "provenance is not a JSON object"),
    (b'{"a":' * 65 + b"1" + b"}" * 65, "provenance nests deeper than 64 levels"),
    (b"[" * 5000 + b"]" * 5000, "provenance nests deeper than 64 levels"),
])
def test_bad_provenance(raw, message):
    assert refused(_with_provenance(raw), "kTableBadProvenance") == message


def test_valid_unusual_provenance_is_accepted():
    from lqtrack import _runtime
    from lqtrack.tables import decode_table_file
    for raw in (b' {"a": [true, false, null, -1.5e-3, "\\u00e9\\n"], "\xc3\xa9": {}} \n',
                b'{"d":' * 64 + b"1" + b"}" * 64):
        data = _with_provenance(raw)
        assert decode_table_file(data).tables.provenance == json.loads(raw)
        assert _runtime.load_table_bytes(data).provenance == raw.decode()


def test_a_failed_load_empties_a_loaded_table():
    from lqtrack import _runtime
    table = _runtime.Table()
    table.load_bytes(T64)
    assert table.loaded and table.samples == 12
    with pytest.raises(_runtime.TableLoadError):
        table.load_bytes(edit(T64, "N", 0))
    assert not table.loaded and table.samples == 0 and table.axes == 0


# ---- the command line: one line, non-zero exit, for every kind of damage ------------------

DAMAGED = {
    "truncated": T64[:SIZE // 2],
    "bit_flip": bytes([*T64[:600], T64[600] ^ 4, *T64[601:]]),
    "magic": b"\x89LQX" + T64[4:],
    "major": edit(T64, "version_major", 2),
    "incompat": edit(T64, "incompat_flags", 1 << 7),
    "nan": _poke(T64, "h", (0, 0, 0), (12, 2, 3), math.nan),
    "zero_samples": edit(T64, "N", 0),
    "absurd_N": edit(T64, "N", 1 << 40),
    "absurd_J": edit(T64, "J", 1000),
}


@pytest.mark.parametrize("kind", sorted(DAMAGED))
def test_lqtrack_inspect_exits_2_with_one_line(tmp_path, capsys, kind):
    path = tmp_path / f"{kind}.lqt"
    path.write_bytes(DAMAGED[kind])
    assert cli.main(["inspect", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.startswith(f"lqtrack inspect: error: {path}: "), err


def _controller() -> Path:
    exe = Path(sys.executable).parent / "lqtrack-controller"
    if not exe.exists():
        pytest.fail(f"{exe} missing: the package install builds it")
    return exe


def test_lqtrack_controller_check_accepts_a_good_table(tmp_path):
    path = tmp_path / "good.lqt"
    path.write_bytes(T64)
    proc = subprocess.run([str(_controller()), "--check", str(path)], capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    assert f"{path}: OK" in proc.stdout and "fixed_feedback" in proc.stdout


def test_lqtrack_controller_check_refuses_each_damage(tmp_path):
    for kind, data in sorted(DAMAGED.items()):
        path = tmp_path / f"{kind}.lqt"
        path.write_bytes(data)
        proc = subprocess.run([str(_controller()), "--check", str(path)], capture_output=True,
                              text=True, timeout=30)
        assert proc.returncode != 0, kind
        line = proc.stderr.strip()
        assert "\n" not in line and str(path) in line, (kind, proc.stderr)
        assert proc.stdout == "", (kind, proc.stdout)
    proc = subprocess.run([str(_controller()), "--check", str(tmp_path / "absent.lqt")],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode != 0 and "cannot open" in proc.stderr

