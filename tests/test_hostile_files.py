"""Hostile files through the real `lqtrack` CLI (issue 11 D, E): outputs that are not regular
files, inputs that are FIFOs, devices or huge, outputs that would overwrite an input, partial
outputs on a refusal, SIGTERM during generate, file-system-unsafe names, a full or closed stdout.

Every case runs .venv/bin/lqtrack as a subprocess in its own directory and compares the
directory before and after (hidden files included): a refusal leaves nothing new."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from cli_batch import run_many

LQTRACK = str(Path(sys.executable).parent / "lqtrack")
QUICK = 90  # s: a refusal that hangs fails here (each is a second or two of CPU: imports)

JOB = """\
[job]
name = "j"
T = 0.01

[plant]
kind = "single_integrator"
K = 1.0

[reference]
kind = "sawtooth"
amplitude = 0.1
velocity = 0.5
periods = 1
t_start = 0.1
"""
RUNS = "".join(f'\n[[run]]\nname = "{r}"\nlaw = "p"\nKp = 10.0\n' for r in "abc")


def lqtrack(*args: str, cwd: Path, timeout: float = QUICK, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([LQTRACK, *args], cwd=cwd, capture_output=True, text=True,
                          errors="replace", timeout=timeout, stdin=subprocess.DEVNULL, **kw)


def snapshot(d: Path) -> dict[str, str]:
    """Every path below d -> its kind and, for regular files, a digest (size and mtime for the
    sparse multi-GB ones, which are not read); never opens a FIFO."""
    out = {}
    for root, dirs, names in os.walk(d):
        for name in dirs + names:
            p = Path(root) / name
            st = os.lstat(p)
            if stat.S_ISREG(st.st_mode) and st.st_size > 1 << 24:  # the sparse huge ones
                out[str(p.relative_to(d))] = f"{st.st_size}:{st.st_mtime_ns}"
            elif stat.S_ISREG(st.st_mode):
                out[str(p.relative_to(d))] = hashlib.sha256(p.read_bytes()).hexdigest()
            elif stat.S_ISLNK(st.st_mode):
                out[str(p.relative_to(d))] = f"link:{os.readlink(p)}"
            else:
                out[str(p.relative_to(d))] = f"mode:{stat.S_IFMT(st.st_mode):o}"
    return out


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3-run job, its tables and a run log of run 'a' (the inputs of every case)."""
    d = tmp_path_factory.mktemp("hostile_base")
    (d / "job.toml").write_text(JOB + RUNS)
    p = lqtrack("run", "job.toml", "-o", "in", "--run", "a", cwd=d, timeout=120)
    assert p.returncode == 0, p.stderr
    return d


# ---- outputs that are not regular files ------------------------------------------------------

def make_devfull(p: Path) -> None:
    p.symlink_to("/dev/full")  # the output's name is a device node (root could not mknod in CI)


def make_fifo(p: Path) -> None:
    os.mkfifo(p)


def make_socket(p: Path) -> None:
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(p))
    s.close()


def make_dir(p: Path) -> None:
    p.mkdir()


KINDS: dict[str, tuple[Callable[[Path], None], str]] = {
    "devfull": (make_devfull, "character device"), "fifo": (make_fifo, "FIFO"),
    "socket": (make_socket, "socket"), "dir": (make_dir, "directory"),
}


@dataclass
class Case:
    id: str
    args: tuple[str, ...]
    target: str            # the output path made hostile, relative to the case directory
    kind: str
    prepare: tuple[str, ...] = ()  # files of `base` copied in (the directory "in" as a whole)
    words: tuple[str, ...] = field(default=())


def out_case(cmd: str, args: tuple[str, ...], target: str, kind: str) -> Case:
    return Case(f"{cmd}-{target.replace('/', '_')}-{kind}", args, target, kind)


