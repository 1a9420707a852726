"""Tables and logs match the job run they were made for (issue 11 B, issue 14).

Through the installed `lqtrack` CLI (and the `lqtrack-controller` it starts): a table made before
the job was edited is refused by `lqtrack run --tables`, a log of an edited run by `lqtrack
report`; adding a run to a job leaves the other runs' tables and logs valid; two logs of the
same run are refused. The run hash's invariances are checked on the job reader directly.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lqtrack.job.jobs import load_job
from lqtrack.tables import read_tables, replace, write_tables

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
TIMEOUT = 120

# K = 0.8 rad/s per volt; the edit is K = 0.4 after `generate`.
JOB = """\
[job]
name = "ident"
T = 0.01

[plant]
kind = "hydraulic"
omega_h = 62.8
zeta = 0.3
K = 0.8

[reference]
kind = "sawtooth"
amplitude = 0.1
velocity = 0.5
periods = 1
t_start = 0.1

[[run]]
name = "p"
law = "p"
Kp = 18.5
"""
OTHER_RUN = '\n[[run]]\nname = "ff"\nlaw = "p_velff"\nKp = 18.5\n'


def lqtrack(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([LQTRACK, *map(str, args)], capture_output=True, text=True,
                          timeout=TIMEOUT, stdin=subprocess.DEVNULL)


def refused(proc: subprocess.CompletedProcess[str]) -> str:
    """The one-line reason of a refusal (exit 2)."""
    err = proc.stderr.removesuffix("\n")
    assert proc.returncode == 2 and err and "\n" not in err and "Traceback" not in err, (
        proc.returncode, proc.stderr)
    return err


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A job generated into tabs/ and run from there into logs/ (before any edit)."""
    d = tmp_path_factory.mktemp("identity")
    (d / "job.toml").write_text(JOB)
    assert lqtrack("generate", d / "job.toml", "-o", d / "tabs").returncode == 0
    proc = lqtrack("run", d / "job.toml", "--tables", d / "tabs", "-o", d / "logs")
    assert proc.returncode == 0, proc.stderr
    return d


def copy_job(made: Path, d: Path, text: str) -> Path:
    """The tables and logs of `made` beside a job file with `text` (logs re-pointed at it)."""
    shutil.copytree(made / "tabs", d / "tabs")
    shutil.copytree(made / "logs", d / "logs")
    (d / "job.toml").write_text(text)
    for side in (d / "logs").glob("*.run.json"):
        meta = json.loads(side.read_text())
        meta["job_file"] = str(d / "job.toml")
        side.write_text(json.dumps(meta))
    return d / "job.toml"


def table_run_hash(table: Path) -> str:
    proc = lqtrack("inspect", table, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)["provenance"]["run_hash"]


def test_the_table_and_the_log_record_the_run_hash(made: Path) -> None:
    recorded = table_run_hash(made / "tabs" / "ident-p.lqt")
    job = load_job(made / "job.toml")
    assert recorded == job.run_hash(job.run("p")) and len(recorded) == 64
    side = json.loads((made / "logs" / "ident-p.run.json").read_text())
    assert side["run_hash"] == recorded and side["job_hash"] == job.hash


def test_edited_job_refuses_its_old_tables(made: Path, tmp_path: Path) -> None:
    job = copy_job(made, tmp_path, JOB.replace("K = 0.8", "K = 0.4"))
    old = table_run_hash(tmp_path / "tabs" / "ident-p.lqt")
    edited = load_job(job)
    new = edited.run_hash(edited.run("p"))
    assert old != new
    err = refused(lqtrack("run", job, "--tables", tmp_path / "tabs", "-o", tmp_path / "out"))
    assert f"{tmp_path / 'tabs' / 'ident-p.lqt'}: made for run 'p'" in err
    assert f"run hash {old[:12]}" in err and f"now hashes to {new[:12]}" in err
    assert "edited after `lqtrack generate`" in err
    assert f"run `lqtrack generate {job} -o {tmp_path / 'tabs'}` again" in err
    assert not (tmp_path / "out").exists()  # refused before anything was written
    # the same edit makes report refuse the log of the old run
    err = refused(lqtrack("report", tmp_path / "logs" / "ident-p.log.csv", "-o",
                          tmp_path / "rep", "--no-figures"))
    assert f"{tmp_path / 'logs' / 'ident-p.log.csv'}: made for run 'p'" in err
    assert f"run hash {old[:12]}" in err and "changed since the run" in err
    assert not (tmp_path / "rep").exists()


