"""`lqtrack inspect`, `lqtrack export` and `lqtrack-controller --check` on good tables."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lqtrack import cli
from lqtrack.tables import write_tables
from tables_testlib import field, make_tables


def _write(tmp_path: Path, **kw) -> tuple[Path, object]:
    t = make_tables(**kw)
    path = tmp_path / "t.lqt"
    write_tables(path, t)
    return path, t


def test_inspect_text(tmp_path, capsys):
    path, _ = _write(tmp_path, law="fixed_feedback", N=250, J=2, n=3, T=0.01, t0=1.0)
    assert cli.main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    crc = field(path.read_bytes(), "crc32")
    assert out.startswith(f"{path}: OK (format 1.0, float64, {path.stat().st_size} bytes, "
                          f"CRC-32 0x{crc:08x} OK)")
    assert "law         fixed_feedback" in out
    assert "J = 2 axes, n = 3 states, nf = 1 feedback, m = 1 inputs, p = 1 outputs" in out
    assert "T = 0.01 s (100 Hz)" in out
    assert "t0 = 1 s, duration N T = 2.5 s" in out  # 250 samples of 10 ms
    assert 'plant: {"K": 1.0, "omega_h": 62.8, "zeta": 0.3}' in out


def test_inspect_json(tmp_path, capsys):
    path, t = _write(tmp_path, law="computed_torque", N=40, T=0.005, per_sample=False)
    assert cli.main(["inspect", "--json", str(path)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["law"] == "computed_torque" and s["checksum_ok"] is True
    assert (s["J"], s["n"], s["nf"], s["m"], s["p"], s["N"], s["Ng"]) == (2, 2, 2, 1, 1, 40, 1)
    assert s["T"] == 0.005 and s["rate_hz"] == 200.0 and s["duration"] == 40 * 0.005
    assert s["model"] == t.model.tolist() and s["provenance"] == t.provenance
    assert s["crc32"] == f"0x{field(path.read_bytes(), 'crc32'):08x}"


def test_export_csv_round_trips_every_value(tmp_path, capsys):
    path, t = _write(tmp_path, law="fixed_feedback", N=9, J=2, n=3, T=0.01, t0=0.5)
    out_dir = tmp_path / "csv"
    assert cli.main(["export", str(path), "--csv", str(out_dir)]) == 0
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == sorted(["G.csv", "F.csv", "Kv.csv", "r.csv", "u_ff.csv", "h.csv",
                            "x_opt.csv", "y_opt.csv", "u_opt.csv", "provenance.json"])
    with open(out_dir / "h.csv", newline="") as f:
        lines = f.read().splitlines()
    # '#' comment lines say what the file holds and how its columns are named
    assert lines[0].startswith("# lqtrack table section h") and "h{axis}_{state}" in lines[1]
    rows = list(csv.reader(line for line in lines if not line.startswith("#")))
    assert rows[0] == ["k", "t", "h0_0", "h0_1", "h0_2", "h1_0", "h1_1", "h1_2"]
    values = np.array([[float(v) for v in row] for row in rows[1:]])
    assert np.array_equal(values[:, 0], np.arange(9))
    assert np.array_equal(values[:, 1], 0.5 + np.arange(9) * 0.01)
    assert np.array_equal(values[:, 2:].view(np.uint64), t.h.reshape(9, 6).view(np.uint64))
    with open(out_dir / "F.csv", newline="") as f:
        rows = list(csv.reader(line for line in f if not line.startswith("#")))
    assert rows[0] == ["F0", "F1"] and len(rows) == 2  # m = p = 1: the axis index only
    assert [float(v) for v in rows[1]] == t.F.reshape(-1).tolist()
    assert json.loads((out_dir / "provenance.json").read_text()) == t.provenance


def test_export_npz(tmp_path):
    path, t = _write(tmp_path, law="computed_torque", N=5)
    out = tmp_path / "t.npz"
    assert cli.main(["export", str(path), "--npz", str(out)]) == 0
    with np.load(out) as z:
        for name in ("G", "F", "Kv", "r", "u_ff", "h", "x_opt", "y_opt", "u_opt", "model"):
            assert np.array_equal(z[name].view(np.uint64),
                                  np.asarray(getattr(t, name)).view(np.uint64)), name
        assert str(z["law"]) == "computed_torque" and float(z["T"]) == t.T
        assert json.loads(str(z["provenance"])) == t.provenance
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.lqt", "t.npz"]  # no temp left


def test_export_needs_exactly_one_target(tmp_path, capsys):
    path, _ = _write(tmp_path)
    try:
        cli.main(["export", str(path)])
    except SystemExit as exc:
        assert exc.code == 2
    else:
        raise AssertionError("export without --csv/--npz must be a usage error")


def test_controller_check_reports_what_python_wrote(tmp_path):
    path, t = _write(tmp_path, law="lq_discrete", N=33, J=3, n=2, T=1 / 3000, t0=0.1)
    exe = Path(sys.executable).parent / "lqtrack-controller"
    proc = subprocess.run([str(exe), "--check", str(path)], capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert f"{path}: OK" in out and "lq_discrete" in out
    # %.17g round-trips: the C++ reader read T and t0 bit for bit
    assert float(re.search(r"period T\s+(\S+) s", out).group(1)) == t.T
    assert float(re.search(r"t0\s+(\S+) s", out).group(1)) == t.t0
    assert f"0x{field(path.read_bytes(), 'crc32'):08x} OK" in out
    assert re.search(r"samples N\s+33\b", out) and re.search(r"axes J\s+3\b", out)


def test_cli_start_imports_no_scipy_or_matplotlib(tmp_path):
    """Building the parser (every subcommand registered, as for `lqtrack --help`) and running
    `inspect` and `export` load neither scipy nor matplotlib; the package's lazy top-level
    exports still resolve, by attribute and by `from lqtrack import ...`."""
    path, _ = _write(tmp_path, law="fixed_feedback", N=5)
    code = f"""
