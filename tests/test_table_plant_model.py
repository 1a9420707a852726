"""The plant_model section (format 1.1): written by the Python writer, read by the C++ reader
byte for byte, refused by both when it is not printable ASCII, skipped when absent."""

from __future__ import annotations

import dataclasses

import pytest

from lqtrack import _runtime
from lqtrack.errors import InputError
from lqtrack.tables import decode_table_file, encode_tables
from tables_testlib import make_tables, refused, section

TEXT = "kind=hydraulic;axes=1;omega_h=80;zeta=0.29999999999999999;K=0.80000000000000004"


def _c_read(data: bytes) -> _runtime.Table:
    t = _runtime.Table()
    t.load_bytes(data)
    return t


def test_plant_model_round_trips_through_both_readers():
    data = encode_tables(dataclasses.replace(make_tables(), plant_model=TEXT))
    off, length = section(data, "plant_model")
    assert data[off:off + length] == TEXT.encode("ascii")
    assert _c_read(data).plant_model == TEXT
    assert decode_table_file(data).tables.plant_model == TEXT


def test_absent_plant_model_reads_as_empty():
    data = encode_tables(make_tables())
    assert _c_read(data).plant_model == ""
    assert decode_table_file(data).tables.plant_model == ""


@pytest.mark.parametrize("bad", ["tab\there", "é", "x" * 1025])
def test_writer_refuses_what_readers_refuse(bad):
    with pytest.raises(InputError, match="plant_model"):
        encode_tables(dataclasses.replace(make_tables(), plant_model=bad))


def test_non_printable_plant_model_is_refused_by_both():
    from tables_testlib import seal

    data = bytearray(encode_tables(dataclasses.replace(make_tables(), plant_model=TEXT)))
    off, _ = section(bytes(data), "plant_model")
    data[off + 4] = 0x0A
    msg = refused(seal(data), "kTableBadHeader")
    assert "plant_model byte 4 = 0x0a, expected printable ASCII" in msg