# Every command, every kind of output path it writes, and all four kinds for each command.
OUTPUT_CASES = [
    *(out_case("generate", ("generate", "job.toml", "-o", "out"), "out/j-c.lqt", k)
      for k in KINDS),
    out_case("run", ("run", "job.toml", "-o", "out"), "out/j-b.lqt", "devfull"),
    out_case("run", ("run", "job.toml", "-o", "out", "--tables", "in", "--run", "a"),
             "out/j-a.plant.toml", "fifo"),
    out_case("run", ("run", "job.toml", "-o", "out", "--tables", "in", "--run", "a"),
             "out/j-a.log.csv", "socket"),
    out_case("run", ("run", "job.toml", "-o", "out", "--tables", "in", "--run", "a"),
             "out/j-a.run.json", "dir"),
    out_case("report", ("report", "in/j-a.log.csv", "-o", "out", "--no-figures"),
             "out/metrics.json", "devfull"),
    out_case("report", ("report", "in/j-a.log.csv", "-o", "out", "--no-figures"),
             "out/metrics.json", "fifo"),
    out_case("report", ("report", "in/j-a.log.csv", "-o", "out", "--no-figures"),
             "out/metrics.json", "socket"),
    # the last figure: the run's figure is rendered and staged first, and is not left behind
    out_case("report", ("report", "in/j-a.log.csv", "-o", "out"), "out/j-corner.png", "dir"),
    out_case("export", ("export", "in/j-a.lqt", "--npz", "out/t.npz"), "out/t.npz", "fifo"),
    out_case("export", ("export", "in/j-a.lqt", "--csv", "out"), "out/r.csv", "socket"),
    out_case("export", ("export", "in/j-a.lqt", "--csv", "out"), "out/provenance.json",
             "devfull"),
    out_case("export", ("export", "in/j-a.lqt", "--csv", "out"), "out/G.csv", "dir"),
    out_case("demo", ("demo", "tr400", "-o", "out"), "out/tr400-p.lqt", "fifo"),
    out_case("demo", ("demo", "tr400", "-o", "out"), "out/tr400-lq_full.plant.toml", "socket"),
    out_case("demo", ("demo", "tr400", "-o", "out"), "out/tr400-two_step.log.csv", "devfull"),
    out_case("demo", ("demo", "tr400", "-o", "out"), "out/tr400-p_velff.run.json", "dir"),
]