import contextlib, io, json, sys
from lqtrack import cli
heavy = lambda: sorted(m for m in ("scipy", "matplotlib") if m in sys.modules)
cli.build_parser().format_help()
seen = {{"parser": heavy()}}
with contextlib.redirect_stdout(io.StringIO()):
    assert cli.main(["inspect", {str(path)!r}]) == 0
    assert cli.main(["export", {str(path)!r}, "--npz", {str(tmp_path / "t.npz")!r}]) == 0
seen["inspect+export"] = heavy()
import lqtrack
names = dir(lqtrack)
from lqtrack import Solution, plants, references, solve
assert lqtrack.solve is solve and lqtrack.Solution is Solution and callable(solve)
assert plants is sys.modules["lqtrack.model.plants"]
assert references is sys.modules["lqtrack.model.references"]
import lqtrack.jobs, lqtrack.runner  # the flat names of earlier releases
assert lqtrack.jobs is sys.modules["lqtrack.job.jobs"] is sys.modules["lqtrack.jobs"]
assert lqtrack.runner.__spec__.name == "lqtrack.run.runner"
seen["dir"] = sorted(n for n in lqtrack.__all__ if n not in names)
seen["after solve"] = heavy()
print(json.dumps(seen))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout)
    assert seen == {"parser": [], "inspect+export": [], "dir": [], "after solve": ["scipy"]}


def test_unknown_top_level_name_is_an_attribute_error():
    import lqtrack

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        lqtrack.nope  # noqa: B018


def test_inspect_into_a_closed_pipe_stops_quietly(tmp_path):
    """`lqtrack inspect FILE | head -0`: the reader is gone before the summary is printed; the
    command ends like a tool killed by SIGPIPE (128 + 13), without an error message."""
    path, _ = _write(tmp_path)
    proc = subprocess.Popen([str(Path(sys.executable).parent / "lqtrack"), "inspect", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # long before the interpreter has started and read the table
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert err == ""
