"""`lqtrack run` and its child controller: signals forwarded, no orphan, no temp file, one
exit-code table (docs/exit-codes.md), and the realtime figures printed per run. Real signals to
real processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lqtrack.run.runner import read_log

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
LQTRACK = str(Path(sys.executable).with_name("lqtrack"))


def small_job(tmp: Path) -> Path:
    """The TR400 job (examples/tr400.toml); the tests run its run "p" only."""
    job = tmp / "tr400.toml"
    job.write_text((EXAMPLES / "tr400.toml").read_text())
    return job


def children(pid: int) -> list[int]:
    """Processes whose parent is pid, from /proc."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    """pid exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_for(predicate, what: str, timeout: float = 60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = predicate()
        if got:
            return got
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def temp_files(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


def start_run(tmp: Path) -> tuple[subprocess.Popen[str], int, Path]:
    """`lqtrack run` of a 60 s paced run; returns once the controller is writing its log."""
    out = tmp / "out"
    proc = subprocess.Popen([LQTRACK, "run", str(small_job(tmp)), "-o", str(out), "--run", "p",
                             "--realtime", "--duration", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    child = wait_for(lambda: children(proc.pid), "the controller")[0]
    wait_for(lambda: out.is_dir() and any(".lqtrack-tmp." in n for n in temp_files(out)),
             "the controller's temp log")
    return proc, child, out


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_signal_is_forwarded_and_nothing_outlives_the_run(tmp_path, sig):
    number = int(getattr(signal, sig))
    proc, child, out = start_run(tmp_path)
    time.sleep(0.2)
    proc.send_signal(number)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + number, err
    assert not alive(child)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"lqtrack run: error: stopped by {sig} after "), err
    assert temp_files(out) == []
    log = read_log(out / "tr400-p.log.csv")
    assert log.truncated is not None and log.truncated.startswith(f"{sig} (signal {number})")


def test_sigkill_of_lqtrack_run_takes_the_controller_with_it(tmp_path):
    proc, child, out = start_run(tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    # PR_SET_PDEATHSIG: the kernel sends the orphan SIGTERM, and it ends as for any SIGTERM.
    wait_for(lambda: not alive(child), "the orphaned controller to end", timeout=10)
    wait_for(lambda: temp_files(out) == [], "the controller's temp log to go", timeout=10)
    assert read_log(out / "tr400-p.log.csv").truncated.startswith("SIGTERM (signal 15)")


def test_a_faulted_run_exits_3(tmp_path):
    """The end of tables fault (at_end = "stop", a run past the table's 10 s)."""
    job = small_job(tmp_path)
    job.write_text(job.read_text().replace("[hardware]", '[hardware]\nat_end = "stop"'))
    out = tmp_path / "out"
    proc = subprocess.run([LQTRACK, "run", str(job), "-o", str(out), "--run", "p",
                           "--duration", "10.5"], capture_output=True, text=True, check=False,
                          timeout=120)
    assert proc.returncode == 3, proc.stderr
    assert "1 run(s) faulted" in proc.stderr and "end of tables" in proc.stderr
    assert "end of tables" in json.loads((out / "tr400-p.run.json").read_text())["fault"]


def test_realtime_prints_each_runs_jitter_and_missed_deadlines(tmp_path):
    """The figures the controller measured (its JSON line on stderr), one line per run."""
    out = tmp_path / "out"
    proc = subprocess.run([LQTRACK, "run", str(small_job(tmp_path)), "-o", str(out),
                           "--run", "p", "--run", "p_velff", "--realtime", "--duration", "0.3"],
                          capture_output=True, text=True, check=False, timeout=120)
    # The job cannot raise faults.overrun_limit (0): on a loaded machine a missed deadline is
    # the overrun fault, exit 3; the figures are printed for a faulted run too.
    assert proc.returncode == 0 or (proc.returncode == 3 and "tick deadline missed" in
                                    proc.stderr), proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if ": realtime: " in ln]
    assert [ln.split(":")[0] for ln in lines] == ["tr400/p", "tr400/p_velff"]
    for ln in lines:
        words = ln.split()
        assert words[2:5] == ["30", "ticks,", "jitter"], ln
        median, peak = float(words[6]), float(words[9])
        assert words[7] == "ms," and words[8] == "max" and words[10] == "ms,"
        assert 0.0 <= median <= peak + 1e-3
        assert ln.endswith(" missed deadlines") and int(words[11]) >= 0


def test_report_says_a_run_was_truncated(tmp_path):
    proc, _, out = start_run(tmp_path)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=30)
    log = out / "tr400-p.log.csv"
    ticks = len(read_log(log)["t"])
    rep = subprocess.run([LQTRACK, "report", str(log), "-o", str(tmp_path / "rep"), "--job",
                          str(tmp_path / "tr400.toml"), "--no-figures"],
                         capture_output=True, text=True, check=False)
    assert rep.returncode == 0, rep.stderr
    assert (f"tr400/p: the run was truncated (SIGTERM (signal 15) after {ticks} ticks): the "
            f"metrics cover only the {ticks} ticks before it") in rep.stdout
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())["runs"]["tr400/p"]
    assert m["truncated"] == f"SIGTERM (signal 15) after {ticks} ticks"
    assert os.path.exists(log)
