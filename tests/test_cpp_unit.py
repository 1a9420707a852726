"""The runtime's own C++ unit tests (cpp/tests), run under ASan+UBSan with -Werror."""

import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, SANITIZER_ENV
from lqtrack.tables import Tables, write_tables

CPP_TESTS = sorted(p.stem for p in (ROOT / "cpp" / "tests").glob("*.cpp"))


def _layout_tables() -> Tables:
    """cpp/tests/test_table.cpp's layout fixture: values encode (array, k, j, i)."""
    k, j, i = np.arange(4)[:, None, None], np.arange(2)[None, :, None], np.arange(3)
    return Tables(law="fixed_feedback", T=0.01, t0=0.0,
                  G=(100.0 * k + 10 * j)[..., None].astype(float), F=np.array([[[7.0]], [[8.0]]]),
                  Kv=np.array([[[9.0]], [[10.0]]]), r=1000.0 + 100 * k + 10 * j,
                  u_ff=2000.0 + 100 * k + 10 * j, h=3000.0 + 100 * k + 10 * j + i,
                  provenance={"tool": "cpp test"})


@pytest.fixture(scope="module")
def table_fixtures(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The C++ tests' tables, written by the Python writer (the one writer of the format)."""
    d = tmp_path_factory.mktemp("cpp_tables")
    write_tables(d / "layout.lqt", _layout_tables())
    write_tables(d / "layout32.lqt", _layout_tables(), dtype="float32")
    r = np.repeat(np.arange(5.0), 2).reshape(5, 2, 1)
    write_tables(d / "p.lqt", Tables(
        law="p_feedback", T=0.01, t0=0.0, G=np.full((1, 2, 1, 1), -20.0),
        F=np.full((2, 1, 1), 20.0), Kv=np.zeros((2, 1, 1)), r=r, u_ff=np.zeros((5, 2, 1)),
        h=np.zeros((5, 2, 1)), provenance={"tool": "cpp test"},
        plant_model="double_integrator J=2 T=0.01"))
    return d


@pytest.mark.parametrize("name", CPP_TESTS)
def test_cpp_unit(sanitizer_build: Path, table_fixtures: Path, name: str):
    env = {**SANITIZER_ENV, "LQTRACK_TABLE_FIXTURES": str(table_fixtures)}
    proc = subprocess.run([str(sanitizer_build / name)], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"


def test_there_are_cpp_tests():
    assert CPP_TESTS, "cpp/tests holds no test sources"