@pytest.fixture(scope="module")
def output_outcomes(base: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Every output case through cli_batch.run_many (lqtrack's own main, each case with its
    own directory and descriptors, the cases sharing two interpreters)."""
    root = tmp_path_factory.mktemp("hostile_out")
    dirs, before = [], []
    for i, case in enumerate(OUTPUT_CASES):
        d = root / f"c{i}"  # short: a socket's path has at most 107 bytes
        d.mkdir()
        shutil.copy(base / "job.toml", d / "job.toml")
        shutil.copytree(base / "in", d / "in")
        (d / "out").mkdir()
        KINDS[case.kind][0](d / case.target)
        dirs.append(d)
        before.append(snapshot(d))
    procs = run_many([(list(c.args), d) for c, d in zip(OUTPUT_CASES, dirs, strict=True)],
                     root / "batch", timeout=QUICK)
    return {c.id: (p, b, snapshot(d), d)
            for c, p, b, d in zip(OUTPUT_CASES, procs, before, dirs, strict=True)}


def one_line(p: subprocess.CompletedProcess) -> str:
    err = p.stderr.rstrip("\n")
    assert "Traceback" not in err and err and "\n" not in err, p.stderr
    return err


@pytest.mark.parametrize("case", OUTPUT_CASES, ids=lambda c: c.id)
def test_output_not_a_regular_file_refused(case: Case, output_outcomes: dict) -> None:
    p, before, after, _d = output_outcomes[case.id]
    assert p.returncode == 2, p.stderr
    err = one_line(p)
    assert case.target in err and KINDS[case.kind][1] in err, err
    assert after == before, "a refused command left or changed files"
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_every_command_and_kind_covered() -> None:
    for cmd in ("generate", "run", "report", "export", "demo"):
        assert {c.kind for c in OUTPUT_CASES if c.args[0] == cmd} == set(KINDS), cmd


def test_export_npz_to_dev_full_keeps_the_device(base: Path) -> None:
    # as root, os.replace onto /dev/full would make it a regular file
    p = lqtrack("export", "in/j-a.lqt", "--npz", "/dev/full", cwd=base)
    assert p.returncode == 2 and "/dev/full" in one_line(p)
    st = os.stat("/dev/full")
    assert stat.S_ISCHR(st.st_mode) and os.major(st.st_rdev) == 1 and os.minor(st.st_rdev) == 7


# ---- inputs: FIFOs, devices and huge files, refused at once ----------------------------------

def test_hostile_inputs_refused_quickly(base: Path, tmp_path: Path) -> None:
    d = tmp_path
    shutil.copytree(base / "in", d / "in")
    os.mkfifo(d / "fifo")
    with open(d / "huge.toml", "wb") as f:  # sparse: over the 16 MiB job bound
        f.truncate((16 << 20) + 1)
    with open(d / "huge.log.csv", "wb") as f:  # sparse: over the 8 GiB log bound
        f.truncate((1 << 33) + 1)
    csv_job = JOB.replace('kind = "sawtooth"', 'kind = "csv"\npath = "fifo"') + RUNS
    (d / "csvjob.toml").write_text("\n".join(
        ln for ln in csv_job.splitlines() if ln.split(" ")[0] not in
        ("amplitude", "velocity", "periods", "t_start")))
    cases = [  # args, words in the message
        (("inspect", "fifo"), ("fifo", "FIFO")),
        (("inspect", "/dev/zero"), ("/dev/zero", "character device")),
        (("export", "fifo", "--npz", "x.npz"), ("fifo", "FIFO")),
        (("generate", "fifo", "-o", "out"), ("fifo", "FIFO")),
        (("generate", "/dev/zero", "-o", "out"), ("/dev/zero", "character device")),
        (("generate", "huge.toml", "-o", "out"), ("huge.toml", "16777217 bytes", "at most")),
        (("generate", "csvjob.toml", "-o", "out"), ("csvjob.toml", "reference.path", "FIFO")),
        (("run", "fifo", "-o", "out"), ("fifo", "FIFO")),
        (("report", "fifo", "-o", "out"), ("fifo", "run log", "FIFO")),
        (("report", "/dev/zero", "-o", "out"), ("/dev/zero", "character device")),
        (("report", "huge.log.csv", "-o", "out"), ("huge.log.csv", "8589934593 bytes")),
        (("report", "in/j-a.log.csv", "-o", "out", "--job", "fifo"), ("fifo", "FIFO")),
    ]
    before = snapshot(d)

    def one(case):
        t0 = time.monotonic()
        return lqtrack(*case[0], cwd=d), time.monotonic() - t0

    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(one, cases))
    for (args, words), (p, _dt) in zip(cases, results, strict=True):
        assert p.returncode == 2, (args, p.stderr)
        err = one_line(p)
        assert all(w in err for w in words), (args, err)
    assert snapshot(d) == before


def test_run_side_file_fifo_refused(base: Path, tmp_path: Path) -> None:
    shutil.copytree(base / "in", tmp_path / "in")
    (tmp_path / "in" / "j-a.run.json").unlink()
    os.mkfifo(tmp_path / "in" / "j-a.run.json")
    p = lqtrack("report", "in/j-a.log.csv", "-o", "out", cwd=tmp_path)
    assert p.returncode == 2 and "j-a.run.json" in one_line(p) and "FIFO" in p.stderr
    assert not (tmp_path / "out").exists()


# ---- an output never overwrites an input ----------------------------------------------------

def test_job_named_like_its_plant_toml_refused(tmp_path: Path) -> None:
    job = tmp_path / "j-a.plant.toml"
    job.write_text(JOB + RUNS)
    before = snapshot(tmp_path)
    p = lqtrack("run", "j-a.plant.toml", "-o", ".", "--run", "a", cwd=tmp_path)
    assert p.returncode == 2
    err = one_line(p)
    assert "PLANT.toml would overwrite" in err and err.count("j-a.plant.toml") == 2, err
    assert snapshot(tmp_path) == before


def test_csv_named_like_its_runs_log_refused(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "j-a.log.csv").write_text("t,x\n0,0\n1,0.5\n2,0\n")
    job = "\n".join(ln for ln in JOB.splitlines() if ln.split(" ")[0] not in
                    ("amplitude", "velocity", "periods", "t_start"))
    (tmp_path / "job.toml").write_text(
        job.replace('kind = "sawtooth"', 'kind = "csv"\npath = "out/j-a.log.csv"') + RUNS)
    before = snapshot(tmp_path)
    p = lqtrack("run", "job.toml", "-o", "out", cwd=tmp_path)
    assert p.returncode == 2
    err = one_line(p)
    assert "out/j-a.log.csv: run log would overwrite" in err and err.count("j-a.log.csv") == 2
    assert snapshot(tmp_path) == before


def test_export_onto_a_hard_link_of_its_table_refused(base: Path, tmp_path: Path) -> None:
    shutil.copy(base / "in" / "j-a.lqt", tmp_path / "t.lqt")
    os.link(tmp_path / "t.lqt", tmp_path / "alias.npz")
    p = lqtrack("export", "t.lqt", "--npz", "alias.npz", cwd=tmp_path)
    assert p.returncode == 2 and "alias.npz" in one_line(p) and "t.lqt" in p.stderr


# ---- names ----------------------------------------------------------------------------------

@pytest.mark.parametrize("where, old, new", [
    ("job.name", 'name = "j"', 'name = "j\\n"'),
    ("run[1].name", 'name = "b"', 'name = "b\\n"'),
])
def test_unsafe_names_refused_at_their_key(tmp_path: Path, where: str, old: str, new: str
                                           ) -> None:
    (tmp_path / "job.toml").write_text((JOB + RUNS).replace(old, new, 1))
    p = lqtrack("generate", "job.toml", "-o", "out", cwd=tmp_path)
    assert p.returncode == 2
    err = one_line(p)
    assert f"job.toml: {where}:" in err, err
    assert sorted(os.listdir(tmp_path)) == ["job.toml"]


def test_254_character_names_work(base: Path, tmp_path: Path) -> None:
    # the temporary name beside an output is short, so a legal 254-byte final name works
    npz = "e" * 250 + ".npz"
    p = lqtrack("export", str(base / "in" / "j-a.lqt"), "--npz", npz, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert os.listdir(tmp_path) == [npz]
    # and a log of a 254-character name is read by report (its side file: 255 bytes)
    stem = "L" * (254 - len(".log.csv"))
    shutil.copy(base / "in" / "j-a.log.csv", tmp_path / f"{stem}.log.csv")
    shutil.copy(base / "in" / "j-a.run.json", tmp_path / f"{stem}.run.json")
    p = lqtrack("report", f"{stem}.log.csv", "-o", "rep", "--no-figures", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(tmp_path / "rep")) == ["metrics.json", "report.html"]


def test_disk_full_is_an_io_error_and_leaves_nothing(tmp_path: Path) -> None:
    # a 64 KiB tmpfs and tables of ~100 kB each: writing the first one fails
    (tmp_path / "job.toml").write_text(JOB.replace("periods = 1", "periods = 100") + RUNS)
    small = tmp_path / "small"
    small.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(small)],
                      capture_output=True).returncode != 0:
        pytest.skip("needs root to mount a small tmpfs")
    try:
        p = lqtrack("generate", "job.toml", "-o", "small/out", cwd=tmp_path)
        assert p.returncode == 4, p.stderr
        assert "No space left on device" in one_line(p) and "small/out/j-" in p.stderr
        assert os.listdir(small) == []  # no temporary, and not the directory it made
    finally:
        subprocess.run(["umount", str(small)], check=True)


# ---- stdout ----------------------------------------------------------------------------------

def test_full_or_closed_stdout_is_an_io_error(base: Path) -> None:
    with open("/dev/full", "w") as full:
        p = subprocess.run([LQTRACK, "inspect", "in/j-a.lqt"], cwd=base, stdout=full,
                           stderr=subprocess.PIPE, text=True, timeout=QUICK)
    assert p.returncode == 4 and "standard output" in one_line(p), p.stderr
    p = subprocess.run(f"exec {LQTRACK} inspect in/j-a.lqt >&-", shell=True, cwd=base,
                       stderr=subprocess.PIPE, text=True, timeout=QUICK)
    assert p.returncode == 4 and "standard output is closed" in one_line(p), p.stderr
    # a reader that goes away stays the quiet SIGPIPE case
    p = subprocess.run(f"{LQTRACK} inspect --json in/j-a.lqt | head -c1 >/dev/null; "
                       "exit ${PIPESTATUS[0]}", shell=True, executable="/bin/bash", cwd=base,
                       stderr=subprocess.PIPE, text=True, timeout=QUICK)
    assert p.returncode in (0, 128 + signal.SIGPIPE) and "Traceback" not in p.stderr


# ---- SIGTERM during generate -----------------------------------------------------------------

def _generate_and_term(d: Path) -> tuple[int, str, list[str]] | None:
    """Start generate, stop it as soon as a temporary file exists, SIGTERM it, continue it;
    None if it finished before a temporary file was seen (the machine was too slow to look)."""
    out = d / "out"
    proc = subprocess.Popen([LQTRACK, "generate", "job.toml", "-o", "out"], cwd=d,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            if out.is_dir() and any(n.startswith(".lqt-") for n in os.listdir(out)):
                proc.send_signal(signal.SIGSTOP)  # hold it while a temporary file exists
                break
            time.sleep(0.0005)
        if proc.poll() is not None or not any(n.startswith(".lqt-") for n in os.listdir(out)):
            proc.send_signal(signal.SIGCONT)  # renamed just before the stop: try again
            proc.communicate(timeout=60)
            return None
        proc.send_signal(signal.SIGTERM)
        proc.send_signal(signal.SIGCONT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err, sorted(os.listdir(out)) if out.exists() else []


def test_sigterm_during_generate_leaves_no_temp_file(tmp_path: Path) -> None:
    # three tables of ~10 MB each: staged one after another, renamed together at the end
    job = JOB.replace("T = 0.01", "T = 0.001").replace("periods = 1", "periods = 100")
    for attempt in range(3):
        d = tmp_path / f"a{attempt}"
        d.mkdir()
        (d / "job.toml").write_text(job + RUNS)
        result = _generate_and_term(d)
        if result is not None:
            break
    assert result is not None, "generate always ended before a temporary file was seen"
    rc, err, listing = result
    assert rc == 128 + signal.SIGTERM, err
    assert "terminated" in err and "Traceback" not in err, err
    # no temporary file, and no partial set: nothing (or, had the signal come during the
    # renames, which hold signals back, all three tables)
    assert listing in ([], ["j-a.lqt", "j-b.lqt", "j-c.lqt"]), listing