def test_a_table_without_run_hash_is_refused(made: Path, tmp_path: Path) -> None:
    # as tables from before run hashes, or written through the API, are
    job = copy_job(made, tmp_path, JOB)
    tab = tmp_path / "tabs" / "ident-p.lqt"
    old = read_tables(tab)
    write_tables(tab, replace(old, provenance={k: v for k, v in old.provenance.items()
                                               if k != "run_hash"}))
    err = refused(lqtrack("run", job, "--tables", tmp_path / "tabs", "-o", tmp_path / "out"))
    assert f"{tab}: records no run hash for run 'p' of {job}" in err
    assert f"run `lqtrack generate {job} -o {tmp_path / 'tabs'}` again" in err
    assert not (tmp_path / "out").exists()


def test_an_added_run_leaves_the_other_runs_valid(made: Path, tmp_path: Path) -> None:
    job = copy_job(made, tmp_path, "# one more law\n" + JOB + OTHER_RUN)
    assert load_job(job).hash != load_job(made / "job.toml").hash  # the job did change
    proc = lqtrack("run", job, "--tables", tmp_path / "tabs", "--run", "p", "-o",
                   tmp_path / "again")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "again" / "ident-p.log.csv").is_file()
    # the log made before the run was added still reports, against the job given
    proc = lqtrack("report", tmp_path / "logs" / "ident-p.log.csv", "-o", tmp_path / "rep",
                   "--job", job, "--no-figures")
    assert proc.returncode == 0, proc.stderr
    runs = json.loads((tmp_path / "rep" / "metrics.json").read_text())["runs"]
    assert list(runs) == ["ident/p"] and runs["ident/p"]["run_hash"] == table_run_hash(
        tmp_path / "tabs" / "ident-p.lqt")


def test_two_logs_of_one_run_are_refused(made: Path, tmp_path: Path) -> None:
    job = copy_job(made, tmp_path, JOB)
    (tmp_path / "second").mkdir()
    for name in ("ident-p.log.csv", "ident-p.run.json"):
        shutil.copy(tmp_path / "logs" / name, tmp_path / "second" / name)
    first, second = tmp_path / "logs" / "ident-p.log.csv", tmp_path / "second" / "ident-p.log.csv"
    for a, b in ((first, second), (second, first)):  # argument order does not decide
        err = refused(lqtrack("report", a, b, "-o", tmp_path / "rep", "--job", job,
                              "--no-figures"))
        assert f"{a} and {b}: both are logs of run ident/p" in err
    assert not (tmp_path / "rep").exists()


def write(d: Path, text: str, name: str = "job.toml") -> Path:
    (d / name).write_text(text)
    return d / name


def p_hash(path: Path) -> str:
    job = load_job(path)
    return job.run_hash(job.run("p"))


def test_run_hash_covers_what_the_run_depends_on(tmp_path: Path) -> None:
    base = p_hash(write(tmp_path, JOB))
    same = {
        "comments and blank lines": "# x\n\n" + JOB.replace("K = 0.8", "K = 0.8  # V"),
        "another run": JOB + OTHER_RUN,
        "another run's hardware": JOB + OTHER_RUN + "[run.hardware]\nnoise_std = 0.01\n",
        "the description": JOB.replace('T = 0.01', 'T = 0.01\ndescription = "x"'),
        "a default written out": JOB.replace("T = 0.01", "T = 0.01\nunit = \"rad\"").replace(
            'law = "p"', 'law = "p"\nmethod = "discrete"'),
        "number spelling": JOB.replace("periods = 1", "periods = 1\noffset = 0"),
        "key order": JOB.replace("omega_h = 62.8\nzeta = 0.3", "zeta = 0.3\nomega_h = 62.8"),
    }
    for why, text in same.items():
        assert p_hash(write(tmp_path, text, "same.toml")) == base, why
    changed = {
        "a plant parameter": JOB.replace("K = 0.8", "K = 0.4"),
        "the reference": JOB.replace("amplitude = 0.1", "amplitude = 0.2"),
        "the period": JOB.replace("T = 0.01", "T = 0.005"),
        "the run's gain": JOB.replace("Kp = 18.5", "Kp = 18.0"),
        "the hardware": JOB + "\n[hardware]\nseed = 2\n",
        "the run's own hardware": JOB + "[run.hardware]\ndelay = true\n",
        "the weights": JOB + "\n[weights]\nQ = 2.0\n",
    }
    for why, text in changed.items():
        assert p_hash(write(tmp_path, text, "changed.toml")) != base, why


def test_run_hash_covers_the_csv_content(tmp_path: Path) -> None:
    text = JOB.replace("""kind = "sawtooth"
amplitude = 0.1
velocity = 0.5
periods = 1
t_start = 0.1""", 'kind = "csv"\npath = "r.csv"')
    (tmp_path / "r.csv").write_text("t,q\n0,0\n1,0.1\n2,0\n")
    before = p_hash(write(tmp_path, text))
    (tmp_path / "r.csv").write_text("t,q\n0,0\n1,0.2\n2,0\n")
    assert p_hash(tmp_path / "job.toml") != before
